"""The wrist's pose in metres from image + world landmarks (PnP), on crafted and real hands."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from handteach.hand.landmarks import HandObservation, Landmark
from handteach.hand.pose import CameraIntrinsics, HandPoseEstimator, hand_frame


def _observation(world_m: np.ndarray, R: np.ndarray, t: np.ndarray, K: CameraIntrinsics) -> HandObservation:
    points_cam = world_m @ R.T + t
    image = np.column_stack([K.project(points_cam), np.zeros(len(world_m))])
    return HandObservation(image, world_m, "Right", 1.0, 0.0, K.image_size)


def test_intrinsics_from_field_of_view() -> None:
    K = CameraIntrinsics.from_fov((640, 480), 60.0)
    assert K.fx_px == pytest.approx(320.0 / np.tan(np.radians(30.0)))
    assert (K.cx_px, K.cy_px) == (320.0, 240.0)
    # a point on the edge of the field of view projects onto the image's edge
    edge = K.project(np.array([[np.tan(np.radians(30.0)), 0.0, 1.0]]))
    assert edge[0, 0] == pytest.approx(640.0)
    half = K.scaled_to((320, 240))
    assert half.fx_px == pytest.approx(K.fx_px / 2) and half.cx_px == pytest.approx(160.0)
    with pytest.raises(ValueError):
        CameraIntrinsics.from_fov((640, 480), 0.0)
    with pytest.raises(ValueError):
        CameraIntrinsics.from_matrix(np.full((3, 3), np.nan), (640, 480))


def test_recovers_wrist_position_and_orientation(shared_data) -> None:
    """Real hand shapes (the dex-retargeting keypoints), placed in front of the camera with
    known poses and projected: the fit gives the wrist back within 1 mm and 1 degree."""
    keypoints = np.load(shared_data / "dexretargeting_human_joint_right.npy")
    K = CameraIntrinsics.from_fov((1280, 720), 70.0)
    estimator = HandPoseEstimator(K)
    rng = np.random.default_rng(7)
    for frame in range(0, len(keypoints), 31):
        world = keypoints[frame] - keypoints[frame].mean(axis=0)   # MediaPipe: origin mid-hand
        R, _ = cv2.Rodrigues(rng.normal(size=3) * 0.6)
        t = np.array([rng.uniform(-0.15, 0.15), rng.uniform(-0.1, 0.1), rng.uniform(0.35, 0.9)])
        estimator.reset()
        pose = estimator.estimate(_observation(world, R, t, K))
        assert pose is not None
        wrist_true = R @ world[Landmark.WRIST] + t
        assert np.linalg.norm(pose.wrist_cam_m - wrist_true) < 1e-3
        R_true = R @ hand_frame(world)
        angle = np.degrees(np.arccos(np.clip((np.trace(pose.R_hand_to_cam.T @ R_true) - 1) / 2, -1, 1)))
        assert angle < 1.0
        assert pose.reprojection_px < 0.5
        np.testing.assert_allclose(pose.point_cam_m(Landmark.INDEX_TIP), R @ world[Landmark.INDEX_TIP] + t,
                                   atol=1e-3)


def test_tracks_a_moving_hand_with_the_previous_fit_as_guess(shared_data) -> None:
    keypoints = np.load(shared_data / "dexretargeting_human_joint_right.npy")
    K = CameraIntrinsics.from_fov((640, 480))
    estimator = HandPoseEstimator(K)
    errors = []
    for frame in range(0, 200, 2):
        world = keypoints[frame] - keypoints[frame].mean(axis=0)
        R, _ = cv2.Rodrigues(np.array([0.2, 0.3 * np.sin(frame / 30), 0.1]))
        t = np.array([0.05 * np.cos(frame / 20), 0.0, 0.5 + 0.1 * np.sin(frame / 25)])
        pose = estimator.estimate(_observation(world, R, t, K))
        assert pose is not None
        errors.append(np.linalg.norm(pose.wrist_cam_m - (R @ world[Landmark.WRIST] + t)))
    assert max(errors) < 1e-3


def test_refuses_observations_it_cannot_fit() -> None:
    K = CameraIntrinsics.from_fov((640, 480))
    estimator = HandPoseEstimator(K)
    nan = HandObservation(np.full((21, 3), np.nan), np.zeros((21, 3)), "Right", 1.0, 0.0, (640, 480))
    assert estimator.estimate(nan) is None
    collapsed = HandObservation(np.full((21, 3), 100.0), np.zeros((21, 3)), "Right", 1.0, 0.0, (640, 480))
    assert estimator.estimate(collapsed) is None


def test_real_video_hand_coming_towards_the_camera(shared_data) -> None:
    """mediapipe_samples_hand.mp4: an open hand moving towards the camera. The fitted wrist
    depth must fall along the video, with small image residuals."""
    from handteach.tracking.mediapipe_tracker import MediaPipeTracker
    from handteach.tracking.sources import VideoSource

    estimator = HandPoseEstimator()   # default intrinsics from the field of view
    depths, residuals = [], []
    with MediaPipeTracker() as tracker, VideoSource(shared_data / "mediapipe_samples_hand.mp4", paced=False) as src:
        while (frame := src.read()) is not None:
            obs = tracker.track(frame)
            if obs is None:
                continue
            pose = estimator.estimate(obs)
            if pose is not None:
                depths.append(pose.wrist_cam_m[2])
                residuals.append(pose.reprojection_px)
    assert len(depths) > 150
    first, last = np.median(depths[:20]), np.median(depths[-20:])
    assert last < 0.7 * first
    assert np.median(residuals) < 10.0
    assert all(0.05 < d < 3.0 for d in depths)
