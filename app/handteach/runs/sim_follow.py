"""How well a simulated arm follows its commands: reach, joint limits, a live stream.

The measurements behind ``handteach bench --only sim``; every one drives a real
:class:`SimDevice` on the fast clock, through ``move_to`` as any caller would.

- Reach: random targets in the middle 80 % of every joint's range, each a 3 s move and
  0.3 s of settling; the error is the largest joint's distance from the target. In a scene
  (a ground, objects) only targets whose straight joint path from the previous target stays
  ``margin_m`` clear of them are drawn: a second, never-stepped copy of the arm and its
  scene is teleported along the path (:class:`PathChecker`).
- Limits: fuzzed targets (far beyond, huge, NaN/inf, exactly at and just past the limits),
  blocking and not, each held for 1–12 physics steps; the measured joint state is compared
  with the profile's limits after every physics step.
- Stream: the live loop's 30 Hz stream of small steps (``moving_time_s`` 0.3 s) following a
  hand that moves every joint at a steady speed and then stops. Lag: how far the arm is
  behind the hand, as time; overshoot: how far it runs past the hand's final position. In a
  scene only ramps whose joint path keeps clear of it are drawn (the same PathChecker).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from handteach.devices.sim import SimConfig, SimDevice
from handteach.robot.profile import RobotProfile
from handteach.robot.scene import Scene

FloatArray = NDArray[np.float64]

REACH_MOVE_S = 3.0
REACH_SETTLE_S = 0.3
STREAM_FRAME_HZ = 30.0
STREAM_MOVING_TIME_S = 0.3     # the live loop's moving time
FUZZ_KINDS = ("beyond", "huge", "non_finite", "at_limit", "just_past")


def limit_excursion_rad(profile: RobotProfile, q_rad: FloatArray) -> float:
    """How far the furthest joint is past its limit (0 inside the range)."""
    q = np.asarray(q_rad, dtype=float)
    return max(float(np.max(q - profile.upper_rad)), float(np.max(profile.lower_rad - q)), 0.0)


def middle_of_range(profile: RobotProfile, rng: np.random.Generator) -> FloatArray:
    """A random pose in the middle 80 % of every joint's range."""
    span = profile.upper_rad - profile.lower_rad
    return np.asarray(profile.lower_rad + span * (0.1 + 0.8 * rng.random(profile.dof)))


class PathChecker:
    """A copy of the arm and its scene that is only teleported, never stepped: which joint
    poses and straight joint paths keep a margin from the ground and the scene's objects."""

    def __init__(self, profile: RobotProfile, scene: str | Scene | None, config: SimConfig) -> None:
        self._device = SimDevice(profile, scene, config=config)
        self._device.connect()
        names = {o.name for o in self._device.scene.objects if o.role != "target"}
        self._bodies = [(name, body) for name, body in self._device.object_ids.items()
                        if name in names or name == "ground"]

    @property
    def has_obstacles(self) -> bool:
        return bool(self._bodies)

    def pose_clear(self, q_rad: FloatArray, margin_m: float) -> bool:
        device = self._device
        device.set_joint_positions_now(q_rad)
        c = device.client
        c.performCollisionDetection()
        for name, body in self._bodies:
            for point in c.getClosestPoints(device.robot_id, body, margin_m):
                if name == "ground" and point[3] < 0:
                    continue   # the base stands on the ground
                return False
        return True

    def path_clear(self, q0_rad: FloatArray, q1_rad: FloatArray, margin_m: float = 0.01,
                   step_rad: float = 0.02) -> bool:
        """The straight joint path (what a rest-to-rest move follows) keeps margin_m clear."""
        q0, q1 = np.asarray(q0_rad, dtype=float), np.asarray(q1_rad, dtype=float)
        samples = int(np.ceil(np.max(np.abs(q1 - q0)) / step_rad)) + 1
        return all(self.pose_clear(q0 + s * (q1 - q0), margin_m) for s in np.linspace(0.0, 1.0, samples + 1))

    def close(self) -> None:
        self._device.disconnect()


