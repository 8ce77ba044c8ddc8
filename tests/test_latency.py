"""Per-stage latency: every command of the live loop on a real video carries its stage
durations, a recording keeps them per step in the file, and the rolling window's p50/p99
match numpy's on random samples. The GUI's strip chart shows the same figures."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from handteach.teach.latency import STAGES, LatencyWindow, stage_latencies


@pytest.mark.parametrize("seed", range(5))
def test_window_figures_match_numpy_and_forget_old_samples(seed):
    rng = np.random.default_rng(seed)
    window = LatencyWindow(window_s=10.0)
    times = np.sort(rng.uniform(0, 40, 400))
    values = {name: rng.lognormal(-4, 1, times.size) for name in STAGES}
    for k, t in enumerate(times):
        window.add(t, {name: values[name][k] for name in STAGES})
    kept = times >= times[-1] - 10.0
    figures = window.figures()
    for name in STAGES:
        assert figures[name].samples == int(kept.sum())
        assert figures[name].p50_s == pytest.approx(np.percentile(values[name][kept], 50))
        assert figures[name].p99_s == pytest.approx(np.percentile(values[name][kept], 99))


def test_stage_latencies_add_up():
    rng = np.random.default_rng(4)
    for _ in range(50):
        stamps = np.cumsum(rng.uniform(0, 0.05, 4))
        stages = stage_latencies(*stamps)
        # the stages known when the command leaves; "state" comes when the joints show it
        assert set(stages) == set(STAGES) - {"state"}
        assert sum(stages.values()) == pytest.approx(stamps[-1] - stamps[0])


def test_live_loop_on_real_video_records_stage_latencies(shared_data):
    import cv2

    from handteach.devices.sim import SimDevice
    from handteach.mapping.seed_b import SeedBMapping
    from handteach.robot.profile import load_profile
    from handteach.teach.demonstration import DemoInfo
    from handteach.teach.live import LiveController
    from handteach.teach.machine import TeachMachine
    from handteach.teach.store import DemoLibrary, read_demonstration
    from handteach.tracking.mediapipe_tracker import MediaPipeTracker
    from handteach.tracking.sources import VideoSource

    profile = load_profile("px100")
    library = DemoLibrary()
    device = SimDevice(profile, realtime=True)
    device.connect()
    events = []
    try:
        teach = TeachMachine(lambda: DemoInfo(profile.name, profile.arm_joints, "test", "now"),
                             lambda info, on_error: library.create_writer(info, "latency", on_error=on_error))
        controller = LiveController(device, SeedBMapping(profile=profile))
        controller.add_observer(teach.on_command)
        controller.add_state_observer(teach.on_state_seen)
        controller.add_observer(events.append)
        states = []
        controller.add_state_observer(states.append)
        assert teach.press("R").accepted
        with MediaPipeTracker() as tracker, VideoSource(shared_data / "mediapipe_samples_hand.mp4", paced=False,
                                                        max_frames=60) as source:
            for frame in source:
                # upside down the clip's hanging hand is a raised, teaching hand (as in the playback test)
                frame = dataclasses.replace(frame, image=cv2.rotate(frame.image, cv2.ROTATE_180),
                                            capture_time_s=time.monotonic())
                controller.step(tracker.track(frame))
        controller.hold()
        assert teach.press("R").accepted
        assert teach.wait_recorder_closed(10.0)
    finally:
        device.disconnect()
    assert len(events) >= 10
    for event in events:
        assert set(event.stages_s) == set(STAGES) - {"state"} and min(event.stages_s.values()) >= 0
        assert event.stages_s["landmarks"] > 0          # MediaPipe takes time
        # the stages end where the command was sent
        assert sum(event.stages_s[s] for s in ("landmarks", "mapping", "command")) == pytest.approx(
            event.latency_s, abs=1e-6)
    # every command's last stage: when the joints showed it, or why they never did
    assert sorted(s.seq for s in states) == [e.seq for e in events]
    seen = {s.seq: s.state_s for s in states if s.state_s is not None}
    assert seen and min(seen.values()) > 0
    demo = read_demonstration(teach.last_path)
    assert len(demo.steps) == len(events)
    for step, event in zip(demo.steps, events, strict=True):
        expected = dict(event.stages_s, **({"state": seen[event.seq]} if event.seq in seen else {}))
        assert step.latency_s == pytest.approx(expected, abs=1e-6)
        assert (step.state_unseen is None) == (event.seq in seen)


def test_strip_chart_shows_every_stage(qtbot):
    pytest.importorskip("pytestqt")
    from handteach.gui.latency_chart import LatencyChart

    chart = LatencyChart()
    qtbot.addWidget(chart)
    chart.show()
    rng = np.random.default_rng(9)
    for k in range(200):
        chart.add_sample(k / 30.0, {name: float(rng.uniform(0.001, 0.05)) for name in STAGES})
    text = chart.summary()
    for name in STAGES:
        assert name in text
    figures = chart.window.figures()
    assert f"{figures['landmarks'].p50_s * 1000:.0f}/{figures['landmarks'].p99_s * 1000:.0f} ms" in text
    # the lines are made a few times a second, off the paint: one per stage, in their colours
    qtbot.waitUntil(lambda: len(chart._lines) == len(STAGES), timeout=2000)
    image = chart.grab().toImage()
    assert not image.isNull() and image.width() >= 220
    above_the_caption = int(min(piece.box.top() for piece in chart.caption()))
    colours = {image.pixelColor(x, y).name() for x in range(0, image.width(), 2) for y in range(above_the_caption)}
    assert len(colours) > 4, "no lines drawn"
