"""Time-based joint motion profiles, as the Dynamixel servos of the Interbotix arms run them.

A move is a quintic (minimum-jerk) blend per joint from the current setpoint, with its
velocity and acceleration, to the target at rest after ``moving_time_s``. The duration is
stretched when the move would exceed the joint velocity or acceleration limits.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

# Peak |velocity| and |acceleration| of a rest-to-rest quintic of unit distance and duration.
_QUINTIC_PEAK_VELOCITY = 1.875
_QUINTIC_PEAK_ACCELERATION = 10.0 / np.sqrt(3.0)


# A move started in motion may swing past both its start and its target (the quintic keeps
# the initial velocity for a while). Beyond this swing it brakes to rest first.
MAX_SWING_RAD = 0.05
# Plans are checked against the joint range at this many samples per segment, to this tolerance.
_LIMIT_CHECK_SAMPLES = 201
_LIMIT_TOLERANCE_RAD = 1e-6
_SHORTEST_BRAKE_S = 1e-3


def plan_within_limits(
    start_time_s: float,
    p0: FloatArray,
    v0: FloatArray,
    a0: FloatArray,
    p1: FloatArray,
    duration_s: float,
    velocity_limit_rad_s: FloatArray,
    acceleration_limit_rad_s2: FloatArray,
    lower_rad: FloatArray | None = None,
    upper_rad: FloatArray | None = None,
) -> MotionPlan:
    """A move of at least duration_s whose velocity and acceleration stay within the limits,
    also when it starts in motion (a replaced target): the duration grows until they fit.

    Where the blend from the current motion would swing far past the start/target span (a
    long move started at speed, e.g. right after a stop) or out of the joint range, the arm
    first brakes to rest as fast as its acceleration allows, then makes the move from rest.
    """
    p0, v0, a0, p1 = (np.asarray(x, dtype=float) for x in (p0, v0, a0, p1))
    segment = _stretched(start_time_s, p0, v0, a0, p1, duration_s, velocity_limit_rad_s, acceleration_limit_rad_s2)
    if not np.any(v0) and not np.any(a0):
        return MotionPlan((segment,))
    low, high = np.minimum(p0, p1) - MAX_SWING_RAD, np.maximum(p0, p1) + MAX_SWING_RAD
    if lower_rad is not None and upper_rad is not None:
        low, high = np.maximum(low, lower_rad), np.minimum(high, upper_rad)
    positions = segment.positions(_LIMIT_CHECK_SAMPLES)
    if np.all(positions >= low) and np.all(positions <= high):
        return MotionPlan((segment,))
    # Brake to rest at about p0 + v0 T/2 (a quintic brake peaks at ~1.9 v0/T), within the
    # acceleration limit: some arms (the Panda) fault when it is exceeded.
    braking_rad_s2 = np.asarray(acceleration_limit_rad_s2)
    T_brake = max(float(np.max(1.9 * np.abs(v0) / braking_rad_s2)), 1e-3)
    rest = p0 + 0.5 * v0 * T_brake + a0 * T_brake**2 / 12.0
    if lower_rad is not None and upper_rad is not None:
        rest = np.clip(rest, lower_rad, upper_rad)
    brake = _stretched(start_time_s, p0, v0, a0, rest, T_brake, velocity_limit_rad_s, braking_rad_s2)
    if lower_rad is not None and upper_rad is not None:
        brake = _brake_inside(brake, p0, v0, a0, rest, lower_rad, upper_rad)
    move = _stretched(brake.end_time_s, rest, np.zeros_like(p0), np.zeros_like(p0), p1,
                      max(float(duration_s) - brake.duration_s, 0.0), velocity_limit_rad_s, acceleration_limit_rad_s2)
    return MotionPlan((brake, move))


def _brake_inside(brake: QuinticSegment, p0: FloatArray, v0: FloatArray, a0: FloatArray, rest: FloatArray,
                  lower_rad: FloatArray, upper_rad: FloatArray) -> QuinticSegment:
    """The brake, shortened until no joint swings past its limit.

    A joint heading for a limit at speed has its rest point clipped to that limit; a quintic
    that must stop there within the common braking time swings past it (from (p0, v0) it
    stays short of rest only while v0 T <= 2.5 (rest - p0)). A shorter brake swings less:
    keeping inside the joint range comes before the acceleration limit.
    """
    segment = brake
    while segment.duration_s > _SHORTEST_BRAKE_S:
        positions = segment.positions(_LIMIT_CHECK_SAMPLES)
        low, high = lower_rad - _LIMIT_TOLERANCE_RAD, upper_rad + _LIMIT_TOLERANCE_RAD
        if np.all(positions >= low) and np.all(positions <= high):
            break
        segment = QuinticSegment.plan(segment.start_time_s, p0, v0, a0, rest, 0.8 * segment.duration_s)
    return segment


def _stretched(start_time_s: float, p0: FloatArray, v0: FloatArray, a0: FloatArray, p1: FloatArray,
               duration_s: float, velocity_limit_rad_s: FloatArray, acceleration_limit_rad_s2: FloatArray
               ) -> QuinticSegment:
    T = max(float(duration_s), minimum_duration_s(p1 - p0, velocity_limit_rad_s, acceleration_limit_rad_s2))
    segment = QuinticSegment.plan(start_time_s, p0, v0, a0, p1, T)
    for _ in range(30):
        v_peak, a_peak = segment.peaks()
        over = max(float(np.max(v_peak / velocity_limit_rad_s)), float(np.max(a_peak / acceleration_limit_rad_s2)))
        if over <= 1.0 + 1e-6:
            break
        T *= min(max(over, 1.1), 2.0) ** 0.5
        segment = QuinticSegment.plan(start_time_s, p0, v0, a0, p1, T)
    return segment


def minimum_duration_s(
    distance_rad: FloatArray, velocity_limit_rad_s: FloatArray, acceleration_limit_rad_s2: FloatArray
) -> float:
    """Shortest rest-to-rest quintic duration that keeps every joint within its limits."""
    d = np.abs(np.asarray(distance_rad, dtype=float))
    t_velocity = _QUINTIC_PEAK_VELOCITY * d / velocity_limit_rad_s
    t_acceleration = np.sqrt(_QUINTIC_PEAK_ACCELERATION * d / acceleration_limit_rad_s2)
    return float(max(np.max(t_velocity, initial=0.0), np.max(t_acceleration, initial=0.0)))


_POWERS = np.arange(6, dtype=float)


@lru_cache(maxsize=8)
def _unit_bases(samples: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Position, velocity and acceleration bases of a quintic of unit duration at ``samples``
    evenly spaced times (the same for every segment: built once, not on every check)."""
    s = np.linspace(0.0, 1.0, samples)[:, None]
    k = np.arange(6)
    # the clip keeps 0**negative out of the powers (those terms have a zero factor)
    p_basis = s ** k
    v_basis = k * s ** np.clip(k - 1, 0, None)
    a_basis = k * (k - 1) * s ** np.clip(k - 2, 0, None)
    for basis in (p_basis, v_basis, a_basis):
        basis.flags.writeable = False
    return p_basis, v_basis, a_basis


