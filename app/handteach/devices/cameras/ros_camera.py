"""A workspace camera on a ROS 1 image topic (``--workspace-camera ros:TOPIC``).

rospy lives in the system's ROS Python, so the ROS agent (``devices/ros/agent.py``) subscribes
the topic in a process of its own, in its ``camera`` role. Images do not travel as JSON: each
``frame`` event line on the agent's stdout gives the payload's size and the image's header
(stamp, frame_id, encoding, width, height, step), and the raw bytes follow the line. A 640x480
rgb8 image is 0.9 MB; at 30 Hz that is 28 MB/s through a pipe, one copy on each side.

Two places keep only the newest frames when the application falls behind: the agent holds one
frame while its pipe is full (the frames it replaces are counted as ``dropped_in_agent``), and
this side keeps at most ``buffer_frames`` frames read from the pipe (older ones are dropped and
counted as ``dropped_here``). A reader thread drains the pipe; pixel conversion happens in
``read()``, on the capture's thread.

The topic's type comes from the master: ``sensor_msgs/Image`` (rgb8, bgr8, mono8, rgba8, bgra8,
8UC1, 8UC3) or ``sensor_msgs/CompressedImage`` (a JPEG is passed on as it is, a PNG is decoded).
Anything else is refused by name. A topic that nobody publishes yet is waited for (``status``
says so; ``read`` returns None meanwhile). A master that is not there, or goes away, is a
CameraError naming its URI.
"""

from __future__ import annotations

import json
import logging
import subprocess
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from handteach.devices.cameras.base import CameraError, CameraImage, CameraSource
from handteach.devices.ros.link import agent_environment
from handteach.devices.ros.settings import RosSettings, agent_path, resolve_master_uri, resolve_ros_python

log = logging.getLogger(__name__)

IMAGE_TYPE = "sensor_msgs/Image"
COMPRESSED_IMAGE_TYPE = "sensor_msgs/CompressedImage"
# encoding -> channels; 8UC1 and 8UC3 are taken as mono8 and bgr8, as cv_bridge does
ENCODINGS = {"rgb8": 3, "bgr8": 3, "mono8": 1, "rgba8": 4, "bgra8": 4, "8UC1": 1, "8UC3": 3}
_JPEG_MAGIC = b"\xff\xd8\xff"
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@dataclass(frozen=True)
class RosCameraImage(CameraImage):
    """A CameraImage with what the ROS message said besides the pixels."""

    header_stamp_s: float = 0.0   # the message's header stamp [s] (ROS time, on the publisher's clock)
    seq: int = 0                  # the header's sequence number (set by the publisher's rospy)
    encoding: str = ""            # an Image's encoding, or a CompressedImage's format


@dataclass
class RosCameraStats:
    received: int = 0              # frames that came through the pipe
    delivered: int = 0             # frames that read() returned
    dropped_in_agent: int = 0      # replaced in the agent while its pipe was full (the app fell behind)
    dropped_here: int = 0          # left out of this side's buffer when it was full (read() fell behind)
    bytes_received: int = 0        # payload bytes
    reader_cpu_s: float = 0.0      # CPU time of the thread that drains the pipe [s]


@dataclass
class _Raw:
    fields: dict[str, Any]
    payload: bytearray
    capture_time_s: float


