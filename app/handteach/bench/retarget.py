"""Benchmark ``retarget``: our retargeting QP against pink on the same target stream.

One run, both solvers fed the same end-effector targets, for both arms:

- wrist paths from ../shared/data: the wrist of dexretargeting_human_hand.mp4 tracked by
  MediaPipe and fitted in metres (PnP), and the index fingertip of the keypoint file
  dexretargeting_human_joint_right.npy (its motion about the wrist), both carried into the
  arm's workspace by the clutch (anchored at the arm's home pose);
- the pieces joined by one-second transitions (a hand moves continuously);
- scripted paths: a circle and a figure of eight about the home pose, and for the PX100 the
  Seed-B arc through the platform.

Ours: :class:`handteach.mapping.retarget.Retargeter` (the exact step when no row binds, else
an active-set step on the same Cholesky factor, PIQP dense only where that fails its KKT check).
Pink: pin-pink with PIQP, the same tasks (frame position + orientation, or position + pitch
through a small pink task; posture; low acceleration), the same costs, gains and
Levenberg-Marquardt damping, and its configuration, velocity and acceleration
limits. Timed per step: target set-up, QP build and solve, integration, forward kinematics;
each step's time is the faster of two identical runs (see ``run``). Every step is timed twice
over: by the wall clock and by the thread's CPU time (``time.thread_time``), which does not
count the time other processes hold the core; on a busy machine the CPU-time figures
(``*_cpu_*`` keys, the table's second block) are the ones to compare between runs.
Error: mean distance of the end effector from the step's target [mm]. Collision: ours with
the clearance dampers on in the Seed-B scene (arm-object pairs, the Panda's self pairs).

Holding: ours on the Panda with an object in the gripper (the grasp-wrench rows and their
slack on); with nothing held the QP is the same as without them.

Keys: ours_us_p50, ours_us_p99, pink_us_p50, speedup (pink p50 / ours p50), ours_err_mm,
pink_err_mm, collision_us_p50, collision_us_p99, steps, per_robot (each arm's collision_us_p50/p99
and collision_err_mm; the Panda's with holding_us_p50/p99, holding_err_mm); the same in thread
CPU time: ours_cpu_us_p50, ours_cpu_us_p99, pink_cpu_us_p50, pink_cpu_us_p99, speedup_cpu,
collision_cpu_us_p50, collision_cpu_us_p99 (and per robot).
Goals: speedup >= 4 with error no worse than pink's; collision p99 <= 150 us.
"""

from __future__ import annotations

import argparse
import gc
import time
from typing import Any

import numpy as np

DT_S = 1.0 / 30.0
VIDEO = "dexretargeting_human_hand.mp4"
KEYPOINTS = "dexretargeting_human_joint_right.npy"
QUICK_FRAMES = 120
ROBOTS = ("px100", "panda")
# hand motion → arm motion: the PX100's workspace is about half the Panda's
MOTION_SCALE = {"px100": 0.3, "panda": 1.0}


# -- target streams -----------------------------------------------------------------------
def _video_wrist_poses(quick: bool) -> list[tuple[np.ndarray, np.ndarray]]:
    """(wrist position, hand rotation) in the camera frame along the reference video."""
    from handteach.hand.pose import HandPoseEstimator
    from handteach.paths import shared_data_path
    from handteach.tracking.mediapipe_tracker import MediaPipeTracker
    from handteach.tracking.sources import VideoSource

    poses = []
    estimator = HandPoseEstimator()
    source = VideoSource(shared_data_path() / VIDEO, paced=False, size=(640, 360),
                         max_frames=QUICK_FRAMES if quick else None)
    with MediaPipeTracker() as tracker, source:
        while (frame := source.read()) is not None:
            obs = tracker.track(frame)
            pose = estimator.estimate(obs) if obs is not None else None
            if pose is not None:
                poses.append((pose.wrist_cam_m, pose.R_hand_to_cam))
    return poses


def _keypoint_path(quick: bool) -> list[tuple[np.ndarray, np.ndarray]]:
    """The index fingertip's motion about the wrist, as a camera-frame path (x3 larger)."""
    from handteach.hand.landmarks import Landmark
    from handteach.paths import shared_data_path

    keypoints = np.load(shared_data_path() / KEYPOINTS)
    if quick:
        keypoints = keypoints[:QUICK_FRAMES]
    tip = keypoints[:, int(Landmark.INDEX_TIP)]
    path = 3.0 * (tip - tip[0]) + np.array([0.0, 0.0, 0.5])
    return [(p, np.eye(3)) for p in path]


