"""``handteach validate --cycles 5``: taught through the hand pipeline, every replay succeeds."""

from __future__ import annotations

import json

import pytest

from handteach.cli import main


def test_validate_five_cycles_all_succeed(capsys: pytest.CaptureFixture[str], tmp_path) -> None:
    assert main(["validate", "--cycles", "5", "--json", "--keep-demo", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    result = json.loads(out)
    for key in ("total", "successes", "failures", "success_rate", "cycle_time_mean_s", "cycle_time_std_s",
                "placement_error_mm", "sim_s", "wall_s"):
        assert key in result
    assert result["total"] == 5
    assert result["successes"] == 5, result["cycles"]
    assert result["failures"] == {"not_picked": 0, "dropped": 0, "outside_target": 0}
    assert result["success_rate"] == 1.0
    assert result["placement_error_mm"]["max"] <= 10.0
    assert all(c["lifted_m"] >= 0.04 for c in result["cycles"]), "the cube was carried, not pushed"
    # both fingers on the cube, closing across its centre (the gripper opens to 7.4 cm, the cube is 4 cm)
    assert all(c["grasp_contacts"] == 2 and c["grasp_offset_mm"] <= 3.0 for c in result["cycles"])
    # the demonstration was taught through the hand pipeline and saved as a file
    demo = result["demonstration"]
    assert demo["steps"] > 100 and (tmp_path / "validation-pick-and-place.mcap").is_file()
    assert result["cycle_time_mean_s"] > 5.0 and result["sim_s"] > 5 * result["cycle_time_mean_s"]


def test_validate_rejects_bad_arguments(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", "--cycles", "0"]) == 2
    assert main(["validate", "--placement-noise", "-0.1"]) == 2
    err = capsys.readouterr().err
    assert "--cycles needs at least 1" in err and "--placement-noise is 0" in err


def test_validate_refuses_an_unknown_arm(capsys) -> None:
    assert main(["validate", "--robot", "no-such-arm", "--cycles", "1"]) == 2
    assert "no-such-arm" in capsys.readouterr().err


def test_validate_panda_through_cartesian_retargeting_and_modes(capsys: pytest.CaptureFixture[str],
                                                                tmp_path) -> None:
    from handteach.teach.store import read_demonstration

    assert main(["validate", "--robot", "panda", "--cycles", "2", "--json", "--keep-demo", str(tmp_path)]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["mapping"] == "cartesian" and result["scene"] == "seed_b_panda"
    assert result["successes"] == 2, result["cycles"]
    assert result["placement_error_mm"]["max"] <= 10.0
    assert all(c["lifted_m"] >= 0.05 and c["grasp_contacts"] == 2 for c in result["cycles"])
    expected = ["approach", "grasp", "transport", "release", "approach"]
    assert result["demonstration"]["mode_sequence"] == expected
    assert result["demonstration"]["failed_grasps"] == []
    # each replayed cycle went through the recorded modes
    assert result["modes_reproduced"] == 2
    # and the mode machine watching the replay (finger contacts, the cube moving with the gripper) agrees
    assert result["modes_judged_alike"] == 2
    assert all(c["judged_modes"] == expected for c in result["cycles"])
    assert all(c["mode_sequence"] == expected for c in result["cycles"])
    demo = read_demonstration(tmp_path / "validation-pick-and-place.mcap")
    assert demo.info.robot == "panda" and demo.info.mapping["name"] == "cartesian"
    # during transport the grasp-wrench constraint was active: each step carries its margin
    transport = [step for step in demo.steps if step.mode == "transport"]
    margins = [step.grasp_margin for step in transport if step.grasp_margin is not None]
    assert transport and len(margins) >= len(transport) - 1
    assert all(0.0 < m <= 1.0 for m in margins)
    # the modes go with the gripper: closed from the grasp to the release
    for step in demo.steps:
        assert step.mode is not None
        if step.mode == "transport":
            assert step.gripper_closed
