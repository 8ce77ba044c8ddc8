"""Demonstrations on disk: one MCAP file each, in a library folder.

Crash safety comes from how the file is written, not from a summary at its end:

- records are written unchunked, one MCAP record per message, and the file is flushed
  at least every ``flush_interval_s`` (0.2 s), so a process killed with SIGKILL loses at
  most the messages of the last interval (the OS keeps what was flushed);
- every message body carries a CRC-32 and a sequence number, so a reader walking the
  records from the start (ignoring the summary, which a killed writer never wrote) stops
  at the first damaged or missing record and returns the steps before it.

Writing runs on its own thread behind a queue: ``DemoWriter.add_step`` never blocks the
control loop, and a full disk ends the recording with a message instead of an exception
in the caller.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import queue
import re
import threading
import time
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import IO, Any

from handteach.devices.cameras.base import CameraFrame
from handteach.paths import free_space_text, out_of_room, user_data_path
from handteach.teach.camera_record import (
    CAMERA_MESSAGE_ENCODING,
    CAMERA_SCHEMA_ENCODING,
    CAMERA_SCHEMA_NAME,
    CameraTrack,
    camera_of_topic,
    camera_topic,
    compressed_image_schema,
    decode_compressed_image,
    encode_compressed_image,
    measure_camera,
)
from handteach.teach.demonstration import DemoInfo, Demonstration, DemoStep, RecordedObservation
from handteach.teach.integrity import RecordingIntegrity, measure_integrity, observation_stamp
from handteach.teach.review import EpisodeReview, ReviewError, read_review, review_path, write_review

MCAP_PROFILE = "handteach-demo"      # MCAP header profile: tells our files from foreign ones
FORMAT_VERSION = 1
SUFFIX = ".mcap"
_MAGIC = b"\x89MCAP0\r\n"

TOPIC_INFO = "/handteach/info"
TOPIC_STEP = "/handteach/step"
TOPIC_OBSERVATION = "/handteach/observation"
TOPIC_INTEGRITY = "/handteach/integrity"    # written once, at save: rates, gaps, clock jumps
# a step's last latency stage, known only once the joints showed its command (after the step
# was written): {"step": i, "state_s": x} or {"step": i, "unseen": reason}; the reader merges it
TOPIC_STEP_STATE = "/handteach/step_state"
_TOPICS = (TOPIC_INFO, TOPIC_STEP, TOPIC_OBSERVATION, TOPIC_INTEGRITY, TOPIC_STEP_STATE)
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9 ._+-]{0,99}$")


class DemoFileError(Exception):
    """A demonstration file cannot be used; the message says why, for the operator."""


def default_library_dir() -> Path:
    return user_data_path() / "demonstrations"


# -- message bodies ----------------------------------------------------------------------
def _canonical(body: dict[str, Any]) -> bytes:
    return json.dumps(body, separators=(",", ":"), sort_keys=True, allow_nan=False).encode()


def encode_message(body: dict[str, Any], seq: int) -> bytes:
    """JSON with a sequence number and a CRC-32 of the canonical body."""
    framed = {"seq": seq, "body": body}
    return json.dumps({"crc32": zlib.crc32(_canonical(framed)), **framed}, separators=(",", ":"),
                      sort_keys=True, allow_nan=False).encode()


def decode_message(data: bytes, expected_seq: int) -> dict[str, Any]:
    raw = json.loads(data)
    if not isinstance(raw, dict) or set(raw) != {"crc32", "seq", "body"}:
        raise ValueError("not a handteach message")
    framed = {"seq": raw["seq"], "body": raw["body"]}
    if zlib.crc32(_canonical(framed)) != raw["crc32"]:
        raise ValueError("checksum mismatch")
    if raw["seq"] != expected_seq:
        raise ValueError(f"message {expected_seq} is missing")
    if not isinstance(raw["body"], dict):
        raise ValueError("message body is not an object")
    return raw["body"]


def _schema_json(title: str) -> bytes:
    return json.dumps({"title": title, "type": "object",
                       "properties": {"crc32": {"type": "integer"}, "seq": {"type": "integer"},
                                      "body": {"type": "object"}}}).encode()


# -- writing ------------------------------------------------------------------------------
class DemoWriter:
    """Writes one demonstration file on a background thread.

    The file is created exclusively (an existing file is never overwritten) when the
    writer is built; steps and observations are queued and written by the thread. After a
    write error (e.g. ENOSPC) the writer stops, keeps what reached the disk, reports
    through ``on_error`` and ignores further steps.
    """

    def __init__(
        self,
        path: Path,
        info: DemoInfo,
        flush_interval_s: float = 0.2,
        on_error: Callable[[str], None] | None = None,
        open_file: Callable[[Path], IO[bytes]] | None = None,
        max_camera_backlog: int = 45,
    ) -> None:
        self.path = Path(path)
        self.info = info
        self.flush_interval_s = flush_interval_s
        self._on_error = on_error
        self._queue: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self._error: str | None = None
        self.failure: BaseException | None = None   # what stopped the writes (None: nothing did)
        self._closed = threading.Event()
        self._closing = False
        self.steps_written = 0
        self.integrity: RecordingIntegrity | None = None   # measured at close
        self._step_times: list[float] = []
        self._observation_times: list[tuple[float, float, bool]] = []
        # camera frames waiting for the disk: bounded (1.5 s at 30 Hz); beyond it a frame is dropped
        # and counted, so a slow disk costs frames, never memory
        self.max_camera_backlog = int(max_camera_backlog)
        self._camera_lock = threading.Lock()
        self._camera_pending = 0
        self._camera_dropped: dict[str, int] = {}
        self._camera_tracks: dict[str, CameraTrack] = {}     # the writer thread's
        self.camera_frames_written = 0
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # "xb": never overwrite an older recording, even under a race
        self._file = open_file(self.path) if open_file else open(self.path, "xb")  # noqa: SIM115
        self._epoch_ns = time.time_ns()
        self._thread = threading.Thread(target=self._run, name="demo-writer", daemon=True)
        self._thread.start()

    @property
    def error(self) -> str | None:
        return self._error

    @property
    def ok(self) -> bool:
        return self._error is None

    def add_step(self, step: DemoStep) -> None:
        """Queue a step; never blocks. Ignored after an error or close."""
        if self._error is None and not self._closing:
            self._queue.put(("step", step))

    def add_observation(self, record: RecordedObservation) -> None:
        if self._error is None and not self._closing:
            self._queue.put(("obs", record))

    def add_step_state(self, index: int, state_s: float | None, unseen: str | None) -> None:
        """Step index's command was seen after state_s (or never, for the reason unseen); never blocks."""
        if self._error is None and not self._closing:
            body: dict[str, Any] = {"step": int(index)}
            if state_s is not None:
                body["state_s"] = round(float(state_s), 6)
            else:
                body["unseen"] = str(unseen or "unknown")
            self._queue.put(("step_state", body))

    def add_camera_frame(self, t_s: float, frame: CameraFrame, nominal_rate_hz: float | None = None) -> bool:
        """Queue a workspace-camera frame taken at ``t_s`` on the recording's clock; never blocks.

        Returns False when it was not kept: after an error or close, or dropped (counted) because
        the disk is behind by ``max_camera_backlog`` frames.
        """
        if self._error is not None or self._closing:
            return False
        with self._camera_lock:
            if self._camera_pending >= self.max_camera_backlog:
                self._camera_dropped[frame.camera] = self._camera_dropped.get(frame.camera, 0) + 1
                return False
            self._camera_pending += 1
        self._queue.put(("camera", (float(t_s), frame, nominal_rate_hz)))
        return True

    def camera_dropped(self) -> dict[str, int]:
        with self._camera_lock:
            return dict(self._camera_dropped)

    def close(self, wait: bool = True, timeout_s: float = 10.0) -> str | None:
        """Finish the file (summary and footer); returns the error, if any."""
        if not self._closing:
            self._closing = True
            self._queue.put(("close", None))
        if wait:
            self._closed.wait(timeout_s)
        return self._error

    def wait_closed(self, timeout_s: float = 10.0) -> bool:
        return self._closed.wait(timeout_s)

    # -- thread ------------------------------------------------------------------------
    def _run(self) -> None:
        from mcap.writer import CompressionType, Writer

        try:
            writer = Writer(self._file, use_chunking=False, compression=CompressionType.NONE)
            writer.start(profile=MCAP_PROFILE, library=f"handteach {self.info.app_version}")
            channels = {}
            for topic in _TOPICS:
                schema_id = writer.register_schema(name=topic.rsplit("/", 1)[-1], encoding="jsonschema",
                                                   data=_schema_json(topic))
                channels[topic] = writer.register_channel(topic=topic, message_encoding="json",
                                                          schema_id=schema_id,
                                                          metadata={"format_version": str(FORMAT_VERSION)})
            seqs = dict.fromkeys(_TOPICS, 0)
            image_schema_id: int | None = None
            camera_channels: dict[str, tuple[int, int]] = {}     # name -> (channel id, next sequence)

            def write_camera(t_s: float, frame: CameraFrame, nominal_rate_hz: float | None) -> None:
                nonlocal image_schema_id
                if image_schema_id is None:
                    image_schema_id = writer.register_schema(name=CAMERA_SCHEMA_NAME, encoding=CAMERA_SCHEMA_ENCODING,
                                                             data=compressed_image_schema())
                if frame.camera not in camera_channels:
                    metadata = {"camera": frame.camera, "frame_id": frame.frame_id, "width_px": str(frame.width_px),
                                "height_px": str(frame.height_px), "epoch_ns": str(self._epoch_ns),
                                "nominal_rate_hz": "" if nominal_rate_hz is None else f"{nominal_rate_hz:g}"}
                    channel = writer.register_channel(topic=camera_topic(frame.camera),
                                                      message_encoding=CAMERA_MESSAGE_ENCODING,
                                                      schema_id=image_schema_id, metadata=metadata)
                    camera_channels[frame.camera] = (channel, 0)
                    self._camera_tracks[frame.camera] = CameraTrack(frame.camera, frame.frame_id, frame.width_px,
                                                                    frame.height_px, nominal_rate_hz)
                channel, sequence = camera_channels[frame.camera]
                log_ns = self._epoch_ns + int(max(t_s, 0.0) * 1e9)
                writer.add_message(channel, log_time=log_ns, publish_time=log_ns, sequence=sequence,
                                   data=encode_compressed_image(log_ns, frame.frame_id, frame.jpeg))
                camera_channels[frame.camera] = (channel, sequence + 1)
                self._camera_tracks[frame.camera].times_s.append(max(t_s, 0.0))
                self.camera_frames_written += 1

            def write(topic: str, body: dict[str, Any], t_s: float) -> None:
                log_ns = self._epoch_ns + int(max(t_s, 0.0) * 1e9)
                writer.add_message(channels[topic], log_time=log_ns, publish_time=log_ns,
                                   data=encode_message(body, seqs[topic]), sequence=seqs[topic])
                seqs[topic] += 1

            write(TOPIC_INFO, {"format_version": FORMAT_VERSION, **self.info.to_json()}, 0.0)
            self._file.flush()
            last_flush = time.monotonic()
            while True:
                try:
                    kind, item = self._queue.get(timeout=self.flush_interval_s / 2)
                except queue.Empty:
                    kind, item = "idle", None
                if kind == "step":
                    write(TOPIC_STEP, item.to_json(), item.t_s)
                    self.steps_written += 1
                    self._step_times.append(item.t_s)
                elif kind == "step_state":
                    write(TOPIC_STEP_STATE, item, self._step_times[-1] if self._step_times else 0.0)
                elif kind == "obs":
                    write(TOPIC_OBSERVATION, item.to_json(), item.t_s)
                    self._observation_times.append(observation_stamp(item.t_s, item.observation))
                elif kind == "camera":
                    with self._camera_lock:
                        self._camera_pending -= 1
                    write_camera(*item)
                elif kind == "close":
                    if self._step_times:
                        self.integrity = measure_integrity(self._step_times, self._observation_times,
                                                           self.info.nominal_rate_hz)
                        dropped = self.camera_dropped()
                        for name, count in dropped.items():
                            self._camera_tracks.setdefault(name, CameraTrack(name)).dropped = count
                        if self._camera_tracks:
                            self.integrity = replace(self.integrity, cameras=tuple(
                                measure_camera(track, self._step_times) for track in self._camera_tracks.values()))
                        write(TOPIC_INTEGRITY, self.integrity.to_json(), self._step_times[-1])
                    writer.finish()
                    self._file.flush()
                    self._fsync()
                    break
                if time.monotonic() - last_flush >= self.flush_interval_s:
                    self._file.flush()
                    last_flush = time.monotonic()
        except OSError as exc:
            self._fail(exc)
        except Exception as exc:  # the recording must end with a message, not a dead thread
            self._fail(exc)
        finally:
            try:
                self._file.close()
            except OSError:
                pass
            self._closed.set()

    def _fsync(self) -> None:
        try:
            os.fsync(self._file.fileno())
        except (OSError, AttributeError, ValueError):
            pass  # not a real file (tests) or a file system without fsync

    def _fail(self, exc: BaseException) -> None:
        what = out_of_room(exc)
        if what is not None:
            message = (f"{what} while writing {self.path.name} in {self.path.parent} "
                       f"({free_space_text(self.path.parent)}); recording stopped, what reached the disk is kept")
        else:
            message = f"cannot write {self.path.name}: {exc}; recording stopped, {self.steps_written} steps kept"
        self._error = message
        self.failure = exc
        if self._on_error is not None:
            try:
                self._on_error(message)
            except Exception:
                pass