def _clutched_targets(T_home: np.ndarray, poses: list[tuple[np.ndarray, np.ndarray]],
                      scale: float) -> list[np.ndarray]:
    from handteach.mapping.workspace import Clutch, WorkspaceTransform

    if not poses:
        return []
    clutch = Clutch(WorkspaceTransform(scale=scale))
    clutch.engage(poses[0][0], poses[0][1], T_home)
    return [t for p, R in poses if (t := clutch.target(p, R)) is not None]


def _scripted_targets(T_home: np.ndarray, radius_m: float, quick: bool) -> list[np.ndarray]:
    n = 90 if quick else 300
    s = np.linspace(0.0, 2.0 * np.pi, n)
    targets = []
    for x, y, z in zip(np.zeros(n), radius_m * np.sin(s), radius_m * (1 - np.cos(s)) * 0.5, strict=True):
        T = T_home.copy()
        T[:3, 3] += [x, y, z]
        targets.append(T)
    for a in s:    # a figure of eight in the vertical plane facing the arm
        T = T_home.copy()
        T[:3, 3] += [0.3 * radius_m * np.sin(2 * a), radius_m * np.sin(a), 0.5 * radius_m * np.sin(2 * a)]
        targets.append(T)
    return targets


def _seed_b_arc(quick: bool) -> list[np.ndarray]:
    """The PX100's arc through the Seed-B platform (its tool tilted down by 0.6 rad)."""
    n = 60 if quick else 150
    pitch = 0.6
    targets = []
    for a in np.radians(np.linspace(-10.0, 80.0, n)):
        p = np.array([0.2 * np.cos(a), 0.2 * np.sin(a), 0.08])
        cy, sy, cp, sp = np.cos(a), np.sin(a), np.cos(pitch), np.sin(pitch)
        T = np.eye(4)
        T[:3, :3] = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]]) @ np.array([[cp, 0, sp], [0, 1, 0],
                                                                                   [-sp, 0, cp]])
        T[:3, 3] = p
        targets.append(T)
    return targets


def _joined(pieces: list[list[np.ndarray]], frames: int = 30) -> list[np.ndarray]:
    """The pieces one after another, each reached from the last over ``frames`` steps (an
    operator's hand moves continuously; a jump would measure a step response instead)."""
    import pinocchio as pin

    out: list[np.ndarray] = []
    for piece in pieces:
        if not piece:
            continue
        if out:
            A, B = out[-1], piece[0]
            log = pin.log3(A[:3, :3].T @ B[:3, :3])
            for s in np.linspace(0.0, 1.0, frames + 2)[1:-1]:
                T = np.eye(4)
                T[:3, :3] = A[:3, :3] @ pin.exp3(s * log)
                T[:3, 3] = (1 - s) * A[:3, 3] + s * B[:3, 3]
                out.append(T)
        out.extend(piece)
    return out


def _streams(robot: str, quick: bool, video_poses, keypoint_poses) -> tuple[list[np.ndarray], np.ndarray]:
    from handteach.robot.kinematics import RobotModel
    from handteach.robot.profile import load_profile

    profile = load_profile(robot)
    model = RobotModel(profile)
    T_home = model.frame_pose(profile.home_rad)
    scale = MOTION_SCALE[robot]
    pieces = [_clutched_targets(T_home, video_poses, scale), _clutched_targets(T_home, keypoint_poses, scale),
              _scripted_targets(T_home, 0.1 * scale, quick)]
    if robot == "px100":
        pieces.append(_seed_b_arc(quick))
    return _joined(pieces), profile.home_rad


