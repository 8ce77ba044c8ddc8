"""A new operator's first session, as the README tells it: the window with no flags and no settings
(the default source: webcam 0, else the demo hand), R, about 10 s, R, P — the replay succeeds and
its outcome is kept in the demonstration's review file. A newcomer presses R at any moment of the
demo hand's act: as soon as the arm follows, and in the middle of a carry (the recording starts
holding the cube in the air; tests/gui/test_window_demo_act.py sets the cube out for later runs)."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("pytestqt")

from gui_helpers import wait_threads_gone  # noqa: E402

from handteach.gui.main_window import MainWindow  # noqa: E402
from handteach.teach.machine import TeachState  # noqa: E402

# this far into the act: the PX100's cube is carried from 6.2 s to 10.3 s of it
MID_CARRY_S = 7.5


@pytest.mark.parametrize(("robot", "r_mid_carry"), [(None, False), (None, True), ("panda", False)],
                         ids=["default-arm", "default-arm-R-mid-carry", "panda"])
def test_record_then_replay_with_the_default_source(qtbot, robot: str | None, r_mid_carry: bool) -> None:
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
        if r_mid_carry:
            source = window.tracking_worker._source

            def act_time_s() -> float:
                return (source._count - source._script_start_count) / source.fps % source.hand.duration_s

            qtbot.waitUntil(lambda: MID_CARRY_S <= act_time_s() <= MID_CARRY_S + 1.0, timeout=60000)
        window.press_key("r")
        qtbot.waitUntil(lambda: teach.state is TeachState.RECORDING, timeout=3000)
        qtbot.wait(10000)
        window.press_key("r")
        qtbot.waitUntil(lambda: teach.state is TeachState.IDLE and teach.snapshot().selected is not None,
                        timeout=20000)
        name = teach.snapshot().selected
        demo = control._library.load(name)
        assert len(demo.steps) > 20, "the arm followed the hand while recording"
        assert demo.gripper_events >= 1, "the demo hand's act closes (or opens) the gripper"
        if r_mid_carry:
            assert demo.steps[0].gripper_closed and demo.steps[0].objects["cube"].position_m[2] > 0.06, \
                "the recording starts carrying the cube in the air"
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