def write_demonstration(path: Path, demo: Demonstration) -> Path:
    """Write a whole demonstration at once (conversions, generated episodes); never overwrites.
    A write the file system refused raises its OSError (ENOSPC, EFBIG: the caller says what to do)."""
    writer = DemoWriter(path, demo.info)
    for record in demo.observations:
        writer.add_observation(record)
    for step in demo.steps:
        writer.add_step(step)
    error = writer.close()
    if isinstance(writer.failure, OSError):
        raise writer.failure
    if error:
        raise DemoFileError(error)
    return Path(path)


# -- reading ------------------------------------------------------------------------------
def read_demonstration(path: Path) -> Demonstration:
    """Read a demonstration, recovering files that end without a summary or are damaged.

    Records are read from the start until the first damage; what came before is kept.
    Raises DemoFileError when nothing usable is left (foreign, empty, damaged header).
    """
    from mcap.exceptions import EndOfFile
    from mcap.records import Channel, DataEnd, Footer, Header, Message
    from mcap.stream_reader import StreamReader

    path = Path(path)
    label = path.name
    try:
        size = path.stat().st_size
        f = path.open("rb")
    except FileNotFoundError:
        raise DemoFileError(f"{label}: no such file") from None
    except OSError as exc:
        raise DemoFileError(f"{label}: cannot open ({exc.strerror or exc})") from None
    with f:
        head = f.read(len(_MAGIC))
        if head != _MAGIC:
            raise DemoFileError(f"{label}: not a demonstration file (handteach demonstrations are MCAP files; "
                                "this is not an MCAP file)")
        f.seek(0)
        info: DemoInfo | None = None
        demo: Demonstration | None = None
        topics: dict[int, str] = {}
        seqs = dict.fromkeys(_TOPICS, 0)
        cameras: dict[int, _CameraChannel] = {}
        complete = False
        damage: str | None = None
        header_seen = False
        try:
            for record in StreamReader(f, record_size_limit=max(size, 1)).records:
                if isinstance(record, Header):
                    if record.profile != MCAP_PROFILE:
                        raise _ForeignFileError(record.profile)
                    header_seen = True
                elif not header_seen:
                    raise ValueError("file does not start with an MCAP header")
                elif isinstance(record, Channel):
                    if record.topic in _TOPICS:
                        topics[record.id] = record.topic
                    elif camera_of_topic(record.topic) is not None:
                        cameras[record.id] = _CameraChannel.of(record)
                elif isinstance(record, Message) and record.channel_id in cameras:
                    if demo is None:
                        raise ValueError("a camera frame before the recording's info")
                    camera = cameras[record.channel_id]
                    t_s = camera.frame_time_s(record)
                    track = demo.cameras.setdefault(camera.track.name, camera.track)
                    track.times_s.append(t_s)
                elif isinstance(record, Message):
                    topic = topics.get(record.channel_id)
                    if topic is None:
                        raise ValueError(f"message on unknown channel {record.channel_id}")
                    body = decode_message(record.data, seqs[topic])
                    seqs[topic] += 1
                    if topic == TOPIC_INFO:
                        if info is not None:
                            raise ValueError("second info record")
                        if body.get("format_version") != FORMAT_VERSION:
                            raise _ForeignFileError(f"handteach format {body.get('format_version')}")
                        info = DemoInfo.from_json(body)
                        demo = Demonstration(info)
                    elif demo is None:
                        raise ValueError("data before the recording's info")
                    elif topic == TOPIC_STEP:
                        demo.append(DemoStep.from_json(body))
                    elif topic == TOPIC_INTEGRITY:
                        demo.saved_integrity = body
                    elif topic == TOPIC_STEP_STATE:
                        _merge_step_state(demo, body)
                    else:
                        demo.observations.append(RecordedObservation.from_json(body))
                elif isinstance(record, DataEnd):
                    complete = True      # the summary after it is not needed
                    break
                elif isinstance(record, Footer):
                    complete = True
                    break
        except _ForeignFileError as exc:
            raise DemoFileError(f"{label}: not a handteach demonstration (MCAP profile '{exc}')") from None
        except EndOfFile:
            damage = _NO_SUMMARY
        except Exception as exc:  # damaged bytes can fail anywhere in the parser
            damage = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    if not header_seen or info is None or demo is None:
        raise DemoFileError(f"{label}: damaged before its recording info ({damage or 'no info record'})")
    if not demo.steps:
        why = f"damaged before the first step ({damage})" if damage else "holds no steps"
        raise DemoFileError(f"{label}: {why}")
    if not complete:
        demo.recovered = True
        demo.damage = damage or _NO_SUMMARY
    if demo.saved_integrity:
        for camera_json in demo.saved_integrity.get("cameras") or ():
            known = demo.cameras.get(str(camera_json.get("name")))
            if known is not None:
                known.dropped = int(camera_json.get("dropped", 0))
    demo.source_path = path
    return demo


