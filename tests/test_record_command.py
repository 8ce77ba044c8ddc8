"""``handteach record`` on any arm: the Panda through the Cartesian mapping, its demo hand acting
out the default scene's pick-and-place, recorded with its grasp modes and replayed in the sim."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from handteach.cli import main
from handteach.robot.profile import load_profile
from handteach.robot.scene import load_scene
from handteach.teach.store import read_demonstration


def _json_out(capsys: pytest.CaptureFixture[str]) -> dict:
    return json.loads(capsys.readouterr().out)


def test_the_panda_records_a_pick_and_place_with_its_grasp_modes_that_replays(
        capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = tmp_path / "panda.mcap"
    # no --duration: the demo hand's act runs to its end (about 15 s on the sim's real-time clock)
    code = main(["record", "--robot", "panda", "--mapping", "cartesian", "--source", "demo", "--device", "sim",
                 "--out", str(out), "--json"])
    summary = _json_out(capsys)
    assert code == 0, summary
    assert summary["tracker_error"] is None and "observer_errors" not in summary, summary
    demo = read_demonstration(out)
    profile = load_profile("panda")
    assert demo.info.robot == "panda" and demo.info.mapping["name"] == "cartesian"
    assert len(demo.steps) == summary["steps"] > 100
    # recorded in the arm's default scene, which has a cube on its platform and a destination
    assert demo.info.scene == profile.default_scene == summary["scene"]
    scene = load_scene(demo.info.scene)
    cube_start = np.asarray(scene.get("cube").position_m)
    # the hand picked the cube up and let it go again: every grasp mode, in order, with no failed grasp
    assert demo.mode_sequence()[:4] == ["approach", "grasp", "transport", "release"], demo.mode_sequence()
    assert summary["modes"] == demo.mode_sequence() and summary["failed_grasps"] == []
    heights = [s.objects["cube"].position_m[2] for s in demo.steps if s.objects and "cube" in s.objects]
    assert heights and max(heights) > cube_start[2] + 0.03, "the cube was carried, not pushed"
    assert all(profile.within_limits(s.q_rad, tol=1e-6) for s in demo.steps)

    # the recording replays on the simulated arm (fast clock), through the recorded modes
    code = main(["play", str(out), "--device", "sim", "--waypoint-spacing", "0.1", "--json"])
    played = _json_out(capsys)
    assert code == 0 and played["ok"], played
    assert played["cycles_done"] == 1 and played["mode_sequences_played"] == [demo.mode_sequence()]


def test_record_chooses_the_mapping_that_fits_the_arm(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    # the Panda without --mapping: the Cartesian one, whose hand moves it with no scene around it
    out = tmp_path / "panda-null.mcap"
    assert main(["record", "--robot", "panda", "--source", "demo", "--device", "null", "--duration", "3",
                 "--out", str(out), "--json"]) == 0
    summary = _json_out(capsys)
    assert summary["mapping"] == "cartesian" and summary["steps"] > 10 and summary["tracker_error"] is None
    assert read_demonstration(out).info.mapping["name"] == "cartesian"


def test_record_refuses_the_joint_mapping_for_an_arm_it_cannot_drive(capsys: pytest.CaptureFixture[str],
                                                                     tmp_path: Path) -> None:
    out = tmp_path / "never.mcap"
    assert main(["record", "--robot", "panda", "--mapping", "joint", "--device", "null", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "4-joint" in err and "--mapping cartesian" in err
    assert not out.exists()
