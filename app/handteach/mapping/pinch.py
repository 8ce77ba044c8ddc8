"""How a pinch closes the gripper: the thumb tip to index tip distance, with hysteresis.

Both mappings decide here: Seed B's joint mapping on the distance in pixels (or its
size-normalised ratio), the Cartesian mapping on the metric distance (``PinchGripper``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handteach.robot.profile import GripperProfile


def pinch_state(closed: bool, distance: float, close_below: float, open_above: float) -> bool:
    """The gripper's new state: it closes below one distance and opens only above a larger one,
    so fingertip jitter at a single threshold does not make it chatter."""
    if closed:
        return not distance > open_above
    return distance < close_below


@dataclass(frozen=True)
class PinchConfig:
    closed_pinch_m: float = 0.02    # fingertips this close: fully closed
    open_pinch_m: float = 0.09      # this far apart: fully open
    # binary grippers: close below, open above (the gap stops chatter at one threshold)
    close_below_m: float = 0.035
    open_above_m: float = 0.05


class PinchGripper:
    """Continuous width (grippers with a width command, the Panda) or open/closed with
    hysteresis (servo grippers used open/closed, the PX100)."""

    def __init__(self, gripper: GripperProfile, continuous: bool, config: PinchConfig | None = None) -> None:
        self.gripper = gripper
        self.continuous = continuous
        self.config = config or PinchConfig()
        self.closed = False

    def reset(self) -> None:
        self.closed = False

    def update(self, pinch_m: float) -> tuple[bool, float]:
        """(closed, width [m]); a non-finite pinch keeps the last state."""
        g, c = self.gripper, self.config
        if np.isfinite(pinch_m):
            self.closed = pinch_state(self.closed, float(pinch_m), c.close_below_m, c.open_above_m)
            self._pinch_m = float(pinch_m)
        if not self.continuous:
            return self.closed, g.closed_width_m if self.closed else g.open_width_m
        pinch = getattr(self, "_pinch_m", c.open_pinch_m)
        s = float(np.clip((pinch - c.closed_pinch_m) / (c.open_pinch_m - c.closed_pinch_m), 0.0, 1.0))
        return self.closed, g.closed_width_m + s * (g.open_width_m - g.closed_width_m)
