"""A workspace camera on a ROS image topic: RosCameraSource through the ROS agent's camera role.

The publishers are small rospy scripts under the system's ROS Python, as a camera driver would
be. Raw images carry a known pattern that changes every frame, with the frame's number in its
first four bytes; compressed ones are JPEGs and PNGs made here, published in turn.
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import textwrap
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
from ros_helpers import free_port

from handteach.devices.cameras.base import CameraError
from handteach.devices.cameras.capture import CameraCapture, decode_jpeg
from handteach.devices.cameras.ros_camera import RosCameraImage, RosCameraSource, ros_camera_source

pytestmark = pytest.mark.timeout(90)
ROS_PYTHON = "/usr/bin/python3"
PERIOD = 251   # the pattern's period [bytes]: a prime, so rows and channels differ
STEP_PER_FRAME = 7

# Publishes frames at rate_hz until killed (or `count` frames); prints "up" once its publisher exists.
PUBLISHER = textwrap.dedent("""
    import json, struct, sys
    import rospy
    spec = json.loads(sys.argv[1])
    rospy.init_node("fake_camera", anonymous=True, disable_signals=True)
    kind = spec["kind"]
    if kind == "string":
        from std_msgs.msg import String
        pub = rospy.Publisher(spec["topic"], String, queue_size=1)
    elif kind == "compressed":
        from sensor_msgs.msg import CompressedImage
        pub = rospy.Publisher(spec["topic"], CompressedImage, queue_size=1)
        blobs = []
        with open(spec["blobs"], "rb") as f:
            data = f.read()
        i = 0
        while i < len(data):
            (n,) = struct.unpack(">I", data[i:i + 4])
            blobs.append(data[i + 4:i + 4 + n])
            i += 4 + n
    else:
        from sensor_msgs.msg import Image
        pub = rospy.Publisher(spec["topic"], Image, queue_size=1)
        w, h, step = spec["width"], spec["height"], spec["step"]
        size = step * h
        base = bytes(i % 251 for i in range(size + 251))
    print("up", flush=True)
    rate = rospy.Rate(spec["rate_hz"])
    k = 0
    while spec.get("count") is None or k < spec["count"]:
        if kind == "string":
            pub.publish(String("not an image"))
        elif kind == "compressed":
            msg = CompressedImage(format=spec["format"], data=blobs[k % len(blobs)])
            msg.header.stamp = rospy.Time.now()
            msg.header.frame_id = spec["frame_id"]
            pub.publish(msg)
        else:
            off = (7 * k) % 251
            msg = Image(height=h, width=w, encoding=spec["encoding"], is_bigendian=0, step=step,
                        data=struct.pack(">I", k) + base[off + 4:off + size])
            msg.header.stamp = rospy.Time.now()
            msg.header.frame_id = spec["frame_id"]
            pub.publish(msg)
        k += 1
        rate.sleep()
    print("done", k, flush=True)
    rospy.signal_shutdown("done")
""")


def expected_bytes(k: int, size: int) -> np.ndarray:
    """What the publisher puts in frame k's data: the pattern shifted by k, k in the first 4 bytes."""
    data = ((np.arange(size, dtype=np.int64) + (STEP_PER_FRAME * k) % PERIOD) % PERIOD).astype(np.uint8)
    data[:4] = np.frombuffer(struct.pack(">I", k), dtype=np.uint8)
    return data


def frame_number(image_bgr: np.ndarray, encoding: str) -> int:
    first = image_bgr.reshape(-1, 3)[:2]
    if encoding == "rgb8":   # the first 4 published bytes are R G B of pixel 0 and R of pixel 1
        raw = bytes([first[0, 2], first[0, 1], first[0, 0], first[1, 2]])
    else:                    # mono8: one byte a pixel, repeated in B, G and R
        raw = bytes(image_bgr[0, :4, 0])
    return int(struct.unpack(">I", raw)[0])


