"""A new operator's first session, as the README tells it: the window with no flags and no settings
(the default source: webcam 0, else the demo hand), R, about 10 s, R, P — the replay succeeds and
its outcome is kept in the demonstration's review file."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("pytestqt")

from gui_helpers import wait_threads_gone  # noqa: E402

from handteach.gui.main_window import MainWindow  # noqa: E402
from handteach.teach.machine import TeachState  # noqa: E402


@pytest.mark.parametrize("robot", [None, "panda"], ids=["default-arm", "panda"])
def test_record_then_replay_with_the_default_source(qtbot, robot: str | None) -> None:
    window = MainWindow(robot=robot, backend=None, source=None, connect=True, start_source=True)
    qtbot.addWidget(window)
    window.resize(1400, 860)
    window.show()
    qtbot.waitExposed(window)
    try:
        control = window.control_worker
        qtbot.waitUntil(lambda: window.device_worker.device is not None and control.teach is not None
                        and control.teach.player is not None, timeout=60000)
        assert window.active_source_spec in ("demo", "auto") or window.active_source_spec.startswith("webcam")
        # the demo hand takes the activation pose by itself: the arm follows it
        qtbot.waitUntil(lambda: window.arm_following, timeout=60000)
        teach = control.teach
        window.press_key("r")
        qtbot.waitUntil(lambda: teach.state is TeachState.RECORDING, timeout=3000)
        qtbot.wait(10000)
        window.press_key("r")
        qtbot.waitUntil(lambda: teach.state is TeachState.IDLE and teach.snapshot().selected is not None,
                        timeout=20000)
        name = teach.snapshot().selected
        demo = control._library.load(name)
        assert len(demo.steps) > 20, "the arm followed the hand while recording"
        assert demo.gripper_events >= 1, "the demo hand's act closes the gripper"
        window.press_key("p")
        qtbot.waitUntil(lambda: teach.state is TeachState.PLAYING, timeout=5000)
        qtbot.waitUntil(lambda: teach.state is not TeachState.PLAYING, timeout=120000)
        result = teach.last_result
        assert result is not None and result.ok, result.failed if result is not None else "no result"
        assert result.cycles_done == 1
        # the outcome is kept beside the recording (written by the control thread after the end)
        review = control._library.path_of(name).with_suffix(".review.json")
        qtbot.waitUntil(lambda: review.exists() and bool(json.loads(review.read_text()).get("replays")),
                        timeout=5000)
        replays = json.loads(review.read_text())["replays"]
        assert replays[-1]["ok"] is True and replays[-1]["failed"] is None
    finally:
        window.close()
    assert wait_threads_gone() == []
