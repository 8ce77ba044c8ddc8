"""Per-stage latency of the live loop: which stage of capture → landmarks → mapping/QP →
command sent → device state seen is slow.

Each command carries its stage durations [s]; a rolling window gives p50/p99 per stage over
the last seconds (the GUI's strip chart, the recording's steps, the bench table).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

# stage name → what its duration measures
STAGES: dict[str, str] = {
    "landmarks": "capture → landmarks (camera, queue and hand tracker)",
    "mapping": "landmarks → mapping/QP done",
    "command": "mapping → command accepted by the device",
    "state": "command → the device's state read back",
}


def stage_latencies(capture_s: float, landmarks_s: float | None, mapped_s: float, sent_s: float,
                    state_seen_s: float) -> dict[str, float]:
    """Stage durations from the time stamps of one command (one clock for all)."""
    landmarks = capture_s if landmarks_s is None else landmarks_s
    return {"landmarks": max(landmarks - capture_s, 0.0), "mapping": max(mapped_s - landmarks, 0.0),
            "command": max(sent_s - mapped_s, 0.0), "state": max(state_seen_s - sent_s, 0.0)}


@dataclass(frozen=True)
class StageFigures:
    p50_s: float
    p99_s: float
    samples: int


class LatencyWindow:
    """The last ``window_s`` seconds of stage latencies, by the time each was taken."""

    def __init__(self, window_s: float = 10.0) -> None:
        self.window_s = float(window_s)
        self._samples: deque[tuple[float, dict[str, float]]] = deque()

    def add(self, t_s: float, stages_s: dict[str, float]) -> None:
        self._samples.append((float(t_s), dict(stages_s)))
        while self._samples and self._samples[0][0] < t_s - self.window_s:
            self._samples.popleft()

    def series(self, stage: str) -> tuple[np.ndarray, np.ndarray]:
        """(times, durations) of one stage in the window."""
        pairs = [(t, s[stage]) for t, s in self._samples if stage in s]
        if not pairs:
            return np.zeros(0), np.zeros(0)
        arr = np.asarray(pairs, dtype=float)
        return arr[:, 0], arr[:, 1]

    def figures(self) -> dict[str, StageFigures]:
        out = {}
        for stage in STAGES:
            _, values = self.series(stage)
            if values.size:
                out[stage] = StageFigures(float(np.percentile(values, 50)), float(np.percentile(values, 99)),
                                          int(values.size))
        return out
