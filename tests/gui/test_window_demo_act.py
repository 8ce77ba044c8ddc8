"""The window's demo hand acts out the connected arm's own pick-and-place: for the Panda (the
Cartesian mapping in its Seed-B scene) a 3D hand whose motion, mapped as the window maps it,
takes the cube off its platform and carries it, through the grasp modes."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from gui_helpers import wait_threads_gone  # noqa: E402

from handteach.gui.main_window import MainWindow  # noqa: E402
from handteach.gui.settings import GuiSettings  # noqa: E402
from handteach.tracking.cartesian_demo_hand import CartesianDemoHand  # noqa: E402

LIFTED_M = 0.02   # the cube this far above where it stood on its platform: the arm carries it


def _open_window(qtbot, robot: str) -> MainWindow:
    window = MainWindow(robot=robot, backend="sim", source="demo", connect=True, start_source=True,
                        settings=GuiSettings(source="demo"), remember=False)
    qtbot.addWidget(window)
    window.resize(1400, 860)
    window.show()
    qtbot.waitExposed(window)
    return window


def test_the_demo_hand_picks_the_pandas_cube_through_the_grasp_modes(qtbot) -> None:
    window = _open_window(qtbot, "panda")
    modes: list[str] = []
    lit: set[str] = set()

    def on_status(status: object) -> None:
        mode = getattr(status, "grasp_mode", None)
        if mode is not None and (not modes or modes[-1] != mode):
            modes.append(mode)

    window.control_worker.status_changed.connect(on_status)
    show_hand = window.guide.show_hand

    def guide_shows(*args: object, **kwargs: object) -> None:
        show_hand(*args, **kwargs)  # type: ignore[arg-type]
        lit.add(window.guide.lit or "")

    window.guide.show_hand = guide_shows  # type: ignore[method-assign]
    try:
        qtbot.waitUntil(lambda: window.device_worker.device is not None and window._demo_act is not None,
                        timeout=60000)
        device = window.device_worker.device
        assert window.control_worker.mapping_name == "cartesian"
        start_m, _ = device.object_pose("cube")
        act = window._demo_act((640, 480))
        assert isinstance(act, CartesianDemoHand)
        # the source plays the Panda's act (built on its own thread)
        qtbot.waitUntil(lambda: isinstance(getattr(window.tracking_worker._source, "hand", None),
                                           CartesianDemoHand), timeout=10000)
        source = window.tracking_worker._source
        highest = [start_m[2]]

        def act_time_s() -> float:
            # the act's own clock: a machine too busy to track 30 frames a second plays it slower
            return (source._count - source._script_start_count) / source.fps

        def lifted_or_over() -> bool:
            highest[0] = max(highest[0], float(device.object_pose("cube")[0][2]))
            return (highest[0] > start_m[2] + LIFTED_M and "transport" in modes) or act_time_s() > act.duration_s

        qtbot.waitUntil(lifted_or_over, timeout=int(1000 * 4 * act.duration_s))
        stats = window.control_worker._live.stats
        # a control step late by 80 ms makes the live loop hold the arm (and re-anchor the clutch):
        # on a machine that busy the count of holds says so
        assert highest[0] > start_m[2] + LIFTED_M and "transport" in modes, (
            f"after {act_time_s():.1f} s of the act: modes {modes}, cube rose {highest[0] - start_m[2]:.3f} m; "
            f"live loop: {stats.commands} commands, {stats.holds} holds")
        assert modes[0] == "approach" and "grasp" in modes
        assert modes.index("grasp") < modes.index("transport")
        # the cube went up with the gripper, not knocked about on the platform
        position, _ = device.object_pose("cube")
        assert np.linalg.norm(position[:2] - start_m[:2]) < 0.25
        # the first-run guide lit the steps the hand did
        assert {"pose", "pinch"} <= lit
    finally:
        window.close()
    assert wait_threads_gone() == []


def test_the_arm_decides_the_act() -> None:
    """The Cartesian act for an arm the Cartesian mapping drives in a scene with a cube and a
    target, mapped through the calibration's transform or the mapping's default; else Seed B's."""
    from types import SimpleNamespace

    from handteach.gui.tracking_worker import demo_act_for_arm
    from handteach.mapping.workspace import WorkspaceTransform
    from handteach.robot.profile import load_profile
    from handteach.robot.scene import load_scene

    profile = load_profile("panda")
    q_home = np.asarray(profile.home_rad, dtype=float)
    state = SimpleNamespace(q_rad=q_home)
    arm = SimpleNamespace(profile=profile, scene=load_scene("seed_b_panda"), state=lambda: state)
    assert demo_act_for_arm(arm, "joint", None, q_home, 2.5) is None
    assert demo_act_for_arm(None, "cartesian", None, q_home, 2.5) is None
    assert demo_act_for_arm(SimpleNamespace(profile=profile, scene=load_scene("table")), "cartesian", None,
                            q_home, 2.5) is None
    assert demo_act_for_arm(SimpleNamespace(profile=profile), "cartesian", None, q_home, 2.5) is None   # a real arm
    uncalibrated = demo_act_for_arm(arm, "cartesian", None, q_home, 2.5)
    calibrated = demo_act_for_arm(arm, "cartesian", WorkspaceTransform(scale=2.5), q_home, 2.5)
    assert uncalibrated is not None and calibrated is not None
    act, scaled = uncalibrated((640, 480)), calibrated((640, 480))
    assert isinstance(act, CartesianDemoHand) and act.transform.scale == 1.0 and scaled.transform.scale == 2.5
    assert act._keys[0].hold_s == 1.0   # the arm stands at home already: the short lead-in
    state.q_rad = q_home + 0.2          # still on its way home: the fist lasts until it is there
    assert uncalibrated((640, 480))._keys[0].hold_s == 2.5


