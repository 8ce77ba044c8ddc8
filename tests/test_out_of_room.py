"""Writes that fail for want of room, on a real small file system: a recording stops and keeps
what it wrote, an export leaves no half-written data set and works once there is room, and a
data folder that is read-only is refused before any teaching."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from handteach.robot.profile import load_profile
from handteach.teach.demonstration import DemoInfo, Demonstration, DemoStep
from handteach.teach.store import read_demonstration, write_demonstration
from small_fs import grow, small_filesystem


def _handteach(*args: str, home: Path, timeout_s: float = 180, **env: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "handteach.cli", *args], capture_output=True, text=True,
                          timeout=timeout_s, env={**os.environ, "HOME": str(home), **env})


def test_a_recording_on_a_full_disk_stops_and_keeps_what_was_written(tmp_path: Path) -> None:
    with small_filesystem(tmp_path / "small", 192) as disk:
        out = disk / "full.mcap"
        run = _handteach("record", "--source", "demo", "--device", "sim", "--duration", "20", "--out", str(out),
                         "--json", home=tmp_path)
        assert run.returncode in (0, 1), run.stderr[-2000:]
        summary = json.loads(run.stdout[run.stdout.index("{"):])
        assert "disk full" in summary["message"] and str(disk) in summary["message"], summary["message"]
        assert "MB free" in summary["message"]
        demo = read_demonstration(out)
        assert len(demo.steps) > 10 and demo.recovered, "the steps written before the disk filled are kept"


def _recorded(path: Path, seconds: float = 4.0, rate_hz: float = 30.0) -> Path:
    profile = load_profile("px100")
    rng = np.random.default_rng(5)
    demo = Demonstration(DemoInfo(profile.name, profile.arm_joints, "test", "2026-12-25T00:00:00Z",
                                  scene="seed_b", nominal_rate_hz=rate_hz))
    phase = rng.uniform(0, np.pi, profile.dof)
    for k in range(int(seconds * rate_hz)):
        t = k / rate_hz
        demo.append(DemoStep(t, profile.clip(profile.home_rad + 0.3 * np.sin(t + phase)), t > seconds / 2))
    return write_demonstration(path, demo)


def test_an_export_that_runs_out_of_room_leaves_nothing_then_works(tmp_path: Path) -> None:
    source = _recorded(tmp_path / "demo.mcap")
    with small_filesystem(tmp_path / "small", 96) as disk:
        out = disk / "dataset"
        run = _handteach("export", str(source), "--out", str(out), home=tmp_path)
        assert run.returncode == 2, run.stdout + run.stderr[-2000:]
        assert f"disk full while writing the data set in {disk}" in run.stdout, run.stdout
        assert "MB free" in run.stdout and "Traceback" not in run.stderr
        assert list(disk.iterdir()) == [], "a half-written data set (or its staging folder) was left"
        grow(disk, 64 * 1024)
        again = _handteach("export", str(source), "--out", str(out), "--json", home=tmp_path)
        assert again.returncode == 0, again.stdout + again.stderr[-2000:]
        summary = json.loads(again.stdout[again.stdout.index("{"):])
        assert summary["episodes"] == 1 and summary["frames"] >= 100
        assert (out / "meta" / "info.json").exists()
        assert [p.name for p in disk.iterdir()] == ["dataset"]


def test_a_read_only_data_folder_is_refused_before_any_teaching(tmp_path: Path) -> None:
    with small_filesystem(tmp_path / "readonly", 64, read_only=True) as folder:
        gui = _handteach("gui", "--source", "demo", home=tmp_path, timeout_s=60, HANDTEACH_DATA_DIR=str(folder))
        assert gui.returncode == 2, gui.stderr[-2000:]
        assert "the demonstrations folder cannot be written" in gui.stderr
        assert "Read-only file system" in gui.stderr and str(folder) in gui.stderr
        record = _handteach("record", "--source", "demo", "--device", "sim", "--duration", "2", home=tmp_path,
                            timeout_s=60, HANDTEACH_DATA_DIR=str(folder))
        assert record.returncode == 2 and "Read-only file system" in record.stdout + record.stderr
