"""A recording across a wall-clock jump (the system time set back or forward mid-recording, as
an NTP step or an operator does): its step times stay monotonic and true to the time that passed,
and its integrity check finds no jump. The wall clock is jumped in the recording process itself:
time.time and time.time_ns, the clock a recorder would take by mistake."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

from handteach import cli
from handteach.teach.store import read_demonstration

DURATION_S = 5.0


@pytest.mark.parametrize("jump_s", [-3600.0, 7200.0])
def test_a_recording_across_a_wall_clock_jump_keeps_monotonic_step_times(jump_s: float, tmp_path: Path,
                                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    real_time, real_time_ns = time.time, time.time_ns
    offset_s = [0.0]
    monkeypatch.setattr(time, "time", lambda: real_time() + offset_s[0])
    monkeypatch.setattr(time, "time_ns", lambda: real_time_ns() + int(offset_s[0] * 1e9))
    monkeypatch.setenv("HOME", str(tmp_path))
    out = tmp_path / "across.mcap"
    done = threading.Event()

    def jump_mid_recording() -> None:
        while not out.exists() and not done.wait(0.01):
            pass                                   # the file is made as the recording starts
        if not done.wait(0.5 * DURATION_S):
            offset_s[0] = jump_s

    jumper = threading.Thread(target=jump_mid_recording, daemon=True)
    jumper.start()
    try:
        started = time.monotonic()
        code = cli.main(["record", "--source", "demo", "--device", "sim", "--duration", str(DURATION_S),
                         "--out", str(out)])
        took_s = time.monotonic() - started
    finally:
        done.set()
        jumper.join(5.0)
    assert code == 0
    assert offset_s[0] == jump_s, "the clock did not jump during the recording"
    demo = read_demonstration(out)
    t = np.array([step.t_s for step in demo.steps])
    assert len(t) > 0.5 * DURATION_S * 30
    assert np.all(np.diff(t) >= 0.0), "a step time went back"
    assert np.max(np.diff(t)) < 0.5, f"a step time leapt by {np.max(np.diff(t)):.1f} s"
    assert DURATION_S - 1.0 < t[-1] <= took_s, "the steps' times are the time that passed since the start"
    integrity = demo.integrity()
    assert integrity.clock_jumps == 0, integrity
    # the file's own time line (what Foxglove plays by) runs on as the steps do
    from mcap.reader import make_reader

    with out.open("rb") as handle:
        log_s: dict[str, list[float]] = {}
        for _, channel, message in make_reader(handle).iter_messages(log_time_order=False):
            log_s.setdefault(channel.topic, []).append(message.log_time / 1e9)
    for topic, times in log_s.items():
        assert np.all(np.diff(times) >= 0.0), f"{topic}: a log time went back"
        assert times[-1] - times[0] <= took_s, f"{topic}: log times span {times[-1] - times[0]:.0f} s"