class _CameraChannel:
    """A camera's channel while reading: its track, and the checks on each frame."""

    def __init__(self, track: CameraTrack, epoch_ns: int) -> None:
        self.track = track
        self.epoch_ns = epoch_ns
        self.sequence = 0

    @classmethod
    def of(cls, channel: Any) -> _CameraChannel:
        meta = channel.metadata or {}
        name = camera_of_topic(channel.topic) or "camera"
        try:
            rate = float(meta["nominal_rate_hz"]) if meta.get("nominal_rate_hz") else None
            track = CameraTrack(name, str(meta.get("frame_id", "")), int(meta.get("width_px", 0)),
                                int(meta.get("height_px", 0)), rate)
            return cls(track, int(meta["epoch_ns"]))
        except (KeyError, ValueError):
            raise ValueError(f"camera channel {channel.topic} without its metadata") from None

    def frame_time_s(self, message: Any) -> float:
        """The frame's time on the recording's clock; raises ValueError for a missing or damaged frame."""
        if message.sequence != self.sequence:
            raise ValueError(f"camera {self.track.name}: frame {self.sequence} is missing")
        decode_compressed_image(message.data)
        self.sequence += 1
        return (message.log_time - self.epoch_ns) / 1e9


@dataclass(frozen=True)
class RecordedCameraFrame:
    t_s: float           # capture time on the recording's clock [s]
    frame_id: str
    jpeg: bytes