# -- the two solvers ----------------------------------------------------------------------
def _run_ours(robot: str, targets: list[np.ndarray], q0: np.ndarray, collision: bool,
              holding: bool = False) -> dict[str, Any]:
    from handteach.mapping.retarget import HeldObject, RetargetConfig, Retargeter, box_inertia_kg_m2
    from handteach.robot.kinematics import RobotModel
    from handteach.robot.profile import load_profile
    from handteach.robot.scene import load_scene

    profile = load_profile(robot)
    model = RobotModel(profile)
    scene = load_scene("seed_b") if collision else None
    retargeter = Retargeter(model, scene, RetargetConfig(collision=collision, dt_s=DT_S))
    retargeter.reset(q0)
    if holding:
        # the grasp bench's tall box on a light grip: the GWS rows bind often along these paths
        mass_kg = 0.36
        retargeter.set_held_object(HeldObject.between_fingers(
            mass_kg, box_inertia_kg_m2(mass_kg, np.array([0.04, 0.04, 0.16])), np.array([0.0, 0.0, 0.06]),
            0.04, 0.3, 10.0, torsion_m=0.0127))
    times, cpu_times, errors = [], [], []
    fid = retargeter.solver.state.frame_id(profile.ee_frame)
    for T in targets:
        t0, c0 = time.perf_counter(), time.thread_time()
        retargeter.set_target(T)
        retargeter.step(DT_S)
        c1, t1 = time.thread_time(), time.perf_counter()
        times.append(t1 - t0)
        cpu_times.append(c1 - c0)
        state = retargeter.solver.state
        state.update(retargeter.q_rad)
        errors.append(float(np.linalg.norm(state.frame_translation(fid) - T[:3, 3])))
    return {"us": np.array(times) * 1e6, "cpu_us": np.array(cpu_times) * 1e6, "err_m": np.array(errors)}


