"""Generation: many episodes from a few demonstrations, executed in the physics simulator on
scenes drawn at random, kept only when the cube was placed; each kept episode replays to success
on a plain simulator afterwards. Interrupted, it resumes without duplicates; bad input is
refused before anything runs."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from handteach.robot.profile import load_profile
from handteach.robot.scene import load_scene
from handteach.runs.generation.campaign import LEDGER, read_generation, run_generation
from handteach.runs.generation.episode import replay_episode
from handteach.runs.generation.plan import GenerateConfig, GenerationError, load_sources
from handteach.runs.validation import record_cartesian_demonstration, record_demonstration
from handteach.teach.demonstration import Demonstration
from handteach.teach.store import read_demonstration, write_demonstration

SCENES = {"px100": "seed_b", "panda": "seed_b_panda"}


@pytest.fixture(scope="module")
def sources(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One demonstration per arm, taught by the demo hand (the PX100 through the joint mapping,
    the Panda through the Cartesian mapping and its grasp modes)."""
    paths: dict[str, Path] = {}
    for robot, scene_name in SCENES.items():
        profile, scene = load_profile(robot), load_scene(scene_name)
        folder = tmp_path_factory.mktemp(f"source-{robot}")
        if robot == "px100":
            path, _ = record_demonstration(profile, scene, folder, stem="taught")
        else:
            path, _, _ = record_cartesian_demonstration(profile, scene, folder, stem="taught")
        paths[robot] = Path(path)
    return paths


def _kept(out: Path) -> list[Path]:
    return sorted(out.glob("gen-*.mcap"))


def _config(out: Path, robot: str | None = None) -> GenerateConfig:
    return GenerateConfig(count=2, out=out, placement_noise_m=0.05, yaw_noise_deg=30.0, move_target=True,
                          seed=11, robot=robot, workers=2)


@pytest.fixture(scope="module")
def generated(sources: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, dict]]:
    """Two episodes per arm from its taught demonstration, on the process pool (read, never changed)."""
    made = {}
    for robot in SCENES:
        out = tmp_path_factory.mktemp(f"generated-{robot}") / "episodes"
        made[robot] = (out, run_generation(_config(out), [sources[robot]]).to_json())
    return made


@pytest.mark.parametrize("robot", ["px100", "panda"])
def test_generated_episodes_are_new_scenes_that_replay_to_success(robot: str, generated: dict[str, tuple[Path, dict]]
                                                                   ) -> None:
    out, j = generated[robot]
    assert j["kept"] == 2 and j["requested"] == 2 and j["robot"] == robot and j["workers"] == 2
    assert j["attempts"] >= 2 and sum(j["failures"].values()) == j["attempts"] - 2
    assert 0 < j["success_rate"] <= 1 and j["episodes_per_minute"] > 0
    episodes = _kept(out)
    assert len(episodes) == 2
    parts = []
    for path in episodes:
        demo = read_demonstration(path)
        assert not demo.recovered and demo.info.robot == robot and demo.info.source == "generated"
        provenance = demo.info.provenance
        assert provenance["source"] == "taught" and provenance["seed"] == 11
        assert path.stem == f"gen-{provenance['attempt']:05d}"
        # the scene it was made in: the cube where the steps start, the destination moved
        start = demo.steps[0].objects["cube"].position_m
        parts.append(start[:2])
        target = demo.info.layout["destination"].position_m
        assert np.linalg.norm(target[:2] - np.asarray(load_scene(SCENES[robot]).get("destination").position_m[:2])) > 0
        assert all(s.measured_q_rad is not None for s in demo.steps)
        profile = load_profile(robot)
        assert all(profile.within_limits(s.measured_q_rad, 1e-3) for s in demo.steps)
        # replayed on a plain simulator as `handteach play` replays it: the cube is placed
        outcome, reason, error_mm = replay_episode(path)
        assert outcome == "success", f"{path.name}: {reason}"
        assert error_mm <= load_scene(SCENES[robot]).target_tolerance_m * 1000
    # different scenes, not one repeated
    assert min(np.linalg.norm(a - b) for i, a in enumerate(parts) for b in parts[i + 1:]) > 1e-3
    settings, attempts = read_generation(out)
    assert settings["settings"]["seed"] == 11 and len(attempts) == j["attempts"]