def read_camera_frames(path: Path, camera: str) -> Iterator[RecordedCameraFrame]:
    """A camera's frames in the order recorded, read from the file as they are needed.

    Stops at the first damage (as ``read_demonstration`` does) or at the end; a file with no
    such camera yields nothing.
    """
    from mcap.exceptions import EndOfFile
    from mcap.records import Channel, DataEnd, Footer, Message
    from mcap.stream_reader import StreamReader

    path = Path(path)
    try:
        size = path.stat().st_size
        f = path.open("rb")
    except OSError as exc:
        raise DemoFileError(f"{path.name}: cannot open ({exc.strerror or exc})") from None
    with f:
        channel: _CameraChannel | None = None
        channel_id: int | None = None
        try:
            for record in StreamReader(f, record_size_limit=max(size, 1)).records:
                if isinstance(record, Channel) and camera_of_topic(record.topic) == camera:
                    channel, channel_id = _CameraChannel.of(record), record.id
                elif isinstance(record, Message) and channel is not None and record.channel_id == channel_id:
                    if record.sequence != channel.sequence:
                        return
                    try:
                        image = decode_compressed_image(record.data)
                    except ValueError:
                        return
                    channel.sequence += 1
                    yield RecordedCameraFrame((record.log_time - channel.epoch_ns) / 1e9, image.frame_id, image.data)
                elif isinstance(record, DataEnd | Footer):
                    return
        except EndOfFile:
            return
        except Exception:   # damaged bytes: the frames before them were given
            return


