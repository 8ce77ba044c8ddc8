"""The grasp-stability experiment: carry objects along aggressive references, GWS constraint off and on.

In PyBullet (real contacts and friction, the simulated Panda) an object is held between the
fingers with a light grip and carried along a scripted operator reference: a fast lift, a
descent that stops dead, a sideways dash that stops dead, a vertical shake. Trial i is one of
the objects at an aggressiveness that grows from gentle to violent over the trials. The
retargeting QP streams the arm along the reference at the control rate, once with the held
object unknown to it (off) and once with the grasp-wrench constraint on.

Before the trials the simulator's own friction is measured for each object (a force ramp
along the pads and a torque ramp about the grip axis until the object moves): the QP gets
those mu and gamma, so the constraint and the plant agree.

Per trial: slip is the largest displacement of the object's corners in the end-effector frame
against their place when the carry began; a drop is no finger contact for ``drop_contact_s``
or a slip beyond ``drop_slip_m``; lag is the mean distance between the reference and where
the arm's end effector actually is.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from handteach.devices.sim import SimConfig, SimDevice
from handteach.mapping.retarget.grasp_wrench import FloatArray
from handteach.mapping.retarget.held_object import HeldObject, box_inertia_kg_m2
from handteach.mapping.retarget.retargeter import RetargetConfig, Retargeter
from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import RobotProfile, load_profile
from handteach.robot.scene import Scene, SceneObject, load_scene


@dataclass(frozen=True)
class BenchObject:
    """An object of the experiment and how it is held."""

    name: str
    size_m: tuple[float, float, float]     # box edges; y lies along the grip axis
    mass_kg: float
    friction: float                        # PyBullet lateral friction (the fingers have 1.0)
    # the object's centre lies this far beyond the fingertips along the approach axis: it
    # is held above its centre of mass, so accelerations also twist it about the grip axis
    com_offset_m: float


def seed_b_cube() -> BenchObject:
    """Seed B's cube (its scene's size, mass and friction), held 8 mm above its centre."""
    cube = load_scene("seed_b").get("cube")
    return BenchObject("cube", cube.size_m, cube.mass_kg, cube.friction, 0.008)


# a tall, heavier, smoother box (a full bottle, a metal bar) held near its top: its COM hangs
# 6 cm below the fingertips, so every sideways acceleration also twists it about the grip axis
TALL_BOX = BenchObject("tall box", (0.04, 0.04, 0.16), 0.4, 0.3, 0.06)


@dataclass(frozen=True)
class GraspBenchConfig:
    trials: int = 50                      # per arm of the experiment (off and on)
    seed: int = 0
    objects: tuple[BenchObject, ...] = field(default_factory=lambda: (seed_b_cube(), TALL_BOX))
    grip_force_n: float = 10.0            # a light grip: with the profile's 70 N nothing ever slips
    control_dt_s: float = 1.0 / 60.0      # the QP's period (4 physics steps)
    # the retargeting's pose-error rate [1/s]: brisk (the live default is 3), so a jerk of the
    # reference reaches the arm. None (the whole error each period) makes a bang-bang tracker
    # that the constrained arm cannot brake in time: it overshoots and swings about.
    task_rate_per_s: float | None = 25.0
    # GWS fraction the constrained QP keeps in reserve; it covers PyBullet's coupling of
    # sliding and twisting (a pad pulled and twisted at once lets go at about 0.85 of each alone)
    grasp_margin: float = 0.2
    cone_edges: int = 8
    drop_slip_m: float = 0.02             # slip beyond this counts as dropped
    drop_contact_s: float = 0.1           # no finger contact this long counts as dropped
    settle_s: float = 0.5                 # after closing, before the carry begins
    # the first trial's aggressiveness (the last one's is 1): below about this every object
    # holds without help, and those trials would show nothing
    gentlest: float = 0.25

    def __post_init__(self) -> None:
        if self.trials < 1:
            raise ValueError(f"trials must be at least 1, got {self.trials}")
        if not (math.isfinite(self.grip_force_n) and self.grip_force_n > 0):
            raise ValueError(f"grip force must be > 0 N, got {self.grip_force_n}")
        if not self.objects:
            raise ValueError("the experiment needs at least one object")


@dataclass(frozen=True)
class Breakaway:
    """What the simulator's contacts resist, measured by ramps."""

    force_n: float                        # along the pads (the approach axis)
    torque_nm: float                      # about the grip axis
    mu: float                             # force / (2 x grip force)
    torsion_m: float                      # gamma = torque / (2 x grip force)
    # the ramp ended before the object moved: the value is a lower bound (the QP is then
    # told less than the grip can do, which errs on the safe side)
    held_to_end: tuple[bool, bool] = (False, False)   # (force, torque)


