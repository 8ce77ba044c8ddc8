"""Object poses over ROS: a PoseStamped topic per object feeds RosObjectPoses through the arm's agent.

The publishers are small rospy scripts under the system's ROS Python, as a perception node would be.
"""

from __future__ import annotations

import json
import math
import subprocess
import textwrap
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from handteach.devices.ros.device import RosDevice
from handteach.devices.ros.object_poses import RosObjectPoses
from handteach.devices.ros.settings import ros_settings
from handteach.devices.ros.sim_arm import RosSimArm
from handteach.robot.object_pose import ObjectPoseError, fresh_poses
from handteach.robot.profile import ProfileError, load_profile
from handteach.robot.scene import load_scene

pytestmark = pytest.mark.timeout(60)
ROS_PYTHON = "/usr/bin/python3"

# Publishes each spec's message at its rate until killed; prints "up" once its publishers exist.
PUBLISHER = textwrap.dedent("""
    import json, sys, time
    import rospy
    from geometry_msgs.msg import PoseStamped
    from std_msgs.msg import String
    specs = json.loads(sys.argv[1])
    rospy.init_node("fake_perception", anonymous=True, disable_signals=True)
    pubs = []
    for spec in specs:
        if spec.get("kind") == "string":
            pubs.append((spec, rospy.Publisher(spec["topic"], String, queue_size=1)))
        else:
            pubs.append((spec, rospy.Publisher(spec["topic"], PoseStamped, queue_size=1)))
    print("up", flush=True)
    period_s = 1.0 / max(spec.get("rate_hz", 50.0) for spec in specs)
    while True:
        for spec, pub in pubs:
            if spec.get("kind") == "string":
                pub.publish(String("not a pose"))
                continue
            msg = PoseStamped()
            msg.header.stamp = rospy.Time.now()
            msg.header.frame_id = spec.get("frame_id", "")
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = spec["position"]
            o = msg.pose.orientation
            o.x, o.y, o.z, o.w = spec["quaternion_xyzw"]
            pub.publish(msg)
        time.sleep(period_s)
""")

YAW_RAD = 0.7
TURNED = [0.0, 0.0, math.sin(YAW_RAD / 2), math.cos(YAW_RAD / 2)]


