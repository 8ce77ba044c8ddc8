"""Every rule of a LeRobot v3.0 data set, checked by reading the files back with pyarrow,
pandas and PyAV (the reader's rules: layout, columns, index, timestamps, tasks, episodes,
statistics, video timing)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import av
import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from handteach.teach.demonstration import Demonstration

ALWAYS = {"timestamp": "float32", "frame_index": "int64", "episode_index": "int64", "index": "int64",
          "task_index": "int64"}
STATS = ("min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99")
INFO_FIELDS = ("codebase_version", "robot_type", "total_episodes", "total_frames", "total_tasks", "chunks_size",
               "data_files_size_in_mb", "video_files_size_in_mb", "fps", "splits", "data_path", "video_path",
               "features")


def expected_action(demo: Demonstration, fps: int, gripper_open_m: float, gripper_closed_m: float) -> np.ndarray:
    """The command in force at each frame time, found by walking the steps (independent of the exporter)."""
    t0 = demo.steps[0].t_s
    rows = []
    k = 0
    while k / fps <= demo.steps[-1].t_s - t0 + 1e-9:
        current = demo.steps[0]
        for step in demo.steps:
            if step.t_s - t0 <= k / fps + 1e-9:
                current = step
        rows.append([*current.q_rad, gripper_closed_m if current.gripper_closed else gripper_open_m])
        k += 1
    return np.array(rows)


def check_dataset(root: Path, demos: list[Demonstration], fps: int, camera: bool,
                  gripper_widths_m: tuple[float, float]) -> dict[str, Any]:
    """Assert every rule; return what was read (for further checks)."""
    info = json.loads((root / "meta" / "info.json").read_text())
    for key in INFO_FIELDS:
        assert key in info, f"info.json lacks {key}"
    assert info["codebase_version"] == "v3.0"
    assert isinstance(info["fps"], int) and info["fps"] == fps
    assert info["robot_type"] == demos[0].info.robot
    assert info["total_episodes"] == len(demos)
    assert info["splits"] == {"train": f"0:{len(demos)}"}
    features = info["features"]
    for key, dtype in ALWAYS.items():
        assert features[key]["dtype"] == dtype and features[key]["shape"] == [1]
    for key, ft in features.items():
        assert {"dtype", "shape", "names"} <= set(ft), key
    dof = len(demos[0].info.joint_names)
    for key in ("observation.state", "action"):
        assert features[key]["dtype"] == "float32" and features[key]["shape"] == [dof + 1]
        assert features[key]["names"] == [*demos[0].info.joint_names, "gripper_width_m"]
    video_keys = [k for k, ft in features.items() if ft["dtype"] == "video"]
    # the operator's hand is no policy input
    assert not [k for k in features if k.startswith("observation.") and "hand" in k]
    assert any(k.startswith("teleop.") and "hand" in k for k in features)
    if camera:
        assert video_keys == ["observation.images.scene"]
        ft = features["observation.images.scene"]
        assert ft["names"] == ["height", "width", "channels"] and ft["shape"][2] == 3
        assert info["video_path"] is not None
    else:
        assert video_keys == [] and info["video_path"] is None

    data_file = root / info["data_path"].format(chunk_index=0, file_index=0)
    table = pq.read_table(data_file)
    non_video = [k for k, ft in features.items() if ft["dtype"] != "video"]
    assert sorted(table.column_names) == sorted(non_video), "data columns must be exactly the non-video features"
    data = {k: np.array(table.column(k).to_pylist()) for k in table.column_names}
    n = len(data["index"])
    assert info["total_frames"] == n
    assert np.array_equal(data["index"], np.arange(n)), "index must be contiguous from 0 in file order"
    assert str(table.schema.field("timestamp").type) == "float"
    assert np.allclose(data["timestamp"], (data["frame_index"] / fps).astype(np.float32), atol=1e-6)
    for key in ("observation.state", "action"):
        assert data[key].shape == (n, dof + 1) and str(table.schema.field(key).type.value_type) == "float"

    tasks = pd.read_parquet(root / "meta" / "tasks.parquet")
    assert tasks.index.name == "task" and list(tasks.columns) == ["task_index"]
    assert info["total_tasks"] == len(tasks)
    task_by_index = {int(row.task_index): tasks.iloc[i].name for i, row in enumerate(tasks.itertuples())}

    episodes = pq.read_table(root / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    assert [e["episode_index"] for e in episodes] == list(range(len(demos)))
    start = 0
    for e, demo in zip(episodes, demos, strict=True):
        for key in ("tasks", "length", "data/chunk_index", "data/file_index", "dataset_from_index",
                    "dataset_to_index", "meta/episodes/chunk_index", "meta/episodes/file_index"):
            assert key in e, key
        assert e["dataset_from_index"] == start and e["dataset_to_index"] == start + e["length"]
        rows = slice(start, start + e["length"])
        assert np.all(data["episode_index"][rows] == e["episode_index"])
        assert np.array_equal(data["frame_index"][rows], np.arange(e["length"]))
        assert {task_by_index[int(t)] for t in data["task_index"][rows]} == set(e["tasks"])
        # the action is the command in force at k / fps
        expected = expected_action(demo, fps, *gripper_widths_m)
        assert expected.shape[0] == e["length"]
        assert np.allclose(data["action"][rows], expected, atol=1e-5)
        # the operator's hand at a frame is the newest observation at or before it (when fresh)
        t0 = demo.steps[0].t_s
        for k in range(0, e["length"], 7):
            seen = [o for o in demo.observations if o.t_s - t0 <= k / fps + 1e-9]
            hand = data["teleop.hand_world_m"][start + k]
            if data["teleop.hand_seen"][start + k] == 1.0:
                assert seen and np.allclose(hand, np.asarray(seen[-1].observation.world_m).reshape(-1), atol=1e-6)
            else:
                assert not np.any(hand) and (not seen or k / fps - (seen[-1].t_s - t0) > 0.1 - 1e-9)
        first = demo.steps[0]
        if first.measured_q_rad is not None:
            assert np.allclose(data["observation.state"][start, :dof], first.measured_q_rad, atol=1e-5)
        for key in video_keys:
            assert abs(e[f"videos/{key}/from_timestamp"] - start / fps) < 1e-9
            assert abs(e[f"videos/{key}/to_timestamp"] - (start + e["length"]) / fps) < 1e-9
        for key in features:
            for stat in STATS:
                assert f"stats/{key}/{stat}" in e, f"episode stats lack {key}/{stat}"
        assert e["stats/index/min"] == [start] and e["stats/index/max"] == [start + e["length"] - 1]
        start += e["length"]
    assert start == n

    stats = json.loads((root / "meta" / "stats.json").read_text())
    assert set(stats) == set(features)
    for key, s in stats.items():
        assert set(s) == set(STATS), key
        assert s["count"] == [n]
        lo, q01, q50, q99, hi = (np.asarray(s[k], dtype=float) for k in ("min", "q01", "q50", "q99", "max"))
        assert np.all(lo <= q01 + 1e-12) and np.all(q01 <= q50 + 1e-12) and np.all(q50 <= q99 + 1e-12)
        assert np.all(q99 <= hi + 1e-12)
        if key in data:
            values = data[key].reshape(n, -1).astype(float)
            assert np.allclose(s["mean"], values.mean(axis=0), atol=1e-5)
            assert np.allclose(s["min"], values.min(axis=0)) and np.allclose(s["max"], values.max(axis=0))
        else:
            assert np.asarray(s["mean"]).shape == (3, 1, 1) and 0.0 <= np.min(lo) and np.max(hi) <= 1.0

    decoded: dict[str, np.ndarray] = {}
    for key in video_keys:
        path = root / info["video_path"].format(video_key=key, chunk_index=0, file_index=0)
        h, w, _ = features[key]["shape"]
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            assert stream.codec_context.name == "h264" and stream.codec_context.pix_fmt == "yuv420p"
            assert (stream.codec_context.width, stream.codec_context.height) == (w, h)
            assert stream.average_rate == fps
            frames, times = [], []
            for frame in container.decode(stream):
                times.append(float(frame.pts * frame.time_base))
                frames.append(frame.to_ndarray(format="rgb24"))
        assert len(frames) == n, f"{key}: {len(frames)} frames for {n} rows"
        # the frame for a row is at from_timestamp + timestamp, within 1e-4 s: constant frame rate
        assert np.max(np.abs(np.array(times) - np.arange(n) / fps)) < 1e-4
        decoded[key] = np.stack(frames)
    return {"info": info, "data": data, "episodes": episodes, "stats": stats, "video": decoded}
