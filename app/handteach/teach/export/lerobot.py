"""Demonstrations → a LeRobotDataset, format v3.0, written with pyarrow, pandas and PyAV.

Layout (what lerobot's reader expects)::

    meta/info.json  meta/stats.json  meta/tasks.parquet
    meta/episodes/chunk-000/file-000.parquet
    data/chunk-000/file-000.parquet
    videos/observation.images.<camera>/chunk-000/file-000.mp4   (one per camera)

The images are the workspace cameras recorded with the demonstrations (``observation.images.
<name>``); a set recorded without a camera gets the simulator's view of the recorded states
(``observation.images.scene``), and ``--camera scene`` fills a recorded camera's view for the
recordings that lack it from the simulator.

``observation.*`` columns are what a policy sees at run time (arm state, scene camera);
``action`` is the commanded target; the operator's hand is under ``teleop.`` (a policy has
no operator at run time). Everything is written into a
temporary folder beside the output and moved into place at the end, so a failed export
leaves nothing half-written.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from handteach.hand.landmarks import NUM_LANDMARKS, Landmark
from handteach.robot.profile import RobotProfile
from handteach.teach.demonstration import Demonstration
from handteach.teach.export.camera_frames import CameraPairing, pair_camera, paired_frames_rgb
from handteach.teach.export.frames import EpisodeFrames, resample

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000
DATA_FILES_SIZE_MB = 100
VIDEO_FILES_SIZE_MB = 200
SCENE_KEY = "observation.images.scene"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"
STAT_QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}
DEFAULT_TASK = "pick the cube and place it on the target"
VIDEO_CODEC = "libx264"      # H.264 yuv420p: decoded by torchcodec and PyAV alike

FloatArray = NDArray[np.float64]


class Renderer(Protocol):
    """Draws the arm and objects at recorded states (devices.sim_render.SceneRenderer)."""

    def render(self, q_rad: FloatArray, gripper_width_m: float,
               objects: dict[str, tuple[FloatArray, FloatArray]] | None = None) -> NDArray[np.uint8]: ...

    def close(self) -> None: ...


class ExportError(Exception):
    """The set cannot be exported; the message names the demonstration and why."""


@dataclass(frozen=True)
class ExportOptions:
    fps: int = 30
    task: str = DEFAULT_TASK
    # "recorded": the recorded cameras, or the rendered scene view for a set recorded without one;
    # "scene": also render the recorded cameras' views for recordings that lack them; "none": no images
    camera: str = "recorded"
    camera_size_px: tuple[int, int] = (320, 240)   # width, height of the rendered scene camera
    repo_id: str = "handteach/demonstrations"


@dataclass(frozen=True)
class NamedDemo:
    name: str                             # how the operator knows it (file stem or path)
    demo: Demonstration
    task: str | None = None               # None: the options' task


@dataclass
class ExportSummary:
    out_dir: Path
    episodes: int
    frames: int
    tasks: list[str]
    video_keys: list[str]
    notes: list[str] = field(default_factory=list)
    # per episode: how its recorded steps went onto the frame grid (see resampling_figures)
    resampling: list[dict[str, Any]] = field(default_factory=list)


RESAMPLING_FILE = "meta/handteach_export.json"   # the export's own account; LeRobot readers ignore it


def resampling_figures(name: str, demo: Demonstration, episode: EpisodeFrames) -> dict[str, Any]:
    """How one recording went onto the fps grid: its nominal and measured rates, and how many
    frames each recorded step's command lasts there."""
    integrity = demo.integrity()
    frames_per_step = episode.length / len(demo.steps) if demo.steps else None
    return {"name": name, "steps": len(demo.steps), "frames": episode.length, "fps": episode.fps,
            "nominal_rate_hz": integrity.nominal_rate_hz, "measured_rate_hz": integrity.measured_rate_hz,
            "rate_error": integrity.rate_error, "rate_off": integrity.rate_off,
            "frames_per_step": None if frames_per_step is None else round(frames_per_step, 3),
            "resampled": True}


def resampling_note(figures: dict[str, Any]) -> str | None:
    """The summary's line for a recording whose rate is off (or unknown): it was resampled, from what."""
    measured, nominal = figures["measured_rate_hz"], figures["nominal_rate_hz"]
    if measured is None or (nominal is not None and not figures["rate_off"]):
        return None
    against = (f"against a nominal {nominal:.1f} Hz ({figures['rate_error'] * 100:+.0f} %)" if nominal is not None
               else "(its nominal rate is unknown)")
    return (f"{figures['name']}: measured {measured:.1f} Hz {against}; resampled onto the {figures['fps']} fps "
            f"grid from its recorded step times (each command held for {figures['frames_per_step']:.1f} frames "
            "on average, the measured state interpolated)")


