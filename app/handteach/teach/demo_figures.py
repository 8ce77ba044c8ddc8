"""Figures of one demonstration, for comparing how it was taught (camera, VR, demo hand).

Everything is computed from the recording: the end-effector path comes from forward
kinematics of the arm's joint positions (measured where recorded, else the commands),
resampled on an even time grid so speed and jerk do not depend on the tracker's pace.
Steps are recorded only while the hand controls the arm, so a gap between steps is a hold
(the hand was lost or let go of the control pose). Success and placement error come from
the recorded object poses (sim recordings): where the graspable object ended, against the
scene's target.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from handteach.robot.kinematics import RobotModel
from handteach.robot.scene import Scene
from handteach.teach.demonstration import Demonstration

FloatArray = NDArray[np.float64]
MODALITIES = ("camera", "vr", "demo")
HOLD_GAP_S = 0.25          # no step for this long: the arm was holding (tracker frames come every ~33 ms)
GRID_DT_S = 0.05           # the even grid of speed and jerk; finer grids turn tracking jitter into jerk
REST_HEIGHT_TOL_M = 0.02   # "placed": the object's centre within this of resting on the table top


def modality_of(source: str) -> str:
    """camera / vr / demo from a recording's source (webcam:0, a video path, vr..., demo)."""
    text = source.strip().lower()
    if text == "demo" or text.startswith("demo:"):
        return "demo"
    if text == "vr" or text.startswith(("vr:", "vr ", "webxr", "xr:")):
        return "vr"
    return "camera"


@dataclass(frozen=True)
class DemoFigures:
    name: str
    modality: str
    robot: str
    steps: int
    duration_s: float
    path_length_m: float
    mean_speed_m_s: float            # path length / duration
    peak_speed_m_s: float
    rms_jerk_m_s3: float
    holds: int
    hold_time_s: float
    gripper_events: int
    success: bool | None             # None: not known (no object poses recorded)
    placement_error_m: float | None
    time_s: FloatArray               # the even grid
    speed_m_s: FloatArray            # end-effector speed on the grid
    path_m: FloatArray               # (n, 3) end-effector path on the grid, base frame
    # replayed on the sim and judged like the validation (set by whoever replayed it; 0: not replayed)
    replay_cycles: int = 0
    replay_successes: int = 0
    replay_error_m: float | None = None     # mean placement error of the replayed cycles

    def to_json(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in ("name", "modality", "robot", "steps", "duration_s", "path_length_m",
                                              "mean_speed_m_s", "peak_speed_m_s", "rms_jerk_m_s3", "holds",
                                              "hold_time_s", "gripper_events", "success", "placement_error_m",
                                              "replay_cycles", "replay_successes", "replay_error_m")}


def _placement(demo: Demonstration, scene: Scene | None) -> tuple[bool | None, float | None]:
    if scene is None or scene.target is None or not scene.graspables or not demo.steps[-1].objects:
        return None, None
    target = scene.target
    errors = []
    for obj in scene.graspables:
        pose = demo.steps[-1].objects.get(obj.name)
        if pose is None:
            return None, None
        errors.append((float(np.linalg.norm(pose.position_m[:2] - np.asarray(target.position_m[:2]))), obj, pose))
    error, obj, pose = min(errors, key=lambda e: e[0])
    resting = abs(float(pose.position_m[2]) - (target.position_m[2] + 0.5 * obj.size_m[2])) <= REST_HEIGHT_TOL_M
    released = not demo.steps[-1].gripper_closed
    return bool(error <= scene.target_tolerance_m and resting and released), error


def compute_figures(name: str, demo: Demonstration, model: RobotModel, scene: Scene | None = None) -> DemoFigures:
    if not demo.steps:
        raise ValueError(f"{name}: holds no steps")
    t_steps = np.array([s.t_s for s in demo.steps]) - demo.steps[0].t_s
    measured = all(s.measured_q_rad is not None for s in demo.steps)
    q = np.array([s.measured_q_rad if measured else s.q_rad for s in demo.steps], dtype=float)
    ee = np.array([model.frame_position(qi) for qi in q])
    duration = float(t_steps[-1])
    n = max(int(np.floor(duration / GRID_DT_S)) + 1, 1)
    grid: FloatArray = np.arange(n, dtype=np.float64) * GRID_DT_S
    path = np.column_stack([np.interp(grid, t_steps, ee[:, i]) for i in range(3)])
    if n >= 2:
        velocity = np.diff(path, axis=0) / GRID_DT_S
        speed = np.concatenate([[0.0], np.linalg.norm(velocity, axis=1)])
    else:
        speed = np.zeros(1)
    jerk = np.diff(path, n=3, axis=0) / GRID_DT_S**3 if n >= 4 else np.zeros((0, 3))
    rms_jerk = float(np.sqrt(np.mean(np.sum(jerk**2, axis=1)))) if len(jerk) else 0.0
    # the path between the recorded positions themselves (the grid would cut corners)
    length = float(np.sum(np.linalg.norm(np.diff(ee, axis=0), axis=1))) if len(ee) > 1 else 0.0
    gaps = np.diff(t_steps)
    holds = gaps[gaps > HOLD_GAP_S]
    success, error = _placement(demo, scene)
    return DemoFigures(
        name=name, modality=modality_of(demo.info.source), robot=demo.info.robot, steps=len(demo.steps),
        duration_s=duration, path_length_m=length, mean_speed_m_s=length / duration if duration > 0 else 0.0,
        peak_speed_m_s=float(speed.max()), rms_jerk_m_s3=rms_jerk, holds=int(holds.size),
        hold_time_s=float(holds.sum()), gripper_events=demo.gripper_events, success=success,
        placement_error_m=error, time_s=grid, speed_m_s=speed, path_m=path)
