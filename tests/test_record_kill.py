"""SIGKILL during ``handteach record`` (a real child process) loses at most 0.5 s."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from handteach.teach.store import read_demonstration

PROGRESS = re.compile(r"recording t=([0-9.]+) s steps=(\d+)")


@pytest.mark.skipif(sys.platform == "win32", reason="SIGKILL is POSIX")
def test_sigkill_while_recording_loses_at_most_half_a_second(tmp_path: Path) -> None:
    out = tmp_path / "killed.mcap"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    child = subprocess.Popen(
        [sys.executable, "-m", "handteach.cli", "record", "--source", "demo", "--robot", "px100",
         "--device", "sim", "--duration", "60", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
    try:
        assert child.stdout is not None
        last_t = None
        line_received = 0.0
        deadline = time.monotonic() + 60.0
        # the demo hand is active from about 1 s on; kill well inside the motion
        while time.monotonic() < deadline:
            line = child.stdout.readline()
            if not line:
                break
            match = PROGRESS.search(line)
            if match and float(match.group(1)) >= 3.0:
                last_t = float(match.group(1))
                line_received = time.monotonic()
                break
        assert last_t is not None, "the recording never got going"
        time.sleep(0.3)                                  # between two flushes, most likely
        killed_at = time.monotonic()
        os.kill(child.pid, signal.SIGKILL)
        child.wait(10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(10)
    assert child.returncode == -signal.SIGKILL
    # recording time of the kill, as seen from here (a progress line is late, never early)
    t_kill = last_t + (killed_at - line_received)
    demo = read_demonstration(out)
    assert demo.recovered, "a killed writer leaves no summary; the reader recovers the file"
    assert demo.info.robot == "px100" and len(demo.steps) > 30
    lost_s = t_kill - demo.steps[-1].t_s
    print(f"lost {lost_s:.3f} s (kill at t={t_kill:.3f} s, last step {demo.steps[-1].t_s:.3f} s)")
    assert lost_s <= 0.5, f"lost {lost_s:.3f} s of the recording"
    steps = [s.t_s for s in demo.steps]
    assert steps == sorted(steps)


def test_record_to_the_end_writes_a_complete_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from handteach.cli import main

    out = tmp_path / "demo.mcap"
    assert main(["record", "--source", "demo", "--device", "null", "--duration", "3", "--out", str(out),
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["file"] == str(out) and summary["steps"] > 20
    demo = read_demonstration(out)
    assert not demo.recovered and len(demo.steps) == summary["steps"]
    assert demo.info.source == "demo" and demo.info.mapping["name"] == "joint"
    assert len(demo.observations) >= len(demo.steps)
    # a second recording to the same file is refused, the first one is kept
    assert main(["record", "--source", "demo", "--device", "null", "--duration", "1", "--out", str(out)]) == 2
    assert "never overwrites" in capsys.readouterr().err   # a refusal goes to stderr
    assert len(read_demonstration(out).steps) == summary["steps"]
