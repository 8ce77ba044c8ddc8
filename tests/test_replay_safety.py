"""A replay whose arm meets an obstacle the recording did not know stops within the drift
threshold and holds; the reason is reported and logged beside the recording. A clean replay
never trips the watchdog; the speed scale stretches the replay; a rehearsal runs on the
simulated twin."""

from __future__ import annotations

import json

import numpy as np
import pytest

from handteach.cli import main
from handteach.devices.base import Device
from handteach.devices.sim import SimDevice
from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import load_profile
from handteach.teach.demonstration import DemoInfo, Demonstration, DemoStep
from handteach.teach.playback import PlaybackOptions, Player, rehearse
from handteach.teach.store import DemoLibrary, write_demonstration


@pytest.fixture(scope="module")
def px100():
    return load_profile("px100")


def _sweep(profile, waist_from, waist_to, arm, n=9, dt_s=0.5) -> Demonstration:
    demo = Demonstration(DemoInfo(profile.name, profile.arm_joints, "test", "now"))
    for k in range(n):
        demo.append(DemoStep(k * dt_s, np.array([waist_from + (waist_to - waist_from) * k / (n - 1), *arm]), False))
    return demo


def _block(sim: SimDevice, waist_rad: float, radius_m: float) -> None:
    """A post the recording never saw, standing in the sweep."""
    c = sim.client
    shape = c.createCollisionShape(c.GEOM_BOX, halfExtents=[0.015, 0.015, 0.12])
    c.createMultiBody(0, shape, -1, [radius_m * np.cos(waist_rad), radius_m * np.sin(waist_rad), 0.12])


@pytest.mark.parametrize("seed", range(3))
def test_blocked_replay_stops_within_threshold_and_holds(seed, px100):
    rng = np.random.default_rng(seed)
    arm = [rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), 0.0]
    demo = _sweep(px100, -0.9, 0.9, arm)
    reach = float(np.hypot(*RobotModel(px100).frame_position(np.array([0.0, *arm]))[:2]))
    post_waist = rng.uniform(-0.2, 0.4)
    options = PlaybackOptions(drift_joint_rad=rng.uniform(0.08, 0.2), drift_ee_m=rng.uniform(0.02, 0.05))
    sim = SimDevice(px100, scene="table")
    sim.connect()
    try:
        _block(sim, post_waist, 0.7 * reach)
        events = []
        result = Player(sim, options).play(demo, on_event=events.append)
        assert result.drift is not None and not result.ok
        drift = result.drift
        # stopped as soon as either measure crossed its threshold (within one watch interval's motion)
        over_joint = drift.joint_drift_rad - options.drift_joint_rad
        over_ee = drift.ee_drift_m - options.drift_ee_m
        assert max(over_joint, over_ee) > 0
        assert over_joint < 0.03 or over_ee < 0.005
        assert drift.cause == "blocked" and "blocked" in drift.reason
        # the arm did not pass the post: its waist is short of it
        assert sim.state().q_rad[0] < post_waist
        assert [e.kind for e in events][-1] == "drift" and events[-1].message == drift.reason
        stopped = sim.state().q_rad.copy()
        sim.advance(0.3)          # the brake's own settling against the post
        held = sim.state().q_rad.copy()
        assert np.max(np.abs(held - stopped)) < 0.06   # braking from the drift speed, pressed on the post
        sim.advance(1.5)
        assert np.max(np.abs(sim.state().q_rad - held)) < 0.01    # holds where it stopped (servo creep only)
    finally:
        sim.disconnect()


@pytest.mark.parametrize("seed", range(3))
def test_clean_replay_never_trips_and_speed_scale_stretches_it(seed, px100):
    rng = np.random.default_rng(10 + seed)
    arm = [rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-0.5, 0.5)]
    demo = _sweep(px100, rng.uniform(-1.0, 0.0), rng.uniform(0.2, 1.2), arm, n=6)
    durations = []
    for scale in (1.0, float(rng.uniform(0.3, 0.6))):
        sim = SimDevice(px100, scene="table")
        sim.connect()
        try:
            events = []
            result = Player(sim, PlaybackOptions(speed_scale=scale)).play(demo, on_event=events.append)
            assert result.ok, result.failed
            assert result.max_joint_drift_rad < 0.05 and result.max_ee_drift_m < 0.01
            start = next(e.time_s for e in events if e.kind == "cycle_start")
            end = next(e.time_s for e in events if e.kind == "cycle_done")
            durations.append((scale, end - start))
            assert np.max(np.abs(sim.state().q_rad - demo.steps[-1].q_rad)) < 0.02
        finally:
            sim.disconnect()
    (s1, d1), (s2, d2) = durations
    assert d2 == pytest.approx(d1 * s1 / s2, rel=0.1)


