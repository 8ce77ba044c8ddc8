"""The adapted replay with the objects found by the simulated workspace camera: calibrated from
board views, the cube located by its markers in one picture a cycle, the cycles placed; a
camera that cannot serve (no --adapt, a moved destination without a marker) refused by name."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from handteach.robot.scene import load_scene
from handteach.runs.validation import ValidationConfig, check_object_poses, run_validation


def test_the_adapted_replay_places_cubes_the_camera_found() -> None:
    result = run_validation(ValidationConfig(robot="px100", cycles=3, seed=5, placement_noise_m=0.03,
                                             yaw_noise_deg=30.0, adapt=True, object_poses="camera"))
    report = result.to_json()
    assert report["object_poses"] == "camera"
    calibration = report["camera_calibration"]
    assert calibration is not None and abs(calibration["fx_err_pct"]) < 1.0
    assert calibration["extrinsics_err_mm"] < 5.0 and calibration["extrinsics_err_deg"] < 0.5
    # the cube was moved by up to 3 cm and turned by up to 30°: placed by where the camera saw it
    assert report["successes"] >= 2, report["failures"]
    for cycle in report["cycle_results"]:
        if cycle["outcome"] == "refused":
            assert "no pose for 'cube'" in cycle["reason"]


def test_a_camera_that_cannot_serve_is_refused_by_name() -> None:
    scene = load_scene("seed_b")
    with pytest.raises(ValueError, match="add --adapt"):
        check_object_poses(ValidationConfig(object_poses="camera"), scene)
    with pytest.raises(ValueError, match="'destination' carries no marker"):
        check_object_poses(ValidationConfig(object_poses="camera", adapt=True, move_target=True), scene)
    with pytest.raises(ValueError, match="choose one of sim, camera"):
        check_object_poses(ValidationConfig(object_poses="lidar", adapt=True), scene)
    check_object_poses(ValidationConfig(object_poses="camera", adapt=True), scene)
    run = subprocess.run([sys.executable, "-m", "handteach.cli", "validate", "--cycles", "1", "--object-poses",
                          "camera", "--json"], capture_output=True, text=True, env=dict(os.environ), timeout=120)
    assert run.returncode == 2 and "add --adapt" in run.stderr and "Traceback" not in run.stderr
    assert "successes" not in run.stdout      # refused before anything ran: no result printed