def reachable_targets(profile: RobotProfile, scene: str | Scene | None, config: SimConfig,
                      start_rad: FloatArray, count: int, rng: np.random.Generator,
                      margin_m: float = 0.01, max_draws: int = 5000) -> list[FloatArray]:
    """`count` random middle-of-range targets, each reachable from the one before (from
    start_rad first) along a straight joint path clear of the scene by margin_m."""
    checker = PathChecker(profile, scene, config)
    try:
        targets: list[FloatArray] = []
        previous = np.asarray(start_rad, dtype=float)
        for _ in range(max_draws):
            if len(targets) == count:
                break
            target = middle_of_range(profile, rng)
            if not checker.has_obstacles or checker.path_clear(previous, target, margin_m):
                targets.append(target)
                previous = target
        return targets
    finally:
        checker.close()


def reach_errors_rad(device: SimDevice, targets: list[FloatArray]) -> FloatArray:
    """Per target: the largest joint error after a 3 s blocking move and 0.3 s of settling."""
    errors = []
    for target in targets:
        device.move_to(target, REACH_MOVE_S, blocking=True)
        device.advance(REACH_SETTLE_S)
        errors.append(float(np.max(np.abs(device.state().q_rad - target))))
    return np.array(errors)


def fuzz_target(profile: RobotProfile, rng: np.random.Generator, kind: str) -> FloatArray:
    """A target that a buggy caller or a bad hand frame could send."""
    lower, upper, n = profile.lower_rad, profile.upper_rad, profile.dof
    if kind == "beyond":
        return np.asarray(rng.uniform(lower - 2.0, upper + 2.0))
    if kind == "huge":
        return np.asarray(rng.choice([1.0, -1.0], n) * 10.0 ** rng.uniform(1.0, 300.0, n))
    if kind == "non_finite":
        target = np.asarray(rng.uniform(lower, upper))
        target[rng.integers(n)] = rng.choice([np.nan, np.inf, -np.inf])
        return target
    if kind == "at_limit":
        return np.where(rng.random(n) < 0.5, lower, upper)
    if kind == "just_past":
        past = rng.choice([1e-9, 1e-4, 1e-2]) + rng.uniform(0.0, 0.05, n)
        return np.where(rng.random(n) < 0.5, lower - past, upper + past)
    raise ValueError(f"unknown fuzz kind {kind!r}; one of {', '.join(FUZZ_KINDS)}")


@dataclass
class FuzzResult:
    worst_rad: float = 0.0                 # furthest any joint was measured past its limit
    steps: int = 0                          # physics steps measured
    moves: int = 0
    refused: int = 0                        # targets refused (non-finite)
    worst_by_kind_rad: dict[str, float] = field(default_factory=dict)


def fuzz_limits(device: SimDevice, rng: np.random.Generator, moves: int,
                blocking_share: float = 0.1) -> FuzzResult:
    """Send fuzzed targets; measure the joint state against the limits after every step."""
    result = FuzzResult()
    kind = FUZZ_KINDS[0]

    def measure() -> None:
        out = limit_excursion_rad(device.profile, device.state().q_rad)
        result.steps += 1
        result.worst_rad = max(result.worst_rad, out)
        result.worst_by_kind_rad[kind] = max(result.worst_by_kind_rad.get(kind, 0.0), out)

    remove = device.add_step_listener(measure)
    try:
        for i in range(moves):
            kind = FUZZ_KINDS[i % len(FUZZ_KINDS)]
            target = fuzz_target(device.profile, rng, kind)
            blocking = bool(rng.random() < blocking_share)
            report = device.move_to(target, float(rng.uniform(0.05, 2.0)), blocking=blocking)
            result.moves += 1
            result.refused += not report.sent
            if not blocking:
                device.advance(int(rng.integers(1, 13)) * device.config.timestep_s)
    finally:
        remove()
    return result


@dataclass
class StreamResult:
    lag_s: float             # the arm behind the moving hand (worst joint and trial, median over the ramp)
    overshoot_rad: float     # furthest past the hand's final position after it stops
    reversals: int           # velocity sign changes after the stop (oscillation), worst joint
    settled_error_rad: float  # distance from the final command 1 s after the hand stopped
    contact_steps: int = 0   # physics steps with the arm touching the scene while streamed


