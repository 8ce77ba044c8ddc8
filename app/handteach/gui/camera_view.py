"""Camera preview: the frame, the landmark skeleton over it, and Seed B's overlay.

The overlay shows the teach state (Idle/Recording/Playing), the number of recorded steps,
loop on/off, the tracking rate and whether a hand is found. Frames arrive as BGR numpy
arrays (OpenCV's order) from the tracking worker; nothing here waits on the camera.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from PySide6 import QtCore, QtGui, QtWidgets

from handteach.hand.landmarks import HAND_CONNECTIONS, HandObservation, Landmark
from handteach.tracking.sources import scale_image

BGRImage = NDArray[np.uint8]

STATE_COLORS = {
    "Idle": QtGui.QColor(90, 160, 90),
    "Recording": QtGui.QColor(215, 45, 45),
    "Playing": QtGui.QColor(40, 120, 220),
}
_FINGERTIPS = (Landmark.THUMB_TIP, Landmark.INDEX_TIP, Landmark.MIDDLE_TIP, Landmark.RING_TIP, Landmark.PINKY_TIP)


@dataclass(frozen=True)
class CameraOverlay:
    state: str = "Idle"            # Idle | Recording | Playing
    steps: int = 0                 # recorded steps of the current/selected demonstration
    loop: bool = False
    fps: float = 0.0               # tracked frames per second
    hand_found: bool = False
    control_active: bool = False   # activation pose held: the hand drives the arm


def display_image(frame: BGRImage, fit_size_px: tuple[int, int] | None) -> QtGui.QImage:
    """The frame scaled to fit ``fit_size_px`` (width, height) and in the format the painter
    blits without converting (32-bit RGB). Called on the tracking thread, so the GUI thread's
    work per frame does not grow with the camera's resolution."""
    import cv2

    image = np.asarray(frame)
    if fit_size_px is not None:
        h, w = image.shape[:2]
        scale = min(fit_size_px[0] / w, fit_size_px[1] / h)
        if scale > 0 and abs(scale - 1.0) > 1e-3:
            image = scale_image(image, (max(1, round(w * scale)), max(1, round(h * scale))))
    if image.ndim == 2:
        image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGRA)
    else:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2BGRA)   # B, G, R, A in memory: Qt's RGB32
    h, w = image.shape[:2]
    return QtGui.QImage(image.data, w, h, image.strides[0], QtGui.QImage.Format.Format_RGB32).copy()


def bgr_to_qimage(frame: BGRImage) -> QtGui.QImage:
    """A deep copy as QImage (the numpy buffer may be reused by the source)."""
    frame = np.ascontiguousarray(frame)
    h, w = frame.shape[:2]
    if frame.ndim == 2:
        return QtGui.QImage(frame.data, w, h, frame.strides[0], QtGui.QImage.Format.Format_Grayscale8).copy()
    return QtGui.QImage(frame.data, w, h, frame.strides[0], QtGui.QImage.Format.Format_BGR888).copy()