def test_each_run_of_the_act_finds_the_cube_where_it_was_placed_but_not_during_a_replay(qtbot) -> None:
    """The act reaches for the cube where the scene placed it, run after run: when a run begins, a
    simulator's parts go back there (a second run grasped thin air, the first having put the cube
    down on the destination). A replay owns the arm and its scene: then nothing is set out."""
    from handteach.teach.playback import PLAYBACK

    window = _open_window(qtbot, "px100")
    try:
        qtbot.waitUntil(lambda: window.device_worker.device is not None and window.tracking_worker is not None
                        and window.tracking_worker._source is not None, timeout=60000)
        device = window.device_worker.device
        placed_m = np.asarray(device.placed_object_poses()["cube"][0])
        away_m = np.asarray(window.device_worker.device.scene.target.position_m) + np.array([0.0, 0.0, 0.02])

        def put_cube_away() -> None:
            device.restore_objects({"cube": (away_m, np.array([0.0, 0.0, 0.0, 1.0]))})
            qtbot.waitUntil(lambda: np.linalg.norm(device.object_pose("cube")[0][:2] - away_m[:2]) < 0.01,
                            timeout=3000)

        def cube_at_placement() -> bool:
            return bool(np.linalg.norm(device.object_pose("cube")[0] - placed_m) < 0.01)

        put_cube_away()
        assert window.tracking_worker.restart_demo_act()
        qtbot.waitUntil(cube_at_placement, timeout=5000)
        # a replay holds the arm: the act's next run leaves the parts where the replay has them
        put_cube_away()
        device.arm_control.take(PLAYBACK)
        try:
            assert window.tracking_worker.restart_demo_act()
            begun = window.tracking_worker._source.acts_begun
            qtbot.waitUntil(lambda: window.tracking_worker._source.acts_begun > begun, timeout=5000)
            qtbot.wait(1000)
            assert not cube_at_placement()
        finally:
            device.arm_control.release(PLAYBACK)
    finally:
        window.close()
    assert wait_threads_gone() == []
