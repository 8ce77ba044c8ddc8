"""Frame sources: webcam errors, video files, still images, the demo source."""

from __future__ import annotations

import time

import numpy as np
import pytest

from handteach.hand.features import palm_center_px
from handteach.tracking.sources import (
    DemoSource,
    ImageSource,
    SourceError,
    VideoSource,
    WebcamSource,
    open_source,
)


def test_missing_camera_gives_a_clear_error():
    with pytest.raises(SourceError, match="camera 57 could not be opened"):
        open_source("webcam:57")
    with pytest.raises(SourceError, match="bad camera index"):
        open_source("webcam:front")
    cam = WebcamSource(57)
    with pytest.raises(SourceError, match="not open"):
        cam.read()


def test_missing_or_unreadable_files_give_clear_errors(tmp_path):
    with pytest.raises(SourceError, match="no such file"):
        open_source(str(tmp_path / "nothing.mp4"))
    fake = tmp_path / "broken.mp4"
    fake.write_bytes(b"\x00\x01not a video" * 50)
    with pytest.raises(SourceError, match="cannot read video"):
        open_source(str(fake))
    # FFmpeg would show a text file as a picture of its characters: it is refused first
    notes = tmp_path / "notes.txt"
    notes.write_text("these are notes, not a video\n" * 10)
    with pytest.raises(SourceError, match="notes.txt is a text file, not a video"):
        open_source(str(notes))
    fake_image = tmp_path / "broken.png"
    fake_image.write_bytes(b"\x89PNG\x00 not an image")
    with pytest.raises(SourceError, match="cannot read image"):
        open_source(str(fake_image))


def test_video_frames_in_order_resized_with_capture_times(shared_data):
    source = open_source(str(shared_data / "mediapipe_samples_hand.mp4"), paced=False, size=(320, 180))
    assert isinstance(source, VideoSource) and source.fps == pytest.approx(25.0)
    frames = list(source)
    source.close()
    assert len(frames) == 202
    assert [f.index for f in frames] == list(range(202))
    assert all(f.image.shape == (180, 320, 3) and f.image.dtype == np.uint8 for f in frames)
    times = [f.capture_time_s for f in frames]
    assert all(b >= a for a, b in zip(times, times[1:], strict=False))
    assert not source.is_open


def test_video_can_start_at_any_frame(shared_data):
    path = shared_data / "mediapipe_samples_hand.mp4"
    with VideoSource(path, paced=False, size=(320, 180)) as source:
        every = [f.image for f in source]
    rng = np.random.default_rng(15)
    for start in [0, 201, *rng.integers(1, 201, size=4).tolist()]:
        with VideoSource(path, paced=False, size=(320, 180), start_frame=start, max_frames=3) as source:
            frames = list(source)
        # the same pictures as reading from the first frame on (a seek lands on the frame, not
        # on the keyframe before it), counted from 0 for the piece
        assert [f.index for f in frames] == list(range(min(3, 202 - start)))
        for k, frame in enumerate(frames):
            assert np.array_equal(frame.image, every[start + k]), (start, k)
    with pytest.raises(SourceError, match="has 202 frames: cannot start at frame 202"):
        VideoSource(path, start_frame=202).open()
    with pytest.raises(SourceError, match="start frame must be 0 or more"):
        VideoSource(path, start_frame=-1)


def test_paced_video_delivers_at_its_own_frame_rate(shared_data):
    with VideoSource(shared_data / "mediapipe_samples_hand.mp4", paced=True, max_frames=11) as source:
        frames = list(source)
    assert len(frames) == 11
    span_s = frames[-1].capture_time_s - frames[0].capture_time_s
    assert span_s >= 10 / 25.0 - 0.005         # never faster than the file's 25 fps


def test_still_image_source(shared_data):
    with ImageSource(shared_data / "mediapipe_samples_hand.jpg", repeat=3) as source:
        frames = list(source)
    assert len(frames) == 3 and frames[0].size == (640, 427)
    assert frames[0].observation is None


def test_demo_source_frames_carry_landmarks_and_a_preview():
    with DemoSource(paced=False, fps=30.0) as source:
        first = source.read()
        assert first is not None and first.observation is not None
        assert first.size == (640, 480) and first.observation.image_size == (640, 480)
        assert first.observation.capture_time_s == first.capture_time_s
        # the skeleton is drawn where the landmarks are
        x, y = np.round(first.observation.image_px[0, :2]).astype(int)
        assert first.image[y, x].max() > 150 and first.image[5, 600].max() < 100
        count = 1 + sum(1 for _ in source)
        assert count == int(source.hand.duration_s * 30) + 1
    with DemoSource(paced=False, loop=True, render=False) as looping:
        for _ in range(count + 10):
            assert looping.read() is not None