@pytest.mark.skipif(sys.platform == "win32", reason="SIGKILL is POSIX")
def test_killed_generation_keeps_whole_episodes_and_resumes_without_duplicates(sources: dict[str, Path],
                                                                              tmp_path: Path) -> None:
    out = tmp_path / "generated"
    command = [sys.executable, "-m", "handteach.cli", "generate", str(sources["px100"]), "--count", "5",
               "--out", str(out), "--workers", "1", "--seed", "5", "--placement-noise", "0.04", "--yaw-noise", "30"]
    child = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and len(_kept(out)) < 2 and child.poll() is None:
            time.sleep(0.2)
        assert child.poll() is None, "the generation ended before it could be killed"
        assert len(_kept(out)) >= 2
    finally:
        os.killpg(child.pid, signal.SIGKILL)      # the run and its workers, mid-attempt
        child.wait(timeout=30)
    before = {p.name for p in _kept(out)}
    assert 2 <= len(before) < 5
    for path in _kept(out):                        # what was written opens, whole
        assert not read_demonstration(path).recovered
    resumed = subprocess.run([*command, "--resume", "--json"], capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    j = json.loads(resumed.stdout)
    assert j["kept"] == 5 and j["resumed_from"] >= len(before)
    after = _kept(out)
    assert len(after) == 5 and before <= {p.name for p in after}
    _, attempts = read_generation(out)
    indices = [a.index for a in attempts]
    assert indices == sorted(set(indices)), "an attempt was settled twice"
    assert sorted(a.written and Path(a.written).name for a in attempts if a.ok) == [p.name for p in after]
    placements = {tuple(np.round(read_demonstration(p).steps[0].objects["cube"].position_m, 5)) for p in after}
    assert len(placements) == 5
    assert not list(out.glob("*.part"))


def test_a_generation_that_runs_out_of_room_stops_whole_and_resumes(sources: dict[str, Path], tmp_path: Path) -> None:
    """On a real small file system: the episode that does not fit stops the run with the folder and
    its free space, no half-written episode stays, and once there is room --resume completes it."""
    from small_fs import grow, small_filesystem

    with small_filesystem(tmp_path / "small", 64) as disk:
        out = disk / "generated"
        command = [sys.executable, "-m", "handteach.cli", "generate", str(sources["px100"]), "--count", "2",
                   "--out", str(out), "--workers", "1", "--seed", "3", "--placement-noise", "0.03"]
        full = subprocess.run(command, capture_output=True, text=True, timeout=300)
        assert full.returncode == 2, full.stdout + full.stderr[-2000:]
        assert "disk full while writing gen-" in full.stderr and str(out) in full.stderr, full.stderr[-2000:]
        assert "MB free" in full.stderr and "--resume goes on" in full.stderr and "Traceback" not in full.stderr
        assert not _kept(out) and not list(out.glob("*.part")), "a half-written episode was left"
        grow(disk, 64 * 1024)
        resumed = subprocess.run([*command, "--resume", "--json"], capture_output=True, text=True, timeout=300)
        assert resumed.returncode == 0, resumed.stderr[-2000:]
        assert json.loads(resumed.stdout)["kept"] == 2
        kept = _kept(out)
        assert len(kept) == 2 and all(not read_demonstration(p).recovered for p in kept)
        _, attempts = read_generation(out)
        indices = [a.index for a in attempts]
        assert indices == sorted(set(indices)), "an attempt was settled twice"


def test_a_generation_refuses_bad_input_by_name(sources: dict[str, Path], tmp_path: Path) -> None:
    px100 = sources["px100"]
    # a demonstration that never grasps
    demo = read_demonstration(px100)
    open_steps = [replace(s, gripper_closed=False, mode=None) for s in demo.steps]
    no_grasp = write_demonstration(tmp_path / "no-grasp.mcap", Demonstration(demo.info, open_steps))
    with pytest.raises(GenerationError, match="no-grasp.mcap: the demonstration never grasps"):
        load_sources([px100, no_grasp], None)
    # another arm's demonstrations mixed in, no --robot
    with pytest.raises(GenerationError, match=r"more than one arm \(panda: taught; px100: taught\).*--robot"):
        load_sources([px100, sources["panda"]], None)
    # a count of zero or less, an unwritable folder: refused at once, nothing written
    for count in (0, -3):
        with pytest.raises(GenerationError, match=f"--count must be at least 1, not {count}"):
            run_generation(GenerateConfig(count=count, out=tmp_path / "never"), [px100])
    assert not (tmp_path / "never").exists()
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    with pytest.raises(GenerationError, match="--out: .*a-file"):
        run_generation(GenerateConfig(count=2, out=blocker / "episodes", workers=1), [px100])
    # a folder that already holds a generation is not overwritten
    taken = tmp_path / "taken"
    taken.mkdir()
    (taken / LEDGER).write_text("{}\n")
    with pytest.raises(GenerationError, match="already holds a generation: --resume"):
        run_generation(GenerateConfig(count=2, out=taken, workers=1), [px100])


@pytest.mark.parametrize("argv, words", [
    (["--count", "0"], "--count must be at least 1, not 0"),
    (["--count", "2", "--placement-noise", "0.2"], "--placement-noise is 0 … 0.06 m"),
])
def test_the_command_refuses_bad_arguments_before_any_work(argv: list[str], words: str, sources: dict[str, Path],
                                                           tmp_path: Path) -> None:
    result = subprocess.run([sys.executable, "-m", "handteach.cli", "generate", str(sources["px100"]),
                             "--out", str(tmp_path / "out"), *argv], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and words in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "out").exists()


def test_pincherx_demonstrations_generate_onto_the_panda(sources: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "onto-panda"
    config = GenerateConfig(count=2, out=out, placement_noise_m=0.05, yaw_noise_deg=30.0, move_target=True,
                            seed=21, robot="panda", workers=2)
    summary = run_generation(config, [sources["px100"]])
    j = summary.to_json()
    assert j["kept"] == 2 and j["robot"] == "panda"
    assert [s["source_robot"] for s in j["sources"]] == ["px100"]
    for path in _kept(out):
        demo = read_demonstration(path)
        assert demo.info.robot == "panda" and demo.info.provenance["source_robot"] == "px100"
        assert len(demo.steps[0].q_rad) == 7
        outcome, reason, _ = replay_episode(path)
        assert outcome == "success", f"{path.name}: {reason}"
    # the report says which arm the episodes' demonstrations were made on
    from handteach.runs.generation.report import build_generation_report

    page, figures = build_generation_report(out)
    assert figures["source_arms"] == {"px100": 2} and "px100 2" in page and page.count("data:image/png;base64,") == 2


def test_ray_gives_the_same_episodes_as_the_process_pool(sources: dict[str, Path],
                                                        generated: dict[str, tuple[Path, dict]],
                                                        tmp_path: Path) -> None:
    pytest.importorskip("ray")
    pool_out, pool = generated["px100"]
    assert pool["backend"] == "processes"
    summary = run_generation(_config(tmp_path / "ray"), [sources["px100"]], ray_address="auto")
    assert summary.backend == "ray" and summary.progress.kept == 2
    kept = {"processes": {p.name: read_demonstration(p) for p in _kept(pool_out)},
            "ray": {p.name: read_demonstration(p) for p in _kept(tmp_path / "ray")}}
    assert kept["processes"].keys() == kept["ray"].keys()
    for name, demo in kept["processes"].items():
        other = kept["ray"][name]
        assert len(demo.steps) == len(other.steps)
        assert np.array_equal(np.array([s.measured_q_rad for s in demo.steps]),
                              np.array([s.measured_q_rad for s in other.steps]))
        assert demo.info.provenance["placement"] == other.info.provenance["placement"]


def test_a_generated_set_exports_with_the_scene_state(generated: dict[str, tuple[Path, dict]], tmp_path: Path) -> None:
    out, _ = generated["px100"]
    dataset = tmp_path / "dataset"
    result = subprocess.run([sys.executable, "-m", "handteach.cli", "export", str(out), "--format", "lerobot",
                             "--camera", "none", "--out", str(dataset), "--json"],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    assert json.loads(result.stdout)["episodes"] == 2
    info = json.loads((dataset / "meta" / "info.json").read_text())
    names = info["features"]["observation.environment_state"]["names"]
    assert names[:3] == ["cube.x_m", "cube.y_m", "cube.z_m"] and "destination.x_m" in names
    import pyarrow.parquet as pq

    table = pq.read_table(dataset / "data" / "chunk-000" / "file-000.parquet")
    state = np.array(table.column("observation.environment_state").to_pylist())
    episode = np.array(table.column("episode_index").to_pylist())
    for index, path in enumerate(_kept(out)):
        demo = read_demonstration(path)
        rows = state[episode == index]
        # the first frame holds the cube where the episode's scene set it out, the destination its layout's
        assert np.allclose(rows[0, :3], demo.steps[0].objects["cube"].position_m, atol=1e-5)
        d = names.index("destination.x_m")
        assert np.allclose(rows[0, d:d + 3], demo.info.layout["destination"].position_m, atol=1e-5)
        # and the last one the cube set down on it
        assert np.linalg.norm(rows[-1, :2] - rows[-1, d:d + 2]) <= 0.01
