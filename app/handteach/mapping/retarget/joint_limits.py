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
    small numpy operations dominates at these sizes. Both sides are stacked in one 2 x n
    array, upper caps over negated lower caps, so every operation serves both.
    """

    def __init__(self, position: PositionLimit, velocity: VelocityLimit, acceleration: AccelerationLimit) -> None:
        n = position.lower_rad.size
        self.n = n
        self.upper_m = position.upper_rad
        self.lower_m = position.lower_rad
        self.braking2 = position._braking2
        self.velocity = velocity.velocity_rad_s
        self.acceleration = acceleration.acceleration_rad_s2
        self._limits = np.stack([self.upper_m, -self.lower_m])     # [up; -lo]
        self._sign = np.array([[1.0], [-1.0]])
        self._D = np.zeros((2, n))        # distance to each limit, then the braking step
        self._tmp = np.zeros((2, n))
        self._caps = np.zeros((2, n))     # [upper; -lower]
        self._dt: float | None = None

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
        self._sign_dt = self._sign * dt_s
        self._dv_step = np.tile(self.acceleration * (dt_s * dt_s), (2, 1))   # velocity change, as a step
        self._step_max = np.tile(self.velocity * dt_s, (2, 1))
        self._far_m: FloatArray | None = None
        if self.braking2 is not None:
            self._kappa = (1.0 / (2.0 * self.braking2 * dt_s * dt_s)).reshape(2, self.n)
            # The braking step D / (sqrt(1/4 + D kappa) + 1/2) grows with D and equals the
            # velocity cap s at D = s + s^2 kappa; from a relative 1e-6 beyond that (far above
            # rounding) it, and D itself, exceed s: neither can bind, the velocity caps are the box
            s = self._step_max
            self._far_m = (s + s * s * self._kappa) * (1.0 + 1e-6)

    def bounds(self, q: FloatArray, v_prev: FloatArray, dt_s: float, lower: FloatArray,
               upper: FloatArray) -> None:
        caps = self.caps(q, v_prev, dt_s, self._caps)
        upper[:] = caps[0]
        np.negative(caps[1], out=lower)

    def caps(self, q: FloatArray, v_prev: FloatArray, dt_s: float, caps: FloatArray,
             far_path: bool = True) -> FloatArray:
        """The bounds as one 2 x n array ``[upper; -lower]`` written into ``caps``.

        Far from every limit (the usual case) the braking steps are not computed: they exceed
        the velocity caps there. ``far_path=False`` computes them anyway (the tests compare).
        """
        if dt_s != self._dt:
            self._per_dt(dt_s)
        D, tmp = self._D, self._tmp
        np.multiply(self._sign, q, out=tmp)
        np.subtract(self._limits, tmp, out=D)
        # velocity after the acceleration limit, capped by the velocity limit, as a step
        np.multiply(self._sign_dt, v_prev, out=caps)
        caps += self._dv_step
        np.minimum(caps, self._step_max, out=caps)
        far = self._far_m
        if far_path and far is not None and (D >= far).all():     # NaN fails it
            return caps
        np.maximum(D, 0.0, out=D)
        if self.braking2 is not None:
            # the braking step a (sqrt(dt^2 + 2 D / a) - dt) dt, rewritten without the
            # cancellation as D / (sqrt(1/4 + D / (2 a dt^2)) + 1/2): exactly 0 at D = 0, <= D
            np.multiply(D, self._kappa, out=tmp)
            tmp += 0.25
            np.sqrt(tmp, out=tmp)
            tmp += 0.5
            D /= tmp
        np.minimum(caps, D, out=caps)
        return caps