def _merge_step_state(demo: Demonstration, body: dict[str, Any]) -> None:
    index = body.get("step")
    if not isinstance(index, int) or not 0 <= index < len(demo.steps):
        raise ValueError(f"a step state for step {index!r}, which the file does not hold")
    state = body.get("state_s")
    if state is not None and not (isinstance(state, int | float) and state >= 0):
        raise ValueError(f"a step state of {state!r} s")
    demo.steps[index] = demo.steps[index].with_state_seen(None if state is None else float(state),
                                                          None if state is not None else str(body.get("unseen")))


_NO_SUMMARY = "the file ends without a summary (the recording was interrupted)"


class _ForeignFileError(Exception):
    pass


# -- the library ----------------------------------------------------------------------------
@dataclass(frozen=True)
class DemoEntry:
    """One file in the library, as the list shows it."""

    name: str
    path: Path
    size_bytes: int
    steps: int | None                 # None: unreadable (see error)
    duration_s: float | None
    robot: str | None
    created_utc: str | None
    recovered: bool = False
    error: str | None = None
    modality: str | None = None       # camera, vr or demo ("" for a recording that did not say)
    review: EpisodeReview = EpisodeReview()
    integrity: RecordingIntegrity | None = None

    @property
    def flags(self) -> list[str]:
        """What the list warns about: a rate off its nominal one, clock jumps."""
        return self.integrity.warnings() if self.integrity is not None else []

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "path": str(self.path), "size_bytes": self.size_bytes, "steps": self.steps,
                "duration_s": self.duration_s, "robot": self.robot, "created_utc": self.created_utc,
                "recovered": self.recovered, "error": self.error, "modality": self.modality,
                "tag": self.review.tag, "trim_s": list(self.review.trim_s) if self.review.trim_s else None,
                "note": self.review.note, "integrity": self.integrity.to_json() if self.integrity else None,
                "flags": self.flags}