# -- checks before anything is written ------------------------------------------------------
def check_set(demos: Sequence[NamedDemo], allow_recovered: bool = False) -> str:
    """Raise ExportError naming the first demonstration that cannot join the set; return the robot."""
    if not demos:
        raise ExportError("no demonstrations to export")
    first = demos[0]
    for item in demos:
        demo = item.demo
        if not demo.steps:
            raise ExportError(f"{item.name}: holds no steps; nothing to export")
        if demo.recovered and not allow_recovered:
            raise ExportError(f"{item.name}: damaged ({demo.damage}); export refuses a partial recording "
                              "(--include-recovered takes what was read)")
        if demo.info.robot != first.demo.info.robot:
            raise ExportError(f"{item.name}: recorded on '{demo.info.robot}', the others on "
                              f"'{first.demo.info.robot}'; one data set holds one robot")
        if demo.info.joint_names != first.demo.info.joint_names:
            raise ExportError(f"{item.name}: joints {list(demo.info.joint_names)} differ from "
                              f"{first.name}'s {list(first.demo.info.joint_names)}")
        q = demo.q_array()
        if q.shape[1] != len(demo.info.joint_names) or not np.all(np.isfinite(q)):
            raise ExportError(f"{item.name}: joint values are not finite")
    return first.demo.info.robot


# -- features -----------------------------------------------------------------------------
@dataclass(frozen=True)
class VideoPlan:
    """One video key of the data set, and where each episode's images come from."""

    key: str                              # observation.images.<name>
    size_px: tuple[int, int]              # width, height
    recorded: tuple[str | None, ...]      # per episode: the recorded camera's name, or None: rendered


CAMERA_CHOICES = ("recorded", "scene", "none")


def plan_videos(demos: Sequence[NamedDemo], options: ExportOptions) -> list[VideoPlan]:
    """The set's video keys; raises ExportError for a set whose episodes carry different cameras."""
    if options.camera == "none":
        return []
    names: list[str] = []
    for item in demos:
        for name, track in item.demo.cameras.items():
            if track.frames and name not in names:
                names.append(name)
    if not names:
        return [VideoPlan(SCENE_KEY, options.camera_size_px, tuple(None for _ in demos))]
    plans = []
    for name in names:
        holders = [item for item in demos if name in item.demo.cameras and item.demo.cameras[name].frames]
        if len(holders) < len(demos) and options.camera != "scene":
            lacking = [item.name for item in demos if item not in holders]
            raise ExportError(f"{', '.join(lacking)}: recorded without the '{name}' camera that {holders[0].name} "
                              "has; a data set's episodes carry the same cameras (--camera scene renders the missing "
                              "views from the simulator, or export the two kinds apart)")
        track = holders[0].demo.cameras[name]
        size = (track.width_px, track.height_px)
        if size[0] < 16 or size[1] < 16:
            raise ExportError(f"{holders[0].name}: camera '{name}' frames of {size[0]}x{size[1]} px")
        # H.264 yuv420p needs even sides
        size = (size[0] - size[0] % 2, size[1] - size[1] % 2)
        plans.append(VideoPlan(f"observation.images.{name}", size,
                               tuple(name if item in holders else None for item in demos)))
    return plans


ENVIRONMENT_KEY = "observation.environment_state"
POSE_AXES = ("x_m", "y_m", "z_m", "qx", "qy", "qz", "qw")


def environment_objects(demos: Sequence[NamedDemo], episodes: Sequence[EpisodeFrames]) -> list[str]:
    """The scene objects whose poses every episode knows at every frame: the parts the recordings
    followed, then the fixed ones their layouts set out (a generated set's destination). [] : none."""
    if any(not e.objects or not e.objects[0] for e in episodes):
        return []
    moving = sorted(set.intersection(*(set(e.objects[0]) for e in episodes)))
    fixed = sorted(set.intersection(*(set(item.demo.info.layout) for item in demos)) - set(moving))
    return [*moving, *fixed]


