"""The Pinocchio models against PyBullet, finite differences, and the real PX100's geometry."""

from __future__ import annotations

import shutil

import numpy as np
import pybullet
import pytest
from pybullet_utils.bullet_client import BulletClient

from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import ProfileError, available_robots, load_profile

ROBOTS = ["px100", "panda"]


def _rotation_angle(R: np.ndarray) -> float:
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


@pytest.mark.parametrize("robot", ROBOTS)
def test_pinocchio_matches_pybullet_on_every_link(robot: str) -> None:
    profile = load_profile(robot)
    model = RobotModel(profile)
    finger_value = profile.gripper.joint_value(profile.gripper.open_width_m)
    client = BulletClient(connection_mode=pybullet.DIRECT)
    try:
        client.setAdditionalSearchPath(str(profile.package_dir))
        body = client.loadURDF(str(profile.urdf_path), useFixedBase=True)
        joints = {client.getJointInfo(body, j)[1].decode(): j for j in range(client.getNumJoints(body))}
        links = {client.getJointInfo(body, j)[12].decode(): j for j in range(client.getNumJoints(body))}
        arm_ids = [joints[name] for name in profile.arm_joints]
        for name in profile.gripper.joints:
            client.resetJointState(body, joints[name], finger_value)
        rng = np.random.default_rng(7)
        worst_m, worst_rad = 0.0, 0.0
        for _ in range(200):
            q = rng.uniform(profile.lower_rad, profile.upper_rad)
            for joint_id, value in zip(arm_ids, q, strict=True):
                client.resetJointState(body, joint_id, value)
            for link, index in links.items():
                pos, quat = client.getLinkState(body, index, computeForwardKinematics=True)[4:6]
                R_pb = np.array(client.getMatrixFromQuaternion(quat)).reshape(3, 3)
                T = model.frame_pose(q, link)
                worst_m = max(worst_m, float(np.linalg.norm(T[:3, 3] - np.array(pos))))
                worst_rad = max(worst_rad, _rotation_angle(T[:3, :3].T @ R_pb))
        assert len(links) >= profile.dof + 2
        assert worst_m <= 1e-6
        assert worst_rad <= 1e-6
    finally:
        client.disconnect()


@pytest.mark.parametrize("robot", ROBOTS)
def test_frame_jacobians_match_finite_differences(robot: str) -> None:
    profile = load_profile(robot)
    model = RobotModel(profile)
    rng = np.random.default_rng(3)
    eps = 1e-6
    for frame in [profile.ee_frame, *model.frame_names()[2:5]]:
        for _ in range(10):
            q = rng.uniform(profile.lower_rad + 0.01, profile.upper_rad - 0.01)
            J = model.frame_jacobian(q, frame)
            T0 = model.frame_pose(q, frame)
            J_fd = np.zeros_like(J)
            for i in range(profile.dof):
                dq = np.zeros(profile.dof)
                dq[i] = eps
                Tp, Tm = model.frame_pose(q + dq, frame), model.frame_pose(q - dq, frame)
                J_fd[:3, i] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * eps)
                # angular velocity from the rotation derivative: skew(w) = dR R^T
                W = (Tp[:3, :3] - Tm[:3, :3]) / (2 * eps) @ T0[:3, :3].T
                J_fd[3:, i] = [W[2, 1], W[0, 2], W[1, 0]]
            assert np.max(np.abs(J - J_fd)) <= 1e-5, frame


def test_px100_matches_the_real_arm_at_zero() -> None:
    model = RobotModel(load_profile("px100"))
    q0 = np.zeros(4)
    np.testing.assert_allclose(model.frame_position(q0, "ee_arm_link"), [0.198, 0.0, 0.1931], atol=1e-9)
    np.testing.assert_allclose(model.frame_position(q0, "fingers_link"), [0.221, 0.0, 0.1931], atol=1e-9)


def test_profiles_carry_the_documented_limits() -> None:
    px100 = load_profile("px100")
    np.testing.assert_allclose(np.degrees(px100.lower_rad[1:]), [-111, -121, -100], atol=1e-6)
    np.testing.assert_allclose(np.degrees(px100.upper_rad[1:]), [107, 92, 123], atol=1e-6)
    np.testing.assert_allclose(px100.sleep_rad, [0, -1.88, 1.5, 0.8])
    panda = load_profile("panda")
    np.testing.assert_allclose(panda.upper_rad, [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
    np.testing.assert_allclose(panda.lower_rad, [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
    assert panda.urdf_path.is_file() and "pybullet_data" in str(panda.urdf_path)


def test_a_third_arm_is_a_folder(tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Copying an arm's folder under a new name is all it takes: no code knows robots by name."""
    robots = tmp_path / "robots"
    shutil.copytree(load_profile("px100").folder, robots / "px100_mk2")
    text = (robots / "px100_mk2" / "profile.toml").read_text().replace('name = "px100"', 'name = "px100_mk2"')
    (robots / "px100_mk2" / "profile.toml").write_text(text)
    monkeypatch.setenv("HANDTEACH_ROBOTS_DIR", str(robots))
    assert available_robots() == ["px100_mk2"]
    profile = load_profile("px100_mk2")
    assert profile.name == "px100_mk2"
    from handteach.devices.sim import SimDevice

    with SimDevice(profile, scene="table") as device:
        report = device.move_to(profile.home_rad, 1.0)
        assert report.sent
        assert np.max(np.abs(device.state().q_rad - profile.home_rad)) < 1e-3


def test_inconsistent_profile_is_refused(tmp_path) -> None:
    folder = tmp_path / "broken"
    shutil.copytree(load_profile("px100").folder, folder)
    text = (folder / "profile.toml").read_text().replace("sleep_rad = [0.0, -1.88", "sleep_rad = [0.0, -2.5")
    (folder / "profile.toml").write_text(text)
    with pytest.raises(ProfileError, match="sleep pose"):
        load_profile(folder / "profile.toml")
    with pytest.raises(ProfileError, match="no robot profile"):
        load_profile("no_such_arm")


@pytest.mark.parametrize(("old", "new", "message"), [
    ("lower_rad = [-3.141592653589793,", "lower_rad = [nan,", "finite"),
    ("velocity_rad_s = [3.141592653589793,", "velocity_rad_s = [0.0,", "positive"),
    ('ee_frame = "ee_gripper_link"', "", "missing entry 'ee_frame'"),
    ("[arm]", "[arm", "not a valid robot profile"),
])
def test_a_damaged_profile_is_a_clear_error(tmp_path, old: str, new: str, message: str) -> None:
    folder = tmp_path / "damaged"
    shutil.copytree(load_profile("px100").folder, folder)
    text = (folder / "profile.toml").read_text()
    assert old in text
    (folder / "profile.toml").write_text(text.replace(old, new, 1))
    with pytest.raises(ProfileError, match=message):
        load_profile(folder / "profile.toml")


def test_a_scene_with_a_malformed_box_is_refused(tmp_path) -> None:
    from handteach.robot.scene import load_scene

    good = load_scene("seed_b")
    assert good.get("cube").size_m == (0.04, 0.04, 0.04) and good.target is not None
    bad = tmp_path / "bad.toml"
    bad.write_text('[[objects]]\nname = "box"\nrole = "obstacle"\nsize_m = [0.1, 0.1]\nposition_m = [0, 0, 0]\n')
    with pytest.raises(ValueError, match="three finite numbers in size_m"):
        load_scene(bad)