class CameraView(QtWidgets.QWidget):
    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.setMinimumSize(320, 240)
        # it paints every pixel of its rect: Qt then repaints nothing behind it for each frame
        self.setAttribute(QtCore.Qt.WidgetAttribute.WA_OpaquePaintEvent)
        self.setSizePolicy(QtWidgets.QSizePolicy.Policy.Expanding, QtWidgets.QSizePolicy.Policy.Expanding)
        self._image: QtGui.QImage | None = None
        self._observation: HandObservation | None = None
        self._overlay = CameraOverlay()
        self._message: str | None = "no source: choose a camera, a video or the demo hand"
        self.frames_shown = 0
        self.show_overlay = True       # False: frames and skeleton only (the calibration wizard)
        # the size frames should arrive in [device px]; read by the tracking thread (a tuple is
        # replaced whole, never mutated, so reading it there needs no lock)
        self.image_fit_size_px: tuple[int, int] = (self.width(), self.height())

    # -- inputs ----------------------------------------------------------------------------
    def set_frame(self, frame: BGRImage | QtGui.QImage | None, observation: HandObservation | None) -> None:
        if frame is not None:
            self._image = frame if isinstance(frame, QtGui.QImage) else bgr_to_qimage(frame)
            self._message = None
        self._observation = observation
        self.frames_shown += 1
        self.update()

    def set_overlay(self, overlay: CameraOverlay) -> None:
        if overlay != self._overlay:
            self._overlay = overlay
            self.update()

    @property
    def overlay(self) -> CameraOverlay:
        return self._overlay

    def set_message(self, text: str | None) -> None:
        """A message in place of the picture (no camera, source ended, …)."""
        self._message = text
        if text:
            self._image = None
            self._observation = None
        self.update()

    @property
    def message(self) -> str | None:
        return self._message

    def resizeEvent(self, event: QtGui.QResizeEvent) -> None:
        ratio = self.devicePixelRatioF()
        self.image_fit_size_px = (max(1, round(self.width() * ratio)), max(1, round(self.height() * ratio)))
        super().resizeEvent(event)

    # -- drawing ---------------------------------------------------------------------------
    def _image_rect(self) -> QtCore.QRectF:
        if self._image is None:
            return QtCore.QRectF(self.rect())
        iw, ih = self._image.width(), self._image.height()
        scale = min(self.width() / iw, self.height() / ih)
        if abs(scale - 1.0) < 0.02:
            # already scaled by the tracking thread: whole pixels, so the painter only copies
            return QtCore.QRectF((self.width() - iw) // 2, (self.height() - ih) // 2, iw, ih)
        w, h = iw * scale, ih * scale
        return QtCore.QRectF((self.width() - w) / 2, (self.height() - h) / 2, w, h)

    def paintEvent(self, event: QtGui.QPaintEvent) -> None:
        painter = QtGui.QPainter(self)
        target = self._image_rect()
        # the background only where the picture leaves room: filling under it too would write
        # every pixel twice per frame
        background = QtGui.QRegion(self.rect())
        if self._image is not None:
            # the pixels the picture covers whole (a scaled picture's edges blend over the fill)
            left, top = math.ceil(target.left()), math.ceil(target.top())
            background -= QtGui.QRegion(left, top, math.floor(target.right()) - left,
                                        math.floor(target.bottom()) - top)
        for rect in background:
            painter.fillRect(rect, QtGui.QColor(24, 24, 28))
        painter.setRenderHint(QtGui.QPainter.RenderHint.Antialiasing)
        if self._image is not None:
            painter.drawImage(target, self._image)
            if self._observation is not None:
                self._draw_skeleton(painter, target)
        if self._message:
            painter.setPen(QtGui.QColor(235, 235, 235))
            font = painter.font()
            font.setPointSize(14)
            painter.setFont(font)
            painter.drawText(self.rect().adjusted(20, 20, -20, -20),
                             QtCore.Qt.AlignmentFlag.AlignCenter | QtCore.Qt.TextFlag.TextWordWrap, self._message)
        if self.show_overlay:
            self._draw_overlay(painter, target)
        painter.end()

    def _draw_skeleton(self, painter: QtGui.QPainter, target: QtCore.QRectF) -> None:
        obs = self._observation
        assert obs is not None and self._image is not None
        # landmarks are in the pixels of the tracked image, which may differ from the shown one
        w_px, h_px = obs.image_size
        sx, sy = target.width() / w_px, target.height() / h_px
        points = [QtCore.QPointF(target.left() + float(x) * sx, target.top() + float(y) * sy)
                  for x, y in obs.image_px[:, :2]]
        line_color = QtGui.QColor(80, 230, 120) if self._overlay.control_active else QtGui.QColor(235, 235, 235)
        painter.setPen(QtGui.QPen(line_color, 2.5))
        for a, b in HAND_CONNECTIONS:
            painter.drawLine(points[a], points[b])
        painter.setPen(QtCore.Qt.PenStyle.NoPen)
        for index, point in enumerate(points):
            tip = index in _FINGERTIPS
            painter.setBrush(QtGui.QColor(230, 80, 60) if tip else QtGui.QColor(60, 200, 255))
            radius = 5.0 if tip else 3.5
            painter.drawEllipse(point, radius, radius)

    def _draw_overlay(self, painter: QtGui.QPainter, target: QtCore.QRectF) -> None:
        o = self._overlay
        font = painter.font()
        font.setPointSize(13)
        font.setBold(True)
        painter.setFont(font)
        lines = [
            (o.state.upper(), STATE_COLORS.get(o.state.split(" ")[0], QtGui.QColor(200, 200, 200))),
            (f"steps: {o.steps}", QtGui.QColor(240, 240, 240)),
            (f"loop: {'on' if o.loop else 'off'}", QtGui.QColor(240, 240, 240)),
            (f"{o.fps:4.1f} fps", QtGui.QColor(240, 240, 240)),
            ("hand found" if o.hand_found else "hand lost",
             QtGui.QColor(90, 220, 110) if o.hand_found else QtGui.QColor(240, 170, 60)),
        ]
        metrics = QtGui.QFontMetrics(font)
        line_h = metrics.height() + 2
        box_w = max(metrics.horizontalAdvance(text) for text, _ in lines) + 20
        box = QtCore.QRectF(target.left() + 8, target.top() + 8, box_w, line_h * len(lines) + 12)
        painter.setPen(QtCore.Qt.PenStyle.NoPen)
        painter.setBrush(QtGui.QColor(0, 0, 0, 150))
        painter.drawRoundedRect(box, 6, 6)
        for i, (text, color) in enumerate(lines):
            painter.setPen(color)
            painter.drawText(QtCore.QPointF(box.left() + 10, box.top() + 6 + metrics.ascent() + i * line_h), text)