def _stream_ramp(profile: RobotProfile, rng: np.random.Generator,
                 speed_rad_s: tuple[float, float]) -> tuple[FloatArray, FloatArray]:
    """A ramp's start pose and per-joint speed [rad/s]."""
    # from the middle 40 % of each range: the ramp (<= 0.6 rad) stays well inside the limits
    span = profile.upper_rad - profile.lower_rad
    start = profile.lower_rad + span * (0.3 + 0.4 * rng.random(profile.dof))
    speed = rng.uniform(*speed_rad_s, profile.dof) * rng.choice([-1.0, 1.0], profile.dof)
    return np.asarray(start), np.asarray(speed)


def stream_follow(device: SimDevice, rng: np.random.Generator, trials: int = 3, ramp_s: float = 1.2,
                  hold_s: float = 1.0, speed_rad_s: tuple[float, float] = (0.1, 0.5),
                  checker: PathChecker | None = None, margin_m: float = 0.02,
                  max_draws: int = 2000) -> StreamResult:
    """The live loop's stream: a target every 1/30 s, moving_time 0.3 s, small steps.

    With a `checker` (the device's scene) only ramps are drawn whose joint path, and the move
    to their start, keep margin_m clear of the ground and the objects: the arm follows a hand
    that moves above the table, it is not pressed on it.
    """
    dt = device.config.timestep_s
    steps_per_frame = max(int(round(1.0 / STREAM_FRAME_HZ / dt)), 1)
    frame_s = steps_per_frame * dt
    frames = int(round(ramp_s / frame_s))
    lags, overshoots, reversals, settled = [], [], [], []
    touching = [0]
    for _ in range(trials):
        for _ in range(max_draws):
            start, speed = _stream_ramp(device.profile, rng, speed_rad_s)
            if checker is None or not checker.has_obstacles:
                break
            # a little past the final pose too: the arm may run beyond it before it stops
            past_end = start + speed * (frames + 3) * frame_s
            if (checker.path_clear(device.state().q_rad, start, margin_m)
                    and checker.path_clear(start, past_end, margin_m)):
                break
        else:
            raise RuntimeError(f"no stream ramp clear of the scene in {max_draws} draws "
                               "(is the arm itself clear of it now?)")
        device.move_to(start, 2.0, blocking=True)
        device.advance(0.3)

        def count_contact() -> None:
            touching[0] += bool(device.client.getContactPoints(device.robot_id))

        remove = device.add_step_listener(count_contact)
        behind: list[FloatArray] = []
        for k in range(1, frames + 1):
            hand = start + speed * k * frame_s      # the hand, sampled at this frame
            device.move_to(hand, STREAM_MOVING_TIME_S, blocking=False)
            device.advance(frame_s)
            if k > frames // 2:   # steady following: the second half of the ramp
                hand_now = start + speed * (k + 1) * frame_s
                behind.append((hand_now - device.state().q_rad) / speed)
        lags.append(float(np.max(np.median(np.array(behind), axis=0))))
        final = start + speed * frames * frame_s
        direction = np.sign(speed)
        past, velocities = [], []
        for _ in range(int(round(hold_s / frame_s))):
            device.move_to(final, STREAM_MOVING_TIME_S, blocking=False)   # a still hand
            for _ in range(steps_per_frame):
                device.advance(dt)
                state = device.state()
                past.append(direction * (state.q_rad - final))
                velocities.append(state.dq_rad_s)
        remove()
        overshoots.append(max(float(np.max(past)), 0.0))
        # sign changes of a velocity that is clearly non-zero (1 mrad/s): ringing, not noise
        v = np.array(velocities)
        signs = np.where(np.abs(v) > 1e-3, np.sign(v), 0.0)
        changes = [int(np.sum(np.abs(np.diff(col[col != 0])) > 0)) for col in signs.T]
        reversals.append(max(changes))
        settled.append(float(np.max(np.abs(device.state().q_rad - final))))
    return StreamResult(max(lags), max(overshoots), max(reversals), max(settled), touching[0])
