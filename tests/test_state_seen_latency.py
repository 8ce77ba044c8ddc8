""""Device state seen" is when the measured joints first show a command (half-way there, or within
2 mrad), on a later read of the arm's state; a command whose effect never shows is counted apart.
Checked on random synthetic motions and on the simulated PX100 driven by the demo hand through the
live loop, where the figure grows with the arm's moving time and lands in the recording's steps."""

from __future__ import annotations

import numpy as np
import pytest

from handteach.teach.latency import UNSEEN_REASONS, CommandEffectWatch


@pytest.mark.parametrize("seed", range(20))
def test_a_command_shows_on_the_first_read_half_way_there(seed):
    rng = np.random.default_rng(seed)
    dof = int(rng.integers(2, 8))
    q_from = rng.uniform(-1, 1, dof)
    q_cmd = q_from + rng.uniform(-0.5, 0.5, dof)
    travel_s = float(rng.uniform(0.05, 1.0))
    sent_s = float(rng.uniform(0, 10))
    watch = CommandEffectWatch()
    assert watch.sent(0, sent_s, q_from, q_cmd) == []
    # the arm goes straight there at constant speed; reads come at random intervals
    reads = sent_s + np.cumsum(rng.uniform(0.001, 0.05, 200))
    resolved = []
    for t in reads:
        u = min(max((t - sent_s) / travel_s, 0.0), 1.0)
        resolved = watch.observe(float(t), q_from + u * (q_cmd - q_from))
        if resolved:
            break
    assert len(resolved) == 1 and resolved[0].seq == 0 and resolved[0].unseen is None
    first_half = reads[np.argmax(reads >= sent_s + 0.5 * travel_s)]
    # the first read at or after the half-way time (within the tolerance's worth earlier)
    tolerance_s = travel_s * watch.tolerance_rad / float(np.max(np.abs(q_cmd - q_from)))
    seen_at = sent_s + resolved[0].state_s
    assert seen_at <= first_half + 1e-9
    assert seen_at >= sent_s + 0.5 * travel_s - tolerance_s - 1e-9 or seen_at == reads[0]


def test_superseded_held_and_no_motion_are_counted_apart():
    rng = np.random.default_rng(7)
    watch = CommandEffectWatch()
    q = np.zeros(4)
    # a command that asks for less than the tolerance: no motion, never a zero latency
    (nothing,) = watch.sent(0, 0.0, q, q + 0.001)
    assert nothing.state_s is None and nothing.unseen == "no_motion"
    # two commands in opposite directions; the arm follows the second only
    watch.sent(1, 0.0, q, q + np.array([0.3, 0, 0, 0]))
    watch.sent(2, 0.01, q, q - np.array([0.3, 0, 0, 0]))
    assert watch.observe(0.05, q - np.array([0.05, 0, 0, 0])) == []
    out = watch.observe(0.1, q - np.array([0.2, 0, 0, 0]))
    assert [(s.seq, s.unseen) for s in out] == [(1, "superseded"), (2, None)]
    assert out[1].state_s == pytest.approx(0.09)
    # a hold ends what still waits
    watch.sent(3, 0.2, q, q + rng.uniform(0.1, 0.2, 4))
    assert [(s.seq, s.unseen) for s in watch.drop_all("held")] == [(3, "held")]
    assert watch.pending == 0
    # a read at the very time of the send does not count: only later reads do
    watch.sent(4, 1.0, q, q + 0.1)
    assert watch.observe(1.0, q + 0.1) == []
    assert watch.observe(1.001, q + 0.1)[0].state_s == pytest.approx(0.001)
    assert set(UNSEEN_REASONS) >= {"superseded", "held", "no_motion", "timeout"}


