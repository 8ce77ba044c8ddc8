"""The workspace camera in a recording: the MCAP holds every frame as Foxglove's CompressedImage,
the export puts them into the data set's video, a killed recording keeps its frames, and a
camera that pauses leaves a reported gap, not a stopped recording."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from handteach.cli import main
from handteach.devices.cameras import CameraImage, CameraSource, parse_camera_spec, parse_camera_specs
from handteach.devices.cameras.capture import CameraCapture, decode_jpeg
from handteach.devices.cameras.opencv_camera import VideoFileCamera
from handteach.teach.camera_record import camera_topic
from handteach.teach.demonstration import DemoInfo, DemoStep
from handteach.teach.store import DemoWriter, read_camera_frames, read_demonstration

VIDEO = "mediapipe_samples_hand.mp4"     # 202 frames at 25 fps


def _video_frames(path: Path) -> list[np.ndarray]:
    capture = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, image = capture.read()
        if not ok:
            break
        frames.append(image)
    capture.release()
    return frames


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(float) - b.astype(float)) ** 2))
    return 99.0 if mse == 0 else 10 * np.log10(255.0 ** 2 / mse)


def _mcap_camera_messages(path: Path, name: str) -> list[tuple[int, object]]:
    """The camera's messages as any MCAP reader sees them, decoded with the schema in the file."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    from mcap.reader import make_reader

    with path.open("rb") as f:
        reader = make_reader(f)
        out = []
        classes: dict[int, object] = {}
        for schema, channel, message in reader.iter_messages(topics=[camera_topic(name)]):
            assert schema is not None and schema.name == "foxglove.CompressedImage" and schema.encoding == "protobuf"
            assert channel.message_encoding == "protobuf"
            if schema.id not in classes:
                pool = descriptor_pool.DescriptorPool()
                for proto in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
                    pool.Add(proto)
                classes[schema.id] = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
            decoded = classes[schema.id]()  # type: ignore[operator]
            decoded.ParseFromString(message.data)
            out.append((message.log_time, decoded))
    return out


def test_camera_specs_parse_and_refuse_by_name() -> None:
    assert parse_camera_spec("webcam:1").kind == "webcam"
    assert parse_camera_spec("wrist=ros:/wrist/image_raw").name == "wrist"
    assert parse_camera_spec("sim").target == "" and parse_camera_spec("sim:top").target == "top"
    assert parse_camera_spec("clip.mp4") .kind == "file"
    for bad in ("webcam:x", "ros:camera", "Big=webcam:0", "nothing"):
        with pytest.raises(ValueError, match="workspace camera"):
            parse_camera_spec(bad)
    with pytest.raises(ValueError, match="two workspace cameras are named 'workspace'"):
        parse_camera_specs(["webcam:0", "clip.mp4"])


