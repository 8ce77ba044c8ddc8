"""``handteach validate``: taught through the hand pipeline, replayed and judged; failed cycles are counted."""

from __future__ import annotations

import json

import numpy as np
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
    assert result["successes"] == 5, result["cycle_results"]
    assert result["failures"] == {"not_picked": 0, "dropped": 0, "outside_target": 0, "stopped": 0, "refused": 0}
    assert all(c["reason"] is None and c["stop"] is None for c in result["cycle_results"])
    assert result["success_rate"] == 1.0
    assert result["placement_error_mm"]["max"] <= 10.0
    assert all(c["lifted_m"] >= 0.04 for c in result["cycle_results"]), "the cube was carried, not pushed"
    # both fingers on the cube, closing across its centre (the gripper opens to 7.4 cm, the cube is 4 cm)
    assert all(c["grasp_contacts"] == 2 and c["grasp_offset_mm"] <= 3.0 for c in result["cycle_results"])
    # the demonstration was taught through the hand pipeline and saved as a file
    demo = result["demonstration"]
    assert demo["steps"] > 100 and (tmp_path / "validation-pick-and-place.mcap").is_file()
    assert result["cycle_time_mean_s"] > 5.0 and result["sim_s"] > 5 * result["cycle_time_mean_s"]


def test_validate_counts_stopped_cycles_as_failures(capsys: pytest.CaptureFixture[str]) -> None:
    """Moved parts make plain replays fail; each failed cycle is counted with its reason, never a crash.

    Seed 174 puts the first two cubes about 19 mm across the line the PX100's fingers close
    along: a finger comes down on the cube and the drift watchdog stops the arm; the arm and the
    cube are then reset and the third cycle picks and places as taught.
    """
    cycles = 3
    assert main(["validate", "--cycles", str(cycles), "--seed", "174", "--placement-noise", "0.02", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    for key in ("total", "successes", "failures", "success_rate", "cycle_time_mean_s", "placement_error_mm",
                "cycles"):
        assert key in result
    assert result["total"] == len(result["cycle_results"]) == cycles
    assert [c["index"] for c in result["cycle_results"]] == list(range(cycles))
    failed = [c for c in result["cycle_results"] if c["outcome"] != "success"]
    assert result["successes"] + sum(result["failures"].values()) == cycles
    assert sum(result["failures"].values()) == len(failed) >= 1
    for c in failed:
        assert c["outcome"] in result["failures"] and c["reason"], c
    stopped = [c for c in failed if c["outcome"] == "stopped"]
    assert len(stopped) == result["failures"]["stopped"] >= 1, result["cycle_results"]
    for c in stopped:
        assert c["stop"]["kind"] in ("drift_watchdog", "playback_failed") and c["cycle_time_s"] is None
        if c["stop"]["kind"] == "drift_watchdog":
            assert c["stop"]["drift"]["joint"] and c["reason"].startswith("drift watchdog")
    # the arm was reset after the stop: a later cycle still picks and places
    assert any(c["outcome"] == "success" and c["index"] > stopped[0]["index"] for c in result["cycle_results"]), \
        result["cycle_results"]


@pytest.mark.parametrize("scene_name", ["seed_b", "seed_b_panda"])
def test_a_placed_cube_stands_on_its_platform_which_moves_and_turns_with_it(scene_name: str) -> None:
    from handteach.devices.sim import SimDevice
    from handteach.robot.object_pose import ObjectPoseReading
    from handteach.robot.profile import load_profile
    from handteach.robot.scene import load_scene
    from handteach.runs.validation import draw_placements, place_scene

    scene = load_scene(scene_name)
    cube, platform, target = scene.get("cube"), scene.get("platform"), scene.target
    top_m = platform.position_m[2] + platform.half_extents_m[2]
    placements = draw_placements(5, seed=11, placement_noise_m=0.06, yaw_noise_deg=45.0, move_target=True)
    assert len({p.cube_shift_m for p in placements}) == 5 and any(abs(p.cube_turn_rad) > 0.2 for p in placements)
    robot = "px100" if scene_name == "seed_b" else "panda"
    with SimDevice(load_profile(robot), scene=scene) as arm:
        for placement in placements:
            target_m = place_scene(arm, scene, placement, settle_s=0.3)
            position, quaternion = arm.object_pose("cube")
            expected = np.asarray(cube.position_m) + [*placement.cube_shift_m, 0.0]
            np.testing.assert_allclose(position[:2], expected[:2], atol=2e-3)
            assert abs(position[2] - (top_m + cube.half_extents_m[2])) < 2e-3, "it stands on the platform"
            turned = ObjectPoseReading(position, quaternion, 0.0).yaw_rad - cube.yaw_rad
            assert abs(np.angle(np.exp(1j * (turned - placement.cube_turn_rad)))) < 0.02
            platform_xy = arm.object_pose("platform")[0][:2]
            np.testing.assert_allclose(platform_xy, expected[:2], atol=2e-3)   # centred under the cube
            np.testing.assert_allclose(arm.object_pose(target.name)[0][:2], target_m[:2], atol=1e-6)


def test_validate_rejects_bad_arguments(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", "--cycles", "0"]) == 2
    assert main(["validate", "--placement-noise", "-0.1"]) == 2
    assert main(["validate", "--placement-noise", "0.07"]) == 2
    assert main(["validate", "--placement-noise", "nan"]) == 2
    err = capsys.readouterr().err
    assert "--cycles needs at least 1" in err and "--placement-noise is 0 … 0.06 m" in err


def test_validate_refuses_an_unknown_arm(capsys) -> None:
    assert main(["validate", "--robot", "no-such-arm", "--cycles", "1"]) == 2
    assert "no-such-arm" in capsys.readouterr().err


def test_validate_panda_through_cartesian_retargeting_and_modes(capsys: pytest.CaptureFixture[str],
                                                                tmp_path) -> None:
    from handteach.teach.store import read_demonstration

    assert main(["validate", "--robot", "panda", "--cycles", "2", "--json", "--keep-demo", str(tmp_path)]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["mapping"] == "cartesian" and result["scene"] == "seed_b_panda"
    assert result["successes"] == 2, result["cycle_results"]
    assert result["placement_error_mm"]["max"] <= 10.0
    assert all(c["lifted_m"] >= 0.05 and c["grasp_contacts"] == 2 for c in result["cycle_results"])
    expected = ["approach", "grasp", "transport", "release", "approach"]
    assert result["demonstration"]["mode_sequence"] == expected
    assert result["demonstration"]["failed_grasps"] == []
    # each replayed cycle went through the recorded modes
    assert result["modes_reproduced"] == 2
    # and the mode machine watching the replay (finger contacts, the cube moving with the gripper) agrees
    assert result["modes_judged_alike"] == 2
    assert all(c["judged_modes"] == expected for c in result["cycle_results"])
    assert all(c["mode_sequence"] == expected for c in result["cycle_results"])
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
