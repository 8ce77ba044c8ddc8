"""The workspace camera's capture thread: reads a source at its rate, compresses, fans out.

The thread owns the source. Each image is compressed to JPEG here (OpenCV releases the GIL
while it encodes), so the recorder only writes bytes and the control loop never sees a pixel.
Sinks are called on this thread and must not block (the recorder's queue is bounded and counts
what it drops). A camera that stops delivering leaves a gap, measured and reported; it does not
end the capture.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from handteach.devices.cameras.base import (
    MAX_CAMERA_RATE_HZ,
    BGRImage,
    CameraEnded,
    CameraError,
    CameraFrame,
    CameraImage,
    CameraSource,
)

log = logging.getLogger(__name__)

FrameSink = Callable[[CameraFrame], None]
PREVIEW_WIDTH_PX = 240


@dataclass
class CaptureStats:
    captured: int = 0                 # frames compressed and passed to the sinks
    skipped_for_rate: int = 0         # images above the rate limit, left out
    gaps: list[tuple[float, float]] = field(default_factory=list)  # (start, end) [s, monotonic] with no image
    ended: bool = False               # a finite source (a video file) came to its end
    error: str | None = None          # why the capture stopped, if it did on its own
    last_capture_time_s: float | None = None


def jpeg_size(jpeg: bytes) -> tuple[int, int]:
    """(width, height) [px] from a JPEG's start-of-frame marker, without decoding it."""
    i = 2
    while i + 9 < len(jpeg):
        if jpeg[i] != 0xFF:
            raise ValueError("not a JPEG (no marker where one belongs)")
        marker = jpeg[i + 1]
        length = int.from_bytes(jpeg[i + 2:i + 4], "big")
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            return int.from_bytes(jpeg[i + 7:i + 9], "big"), int.from_bytes(jpeg[i + 5:i + 7], "big")
        i += 2 + length
    raise ValueError("not a JPEG (no start of frame)")


