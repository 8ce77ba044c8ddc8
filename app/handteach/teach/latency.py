"""Per-stage latency of the live loop: which stage of capture → landmarks → mapping/QP →
command sent → device state seen is slow.

Each command carries its first three stage durations [s] when it is sent; the last stage ends
only when the arm's measured joints first show that command (:class:`CommandEffectWatch`), on a
later read of the device state, so it arrives later. A rolling window gives p50/p99 per stage
over the last seconds (the GUI's strip chart, the recording's steps, the bench table).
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
    "state": "command sent → the measured joints show it (half-way there, or within 2 mrad)",
}
# why a command's effect was never seen (it gets no "state" figure; counted apart)
UNSEEN_REASONS: dict[str, str] = {
    "superseded": "a later command showed first: the arm went on before this one did",
    "held": "the arm was held (hand lost, STOP) before it showed",
    "no_motion": "it asked for no motion the joints could show (within the tolerance)",
    "timeout": "not shown within the watch's time",
}


def stage_latencies(capture_s: float, landmarks_s: float | None, mapped_s: float,
                    sent_s: float) -> dict[str, float]:
    """The stages known when a command is sent, from its time stamps (one clock for all)."""
    landmarks = capture_s if landmarks_s is None else landmarks_s
    return {"landmarks": max(landmarks - capture_s, 0.0), "mapping": max(mapped_s - landmarks, 0.0),
            "command": max(sent_s - mapped_s, 0.0)}


@dataclass(frozen=True)
class StateSeen:
    """The end of one command's last stage: when the joints showed it, or why they never did."""

    seq: int                   # the command's number in its live loop
    sent_s: float
    state_s: float | None      # sent → the first state read that showed it; None: not seen
    unseen: str | None = None  # one of UNSEEN_REASONS when state_s is None


@dataclass
class _Pending:
    seq: int
    sent_s: float
    q_from_rad: np.ndarray
    q_cmd_rad: np.ndarray


class CommandEffectWatch:
    """Which sent commands the measured joints show yet.

    A command shows once the measured joints have moved at least ``fraction`` of the way from
    where they were when it was sent toward it (projected on its direction), or are within
    ``tolerance_rad`` of it. Only reads after the send count, so the figure is never below
    one read's delay. A command still unseen when a later one shows is superseded; one that
    asked for less than the tolerance is counted apart as no motion, never as a zero latency.
    """

    def __init__(self, tolerance_rad: float = 0.002, fraction: float = 0.5, timeout_s: float = 1.0,
                 max_pending: int = 256) -> None:
        if not (tolerance_rad > 0 and 0 < fraction <= 1 and timeout_s > 0):
            raise ValueError("tolerance and timeout must be positive, the fraction in (0, 1]")
        self.tolerance_rad = float(tolerance_rad)
        self.fraction = float(fraction)
        self.timeout_s = float(timeout_s)
        self._pending: deque[_Pending] = deque()
        self._max_pending = max_pending

    @property
    def pending(self) -> int:
        return len(self._pending)

    def sent(self, seq: int, sent_s: float, q_from_rad: np.ndarray, q_cmd_rad: np.ndarray) -> list[StateSeen]:
        """A command left at sent_s with the joints at q_from_rad; what it resolves at once."""
        q_from = np.asarray(q_from_rad, dtype=float).copy()
        q_cmd = np.asarray(q_cmd_rad, dtype=float).copy()
        if float(np.max(np.abs(q_cmd - q_from))) <= self.tolerance_rad:
            return [StateSeen(seq, sent_s, None, "no_motion")]
        out = []
        if len(self._pending) >= self._max_pending:   # nobody reads the state any more
            old = self._pending.popleft()
            out.append(StateSeen(old.seq, old.sent_s, None, "timeout"))
        self._pending.append(_Pending(seq, float(sent_s), q_from, q_cmd))
        return out

    def observe(self, t_s: float, q_measured_rad: np.ndarray) -> list[StateSeen]:
        """A read of the measured joints at t_s: the commands it shows first, and those it supersedes."""
        if not self._pending:
            return []
        q = np.asarray(q_measured_rad, dtype=float)
        pending = self._pending
        # every pending command at once (a live loop at full speed keeps a dozen or more)
        q_cmd = np.array([p.q_cmd_rad for p in pending])
        q_from = np.array([p.q_from_rad for p in pending])
        d = q_cmd - q_from
        near = np.abs(q - q_cmd).max(axis=1) <= self.tolerance_rad
        along = np.einsum("ij,ij->i", q - q_from, d) >= self.fraction * np.einsum("ij,ij->i", d, d)
        sent_before = np.array([p.sent_s for p in pending]) < t_s
        shown = [pending[i] for i in np.flatnonzero(sent_before & (near | along)).tolist()]
        out: list[StateSeen] = []
        if shown:
            newest = shown[-1].seq
            shown_seqs = {p.seq for p in shown}
            while self._pending and self._pending[0].seq <= newest:
                p = self._pending.popleft()
                out.append(StateSeen(p.seq, p.sent_s, t_s - p.sent_s) if p.seq in shown_seqs
                           else StateSeen(p.seq, p.sent_s, None, "superseded"))
        while self._pending and t_s - self._pending[0].sent_s > self.timeout_s:
            p = self._pending.popleft()
            out.append(StateSeen(p.seq, p.sent_s, None, "timeout"))
        return out

    def drop_all(self, reason: str) -> list[StateSeen]:
        """Every command still waiting ends unseen (the arm was held)."""
        out = [StateSeen(p.seq, p.sent_s, None, reason) for p in self._pending]
        self._pending.clear()
        return out


@dataclass(frozen=True)
class StageFigures:
    p50_s: float
    p99_s: float
    samples: int


class LatencyWindow:
    """The last ``window_s`` seconds of stage latencies, by the time each was taken.

    Each stage keeps its own times and values (a stage may be missing from a sample), so a
    series is two array conversions, not a pass over every sample: the GUI's strip chart asks
    for all of them five times a second on its thread.
    """

    def __init__(self, window_s: float = 10.0) -> None:
        self.window_s = float(window_s)
        self._times: dict[str, deque[float]] = {}
        self._values: dict[str, deque[float]] = {}

    def add(self, t_s: float, stages_s: dict[str, float]) -> None:
        t = float(t_s)
        for stage, value in stages_s.items():
            times = self._times.get(stage)
            if times is None:
                times = self._times[stage] = deque()
                self._values[stage] = deque()
            times.append(t)
            self._values[stage].append(float(value))
        oldest = t - self.window_s
        for stage, times in self._times.items():
            values = self._values[stage]
            while times and times[0] < oldest:
                times.popleft()
                values.popleft()

    def series(self, stage: str) -> tuple[np.ndarray, np.ndarray]:
        """(times, durations) of one stage in the window."""
        times = self._times.get(stage)
        if not times:
            return np.zeros(0), np.zeros(0)
        n = len(times)
        return np.fromiter(times, float, n), np.fromiter(self._values[stage], float, n)

    def figures(self) -> dict[str, StageFigures]:
        out = {}
        for stage in STAGES:
            _, values = self.series(stage)
            if values.size:
                p50, p99 = np.percentile(values, [50, 99]).tolist()
                out[stage] = StageFigures(float(p50), float(p99), int(values.size))
        return out
