"""Camera frames reach the GUI thread already at the pane's size and in the painter's own format."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pytestqt")


def test_display_image_fits_the_pane_and_keeps_the_picture() -> None:
    from PySide6 import QtGui

    from handteach.gui.camera_view import display_image

    rng = np.random.default_rng(3)
    frame = rng.integers(0, 255, (720, 1280, 3), dtype=np.uint8)
    frame[:, :640] = (255, 0, 0)          # left half blue in BGR, right half stays noise
    image = display_image(frame, (400, 400))
    assert (image.width(), image.height()) == (400, 225)    # aspect kept, fits the pane
    assert image.format() == QtGui.QImage.Format.Format_RGB32
    assert QtGui.QColor(image.pixel(50, 100)) == QtGui.QColor(0, 0, 255)   # BGR blue is shown blue
    same = display_image(frame, (1280, 720))
    assert (same.width(), same.height()) == (1280, 720)
    grey = display_image(frame[:, :, 0], None)
    assert (grey.width(), grey.height()) == (1280, 720)


def test_tracking_worker_sends_720p_video_frames_at_the_pane_size(qtbot, shared_data) -> None:
    from handteach.gui.tracking_worker import TrackingWorker

    worker = TrackingWorker(str(shared_data / "dexretargeting_human_hand.mp4"), fit_size=lambda: (320, 240))
    frames = []
    worker.frame_ready.connect(frames.append)
    worker.start()
    try:
        qtbot.waitUntil(lambda: len(frames) >= 3, timeout=30000)
    finally:
        worker.stop()
        assert worker.join(10.0)
    for frame in frames:
        assert (frame.image.width(), frame.image.height()) == (320, 180)
        # landmarks stay in the tracked image's pixels; the view scales them
        if frame.observation is not None:
            assert frame.observation.image_size == (1280, 720)


def test_display_image_matches_an_area_average_at_random_pane_sizes(shared_data) -> None:
    """The fast scaling (halvings, then bilinear) shows the same picture as a full area average."""
    import cv2

    from handteach.gui.camera_view import display_image

    capture = cv2.VideoCapture(str(shared_data / "dexretargeting_human_hand.mp4"))
    ok, frame = capture.read()
    capture.release()
    assert ok
    rng = np.random.default_rng(11)
    for _ in range(12):
        fit = (int(rng.integers(120, 1280)), int(rng.integers(90, 720)))
        image = display_image(frame, fit)
        w, h = image.width(), image.height()
        assert w <= fit[0] and h <= fit[1] and (w == fit[0] or h == fit[1])
        shown = np.frombuffer(image.constBits(), np.uint8).reshape(h, image.bytesPerLine() // 4, 4)[:, :w, :3]
        reference = cv2.resize(frame, (w, h), interpolation=cv2.INTER_AREA)
        error = np.abs(shown.astype(np.int16) - reference.astype(np.int16))
        assert error.mean() < 1.0, (fit, error.mean())       # of 255 (nearest-pixel scaling: 0.8-3.7)
        assert np.percentile(error, 99) < 12, (fit, np.percentile(error, 99))   # (nearest: 14-44)