def _drive(profile, moving_time_s: float, rng, library, name: str):
    """The demo hand acting random Seed-B poses, 30 frames a second, on the simulated PX100 on the
    fast clock (its own time is the loop's clock); the state is read between frames as the GUI's
    watchdog does. Returns the command events, the state events and the recording's path."""
    from handteach.devices.sim import SimDevice
    from handteach.mapping.seed_b import SeedBMapping
    from handteach.robot.pick_place import JointTarget
    from handteach.teach.demonstration import DemoInfo
    from handteach.teach.live import LiveControlConfig, LiveController
    from handteach.teach.machine import TeachMachine
    from handteach.tracking.demo_hand import DemoHand, demo_script_from_joint_targets

    lo, hi = profile.lower_rad, profile.upper_rad
    targets = [JointTarget(tuple(rng.uniform(0.6 * lo + 0.4 * profile.home_rad, 0.6 * hi + 0.4 * profile.home_rad)),
                           move_s=float(rng.uniform(0.6, 1.0)), hold_s=0.3) for _ in range(3)]
    hand = DemoHand(demo_script_from_joint_targets(targets, lead_in_s=0.3))
    device = SimDevice(profile, realtime=False)
    device.connect()
    commands, states = [], []
    try:
        clock = lambda: float(device.state().time_s)  # noqa: E731
        controller = LiveController(device, SeedBMapping(profile=profile),
                                    LiveControlConfig(moving_time_s=moving_time_s), clock=clock)
        teach = TeachMachine(lambda: DemoInfo(profile.name, profile.arm_joints, "test", "now"),
                             lambda info, on_error: library.create_writer(info, name, on_error=on_error))
        controller.add_observer(teach.on_command)
        controller.add_state_observer(teach.on_state_seen)
        controller.add_observer(commands.append)
        controller.add_state_observer(states.append)
        assert teach.press("R").accepted
        t0 = clock()
        frame = 0
        while clock() - t0 < hand.duration_s:
            observation = hand.observation_at(clock() - t0, clock(), frame)
            controller.step(observation)
            frame += 1
            for _ in range(3):            # reads between frames, as the window's watchdog tick does
                device.advance(1.0 / 90.0)
                controller.watchdog()
        controller.hold()
        assert teach.press("R").accepted
        assert teach.wait_recorder_closed(10.0)
        return commands, states, teach.last_path
    finally:
        device.disconnect()


@pytest.mark.parametrize("seed", range(2))
def test_state_seen_on_the_simulated_arm_grows_with_its_moving_time(seed):
    from handteach.robot.profile import load_profile
    from handteach.teach.store import DemoLibrary, read_demonstration

    profile = load_profile("px100")
    library = DemoLibrary()
    medians = []
    for moving_time_s in (0.3, 1.0):
        commands, states, path = _drive(profile, moving_time_s, np.random.default_rng(seed), library,
                                        f"seen-{seed}-{moving_time_s}")
        assert len(commands) >= 30
        # every command sent is resolved exactly once: seen, or unseen with a reason
        assert sorted(s.seq for s in states) == sorted(c.seq for c in commands)
        seen = {s.seq: s for s in states if s.state_s is not None}
        assert len(seen) >= 10
        assert all(s.unseen in UNSEEN_REASONS for s in states if s.state_s is None)
        by_seq = {c.seq: c for c in commands}
        for seq, s in seen.items():
            assert s.state_s > 0
            assert s.state_s >= by_seq[seq].stages_s["command"]
            assert set(by_seq[seq].stages_s) == {"landmarks", "mapping", "command"}
        medians.append(float(np.median([s.state_s for s in seen.values()])))
        # the recording keeps it per step: "state" where seen, the reason where not
        demo = read_demonstration(path)
        assert len(demo.steps) == len(commands)
        for step, command in zip(demo.steps, commands, strict=True):
            s = next(x for x in states if x.seq == command.seq)
            if s.state_s is not None:
                assert step.latency_s["state"] == pytest.approx(s.state_s, abs=1e-6) and step.state_unseen is None
            else:
                assert "state" not in step.latency_s and step.state_unseen == s.unseen
    fast, slow = medians
    assert slow > 1.5 * fast, medians
