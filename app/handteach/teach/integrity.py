"""Integrity of a recording: the rate it was made at, its gaps and clock jumps.

A recording is only as good as its timing: a camera that delivered half its frames, a
tracker that stalled, or a wall clock that was set while recording all leave data that looks
fine and replays wrong. The figures are computed from the step and observation times when the
file is saved (and again on reading a file that was never closed).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from handteach.hand.features import activation_pose
from handteach.hand.landmarks import HandObservation
from handteach.teach.camera_record import CameraIntegrity

RATE_TOLERANCE = 0.10         # the list flags a measured rate more than 10 % off the nominal one
CLOCK_JUMP_S = 0.25           # capture clock and step clock disagree by more than this: a jump
# a data set frame is interpolated between the steps around it; across a longer gap with the
# hand in view that would invent motion nobody made, so the export refuses
MAX_EXPORT_GAP_S = 0.5


@dataclass(frozen=True)
class RecordingIntegrity:
    nominal_rate_hz: float | None      # what the source promised (camera fps); None: unknown
    measured_rate_hz: float | None     # steps per second over the recording; None: fewer than 2 steps
    steps: int
    longest_gap_s: float               # longest interval without a step while the hand was active
                                       # (not seen out of the activation pose: teaching, not pausing)
    gap_at_s: float                    # where it starts (since the first step)
    clock_jumps: int                   # capture times that went back or leapt against the step clock
    largest_clock_jump_s: float
    cameras: tuple[CameraIntegrity, ...] = ()   # the workspace cameras recorded beside the steps

    @property
    def rate_error(self) -> float | None:
        """measured / nominal − 1 (e.g. −0.5 for a source running at half its rate)."""
        if not self.nominal_rate_hz or self.measured_rate_hz is None:
            return None
        return self.measured_rate_hz / self.nominal_rate_hz - 1.0

    @property
    def rate_off(self) -> bool:
        error = self.rate_error
        return error is not None and abs(error) > RATE_TOLERANCE

    def rate_text(self) -> str:
        """Its rates in words: 'measured 15.1 Hz, nominal 30.0 Hz'."""
        measured = "-" if self.measured_rate_hz is None else f"{self.measured_rate_hz:.1f} Hz"
        nominal = "unknown" if self.nominal_rate_hz is None else f"{self.nominal_rate_hz:.1f} Hz"
        return f"measured {measured}, nominal {nominal}"

    def warnings(self) -> list[str]:
        out = []
        if self.rate_off and self.rate_error is not None:
            out.append(f"measured {self.measured_rate_hz:.1f} Hz against a nominal {self.nominal_rate_hz:.1f} Hz "
                       f"({self.rate_error * 100:+.0f} %)")
        if self.clock_jumps:
            out.append(f"{self.clock_jumps} clock jump(s), largest {self.largest_clock_jump_s:.2f} s")
        for camera in self.cameras:
            out.extend(camera.warnings())
        return out

    def to_json(self) -> dict[str, Any]:
        return {"nominal_rate_hz": self.nominal_rate_hz, "measured_rate_hz": self.measured_rate_hz,
                "steps": self.steps, "longest_gap_s": self.longest_gap_s, "gap_at_s": self.gap_at_s,
                "clock_jumps": self.clock_jumps, "largest_clock_jump_s": self.largest_clock_jump_s,
                "rate_error": self.rate_error, "rate_off": self.rate_off,
                "cameras": [camera.to_json() for camera in self.cameras]}

    @classmethod
    def from_json(cls, raw: dict[str, Any]) -> RecordingIntegrity:
        def opt(key: str) -> float | None:
            value = raw.get(key)
            return None if value is None else float(value)

        return cls(opt("nominal_rate_hz"), opt("measured_rate_hz"), int(raw["steps"]), float(raw["longest_gap_s"]),
                   float(raw.get("gap_at_s", 0.0)), int(raw["clock_jumps"]), float(raw["largest_clock_jump_s"]),
                   tuple(CameraIntegrity.from_json(camera) for camera in raw.get("cameras") or ()))


def measure_integrity(step_times_s: Sequence[float], observation_times: Sequence[tuple[float, float, bool]],
                      nominal_rate_hz: float | None) -> RecordingIntegrity:
    """step_times_s: the steps' times; observation_times: (t_s, capture_time_s, active) per hand
    observation, active: the hand was in the activation pose.

    An interval between two steps in which the hand was seen out of the activation pose is a
    pause (the operator let go): it counts neither for the rate nor as a gap. Every other
    interval is teaching time; the longest is the gap, and the rate is steps per teaching second.
    """
    t = np.asarray(step_times_s, dtype=float)
    measured: float | None = None
    longest, gap_at = 0.0, 0.0
    if len(t) >= 2:
        intervals = np.diff(t)
        idle_t = np.sort(np.asarray([o[0] for o in observation_times if not o[2]], dtype=float))
        paused = (np.searchsorted(idle_t, t[1:], side="left") - np.searchsorted(idle_t, t[:-1], side="right")) > 0
        teaching = np.where(paused, 0.0, intervals)
        if float(teaching.sum()) > 0:
            measured = int((~paused).sum()) / float(teaching.sum())
        k = int(np.argmax(teaching))
        longest, gap_at = float(teaching[k]), float(t[k] - t[0])
    jumps, largest = 0, 0.0
    for (t_a, c_a, _), (t_b, c_b, _) in zip(observation_times, observation_times[1:], strict=False):
        mismatch = abs((c_b - c_a) - (t_b - t_a))
        if c_b < c_a or mismatch > CLOCK_JUMP_S:
            jumps += 1
            largest = max(largest, mismatch)
    nominal = float(nominal_rate_hz) if nominal_rate_hz and np.isfinite(nominal_rate_hz) else None
    return RecordingIntegrity(nominal, measured, len(t), longest, gap_at, jumps, largest)


def export_refusal(integrity: RecordingIntegrity, fps: float) -> str | None:
    """Why a recording cannot be resampled onto an fps grid honestly, or None when it can."""
    if integrity.clock_jumps:
        return (f"its clock jumped {integrity.clock_jumps} time(s) (largest {integrity.largest_clock_jump_s:.2f} s): "
                "its step times cannot be trusted for a data set; trim the jump out")
    frame_gap_s = 2.0 / fps if fps > 0 else 0.0     # a bad --fps is the exporter's to refuse
    if integrity.longest_gap_s > max(MAX_EXPORT_GAP_S, frame_gap_s):
        return (f"it has a {integrity.longest_gap_s:.2f} s gap without a step while the hand was in view "
                f"(at {integrity.gap_at_s:.2f} s); resampling at {fps:g} fps would invent that motion; trim it out")
    return None


def observation_stamp(t_s: float, observation: HandObservation) -> tuple[float, float, bool]:
    """What integrity keeps of an observation: its times and whether the hand was teaching."""
    try:
        active = bool(activation_pose(observation.image_px))
    except (IndexError, ValueError):
        active = False
    return float(t_s), float(observation.capture_time_s), active