def _publish(master, specs: list[dict]) -> subprocess.Popen[str]:   # type: ignore[no-untyped-def]
    env = {k: v for k, v in master.env.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    process = subprocess.Popen([ROS_PYTHON, "-c", PUBLISHER, json.dumps(specs)], env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    assert process.stdout is not None
    line = process.stdout.readline().strip()
    if line != "up":
        process.kill()
        raise RuntimeError(f"the publisher did not start: {line!r} {process.communicate(timeout=10)[1][-2000:]}")
    return process


def _stop(process: subprocess.Popen[str]) -> None:
    if process.poll() is None:
        process.kill()
    process.wait(timeout=10)


def _wait_for(condition: Callable[[], object], timeout_s: float) -> float:
    """Seconds until condition() is true; fails at the timeout."""
    started = time.monotonic()
    while not condition():
        if time.monotonic() - started > timeout_s:
            pytest.fail(f"not within {timeout_s} s")
        time.sleep(0.01)
    return time.monotonic() - started


@pytest.fixture
def px100_over_ros(ros_master) -> Iterator[RosDevice]:   # type: ignore[no-untyped-def]
    """The simulated PX100 as a ROS arm, and a RosDevice connected to it."""
    profile = load_profile("px100")
    arm = RosSimArm(profile, master_uri=ros_master.uri)
    arm.start()
    device = RosDevice(profile, master_uri=ros_master.uri)
    try:
        device.connect()
        yield device
    finally:
        device.disconnect()
        arm.stop()


# -- topics from the profile and the scene (no ROS needed) ----------------------------------------
def test_topics_come_from_the_profile_and_the_scene(tmp_path: Path) -> None:
    scene_file = tmp_path / "marked.toml"
    scene_file.write_text(textwrap.dedent("""
        name = "marked"
        [[objects]]
        name = "cube"
        role = "graspable"
        size_m = [0.04, 0.04, 0.04]
        position_m = [0.17, 0.15, 0.02]
        ros_pose_topic = "/{robot_name}/tags/cube"
        [[objects]]
        name = "bin"
        role = "target"
        size_m = [0.03, 0.03, 0.001]
        position_m = [0.17, -0.15, 0.0]
        ros_pose_topic = "/bin/pose"
        [[objects]]
        name = "platform"
        role = "obstacle"
        size_m = [0.08, 0.08, 0.13]
        position_m = [0.17, 0.15, 0.065]
    """))
    settings = ros_settings(load_profile("px100"), robot_name="arm7")
    assert settings.base_frame == "arm7/base_link"   # Interbotix prefixes its frames with the robot name
    assert settings.pose_topics_for(None) == {"cube": "/cube/pose", "destination": "/destination/pose"}
    assert settings.pose_topics_for(load_scene(scene_file)) == {
        "cube": "/arm7/tags/cube", "destination": "/destination/pose", "bin": "/bin/pose"}
    assert ros_settings(load_profile("panda")).base_frame == "panda_link0"
    # rospy would only warn about an illegal name (and subscribe nothing useful): refused up front
    bad = tmp_path / "misnamed.toml"
    bad.write_text(scene_file.read_text().replace("/bin/pose", "/bin/pose!"))
    with pytest.raises(ProfileError, match="'/bin/pose!' is not a legal ROS topic name"):
        settings.pose_topics_for(load_scene(bad))


def test_readings_are_stamped_on_the_monotonic_clock_of_their_receipt() -> None:
    now = [100.0]
    source = RosObjectPoses({"cube": "/cube/pose"}, "base_link", clock=lambda: now[0])
    source.on_event({"ev": "object_pose", "object": "cube", "topic": "/cube/pose", "position": [0.1, 0.2, 0.3],
                     "quaternion_xyzw": [0.0, 0.0, 0.0, 2.0], "stamp": 5.0, "frame_id": "", "recv": 1e9,
                     "age_s": 0.25})
    reading = source.poses()["cube"]
    assert reading.stamp_s == pytest.approx(99.75)
    np.testing.assert_allclose(reading.quaternion_xyzw, [0, 0, 0, 1])
    assert reading.source == "ros:/cube/pose"
    # a pose from a topic no longer wanted is dropped, and so is the reading of a topic that changed
    source.on_event({"ev": "object_pose", "object": "cube", "topic": "/old/pose", "position": [9, 9, 9],
                     "quaternion_xyzw": [0, 0, 0, 1], "age_s": 0.0})
    assert source.poses()["cube"].position_m[0] == pytest.approx(0.1)
    source.set_topics({"cube": "/tags/cube"})
    assert source.poses() == {}
    assert "nothing received on /tags/cube" in source.diagnosis("cube")
    assert "no pose topic for 'bin'" in source.diagnosis("bin")


def test_the_frame_rule_and_the_value_checks() -> None:
    from types import SimpleNamespace

    from handteach.devices.ros.agent import pose_refusal

    def msg(frame_id: str, x: float = 0.1, w: float = 1.0) -> SimpleNamespace:
        return SimpleNamespace(header=SimpleNamespace(frame_id=frame_id),
                               pose=SimpleNamespace(position=SimpleNamespace(x=x, y=0.0, z=0.0),
                                                    orientation=SimpleNamespace(x=0.0, y=0.0, z=0.0, w=w)))

    for accepted in ("panda_link0", "/panda_link0", ""):
        assert pose_refusal(msg(accepted), "panda_link0") is None
    assert pose_refusal(msg("world"), "panda_link0")[0] == "frame"   # type: ignore[index]
    assert pose_refusal(msg("", x=math.inf), "panda_link0")[0] == "not_finite"   # type: ignore[index]
    assert pose_refusal(msg("", w=0.0), "panda_link0")[0] == "not_unit_quaternion"   # type: ignore[index]


# -- over a real roscore ---------------------------------------------------------------------------
def test_a_published_pose_arrives_and_goes_stale_when_its_publisher_stops(ros_master, px100_over_ros) -> None:
    device = px100_over_ros
    source = device.object_poses()
    received: list[dict] = []
    forward = source.on_event

    def spy(event: dict) -> None:
        if event.get("ev") == "object_pose":
            received.append(event)
        forward(event)

    source.on_event = spy   # type: ignore[method-assign]
    publisher = _publish(ros_master, [
        {"topic": "/cube/pose", "frame_id": "px100/base_link", "position": [0.17, 0.15, 0.15],
         "quaternion_xyzw": TURNED, "rate_hz": 200.0},
        {"topic": "/destination/pose", "frame_id": "", "position": [0.17, -0.15, 0.0],
         "quaternion_xyzw": [0.0, 0.0, 0.0, 1.0], "rate_hz": 200.0}])
    try:
        took_s = _wait_for(lambda: {"cube", "destination"} <= set(source.poses()), timeout_s=3.0)
        assert took_s < 1.0, f"the first poses took {took_s:.2f} s"
        poses = fresh_poses(source, ["cube", "destination"], max_age_s=0.5)
        cube = poses["cube"]
        np.testing.assert_allclose(cube.position_m, [0.17, 0.15, 0.15])
        np.testing.assert_allclose(cube.quaternion_xyzw, TURNED)
        assert cube.yaw_rad == pytest.approx(YAW_RAD)
        assert cube.source == "ros:/cube/pose"
        assert abs(source.now_s() - cube.stamp_s) < 0.2
        detail = source.detail("cube")
        assert detail is not None and detail.frame_id == "px100/base_link" and detail.header_stamp_s > 0
        # 200 messages a second come in per object; at most 30 a second go through the pipe
        received.clear()
        time.sleep(1.0)
        per_object = {name: sum(e["object"] == name for e in received) for name in ("cube", "destination")}
        assert all(10 <= n <= 32 for n in per_object.values()), per_object
    finally:
        _stop(publisher)
    stopped = source.now_s()
    time.sleep(0.7)
    with pytest.raises(ObjectPoseError, match=r"no pose for 'cube' for 0\.[6-9] s"):
        fresh_poses(source, ["cube"], max_age_s=0.5)
    assert source.now_s() - source.poses()["cube"].stamp_s >= source.now_s() - stopped
    assert source.refused_counts() == {} and source.problems() == {}
    assert device.connected   # the arm's link is untouched


def test_a_pose_in_another_frame_or_with_nan_is_refused_and_counted(ros_master, px100_over_ros,
                                                                   tmp_path: Path) -> None:
    scene_file = tmp_path / "tagged.toml"
    scene_file.write_text(textwrap.dedent("""
        name = "tagged"
        [[objects]]
        name = "marker"
        role = "obstacle"
        size_m = [0.02, 0.02, 0.02]
        position_m = [0.2, 0.0, 0.01]
        ros_pose_topic = "/{robot_name}/marker/pose"
    """))
    source = px100_over_ros.object_poses(load_scene(scene_file))
    assert source.topics["marker"] == "/px100/marker/pose"
    publisher = _publish(ros_master, [
        {"topic": "/cube/pose", "frame_id": "camera_color_optical_frame", "position": [0.1, 0.0, 0.5],
         "quaternion_xyzw": [0, 0, 0, 1]},
        {"topic": "/destination/pose", "frame_id": "px100/base_link", "position": [0.17, float("nan"), 0.0],
         "quaternion_xyzw": [0, 0, 0, 1]},
        {"topic": "/px100/marker/pose", "frame_id": "/px100/base_link", "position": [0.2, 0.0, 0.01],
         "quaternion_xyzw": [0, 0, 0, 0]}])
    try:
        def all_counted() -> bool:
            counts = source.refused_counts()
            return (counts.get("cube", {}).get("frame", 0) >= 5
                    and counts.get("destination", {}).get("not_finite", 0) >= 5
                    and counts.get("marker", {}).get("not_unit_quaternion", 0) >= 5)

        _wait_for(all_counted, timeout_s=4.0)
    finally:
        _stop(publisher)
    assert source.poses() == {}
    counts = source.refused_counts()
    assert set(counts["cube"]) == {"frame"} and set(counts["destination"]) == {"not_finite"}
    assert "frame_id 'camera_color_optical_frame' is not the arm's base frame 'px100/base_link'" in \
        source.diagnosis("cube")
    assert "not finite" in source.diagnosis("destination")
    with pytest.raises(ObjectPoseError, match="no pose for 'cube' from ROS topics"):
        fresh_poses(source, ["cube"], max_age_s=0.5)


def test_a_topic_of_another_type_is_named(ros_master, px100_over_ros) -> None:
    source = px100_over_ros.object_poses()
    publisher = _publish(ros_master, [{"topic": "/cube/pose", "kind": "string"}])
    try:
        _wait_for(lambda: "cube" in source.problems(), timeout_s=3.0)
    finally:
        _stop(publisher)
    expected = "topic /cube/pose carries std_msgs/String, handteach expects geometry_msgs/PoseStamped " \
               "(message type mismatch)"
    assert source.problems() == {"cube": expected}
    assert expected in source.diagnosis("cube")
    assert "cube" not in source.poses()
    assert px100_over_ros.connected   # one bad pose topic does not end the arm's link


def test_a_lost_master_leaves_stale_poses_and_no_crash(ros_master, px100_over_ros) -> None:
    device = px100_over_ros
    source = device.object_poses()
    publisher = _publish(ros_master, [{"topic": "/cube/pose", "frame_id": "", "position": [0.2, 0.0, 0.02],
                                       "quaternion_xyzw": [0, 0, 0, 1]}])
    try:
        _wait_for(lambda: "cube" in source.poses(), timeout_s=3.0)
        ros_master.kill()
        _wait_for(lambda: source.link_error is not None, timeout_s=5.0)
    finally:
        _stop(publisher)
    assert f"lost the ROS master at {ros_master.uri}" in source.link_error
    assert not device.connected
    assert device.object_poses() is source   # asking again after the loss is no crash either
    time.sleep(0.6)
    with pytest.raises(ObjectPoseError, match="no pose for 'cube' for"):
        fresh_poses(source, ["cube"], max_age_s=0.5)
    assert "lost the ROS master" in source.diagnosis("cube")