@dataclass(frozen=True)
class TrialResult:
    index: int
    object_name: str
    aggressiveness: float                 # 0 gentle … 1 violent
    constrained: bool
    dropped: bool
    slip_mm: float                        # max corner slip before any drop
    lag_mm_mean: float
    margin_min: float | None              # smallest GWS margin the QP reported (constrained only)


@dataclass(frozen=True)
class ArmSummary:
    drops: int
    drop_rate: float
    slip_mm_max: float
    lag_mm_mean: float

    @classmethod
    def of(cls, trials: list[TrialResult]) -> ArmSummary:
        drops = sum(t.dropped for t in trials)
        return cls(drops, drops / max(len(trials), 1),
                   max((t.slip_mm for t in trials), default=0.0),
                   float(np.mean([t.lag_mm_mean for t in trials])) if trials else 0.0)

    def to_json(self) -> dict[str, float | int]:
        return {"drops": self.drops, "drop_rate": round(self.drop_rate, 4),
                "slip_mm_max": round(self.slip_mm_max, 3), "lag_mm_mean": round(self.lag_mm_mean, 3)}


@dataclass
class GraspBenchResult:
    config: GraspBenchConfig
    breakaway: dict[str, Breakaway]
    off: list[TrialResult]
    on: list[TrialResult]
    wall_s: float

    def summary(self, constrained: bool) -> ArmSummary:
        return ArmSummary.of(self.on if constrained else self.off)

    def to_json(self) -> dict[str, object]:
        return {
            "trials": self.config.trials,
            "off": self.summary(False).to_json(),
            "on": self.summary(True).to_json(),
            "seed": self.config.seed,
            "grip_force_n": self.config.grip_force_n,
            "grasp_margin": self.config.grasp_margin,
            "breakaway": {name: {"force_n": round(b.force_n, 4), "torque_nm": round(b.torque_nm, 5),
                                 "mu": round(b.mu, 5), "torsion_m": round(b.torsion_m, 6),
                                 "force_is_lower_bound": b.held_to_end[0],
                                 "torque_is_lower_bound": b.held_to_end[1]}
                          for name, b in self.breakaway.items()},
            "per_object": {
                obj.name: {"off": ArmSummary.of([t for t in self.off if t.object_name == obj.name]).to_json(),
                           "on": ArmSummary.of([t for t in self.on if t.object_name == obj.name]).to_json()}
                for obj in self.config.objects},
            "wall_s": round(self.wall_s, 1),
        }

    def table(self) -> str:
        rows = [f"grasp bench: {self.config.trials} trials each way, seed {self.config.seed}, "
                f"grip {self.config.grip_force_n:g} N, margin {self.config.grasp_margin:g}",
                f"{'':14}{'drops':>7}{'drop rate':>11}{'slip max mm':>13}{'lag mean mm':>13}"]
        for label, constrained in (("GWS off", False), ("GWS on", True)):
            s = self.summary(constrained)
            rows.append(f"{label:14}{s.drops:>7d}{s.drop_rate:>11.0%}{s.slip_mm_max:>13.2f}{s.lag_mm_mean:>13.1f}")
        for obj in self.config.objects:
            for label, trials in (("off", self.off), ("on", self.on)):
                s = ArmSummary.of([t for t in trials if t.object_name == obj.name])
                rows.append(f"  {obj.name + ' ' + label:12}{s.drops:>7d}{s.drop_rate:>11.0%}"
                            f"{s.slip_mm_max:>13.2f}{s.lag_mm_mean:>13.1f}")
        for name, b in self.breakaway.items():
            at_least = [">= " if bound else "" for bound in b.held_to_end]
            rows.append(f"measured {name}: breakaway {at_least[0]}{b.force_n:.2f} N (mu {b.mu:.3f}), "
                        f"{at_least[1]}{b.torque_nm:.3f} N m (gamma {b.torsion_m * 1000:.1f} mm)")
        rows.append(f"wall time {self.wall_s:.1f} s")
        return "\n".join(rows)