@dataclass
class QuinticSegment:
    """Per-joint quintic p(t) = sum c_k t^k, t in [0, duration_s], started at start_time_s."""

    start_time_s: float
    duration_s: float
    coefficients: FloatArray  # shape (6, n)
    target_rad: FloatArray

    @classmethod
    def plan(
        cls,
        start_time_s: float,
        p0: FloatArray,
        v0: FloatArray,
        a0: FloatArray,
        p1: FloatArray,
        duration_s: float,
        v1: FloatArray | None = None,
        a1: FloatArray | None = None,
    ) -> QuinticSegment:
        T = max(float(duration_s), 1e-6)
        p0, v0, a0, p1 = (np.asarray(x, dtype=float) for x in (p0, v0, a0, p1))
        # end conditions p(T) = p1, v(T) = v1, a(T) = a1 (default: at rest)
        v1 = np.zeros_like(p1) if v1 is None else np.asarray(v1, dtype=float)
        a1 = np.zeros_like(p1) if a1 is None else np.asarray(a1, dtype=float)
        d = p1 - p0
        c3 = (20 * d - (8 * v1 + 12 * v0) * T - (3 * a0 - a1) * T**2) / (2 * T**3)
        c4 = (-30 * d + (14 * v1 + 16 * v0) * T + (3 * a0 - 2 * a1) * T**2) / (2 * T**4)
        c5 = (12 * d - 6 * (v1 + v0) * T - (a0 - a1) * T**2) / (2 * T**5)
        coefficients = np.stack([p0, v0, 0.5 * a0, c3, c4, c5])
        return cls(start_time_s, T, coefficients, p1.copy())

    @classmethod
    def through(
        cls,
        start_time_s: float,
        start: tuple[FloatArray, FloatArray, FloatArray],
        end: tuple[FloatArray, FloatArray, FloatArray],
        duration_s: float,
    ) -> QuinticSegment:
        """The quintic from (p, v, a) to (p, v, a): replays a sampled trajectory exactly
        where it was a quintic, and smoothly between any two points otherwise."""
        T = max(float(duration_s), 1e-6)
        p0, v0, a0 = (np.asarray(x, dtype=float) for x in start)
        p1, v1, a1 = (np.asarray(x, dtype=float) for x in end)
        h = p1 - p0
        c3 = (20 * h - (8 * v1 + 12 * v0) * T - (3 * a0 - a1) * T**2) / (2 * T**3)
        c4 = (-30 * h + (14 * v1 + 16 * v0) * T + (3 * a0 - 2 * a1) * T**2) / (2 * T**4)
        c5 = (12 * h - 6 * (v1 + v0) * T + (a1 - a0) * T**2) / (2 * T**5)
        coefficients = np.stack([p0, v0, 0.5 * a0, c3, c4, c5])
        return cls(start_time_s, T, coefficients, p1.copy())

    @classmethod
    def hold(cls, start_time_s: float, p: FloatArray) -> QuinticSegment:
        p = np.asarray(p, dtype=float)
        coefficients = np.zeros((6, p.size))
        coefficients[0] = p
        return cls(start_time_s, 0.0, coefficients, p.copy())

    @property
    def end_time_s(self) -> float:
        return self.start_time_s + self.duration_s

    def done(self, t_s: float) -> bool:
        return t_s >= self.end_time_s

    def positions(self, samples: int = 41) -> FloatArray:
        """(samples, n) positions over the segment."""
        p_basis, _, _ = _unit_bases(samples)
        # (s T)^k = s^k T^k: the basis of a unit duration, the coefficients scaled by T^k
        return np.asarray(p_basis @ (self.coefficients * (self.duration_s ** _POWERS)[:, None]))

    def peaks(self, samples: int = 41) -> tuple[FloatArray, FloatArray]:
        """Per-joint peak |velocity| and |acceleration| over the segment (sampled)."""
        _, v_basis, a_basis = _unit_bases(samples)
        T = self.duration_s
        if T <= 0.0:     # a hold: only t = 0
            c = self.coefficients
            return np.abs(c[1]), np.abs(2.0 * c[2])
        # d/dt of c_k t^k is k c_k t^(k-1): at t = s T, the unit basis times c_k T^(k-1)
        scaled = self.coefficients * (T ** (_POWERS - 1.0))[:, None]
        v = v_basis @ scaled
        a = a_basis @ scaled
        a /= T
        return np.abs(v).max(axis=0), np.abs(a).max(axis=0)

    def sample(self, t_s: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Position, velocity, acceleration at time t_s (held at the target after the end)."""
        if t_s >= self.end_time_s:
            zero = np.zeros_like(self.target_rad)
            return self.target_rad.copy(), zero, zero.copy()
        tau = max(t_s - self.start_time_s, 0.0)
        c = self.coefficients
        powers = tau ** np.arange(6)
        p = powers @ c
        v = np.array([0, 1, 2 * tau, 3 * tau**2, 4 * tau**3, 5 * tau**4]) @ c
        a = np.array([0, 0, 2, 6 * tau, 12 * tau**2, 20 * tau**3]) @ c
        return p, v, a


@dataclass(frozen=True)
class MotionPlan:
    """Quintic segments played back to back (a move, or a brake and then the move)."""

    segments: tuple[QuinticSegment, ...]

    @classmethod
    def hold(cls, start_time_s: float, p: FloatArray) -> MotionPlan:
        return cls((QuinticSegment.hold(start_time_s, p),))

    @property
    def start_time_s(self) -> float:
        return self.segments[0].start_time_s

    @property
    def end_time_s(self) -> float:
        return self.segments[-1].end_time_s

    @property
    def duration_s(self) -> float:
        return float(sum(s.duration_s for s in self.segments))

    @property
    def target_rad(self) -> FloatArray:
        return self.segments[-1].target_rad

    def done(self, t_s: float) -> bool:
        return t_s >= self.end_time_s

    def sample(self, t_s: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        for segment in self.segments[:-1]:
            if t_s < segment.end_time_s:
                return segment.sample(t_s)
        return self.segments[-1].sample(t_s)

    def positions(self, samples: int = 41) -> FloatArray:
        return np.vstack([s.positions(samples) for s in self.segments])

    def peaks(self, samples: int = 41) -> tuple[FloatArray, FloatArray]:
        peaks = [s.peaks(samples) for s in self.segments]
        return np.max([v for v, _ in peaks], axis=0), np.max([a for _, a in peaks], axis=0)
