"""``handteach export --format lerobot``: recordings made on the sim, exported and read back."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from dataset_checks import check_dataset
from handteach.cli import main
from handteach.devices.sim_render import SceneRenderer
from handteach.robot.profile import load_profile
from handteach.runs.sim_recording import record_on_sim
from handteach.teach.demonstration import DemoInfo, Demonstration, DemoStep
from handteach.teach.store import read_demonstration, write_demonstration

SIZE = (96, 72)


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    folder = tmp_path_factory.mktemp("recordings")
    seed = int(np.random.default_rng().integers(1 << 30))
    print(f"recording seed {seed}")
    rng = np.random.default_rng(seed)
    return [record_on_sim(folder / f"demo-{i}.mcap", int(rng.integers(1 << 30)), targets=int(rng.integers(2, 4)),
                          source=["demo", "webcam:0", "vr"][i]) for i in range(3)]


def _widths() -> tuple[float, float]:
    g = load_profile("px100").gripper
    return g.open_width_m, g.closed_width_m


def test_recordings_store_state_and_object_poses(recordings: list[Path]) -> None:
    demo = read_demonstration(recordings[0])
    assert demo.info.scene == "seed_b"
    assert all(s.measured_q_rad is not None and s.gripper_width_m is not None for s in demo.steps)
    assert all("cube" in s.objects for s in demo.steps)
    # measured state lags the command but follows it: the arm really moved
    q_meas = np.array([s.measured_q_rad for s in demo.steps])
    assert np.ptp(q_meas, axis=0).max() > 0.2


def test_export_with_scene_camera(recordings: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "dataset"
    fps = 15
    code = main(["export", *map(str, recordings), "--out", str(out), "--fps", str(fps), "--camera", "scene",
                 "--camera-size", f"{SIZE[0]}x{SIZE[1]}", "--task", "put the cube on the green disc"])
    assert code == 0, capsys.readouterr().out
    assert "v3.0" in capsys.readouterr().out
    demos = [read_demonstration(p) for p in recordings]
    read = check_dataset(out, demos, fps, camera=True, gripper_widths_m=_widths())
    video = read["video"]["observation.images.scene"]
    data, episodes = read["data"], read["episodes"]
    assert data["teleop.hand_seen"].mean() > 0.5    # the demo hand is in view nearly all the time
    # the video shows what happened: re-rendering a recorded state gives the decoded frame
    rng = np.random.default_rng()
    renderer = SceneRenderer(load_profile("px100"), "seed_b", *SIZE)
    try:
        for _ in range(3):
            e = episodes[int(rng.integers(len(episodes)))]
            k = int(rng.integers(e["length"]))
            row = e["dataset_from_index"] + k
            demo = demos[e["episode_index"]]
            t = demo.steps[0].t_s + k / fps
            step = [s for s in demo.steps if s.t_s <= t + 1e-9][-1]
            objects = {n: (p.position_m, p.quaternion_xyzw) for n, p in step.objects.items()}
            state = data["observation.state"][row].astype(float)
            expected = renderer.render(state[:-1], float(state[-1]), objects).astype(float)
            assert np.abs(video[row].astype(float) - expected).mean() < 6.0
        # and frames differ when the arm moved (not one still picture)
        moved = np.abs(video[episodes[0]["dataset_from_index"]].astype(float)
                       - video[episodes[0]["dataset_to_index"] - 1].astype(float)).mean()
        assert moved > 1.0
    finally:
        renderer.close()


def test_export_without_camera_any_fps(recordings: list[Path], tmp_path: Path) -> None:
    fps = int(np.random.default_rng().choice([5, 10, 24, 30, 60]))
    out = tmp_path / "nocam"
    assert main(["export", *map(str, recordings[:2]), "--out", str(out), "--fps", str(fps), "--camera", "none"]) == 0
    demos = [read_demonstration(p) for p in recordings[:2]]
    check_dataset(out, demos, fps, camera=False, gripper_widths_m=_widths())
    assert not (out / "videos").exists()


def _panda_demo(path: Path, rng: np.random.Generator) -> Path:
    profile = load_profile("panda")
    demo = Demonstration(DemoInfo("panda", profile.arm_joints, "test", "2026-01-01T00:00:00+00:00"))
    for i in range(int(rng.integers(3, 20))):
        demo.append(DemoStep(i * 0.05, rng.uniform(profile.lower_rad, profile.upper_rad), bool(rng.integers(2))))
    return write_demonstration(path, demo)


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if ".partial-" in p.name or p.name == "out")


@pytest.mark.parametrize("kind", ["damaged", "truncated", "other-robot", "empty", "missing"])
def test_a_bad_demonstration_is_named_and_nothing_is_written(
        kind: str, recordings: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rng = np.random.default_rng()
    bad = tmp_path / f"bad-{kind}.mcap"
    if kind == "damaged":
        raw = bytearray(recordings[1].read_bytes())
        raw[8:40] = bytes(rng.integers(0, 256, 32, dtype=np.uint8))   # the header itself
        bad.write_bytes(bytes(raw))
    elif kind == "truncated":
        raw = recordings[1].read_bytes()
        bad.write_bytes(raw[: int(len(raw) * rng.uniform(0.5, 0.9))])
    elif kind == "other-robot":
        _panda_demo(bad, rng)
    elif kind == "empty":
        write_demonstration(bad, Demonstration(read_demonstration(recordings[0]).info))
    files = [str(recordings[0]), str(bad), str(recordings[2])]
    rng.shuffle(files[1:])
    out = tmp_path / "out"
    code = main(["export", *files, "--out", str(out), "--camera", "none"])
    text = capsys.readouterr().out
    assert code == 2
    assert bad.name in text and "nothing was written" in text and "Traceback" not in text
    assert not out.exists() and _leftovers(tmp_path) == []


def test_export_never_overwrites(recordings: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "taken"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert main(["export", str(recordings[0]), "--out", str(out), "--camera", "none"]) == 2
    assert "not empty" in capsys.readouterr().out
    assert (out / "keep.txt").read_text() == "mine" and sorted(p.name for p in out.iterdir()) == ["keep.txt"]


@pytest.mark.parametrize("args", [["--fps", "0"], ["--task", "  "], ["--camera-size", "95x72"],
                                  ["--camera-size", "8x8"]])
def test_bad_options_are_clear_errors(recordings: list[Path], tmp_path: Path, args: list[str],
                                      capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["export", str(recordings[0]), "--out", str(tmp_path / "o"), *args])
    assert code == 2 and "error:" in capsys.readouterr().out
    assert not (tmp_path / "o").exists()


def test_export_a_copy_without_poses_still_renders(recordings: list[Path], tmp_path: Path) -> None:
    # a recording from before object poses were stored: still exports, with a note
    old = read_demonstration(recordings[0])
    stripped = Demonstration(DemoInfo(old.info.robot, old.info.joint_names, "0.0", old.info.created_utc),
                             [DemoStep(s.t_s, s.q_rad, s.gripper_closed) for s in old.steps])
    path = write_demonstration(tmp_path / "old.mcap", stripped)
    out = tmp_path / "old-ds"
    assert main(["export", str(path), "--out", str(out), "--fps", "10", "--camera-size", "64x48"]) == 0
    check_dataset(out, [stripped], 10, camera=True, gripper_widths_m=_widths())
    shutil.rmtree(out)


def test_record_command_then_export(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The headless recorder stores the sim's state and object poses; the export picks them up."""
    recording = tmp_path / "cli.mcap"
    assert main(["record", "--source", "demo", "--duration", "4", "--out", str(recording)]) == 0
    demo = read_demonstration(recording)
    assert demo.info.scene == "seed_b" and all("cube" in s.objects for s in demo.steps)
    assert all(s.measured_q_rad is not None for s in demo.steps)
    out = tmp_path / "cli-ds"
    assert main(["export", str(recording), "--out", str(out), "--camera", "none", "--fps", "20"]) == 0
    assert "note:" not in capsys.readouterr().out     # nothing stood in for a missing recorded state
    check_dataset(out, [demo], 20, camera=False, gripper_widths_m=_widths())