def _pink_pitch_task(frame: str, cost: float, gain: float, lm_damping: float):
    """Pink has no tool-pitch task; this is ours (ToolPitchTask) as a pink task."""
    import pinocchio as pin
    from pink.tasks import Task

    from handteach.mapping.retarget.pitch_task import pitch_of

    class PinkPitchTask(Task):
        def __init__(self) -> None:
            super().__init__(cost=cost, gain=gain, lm_damping=lm_damping)
            self.target_rad = 0.0

        def __repr__(self) -> str:
            return f"PinkPitchTask(frame={frame}, target={self.target_rad:.3f})"

        def compute_error(self, configuration):
            R = configuration.get_transform_frame_to_world(frame).rotation
            return np.array([pitch_of(R, 0) - self.target_rad])

        def compute_jacobian(self, configuration):
            fid = configuration.model.getFrameId(frame)
            J = pin.getFrameJacobian(configuration.model, configuration.data, fid,
                                     pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            a = configuration.get_transform_frame_to_world(frame).rotation[:, 0]
            n = np.cross([0.0, 0.0, 1.0], a)
            return (n / np.linalg.norm(n)) @ J[3:][None, :] if np.linalg.norm(n) > 1e-9 else J[4:5]

    return PinkPitchTask()


def _run_pink(robot: str, targets: list[np.ndarray], q0: np.ndarray) -> dict[str, Any]:
    import pink
    import pinocchio as pin
    from pink.exceptions import NoSolutionFound
    from pink.limits import AccelerationLimit, ConfigurationLimit, VelocityLimit
    from pink.tasks import FrameTask, LowAccelerationTask, PostureTask

    from handteach.mapping.retarget import RetargetConfig
    from handteach.mapping.retarget.pitch_task import pitch_of
    from handteach.robot.kinematics import RobotModel
    from handteach.robot.profile import load_profile

    profile = load_profile(robot)
    model = RobotModel(profile).model
    cfg = RetargetConfig()
    # the same joint range as ours: the limits less the margin
    model.lowerPositionLimit = model.lowerPositionLimit + cfg.margin_rad
    model.upperPositionLimit = model.upperPositionLimit - cfg.margin_rad
    data = model.createData()
    gain = min(1.0, cfg.task_rate_per_s * DT_S)
    # pink damps with lm * |gain W e|^2, ours with lm * |W e|^2: the same mu
    lm = cfg.lm_damping / (gain * gain)
    full = profile.dof >= 6
    frame_task = FrameTask(profile.ee_frame, position_cost=cfg.position_cost,
                           orientation_cost=cfg.orientation_cost if full else 0.0, lm_damping=lm, gain=gain)
    tasks: list[Any] = [frame_task]
    pitch_task = None
    if not full:
        pitch_task = _pink_pitch_task(profile.ee_frame, cfg.pitch_cost, gain, lm)
        tasks.append(pitch_task)
    posture = PostureTask(cost=cfg.posture_cost)
    posture.set_target(profile.home_rad)
    smooth = LowAccelerationTask(cost=cfg.smoothness_cost)
    tasks += [posture, smooth]
    acceleration = AccelerationLimit(model, profile.acceleration_rad_s2)
    limits = [ConfigurationLimit(model), VelocityLimit(model), acceleration]
    configuration = pink.Configuration(model, data, np.asarray(q0, dtype=float).copy())
    fid = model.getFrameId(profile.ee_frame)
    times, cpu_times, errors = [], [], []
    failures = 0
    for T in targets:
        t0, c0 = time.perf_counter(), time.thread_time()
        frame_task.set_target(pin.SE3(T[:3, :3], T[:3, 3]))
        if pitch_task is not None:
            pitch_task.target_rad = pitch_of(T[:3, :3], 0)
        try:
            v = pink.solve_ik(configuration, tasks, DT_S, solver="piqp", limits=limits, safety_break=False)
        except NoSolutionFound:
            failures += 1
            v = np.zeros(model.nv)   # hold, as ours does when PIQP fails
        q = configuration.integrate(v, DT_S)
        configuration.update(q)
        smooth.set_last_integration(v, DT_S)
        acceleration.set_last_integration(v, DT_S)
        c1, t1 = time.thread_time(), time.perf_counter()
        times.append(t1 - t0)
        cpu_times.append(c1 - c0)
        errors.append(float(np.linalg.norm(configuration.data.oMf[fid].translation - T[:3, 3])))
    return {"us": np.array(times) * 1e6, "cpu_us": np.array(cpu_times) * 1e6, "err_m": np.array(errors),
            "failures": failures}


# -- the section --------------------------------------------------------------------------
def run(args: argparse.Namespace) -> dict[str, Any]:
    quick = bool(getattr(args, "quick", False))
    video_poses = _video_wrist_poses(quick)
    keypoint_poses = _keypoint_path(quick)
    clocks = ("us", "cpu_us")
    ours_us: dict[str, list[np.ndarray]] = {k: [] for k in clocks}
    pink_us: dict[str, list[np.ndarray]] = {k: [] for k in clocks}
    col_us: dict[str, list[np.ndarray]] = {k: [] for k in clocks}
    ours_err, pink_err = [], []
    per_robot: dict[str, Any] = {}
    gc_was_enabled = gc.isenabled()
    gc.disable()   # a collection inside a timed step says nothing about either solver
    try:
        for robot in ROBOTS:
            targets, q0 = _streams(robot, quick, video_poses, keypoint_poses)
            # Two identical rounds, interleaved, each step timed as the faster of its two runs:
            # the computation is deterministic, so the slower run only measures other
            # processes preempting this one on a shared machine; both solvers get the same.
            ours = _run_ours(robot, targets, q0, collision=False)
            pink_result = _run_pink(robot, targets, q0)
            collision = _run_ours(robot, targets, q0, collision=True)
            ours2 = _run_ours(robot, targets, q0, collision=False)
            pink2 = _run_pink(robot, targets, q0)
            collision2 = _run_ours(robot, targets, q0, collision=True)
            if robot == "panda":
                held = [_run_ours(robot, targets, q0, collision=False, holding=True) for _ in range(2)]
            r: dict[str, Any] = {"steps": len(targets)}
            for clock in clocks:
                tag = "" if clock == "us" else "_cpu"
                us = np.minimum(ours[clock], ours2[clock])
                pink_step_us = np.minimum(pink_result[clock], pink2[clock])
                col_step_us = np.minimum(collision[clock], collision2[clock])
                ours_us[clock].append(us)
                pink_us[clock].append(pink_step_us)
                col_us[clock].append(col_step_us)
                r.update({
                    f"ours{tag}_us_p50": float(np.median(us)),
                    f"pink{tag}_us_p50": float(np.median(pink_step_us)),
                    f"speedup{tag}": float(np.median(pink_step_us) / np.median(us)),
                    f"collision{tag}_us_p50": float(np.median(col_step_us)),
                    f"collision{tag}_us_p99": float(np.percentile(col_step_us, 99)),
                })
                if robot == "panda":
                    held_us = np.minimum(held[0][clock], held[1][clock])
                    r.update({f"holding{tag}_us_p50": float(np.median(held_us)),
                              f"holding{tag}_us_p99": float(np.percentile(held_us, 99))})
            ours_err.append(ours["err_m"])
            pink_err.append(pink_result["err_m"])
            r.update({
                "ours_err_mm": float(np.mean(ours["err_m"]) * 1e3),
                "pink_err_mm": float(np.mean(pink_result["err_m"]) * 1e3),
                "collision_err_mm": float(np.mean(collision["err_m"]) * 1e3),
                "pink_failures": int(pink_result["failures"]),
            })
            if robot == "panda":
                r["holding_err_mm"] = float(np.mean(held[0]["err_m"]) * 1e3)
            per_robot[robot] = r
    finally:
        if gc_was_enabled:
            gc.enable()
    result: dict[str, Any] = {}
    for clock in clocks:
        tag = "" if clock == "us" else "_cpu"
        o, p, c = (np.concatenate(ours_us[clock]), np.concatenate(pink_us[clock]),
                   np.concatenate(col_us[clock]))
        result.update({
            f"ours{tag}_us_p50": float(np.median(o)),
            f"ours{tag}_us_p99": float(np.percentile(o, 99)),
            f"pink{tag}_us_p50": float(np.median(p)),
            f"pink{tag}_us_p99": float(np.percentile(p, 99)),
            f"speedup{tag}": float(np.median(p) / np.median(o)),
            f"collision{tag}_us_p50": float(np.median(c)),
            f"collision{tag}_us_p99": float(np.percentile(c, 99)),
        })
    result.update({
        "ours_err_mm": float(np.mean(np.concatenate(ours_err)) * 1e3),
        "pink_err_mm": float(np.mean(np.concatenate(pink_err)) * 1e3),
        "steps": int(sum(r["steps"] for r in per_robot.values())),
        "video_frames_with_wrist": len(video_poses),
        "per_robot": per_robot,
    })
    return result


def table(result: dict[str, Any]) -> str:
    lines = [
        f"steps {result['steps']} (video wrist poses: {result['video_frames_with_wrist']})",
        f"{'':10s} {'wall clock':>21s}   {'thread CPU time':>21s}",
        f"{'':10s} {'ours':>10s} {'pink':>10s}   {'ours':>10s} {'pink':>10s}",
    ]
    for label, key in (("p50 [us]", "p50"), ("p99 [us]", "p99")):
        lines.append(f"{label:10s} {result[f'ours_us_{key}']:10.1f} {result[f'pink_us_{key}']:10.1f}   "
                     f"{result[f'ours_cpu_us_{key}']:10.1f} {result[f'pink_cpu_us_{key}']:10.1f}")
    lines += [
        f"{'speedup':10s} {result['speedup']:21.2f}   {result['speedup_cpu']:21.2f}   (goal >= 4)",
        f"{'err [mm]':10s} {result['ours_err_mm']:10.2f} {result['pink_err_mm']:10.2f}",
        f"collision on: p50 {result['collision_us_p50']:.1f} us wall, {result['collision_cpu_us_p50']:.1f} us CPU; "
        f"p99 {result['collision_us_p99']:.1f} us wall, {result['collision_cpu_us_p99']:.1f} us CPU (goal <= 150)",
    ]
    for robot, r in result["per_robot"].items():
        lines.append(
            f"  {robot:6s} {r['steps']:5d} steps  ours {r['ours_us_p50']:6.1f} ({r['ours_cpu_us_p50']:.1f} CPU) us  "
            f"pink {r['pink_us_p50']:6.1f} ({r['pink_cpu_us_p50']:.1f} CPU) us  speedup {r['speedup']:.2f} "
            f"({r['speedup_cpu']:.2f} CPU)  err {r['ours_err_mm']:.2f} / {r['pink_err_mm']:.2f} mm")
        lines.append(
            f"  {robot:6s} collision on: p50 {r['collision_us_p50']:.1f} ({r['collision_cpu_us_p50']:.1f} CPU) us  "
            f"p99 {r['collision_us_p99']:.1f} ({r['collision_cpu_us_p99']:.1f} CPU) us  "
            f"err {r['collision_err_mm']:.2f} mm")
        if "holding_us_p50" in r:
            lines.append(f"  {robot:6s} holding an object (GWS rows): p50 {r['holding_us_p50']:.1f} "
                         f"({r['holding_cpu_us_p50']:.1f} CPU) us  p99 {r['holding_us_p99']:.1f} "
                         f"({r['holding_cpu_us_p99']:.1f} CPU) us  err {r['holding_err_mm']:.2f} mm")
    return "\n".join(lines)
