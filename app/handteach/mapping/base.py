"""What every hand → arm mapping produces, and the interface the live loop calls.

Two mappings implement it: the Seed-B joint mapping (hand centre and depth onto waist,
shoulder, elbow) and the Cartesian retargeting QP. The live loop does not care which.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from handteach.hand.features import HandFeatures
from handteach.hand.landmarks import HandObservation

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ArmCommand:
    """One command for the arm group and the gripper, derived from one hand observation."""

    q_rad: FloatArray                    # arm group, profile joint order, within limits
    gripper_closed: bool
    gripper_width_m: float | None        # continuous opening where the mapping has one
    capture_time_s: float                # of the frame it came from (latency bookkeeping)


class Mapping(Protocol):
    name: str                            # "joint" or "cartesian"

    def reset(self, q_current_rad: FloatArray) -> None:
        """Forget filter/clutch state; the next command starts from the arm's current pose."""

    def map(self, observation: HandObservation, q_current_rad: FloatArray,
            features: HandFeatures | None = None) -> ArmCommand | None:
        """A command, or None where this observation must not move the arm.

        ``features`` are the observation's, where the caller has computed them already
        (the live loop does, once per frame)."""
