"""A recording resampled onto a fixed frame grid: frame k is at k / fps.

Recorded steps come at the tracker's pace (irregular); data sets want a constant rate.
Commands (the action) are held from the newest step at or before a frame's time, as the
arm received them; measured joint positions and gripper opening are interpolated linearly;
objects' poses and the operator's hand are held from the newest record at or before it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from handteach.hand.landmarks import NUM_LANDMARKS
from handteach.robot.profile import RobotProfile
from handteach.teach.demonstration import Demonstration

FloatArray = NDArray[np.float64]
# a hand older than this at a frame's time counts as not seen
HAND_FRESH_S = 0.1


@dataclass(frozen=True)
class EpisodeFrames:
    """One demonstration on the frame grid; every array has ``length`` rows."""

    fps: int
    state: FloatArray              # (n, dof + 1): measured joints [rad] + gripper width [m]
    action: FloatArray             # (n, dof + 1): commanded joints [rad] + commanded gripper width [m]
    step_time_s: FloatArray        # (n,): recorded time of the step each frame took its command from
    hand_world_m: FloatArray       # (n, 63): operator's hand (MediaPipe world landmarks), zeros if unseen
    hand_seen: FloatArray          # (n,): 1 where a hand was seen within HAND_FRESH_S
    objects: list[dict[str, tuple[FloatArray, FloatArray]]]   # per frame: recorded object poses
    state_measured: bool           # False: the recording had no measured state, the command stands in

    @property
    def length(self) -> int:
        return int(self.state.shape[0])

    @property
    def timestamp_s(self) -> FloatArray:
        return np.arange(self.length, dtype=float) / self.fps


def frame_count(duration_s: float, fps: int) -> int:
    return int(math.floor(duration_s * fps + 1e-9)) + 1


def resample(demo: Demonstration, profile: RobotProfile, fps: int) -> EpisodeFrames:
    if not demo.steps:
        raise ValueError("holds no steps")
    t0 = demo.steps[0].t_s
    t_steps = np.array([s.t_s - t0 for s in demo.steps])
    n = frame_count(float(t_steps[-1]), fps)
    t = np.arange(n, dtype=float) / fps
    # newest step at or before each frame's time
    held = np.clip(np.searchsorted(t_steps, t + 1e-9, side="right") - 1, 0, len(t_steps) - 1)
    gripper = profile.gripper
    q_cmd = demo.q_array()
    width_cmd = np.array([gripper.closed_width_m if s.gripper_closed else gripper.open_width_m for s in demo.steps])
    action = np.column_stack([q_cmd[held], width_cmd[held]])

    measured = all(s.measured_q_rad is not None and s.gripper_width_m is not None for s in demo.steps)
    if measured:
        q_meas = np.array([s.measured_q_rad for s in demo.steps], dtype=float)
        w_meas = np.array([s.gripper_width_m for s in demo.steps], dtype=float)
        state = np.column_stack([*(np.interp(t, t_steps, q_meas[:, j]) for j in range(demo.dof)),
                                 np.interp(t, t_steps, w_meas)])
    else:
        state = action.copy()

    hand = np.zeros((n, NUM_LANDMARKS * 3))
    seen = np.zeros(n)
    if demo.observations:
        t_obs = np.array([o.t_s - t0 for o in demo.observations])
        order = np.argsort(t_obs, kind="stable")
        t_obs = t_obs[order]
        latest = np.searchsorted(t_obs, t + 1e-9, side="right") - 1
        for k, i in enumerate(latest):
            if i >= 0 and t[k] - t_obs[i] <= HAND_FRESH_S:
                hand[k] = np.asarray(demo.observations[order[i]].observation.world_m, dtype=float).reshape(-1)
                seen[k] = 1.0

    objects: list[dict[str, tuple[FloatArray, FloatArray]]] = []
    current: dict[str, tuple[FloatArray, FloatArray]] = {}
    last_step = -1
    for k in range(n):
        while last_step < held[k]:
            last_step += 1
            for name, pose in demo.steps[last_step].objects.items():
                current[name] = (pose.position_m, pose.quaternion_xyzw)
        objects.append(dict(current))
    raw_t = np.array([s.t_s for s in demo.steps])
    return EpisodeFrames(fps, state, action, raw_t[held], hand, seen, objects, measured)
