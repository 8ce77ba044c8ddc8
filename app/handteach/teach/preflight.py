"""Preflight: check a demonstration against the arm and scene connected now, before it moves.

A recording knows the arm and scene it was made with; a replay runs on whatever is
connected now (another profile's limits, an obstacle put on the table since). Before any
motion the whole path is checked:

- ``robot``: the recording was made for another arm (other name or joints): nothing else
  is checked, its joint values mean nothing here;
- ``limit``: a step outside the current profile's joint limits, or not finite;
- ``collision``: a step, or the straight joint-space interpolation to it, brings an arm
  link closer than the clearance δ to an obstacle (or below the table top, or into itself);
- ``approach``: the move from the measured pose to the first step would be faster than
  the joint velocity limits, longer than the longest approach the player makes, or it
  passes through the scene. Given a pose to go by (``via_rad``: the arm's home, where the
  straight way is blocked), the approach is the two moves through it.

Every kind reports its first offending step, in step order, with its time and why. Pure:
no device is moved and nothing is written.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from handteach.robot.profile import RobotProfile
from handteach.robot.scene import Scene
from handteach.teach.demonstration import Demonstration

FloatArray = NDArray[np.float64]
ProblemKind = Literal["limit", "collision", "approach", "robot"]
# the approach from a pose already too close to an obstacle may not take a pair closer than this
# less than where it starts (a numerical margin: the pair leaves, or at least does not press in)
APPROACH_DEEPER_M = 0.001

# Peak |velocity| of a rest-to-rest minimum-jerk move per unit of (distance / time).
_MIN_JERK_PEAK = 1.875
MAX_APPROACH_TIME_S = 10.0     # the player's longest first move (Seed B: 2–10 s)
APPROACH_BLOCKED = "the way from the arm's pose"   # how an approach through the scene is reported


@dataclass(frozen=True)
class PreflightProblem:
    step: int            # index into the demonstration's steps (the approach: 0)
    t_s: float           # that step's recorded time [s]
    kind: ProblemKind
    detail: str

    def to_json(self) -> dict[str, Any]:
        return {"step": self.step, "t_s": round(float(self.t_s), 4), "kind": self.kind, "detail": self.detail}

    def message(self) -> str:
        return f"step {self.step} at {self.t_s:.2f} s ({self.kind}): {self.detail}"


@dataclass(frozen=True)
class PreflightReport:
    problems: tuple[PreflightProblem, ...] = ()
    samples_checked: int = 0          # poses whose clearance was measured
    min_clearance_m: float = float("inf")

    @property
    def ok(self) -> bool:
        return not self.problems

    @property
    def first(self) -> PreflightProblem | None:
        return self.problems[0] if self.problems else None

    def to_json(self) -> dict[str, Any]:
        return {"ok": self.ok, "problems": [p.to_json() for p in self.problems],
                "samples_checked": self.samples_checked,
                "min_clearance_m": None if not np.isfinite(self.min_clearance_m) else round(self.min_clearance_m, 5)}


@dataclass(frozen=True)
class PreflightOptions:
    clearance_m: float = 0.02              # δ: the retargeting QP's clearance
    interpolation_step_rad: float = 0.02   # the path between steps is sampled this finely (any joint)
    approach_time_s: float = 3.0           # the player's first move (PlaybackOptions.approach_time_s)
    approach_speed_rad_s: float = 0.5      # a far arm approaches no faster than this
    check_collisions: bool = True
    self_collision: bool | None = None     # None: for arms with 6+ joints, as the QP does

    def __post_init__(self) -> None:
        if not (np.isfinite(self.clearance_m) and self.clearance_m >= 0):
            raise ValueError(f"clearance must be a distance >= 0 m, not {self.clearance_m}")
        if not (np.isfinite(self.interpolation_step_rad) and self.interpolation_step_rad > 0):
            raise ValueError(f"interpolation step must be > 0 rad, not {self.interpolation_step_rad}")


class ClearanceModel:
    """Distances between the arm's links and a scene, with the clearance each pair must keep.

    Obstacles keep δ from every link except the gripper's, which must only not enter them
    (it reaches onto the surface it picks from); the table keeps the same rule; graspable
    objects are left out, since the hand touches and carries them.
    """

    def __init__(self, profile: RobotProfile, scene: Scene | None, clearance_m: float,
                 self_collision: bool | None = None) -> None:
        from handteach.mapping.retarget.collision_limit import CollisionLimit
        from handteach.mapping.retarget.state import KinematicState
        from handteach.robot.kinematics import RobotModel

        obstacles = None
        if scene is not None:
            obstacles = Scene(scene.name, scene.description, tuple(scene.obstacles), scene.target_tolerance_m)
        self.robot = RobotModel(profile)
        self.limit = CollisionLimit(self.robot, obstacles, clearance_m=clearance_m, self_collision=self_collision)
        self.state = KinematicState(self.robot)
        gripper = self.limit.gripper_links
        self.required_m = np.array([
            0.0 if (not p.self_collision and p.first.rsplit("_", 1)[0] in gripper) else clearance_m
            for p in self.limit.pairs])
        self.active = self.limit._active.copy()

    def distances_m(self, q_rad: FloatArray) -> FloatArray:
        self.state.update(q_rad)
        d = self.limit._compute_distances(self.state)
        d[~self.active] = np.inf
        return d

    def worst(self, q_rad: FloatArray) -> tuple[float, float, str]:
        """(distance, required clearance, pair label) of the pair nearest its clearance."""
        d = self.distances_m(q_rad)
        margin = d - self.required_m
        k = int(np.argmin(margin))
        pair = self.limit.pairs[k]
        return float(d[k]), float(self.required_m[k]), f"{pair.first} – {pair.second}"


def interpolated(q_a: FloatArray, q_b: FloatArray, step_rad: float) -> list[FloatArray]:
    """Poses strictly between q_a and q_b (and q_b itself), no joint moving more than step_rad."""
    n = max(1, int(np.ceil(float(np.max(np.abs(q_b - q_a))) / step_rad)))
    return [q_a + (q_b - q_a) * (k / n) for k in range(1, n + 1)]


def preflight(
    demo: Demonstration,
    profile: RobotProfile,
    scene: Scene | None,
    measured_q_rad: FloatArray | None,
    options: PreflightOptions | None = None,
    clearance: ClearanceModel | None = None,
    via_rad: FloatArray | None = None,
) -> PreflightReport:
    """Check demo against the connected arm (profile, measured pose) and scene; the approach goes
    by ``via_rad`` where given."""
    options = options or PreflightOptions()
    steps = demo.steps
    if not steps:
        return PreflightReport((PreflightProblem(0, 0.0, "limit", "the demonstration holds no steps"),))
    t0 = steps[0].t_s
    if demo.info.robot != profile.name or tuple(demo.info.joint_names) != profile.arm_joints:
        detail = (f"recorded on {demo.info.robot} {list(demo.info.joint_names)}; the connected arm is "
                  f"{profile.name} {list(profile.arm_joints)}")
        return PreflightReport((PreflightProblem(0, 0.0, "robot", detail),))
    problems: list[PreflightProblem] = []
    q = demo.q_array()
    # -- limits ------------------------------------------------------------------------
    tol = 1e-6
    bad = ~np.isfinite(q) | (q < profile.lower_rad - tol) | (q > profile.upper_rad + tol)
    if np.any(bad):
        i, j = (int(v) for v in np.argwhere(bad)[0])
        problems.append(PreflightProblem(
            i, steps[i].t_s - t0, "limit",
            f"{profile.arm_joints[j]} = {q[i, j]:.4f} rad is outside "
            f"[{profile.lower_rad[j]:.4f}, {profile.upper_rad[j]:.4f}] rad"))
    # -- approach: speed and length ----------------------------------------------------
    legs: list[tuple[FloatArray, FloatArray]] = []     # (from, to) of each move of the approach
    if measured_q_rad is not None:
        measured = np.asarray(measured_q_rad, dtype=float)
        first = profile.clip(q[0])
        legs = [(measured, first)] if via_rad is None else [(measured, profile.clip(via_rad)),
                                                            (profile.clip(via_rad), first)]
        for start, end in legs:
            problem = _approach_problem(start, end, profile, options)
            if problem is not None:
                problems.append(problem)
                break
    # -- clearance along the approach and the path -------------------------------------
    samples = 0
    min_clearance = float("inf")
    if options.check_collisions:
        model = clearance or ClearanceModel(profile, scene, options.clearance_m, options.self_collision)
        qc = np.clip(np.nan_to_num(q), profile.lower_rad, profile.upper_rad)

        def first_collision(poses: list[FloatArray]) -> tuple[float, float, str] | None:
            nonlocal samples, min_clearance
            for pose in poses:
                samples += 1
                d, required, label = model.worst(pose)
                min_clearance = min(min_clearance, d)
                if d < required - 1e-9:
                    return d, required, label
            return None

        def first_collision_leaving(start: FloatArray, poses: list[FloatArray]) -> tuple[float, float, str] | None:
            """Like first_collision, but a pair the arm already stands too close to (the fingers that
            just set a part down on the table) only counts where the way takes it closer still."""
            nonlocal samples, min_clearance
            allowed = np.minimum(model.required_m, model.distances_m(start) - APPROACH_DEEPER_M)
            for pose in poses:
                samples += 1
                d = model.distances_m(pose)
                k = int(np.argmin(d - allowed))
                min_clearance = min(min_clearance, float(np.min(d)))
                if d[k] < allowed[k] - 1e-9:
                    pair = model.limit.pairs[k]
                    return float(d[k]), float(model.required_m[k]), f"{pair.first} – {pair.second}"
            return None

        if legs and not any(p.kind == "approach" for p in problems):
            by = "" if via_rad is None else " by its home pose"
            for start, end in legs:
                hit = first_collision_leaving(start, interpolated(start, end, options.interpolation_step_rad))
                if hit is not None:
                    problems.append(PreflightProblem(
                        0, 0.0, "approach",
                        f"{APPROACH_BLOCKED}{by} to the first step passes {hit[2]} at {hit[0] * 1000:.1f} mm "
                        f"(needs {hit[1] * 1000:.1f} mm)"))
                    break
        hit = first_collision([qc[0]])
        if hit is not None:
            problems.append(_collision(0, steps[0].t_s - t0, hit, between=False))
        else:
            for i in range(1, len(steps)):
                hit = first_collision(interpolated(qc[i - 1], qc[i], options.interpolation_step_rad))
                if hit is not None:
                    problems.append(_collision(i, steps[i].t_s - t0, hit,
                                               between=not np.allclose(qc[i - 1], qc[i])))
                    break
    problems.sort(key=lambda p: (p.step, p.kind != "approach"))
    return PreflightReport(tuple(problems), samples, min_clearance)


def _approach_problem(start: FloatArray, end: FloatArray, profile: RobotProfile,
                      options: PreflightOptions) -> PreflightProblem | None:
    """One move of the approach: too long for the player's longest first move, or too fast."""
    distance = np.abs(end - start)
    moving_time_s = max(options.approach_time_s, float(np.max(distance)) / options.approach_speed_rad_s)
    peak = _MIN_JERK_PEAK * distance / moving_time_s
    j = int(np.argmax(distance))
    if moving_time_s > MAX_APPROACH_TIME_S + 1e-9:
        return PreflightProblem(
            0, 0.0, "approach",
            f"the first pose is {distance[j]:.2f} rad away on {profile.arm_joints[j]}: at "
            f"{options.approach_speed_rad_s:.2f} rad/s the approach would take {moving_time_s:.1f} s, more "
            f"than {MAX_APPROACH_TIME_S:.0f} s; bring the arm nearer the first pose first")
    if np.any(peak > profile.velocity_rad_s):
        k = int(np.argmax(peak / profile.velocity_rad_s))
        return PreflightProblem(
            0, 0.0, "approach",
            f"the approach would reach {peak[k]:.2f} rad/s on {profile.arm_joints[k]}, above its limit "
            f"{profile.velocity_rad_s[k]:.2f} rad/s")
    return None


def _collision(step: int, t_s: float, hit: tuple[float, float, str], between: bool) -> PreflightProblem:
    d, required, label = hit
    where = f"on the way from step {step - 1} to step {step}" if between else "at this step"
    what = "penetrates" if d <= 0 else f"comes within {d * 1000:.1f} mm (needs {required * 1000:.1f} mm)"
    return PreflightProblem(step, t_s, "collision", f"{label} {what} {where}")