class RosCameraSource(CameraSource):
    """Frames of one ROS image topic, through the ROS agent's camera role.

    Get one from :func:`ros_camera_source`. ``open()`` starts the agent and returns once it is
    on the master (raises CameraError otherwise); it does not wait for a publisher.
    """

    def __init__(self, topic: str, master_uri: str, python: str, setup_timeout_s: float = 10.0,
                 buffer_frames: int = 3) -> None:
        if not topic.startswith("/") or len(topic) < 2:
            raise ValueError(f"ROS image topic {topic!r}: a topic name starting with /, e.g. /camera/color/image_raw")
        if buffer_frames < 1:
            raise ValueError("buffer_frames: at least 1")
        self.topic = topic
        self.master_uri = master_uri
        self.python = python
        self.setup_timeout_s = float(setup_timeout_s)   # the agent's start (import rospy, reach the master)
        self.label = f"ros:{topic}"
        self.stats = RosCameraStats()
        self.topic_type: str | None = None      # as the master has it, once a publisher is there
        self.status = ""                         # what the source is doing or waiting for, for the operator
        self._frames: deque[_Raw] = deque(maxlen=buffer_frames)
        self._cond = threading.Condition()
        self._ready = threading.Event()
        self._process: subprocess.Popen[bytes] | None = None
        self._reader: threading.Thread | None = None
        self._error: str | None = None
        self._ended = False
        self._closed = False

    @property
    def pid(self) -> int | None:
        """The agent's process id while it runs (for tests and diagnostics)."""
        process = self._process
        return process.pid if process is not None else None

    # -- lifecycle ------------------------------------------------------------------------------
    def open(self) -> None:
        if self._process is not None:
            return
        if not Path(self.python).is_file():
            raise CameraError(f"{self.label}: no ROS Python at {self.python}: install ROS 1 (python3-rospy) "
                              "or set HANDTEACH_ROS_PYTHON")
        with self._cond:
            self._error, self._ended, self._closed = None, False, False
            self._frames.clear()
        self._ready.clear()
        self.status = f"starting the ROS agent for {self.topic} (master {self.master_uri})"
        process = subprocess.Popen([self.python, str(agent_path())], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                   stderr=subprocess.DEVNULL, env=agent_environment(self.master_uri),
                                   start_new_session=True)
        self._process = process
        assert process.stdout is not None and process.stdin is not None
        self._reader = threading.Thread(target=self._read, args=(process.stdout,), name=f"ros-camera-{self.topic}",
                                        daemon=True)
        self._reader.start()
        config = {"role": "camera", "master_uri": self.master_uri, "topic": self.topic,
                  "node_name": "handteach_camera"}
        try:
            process.stdin.write(json.dumps(config).encode() + b"\n")
            process.stdin.flush()
        except OSError:
            pass   # the agent ended at once: its last words (or exit code) follow
        deadline = time.monotonic() + self.setup_timeout_s
        while not self._ready.wait(0.05):
            with self._cond:
                error, ended = self._error, self._ended
            if error is not None or ended or time.monotonic() > deadline:
                if error is None and not ended:
                    error = f"the ROS agent did not get ready within {self.setup_timeout_s:.0f} s"
                self._reader.join(timeout=1.0)   # the agent's last words name the problem
                with self._cond:
                    error = self._error or error or "the ROS agent ended"
                self.close()
                raise CameraError(f"{self.label}: {error}")

    def close(self) -> None:
        """Stop the agent (any thread); a read that waits returns None at once."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        process, self._process = self._process, None
        if process is None:
            return
        try:
            if process.stdin is not None:
                process.stdin.write(b'{"op": "quit"}\n')
                process.stdin.close()
        except OSError:
            pass
        try:
            process.wait(timeout=3.0)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=3.0)
        reader = self._reader
        if reader is not None and reader is not threading.current_thread():
            reader.join(timeout=2.0)
        if process.stdout is not None:
            process.stdout.close()

    # -- reading (the capture's thread) ----------------------------------------------------------
    def read(self, timeout_s: float) -> RosCameraImage | None:
        deadline = time.monotonic() + max(float(timeout_s), 0.0)
        with self._cond:
            while not self._frames and not self._closed and self._error is None and not self._ended:
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    return None
                self._cond.wait(remaining)
            if self._frames:
                raw = self._frames.popleft()
            elif self._closed:
                return None
            else:
                raise CameraError(f"{self.label}: {self._error or 'the ROS agent ended'}")
        image = self._image(raw)
        self.stats.delivered += 1
        return image

    def _image(self, raw: _Raw) -> RosCameraImage:
        f = raw.fields
        frame_id = str(f.get("frame_id", ""))
        if frame_id and not self.frame_id:
            self.frame_id = frame_id
        common: dict[str, Any] = {"capture_time_s": raw.capture_time_s, "frame_id": frame_id,
                                  "header_stamp_s": float(f.get("stamp", 0.0)), "seq": int(f.get("seq", 0))}
        if "encoding" in f:
            encoding = str(f["encoding"])
            return RosCameraImage(image_bgr=self._pixels(raw.payload, f), encoding=encoding, **common)
        fmt = str(f.get("format", ""))
        if raw.payload.startswith(_JPEG_MAGIC):
            return RosCameraImage(jpeg=bytes(raw.payload), encoding=fmt, **common)
        if raw.payload.startswith(_PNG_MAGIC):
            import cv2

            image = cv2.imdecode(np.frombuffer(raw.payload, dtype=np.uint8), cv2.IMREAD_COLOR)
            if image is None:
                raise CameraError(f"{self.label}: a PNG in the CompressedImage could not be decoded")
            return RosCameraImage(image_bgr=np.asarray(image, dtype=np.uint8), encoding=fmt, **common)
        raise CameraError(f"{self.label}: CompressedImage format {fmt!r} is neither JPEG nor PNG "
                          "(a workspace camera takes jpeg or png)")

    def _pixels(self, payload: bytearray, f: dict[str, Any]) -> np.ndarray:
        import cv2

        encoding = str(f["encoding"])
        channels = ENCODINGS.get(encoding)
        if channels is None:
            raise CameraError(f"{self.label}: image encoding {encoding!r} is not taken; a workspace camera takes "
                              f"{', '.join(ENCODINGS)}")
        width, height, step = int(f["width"]), int(f["height"]), int(f["step"])
        if width <= 0 or height <= 0 or step < width * channels or len(payload) < step * height:
            raise CameraError(f"{self.label}: a {width}x{height} {encoding} image with step {step} and "
                              f"{len(payload)} bytes does not add up")
        rows = np.frombuffer(payload, dtype=np.uint8, count=step * height).reshape(height, step)
        pixels = rows[:, :width * channels].reshape(height, width, channels)
        if encoding in ("bgr8", "8UC3"):
            return pixels if step == width * channels else np.ascontiguousarray(pixels)
        code = {"rgb8": cv2.COLOR_RGB2BGR, "mono8": cv2.COLOR_GRAY2BGR, "8UC1": cv2.COLOR_GRAY2BGR,
                "rgba8": cv2.COLOR_RGBA2BGR, "bgra8": cv2.COLOR_BGRA2BGR}[encoding]
        return np.asarray(cv2.cvtColor(pixels, code), dtype=np.uint8)

    # -- the reader thread -----------------------------------------------------------------------
    def _read(self, out: IO[bytes]) -> None:
        started_cpu_s = time.thread_time()
        try:
            while True:
                line = out.readline()
                if not line:
                    break
                try:
                    event = json.loads(line)
                except ValueError:
                    continue   # not ours (nothing else should write here)
                if event.get("ev") == "frame":
                    if not self._take_frame(out, event):
                        break
                else:
                    self._on_event(event)
                self.stats.reader_cpu_s = time.thread_time() - started_cpu_s
        except (OSError, ValueError):
            pass   # the pipe closed under us (close())
        with self._cond:
            if self._error is None and not self._closed:
                process = self._process
                code = process.poll() if process is not None else None
                self._error = f"the ROS agent ended (exit code {code})" if code is not None else "the ROS agent ended"
            self._ended = True
            self._cond.notify_all()

    def _take_frame(self, out: IO[bytes], event: dict[str, Any]) -> bool:
        now_s = time.monotonic()
        size = int(event.get("size", 0))
        payload = bytearray(size)
        view = memoryview(payload)
        got = 0
        while got < size:
            n = out.readinto(view[got:])   # type: ignore[attr-defined]
            if not n:
                return False
            got += n
        # the agent runs on this computer: its time.monotonic() is this process's clock. Its age
        # since receipt is the fallback for an agent on another computer.
        received_s = float(event.get("received_mono", -1.0))
        if not now_s - 10.0 <= received_s <= now_s + 0.001:
            received_s = now_s - max(float(event.get("age_s", 0.0)), 0.0)
        raw = _Raw(event, payload, received_s)
        with self._cond:
            if len(self._frames) == self._frames.maxlen:
                self.stats.dropped_here += 1   # the deque drops its oldest
            self._frames.append(raw)
            self.stats.received += 1
            self.stats.bytes_received += size
            self.stats.dropped_in_agent = int(event.get("dropped", 0))
            self._cond.notify_all()
        return True

    def _on_event(self, event: dict[str, Any]) -> None:
        kind = event.get("ev")
        if kind == "ready":
            self.topic_type = event.get("type") or None
            self.status = (f"receiving {self.topic_type} on {self.topic}" if self.topic_type
                           else f"waiting for a publisher on {self.topic}")
            self._ready.set()
        elif kind == "waiting":
            self.status = str(event.get("message", f"waiting for a publisher on {self.topic}"))
            log.warning("workspace camera %s: %s", self.label, self.status)
        elif kind == "subscribed":
            self.topic_type = str(event.get("type"))
            self.status = f"receiving {self.topic_type} on {self.topic}"
            log.info("workspace camera %s: %s", self.label, self.status)
        elif kind in ("error", "lost"):
            message = str(event.get("message", "the ROS agent failed"))
            with self._cond:
                self._error = message
                self._cond.notify_all()
            self.status = message
        elif kind == "warning":
            log.warning("workspace camera %s: %s", self.label, event.get("message"))


def ros_camera_source(topic: str, master_uri: str | None = None, python: str | None = None, *,
                      settings: RosSettings | None = None, setup_timeout_s: float = 10.0,
                      buffer_frames: int = 3) -> RosCameraSource:
    """The workspace camera for ``ros:TOPIC``.

    The master and the ROS Python are the ROS device's: give ``settings`` (a RosDevice's), or the
    same ``--ros-master`` URI and Python it takes (default ``$ROS_MASTER_URI`` and
    ``$HANDTEACH_ROS_PYTHON``). Raises ValueError for a malformed topic or URI; the source is not
    opened here.
    """
    if settings is not None:
        master_uri, python = master_uri or settings.master_uri, python or settings.python
    return RosCameraSource(topic, resolve_master_uri(master_uri), resolve_ros_python(python),
                           setup_timeout_s=setup_timeout_s, buffer_frames=buffer_frames)
