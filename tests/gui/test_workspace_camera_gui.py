"""The window's workspace camera: chosen in its panel, previewed small, recorded with R."""

from __future__ import annotations

from handteach.teach.store import read_camera_frames, read_demonstration


def test_a_workspace_camera_is_previewed_and_recorded(main_window, qtbot, shared_data) -> None:
    w = main_window
    panel = w.workspace_camera_panel
    panel.set_spec(str(shared_data / "mediapipe_samples_hand.mp4"))
    assert panel.start_button.isEnabled()
    panel.start_button.click()
    qtbot.waitUntil(lambda: panel.running, timeout=10000)
    qtbot.waitUntil(lambda: panel.preview.pixmap() is not None and not panel.preview.pixmap().isNull(),
                    timeout=5000)
    # the preview is small whatever the camera: the window never handles its full frames
    assert panel.preview.pixmap().width() <= 240
    qtbot.waitUntil(lambda: "fps" in panel.status_label.text(), timeout=5000)
    w.start_source("demo")
    qtbot.waitUntil(lambda: w._control.control_active, timeout=20000)
    w.press_key("r")
    qtbot.waitUntil(lambda: w._teach_state == "Recording", timeout=3000)
    qtbot.waitUntil(lambda: w._steps >= 60, timeout=15000)
    w.press_key("r")
    qtbot.waitUntil(lambda: w._teach_state == "Idle" and len(w.demos_panel.names()) == 1, timeout=10000)
    w.stop_source()
    path = w.control_worker.teach.last_path
    assert w.control_worker.teach.wait_recorder_closed(10.0)
    demo = read_demonstration(path)
    track = demo.cameras["workspace"]
    # about 25 frames a second of the recording (the video's rate), none before its first step
    assert track.frames >= 0.8 * 25 * demo.duration_s, (track.frames, demo.duration_s)
    assert track.times_s[0] >= demo.steps[0].t_s
    assert len(list(read_camera_frames(path, "workspace"))) == track.frames
    panel.stop_button.click()
    qtbot.waitUntil(lambda: not panel.running, timeout=5000)


def test_a_camera_that_cannot_open_says_why(main_window, qtbot, tmp_path) -> None:
    w = main_window
    panel = w.workspace_camera_panel
    panel.set_spec(str(tmp_path / "missing.mp4"))
    panel.start_button.click()
    qtbot.waitUntil(lambda: "no video file" in panel.status_label.text(), timeout=5000)
    assert not panel.running