def encode_jpeg(image_bgr: BGRImage, quality: int = 90) -> bytes:
    import cv2

    ok, data = cv2.imencode(".jpg", image_bgr, [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
    if not ok:
        raise CameraError("could not compress a camera image to JPEG")
    return bytes(data.tobytes())


def decode_jpeg(jpeg: bytes, reduce: int = 1) -> BGRImage:
    """The JPEG's BGR pixels; ``reduce`` 2, 4 or 8 decodes at that fraction of the size (fast)."""
    import cv2

    flag = {1: cv2.IMREAD_COLOR, 2: cv2.IMREAD_REDUCED_COLOR_2, 4: cv2.IMREAD_REDUCED_COLOR_4,
            8: cv2.IMREAD_REDUCED_COLOR_8}[reduce]
    image = cv2.imdecode(np.frombuffer(jpeg, dtype=np.uint8), flag)
    if image is None:
        raise ValueError("not a decodable JPEG")
    return np.asarray(image, dtype=np.uint8)


class CameraCapture:
    """Captures one workspace camera on a thread of its own at ≤ ``max_rate_hz``."""

    def __init__(self, source: CameraSource, name: str, max_rate_hz: float = MAX_CAMERA_RATE_HZ,
                 jpeg_quality: int = 90, gap_after_s: float = 0.25, read_timeout_s: float = 0.1) -> None:
        if not 0 < max_rate_hz <= MAX_CAMERA_RATE_HZ:
            raise ValueError(f"camera rate {max_rate_hz} Hz: between 0 and {MAX_CAMERA_RATE_HZ:g} Hz")
        self.source = source
        self.name = name
        self.max_rate_hz = float(max_rate_hz)
        self.jpeg_quality = int(jpeg_quality)
        # a pause longer than this, with no image, is a gap (a 30 Hz camera's frame is 33 ms)
        self.gap_after_s = float(gap_after_s)
        self.read_timeout_s = float(read_timeout_s)
        self.stats = CaptureStats()
        self.want_preview = False
        self._sinks: list[FrameSink] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._preview: BGRImage | None = None
        self._latest: CameraFrame | None = None
        self._seq = 0

    # -- sinks and results (any thread) --------------------------------------------------------
    def add_sink(self, sink: FrameSink) -> Callable[[], None]:
        """Call ``sink(frame)`` for every frame from now on; returns the function that removes it."""
        with self._lock:
            self._sinks.append(sink)

        def remove() -> None:
            with self._lock:
                if sink in self._sinks:
                    self._sinks.remove(sink)
        return remove

    @property
    def latest(self) -> CameraFrame | None:
        return self._latest

    def preview(self) -> BGRImage | None:
        """The newest frame at about ``PREVIEW_WIDTH_PX`` wide (made only while ``want_preview``)."""
        return self._preview

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # -- lifecycle ------------------------------------------------------------------------------
    def start(self) -> None:
        """Open the source (raises CameraError) and start the thread."""
        if self._thread is not None:
            return
        self.source.open()
        self._thread = threading.Thread(target=self._run, name=f"camera-{self.name}", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 3.0) -> None:
        self._stop.set()
        try:
            self.source.close()     # wakes a read that waits
        except Exception:
            log.debug("closing camera %s", self.name, exc_info=True)
        if self._thread is not None:
            self._thread.join(timeout_s)

    # -- the thread -------------------------------------------------------------------------------
    def _run(self) -> None:
        min_period_s = 1.0 / self.max_rate_hz
        last_kept_s: float | None = None
        last_image_s: float | None = None
        try:
            while not self._stop.is_set():
                try:
                    image = self.source.read(self.read_timeout_s)
                except CameraEnded:
                    self.stats.ended = not self._stop.is_set()    # its own end, not our stop
                    break
                if image is None:
                    continue
                if last_image_s is not None and image.capture_time_s - last_image_s > self.gap_after_s:
                    self.stats.gaps.append((last_image_s, image.capture_time_s))
                last_image_s = image.capture_time_s
                # 10 % slack: a camera at exactly the limit jitters around it
                if last_kept_s is not None and image.capture_time_s - last_kept_s < 0.9 * min_period_s:
                    self.stats.skipped_for_rate += 1
                    continue
                last_kept_s = image.capture_time_s
                self._deliver(image)
        except CameraError as exc:
            self.stats.error = str(exc)
            log.warning("workspace camera %s stopped: %s", self.name, exc)
        except Exception as exc:  # the capture ends with a reason, never a dead thread without one
            self.stats.error = f"{type(exc).__name__}: {exc}"
            log.exception("workspace camera %s failed", self.name)

    def _deliver(self, image: CameraImage) -> None:
        if image.jpeg is not None:
            jpeg = image.jpeg
            width, height = jpeg_size(jpeg)
        elif image.image_bgr is not None:
            jpeg = encode_jpeg(image.image_bgr, self.jpeg_quality)
            height, width = int(image.image_bgr.shape[0]), int(image.image_bgr.shape[1])
        else:
            return
        frame = CameraFrame(self.name, self._seq, image.capture_time_s, image.frame_id or self.source.frame_id,
                            width, height, jpeg)
        self._seq += 1
        self.stats.captured += 1
        self.stats.last_capture_time_s = image.capture_time_s
        self._latest = frame
        if self.want_preview:
            self._preview = self._make_preview(image, width)
        with self._lock:
            sinks = list(self._sinks)
        for sink in sinks:
            try:
                sink(frame)
            except Exception:
                log.exception("workspace camera %s: a frame sink failed", self.name)

    @staticmethod
    def _make_preview(image: CameraImage, width_px: int) -> BGRImage | None:
        import cv2

        reduce = 1
        while reduce < 8 and width_px // (reduce * 2) >= PREVIEW_WIDTH_PX:
            reduce *= 2
        if image.image_bgr is not None:
            if reduce == 1:
                return image.image_bgr
            size = (image.image_bgr.shape[1] // reduce, image.image_bgr.shape[0] // reduce)
            return np.asarray(cv2.resize(image.image_bgr, size, interpolation=cv2.INTER_AREA), dtype=np.uint8)
        if image.jpeg is not None:
            try:
                return decode_jpeg(image.jpeg, reduce)
            except ValueError:
                return None
        return None
