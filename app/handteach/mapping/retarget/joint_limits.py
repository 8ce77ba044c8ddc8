"""Joint position (with margin and braking), velocity and acceleration limits."""

from __future__ import annotations

import numpy as np

from handteach.mapping.retarget.limit import FloatArray, Limit
from handteach.mapping.retarget.state import KinematicState


class PositionLimit(Limit):
    """Stay ``margin_rad`` inside the joint range, and never so fast that the arm could not
    brake before the limit with ``braking_rad_s2``.

    The braking bound ``v dt + v^2 / (2 a) <= D`` (D: distance to the limit) is recursively
    feasible: braking at ``a`` for one step keeps it true, so together with the velocity and
    acceleration limits the box never becomes empty.
    """

    def __init__(self, lower_rad: FloatArray, upper_rad: FloatArray, margin_rad: float = 0.02,
                 braking_rad_s2: FloatArray | None = None) -> None:
        lower = np.asarray(lower_rad, dtype=float)
        upper = np.asarray(upper_rad, dtype=float)
        margin = np.minimum(margin_rad, 0.25 * (upper - lower))
        self.lower_rad = lower + margin
        self.upper_rad = upper - margin
        self.braking_rad_s2 = None if braking_rad_s2 is None else np.asarray(braking_rad_s2, dtype=float)
        self._braking2 = None if self.braking_rad_s2 is None else np.concatenate([self.braking_rad_s2] * 2)
        self._distance = np.zeros(2 * lower.size)

    def step_bounds(self, state: KinematicState, v_prev_rad_s: FloatArray, dt_s: float) -> tuple[
            FloatArray, FloatArray]:
        q = state.q_rad
        n = q.size
        # distances to the upper and lower limit side by side; outside the margin (e.g. a
        # start pose at the limit) they are 0: do not go further, no jump back
        D = self._distance
        np.subtract(self.upper_rad, q, out=D[:n])
        np.subtract(q, self.lower_rad, out=D[n:])
        np.maximum(D, 0.0, out=D)
        a = self._braking2
        if a is not None:
            # largest v with v dt + v^2/(2a) <= D, as a step v dt (<= D)
            step = a * (np.sqrt(dt_s * dt_s + 2.0 * D / a) - dt_s) * dt_s
            np.minimum(step, D, out=D)
        return -D[n:], D[:n].copy()


class VelocityLimit(Limit):
    def __init__(self, velocity_rad_s: FloatArray) -> None:
        self.velocity_rad_s = np.asarray(velocity_rad_s, dtype=float)

    def step_bounds(self, state: KinematicState, v_prev_rad_s: FloatArray, dt_s: float) -> tuple[
            FloatArray, FloatArray]:
        step = self.velocity_rad_s * dt_s
        return -step, step.copy()


class AccelerationLimit(Limit):
    """|dq/dt - v_prev| <= a dt: the velocity may change by at most one period of acceleration."""

    def __init__(self, acceleration_rad_s2: FloatArray) -> None:
        self.acceleration_rad_s2 = np.asarray(acceleration_rad_s2, dtype=float)

    def step_bounds(self, state: KinematicState, v_prev_rad_s: FloatArray, dt_s: float) -> tuple[
            FloatArray, FloatArray]:
        change = self.acceleration_rad_s2 * dt_s
        return (v_prev_rad_s - change) * dt_s, (v_prev_rad_s + change) * dt_s


class FusedJointLimits:
    """The three limits above evaluated together in a few vector operations.

    Same bounds as the maximum/minimum over the separate classes (the tests compare them);
    the solver uses this when its limits are exactly one of each, as per-call overhead of
    small numpy operations dominates at these sizes.
    """

    def __init__(self, position: PositionLimit, velocity: VelocityLimit, acceleration: AccelerationLimit) -> None:
        n = position.lower_rad.size
        self.n = n
        self.upper_m = position.upper_rad
        self.lower_m = position.lower_rad
        self.braking2 = position._braking2
        self.velocity = velocity.velocity_rad_s
        self.acceleration = acceleration.acceleration_rad_s2
        self._D = np.zeros(2 * n)
        self._tmp = np.zeros(2 * n)
        self._v = np.zeros(n)

    @staticmethod
    def from_limits(limits: list[Limit]) -> FusedJointLimits | None:
        kinds = [type(limit) for limit in limits]
        if sorted(k.__name__ for k in kinds) != ["AccelerationLimit", "PositionLimit", "VelocityLimit"]:
            return None
        by_kind = {type(limit).__name__: limit for limit in limits}
        return FusedJointLimits(by_kind["PositionLimit"], by_kind["VelocityLimit"],  # type: ignore[arg-type]
                                by_kind["AccelerationLimit"])  # type: ignore[arg-type]

    def _per_dt(self, dt_s: float) -> None:
        """Products with the period, recomputed only when the period changes."""
        self._dt = dt_s
        self._dv = self.acceleration * dt_s            # velocity change allowed this step
        self._step_max = self.velocity * dt_s
        if self.braking2 is not None:
            self._two_over_a = 2.0 / self.braking2
            self._a_dt = self.braking2 * dt_s

    def bounds(self, q: FloatArray, v_prev: FloatArray, dt_s: float, lower: FloatArray,
               upper: FloatArray) -> None:
        if dt_s != getattr(self, "_dt", None):
            self._per_dt(dt_s)
        n, D, tmp = self.n, self._D, self._tmp
        np.subtract(self.upper_m, q, out=D[:n])
        np.subtract(q, self.lower_m, out=D[n:])
        np.maximum(D, 0.0, out=D)
        if self.braking2 is not None:
            # a (sqrt(dt^2 + 2 D / a) - dt) dt
            np.multiply(D, self._two_over_a, out=tmp)
            tmp += dt_s * dt_s
            np.sqrt(tmp, out=tmp)
            tmp -= dt_s
            tmp *= self._a_dt
            np.minimum(D, tmp, out=D)
        # velocity after the acceleration limit, capped by the velocity limit, as a step
        np.add(v_prev, self._dv, out=upper)
        np.subtract(v_prev, self._dv, out=lower)
        upper *= dt_s
        lower *= dt_s
        np.minimum(upper, self._step_max, out=upper)
        np.minimum(upper, D[:n], out=upper)
        np.negative(lower, out=lower)
        np.minimum(lower, self._step_max, out=lower)
        np.minimum(lower, D[n:], out=lower)
        np.negative(lower, out=lower)