def test_record_with_a_video_as_workspace_camera_then_export(tmp_path: Path, shared_data: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    import av

    video = shared_data / VIDEO
    out = tmp_path / "demo.mcap"
    assert main(["record", "--source", "demo", "--device", "sim", "--duration", "7", "--out", str(out),
                 "--workspace-camera", str(video), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    figures = summary["cameras"]["workspace"]
    assert figures["error"] is None
    demo = read_demonstration(out)
    track = demo.cameras["workspace"]
    # the file's frames, from the first step on (the video started with the command)
    assert track.frames == figures["recorded"] >= 120, figures
    source = _video_frames(video)
    messages = _mcap_camera_messages(out, "workspace")
    assert len(messages) == track.frames
    log_times = [t for t, _ in messages]
    assert log_times == sorted(log_times)
    recorded = [decode_jpeg(m.data) for _, m in messages]   # type: ignore[attr-defined]
    assert all(m.format == "jpeg" and m.frame_id == "workspace_optical" for _, m in messages)  # type: ignore[attr-defined]
    stamps = np.array([m.timestamp.seconds * 1e9 + m.timestamp.nanos for _, m in messages])  # type: ignore[attr-defined]
    assert np.allclose(stamps, log_times, atol=1.0)
    # in order and none missing: recorded frame j is video frame offset + j
    offset = int(np.argmax([_psnr(recorded[0], frame) for frame in source[:60]]))
    assert offset + len(recorded) <= len(source)
    psnrs = [_psnr(image, source[offset + j]) for j, image in enumerate(recorded)]
    assert min(psnrs) > 30.0, f"a recorded frame differs from the video's: {min(psnrs):.1f} dB"
    # capture times at the file's 25 fps
    assert np.allclose(np.diff(track.times_s), 1 / 25, atol=2e-3)
    integrity = demo.integrity().cameras[0]
    assert integrity.gaps == 0 and integrity.dropped == 0 and abs(integrity.measured_rate_hz - 25.0) < 0.5

    dataset = tmp_path / "dataset"
    assert main(["export", str(out), "--out", str(dataset), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    key = "observation.images.workspace"
    assert result["videos"] == [key]
    pairing = result["resampling"][0]["cameras"][key]
    assert pairing["max_pairing_s"] <= 0.5 / 25 + 1e-3      # the nearest of 25 fps frames
    info = json.loads((dataset / "meta" / "info.json").read_text())
    assert info["features"][key]["shape"] == [track.height_px, track.width_px, 3]
    assert info["features"][key]["info"]["video.codec"] == "h264"
    stats = json.loads((dataset / "meta" / "stats.json").read_text())
    assert np.asarray(stats[key]["mean"]).shape == (3, 1, 1)
    with av.open(str(next((dataset / "videos" / key).rglob("*.mp4")))) as container:
        decoded = [(frame.pts * frame.time_base, frame.to_ndarray(format="bgr24"))
                   for frame in container.decode(video=0)]
    assert len(decoded) == result["frames"]
    t_first = demo.steps[0].t_s
    times = np.asarray(track.times_s)
    for k in range(0, len(decoded), 7):
        t, image = decoded[k]
        assert abs(float(t) - k / 30) < 1e-6
        nearest = int(np.argmin(np.abs(times - (t_first + k / 30))))
        assert _psnr(image, recorded[nearest]) > 28.0, k


def test_sigkill_keeps_the_camera_frames_written(tmp_path: Path, shared_data: Path) -> None:
    out = tmp_path / "killed.mcap"
    child = subprocess.Popen(
        [sys.executable, "-m", "handteach.cli", "record", "--source", "demo", "--device", "null",
         "--duration", "60", "--out", str(out), "--workspace-camera", str(shared_data / VIDEO)],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        assert child.stdout is not None
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            line = child.stdout.readline()
            if not line or ("recording t=" in line and float(line.split("t=")[1].split()[0]) >= 4.0):
                break
        os.kill(child.pid, signal.SIGKILL)
        child.wait(10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(10)
    demo = read_demonstration(out)
    assert demo.recovered
    track = demo.cameras["workspace"]
    assert track.frames >= 50, track.frames
    frames = list(read_camera_frames(out, "workspace"))
    assert len(frames) == track.frames
    assert all(decode_jpeg(f.jpeg).shape[2] == 3 for f in frames)
    assert [f.t_s for f in frames] == sorted(f.t_s for f in frames)
    # frames reach as far as the steps, within the last flush
    assert track.times_s[-1] > demo.steps[-1].t_s - 0.5


class _PausingCamera(CameraSource):
    """A real video file that goes quiet for a while in the middle, as an unplugged camera would."""

    def __init__(self, path: Path, quiet_from_s: float, quiet_for_s: float) -> None:
        self.inner = VideoFileCamera(path)
        self.label, self.frame_id = "pausing video", "video_optical"
        self.quiet_from_s, self.quiet_for_s = quiet_from_s, quiet_for_s
        self._started = 0.0
        self._closed = threading.Event()

    def open(self) -> None:
        self.inner.open()
        self.rate_hz = self.inner.rate_hz
        self._started = time.monotonic()

    def read(self, timeout_s: float) -> CameraImage | None:
        elapsed = time.monotonic() - self._started
        if self.quiet_from_s <= elapsed < self.quiet_from_s + self.quiet_for_s:
            self.inner.read(timeout_s)      # the frames of the pause are lost, as from a camera that hung
            return None
        return self.inner.read(timeout_s)

    def close(self) -> None:
        self._closed.set()
        self.inner.close()


def test_a_camera_that_stops_leaves_a_gap_and_the_recording_goes_on(tmp_path: Path, shared_data: Path) -> None:
    info = DemoInfo("px100", ("waist", "shoulder", "elbow", "wrist_angle"), "test", "2026-01-01T00:00:00Z")
    writer = DemoWriter(tmp_path / "gap.mcap", info)
    capture = CameraCapture(_PausingCamera(shared_data / VIDEO, quiet_from_s=2.0, quiet_for_s=1.5), "workspace")
    t0 = time.monotonic()
    capture.add_sink(lambda frame: writer.add_camera_frame(frame.capture_time_s - t0, frame, 25.0))
    capture.start()
    step = 0
    while time.monotonic() - t0 < 6.0:       # the steps go on through the camera's pause
        writer.add_step(DemoStep(time.monotonic() - t0, np.zeros(4), False))
        step += 1
        time.sleep(1 / 30)
    capture.stop()
    assert writer.close() is None
    assert len(capture.stats.gaps) == 1 and 1.2 < capture.stats.gaps[0][1] - capture.stats.gaps[0][0] < 2.0
    demo = read_demonstration(tmp_path / "gap.mcap")
    assert len(demo.steps) == step and not demo.recovered
    camera = demo.integrity().cameras[0]
    assert camera.gaps == 1 and 1.2 < camera.longest_gap_s < 2.0 and 1.5 < camera.gap_at_s < 2.5
    assert any("1 gap(s)" in warning for warning in demo.integrity().warnings())
    # the export pairs frames only within its bound: this gap is refused, by name, with where it is
    assert main(["export", str(tmp_path / "gap.mcap"), "--out", str(tmp_path / "ds")]) == 2


def test_a_slow_disk_drops_camera_frames_and_counts_them(tmp_path: Path) -> None:
    class SlowFile(io.FileIO):
        def write(self, data: bytes) -> int:  # type: ignore[override]
            time.sleep(0.02)
            return super().write(data)

    info = DemoInfo("px100", ("waist", "shoulder", "elbow", "wrist_angle"), "test", "2026-01-01T00:00:00Z")
    writer = DemoWriter(tmp_path / "slow.mcap", info, open_file=lambda p: SlowFile(p, "xb"), max_camera_backlog=5)
    from handteach.devices.cameras import CameraFrame
    from handteach.devices.cameras.capture import encode_jpeg

    jpeg = encode_jpeg(np.full((48, 64, 3), 128, np.uint8))
    writer.add_step(DemoStep(0.0, np.zeros(4), False))
    kept = sum(writer.add_camera_frame(i / 30, CameraFrame("workspace", i, i / 30, "f", 64, 48, jpeg), 30.0)
               for i in range(100))
    writer.add_step(DemoStep(4.0, np.zeros(4), False))
    assert writer.close(timeout_s=30) is None
    demo = read_demonstration(tmp_path / "slow.mcap")
    assert demo.cameras["workspace"].frames == kept < 100
    assert demo.integrity().cameras[0].dropped == 100 - kept


def test_a_set_mixing_recordings_with_and_without_a_camera(tmp_path: Path, shared_data: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    with_camera, without = tmp_path / "with.mcap", tmp_path / "without.mcap"
    assert main(["record", "--source", "demo", "--device", "sim", "--duration", "5", "--out", str(with_camera),
                 "--workspace-camera", str(shared_data / VIDEO)]) == 0
    assert main(["record", "--source", "demo", "--device", "sim", "--duration", "5", "--out", str(without)]) == 0
    capsys.readouterr()
    assert main(["export", str(with_camera), str(without), "--out", str(tmp_path / "refused")]) == 2
    refusal = capsys.readouterr().out
    assert str(without) in refusal and "'workspace' camera" in refusal and "--camera scene" in refusal
    assert not (tmp_path / "refused").exists()
    # --camera scene fills the missing view from the simulator, at the recorded camera's size
    assert main(["export", str(with_camera), str(without), "--out", str(tmp_path / "ds"), "--camera", "scene",
                 "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["videos"] == ["observation.images.workspace"]
    assert any("rendered from the simulator" in note and str(without) in note for note in result["notes"])
    import av

    with av.open(str(next((tmp_path / "ds" / "videos").rglob("*.mp4")))) as container:
        stream = container.streams.video[0]
        count = sum(1 for _ in container.decode(video=0))
        assert (stream.width, stream.height) == tuple(read_demonstration(with_camera).cameras["workspace"].size_px)
    assert count == result["frames"]


def test_a_trimmed_recording_exports_the_camera_frames_of_its_kept_part(shared_data: Path, tmp_path: Path,
                                                                        capsys: pytest.CaptureFixture[str]) -> None:
    import av

    assert main(["record", "--source", "demo", "--device", "null", "--duration", "6", "--json",
                 "--workspace-camera", str(shared_data / VIDEO)]) == 0
    path = Path(json.loads(capsys.readouterr().out)["file"])
    name = path.stem
    assert main(["demos", "trim", name, "--start", "1.5", "--end", "4"]) == 0
    capsys.readouterr()
    assert main(["export", name, "--out", str(tmp_path / "ds"), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    demo = read_demonstration(path)
    recorded = [decode_jpeg(f.jpeg) for f in read_camera_frames(path, "workspace")]
    times = np.asarray(demo.cameras["workspace"].times_s)
    t_start = demo.steps[0].t_s + 1.5
    kept_first = min(s.t_s for s in demo.steps if s.t_s >= t_start - 1e-9)
    with av.open(str(next((tmp_path / "ds" / "videos").rglob("*.mp4")))) as container:
        decoded = [frame.to_ndarray(format="bgr24") for frame in container.decode(video=0)]
    assert len(decoded) == result["frames"] and 60 <= len(decoded) <= 80
    for k in (0, len(decoded) // 2, len(decoded) - 1):
        nearest = int(np.argmin(np.abs(times - (kept_first + k / 30))))
        assert _psnr(decoded[k], recorded[nearest]) > 28.0, k