def test_speed_scale_outside_10_to_100_percent_is_refused():
    for bad in (0.05, 1.5, float("nan")):
        with pytest.raises(ValueError, match="speed scale"):
            PlaybackOptions(speed_scale=bad)


def test_rehearsal_runs_on_the_simulated_twin(px100):
    demo = _sweep(px100, -0.5, 0.5, [0.0, 0.0, 0.0], n=5)
    arm = SimDevice(px100, scene="table", realtime=False)
    arm.connect()
    try:
        before = arm.state()
        rehearsal = rehearse(demo, arm, "table")
        assert rehearsal.ok and len(rehearsal.trace_q_rad) >= 5
        # the ghost ended at the last step; the connected arm did not move
        assert np.max(np.abs(rehearsal.trace_q_rad[-1] - demo.steps[-1].q_rad)) < 0.05
        assert np.allclose(arm.state().q_rad, before.q_rad) and arm.state().time_s == before.time_s
    finally:
        arm.disconnect()


def test_drift_stop_is_logged_beside_the_recording(capsys, px100, monkeypatch):
    """Through ``handteach play``: a scene with an obstacle the recording did not have."""
    import handteach.devices.sim as sim_module

    library = DemoLibrary()
    demo = _sweep(px100, -0.9, 0.9, [0.0, 0.0, 0.0])
    write_demonstration(library.path_of("sweep"), demo)
    reach = float(np.hypot(*RobotModel(px100).frame_position(np.zeros(4))[:2]))
    original_connect = sim_module.SimDevice.connect

    def connect_then_block(self):   # someone put a post on the table after the preflight
        original_connect(self)
        _block(self, 0.1, 0.7 * reach)

    monkeypatch.setattr(sim_module.SimDevice, "connect", connect_then_block)
    code = main(["play", "sweep", "--scene", "table", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 1 and out["drift"]["cause"] == "blocked"
    replays = library.review("sweep").replays
    assert replays[-1]["kind"] == "replay" and replays[-1]["drift"]["reason"] == out["drift"]["reason"]
    code = main(["demos", "show", "sweep", "--json"])
    shown = json.loads(capsys.readouterr().out)
    assert shown["replays"][-1]["drift"]["cause"] == "blocked"


class _ArmStandIn(Device):
    """A real arm as the player sees one: a wall-clock device with no simulator clock of its own.
    (Hardware cannot exist here; the realtime simulated arm stands behind the same interface.)"""

    def __init__(self, profile) -> None:
        super().__init__(profile)
        self._sim = SimDevice(profile, scene="table", realtime=True)

    def connect(self) -> None:
        self._sim.connect()

    def disconnect(self) -> None:
        self._sim.disconnect()

    @property
    def connected(self) -> bool:
        return self._sim.connected

    def state(self):
        return self._sim.state()

    def move_to(self, q_rad, moving_time_s=2.0, blocking=True):
        return self._sim.move_to(q_rad, moving_time_s, blocking)

    def set_gripper(self, width_m, blocking=False):
        return self._sim.set_gripper(width_m, blocking)

    def stop(self) -> None:
        self._sim.stop()


def test_first_replay_on_a_real_arm_is_rehearsed_once(px100):
    from handteach.teach.playback import is_real_arm

    arm = _ArmStandIn(px100)
    arm.connect()
    try:
        assert is_real_arm(arm)
        start = px100.sleep_rad
        demo = Demonstration(DemoInfo(px100.name, px100.arm_joints, "test", "now"))
        for k in range(3):
            demo.append(DemoStep(0.2 * k, start + np.array([0.1 * (k + 1), 0.1, -0.1, 0.0]), False))
        player = Player(arm, PlaybackOptions(approach_time_s=2.0, step_time_s=0.2))
        before = arm.state().q_rad.copy()
        kinds: list[str] = []
        moved_during_rehearsal: list[float] = []

        def on_event(event) -> None:
            kinds.append(event.kind)
            if event.kind == "rehearsal_done":
                moved_during_rehearsal.append(float(np.max(np.abs(arm.state().q_rad - before))))

        result = player.play(demo, on_event=on_event)
        assert result.ok, result.failed
        assert kinds.index("rehearsal") < kinds.index("rehearsal_done") < kinds.index("approach")
        assert result.rehearsal is not None and result.rehearsal.ok
        assert moved_during_rehearsal[0] < 0.01           # the real arm waited for the rehearsal
        assert player.last_rehearsal is not None and len(player.last_rehearsal.trace_q_rad) >= 3
        assert np.max(np.abs(arm.state().q_rad - demo.steps[-1].q_rad)) < 0.03
        kinds.clear()
        again = player.play(demo, on_event=on_event)
        assert again.ok and "rehearsal" not in kinds and again.rehearsal is None
    finally:
        arm.disconnect()
