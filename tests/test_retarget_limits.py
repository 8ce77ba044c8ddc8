"""The retargeting QP never commands outside the joint position, velocity or acceleration
limits, whatever the target (far outside the workspace, NaN, inf), and refuses bad targets."""

from __future__ import annotations

import numpy as np
import pytest

from handteach.mapping.retarget import AccelerationLimit, PositionLimit, RetargetConfig, Retargeter, VelocityLimit
from handteach.mapping.retarget.joint_limits import FusedJointLimits
from handteach.mapping.retarget.state import KinematicState
from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import load_profile
from handteach.robot.scene import load_scene

DT_S = 1.0 / 30.0


def _random_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    quat = rng.normal(size=(n, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    w, x, y, z = quat.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=1)


# 10^5 random targets in all, split between the two arms; a share with the collision rows on
# (the Seed-B scene), where infeasible steps fall back to braking
@pytest.mark.parametrize(("robot", "count", "collision"),
                         [("px100", 52_000, False), ("panda", 40_000, False), ("px100", 8_000, True)])
def test_random_targets_keep_every_limit(robot: str, count: int, collision: bool) -> None:
    profile = load_profile(robot)
    scene = load_scene("seed_b") if collision else None
    retargeter = Retargeter(RobotModel(profile), scene, RetargetConfig(collision=collision, dt_s=DT_S))
    retargeter.reset(profile.home_rad)
    rng = np.random.default_rng(5)
    reach = 0.4 if robot == "px100" else 0.9
    positions = rng.uniform(-reach, reach, (count, 3))
    far = rng.random(count) < 0.3                      # far outside the workspace
    positions[far] *= rng.uniform(5.0, 50.0, (int(far.sum()), 1))
    rotations = _random_rotations(rng, count)
    # most targets last one step (the arm is yanked around), some a while (it accelerates,
    # cruises and brakes)
    hold = np.where(rng.random(count) < 0.8, 1, rng.integers(2, 15, count))
    bad = rng.random(count) < 0.05
    bad_values = rng.choice([np.nan, np.inf, -np.inf], int(bad.sum()))
    bad_where = rng.integers(0, 12, int(bad.sum()))    # a position or rotation entry
    q_out = np.empty((int(hold.sum()) + 1, profile.dof))
    q_out[0] = retargeter.q_rad
    k = 1
    refused = 0
    for i in range(count):
        T = np.eye(4)
        T[:3, :3] = rotations[i]
        T[:3, 3] = positions[i]
        if bad[i]:
            j = bad_where[refused]
            T[j // 4, j % 4] = bad_values[refused]       # a rotation or a position entry
            target_before = retargeter.position_task.target_m.copy()
            with pytest.raises(ValueError):
                retargeter.set_target(T)
            np.testing.assert_array_equal(retargeter.position_task.target_m, target_before)
            refused += 1
        else:
            retargeter.set_target(T)
        for _ in range(hold[i]):
            q_out[k] = retargeter.step(DT_S).q_rad
            k += 1
    assert refused == int(bad.sum())
    assert np.all(np.isfinite(q_out))
    tol = 1e-9
    assert np.all(q_out >= profile.lower_rad - tol) and np.all(q_out <= profile.upper_rad + tol)
    v = np.diff(q_out, axis=0) / DT_S
    assert np.all(np.abs(v) <= profile.velocity_rad_s * (1 + 1e-9) + tol)
    a = np.diff(v, axis=0) / DT_S
    # the stream starts at rest: v[0] itself is bounded by a * dt
    assert np.all(np.abs(v[0]) <= profile.acceleration_rad_s2 * DT_S + tol)
    assert np.all(np.abs(a) <= profile.acceleration_rad_s2 * (1 + 1e-9) + 1e-6)
    # and it went somewhere: the targets pulled the arm across its range
    assert np.ptp(q_out, axis=0).max() > 1.0


def _profile_limits(profile):
    """The solver's three joint limits for an arm (margin 0.02 rad), as separate limits."""
    return [PositionLimit(profile.lower_rad, profile.upper_rad, 0.02, profile.acceleration_rad_s2),
            VelocityLimit(profile.velocity_rad_s), AccelerationLimit(profile.acceleration_rad_s2)]


@pytest.mark.parametrize("robot", ["px100", "panda"])
def test_fused_limits_equal_the_separate_limits(robot: str) -> None:
    profile = load_profile(robot)
    model = RobotModel(profile)
    state = KinematicState(model)
    limits = _profile_limits(profile)
    fused = FusedJointLimits.from_limits(limits)
    assert fused is not None
    rng = np.random.default_rng(2)
    lower, upper = np.zeros(profile.dof), np.zeros(profile.dof)
    for _ in range(200):
        q = rng.uniform(profile.lower_rad, profile.upper_rad)
        v = rng.uniform(-1, 1, profile.dof) * profile.velocity_rad_s
        dt = float(rng.uniform(0.005, 0.1))
        state.q_rad = q
        lo = np.max([limit.step_bounds(state, v, dt)[0] for limit in limits], axis=0)
        up = np.min([limit.step_bounds(state, v, dt)[1] for limit in limits], axis=0)
        fused.bounds(q, v, dt, lower, upper)
        np.testing.assert_allclose(lower, lo, atol=1e-12)
        np.testing.assert_allclose(upper, up, atol=1e-12)
        G, h = limits[1].compute_qp_inequalities(state, v, dt)
        assert G.shape == (2 * profile.dof, profile.dof) and np.all(G @ np.zeros(profile.dof) <= h)


@pytest.mark.parametrize("robot", ["px100", "panda"])
def test_stretching_into_a_singularity_slows_down_and_never_jumps(robot: str) -> None:
    """A target 3 m straight ahead: the arm stretches out (the PX100 into its singular
    straight pose; the Panda until its elbow limit) and settles there, its steps shrinking,
    instead of ringing or jumping."""
    profile = load_profile(robot)
    model = RobotModel(profile)
    retargeter = Retargeter(model, None, RetargetConfig(collision=False, dt_s=DT_S))
    retargeter.reset(profile.home_rad)
    T = model.frame_pose(profile.home_rad)
    direction = T[:3, 3] / np.linalg.norm(T[:3, 3])
    T[:3, 3] = 3.0 * direction
    retargeter.set_target(T)
    steps = [retargeter.step(DT_S) for _ in range(450)]
    dq = np.array([s.dq_rad for s in steps])
    assert all(s.solved for s in steps)
    assert np.all(np.abs(dq) <= profile.velocity_rad_s * DT_S + 1e-12)
    # settled: the last second moves less than a hundredth of a radian per second
    assert np.max(np.abs(dq[-30:])) / DT_S < 0.01
    if robot == "px100":
        assert steps[-1].damping > 0.0        # the singularity damping engaged
    # it got as far out as the arm goes (against random poses' reach)
    reach = np.linalg.norm(model.frame_position(retargeter.q_rad))
    samples = np.random.default_rng(0).uniform(profile.lower_rad, profile.upper_rad, (2000, profile.dof))
    assert reach > 0.85 * max(np.linalg.norm(model.frame_position(q)) for q in samples)


@pytest.mark.parametrize("robot", ["px100", "panda"])
def test_a_state_rushing_at_a_limit_never_crosses_it(robot: str) -> None:
    """Reset next to a joint limit while moving fast towards it (a state the solver did not make,
    e.g. handed over from another controller): its commands still stay within the limits."""
    profile = load_profile(robot)
    model = RobotModel(profile)
    retargeter = Retargeter(model, None, RetargetConfig(collision=False, dt_s=DT_S))
    q = profile.home_rad.copy()
    q[1] = profile.lower_rad[1] + 0.05
    v = np.zeros(profile.dof)
    v[1] = -3.0
    retargeter.solver.reset(q, v)
    retargeter.set_target(model.frame_pose(q))
    for _ in range(30):
        step = retargeter.step(DT_S)
        assert profile.within_limits(step.q_rad), step.q_rad


@pytest.mark.parametrize("robot", ["px100", "panda"])
def test_fused_limits_far_from_the_limits_equal_the_braking_computation(robot: str) -> None:
    """The far path (velocity caps only, braking not computed) gives the braking computation's
    bounds to the bit, on random states about the distance where braking starts to bind."""
    profile = load_profile(robot)
    limits = _profile_limits(profile)
    fused = FusedJointLimits.from_limits(limits)
    assert fused is not None
    rng = np.random.default_rng(41)
    n = profile.dof
    far_taken = near_taken = 0
    for _ in range(2000):
        dt = float(rng.choice([DT_S, rng.uniform(0.005, 0.1)]))
        s = profile.velocity_rad_s * dt
        braking_from = s + s * s / (2.0 * profile.acceleration_rad_s2 * dt * dt)
        # each joint's distance to its nearer limit: about where braking begins (either side,
        # some within a millionth of it), now and then at the limit or beyond it
        factor = np.where(rng.random(n) < 0.2, 1.0 + rng.choice([-1e-6, 0.0, 1e-6, 2e-6], n),
                          rng.uniform(0.995, 1.05, n))
        distance = braking_from * factor * np.where(rng.random(n) < 0.01, 0.0, 1.0)
        upper_side = rng.random(n) < 0.5
        q = np.where(upper_side, fused.upper_m - distance, fused.lower_m + distance)
        q = np.where(rng.random(n) < 0.01, q + rng.uniform(-0.1, 0.1, n), q)
        v = rng.uniform(-1, 1, n) * profile.velocity_rad_s
        fast = fused.caps(q, v, dt, np.zeros((2, n))).copy()
        full = fused.caps(q, v, dt, np.zeros((2, n)), far_path=False)
        np.testing.assert_array_equal(fast, full)
        assert fused._far_m is not None
        taken = bool((np.stack([fused.upper_m - q, q - fused.lower_m]) >= fused._far_m).all())
        far_taken += taken
        near_taken += not taken
    assert far_taken > 100 and near_taken > 100     # both paths compared
