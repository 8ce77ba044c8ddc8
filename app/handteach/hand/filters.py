"""One Euro filter (Casiez, Roussel, Vogel, CHI 2012) over landmark arrays.

It is a low-pass filter whose cutoff rises with speed: a still hand is smoothed hard (no
jitter reaching the arm), a moving hand barely (little lag). Every element of the array is
filtered independently with the same parameters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from handteach.hand.landmarks import HandObservation

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class OneEuroConfig:
    # Cutoff of a still hand [Hz]. MediaPipe's landmarks jitter by 1-2 px at 30 fps; 1.5 Hz
    # removes that while a hand that starts moving is followed within about 0.1 s.
    min_cutoff_hz: float = 1.5
    # Cutoff increase per unit of speed [Hz per unit/s]. Given for pixels of a 640 px wide
    # image: a deliberate hand motion (~300 px/s) lifts the cutoff to ~7.5 Hz, i.e. ~20 ms lag.
    beta: float = 0.02
    # Cutoff for the speed estimate itself [Hz]; 1 Hz is the value the authors recommend.
    derivative_cutoff_hz: float = 1.0


def _alpha(cutoff_hz: FloatArray | float, dt_s: float) -> FloatArray:
    tau = 1.0 / (2.0 * math.pi * np.asarray(cutoff_hz, dtype=float))
    return np.asarray(1.0 / (1.0 + tau / dt_s))


class OneEuroFilter:
    """One Euro filter over an array of any fixed shape, timestamped samples."""

    def __init__(self, config: OneEuroConfig | None = None, speed_scale: float = 1.0) -> None:
        # speed_scale converts the signal's units to the units beta is given in
        self.config = config or OneEuroConfig()
        self.speed_scale = speed_scale
        self._x: FloatArray | None = None
        self._dx: FloatArray | None = None
        self._t_s: float | None = None

    def reset(self) -> None:
        self._x = self._dx = self._t_s = None

    def __call__(self, x: FloatArray, t_s: float) -> FloatArray:
        x = np.asarray(x, dtype=float)
        if self._x is None or self._t_s is None or self._dx is None or x.shape != self._x.shape:
            self._x, self._dx, self._t_s = x.copy(), np.zeros_like(x), t_s
            return x.copy()
        dt = t_s - self._t_s
        if dt <= 0.0:   # same or older timestamp: nothing new to integrate
            return self._x.copy()
        c = self.config
        dx = (x - self._x) / dt
        a_d = _alpha(c.derivative_cutoff_hz, dt)
        self._dx = a_d * dx + (1.0 - a_d) * self._dx
        cutoff = c.min_cutoff_hz + c.beta * np.abs(self._dx) * self.speed_scale
        a = _alpha(cutoff, dt)
        self._x = a * x + (1.0 - a) * self._x
        self._t_s = t_s
        return self._x.copy()


class LandmarkFilter:
    """Filters both landmark sets of a HandObservation, timed by its capture time."""

    REFERENCE_WIDTH_PX = 640.0
    # World landmarks are in metres: a hand at arm's length spans ~1500 px per metre on a
    # 640 px image, so their speeds are scaled by that to share one beta with the pixels.
    WORLD_PX_PER_M = 1500.0

    def __init__(self, config: OneEuroConfig | None = None) -> None:
        self.config = config or OneEuroConfig()
        self._image = OneEuroFilter(self.config)
        self._world = OneEuroFilter(self.config, speed_scale=self.WORLD_PX_PER_M)
        self._camera = OneEuroFilter(self.config, speed_scale=self.WORLD_PX_PER_M)

    def reset(self) -> None:
        self._image.reset()
        self._world.reset()
        self._camera.reset()

    def __call__(self, observation: HandObservation) -> HandObservation:
        # beta is given for a 640 px wide image: rescale speeds so any resolution behaves alike
        self._image.speed_scale = self.REFERENCE_WIDTH_PX / max(1.0, float(observation.image_size[0]))
        t = observation.capture_time_s
        camera_m = observation.camera_m
        return replace(observation, image_px=self._image(observation.image_px, t),
                       world_m=self._world(observation.world_m, t),
                       camera_m=None if camera_m is None else self._camera(camera_m, t))