def test_demo_source_plays_a_given_act_from_its_start_and_directs_it_to_a_place():
    """The Cartesian pick-and-place act of the Panda's default scene, played by the demo source."""
    from handteach.mapping.workspace import WorkspaceTransform
    from handteach.robot.kinematics import RobotModel
    from handteach.robot.profile import load_profile
    from handteach.robot.scene import load_scene
    from handteach.tracking.cartesian_demo_hand import pick_and_place_act

    profile = load_profile("panda")
    act = pick_and_place_act(RobotModel(profile), load_scene(profile.default_scene), profile.sleep_rad,
                             WorkspaceTransform(scale=2.0), time_scale=0.5)
    with DemoSource(paced=False, fps=30.0, act=act) as source:
        frames = [frame for frame in source]
        assert len(frames) == int(act.duration_s * 30) + 1
        for frame in (frames[0], frames[len(frames) // 2]):
            expected_px, _ = act.landmarks_at(frame.index / 30.0)
            np.testing.assert_allclose(frame.observation.image_px, expected_px)
        # drawn like the scripted demo hand: the skeleton where its landmarks are
        x, y = np.round(frames[0].observation.image_px[0, :2]).astype(int)
        assert frames[0].image[y, x].max() > 150
    with DemoSource(paced=False, fps=30.0, act=act) as source:
        for _ in range(60):
            source.read()
        # a calibration prompt sends the hand to a place: it goes there from where it is and holds
        here = act.image_state_at(60 / 30.0)   # the frame the direction comes at
        source.direct((320.0, 240.0), 100.0, move_s=0.5)
        first = source.read().observation
        np.testing.assert_allclose(palm_center_px(first.image_px), here.center_px, atol=1.0)
        for _ in range(30):
            held = source.read().observation
        np.testing.assert_allclose(palm_center_px(held.image_px), (320.0, 240.0), atol=1e-6)
        source.direct(None)   # back to the act's start
        again = source.read()
        np.testing.assert_allclose(again.observation.image_px, frames[0].observation.image_px)


def test_demo_source_switches_acts_from_their_start_and_waits_while_directed():
    """set_act: the new act (made on the reading thread) begins at the next frame; while a
    prompt holds the hand at a place it begins when the hand is sent back to its act."""
    from handteach.tracking.demo_hand import DemoHand, DemoKeyframe

    other = [DemoKeyframe((100.0, 120.0), 90.0, hold_s=1.0), DemoKeyframe((500.0, 300.0), 140.0, hold_s=1.0)]
    sizes: list[tuple[int, int]] = []

    def make_other(size: tuple[int, int]) -> DemoHand:
        sizes.append(size)
        return DemoHand(other, image_size=size)

    with DemoSource(paced=False, fps=30.0, loop=True, render=False) as source:
        for _ in range(20):
            source.read()
        source.set_act(make_other)
        first = source.read().observation
        np.testing.assert_allclose(palm_center_px(first.image_px), (100.0, 120.0), atol=1e-6)
        assert sizes == [(640, 480)]
        source.direct((320.0, 240.0), 100.0)
        source.read()
        source.set_act(None)          # the Seed-B act again, once the prompt lets go
        for _ in range(40):
            held = source.read().observation
        np.testing.assert_allclose(palm_center_px(held.image_px), (320.0, 240.0), atol=1e-6)
        source.direct(None)
        seed_b = DemoHand()
        np.testing.assert_allclose(source.read().observation.image_px, seed_b.landmarks_at(0.0)[0])
        # an act that cannot be made: the source plays its own and says why
        def make_nothing(size: tuple[int, int]) -> DemoHand:
            raise ValueError("no cube")

        source.set_act(make_nothing)
        np.testing.assert_allclose(source.read().observation.image_px, seed_b.landmarks_at(0.0)[0])
        assert source.act_error == "no cube"


def test_paced_demo_source_runs_at_its_fps():
    with DemoSource(paced=True, fps=50.0, render=False) as source:
        t0 = time.monotonic()
        for _ in range(11):
            source.read()
        assert time.monotonic() - t0 >= 10 / 50.0 - 0.005


def test_scale_image_is_an_area_average_where_it_shrinks_and_any_size_it_is_asked(shared_data) -> None:
    import cv2

    from handteach.tracking.sources import scale_image

    capture = cv2.VideoCapture(str(shared_data / "dexretargeting_human_hand.mp4"))
    ok, frame = capture.read()
    capture.release()
    assert ok
    # exactly half (the bench's 640x360) is area averaging itself, to the bit
    half = cv2.resize(frame, (640, 360), interpolation=cv2.INTER_AREA)
    np.testing.assert_array_equal(scale_image(frame, (640, 360)), half)
    rng = np.random.default_rng(5)
    for _ in range(10):
        size = (int(rng.integers(80, 1280)), int(rng.integers(60, 720)))    # any aspect
        scaled = scale_image(frame, size)
        assert scaled.shape == (size[1], size[0], 3) and scaled.dtype == np.uint8
        error = np.abs(scaled.astype(np.int16) - cv2.resize(frame, size, interpolation=cv2.INTER_AREA))
        assert error.mean() < 1.0 and np.percentile(error, 99) < 12, (size, error.mean())
    larger = scale_image(frame, (1600, 900))
    assert larger.shape == (900, 1600, 3)
    assert np.abs(larger.astype(np.int16) - cv2.resize(frame, (1600, 900), interpolation=cv2.INTER_LINEAR)).max() == 0
