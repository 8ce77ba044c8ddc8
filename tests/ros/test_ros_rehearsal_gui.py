"""The window over ROS: P on a real arm's first replay rehearses in simulation first, shown as a
moving ghost arm while the arm waits; the ghost goes when the rehearsal ends, then the arm moves."""

from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from PySide6 import QtCore  # noqa: E402

# as the application does: GL views in several windows share their GL resources
QtCore.QCoreApplication.setAttribute(QtCore.Qt.ApplicationAttribute.AA_ShareOpenGLContexts)

pytestmark = pytest.mark.timeout(180)


def test_p_shows_the_rehearsal_as_a_moving_ghost_before_the_arm_moves(ros_master, ros_sim_factory, qtbot) -> None:
    from handteach.gui.main_window import MainWindow
    from handteach.robot.profile import load_profile
    from handteach.teach.demonstration import DemoInfo, Demonstration, DemoStep
    from handteach.teach.store import DemoLibrary, write_demonstration

    profile = load_profile("px100")
    rng = np.random.default_rng(int(time.time()) % 1000)
    ros_sim_factory("px100")
    w = MainWindow(robot="px100", backend="ros", source="demo", connect=False, start_source=False,
                   remember=False, ros_master=ros_master.uri)
    qtbot.addWidget(w)
    w.show()
    qtbot.waitExposed(w)
    try:
        w.connect_device("ros", "px100")
        qtbot.waitUntil(lambda: w.device_worker.device is not None and w.device_worker.device.connected
                        and w.control_worker.teach is not None and w.control_worker.teach.player is not None,
                        timeout=20000)
        device = w.device_worker.device
        # the connect's home move is over before the demonstration starts from there
        qtbot.waitUntil(lambda: float(np.max(np.abs(device.state().q_rad - profile.home_rad))) < 0.01,
                        timeout=15000)
        demo = Demonstration(DemoInfo(profile.name, profile.arm_joints, "test", "now", nominal_rate_hz=30.0))
        waist_end = float(rng.uniform(0.5, 0.9)) * rng.choice([-1.0, 1.0])
        for k in range(6):
            q = profile.home_rad + np.array([waist_end * (k + 1) / 6, rng.uniform(-0.1, 0.1), 0.0, 0.0])
            demo.append(DemoStep(0.5 * k, q, False))
        library = DemoLibrary()
        write_demonstration(library.path_of("sweep"), demo)
        w.demos_panel.refresh_requested.emit()
        qtbot.waitUntil(lambda: w.demos_panel.names() == ["sweep"], timeout=5000)
        w.demos_panel.list.setCurrentRow(0)
        qtbot.waitUntil(lambda: w.control_worker.teach.snapshot().selected == "sweep", timeout=5000)

        ee = profile.ee_frame
        frames: list[tuple[float, np.ndarray | None, np.ndarray]] = []   # (time, ghost EE pose, arm q)
        draw = w.robot_view.set_ghost_poses

        def recording_ghost(poses):  # type: ignore[no-untyped-def]
            frames.append((time.monotonic(), None if poses is None else np.array(poses[ee]),
                           np.array(device.state().q_rad)))
            draw(poses)

        w.robot_view.set_ghost_poses = recording_ghost   # the window calls it on its GUI thread
        emitted_s: list[float] = []    # when the control worker sent each ghost (its own thread)
        w.control_worker.rehearsal_ghost.connect(lambda poses: emitted_s.append(time.monotonic())
                                                 if poses is not None else None,
                                                 QtCore.Qt.ConnectionType.DirectConnection)
        messages: list[str] = []
        w.statusBar().messageChanged.connect(messages.append)
        start_q = np.array(device.state().q_rad)

        w.activateWindow()
        w.press_key("p")
        qtbot.waitUntil(lambda: any(m.startswith("rehearsal in simulation ok") for m in messages), timeout=30000)
        ghosts = [(t, pose, q) for t, pose, q in frames if pose is not None]
        assert len(ghosts) >= 3, f"{len(ghosts)} rehearsal ghost frames"
        # the ghost moved: its end effector went along the sweep, not one pose repeated
        ee_positions = np.array([pose[:3, 3] for _, pose, _ in ghosts])
        assert np.max(np.linalg.norm(ee_positions - ee_positions[0], axis=1)) > 0.05
        assert len({tuple(np.round(p, 4)) for p in ee_positions}) >= 3
        # ... while the real arm waited
        for _, _, q in ghosts:
            assert np.max(np.abs(q - start_q)) < 0.01
        # at most 30 ghost frames a second go to the window: no signal per physics step
        assert len(emitted_s) == len(ghosts)
        assert (len(emitted_s) - 1) / (emitted_s[-1] - emitted_s[0]) <= 30.0
        # uncapped, the twin's slices would come a few ms apart; a stamp taken after the emit can be
        # late by a thread switch on a busy machine (one interval of 15 ms was seen), so allow 20 ms
        assert float(np.min(np.diff(emitted_s))) >= 1.0 / 30.0 - 0.020
        # the rehearsal's end takes the ghost away
        assert frames[-1][1] is None or any(pose is None for _, pose, _ in frames[len(ghosts):])
        assert not w.robot_view.ghost_shown
        assert any("rehearsing in simulation" in m for m in messages)
        assert messages.index(next(m for m in messages if "rehearsing in simulation" in m)) < messages.index(
            next(m for m in messages if m.startswith("rehearsal in simulation ok")))

        # then the real arm plays it
        qtbot.waitUntil(lambda: w.control_worker.teach.snapshot().state.value == "idle", timeout=40000)
        result = w.control_worker.teach.last_result
        assert result is not None and result.ok, result.failed if result else None
        assert result.rehearsal is not None and result.rehearsal.ok
        # the last command's move may still be under way when the replay reports its end (on a busy
        # machine the arm was 0.086 rad short at that moment): it must arrive there
        qtbot.waitUntil(lambda: np.max(np.abs(device.state().q_rad - demo.steps[-1].q_rad)) < 0.03, timeout=15000)
        assert not w.robot_view.ghost_shown
    finally:
        w.close()
