"""A recording made in the window states its source's frame rate as its nominal rate, so a video
source that delivers only about half its frames is flagged in the demonstrations panel and in
``demos show --json``."""

from __future__ import annotations

import json

import numpy as np

from handteach.cli import main

FIST_THEN_OPEN = (235, 420)    # dexretargeting_human_hand.mp4: a fist at ~251..282, then the raised hand


def _clip(shared_data, out_path, size=(640, 360)):
    """The real video's fist-then-open part at its own 30 fps (the window disarms a new source
    until the hand has let go of the activation pose and taken it again)."""
    import cv2

    capture = cv2.VideoCapture(str(shared_data / "dexretargeting_human_hand.mp4"))
    fps = float(capture.get(cv2.CAP_PROP_FPS))
    writer = cv2.VideoWriter(str(out_path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
    index = 0
    while True:
        ok, image = capture.read()
        if not ok or index >= FIST_THEN_OPEN[1]:
            break
        if index >= FIST_THEN_OPEN[0]:
            writer.write(cv2.resize(image, size))
        index += 1
    writer.release()
    capture.release()
    return fps


def test_a_video_at_about_half_its_rate_is_flagged(main_window, qtbot, shared_data, tmp_path, monkeypatch,
                                                   capsys) -> None:
    from handteach.tracking.sources import VideoSource

    rng = np.random.default_rng()
    fraction = float(rng.uniform(0.45, 0.6))     # the share of its frame rate the source delivers
    clip = tmp_path / "hand.mp4"
    fps = _clip(shared_data, clip)
    read = VideoSource.read

    def slow_read(self):  # type: ignore[no-untyped-def]
        # a source that promises `fps` but lags: each frame comes (1/fraction − 1)/fps after its time
        if self._count > 0:
            self._start_s += (1.0 / fraction - 1.0) / self.fps
        return read(self)

    monkeypatch.setattr(VideoSource, "read", slow_read)
    w = main_window
    w.start_source(str(clip))
    qtbot.waitUntil(lambda: w._control.control_active, timeout=20000)
    w.press_key("r")
    qtbot.waitUntil(lambda: w._teach_state == "Recording", timeout=3000)
    qtbot.waitUntil(lambda: w._steps >= 30, timeout=15000)
    w.press_key("r")
    qtbot.waitUntil(lambda: w._teach_state == "Idle" and len(w.demos_panel.names()) == 1, timeout=10000)
    w.stop_source()
    name = w.demos_panel.names()[0]
    qtbot.waitUntil(lambda: "⚠" in w.demos_panel.list.item(0).text(), timeout=5000)
    label = w.demos_panel.list.item(0).text()
    assert f"nominal {fps:.1f} Hz" in label

    assert main(["demos", "show", name, "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    integrity = shown["integrity"]
    assert integrity["nominal_rate_hz"] == fps
    assert integrity["rate_off"] and shown["flags"]
    # measured about where the source really delivered (a frame a step; tracking costs a little more)
    assert 0.75 * fraction < integrity["measured_rate_hz"] / fps < 1.1 * fraction