class DemoLibrary:
    """The folder of demonstration files: list, load, rename, delete; names are file stems."""

    def __init__(self, folder: Path | None = None) -> None:
        self.folder = Path(folder) if folder is not None else default_library_dir()

    @staticmethod
    def check_name(name: str) -> str:
        name = name.removesuffix(SUFFIX)
        if not _NAME_RE.match(name) or name in (".", ".."):
            raise DemoFileError(
                f"'{name}' is not a usable name (letters, digits, space . _ + -; at most 100 characters)")
        return name

    def path_of(self, name: str) -> Path:
        return self.folder / f"{self.check_name(name)}{SUFFIX}"

    def resolve(self, name_or_path: str | Path) -> Path:
        """A library name, or a path to any file."""
        candidate = Path(name_or_path)
        # a path (an existing file of any kind, or one with a folder in it) is read as it is:
        # a text file is then "not a demonstration", not a bad name
        if candidate.is_file() or len(candidate.parts) > 1:
            return candidate
        return self.path_of(str(name_or_path))

    def names(self) -> list[str]:
        if not self.folder.is_dir():
            return []
        return sorted(p.stem for p in self.folder.glob(f"*{SUFFIX}") if p.is_file())

    def entries(self) -> list[DemoEntry]:
        return [self.entry(name) for name in self.names()]

    def entry(self, name: str) -> DemoEntry:
        path = self.path_of(name)
        try:
            size = path.stat().st_size
        except OSError:
            raise DemoFileError(f"no demonstration named '{name}' in {self.folder}") from None
        try:
            review = read_review(path)
        except ReviewError as exc:
            return DemoEntry(path.stem, path, size, None, None, None, None, error=str(exc))
        try:
            demo = read_demonstration(path)
        except DemoFileError as exc:
            return DemoEntry(path.stem, path, size, None, None, None, None, error=str(exc), review=review)
        return DemoEntry(path.stem, path, size, len(demo.steps), demo.duration_s, demo.info.robot,
                         demo.info.created_utc, demo.recovered, demo.damage if demo.recovered else None,
                         demo.info.modality, review, demo.integrity())

    def load(self, name_or_path: str | Path) -> Demonstration:
        """The recording exactly as made (no trim)."""
        path = self.resolve(name_or_path)
        if not path.exists():
            raise DemoFileError(f"no demonstration '{name_or_path}' (library: {self.folder})")
        return read_demonstration(path)

    # -- review: tag, trim, note, replay log (beside the file, never in it) ---------------
    def review(self, name_or_path: str | Path) -> EpisodeReview:
        path = self._existing(name_or_path)
        try:
            return read_review(path)
        except ReviewError as exc:
            raise DemoFileError(str(exc)) from None

    def load_reviewed(self, name_or_path: str | Path) -> tuple[Demonstration, EpisodeReview]:
        """The recording with its trim applied, and its review (replay and export take this)."""
        demo = self.load(name_or_path)
        review = self.review(name_or_path)
        return demo.trimmed(review.trim_s), review

    def _existing(self, name_or_path: str | Path) -> Path:
        path = self.resolve(name_or_path)
        if not path.is_file():
            raise DemoFileError(f"no demonstration '{name_or_path}' (library: {self.folder})")
        return path

    def _update_review(self, name_or_path: str | Path, change: Callable[[EpisodeReview], EpisodeReview]
                       ) -> EpisodeReview:
        path = self._existing(name_or_path)
        try:
            review = change(read_review(path))
        except ReviewError as exc:
            raise DemoFileError(str(exc)) from None
        try:
            write_review(path, review)
        except OSError as exc:
            raise DemoFileError(f"cannot save the review of {path.stem}: {exc.strerror or exc}") from None
        return review

    def set_tag(self, name_or_path: str | Path, tag: str | None) -> EpisodeReview:
        return self._update_review(name_or_path, lambda r: r.with_tag(tag))

    def set_note(self, name_or_path: str | Path, note: str) -> EpisodeReview:
        return self._update_review(name_or_path, lambda r: r.with_note(note))

    def set_trim(self, name_or_path: str | Path, start_s: float | None, end_s: float | None) -> EpisodeReview:
        """Keep [start, end] s (since the first step); None for either end: the recording's own."""
        duration = self.load(name_or_path).duration_s
        start = 0.0 if start_s is None else float(start_s)
        end = duration if end_s is None else float(end_s)
        return self._update_review(name_or_path, lambda r: r.with_trim(start, end, duration))

    def clear_trim(self, name_or_path: str | Path) -> EpisodeReview:
        from dataclasses import replace

        return self._update_review(name_or_path, lambda r: replace(r, trim_s=None))

    def record_replay(self, name_or_path: str | Path, record: dict[str, Any]) -> EpisodeReview:
        """Log a replay's outcome (a drift stop and its reason) beside the recording."""
        return self._update_review(name_or_path, lambda r: r.with_replay({"utc": now_utc_iso(), **record}))

    @property
    def deleted_folder(self) -> Path:
        return self.folder / ".deleted"

    def delete_last(self) -> str:
        """Move the newest recording (and its review) to the .deleted folder; returns its name."""
        candidates = [p for p in self.folder.glob(f"*{SUFFIX}") if p.is_file()] if self.folder.is_dir() else []
        if not candidates:
            raise DemoFileError(f"no demonstrations in {self.folder}")
        newest = max(candidates, key=lambda p: (p.stat().st_mtime_ns, p.name))
        self.deleted_folder.mkdir(parents=True, exist_ok=True)
        for source in (newest, review_path(newest)):
            if source.exists():
                target = self.deleted_folder / source.name
                n = 2
                while target.exists():
                    target = self.deleted_folder / f"{source.stem}-{n}{''.join(source.suffixes[-1:])}"
                    n += 1
                source.rename(target)
        return newest.stem

    def new_path(self, stem: str | None = None) -> Path:
        """A path that does not exist yet: the given stem, or a time stamp, with -2, -3 ... if taken."""
        base = self.check_name(stem) if stem else "demo-" + dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        candidate = self.folder / f"{base}{SUFFIX}"
        n = 2
        while candidate.exists():
            candidate = self.folder / f"{base}-{n}{SUFFIX}"
            n += 1
        return candidate

    def create_writer(self, info: DemoInfo, stem: str | None = None, **options: Any) -> DemoWriter:
        self.folder.mkdir(parents=True, exist_ok=True)
        for _ in range(100):
            path = self.new_path(stem)
            try:
                return DemoWriter(path, info, **options)
            except FileExistsError:
                continue  # taken between the check and the exclusive create
        raise DemoFileError(f"cannot find a free file name in {self.folder}")

    def rename(self, old: str, new: str) -> Path:
        source = self.path_of(old)
        target = self.path_of(new)
        if not source.is_file():
            raise DemoFileError(f"no demonstration named '{old}' in {self.folder}")
        if target.exists():
            raise DemoFileError(f"a demonstration named '{self.check_name(new)}' exists already; not overwritten")
        try:
            os.link(source, target)   # fails if the target appeared meanwhile: never clobbers
            source.unlink()
        except FileExistsError:
            raise DemoFileError(f"a demonstration named '{self.check_name(new)}' exists already") from None
        except OSError:
            source.rename(target)     # file systems without hard links
        if review_path(source).exists():
            review_path(source).rename(review_path(target))
        return target

    def delete(self, name: str) -> None:
        path = self.path_of(name)
        if not path.is_file():
            raise DemoFileError(f"no demonstration named '{name}' in {self.folder}")
        path.unlink()
        review_path(path).unlink(missing_ok=True)


def now_utc_iso() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
