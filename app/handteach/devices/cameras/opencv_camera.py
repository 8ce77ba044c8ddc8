"""Workspace cameras read through OpenCV: a webcam by number, or a video file played at its rate."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from handteach.devices.cameras.base import MAX_CAMERA_RATE_HZ, CameraEnded, CameraError, CameraImage, CameraSource


class WebcamCamera(CameraSource):
    """A USB/UVC camera by number, at up to 30 Hz and the size asked for (the camera may differ)."""

    def __init__(self, index: int, width_px: int = 640, height_px: int = 480, frame_id: str = "") -> None:
        self.index = int(index)
        self.width_px = width_px
        self.height_px = height_px
        self.label = f"webcam {self.index}"
        self.rate_hz = MAX_CAMERA_RATE_HZ
        self.frame_id = frame_id or f"webcam{self.index}_optical"
        self._capture: Any = None
        self._lock = threading.Lock()

    def open(self) -> None:
        import cv2

        capture = cv2.VideoCapture(self.index)
        if not capture.isOpened():
            capture.release()
            raise CameraError(f"workspace camera: no camera number {self.index} (is it plugged in, "
                              "and not used by the hand camera?)")
        capture.set(cv2.CAP_PROP_FRAME_WIDTH, self.width_px)
        capture.set(cv2.CAP_PROP_FRAME_HEIGHT, self.height_px)
        capture.set(cv2.CAP_PROP_FPS, MAX_CAMERA_RATE_HZ)
        self._capture = capture

    def read(self, timeout_s: float) -> CameraImage | None:
        with self._lock:     # close() waits for a read in progress instead of freeing under it
            capture = self._capture
            if capture is None:
                raise CameraError(f"{self.label} is closed")
            ok, image = capture.read()
        if not ok or image is None:
            raise CameraError(f"{self.label} stopped delivering images (unplugged?)")
        return CameraImage(time.monotonic(), np.asarray(image, dtype=np.uint8), frame_id=self.frame_id)

    def close(self) -> None:
        with self._lock:
            capture, self._capture = self._capture, None
        if capture is not None:
            capture.release()


class VideoFileCamera(CameraSource):
    """A video file as a workspace camera: its frames at the file's rate, in real time, once.

    Real time because a recording pairs each image with the arm's state of that moment: a file
    read as fast as it decodes would be seconds ahead of the arm.
    """

    def __init__(self, path: str | Path, frame_id: str = "", realtime: bool = True) -> None:
        self.path = Path(path)
        self.label = f"video {self.path.name}"
        self.frame_id = frame_id or "video_optical"
        self.realtime = realtime
        self.rate_hz: float | None = None
        self._capture: Any = None
        self._start_s = 0.0
        self._index = 0
        self._closed = threading.Event()
        self._lock = threading.Lock()

    def open(self) -> None:
        import cv2

        if not self.path.is_file():
            raise CameraError(f"workspace camera: no video file {self.path}")
        capture = cv2.VideoCapture(str(self.path))
        if not capture.isOpened():
            capture.release()
            raise CameraError(f"workspace camera: {self.path.name} is not a video OpenCV can read")
        fps = float(capture.get(cv2.CAP_PROP_FPS) or 0.0)
        self.rate_hz = fps if 1.0 <= fps <= 240.0 else MAX_CAMERA_RATE_HZ
        self._capture = capture
        self._start_s = time.monotonic()
        self._index = 0
        self._closed.clear()

    def read(self, timeout_s: float) -> CameraImage | None:
        capture = self._capture
        if capture is None or self._closed.is_set():
            raise CameraEnded()
        assert self.rate_hz is not None
        due_s = self._start_s + self._index / self.rate_hz
        if self.realtime:
            wait_s = due_s - time.monotonic()
            if wait_s > timeout_s:
                self._closed.wait(timeout_s)
                return None
            if wait_s > 0 and self._closed.wait(wait_s):
                raise CameraEnded()
        with self._lock:
            if self._capture is None:
                raise CameraEnded()
            ok, image = self._capture.read()
        if not ok or image is None:
            raise CameraEnded()
        self._index += 1
        stamp = due_s if self.realtime else time.monotonic()
        return CameraImage(stamp, np.asarray(image, dtype=np.uint8), frame_id=self.frame_id)

    def close(self) -> None:
        self._closed.set()
        with self._lock:
            capture, self._capture = self._capture, None
        if capture is not None:
            capture.release()