def environment_state(item: NamedDemo, episode: EpisodeFrames, names: Sequence[str]) -> FloatArray:
    """(frames, 7 × objects): each object's position [m] and quaternion (x y z w), base frame."""
    rows = np.zeros((episode.length, 7 * len(names)))
    for j, name in enumerate(names):
        fixed = item.demo.info.layout.get(name)
        for i, poses in enumerate(episode.objects):
            if name in poses:
                position, quaternion = poses[name]
            elif fixed is not None:
                position, quaternion = fixed.position_m, fixed.quaternion_xyzw
            else:
                position, quaternion = episode.objects[0][name]
            rows[i, 7 * j:7 * j + 3] = position
            rows[i, 7 * j + 3:7 * j + 7] = quaternion
    return rows


def build_features(profile: RobotProfile, videos: Sequence[VideoPlan], fps: int,
                   environment: Sequence[str] = ()) -> dict[str, Any]:
    names = [*profile.arm_joints, "gripper_width_m"]
    hand_names = [f"{Landmark(i).name.lower()}_{axis}_m" for i in range(NUM_LANDMARKS) for axis in "xyz"]
    features: dict[str, Any] = {
        "observation.state": {"dtype": "float32", "shape": [len(names)], "names": names},
        "action": {"dtype": "float32", "shape": [len(names)], "names": names},
        "teleop.hand_world_m": {"dtype": "float32", "shape": [len(hand_names)], "names": hand_names},
        "teleop.hand_seen": {"dtype": "float32", "shape": [1], "names": None},
        "teleop.step_time_s": {"dtype": "float32", "shape": [1], "names": None},
    }
    if environment:
        env_names = [f"{name}.{axis}" for name in environment for axis in POSE_AXES]
        features[ENVIRONMENT_KEY] = {"dtype": "float32", "shape": [len(env_names)], "names": env_names}
    for video in videos:
        w, h = video.size_px
        features[video.key] = {
            "dtype": "video", "shape": [h, w, 3], "names": ["height", "width", "channels"],
            "info": {"video.height": h, "video.width": w, "video.codec": "h264", "video.pix_fmt": "yuv420p",
                     "video.is_depth_map": False, "video.fps": fps, "video.channels": 3, "has_audio": False},
        }
    for key, dtype in (("timestamp", "float32"), ("frame_index", "int64"), ("episode_index", "int64"),
                       ("index", "int64"), ("task_index", "int64")):
        features[key] = {"dtype": dtype, "shape": [1], "names": None}
    return features


