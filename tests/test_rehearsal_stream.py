"""A rehearsal streams the simulated twin's poses as it plays (the ghost in the 3D view) and ends
with None; a stop during the rehearsal ends it at once and the real arm never moves."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from handteach.robot.profile import load_profile
from handteach.teach.demonstration import DemoInfo, Demonstration, DemoStep
from handteach.teach.playback import PlaybackOptions, Player, rehearse
from test_replay_safety import _ArmStandIn


def _demo(profile, rng) -> Demonstration:
    demo = Demonstration(DemoInfo(profile.name, profile.arm_joints, "test", "now"))
    q = profile.home_rad.copy()
    for k in range(int(rng.integers(4, 8))):
        q = np.clip(q + rng.uniform(-0.25, 0.25, profile.dof), 0.7 * profile.lower_rad, 0.7 * profile.upper_rad)
        demo.append(DemoStep(0.3 * k, q.copy(), False))
    return demo


@pytest.mark.parametrize("seed", range(2))
def test_rehearsal_streams_the_twins_poses_along_the_demonstration(seed):
    profile = load_profile("px100")
    rng = np.random.default_rng(seed)
    demo = _demo(profile, rng)
    arm = _ArmStandIn(profile)
    arm.connect()
    try:
        start = arm.state().q_rad.copy()
        poses: list[tuple[float, np.ndarray]] = []
        rehearsal = rehearse(demo, arm, "table", PlaybackOptions(approach_time_s=2.0, step_time_s=0.3),
                             on_pose=lambda t, q: poses.append((t, q)))
        assert rehearsal.ok, rehearsal.result.failed
        times = np.array([t for t, _ in poses])
        assert np.all(np.diff(times) > 0)                     # sim time moves on, slice by slice
        assert np.max(np.diff(times)) <= 0.05 + 1e-6          # at least every 50 ms of sim time
        # from the real arm's pose to the demonstration's last step
        assert np.max(np.abs(poses[0][1] - start)) < 0.02
        assert np.max(np.abs(poses[-1][1] - demo.steps[-1].q_rad)) < 0.03
        assert np.max(np.abs(arm.state().q_rad - start)) < 0.01     # the real arm did not move
        assert "rehearsal in simulation ok" in rehearsal.verdict()
    finally:
        arm.disconnect()


def test_a_stop_during_the_rehearsal_ends_it_and_the_arm_never_moves():
    profile = load_profile("px100")
    demo = _demo(profile, np.random.default_rng(5))
    arm = _ArmStandIn(profile)
    arm.connect()
    try:
        start = arm.state().q_rad.copy()
        player = Player(arm, PlaybackOptions(approach_time_s=2.0, step_time_s=0.3))
        seen: list[object] = []
        stopped_at = threading.Event()

        def observer(q) -> None:  # type: ignore[no-untyped-def]
            seen.append(q)
            if len(seen) == 5:
                player.stop()          # the operator presses STOP while the ghost moves
                stopped_at.set()

        player.rehearsal_observer = observer
        result = player.play(demo)
        assert stopped_at.is_set() and result.stopped and not result.ok
        assert seen[-1] is None                                    # the ghost went with it
        assert len(seen) <= 5 + 3                                  # ended within a slice or two
        assert result.rehearsal is not None and result.rehearsal.stopped
        assert np.max(np.abs(arm.state().q_rad - start)) < 0.01
    finally:
        arm.disconnect()
