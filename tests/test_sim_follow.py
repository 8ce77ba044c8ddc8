"""Both simulated arms follow: random targets reached, limits held under fuzzing, blocked
moves recovered, the live stream followed, a cube held in the Panda's gripper.

In a scene, random targets are drawn only where the straight joint path from the previous
target keeps 1 cm clear of the ground and the scene's objects (a teleported copy of the arm
checks it: runs.sim_follow.PathChecker).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from handteach.devices.sim import SimConfig, SimDevice
from handteach.robot.ik import solve_ik
from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import RobotProfile, load_profile
from handteach.robot.scene import Scene, load_scene
from handteach.runs.sim_follow import (
    PathChecker,
    fuzz_limits,
    limit_excursion_rad,
    middle_of_range,
    reach_errors_rad,
    reachable_targets,
    stream_follow,
)

ROBOTS = ("px100", "panda")
REACH_TOLERANCE_RAD = 5e-3
BEYOND_LIMIT_TOLERANCE_RAD = 5e-3


def _hand_in_the_table(home_rad: np.ndarray) -> np.ndarray:
    """The Panda leaning forward with its hand 7 cm below the table top."""
    q = home_rad.copy()
    q[1], q[3], q[5] = 1.4, -0.78, 1.69
    return q


def _free_space(robot: str) -> SimDevice:
    device = SimDevice(load_profile(robot), scene="table", config=SimConfig(with_ground=False))
    device.connect()
    return device


class StepWatch:
    """Reads the arm after every physics step: the furthest past a limit, with and without contact."""

    def __init__(self, device: SimDevice) -> None:
        self.device = device
        self.worst_rad = 0.0
        self.worst_free_rad = 0.0     # while no link has touched anything for CONTACT_MEMORY_S
        self.steps = 0
        self.contact_steps = 0         # steps with an arm link touching the scene
        self.nearest_limit_in_contact_rad = np.inf   # a joint's closest approach to a limit at such a step
        self._last_contact_s = -np.inf
        self.remove = device.add_step_listener(self._measure)

    CONTACT_MEMORY_S = 0.1   # a link scraping the table bounces: off contact for a step or two

    def _measure(self) -> None:
        device = self.device
        out = limit_excursion_rad(device.profile, device.state().q_rad)
        self.steps += 1
        self.worst_rad = max(self.worst_rad, out)
        if device.client.getContactPoints(device.robot_id):
            self._last_contact_s = device.sim_time_s
            self.contact_steps += 1
            q = device.state().q_rad
            nearest = float(np.min(np.minimum(q - device.profile.lower_rad, device.profile.upper_rad - q)))
            self.nearest_limit_in_contact_rad = min(self.nearest_limit_in_contact_rad, nearest)
        if device.sim_time_s - self._last_contact_s > self.CONTACT_MEMORY_S:
            self.worst_free_rad = max(self.worst_free_rad, out)


@pytest.mark.parametrize("robot,seed", [("px100", 101), ("panda", 102), ("panda", 103)])
def test_random_targets_are_reached_in_free_space(robot: str, seed: int) -> None:
    device = _free_space(robot)
    rng = np.random.default_rng(seed)
    targets = [middle_of_range(device.profile, rng) for _ in range(8)]
    watch = StepWatch(device)
    errors = reach_errors_rad(device, targets)
    device.disconnect()
    assert np.max(errors) <= REACH_TOLERANCE_RAD, f"errors [mrad]: {np.round(errors * 1e3, 3)}"
    assert watch.worst_rad <= BEYOND_LIMIT_TOLERANCE_RAD


@pytest.mark.parametrize("robot,scene,seed", [("px100", "seed_b", 201), ("panda", "table", 202),
                                              ("panda", "seed_b", 203)])
def test_random_collision_free_targets_are_reached_in_a_scene(robot: str, scene: str, seed: int) -> None:
    profile = load_profile(robot)
    device = SimDevice(profile, scene=scene)
    device.connect()
    rng = np.random.default_rng(seed)
    targets = reachable_targets(profile, scene, device.config, device.state().q_rad, 8, rng)
    assert len(targets) == 8
    errors = reach_errors_rad(device, targets)
    device.disconnect()
    assert np.max(errors) <= REACH_TOLERANCE_RAD, f"errors [mrad]: {np.round(errors * 1e3, 3)}"


def test_the_path_checker_sees_the_ground() -> None:
    """The scene test's target filter is real: a pose with the Panda's hand in the table is not clear."""
    profile = load_profile("panda")
    checker = PathChecker(profile, "table", SimConfig())
    into_table = _hand_in_the_table(profile.home_rad)
    assert checker.pose_clear(profile.home_rad, 0.01)
    assert not checker.pose_clear(into_table, 0.01)
    assert not checker.path_clear(profile.home_rad, into_table)
    checker.close()


@pytest.mark.parametrize("robot,seed", [("px100", 301), ("panda", 302)])
def test_fuzzed_targets_never_take_the_arm_past_its_limits_in_free_space(robot: str, seed: int) -> None:
    device = _free_space(robot)
    watch = StepWatch(device)
    result = fuzz_limits(device, np.random.default_rng(seed), moves=120, blocking_share=0.15)
    assert result.refused == 24, "NaN and inf targets (one in five) are refused"
    assert watch.steps >= 3000 and watch.steps == result.steps
    assert watch.worst_rad <= BEYOND_LIMIT_TOLERANCE_RAD, f"{watch.worst_rad * 1e3:.2f} mrad past a limit"
    # and it still answers
    target = middle_of_range(device.profile, np.random.default_rng(seed + 1))
    report = device.move_to(target, 2.0, blocking=True)
    assert report.sent and "did not settle" not in report.message(), report.message()
    assert np.max(np.abs(device.state().q_rad - target)) <= REACH_TOLERANCE_RAD
    device.disconnect()


# 1001 and 1022: the Panda's hand pressed on the empty table with its joints at their stops,
# which levered the wrist 10 and 21 mrad past its stop before the blocked pin and the reflex
# (None: the arm's own scene, Seed B's platform and cube in front of it)
@pytest.mark.parametrize("robot,scene,seed", [("px100", None, 401), ("panda", None, 402), ("px100", None, 403),
                                              ("panda", "table", 1001), ("panda", "table", 1022)])
def test_fuzzed_targets_in_the_scene_keep_the_limits_and_the_arm_answers(robot: str, scene: str | None,
                                                                         seed: int) -> None:
    """Fuzzed targets drive the arm into the table and the platform, pressed there by its
    servos: at every step, in contact too, no joint is more than 5 mrad past its limit (the
    servo torque alone could not hold the PX100's wrist: it used to be folded 29 mrad past)."""
    profile = load_profile(robot)
    device = SimDevice(profile, scene=scene)
    device.connect()
    watch = StepWatch(device)
    fuzz_limits(device, np.random.default_rng(seed), moves=80, blocking_share=0.15)
    watch.remove()
    assert watch.contact_steps >= 200, "the fuzz pressed the arm on the table or the platform"
    assert watch.nearest_limit_in_contact_rad <= 1e-3, "in contact, a joint was pressed to its limit"
    assert watch.worst_rad <= BEYOND_LIMIT_TOLERANCE_RAD, f"{watch.worst_rad * 1e3:.2f} mrad past a limit"
    device.move_to(profile.home_rad, 3.0, blocking=True)
    device.advance(0.3)
    assert np.max(np.abs(device.state().q_rad - profile.home_rad)) <= REACH_TOLERANCE_RAD
    device.disconnect()


def test_the_px100_blocked_by_the_platform_stops_within_its_limits_and_answers() -> None:
    """The move that used to fold the PX100 past three limits and leave it stuck."""
    profile = load_profile("px100")
    device = SimDevice(profile, config=SimConfig(with_ground=False))   # Seed B's platform stays
    device.connect()
    device.set_joint_positions_now(np.array([0.97, 0.40, -1.36, -1.00]))
    device.advance(0.3)
    watch = StepWatch(device)
    report = device.move_to(np.array([0.77, 1.04, -1.14, -0.68]), 3.0, blocking=True)
    assert "did not settle" in report.message()
    assert any(device.client.getContactPoints(device.robot_id, device.object_ids[name])
               for name in ("platform", "cube")), "it rests on the platform or the cube on it"
    assert watch.worst_rad <= BEYOND_LIMIT_TOLERANCE_RAD
    report = device.move_to(profile.home_rad, 3.0, blocking=True)
    assert not report.notes, report.message()
    assert np.max(np.abs(device.state().q_rad - profile.home_rad)) <= 1e-3
    device.disconnect()


def test_the_panda_pressed_into_the_table_reports_it_and_answers() -> None:
    profile = load_profile("panda")
    device = SimDevice(profile, scene="table")   # nothing on the table between the hand and it
    device.connect()
    into_table = _hand_in_the_table(profile.home_rad)
    watch = StepWatch(device)
    report = device.move_to(into_table, 2.0, blocking=True)
    assert "did not settle" in report.message()
    assert device.client.getContactPoints(device.robot_id, device.object_ids["ground"])
    assert watch.worst_rad <= BEYOND_LIMIT_TOLERANCE_RAD
    report = device.move_to(profile.home_rad, 3.0, blocking=True)
    assert not report.notes, report.message()
    assert np.max(np.abs(device.state().q_rad - profile.home_rad)) <= 1e-3
    device.disconnect()


def _at_stops(profile: RobotProfile, at_upper: list[int]) -> np.ndarray:
    return np.where(np.array(at_upper, dtype=bool), profile.upper_rad, profile.lower_rad)


def _folded_and_swept_into_the_table(profile: RobotProfile) -> tuple[np.ndarray, np.ndarray]:
    """Every joint at a stop, then a move to other stops that sweeps the hand into the table
    (from fuzz seed 1022): without the reflex it pressed the Panda's wrist 3 mrad past its stop."""
    return _at_stops(profile, [0, 1, 0, 1, 1, 1, 1]), _at_stops(profile, [1, 0, 0, 0, 0, 0, 1])


def test_the_panda_pressing_a_stop_through_the_table_is_stopped_by_its_reflex_and_answers() -> None:
    profile = load_profile("panda")
    device = SimDevice(profile, scene="table")   # the sweep meets the table top, nothing on it
    device.connect()
    start, target = _folded_and_swept_into_the_table(profile)
    device.set_joint_positions_now(start)
    device.advance(0.3)
    assert not device.client.getContactPoints(device.robot_id), "it starts clear of the table"
    watch = StepWatch(device)
    start_s = device.sim_time_s
    report = device.move_to(target, 0.7, blocking=True)
    assert "collision reflex" in report.message() and "did not settle" not in report.message(), report.message()
    assert device.last_reflex is not None and "on ground" in device.last_reflex
    assert device.sim_time_s - start_s < report.moving_time_s, "the blocking move ended when the reflex stopped it"
    assert np.max(np.abs(device.state().q_rad - target)) > 0.1, "stopped short of the target"
    assert watch.worst_rad <= 2e-3, f"the reflex let a stop yield {watch.worst_rad * 1e3:.2f} mrad"
    stopped = device.state().q_rad
    device.advance(0.5)
    assert np.max(np.abs(device.state().q_rad - stopped)) <= 2e-3, "it holds where the reflex stopped it"
    report = device.move_to(profile.home_rad, 3.0, blocking=True)
    assert not report.notes, report.message()
    assert np.max(np.abs(device.state().q_rad - profile.home_rad)) <= 1e-3
    device.disconnect()


def test_the_same_move_in_free_space_is_not_stopped() -> None:
    """The reflex needs the contact: without the table the move reaches its stops."""
    device = _free_space("panda")
    start, target = _folded_and_swept_into_the_table(device.profile)
    device.set_joint_positions_now(start)
    report = device.move_to(target, 0.7, blocking=True)
    assert report.sent and not any("reflex" in n or "settle" in n for n in report.notes), report.message()
    assert device.last_reflex is None
    assert np.max(np.abs(device.state().q_rad - target)) <= REACH_TOLERANCE_RAD
    device.disconnect()


@pytest.mark.parametrize("robot,seed", [("px100", 501), ("panda", 502)])
def test_the_live_stream_is_followed_with_bounded_lag_and_no_ringing(robot: str, seed: int) -> None:
    device = _free_space(robot)
    result = stream_follow(device, np.random.default_rng(seed), trials=3)
    device.disconnect()
    # the quintic re-planned every frame over 0.3 s trails the hand by well under its moving time
    assert 0.05 <= result.lag_s <= 0.25, result
    assert result.overshoot_rad <= 3e-3, result
    assert result.reversals <= 1, result
    assert result.settled_error_rad <= 1e-3, result


@pytest.mark.parametrize("robot,seed", [("px100", 511), ("panda", 512)])
def test_the_live_stream_is_followed_in_the_arms_scene(robot: str, seed: int) -> None:
    """The same stream with the ground and the scene's objects in the physics (ramps drawn
    2 cm clear of them): gravity compensation, contacts and stops must not make it lag or ring."""
    profile = load_profile(robot)
    device = SimDevice(profile)
    device.connect()
    checker = PathChecker(profile, device.scene, device.config)
    assert checker.has_obstacles, "the arm's scene has a ground at least"
    watch = StepWatch(device)
    result = stream_follow(device, np.random.default_rng(seed), trials=3, checker=checker)
    checker.close()
    device.disconnect()
    assert result.contact_steps == 0, f"the streamed arm touched the scene: {result}"
    assert 0.05 <= result.lag_s <= 0.25, result
    assert result.overshoot_rad <= 3e-3, result
    assert result.reversals <= 1, result
    assert result.settled_error_rad <= 1e-3, result
    assert watch.worst_rad <= BEYOND_LIMIT_TOLERANCE_RAD


def test_the_seed_b_cube_stays_in_the_pandas_gripper_during_a_1_s_move() -> None:
    """Seed B's cube on Seed B's platform (raised to the Panda's hand at home), grasped,
    lifted 10 cm, then carried by a 1 s move of the waist and the elbow."""
    profile = load_profile("panda")
    model = RobotModel(profile)
    home_tcp = model.frame_pose(profile.home_rad)
    seed_b = load_scene("seed_b")
    cube_at = home_tcp[:3, 3]
    x_axis = home_tcp[:3, 0]
    yaw = float(np.arctan2(x_axis[1], x_axis[0]))
    edge = seed_b.get("cube").size_m[2]
    height = float(cube_at[2] - edge / 2)
    platform = dataclasses.replace(seed_b.get("platform"), size_m=(0.08, 0.08, height),
                                   position_m=(float(cube_at[0]), float(cube_at[1]), height / 2), yaw_rad=yaw)
    cube = dataclasses.replace(seed_b.get("cube"), position_m=tuple(map(float, cube_at)), yaw_rad=yaw)
    scene = Scene("panda-seed-b", "Seed B's cube on its platform, under the Panda's hand", (platform, cube))
    q_lift, err = solve_ik(model, cube_at + [0, 0, 0.10], profile.home_rad)
    assert err < 1e-4
    with SimDevice(profile, scene=scene) as sim:
        sim.set_joint_positions_now(profile.home_rad)    # the open fingers either side of the cube
        sim.advance(0.2)
        sim.close_gripper(blocking=True)
        assert sim.finger_contacts("cube") == 2
        assert sim.state().gripper_width_m > edge / 2, "the fingers stop on the cube, not closed"
        sim.move_to(q_lift, 1.0)
        lifted, _ = sim.object_pose("cube")
        assert lifted[2] - cube_at[2] >= 0.095, "the cube came up with the hand"

        def cube_in_hand() -> np.ndarray:
            T = model.frame_pose(sim.state().q_rad)
            return np.asarray(T[:3, :3].T @ (sim.object_pose("cube")[0] - T[:3, 3]))

        held = cube_in_hand()
        carry = q_lift.copy()
        carry[0] += 0.8        # swing the arm 46 degrees about its base ...
        carry[3] += 0.4        # ... and unfold the elbow
        report = sim.move_to(carry, 1.0, blocking=False)
        assert report.sent and not report.clipped and report.moving_time_s == 1.0
        slip_m = 0.0
        for _ in range(int(1.3 / sim.config.timestep_s)):
            sim.advance(sim.config.timestep_s)
            slip_m = max(slip_m, float(np.linalg.norm(cube_in_hand() - held)))
        assert np.max(np.abs(sim.state().q_rad - carry)) <= 1e-3
        assert sim.finger_contacts("cube") == 2
        assert slip_m <= 0.002, f"the cube slipped {slip_m * 1e3:.2f} mm in the gripper"


def test_the_sim_bench_section_prints_its_table_and_keys(capsys: pytest.CaptureFixture[str]) -> None:
    """``handteach bench --only sim --quick --json``: every key for both arms, and figures that
    agree with the tests above (speed is printed, not asserted)."""
    import json

    from handteach.cli import main

    assert main(["bench", "--only", "sim", "--quick", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)["sim"]
    assert set(result) == set(ROBOTS)
    for robot, figures in result.items():
        for key in ("reach_err_rad_p50", "reach_err_rad_max", "beyond_limit_rad_max", "stream_lag_ms",
                    "overshoot_rad", "stream_lag_scene_ms", "overshoot_scene_rad", "realtime_factor"):
            assert np.isfinite(figures[key]), (robot, key)
        assert figures["reach_err_rad_max"] <= REACH_TOLERANCE_RAD, robot
        assert figures["beyond_limit_rad_max"] <= BEYOND_LIMIT_TOLERANCE_RAD, robot
        assert figures["beyond_limit_free_rad_max"] <= figures["beyond_limit_rad_max"], robot
        assert 50.0 <= figures["stream_lag_ms"] <= 250.0, robot
        assert figures["stream_lag_scene_ms"] <= figures["stream_lag_ms"], robot
        assert figures["overshoot_scene_rad"] <= figures["overshoot_rad"] <= 3e-3, robot
        assert figures["realtime_factor"] > 0 and figures["moves"] == 6 and figures["fuzz_steps"] > 1000
    from handteach.bench import sim as bench

    table = bench.table(result)
    assert "stream lag [ms]" in table and "panda" in table.splitlines()[0]