def _publish(master, spec: dict) -> subprocess.Popen[str]:   # type: ignore[no-untyped-def]
    env = {k: v for k, v in master.env.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    process = subprocess.Popen([ROS_PYTHON, "-c", PUBLISHER, json.dumps(spec)], env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    assert process.stdout is not None
    line = process.stdout.readline().strip()
    if line != "up":
        process.kill()
        raise RuntimeError(f"the publisher did not start: {line!r} {process.communicate(timeout=10)[1][-2000:]}")
    return process


def _stop(process: subprocess.Popen[str]) -> None:
    if process.poll() is None:
        process.kill()
    process.wait(timeout=10)


def _image_spec(topic: str, encoding: str = "rgb8", width: int = 640, height: int = 480, pad: int = 0,
                rate_hz: float = 30.0, count: int | None = None) -> dict:
    channels = {"rgb8": 3, "mono8": 1, "mono16": 2}[encoding]
    return {"kind": "image", "topic": topic, "encoding": encoding, "width": width, "height": height,
            "step": width * channels + pad, "rate_hz": rate_hz, "count": count, "frame_id": "workspace_optical"}


def _cpu_s(pid: int) -> float:
    """A process's user + system CPU time so far [s]."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    status = Path(f"/proc/{pid}/status")
    return status.exists() and "zombie" in status.read_text()


@pytest.fixture
def publishers(ros_master) -> Iterator[Callable[[dict], subprocess.Popen[str]]]:   # type: ignore[no-untyped-def]
    started: list[subprocess.Popen[str]] = []

    def start(spec: dict) -> subprocess.Popen[str]:
        process = _publish(ros_master, spec)
        started.append(process)
        return process

    yield start
    for process in started:
        _stop(process)


@pytest.fixture
def sources(ros_master) -> Iterator[Callable[..., RosCameraSource]]:   # type: ignore[no-untyped-def]
    made: list[RosCameraSource] = []

    def make(topic: str, **options: object) -> RosCameraSource:
        source = ros_camera_source(topic, master_uri=ros_master.uri, python=ROS_PYTHON, **options)  # type: ignore[arg-type]
        made.append(source)
        return source

    yield make
    for source in made:
        source.close()


def _read_for(source: RosCameraSource, seconds: float) -> list[RosCameraImage]:
    images = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        image = source.read(0.5)
        if image is not None:
            images.append(image)
    return images


# -- raw images -----------------------------------------------------------------------------------
def test_rgb8_frames_arrive_whole_in_order_at_the_published_rate(sources, publishers) -> None:  # type: ignore[no-untyped-def]
    publisher = publishers(_image_spec("/camera/color/image_raw"))
    source = sources("/camera/color/image_raw")
    source.open()
    assert source.topic_type == "sensor_msgs/Image"
    assert source.read(5.0) is not None          # the subscription is connected
    agent_cpu0, publisher_cpu0 = _cpu_s(source.pid), _cpu_s(publisher.pid)   # type: ignore[arg-type]
    reader_cpu0, own_cpu0, wall0 = source.stats.reader_cpu_s, time.thread_time(), time.monotonic()
    images = _read_for(source, 5.0)
    wall_s = time.monotonic() - wall0
    agent_cpu = (_cpu_s(source.pid) - agent_cpu0) / wall_s      # type: ignore[arg-type]
    publisher_cpu = (_cpu_s(publisher.pid) - publisher_cpu0) / wall_s
    reader_cpu = (source.stats.reader_cpu_s - reader_cpu0) / wall_s
    convert_cpu = (time.thread_time() - own_cpu0) / wall_s

    numbers = [frame_number(image.image_bgr, "rgb8") for image in images]   # type: ignore[arg-type]
    assert numbers == sorted(numbers) and len(set(numbers)) == len(numbers), "frames out of order"
    published = numbers[-1] - numbers[0] + 1
    published_hz = (published - 1) / (images[-1].header_stamp_s - images[0].header_stamp_s)
    received_hz = (len(images) - 1) / (images[-1].capture_time_s - images[0].capture_time_s)
    print(f"\n640x480 rgb8: published {published} frames at {published_hz:.1f} Hz, received {len(images)} at "
          f"{received_hz:.1f} Hz; dropped in agent {source.stats.dropped_in_agent}, here {source.stats.dropped_here}; "
          f"CPU of one core: agent {agent_cpu:.0%}, reader thread {reader_cpu:.0%}, "
          f"conversion (read) {convert_cpu:.0%}, publisher {publisher_cpu:.0%}")
    assert len(images) >= 0.95 * published
    assert received_hz == pytest.approx(published_hz, rel=0.1)
    assert 25.0 < published_hz < 35.0
    size = 640 * 480 * 3
    for image in images[::10] + images[-1:]:
        k = frame_number(image.image_bgr, "rgb8")   # type: ignore[arg-type]
        assert image.image_bgr is not None and image.image_bgr.shape == (480, 640, 3)
        np.testing.assert_array_equal(image.image_bgr[..., ::-1].reshape(-1), expected_bytes(k, size))
        assert image.frame_id == "workspace_optical" and image.encoding == "rgb8"
    # arrival on this process's clock: moments ago, not the publisher's wall-clock stamp
    last = images[-1]
    assert 0.0 <= time.monotonic() - last.capture_time_s < 2.0
    assert abs(last.header_stamp_s - time.time()) < 10.0
    assert agent_cpu < 0.6


def test_mono8_with_padded_rows_is_converted_and_mono16_refused_by_name(sources, publishers) -> None:  # type: ignore[no-untyped-def]
    publishers(_image_spec("/mono", "mono8", width=64, height=48, pad=5))
    publishers(_image_spec("/depthish", "mono16", width=64, height=48))
    mono = sources("/mono")
    mono.open()
    image = mono.read(5.0)
    assert image is not None and image.image_bgr is not None and image.image_bgr.shape == (48, 64, 3)
    k = frame_number(image.image_bgr, "mono8")
    published = expected_bytes(k, 48 * (64 + 5)).reshape(48, 64 + 5)[:, :64]
    for channel in range(3):
        np.testing.assert_array_equal(image.image_bgr[..., channel], published)
    deep = sources("/depthish")
    deep.open()
    with pytest.raises(CameraError, match="'mono16'.*rgb8, bgr8, mono8"):
        for _ in range(20):
            deep.read(0.5)


def test_a_slow_reader_gets_the_newest_frames_and_the_drops_are_counted(sources, publishers) -> None:  # type: ignore[no-untyped-def]
    publishers(_image_spec("/fast", width=320, height=240))
    source = sources("/fast", buffer_frames=2)
    source.open()
    assert source.read(5.0) is not None
    numbers = []
    for _ in range(8):
        time.sleep(0.3)     # the application falls behind: ~9 frames come in between reads
        image = source.read(1.0)
        assert image is not None
        numbers.append(frame_number(image.image_bgr, "rgb8"))   # type: ignore[arg-type]
    steps = np.diff(numbers)
    assert np.all(steps > 0)
    assert np.median(steps) >= 5, f"the reads did not get recent frames: {numbers}"
    stats = source.stats
    assert stats.dropped_here + stats.dropped_in_agent >= 30
    assert stats.received + stats.dropped_in_agent >= numbers[-1] - numbers[0]


# -- compressed images ----------------------------------------------------------------------------
def _pattern_image(k: int) -> np.ndarray:
    import cv2

    image = np.zeros((240, 320, 3), dtype=np.uint8)
    image[:, :, 0] = np.arange(320, dtype=np.uint8)[None, :]
    image[:, :, 1] = (np.arange(240, dtype=np.uint8) * 2)[:, None]
    image[:, :, 2] = (k * 40) % 256
    cv2.putText(image, f"{k:03d}", (40, 150), cv2.FONT_HERSHEY_SIMPLEX, 3.0, (255, 255, 255), 6)
    return image


def _write_blobs(path: Path, blobs: list[bytes]) -> None:
    path.write_bytes(b"".join(struct.pack(">I", len(blob)) + blob for blob in blobs))


def test_compressed_jpeg_passes_through_and_png_is_decoded(sources, publishers, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    import cv2

    images = [_pattern_image(k) for k in range(20)]
    jpegs = [bytes(cv2.imencode(".jpg", image, [int(cv2.IMWRITE_JPEG_QUALITY), 90])[1].tobytes()) for image in images]
    pngs = [bytes(cv2.imencode(".png", image)[1].tobytes()) for image in images]
    _write_blobs(tmp_path / "jpegs", jpegs)
    _write_blobs(tmp_path / "pngs", pngs)
    for name, blobs, fmt in (("jpeg", "jpegs", "rgb8; jpeg compressed bgr8"), ("png", "pngs", "png")):
        publishers({"kind": "compressed", "topic": f"/camera/{name}/compressed", "blobs": str(tmp_path / blobs),
                    "format": fmt, "rate_hz": 30.0, "frame_id": "workspace_optical"})
    jpeg_source, png_source = sources("/camera/jpeg/compressed"), sources("/camera/png/compressed")
    jpeg_source.open()
    png_source.open()
    assert jpeg_source.topic_type == png_source.topic_type == "sensor_msgs/CompressedImage"

    received = [image for image in _read_for(jpeg_source, 2.0)]
    assert len(received) >= 40
    indices = [jpegs.index(image.jpeg) for image in received]   # the very bytes published (ValueError if not)
    assert all(image.image_bgr is None and image.frame_id == "workspace_optical" for image in received)
    steps = np.diff(indices) % len(jpegs)
    assert np.all(steps >= 1) and np.sum(steps) <= len(received) + 3, f"out of order or gaps: {indices}"

    decoded = _read_for(png_source, 1.0)
    assert len(decoded) >= 20
    for image in decoded[:5]:
        assert image.image_bgr is not None
        matches = [k for k, original in enumerate(images) if np.array_equal(original, image.image_bgr)]
        assert len(matches) == 1     # lossless: exactly the pixels published


def test_the_capture_thread_gives_jpeg_frames(sources, publishers) -> None:  # type: ignore[no-untyped-def]
    publishers(_image_spec("/camera/capture", width=320, height=240))
    source = sources("/camera/capture")
    capture = CameraCapture(source, "workspace")
    frames = []
    capture.add_sink(frames.append)
    capture.start()
    try:
        deadline = time.monotonic() + 10.0
        while len(frames) < 30 and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        capture.stop()
    assert capture.stats.error is None and len(frames) >= 30
    assert [f.seq for f in frames] == list(range(len(frames)))
    frame = frames[-1]
    assert frame.jpeg[:3] == b"\xff\xd8\xff" and (frame.width_px, frame.height_px) == (320, 240)
    assert frame.frame_id == "workspace_optical"
    pixels = decode_jpeg(frame.jpeg).astype(int)
    # JPEG is lossy: one of the pattern's 251 shifts comes back within a few levels (a frame's),
    # and shifts further off do not
    rgb = np.arange(320 * 240 * 3).reshape(240, 320, 3)
    errors = [np.median(np.abs(((rgb + shift) % PERIOD)[..., ::-1] - pixels)) for shift in range(PERIOD)]
    best = int(np.argmin(errors))
    assert errors[best] <= 3 and errors[(best + 20) % PERIOD] > 10
    assert not capture.running and source.pid is None


# -- what goes wrong ------------------------------------------------------------------------------
def test_a_topic_of_another_type_is_refused_by_name(sources, publishers) -> None:  # type: ignore[no-untyped-def]
    publishers({"kind": "string", "topic": "/camera/words", "rate_hz": 10.0})
    source = sources("/camera/words")
    with pytest.raises(CameraError, match=r"/camera/words carries std_msgs/String.*sensor_msgs/Image"):
        source.open()
    assert source.pid is None


def test_an_unpublished_topic_is_waited_for_and_said_so(sources, publishers) -> None:  # type: ignore[no-untyped-def]
    source = sources("/camera/later")
    source.open()
    assert source.read(1.0) is None
    assert "nobody publishes /camera/later yet" in source.status and "waiting" in source.status
    publishers(_image_spec("/camera/later", width=32, height=24))
    image = source.read(10.0)
    assert image is not None and image.image_bgr is not None and image.image_bgr.shape == (24, 32, 3)
    assert source.topic_type == "sensor_msgs/Image" and source.status.startswith("receiving")


def test_no_master_is_a_clear_error_within_seconds() -> None:
    uri = f"http://127.0.0.1:{free_port()}"
    source = ros_camera_source("/camera/image_raw", master_uri=uri, python=ROS_PYTHON)
    started = time.monotonic()
    with pytest.raises(CameraError, match=f"ros:/camera/image_raw: no ROS master at {uri}"):
        source.open()
    assert time.monotonic() - started < 5.0
    assert source.pid is None


def test_a_master_that_dies_is_a_clear_error_within_seconds(ros_master, sources, publishers) -> None:  # type: ignore[no-untyped-def]
    publishers(_image_spec("/camera/doomed", width=32, height=24))
    source = sources("/camera/doomed")
    source.open()
    assert source.read(5.0) is not None
    pid = source.pid
    ros_master.kill()
    started = time.monotonic()
    with pytest.raises(CameraError, match=f"lost the ROS master at {ros_master.uri}"):
        while time.monotonic() - started < 10.0:
            source.read(0.5)
    assert time.monotonic() - started < 5.0
    source.close()
    assert pid is not None and _gone(pid)


def test_close_during_a_waiting_read_returns_promptly_and_leaves_no_process(sources) -> None:  # type: ignore[no-untyped-def]
    source = sources("/camera/silent")
    source.open()
    pid = source.pid
    assert pid is not None and not _gone(pid)
    result: list[object] = []
    reader = threading.Thread(target=lambda: result.append(source.read(30.0)))
    reader.start()
    time.sleep(0.3)
    started = time.monotonic()
    source.close()
    reader.join(5.0)
    assert not reader.is_alive() and result == [None]
    assert time.monotonic() - started < 2.0
    assert _gone(pid)
    assert source.read(0.1) is None      # closed stays closed


def test_a_malformed_topic_or_master_is_refused() -> None:
    with pytest.raises(ValueError, match="starting with /"):
        ros_camera_source("camera/image_raw", master_uri="http://127.0.0.1:11311")
    with pytest.raises(ValueError, match="http://HOST:PORT"):
        ros_camera_source("/camera/image_raw", master_uri="127.0.0.1:11311")
    source = ros_camera_source("/camera/image_raw", master_uri="http://127.0.0.1:1", python="/nonexistent/python3")
    with pytest.raises(CameraError, match="no ROS Python at /nonexistent/python3"):
        source.open()


def test_the_factory_takes_the_ros_devices_settings() -> None:
    from handteach.devices.ros.settings import ros_settings
    from handteach.robot.profile import load_profile

    settings = ros_settings(load_profile("px100"), master_uri="http://127.0.0.1:11411", python="/opt/ros/python3")
    source = ros_camera_source("/camera/image_raw", settings=settings)
    assert (source.master_uri, source.python, source.label) == ("http://127.0.0.1:11411", "/opt/ros/python3",
                                                                "ros:/camera/image_raw")
    assert ros_camera_source("/c", master_uri="http://10.0.0.2:11311", settings=settings).master_uri == \
        "http://10.0.0.2:11311"


# -- recorded ---------------------------------------------------------------------------------------
def test_a_ros_image_topic_is_recorded_with_the_demonstration(ros_master, publishers, tmp_path, monkeypatch,
                                                             capsys) -> None:  # type: ignore[no-untyped-def]
    """``record --workspace-camera ros:TOPIC``: the topic's frames, through the agent, in the MCAP."""
    from handteach.cli import main
    from handteach.teach.store import read_camera_frames, read_demonstration

    publishers(_image_spec("/workspace/image_raw", rate_hz=30.0))
    for key, value in ros_master.env.items():
        if key.startswith("ROS_"):
            monkeypatch.setenv(key, value)
    out = tmp_path / "ros_camera.mcap"
    assert main(["record", "--source", "demo", "--device", "null", "--duration", "4", "--out", str(out),
                 "--ros-master", ros_master.uri, "--workspace-camera", "ros:/workspace/image_raw", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["cameras"]["workspace"]["error"] is None
    demo = read_demonstration(out)
    track = demo.cameras["workspace"]
    assert (track.width_px, track.height_px) == (640, 480) and track.frame_id == "workspace_optical"
    # 30 Hz over the recorded steps, nearly every frame
    assert track.frames >= 0.85 * 30 * demo.duration_s, (track.frames, demo.duration_s)
    frames = list(read_camera_frames(out, "workspace"))
    assert len(frames) == track.frames
    assert all(decode_jpeg(f.jpeg).shape == (480, 640, 3) for f in frames[::10])
    # in order, at the topic's rate (the pixels' frame numbers do not survive JPEG; the times do)
    intervals = np.diff([f.t_s for f in frames])
    assert np.all(intervals > 0) and abs(float(np.median(intervals)) - 1 / 30) < 0.005