def test_bench_export_section_reports_its_table() -> None:
    import argparse

    from handteach.bench import export as bench

    result = bench.run(argparse.Namespace(quick=True))
    assert result["frames"] > 10 and result["export_scene_s"] > 0 and result["render_ms_per_frame"] > 0
    table = bench.table(result)
    assert "frames/s" in table and "96x72" in table


def test_a_failure_while_writing_leaves_nothing(recordings: list[Path], tmp_path: Path) -> None:
    """The scene camera fails at a random frame: the export is an error naming the recording, and
    neither the output folder nor a staging folder is left behind."""
    from handteach.teach.export.lerobot import ExportError, ExportOptions, LeRobotExporter, NamedDemo

    profile = load_profile("px100")
    fail_at = int(np.random.default_rng().integers(1, 60))

    class FailingRenderer:
        def __init__(self) -> None:
            self.frames = 0

        def render(self, q_rad, gripper_width_m, objects=None):  # type: ignore[no-untyped-def]
            self.frames += 1
            if self.frames > fail_at:
                raise RuntimeError("renderer lost")
            return np.zeros((48, 64, 3), dtype=np.uint8)

        def close(self) -> None:
            pass

    demos = [NamedDemo(p.stem, read_demonstration(p)) for p in recordings]
    exporter = LeRobotExporter(profile, ExportOptions(fps=30, camera_size_px=(64, 48)), lambda scene: FailingRenderer())
    with pytest.raises(ExportError, match="cannot draw frame") as caught:
        exporter.export(demos, tmp_path / "out")
    assert any(d.name in str(caught.value) for d in demos)
    assert _leftovers(tmp_path) == []
