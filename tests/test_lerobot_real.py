"""The real consumer: lerobot's ``LeRobotDataset`` loads an export, frames and video.

lerobot pulls torch (gigabytes), so it is never a dependency of handteach: this test runs
a small loader under another Python that has lerobot, named by HANDTEACH_LEROBOT_PYTHON,
and is skipped without it. ``HF_HUB_OFFLINE=1``: otherwise lerobot falls back to the Hub and
a format error looks like a network error.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from handteach.cli import main
from handteach.runs.sim_recording import record_on_sim

LEROBOT_PYTHON = os.environ.get("HANDTEACH_LEROBOT_PYTHON", "")
LOADER = Path(__file__).with_name("lerobot_loader.py")

pytestmark = pytest.mark.skipif(not (LEROBOT_PYTHON and os.access(LEROBOT_PYTHON, os.X_OK)),
                                reason="set HANDTEACH_LEROBOT_PYTHON to a Python with lerobot to run this")


def test_lerobot_loads_the_export(tmp_path: Path) -> None:
    rng = np.random.default_rng()
    files = [record_on_sim(tmp_path / f"d{i}.mcap", int(rng.integers(1 << 30)), targets=2) for i in range(2)]
    out = tmp_path / "dataset"
    assert main(["export", *map(str, files), "--out", str(out), "--fps", "15", "--camera-size", "96x72"]) == 0
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_HOME": str(tmp_path / "hf"),
           "HF_LEROBOT_HOME": str(tmp_path / "lerobot")}
    done = subprocess.run([LEROBOT_PYTHON, str(LOADER), str(out)], capture_output=True, text=True, env=env,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    print(f"lerobot {result['lerobot']} loaded {result['frames']} frames")
    data = pq.read_table(out / "data" / "chunk-000" / "file-000.parquet").to_pydict()
    assert result["frames"] == len(data["index"]) and result["episodes"] == 2 and result["fps"] == 15
    assert result["video_keys"] == ["observation.images.scene"]
    for item in result["items"]:
        i = item["index"]
        assert item["episode_index"] == data["episode_index"][i] and item["frame_index"] == data["frame_index"][i]
        assert np.allclose(item["state"], data["observation.state"][i], atol=1e-6)
        video = item["observation.images.scene"]
        assert video["shape"] == [3, 72, 96] and 0.0 <= video["min"] < video["max"] <= 1.0


def test_lerobot_loads_a_recorded_workspace_camera(tmp_path: Path, shared_data: Path) -> None:
    """A recording with a workspace camera: lerobot reads its frames as observation.images.workspace."""
    files = []
    for i in range(2):
        out = tmp_path / f"cam{i}.mcap"
        assert main(["record", "--source", "demo", "--device", "sim", "--duration", "5", "--out", str(out),
                     "--workspace-camera", str(shared_data / "mediapipe_samples_hand.mp4")]) == 0
        files.append(out)
    dataset = tmp_path / "dataset"
    assert main(["export", *map(str, files), "--out", str(dataset), "--fps", "15"]) == 0
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_HOME": str(tmp_path / "hf"),
           "HF_LEROBOT_HOME": str(tmp_path / "lerobot")}
    done = subprocess.run([LEROBOT_PYTHON, str(LOADER), str(dataset)], capture_output=True, text=True, env=env,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["video_keys"] == ["observation.images.workspace"] and result["episodes"] == 2
    for item in result["items"]:
        video = item["observation.images.workspace"]
        # the sample video is 640x360; the camera frames keep their size
        assert video["shape"] == [3, 360, 640] and 0.0 <= video["min"] < video["max"] <= 1.0