# -- the references -------------------------------------------------------------------------
Reference = Callable[[float], FloatArray]          # t [s] -> position offset [m] from the start


def _min_jerk(u: float) -> float:
    u = min(max(u, 0.0), 1.0)
    return u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)


def make_reference(aggressiveness: float, rng: np.random.Generator) -> tuple[Reference, float]:
    """A scripted operator motion (offsets from the start, metres) and its duration [s].

    Lift fast, drop back at constant speed and stop dead, dash sideways and stop dead, shake
    up and down; every speed grows with ``aggressiveness`` and the sizes and the direction of
    the dash vary with the trial's random numbers.
    """
    s = float(np.clip(aggressiveness, 0.0, 1.0))
    lift_m = rng.uniform(0.08, 0.12)
    lift_s = 1.0 - 0.8 * s
    drop_speed = 0.15 + 1.05 * s * rng.uniform(0.85, 1.0)
    drop_m = lift_m * rng.uniform(0.8, 1.0)
    heading = rng.uniform(0.0, 2.0 * np.pi)
    dash_dir = np.array([math.cos(heading), math.sin(heading), 0.0])
    dash_speed = 0.15 + 1.05 * s * rng.uniform(0.85, 1.0)
    dash_m = rng.uniform(0.08, 0.12)
    shake_m = 0.004 + 0.02 * s
    shake_hz = 1.5 + 2.5 * s
    shake_s = 1.0
    # phase boundaries
    t0 = 0.2
    t1 = t0 + lift_s
    t2 = t1 + 0.3
    t3 = t2 + drop_m / drop_speed
    t4 = t3 + 0.4
    t5 = t4 + dash_m / dash_speed
    t6 = t5 + 0.4
    t7 = t6 + shake_s
    end = t7 + 0.5
    up = np.array([0.0, 0.0, 1.0])

    def offset(t: float) -> FloatArray:
        z = lift_m * _min_jerk((t - t0) / lift_s)
        if t > t2:
            z -= drop_m * min((t - t2) / (t3 - t2), 1.0)
        p = z * up
        if t > t4:
            p = p + dash_m * min((t - t4) / (t5 - t4), 1.0) * dash_dir
        if t6 < t < t7:
            p = p + shake_m * math.sin(2.0 * math.pi * shake_hz * (t - t6)) * up
        return np.asarray(p, dtype=float)

    return offset, end


