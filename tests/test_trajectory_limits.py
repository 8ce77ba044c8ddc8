"""Targets replaced mid-motion: every plan stays inside the joint range (fuzzed)."""

from __future__ import annotations

import numpy as np
import pytest

from handteach.robot.profile import load_profile
from handteach.robot.trajectory import MotionPlan, plan_within_limits


def _outside_rad(positions: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    return max(float(np.max(positions - upper)), float(np.max(lower - positions)), 0.0)


@pytest.mark.parametrize("robot,seed", [("px100", 11), ("panda", 12), ("px100", 13)])
def test_fuzzed_mid_motion_replacements_never_plan_past_a_limit(robot: str, seed: int) -> None:
    profile = load_profile(robot)
    lower, upper = profile.lower_rad, profile.upper_rad
    rng = np.random.default_rng(seed)
    worst_rad, plans, braked = 0.0, 0, 0
    for _ in range(600):
        plan = MotionPlan.hold(0.0, rng.uniform(lower, upper))
        t_s = 0.0
        for _ in range(5):
            # targets often at a limit (clipped), replaced at any moment of the previous plan
            target = np.clip(rng.uniform(lower - 0.5, upper + 0.5), lower, upper)
            p0, v0, a0 = plan.sample(t_s)
            plan = plan_within_limits(t_s, p0, v0, a0, target, float(rng.uniform(0.03, 2.0)),
                                      profile.velocity_rad_s, profile.acceleration_rad_s2, lower, upper)
            plans += 1
            braked += len(plan.segments) > 1
            worst_rad = max(worst_rad, _outside_rad(plan.positions(1001), lower, upper))
            v_peak, a_peak = plan.peaks(401)
            assert np.all(v_peak <= profile.velocity_rad_s * 1.01), (v_peak, profile.velocity_rad_s)
            # a brake may exceed the acceleration limit a little to stop before a joint limit
            assert np.all(a_peak <= profile.acceleration_rad_s2 * 1.1), (a_peak, profile.acceleration_rad_s2)
            np.testing.assert_allclose(plan.target_rad, target)
            t_s += float(rng.uniform(0.0, 1.0)) * plan.duration_s
    assert braked > 50, "the fuzz must exercise the brake-first plans"
    assert worst_rad <= 1e-5, f"a plan went {worst_rad * 1e3:.3f} mrad past a joint limit"


def test_a_joint_racing_at_its_limit_brakes_before_it() -> None:
    """The case that used to overshoot: close to the upper limit at speed, replaced by a far target."""
    profile = load_profile("px100")
    lower, upper = profile.lower_rad, profile.upper_rad
    p0 = upper - 0.05
    v0 = 0.8 * profile.velocity_rad_s
    plan = plan_within_limits(0.0, p0, v0, np.zeros(4), lower + 0.2, 1.0,
                              profile.velocity_rad_s, profile.acceleration_rad_s2, lower, upper)
    positions = plan.positions(2001)
    assert _outside_rad(positions, lower, upper) <= 1e-6
    assert np.all(np.max(positions, axis=0) > p0), "it carries on towards the limit while braking"
    np.testing.assert_allclose(plan.sample(plan.end_time_s)[0], lower + 0.2)
