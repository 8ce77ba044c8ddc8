"""An adapted replay over ROS: the cube and the destination moved on the simulated ROS arm, their
poses published on PoseStamped topics as a perception node would, `handteach play --adapt
--device ros` moves the demonstration there and places the cube, against a real roscore."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from test_ros_object_poses import _publish, _stop

from handteach.cli import main
from handteach.devices.ros.sim_arm import RosSimArm
from handteach.robot.profile import load_profile
from handteach.robot.scene import load_scene
from handteach.runs.validation import Placement, place_scene, record_demonstration

pytestmark = pytest.mark.timeout(180)


@pytest.fixture
def ros_px100(ros_master) -> Iterator[RosSimArm]:   # type: ignore[no-untyped-def]
    arm = RosSimArm(load_profile("px100"), master_uri=ros_master.uri)
    arm.start()
    try:
        yield arm
    finally:
        arm.stop()


def test_play_adapt_over_ros_places_the_moved_cube(ros_master, ros_px100, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    profile, scene = load_profile("px100"), load_scene("seed_b")
    path, _ = record_demonstration(profile, scene, tmp_path)
    # shifted, not turned: squaring up a turned cube between its fingers pushes the PX100's wrist
    # further than the ROS arm's 0.05 rad start check allows (the simulator's own tests turn it)
    placement = Placement((0.025, -0.03), 0.0, (0.02, 0.035))
    target_m = place_scene(ros_px100.sim, scene, placement, settle_s=0.0)
    cube_m, cube_q = ros_px100.sim.object_pose("cube")
    publisher = _publish(ros_master, [
        {"topic": "/cube/pose", "frame_id": "px100/base_link", "position": [float(v) for v in cube_m],
         "quaternion_xyzw": [float(v) for v in cube_q], "rate_hz": 20.0},
        {"topic": "/destination/pose", "frame_id": "px100/base_link", "position": [float(v) for v in target_m],
         "quaternion_xyzw": [0.0, 0.0, 0.0, 1.0], "rate_hz": 20.0}])
    try:
        code = main(["play", str(path), "--device", "ros", "--ros-master", ros_master.uri, "--scene", "seed_b",
                     "--adapt", "--skip-rehearsal", "--json"])
    finally:
        _stop(publisher)
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["ok"], (out.get("failed"), out.get("drift"), out.get("adapted"))
    assert out["adapted"] and "'cube' moved" in out["adapted"]
    ros_px100.sim.advance(0.5)
    placed_m = ros_px100.sim.object_pose("cube")[0]
    assert np.linalg.norm(placed_m[:2] - target_m[:2]) <= scene.target_tolerance_m, placed_m


def test_play_adapt_over_ros_without_poses_is_refused_and_nothing_moves(ros_master, ros_px100, tmp_path: Path,
                                                                          capsys: pytest.CaptureFixture[str]) -> None:
    profile, scene = load_profile("px100"), load_scene("seed_b")
    path, _ = record_demonstration(profile, scene, tmp_path)
    before = ros_px100.sim.state().q_rad.copy()
    code = main(["play", str(path), "--device", "ros", "--ros-master", ros_master.uri, "--scene", "seed_b",
                 "--adapt", "--max-pose-age", "0.5", "--skip-rehearsal", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 1 and not out["ok"] and "no pose for 'cube'" in out["failed"], out
    assert np.max(np.abs(ros_px100.sim.state().q_rad - before)) < 1e-3