# -- the plant --------------------------------------------------------------------------------
class GraspPlant:
    """One simulated Panda holding one bench object (teleported into the open fingers)."""

    def __init__(self, profile: RobotProfile, obj: BenchObject) -> None:
        self.profile = profile
        self.obj = obj
        scene_object = SceneObject(obj.name, "graspable", obj.size_m, (0.6, 0.4, 0.2), mass_kg=obj.mass_kg,
                                   friction=obj.friction)
        self.sim = SimDevice(profile, Scene("grasp-bench", "", (scene_object,)),
                             config=SimConfig(with_ground=False, start_pose="home"))
        self.sim.connect()
        self.body = self.sim.object_ids[obj.name]
        self.ee_link = self.sim.link_ids[profile.ee_frame]
        self.centre_ee_m = np.array([0.0, 0.0, obj.com_offset_m])
        half = 0.5 * np.asarray(obj.size_m)
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
        self.corners_obj_m = signs * half

    def close(self) -> None:
        self.sim.disconnect()

    def ee_pose(self) -> FloatArray:
        c = self.sim.client
        state = c.getLinkState(self.sim.robot_id, self.ee_link, computeForwardKinematics=True)
        T = np.eye(4)
        T[:3, :3] = np.array(c.getMatrixFromQuaternion(state[5])).reshape(3, 3)
        T[:3, 3] = state[4]
        return T

    def object_in_ee(self) -> FloatArray:
        pos, quat = self.sim.client.getBasePositionAndOrientation(self.body)
        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat(quat).as_matrix()
        T[:3, 3] = pos
        return np.asarray(np.linalg.solve(self.ee_pose(), T), dtype=float)

    def corners_in_ee(self) -> FloatArray:
        T = self.object_in_ee()
        return np.asarray(self.corners_obj_m @ T[:3, :3].T + T[:3, 3], dtype=float)

    def grasp(self, q_rad: FloatArray, settle_s: float) -> None:
        """The arm at q, the object between the open fingers (no gravity), close, let it hang."""
        sim, c = self.sim, self.sim.client
        sim.set_joint_positions_now(q_rad)
        c.setGravity(0.0, 0.0, 0.0)
        sim.set_gripper(self.profile.gripper.open_width_m)
        sim.advance(0.3)
        T = self.ee_pose()
        centre = T[:3, 3] + T[:3, :3] @ self.centre_ee_m
        c.resetBasePositionAndOrientation(self.body, centre.tolist(),
                                          Rotation.from_matrix(T[:3, :3]).as_quat().tolist())
        c.resetBaseVelocity(self.body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        sim.set_gripper(self.profile.gripper.closed_width_m)
        sim.advance(self.profile.gripper.travel_time_s())
        c.setGravity(0.0, 0.0, -9.81)
        sim.advance(settle_s)

    def held_width_m(self) -> float:
        return self.sim.state().gripper_width_m

    def measure_breakaway(self, q_rad: FloatArray, grip_force_n: float) -> Breakaway:
        """Ramp a force along the approach axis, then a torque about the grip axis, until the
        object starts to move (0.2 mm, or 0.005 rad), without gravity."""
        import pybullet

        c = self.sim.client
        loads: list[float] = []
        held_to_end: list[bool] = []
        for kind, rate in (("force", 20.0 / 4.0), ("torque", 1.0 / 4.0)):   # per second of sim time
            self.grasp(q_rad, 0.1)
            c.setGravity(0.0, 0.0, 0.0)
            self.sim.advance(0.1)
            start = self.object_in_ee()
            T = self.ee_pose()
            dt = self.sim.config.timestep_s
            load = 0.0
            held = True
            for _ in range(int(4.0 / dt)):
                load += rate * dt
                if kind == "force":
                    pos, _ = c.getBasePositionAndOrientation(self.body)
                    c.applyExternalForce(self.body, -1, (T[:3, 2] * load).tolist(), pos, pybullet.WORLD_FRAME)
                else:
                    c.applyExternalTorque(self.body, -1, (T[:3, 1] * load).tolist(), pybullet.WORLD_FRAME)
                self.sim.advance(dt)
                now = self.object_in_ee()
                moved = float(np.linalg.norm(now[:3, 3] - start[:3, 3]))
                turned = float(Rotation.from_matrix(start[:3, :3].T @ now[:3, :3]).magnitude())
                if moved > 0.0002 or turned > 0.005:
                    held = False
                    break
            loads.append(load)
            held_to_end.append(held)
        c.setGravity(0.0, 0.0, -9.81)
        force, torque = loads
        return Breakaway(force, torque, force / (2.0 * grip_force_n), torque / (2.0 * grip_force_n),
                         (held_to_end[0], held_to_end[1]))


def held_object_for(obj: BenchObject, breakaway: Breakaway, width_m: float, grip_force_n: float) -> HeldObject:
    """What the QP knows of the object: its mass properties and the measured friction."""
    return HeldObject.between_fingers(
        obj.mass_kg, box_inertia_kg_m2(obj.mass_kg, np.asarray(obj.size_m)), np.array([0.0, 0.0, obj.com_offset_m]),
        width_m, breakaway.mu, grip_force_n, torsion_m=breakaway.torsion_m, name=obj.name)


def run_trial(plant: GraspPlant, retargeter: Retargeter, held: HeldObject | None, reference: Reference,
              duration_s: float, config: GraspBenchConfig, index: int, aggressiveness: float) -> TrialResult:
    profile = plant.profile
    q0 = profile.home_rad
    plant.grasp(q0, config.settle_s)
    retargeter.reset(q0)
    retargeter.set_held_object(held)
    T0 = retargeter.ee_pose()
    start_corners = plant.corners_in_ee()
    dt = config.control_dt_s
    steps = int(math.ceil(duration_s / dt))
    no_contact_s = 0.0
    dropped = False
    slip_max_m = 0.0
    lag_m: list[float] = []
    margins: list[float] = []
    T_target = T0.copy()
    for k in range(steps):
        t = (k + 1) * dt
        T_target[:3, 3] = T0[:3, 3] + reference(t)
        retargeter.set_target(T_target)
        result = retargeter.step(dt)
        if retargeter.grasp_margin is not None:
            margins.append(retargeter.grasp_margin)
        plant.sim.stream_to(result.q_rad, result.dq_rad / dt, dt)
        plant.sim.advance(dt)
        lag_m.append(float(np.linalg.norm(plant.ee_pose()[:3, 3] - T_target[:3, 3])))
        if dropped:
            continue
        slip = float(np.max(np.linalg.norm(plant.corners_in_ee() - start_corners, axis=1)))
        slip_max_m = max(slip_max_m, slip)
        no_contact_s = 0.0 if plant.sim.finger_contacts(plant.obj.name) else no_contact_s + dt
        if slip > config.drop_slip_m or no_contact_s >= config.drop_contact_s:
            dropped = True
    # come to rest before the next trial's teleport
    plant.sim.move_to(retargeter.q_rad, 0.2, blocking=False)
    return TrialResult(index, plant.obj.name, aggressiveness, held is not None, dropped,
                       min(slip_max_m, config.drop_slip_m) * 1000.0 if dropped else slip_max_m * 1000.0,
                       float(np.mean(lag_m)) * 1000.0, min(margins) if margins else None)


def run_grasp_bench(config: GraspBenchConfig | None = None,
                    progress: Callable[[TrialResult], None] | None = None) -> GraspBenchResult:
    config = config or GraspBenchConfig()
    started = time.perf_counter()
    base = load_profile("panda")
    profile = dataclasses.replace(base, gripper=dataclasses.replace(base.gripper, force_n=config.grip_force_n))
    robot = RobotModel(profile)
    retarget_config = RetargetConfig(collision=False, task_rate_per_s=config.task_rate_per_s,
                                     dt_s=config.control_dt_s, grasp_margin=config.grasp_margin,
                                     grasp_cone_edges=config.cone_edges)
    retargeter = Retargeter(robot, None, retarget_config)
    plants = [GraspPlant(profile, obj) for obj in config.objects]
    breakaway: dict[str, Breakaway] = {}
    helds: list[HeldObject] = []
    try:
        for plant in plants:
            b = plant.measure_breakaway(profile.home_rad, config.grip_force_n)
            breakaway[plant.obj.name] = b
            plant.grasp(profile.home_rad, config.settle_s)
            helds.append(held_object_for(plant.obj, b, plant.held_width_m(), config.grip_force_n))
        per_object = math.ceil(config.trials / len(plants))
        results: dict[bool, list[TrialResult]] = {False: [], True: []}
        for i in range(config.trials):
            which = i % len(plants)
            level = i // len(plants)
            aggressiveness = config.gentlest + (1.0 - config.gentlest) * level / max(per_object - 1, 1)
            for constrained in (False, True):
                # the same reference both ways
                reference, duration = make_reference(aggressiveness, np.random.default_rng([config.seed, i]))
                trial = run_trial(plants[which], retargeter, helds[which] if constrained else None, reference,
                                  duration, config, i, aggressiveness)
                results[constrained].append(trial)
                if progress is not None:
                    progress(trial)
    finally:
        for plant in plants:
            plant.close()
    return GraspBenchResult(config, breakaway, results[False], results[True], time.perf_counter() - started)
