"""Why a replay drifted off its plan: the arm is blocked, or its controller does not follow.

The drift watchdog (``teach.playback``) stops the arm once measured and planned motion are too
far apart; this judges from the last fraction of a second which of two things it looks like:

- **off_plan** when the joint furthest off moved by itself: several times (``SELF_MOTION_FACTOR``)
  what its plan asked, and more than ``SELF_MOTION_RAD`` — sagging under a load its servos
  cannot hold, running away;
- else **blocked** when the plan moved on and the arm did not: that joint made less than
  ``BLOCKED_PROGRESS`` of its planned motion (it stands, or is pushed back: a collision, an
  obstacle holding it) — or, when it was not meant to move, the arm as a whole (its joint
  motion projected on the plan's) made less than that;
- else **off_plan**: it goes along the plan, but too fast or sideways — a slipping, weak or
  saturated controller.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
DriftCause = Literal["blocked", "off_plan", "commanded"]

BLOCKED_PROGRESS = 0.3      # less than this share of the planned motion made: the arm is held
PLAN_STILL_RAD = 0.01       # a plan that moved less than this (any joint) over the window stood still
SELF_MOTION_FACTOR = 3.0    # a joint that moved this many times what its plan asked moves by itself ...
SELF_MOTION_RAD = 0.03      # ... when it moved at least this much


@dataclass(frozen=True)
class DriftJudgement:
    cause: DriftCause
    progress: float | None    # share of the plan's motion the arm made over the window (None: the plan stood)
    detail: str               # what the arm did against the plan, in words


def judge_drift(joints: Sequence[str], j: int, window_s: float, moved_rad: FloatArray,
                planned_move_rad: FloatArray) -> DriftJudgement:
    """joints: the arm's joint names, j the one furthest off; over the last window_s the joints
    moved moved_rad (signed, per joint) where the plan moved planned_move_rad."""
    moved = np.asarray(moved_rad, dtype=float)
    planned = np.asarray(planned_move_rad, dtype=float)
    name = joints[j]
    joint_text = f"{name} moved {moved[j]:+.3f} rad where the plan moved {planned[j]:+.3f} rad"
    if abs(moved[j]) >= max(SELF_MOTION_FACTOR * abs(planned[j]), SELF_MOTION_RAD):
        return DriftJudgement("off_plan", None, f"{name} moved by itself in the last {window_s:.2f} s, "
                                                f"{abs(moved[j]) / max(abs(planned[j]), 1e-9):.0f}x what its plan "
                                                f"asked ({joint_text})")
    if float(np.max(np.abs(planned))) < PLAN_STILL_RAD:
        return DriftJudgement("off_plan", None, f"the plan stood still for the last {window_s:.2f} s while the arm "
                                                f"moved by itself ({joint_text})")
    if abs(planned[j]) >= PLAN_STILL_RAD:
        progress = float(moved[j] / planned[j])
        text = f"{name} made {progress * 100:.0f} % of its planned motion in the last {window_s:.2f} s ({joint_text})"
    else:
        progress = float(np.dot(moved, planned) / np.dot(planned, planned))
        text = (f"{name} was not meant to move and the arm made {progress * 100:.0f} % of its planned motion in "
                f"the last {window_s:.2f} s ({joint_text})")
    return DriftJudgement("blocked" if progress < BLOCKED_PROGRESS else "off_plan", progress, text)