# -- statistics ---------------------------------------------------------------------------
def feature_stats(values: NDArray[Any]) -> dict[str, NDArray[Any]]:
    """min max mean std count q01 q10 q50 q90 q99 over the first axis."""
    x = np.asarray(values, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    out = {"min": x.min(axis=0), "max": x.max(axis=0), "mean": x.mean(axis=0), "std": x.std(axis=0),
           "count": np.array([x.shape[0]], dtype=np.int64)}
    quantiles = np.quantile(x, list(STAT_QUANTILES.values()), axis=0)
    for key, q in zip(STAT_QUANTILES, quantiles, strict=True):
        out[key] = q
    return out


IMAGE_STATS_FRAMES = 100     # like lerobot, image statistics are estimated from a sample ...
IMAGE_STATS_SIDE_PX = 150    # ... of frames, each thinned to about this many pixels a side


def stats_sample_indices(length: int) -> NDArray[np.int64]:
    """Which of an episode's frames its image statistics are estimated from."""
    return np.unique(np.linspace(0, length - 1, min(length, IMAGE_STATS_FRAMES)).round().astype(np.int64))


def thin_for_stats(image: NDArray[np.uint8]) -> NDArray[np.uint8]:
    stride = max(1, int(np.ceil(max(image.shape[:2]) / IMAGE_STATS_SIDE_PX)))
    return np.ascontiguousarray(image[::stride, ::stride])


def image_stats(frames: NDArray[np.uint8], count: int | None = None) -> dict[str, NDArray[Any]]:
    """Per channel, scaled to 0..1, shaped (3, 1, 1) like lerobot's image statistics; count is
    the number of frames (``count``, when ``frames`` is a sample of them)."""
    picks = np.unique(np.linspace(0, len(frames) - 1, min(len(frames), IMAGE_STATS_FRAMES)).round().astype(int))
    stride = max(1, int(np.ceil(max(frames.shape[1:3]) / IMAGE_STATS_SIDE_PX)))
    pixels = frames[picks, ::stride, ::stride].reshape(-1, 3).astype(np.float64) / 255.0
    stats = feature_stats(pixels)
    out = {k: v.reshape(3, 1, 1) for k, v in stats.items() if k != "count"}
    out["count"] = np.array([frames.shape[0] if count is None else count], dtype=np.int64)
    return out


def _jsonable(stats: dict[str, dict[str, NDArray[Any]]]) -> dict[str, dict[str, Any]]:
    return {key: {stat: np.asarray(v).tolist() for stat, v in s.items()} for key, s in stats.items()}


# -- writing ------------------------------------------------------------------------------
class LeRobotExporter:
    """Writes one data set from a checked set of demonstrations."""

    def __init__(self, profile: RobotProfile, options: ExportOptions,
                 make_renderer: Callable[[str], Renderer] | None = None) -> None:
        if options.fps < 1 or options.fps > 1000:
            raise ExportError(f"--fps {options.fps}: give a whole number of frames per second, 1 to 1000")
        if options.camera not in CAMERA_CHOICES:
            raise ExportError(f"--camera {options.camera!r}: choose {', '.join(CAMERA_CHOICES)}")
        w, h = options.camera_size_px
        if options.camera != "none" and (w < 16 or h < 16 or w % 2 or h % 2 or w > 3840 or h > 2160):
            raise ExportError(f"--camera-size {w}x{h}: both even, 16 to 3840x2160 (H.264 yuv420p halves them)")
        if not options.task.strip():
            raise ExportError("--task is empty: describe what the demonstrations do")
        self.profile = profile
        self.options = options
        self._make_renderer = make_renderer

    def export(self, demos: Sequence[NamedDemo], out_dir: Path, allow_recovered: bool = False) -> ExportSummary:
        out_dir = Path(out_dir)
        robot = check_set(demos, allow_recovered)
        if robot != self.profile.name:
            raise ExportError(f"the set was recorded on '{robot}', the exporter was given '{self.profile.name}'")
        if out_dir.exists() and (not out_dir.is_dir() or any(out_dir.iterdir())):
            raise ExportError(f"{out_dir} exists and is not empty; an export never overwrites (choose a new --out)")
        episodes: list[EpisodeFrames] = []
        for item in demos:
            try:
                episodes.append(resample(item.demo, self.profile, self.options.fps))
            except ValueError as exc:
                raise ExportError(f"{item.name}: {exc}") from None
        videos = plan_videos(demos, self.options)
        pairings: dict[tuple[str, int], CameraPairing] = {}
        for video in videos:
            for i, (item, episode, camera) in enumerate(zip(demos, episodes, video.recorded, strict=True)):
                if camera is None:
                    continue
                if item.demo.source_path is None:
                    raise ExportError(f"{item.name}: its camera frames are not on disk (save it first)")
                try:
                    pairings[(video.key, i)] = pair_camera(item.demo, camera, episode.length, self.options.fps)
                except ValueError as exc:
                    raise ExportError(f"{item.name}: {exc}") from None
        out_dir.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.partial-", dir=out_dir.parent))
        try:
            summary = self._write(staging, demos, episodes, videos, pairings)
            if out_dir.exists():
                out_dir.rmdir()          # empty (checked above)
            staging.rename(out_dir)
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            raise
        summary.out_dir = out_dir
        return summary

    def _write(self, root: Path, demos: Sequence[NamedDemo], episodes: list[EpisodeFrames],
               videos: Sequence[VideoPlan], pairings: dict[tuple[str, int], CameraPairing]) -> ExportSummary:
        import pandas as pd
        import pyarrow as pa
        import pyarrow.parquet as pq

        fps = self.options.fps
        environment = environment_objects(demos, episodes)
        features = build_features(self.profile, videos, fps, environment)
        tasks: list[str] = []
        for item in demos:
            task = item.task or self.options.task
            if task not in tasks:
                tasks.append(task)
        lengths = [e.length for e in episodes]
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
        total = int(sum(lengths))

        columns: dict[str, NDArray[Any]] = {
            "observation.state": np.concatenate([e.state for e in episodes]).astype(np.float32),
            "action": np.concatenate([e.action for e in episodes]).astype(np.float32),
            "teleop.hand_world_m": np.concatenate([e.hand_world_m for e in episodes]).astype(np.float32),
            "teleop.hand_seen": np.concatenate([e.hand_seen for e in episodes]).astype(np.float32),
            "teleop.step_time_s": np.concatenate([e.step_time_s for e in episodes]).astype(np.float32),
            **({ENVIRONMENT_KEY: np.concatenate([environment_state(item, e, environment)
                                                 for item, e in zip(demos, episodes, strict=True)]).astype(np.float32)}
               if environment else {}),
            "timestamp": np.concatenate([e.timestamp_s for e in episodes]).astype(np.float32),
            "frame_index": np.concatenate([np.arange(n) for n in lengths]).astype(np.int64),
            "episode_index": np.concatenate([np.full(n, i) for i, n in enumerate(lengths)]).astype(np.int64),
            "index": np.arange(total, dtype=np.int64),
            "task_index": np.concatenate([np.full(n, tasks.index(item.task or self.options.task))
                                          for item, n in zip(demos, lengths, strict=True)]).astype(np.int64),
        }
        arrays = {}
        for key, values in columns.items():
            if values.ndim == 2:
                flat = pa.array(values.reshape(-1))
                arrays[key] = pa.FixedSizeListArray.from_arrays(flat, values.shape[1])
            else:
                arrays[key] = pa.array(values)
        data_path = root / DATA_PATH.format(chunk_index=0, file_index=0)
        data_path.parent.mkdir(parents=True)
        pq.write_table(pa.table(arrays), data_path)

        stats: dict[str, dict[str, NDArray[Any]]] = {k: feature_stats(v) for k, v in columns.items()}
        episode_stats: list[dict[str, dict[str, NDArray[Any]]]] = []
        for i, n in enumerate(lengths):
            sl = slice(int(starts[i]), int(starts[i]) + n)
            episode_stats.append({k: feature_stats(v[sl]) for k, v in columns.items()})

        video_keys: list[str] = []
        notes: list[str] = []
        for video in videos:
            video_keys.append(video.key)
            samples = self._write_video(root, video, demos, episodes, pairings)
            stats[video.key] = image_stats(np.concatenate(samples), count=total)
            for i, sample in enumerate(samples):
                episode_stats[i][video.key] = image_stats(sample, count=lengths[i])
        resampling = [resampling_figures(item.name, item.demo, e) for item, e in zip(demos, episodes, strict=True)]
        for (key, i), pairing in pairings.items():
            resampling[i].setdefault("cameras", {})[key] = pairing.figures()
        for video in videos:
            rendered = [item.name for item, camera in zip(demos, video.recorded, strict=True) if camera is None]
            if video.key != SCENE_KEY and rendered:
                notes.append(f"{video.key}: rendered from the simulator for {', '.join(rendered)} "
                             "(recorded without that camera)")
        for figures in resampling:
            note = resampling_note(figures)
            if note is not None:
                notes.append(note)
        for item, e in zip(demos, episodes, strict=True):
            if not e.state_measured:
                notes.append(f"{item.name}: no measured arm state recorded; observation.state holds the commands")
            drawn = any(video.recorded[demos.index(item)] is None for video in videos)
            if drawn and not e.objects[-1]:
                notes.append(f"{item.name}: no object poses recorded; the video shows the objects where the "
                             "scene starts them")

        # meta/tasks.parquet: a pandas frame whose index holds the task texts
        (root / "meta").mkdir()
        pd.DataFrame({"task_index": np.arange(len(tasks), dtype=np.int64)},
                     index=pd.Index(tasks, name="task")).to_parquet(root / "meta" / "tasks.parquet")

        rows: dict[str, list[Any]] = {
            "episode_index": list(range(len(episodes))),
            "tasks": [[item.task or self.options.task] for item in demos],
            "length": lengths,
            "data/chunk_index": [0] * len(episodes),
            "data/file_index": [0] * len(episodes),
            "dataset_from_index": [int(s) for s in starts],
            "dataset_to_index": [int(s) + n for s, n in zip(starts, lengths, strict=True)],
            "meta/episodes/chunk_index": [0] * len(episodes),
            "meta/episodes/file_index": [0] * len(episodes),
        }
        for key in video_keys:
            rows[f"videos/{key}/chunk_index"] = [0] * len(episodes)
            rows[f"videos/{key}/file_index"] = [0] * len(episodes)
            rows[f"videos/{key}/from_timestamp"] = [float(s) / fps for s in starts]
            rows[f"videos/{key}/to_timestamp"] = [float(s + n) / fps for s, n in zip(starts, lengths, strict=True)]
        for key in stats:
            for stat in stats[key]:
                rows[f"stats/{key}/{stat}"] = [np.asarray(es[key][stat]).tolist() for es in episode_stats]
        episodes_path = root / EPISODES_PATH
        episodes_path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.table(rows), episodes_path)

        (root / "meta" / "stats.json").write_text(json.dumps(_jsonable(stats), indent=2))
        info = {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": self.profile.name,
            "total_episodes": len(episodes),
            "total_frames": total,
            "total_tasks": len(tasks),
            "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": DATA_FILES_SIZE_MB,
            "video_files_size_in_mb": VIDEO_FILES_SIZE_MB,
            "fps": int(fps),
            "splits": {"train": f"0:{len(episodes)}"},
            "data_path": DATA_PATH,
            "video_path": VIDEO_PATH if video_keys else None,
            "features": features,
        }
        (root / "meta" / "info.json").write_text(json.dumps(info, indent=4))
        (root / RESAMPLING_FILE).write_text(json.dumps({"fps": int(fps), "episodes": resampling}, indent=2))
        return ExportSummary(root, len(episodes), total, tasks, video_keys, notes, resampling)

    def _write_video(self, root: Path, video: VideoPlan, demos: Sequence[NamedDemo], episodes: list[EpisodeFrames],
                     pairings: dict[tuple[str, int], CameraPairing]) -> list[NDArray[np.uint8]]:
        """All episodes in one file, back to back; frame k of the file at k / fps exactly. Returns
        each episode's sample of thinned frames for the image statistics."""
        import av
        from av.video.stream import VideoStream

        w, h = video.size_px
        path = root / VIDEO_PATH.format(video_key=video.key, chunk_index=0, file_index=0)
        path.parent.mkdir(parents=True)
        renderers: dict[str, Renderer] = {}
        samples: list[NDArray[np.uint8]] = []
        with av.open(str(path), mode="w") as container:
            stream = container.add_stream(VIDEO_CODEC, rate=self.options.fps)
            assert isinstance(stream, VideoStream)
            stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
            # a key frame every 2 frames and no B-frames: random access for training loaders
            stream.options = {"g": "2", "bf": "0", "crf": "20"}
            pts = 0
            for i, (item, e) in enumerate(zip(demos, episodes, strict=True)):
                picks = set(stats_sample_indices(e.length).tolist())
                sample: list[NDArray[np.uint8]] = []
                pairing = pairings.get((video.key, i))
                if pairing is not None:
                    assert item.demo.source_path is not None
                    images = paired_frames_rgb(item.demo.source_path, pairing, (w, h))
                else:
                    images = self._rendered(item, e, (w, h), renderers)
                try:
                    for k, image in enumerate(images):
                        if k in picks:
                            sample.append(thin_for_stats(image))
                        frame = av.VideoFrame.from_ndarray(image, format="rgb24")
                        frame.pts = pts      # in the codec's time base, 1 / fps
                        pts += 1
                        for packet in stream.encode(frame):
                            container.mux(packet)
                except ValueError as exc:
                    raise ExportError(f"{item.name}: {video.key}: {exc}") from None
                samples.append(np.stack(sample))
            for packet in stream.encode(None):
                container.mux(packet)
        for renderer in renderers.values():
            renderer.close()
        return samples

    def _rendered(self, item: NamedDemo, e: EpisodeFrames, size_px: tuple[int, int],
                  renderers: dict[str, Renderer]) -> Iterator[NDArray[np.uint8]]:
        """The simulator's view of the recorded states, at ``size_px``."""
        if self._make_renderer is None:
            raise ExportError("no scene renderer for the simulator's view")
        scene = item.demo.info.scene or self.profile.default_scene
        if scene not in renderers:
            try:
                renderers[scene] = self._make_renderer(scene)
            except (FileNotFoundError, ValueError) as exc:
                raise ExportError(f"{item.name}: cannot render its scene: {exc}") from None
        renderer = renderers[scene]
        w, h = size_px
        # a generated episode's scene: its fixed parts where its layout set them out
        laid_out = {name: (pose.position_m, pose.quaternion_xyzw) for name, pose in item.demo.info.layout.items()}
        for k in range(e.length):
            try:
                image = renderer.render(e.state[k, :-1], float(e.state[k, -1]), {**laid_out, **e.objects[k]})
            except Exception as exc:  # a renderer fault ends the export, named, not half-written
                raise ExportError(f"{item.name}: cannot draw frame {k} of the scene camera: {exc}") from None
            if image.shape[:2] != (h, w):
                import cv2

                image = np.asarray(cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA), dtype=np.uint8)
            if image.shape != (h, w, 3):
                raise ExportError(f"{item.name}: the scene camera drew {image.shape}, not {(h, w, 3)}")
            yield image
