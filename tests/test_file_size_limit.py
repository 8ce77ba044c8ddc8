"""A disk that runs out mid-recording, made real: ``handteach record`` run under a file-size limit
(``ulimit -f``), as a full disk or a quota stops writes. The process is not killed (SIGXFSZ), the
recording stops with a message naming the folder and its free space, and what was written reads
back as a demonstration."""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
from pathlib import Path

from handteach.teach.store import read_demonstration

LIMIT_B = 300 * 1024   # a few seconds of a 30 Hz recording


def _limited() -> None:
    resource.setrlimit(resource.RLIMIT_FSIZE, (LIMIT_B, LIMIT_B))


def test_a_recording_past_the_file_size_limit_stops_and_keeps_what_was_written(tmp_path: Path) -> None:
    out = tmp_path / "demos" / "limited.mcap"
    out.parent.mkdir()
    env = {**os.environ, "HOME": str(tmp_path)}
    run = subprocess.run(
        [sys.executable, "-m", "handteach.cli", "record", "--source", "demo", "--device", "sim", "--duration", "20",
         "--out", str(out), "--json"],
        capture_output=True, text=True, timeout=180, env=env, preexec_fn=_limited)
    assert run.returncode in (0, 1), f"killed or crashed ({run.returncode}): {run.stderr[-2000:]}"
    summary = json.loads(run.stdout[run.stdout.index("{"):])
    assert "file-size limit reached" in summary["message"], summary["message"]
    assert str(out.parent) in summary["message"] and "MB free" in summary["message"]
    assert out.stat().st_size <= LIMIT_B
    demo = read_demonstration(out)
    assert len(demo.steps) > 10, "the steps written before the limit are kept"
    assert summary["steps"] == len(demo.steps) and demo.recovered
