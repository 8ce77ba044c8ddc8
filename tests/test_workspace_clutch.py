"""Camera → workspace transform: the fit and its refusals, and the clutch that never jumps."""

from __future__ import annotations

import numpy as np
import pytest

from handteach.hand.features import compute_features
from handteach.hand.landmarks import HandObservation
from handteach.hand.pose import CameraIntrinsics, hand_frame
from handteach.mapping.cartesian import CartesianMapping
from handteach.mapping.workspace import CalibrationError, Clutch, WorkspaceTransform, fit_similarity
from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import load_profile

K = CameraIntrinsics.from_fov((640, 480))
# hand held up in front of the camera, palm towards it: fingers up in the image (the
# activation pose), or down (released)
R_FINGERS_UP = np.column_stack([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
R_FINGERS_DOWN = np.column_stack([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return Q * np.sign(np.linalg.det(Q))


class SyntheticHand:
    """A real hand shape placed at a wrist position and orientation in the camera frame."""

    def __init__(self, keypoints_m: np.ndarray) -> None:
        self.world = keypoints_m - keypoints_m.mean(axis=0)
        self.R_hand_in_world = hand_frame(self.world)
        self.t = 0.0

    def observe(self, wrist_cam_m: np.ndarray, R_hand_to_cam: np.ndarray) -> HandObservation:
        R = R_hand_to_cam @ self.R_hand_in_world.T
        t = wrist_cam_m - R @ self.world[0]
        points = self.world @ R.T + t
        self.t += 1.0 / 30.0
        return HandObservation(np.column_stack([K.project(points), np.zeros(21)]), self.world, "Right", 1.0,
                               self.t, K.image_size)


@pytest.fixture(scope="module")
def hand(shared_data) -> SyntheticHand:
    keypoints = np.load(shared_data / "dexretargeting_human_joint_right.npy")
    return SyntheticHand(keypoints[0])


# -- the fit ------------------------------------------------------------------------------
def test_fit_recovers_a_similarity_with_residuals_per_point() -> None:
    rng = np.random.default_rng(1)
    truth = WorkspaceTransform(_random_rotation(rng), np.array([0.3, -0.1, 0.25]), 0.7)
    P = rng.uniform(-0.2, 0.2, (8, 3)) + [0, 0, 0.6]
    Q = truth.apply(P)
    fit = fit_similarity(P, Q)
    np.testing.assert_allclose(fit.transform.R_cam_to_base, truth.R_cam_to_base, atol=1e-9)
    np.testing.assert_allclose(fit.transform.t_base_m, truth.t_base_m, atol=1e-9)
    assert fit.transform.scale == pytest.approx(0.7)
    assert fit.residuals_m.shape == (8,) and fit.rms_m < 1e-9
    # one bad point shows up in its own residual
    Q_bad = Q.copy()
    Q_bad[3] += [0.05, 0, 0]
    bad = fit_similarity(P, Q_bad)
    assert int(np.argmax(bad.residuals_m)) == 3
    restored = WorkspaceTransform.from_dict(fit.transform.to_dict())
    np.testing.assert_allclose(restored.apply(P), Q, atol=1e-9)


@pytest.mark.parametrize(("points", "message"), [
    (np.array([[0, 0, 0.5], [0.1, 0, 0.5]]), "at least 3"),
    (np.array([[0, 0, 0.5], [0.001, 0, 0.5], [0, 0.002, 0.5], [0.001, 0.001, 0.5]]), "apart"),
    (np.array([[0, 0, 0.5], [0.1, 0, 0.5], [0.2, 0, 0.5], [0.3, 0.0005, 0.5]]), "line"),
    (np.array([[0, 0, 0.5], [0.1, 0, 0.5], [np.nan, 0.1, 0.5]]), "again"),
])
def test_fit_refuses_degenerate_points_and_says_what_to_do(points: np.ndarray, message: str) -> None:
    with pytest.raises(CalibrationError, match=message):
        fit_similarity(points, points * 0.5 + 0.1)


# -- the clutch ---------------------------------------------------------------------------
def test_clutch_target_is_the_anchor_then_follows_the_motion() -> None:
    T_ee = np.eye(4)
    T_ee[:3, 3] = [0.2, 0.0, 0.1]
    clutch = Clutch(WorkspaceTransform(scale=0.5))
    assert clutch.target(np.zeros(3), np.eye(3)) is None
    p0 = np.array([0.0, 0.0, 0.5])
    clutch.engage(p0, np.eye(3), T_ee)
    np.testing.assert_allclose(clutch.target(p0, np.eye(3)), T_ee, atol=1e-12)
    moved = clutch.target(p0 + [0.1, 0.0, 0.0], np.eye(3))   # 10 cm to the camera's right
    np.testing.assert_allclose(moved[:3, 3], T_ee[:3, 3] + [0.0, -0.05, 0.0], atol=1e-12)
    with pytest.raises(ValueError):
        clutch.engage(np.full(3, np.nan), np.eye(3), T_ee)


@pytest.mark.parametrize("robot", ["px100", "panda"])
def test_disengage_move_20cm_reengage_first_command_is_the_current_pose(robot: str, hand: SyntheticHand) -> None:
    profile = load_profile(robot)
    model = RobotModel(profile)
    mapping = CartesianMapping(profile, None, robot=model)
    q = profile.home_rad.copy()
    mapping.reset(q)
    wrist = np.array([0.0, 0.05, 0.5])
    up = hand.observe(wrist, R_FINGERS_UP)
    assert compute_features(up).active
    command = mapping.map(up, q)
    assert command is not None
    assert np.linalg.norm(model.frame_position(command.q_rad) - model.frame_position(q)) < 1e-3
    # follow the hand 4 cm to the camera's right: the arm goes to its own right (-y)
    for k in range(60):
        obs = hand.observe(wrist + [0.04 * min(1.0, k / 20), 0, 0], R_FINGERS_UP)
        command = mapping.map(obs, q)
        assert command is not None
        q = command.q_rad
    moved = model.frame_position(q) - model.frame_position(profile.home_rad)
    assert moved[1] == pytest.approx(-0.04, abs=0.005) and abs(moved[0]) < 0.005
    # release the clutch by gesture (fingers down) and move the hand 20 cm away
    wrist = wrist + [0.04, 0, 0]
    for k in range(10):
        assert mapping.map(hand.observe(wrist + [0.0, 0.0, 0.02 * k], R_FINGERS_DOWN), q) is None
    far = wrist + [0.2, 0.0, 0.0]
    assert mapping.map(hand.observe(far, R_FINGERS_DOWN), q) is None
    assert not mapping.clutch.engaged
    T_before = model.frame_pose(q)
    command = mapping.map(hand.observe(far, R_FINGERS_UP), q)
    assert command is not None
    assert np.linalg.norm(model.frame_position(command.q_rad) - T_before[:3, 3]) < 1e-3
    # and the same with the GUI's clutch switch
    mapping.clutch_enabled = False
    assert mapping.map(hand.observe(far + [0, 0.2, 0], R_FINGERS_UP), command.q_rad) is None
    mapping.clutch_enabled = True
    again = mapping.map(hand.observe(far + [0, 0.2, 0], R_FINGERS_UP), command.q_rad)
    assert again is not None
    assert np.linalg.norm(model.frame_position(again.q_rad) - model.frame_position(command.q_rad)) < 1e-3


def test_mapping_refuses_invalid_observations(hand: SyntheticHand) -> None:
    profile = load_profile("px100")
    mapping = CartesianMapping(profile)
    mapping.reset(profile.home_rad)
    obs = hand.observe(np.array([0.0, 0.05, 0.5]), R_FINGERS_UP)
    broken = HandObservation(np.full((21, 3), np.nan), obs.world_m, "Right", 1.0, obs.capture_time_s, obs.image_size)
    assert mapping.map(broken, profile.home_rad) is None
    assert mapping.map(obs, np.full(profile.dof, np.nan)) is None
    command = mapping.map(obs, profile.home_rad)
    assert command is not None and profile.within_limits(command.q_rad)


def test_gripper_follows_the_pinch() -> None:
    from handteach.mapping.pinch import PinchConfig, PinchGripper

    config = PinchConfig(closed_pinch_m=0.02, open_pinch_m=0.09, close_below_m=0.035, open_above_m=0.05)
    # the PX100: open/closed with hysteresis; jitter around one threshold does not chatter
    binary = PinchGripper(load_profile("px100").gripper, continuous=False, config=config)
    states = [binary.update(p)[0] for p in (0.08, 0.04, 0.034, 0.04, 0.045, 0.049, 0.051, 0.04, float("nan"))]
    assert states == [False, False, True, True, True, True, False, False, False]
    assert binary.update(0.01) == (True, binary.gripper.closed_width_m)
    assert binary.update(float("nan"))[0] is True          # a lost pinch keeps the last state
    # the Panda: the width follows the pinch continuously within the gripper's range
    panda = load_profile("panda").gripper
    continuous = PinchGripper(panda, continuous=True, config=config)
    pinches = np.linspace(0.0, 0.12, 25)
    widths = [continuous.update(p)[1] for p in pinches]
    assert np.all(np.diff(widths) >= 0)
    assert widths[0] == panda.closed_width_m and widths[-1] == panda.open_width_m
    assert continuous.update(0.055)[1] == pytest.approx(0.5 * (panda.open_width_m + panda.closed_width_m))


def test_live_loop_drives_the_simulated_arm_through_the_cartesian_mapping(hand: SyntheticHand) -> None:
    """The Cartesian mapping in the live loop, beside which the joint mapping also plugs in:
    the simulated PX100 follows the hand 5 cm to its right, holds when the clutch opens, and
    resumes from where it stands when it closes again far away."""
    from handteach.devices.sim import SimDevice
    from handteach.teach.live import LiveController

    profile = load_profile("px100")
    model = RobotModel(profile)
    sim = SimDevice(profile, "seed_b")
    sim.connect()
    try:
        sim.set_joint_positions_now(profile.home_rad)
        mapping = CartesianMapping(profile, sim.scene, robot=model)
        now = [0.0]
        controller = LiveController(sim, mapping, clock=lambda: now[0])
        start = model.frame_position(sim.state().q_rad)
        wrist = np.array([0.0, 0.05, 0.5])

        def frame(position: np.ndarray, R: np.ndarray) -> str:
            obs = hand.observe(position, R)
            now[0] = obs.capture_time_s
            result = controller.step(obs)
            sim.advance(1.0 / 30.0)
            return result.status

        statuses = [frame(wrist + [0.05 * min(1.0, k / 30), 0, 0], R_FINGERS_UP) for k in range(90)]
        assert statuses.count("sent") > 80
        sim.advance(1.0)
        moved = model.frame_position(sim.state().q_rad) - start
        assert moved[1] == pytest.approx(-0.05, abs=0.006) and abs(moved[0]) < 0.006 and abs(moved[2]) < 0.006
        # clutch open (fingers down): nothing is sent; the hand travels 20 cm meanwhile
        for k in range(20):
            assert frame(wrist + [0.05 + 0.01 * k, 0, 0], R_FINGERS_DOWN) != "sent"
        sim.advance(0.5)
        held = model.frame_position(sim.state().q_rad)
        q_before = sim.state().q_rad
        assert frame(wrist + [0.25, 0, 0], R_FINGERS_UP) == "sent"
        sim.advance(0.5)
        assert np.linalg.norm(model.frame_position(sim.state().q_rad) - held) < 0.002
        assert np.max(np.abs(sim.state().q_rad - q_before)) < 0.01
    finally:
        sim.disconnect()
