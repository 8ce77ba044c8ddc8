"""The threads that may yield (physics, frame capture, 3D drawing) run below the tracker's priority."""

from __future__ import annotations

import os
import sys
import threading
import time

import pytest

from handteach.thread_priority import PHYSICS_NICE, lower_this_threads_priority

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="per-thread nice values are Linux's")


def _nice_of(thread_id: int) -> int:
    stat = open(f"/proc/self/task/{thread_id}/stat").read()
    return int(stat[stat.rindex(")") + 2:].split()[16])   # field 19 of proc(5): nice


def test_a_thread_lowers_only_itself_and_what_it_starts() -> None:
    seen: dict[str, int] = {}

    def child() -> None:
        seen["child"] = _nice_of(threading.get_native_id())

    def lowered() -> None:
        assert lower_this_threads_priority(4)
        seen["self"] = _nice_of(threading.get_native_id())
        worker = threading.Thread(target=child)
        worker.start()
        worker.join()

    base = os.getpriority(os.PRIO_PROCESS, 0)
    thread = threading.Thread(target=lowered)
    thread.start()
    thread.join()
    assert seen == {"self": base + 4, "child": base + 4}
    assert _nice_of(threading.get_native_id()) == base        # the caller's thread is untouched


def test_the_realtime_physics_thread_yields_to_the_tracker() -> None:
    from handteach.devices.sim import SimDevice
    from handteach.robot.profile import load_profile

    base = os.getpriority(os.PRIO_PROCESS, 0)
    device = SimDevice(load_profile("px100"), realtime=True)
    device.connect()
    try:
        thread = device._thread
        assert thread is not None and thread.native_id is not None
        deadline = time.monotonic() + 5.0
        while _nice_of(thread.native_id) != min(base + PHYSICS_NICE, 19) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert _nice_of(thread.native_id) == min(base + PHYSICS_NICE, 19)
        # and it still keeps the sim's clock with the wall's
        start_sim, start_wall = device.sim_time_s, time.monotonic()
        time.sleep(0.5)
        assert device.sim_time_s - start_sim == pytest.approx(time.monotonic() - start_wall, abs=0.1)
    finally:
        device.disconnect()


def _mediapipe_nices() -> list[int]:
    import glob

    nices = []
    for task in glob.glob("/proc/self/task/*"):
        try:
            if open(f"{task}/comm").read().startswith("mediapipe"):
                nices.append(_nice_of(int(task.rsplit("/", 1)[1])))
        except OSError:
            pass   # a thread that just ended
    return nices


@pytest.mark.parametrize("nicer_by", [0, 2])
def test_the_windows_tracker_and_mediapipes_threads_yield_by_what_is_asked(shared_data, nicer_by) -> None:
    """The window's tracker runs just below the GUI thread; MediaPipe's threads start from it and follow."""
    from handteach.tracking.mediapipe_tracker import TrackerThread
    from handteach.tracking.sources import VideoSource

    seen: list[list[int]] = []
    base = os.getpriority(os.PRIO_PROCESS, 0)
    source = VideoSource(shared_data / "mediapipe_samples_hand.mp4", paced=False, size=(320, 180), max_frames=40)
    thread = TrackerThread(source, on_result=lambda _result: seen.append(_mediapipe_nices()),
                           lossless=True, tracker_nicer_by=nicer_by)
    thread.start()
    assert thread.wait(60.0)
    thread.stop()
    assert thread.error is None and thread.stats.tracked == 40
    nices = {n for during in seen for n in during}
    assert nices == {min(base + nicer_by, 19)}, nices


def test_a_tracker_bounds_how_long_its_threads_wait_for_the_interpreter(shared_data) -> None:
    """MediaPipe's results reach Python on its own threads: with a tracker running, no Python thread
    keeps the interpreter lock from them for Python's default 5 ms; a shorter interval set by
    someone else stays."""
    from handteach.thread_priority import INTERPRETER_SWITCH_INTERVAL_S
    from handteach.tracking.mediapipe_tracker import TrackerThread
    from handteach.tracking.sources import VideoSource

    before = sys.getswitchinterval()
    try:
        sys.setswitchinterval(0.005)
        source = VideoSource(shared_data / "mediapipe_samples_hand.mp4", paced=False, size=(320, 180), max_frames=5)
        with TrackerThread(source, lossless=True) as thread:
            assert thread.wait(60.0)
        assert thread.error is None and thread.stats.tracked == 5
        assert sys.getswitchinterval() == pytest.approx(INTERPRETER_SWITCH_INTERVAL_S)
        sys.setswitchinterval(0.0002)
        with TrackerThread(VideoSource(shared_data / "mediapipe_samples_hand.mp4", paced=False, max_frames=1),
                           lossless=True) as thread:
            assert thread.wait(60.0)
        assert sys.getswitchinterval() == pytest.approx(0.0002)
    finally:
        sys.setswitchinterval(before)
