"""Hand features, the One Euro filter and the Seed-B joint mapping (synthetic hands)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from handteach.hand.features import HandPresence, compute_features
from handteach.hand.filters import LandmarkFilter, OneEuroConfig, OneEuroFilter
from handteach.hand.landmarks import HandObservation, Landmark
from handteach.mapping.seed_b import SeedBConfig, SeedBMapping
from handteach.robot.profile import load_profile
from handteach.tracking.demo_hand import hand_skeleton_m


def hand(center=(320.0, 240.0), scale_px_per_m=1200.0, pinch=0.0, activation=1.0, size=(640, 480), t=0.0):
    world = hand_skeleton_m(pinch, activation)
    image = world * scale_px_per_m
    image[:, :2] += np.asarray(center)
    return HandObservation(image, world, "Right", 1.0, t, size, 0)


def features_at(center_px, prof_px, size=(640, 480)):
    base = compute_features(hand(center=center_px, size=size))
    return dataclasses.replace(base, center_px=np.asarray(center_px, dtype=float), prof_px=prof_px)


# -- features -----------------------------------------------------------------------------
def test_prof_is_the_3d_distance_wrist_to_middle_mcp():
    obs = hand()
    image = obs.image_px.copy()
    image[Landmark.MIDDLE_MCP] = image[Landmark.WRIST] + [30.0, -40.0, 120.0]
    f = compute_features(dataclasses.replace(obs, image_px=image))
    assert f.prof_px == pytest.approx(130.0)


def test_pinch_ratio_holds_at_any_distance_pixels_do_not():
    near, far = compute_features(hand(scale_px_per_m=2000.0)), compute_features(hand(scale_px_per_m=800.0))
    assert near.pinch_px == pytest.approx(2.5 * far.pinch_px)
    assert near.pinch_ratio == pytest.approx(far.pinch_ratio)
    assert compute_features(hand(pinch=1.0)).pinch_ratio < 0.1 < 0.6 < near.pinch_ratio


def test_activation_pose_needs_a_middle_ring_or_pinky_tip_above_its_mcp():
    assert compute_features(hand(activation=1.0)).active
    fist = hand(activation=0.0)
    assert not compute_features(fist).active
    # only the pinky raised is enough
    image = fist.image_px.copy()
    image[Landmark.PINKY_TIP, 1] = image[Landmark.PINKY_MCP, 1] - 30.0
    assert compute_features(dataclasses.replace(fist, image_px=image)).active
    # the index alone is not part of Seed B's pose
    image = fist.image_px.copy()
    image[Landmark.INDEX_TIP, 1] = image[Landmark.INDEX_MCP, 1] - 30.0
    assert not compute_features(dataclasses.replace(fist, image_px=image)).active


def test_hand_presence_reports_found_and_lost_once():
    p = HandPresence()
    events = [p.update(o, t) for t, o in enumerate([None, hand(), hand(), None, None, hand()])]
    assert events == [None, "found", None, "lost", None, "found"]
    bad = hand()
    bad.image_px[3, 0] = np.nan
    assert p.update(bad, 10.0) == "lost"


# -- the mapping --------------------------------------------------------------------------
def test_mapping_reproduces_the_papers_range_ends():
    m = SeedBMapping()
    q = m.joints_for_features(features_at((0.0, 0.0), 60.0))
    assert q == pytest.approx([np.pi, -1.9, 1.6, 0.0])
    q = m.joints_for_features(features_at((640.0, 480.0), 170.0))
    assert q == pytest.approx([-np.pi, 1.8, -2.1, 0.0])
    q = m.joints_for_features(features_at((320.0, 240.0), 115.0))
    assert q == pytest.approx([0.0, -0.05, -0.25, 0.0])
    # beyond the ranges: held at the ends, never extrapolated
    q = m.joints_for_features(features_at((-50.0, 700.0), 400.0))
    assert q == pytest.approx([np.pi, 1.8, -2.1, 0.0])


def test_ranges_scale_with_the_resolution():
    m = SeedBMapping()
    q = m.joints_for_features(features_at((1280.0, 720.0), 120.0, size=(1280, 720)))
    assert q == pytest.approx([-np.pi, -1.9, -2.1, 0.0])
    assert m.config_for((1280, 720)).pinch_threshold_px == pytest.approx(70.0)
    assert m.config_for((640, 360)).pinch_threshold_px == pytest.approx(35.0)


def test_commands_stay_within_the_arms_limits():
    profile = load_profile("px100")
    wide = SeedBConfig(shoulder_rad=(-3.0, 3.0), elbow_rad=(3.0, -3.0))
    m = SeedBMapping(wide, profile)
    for center, prof in [((0.0, 0.0), 0.0), ((640.0, 480.0), 500.0)]:
        assert profile.within_limits(m.joints_for_features(features_at(center, prof)))


def test_inverse_mapping_round_trips():
    m = SeedBMapping()
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-1.9, 1.8), rng.uniform(-2.1, 1.6), 0.0])
        center, prof = m.features_for_joints(q)
        assert m.joints_for_features(features_at(center, prof)) == pytest.approx(q, abs=1e-9)
    center, prof = m.features_for_joints(np.array([0.0, 1.8, 1.6, 0.7]), (1280, 720))
    assert center == pytest.approx([640.0, 0.0]) and prof == pytest.approx(340.0)


def test_pinch_threshold_has_hysteresis():
    m = SeedBMapping()           # 35 px threshold, opens above 35 * 1.25 = 43.75 px
    base = compute_features(hand())
    states = [m.pinch_closed(dataclasses.replace(base, pinch_px=v)) for v in (50, 34, 38, 42, 43, 45, 40, 36, 34.9)]
    assert states == [False, True, True, True, True, False, False, False, True]


def test_pinch_on_the_normalised_distance_when_configured():
    near = hand(center=(320.0, 300.0), scale_px_per_m=1500.0, pinch=0.7)   # fingers 43 px apart, ratio 0.31
    far = hand(center=(320.0, 300.0), scale_px_per_m=500.0, pinch=0.5)     # fingers 24 px apart, ratio 0.51
    # the paper's pixel threshold depends on the distance to the camera ...
    assert not SeedBMapping().map(near, np.zeros(4)).gripper_closed
    assert SeedBMapping().map(far, np.zeros(4)).gripper_closed
    # ... the normalised one does not
    ratio = SeedBConfig(pinch_threshold_ratio=0.35)
    assert SeedBMapping(ratio).map(near, np.zeros(4)).gripper_closed
    assert not SeedBMapping(ratio).map(far, np.zeros(4)).gripper_closed


def test_mapping_rejects_invalid_and_inactive_hands():
    m = SeedBMapping()
    q = np.zeros(4)
    assert m.map(hand(), q) is not None
    assert m.map(hand(activation=0.0), q) is None
    nan = hand()
    nan.image_px[Landmark.INDEX_TIP, 0] = np.nan
    assert m.map(nan, q) is None
    assert m.map(hand(center=(2000.0, 240.0)), q) is None          # far outside the 640 px image
    inf_world = hand()
    inf_world.world_m[0, 2] = np.inf
    assert m.map(inf_world, q) is None


# -- the filter ---------------------------------------------------------------------------
def test_one_euro_smooths_jitter_of_a_still_hand():
    rng = np.random.default_rng(0)
    f = OneEuroFilter()
    x = 100.0 + rng.normal(0.0, 1.5, size=(300, 21, 3))
    out = np.array([f(x[i], i / 30.0) for i in range(300)])
    assert np.std(out[60:] - 100.0) < 0.5 * np.std(x[60:] - 100.0)


def test_one_euro_follows_a_moving_hand_with_little_lag():
    f = OneEuroFilter()
    speed_px_s = 300.0
    t = np.arange(60) / 30.0
    out = [f(np.array([speed_px_s * ti]), ti) for ti in t]
    lag_px = speed_px_s * t[-1] - out[-1][0]
    assert 0.0 < lag_px < 0.05 * speed_px_s          # under 50 ms behind
    slow = OneEuroFilter(OneEuroConfig(beta=0.0))
    out_slow = [slow(np.array([speed_px_s * ti]), ti) for ti in t]
    assert speed_px_s * t[-1] - out_slow[-1][0] > 2 * lag_px    # the speed term is what cuts the lag


def test_landmark_filter_keeps_timestamps_and_shape_and_resets():
    lf = LandmarkFilter()
    a, b = hand(t=0.0), hand(center=(400.0, 240.0), t=1 / 30)
    out = lf(a)
    assert np.array_equal(out.image_px, a.image_px)
    out_b = lf(b)
    assert out_b.capture_time_s == b.capture_time_s and out_b.image_px.shape == (21, 3)
    assert a.image_px[0, 0] < out_b.image_px[0, 0] < b.image_px[0, 0]
    lf.reset()
    assert np.array_equal(lf(b).image_px, b.image_px)


def test_a_new_calibration_replaces_the_scaled_ranges():
    m = SeedBMapping()
    assert m.config_for((1280, 720)).pinch_threshold_px == pytest.approx(70.0)
    m.config = SeedBConfig(pinch_threshold_px=20.0, prof_px=(40.0, 100.0))
    assert m.config_for((1280, 720)).pinch_threshold_px == pytest.approx(40.0)
    q = m.joints_for_features(features_at((640.0, 360.0), 80.0, size=(1280, 720)))
    assert q[1] == pytest.approx(-1.9)
