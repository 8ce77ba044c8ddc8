"""The VR page in headless Chromium with an emulated Quest 3 (iwer) drives the simulated arm.

One browser and one pipeline (page → server → live loop → PyBullet PX100) for the module; each
test puts the emulated hand somewhere and watches the arm.
"""

from __future__ import annotations

import asyncio
import json
import threading
import time

import numpy as np
import pytest

from handteach.bench.emulated_headset import EmulatedHeadset
from handteach.hand.features import compute_features
from handteach.hand.webxr import hand_observation
from handteach.mapping.seed_b import SeedBMapping
from handteach.runs.vr_teleop import VrTeleopRun
from handteach.tracking.vr_hand_poses import hand_joints_m, hand_offsets_m
from handteach.tracking.vr_protocol import MAX_MESSAGE_BYTES

RNG = np.random.default_rng(1313)
HOME = (0.0, 1.2, -0.45)          # palm centre in local-floor [m]: in the middle of the virtual camera's view


@pytest.fixture(scope="module")
def rig(chromium_path):
    run = VrTeleopRun(port=0)
    run.start()
    headset = EmulatedHeadset(run.url, chromium_path)
    try:
        headset.start()
        headset.set_tracked("left", False)
        headset.set_hand("right", HOME, activation=0.0)     # a fist: the arm does not follow yet
        yield run, headset
    finally:
        headset.close()
        run.stop()


def settle(headset: EmulatedHeadset, run: VrTeleopRun, seconds: float = 1.5) -> np.ndarray:
    headset.wait(seconds)
    return run.q_rad()


def settle_on(headset: EmulatedHeadset, run: VrTeleopRun, want: np.ndarray, tolerance_rad: float,
              seconds: float = 2.0, limit_s: float = 10.0) -> np.ndarray:
    """The arm's joints once they are within tolerance of ``want`` (or after ``limit_s``): a busy
    machine slows the page's frames and the physics, never where the arm ends up."""
    q = settle(headset, run, seconds)
    deadline = time.monotonic() + limit_s
    while np.abs(q - want).max() >= tolerance_rad and time.monotonic() < deadline:
        q = settle(headset, run, 0.5)
    return q


def gripper_settles(run: VrTeleopRun, width_m: float, limit_s: float = 8.0) -> float:
    deadline = time.monotonic() + limit_s
    while abs(run.gripper_width_m() - width_m) > 0.004 and time.monotonic() < deadline:
        time.sleep(0.1)
    return run.gripper_width_m()


def expected_q(palm_center, pinch=0.0) -> np.ndarray:
    """What Seed B makes of this hand: the joint targets the arm must reach."""
    obs = hand_observation(hand_joints_m(palm_center, pinch=pinch), "right", 0.0)
    return SeedBMapping().joints_for_features(compute_features(obs))


def test_the_page_streams_both_hands_as_the_emulator_shows_them(rig):
    run, headset = rig
    status = headset.status()
    assert status["sessionMode"] == "immersive-vr" and status["connected"]
    before = run.source.server.stats.accepted
    headset.wait(1.0)
    rate = run.source.server.stats.accepted - before
    assert rate >= 30                         # messages per second from the XR frame loop
    # the right hand's joints arrive where the emulator was told to put them (mirroring undone)
    centre = (0.05, 1.25, -0.4)
    headset.set_hand("right", centre, pinch=0.3)
    headset.set_tracked("left", True)
    headset.set_hand("left", (-0.1, 1.1, -0.35), pinch=0.7)
    headset.wait(0.3)
    delivery = None
    for _ in range(20):
        delivery = run.source.server.take(1.0)
        if delivery is not None and delivery.message is not None and len(delivery.message.hands) == 2:
            break
    assert delivery is not None and delivery.message is not None
    right, left = delivery.message.hand("right"), delivery.message.hand("left")
    assert right is not None and left is not None
    assert np.allclose(right.joints_m, hand_offsets_m(0.3) + centre, atol=1e-4)
    assert np.allclose(left.joints_m, hand_offsets_m(0.7) + (-0.1, 1.1, -0.35), atol=1e-4)
    headset.set_tracked("left", False)
    headset.set_hand("right", HOME, activation=0.0)
    headset.wait(0.3)


def test_hand_moved_right_turns_the_waist_as_the_camera_path_does_and_a_pinch_closes(rig):
    run, headset = rig
    commands_before = len(run.log.commands)
    for x in (-0.12, 0.12, float(RNG.uniform(-0.1, 0.1))):
        target = (x, float(RNG.uniform(1.12, 1.28)), float(RNG.uniform(-0.5, -0.4)))
        headset.set_hand("right", target)
        want = expected_q(target)
        q = settle_on(headset, run, want, 0.08)
        assert np.abs(q - want).max() < 0.08, (target, q, want)
        if x == 0.12:
            q_right = q
        elif x == -0.12:
            q_left = q
    assert len(run.log.commands) > commands_before + 60
    # a hand further right turns the waist to negative angles, as Seed B turns it for a camera
    # hand further right in the image
    assert q_right[0] < q_left[0] - 0.5
    profile = run.profile
    assert run.gripper_width_m() > profile.gripper.closed_width_m + 0.005
    headset.set_hand("right", HOME, pinch=1.0)
    headset.wait(1.5)
    assert gripper_settles(run, profile.gripper.closed_width_m) == pytest.approx(profile.gripper.closed_width_m,
                                                                                abs=0.004)
    headset.set_hand("right", HOME, pinch=0.0)
    headset.wait(1.5)
    assert gripper_settles(run, profile.gripper.open_width_m) == pytest.approx(profile.gripper.open_width_m,
                                                                              abs=0.004)


def test_hostile_messages_are_counted_while_valid_frames_keep_flowing(rig):
    run, headset = rig
    headset.set_hand("right", HOME)
    headset.wait(0.5)
    stats = run.source.server.stats
    invalid0, accepted0, commands0 = stats.invalid, stats.accepted, len(run.log.commands)
    good = json.loads(json.dumps({"type": "hands", "seq": 1, "t": 0.0, "hands": [
        {"handedness": "right", "joints": hand_joints_m(HOME).tolist()}]}))
    hostile = [
        "{not json", json.dumps({**good, "hands": [{"handedness": "right", "joints": [[0, 0, 0]] * 21}]}),
        json.dumps(good).replace(str(good["hands"][0]["joints"][4][0]), "NaN", 1),
        json.dumps({**good, "hands": [{"handedness": "right", "joints": [[1e9, 0, 0]] * 25}]}),
        "z" * (2 * MAX_MESSAGE_BYTES), json.dumps({**good, "type": "exec"}), "null", "[]",
    ]
    # from the page's own connection: the page goes on streaming on it afterwards
    for text in hostile:
        headset.send_raw(text)
    # and a flood from a second, hostile client beside the page
    flood = [RNG.choice(hostile) for _ in range(300)]

    async def attacker() -> None:
        import aiohttp

        async with aiohttp.ClientSession() as session, session.ws_connect(
                f"http://127.0.0.1:{run.source.server.port}/ws") as ws:
            for text in flood:
                await ws.send_str(str(text))
            await asyncio.sleep(0.3)

    # its own thread: Playwright's loop runs in this one
    thread = threading.Thread(target=lambda: asyncio.run(attacker()))
    thread.start()
    while thread.is_alive():
        headset.wait(0.1)
    headset.wait(1.0)
    assert stats.invalid - invalid0 == len(hostile) + len(flood)
    assert stats.accepted - accepted0 >= 40            # ~1.5 s of the page's frames still arrived
    assert len(run.log.commands) - commands0 >= 20     # and kept the arm under control
    assert headset.status()["connects"] == 1           # the page's connection was never dropped
    # the arm is still where the hand says, within its limits
    q = run.q_rad()
    assert np.abs(q - expected_q(HOME)).max() < 0.08
    lo, hi = run.profile.lower_rad, run.profile.upper_rad
    assert np.all(q >= lo - 1e-3) and np.all(q <= hi + 1e-3)


def test_disconnect_holds_within_100_ms_and_reconnect_resumes_without_a_jump(rig):
    run, headset = rig
    headset.set_hand("right", (-0.12, 1.2, -0.45))
    headset.wait(1.5)
    headset.set_hand("right", (0.15, 1.2, -0.45))     # a long sweep of the waist
    headset.wait(0.25)
    moving = run.q_rad()
    holds_before = len(run.log.hold_times_s)
    t_disconnect = time.monotonic()
    headset.disconnect()
    headset.wait(0.6)
    holds = [t for t in run.log.hold_times_s[holds_before:] if t >= t_disconnect]
    assert holds, "the arm was not held after the page disconnected"
    assert holds[0] - t_disconnect < 0.1
    assert not run.log.commands_since(holds[0] + 0.001)       # nothing commanded after the hold
    held = run.q_rad()
    assert abs(held[0] - moving[0]) < 1.0                     # it stopped on the way, not at the target
    headset.wait(0.5)
    assert np.abs(run.q_rad() - held).max() < 0.03            # and stays there
    # the hand moves while the page is away; on reconnect the arm goes there at its rate limit
    headset.set_hand("right", (-0.15, 1.25, -0.45))
    t_resume = time.monotonic()
    headset.resume()
    headset.wait(2.5)
    after = run.log.commands_since(t_resume)
    assert len(after) > 20
    steps = np.diff(np.array([held] + [c.q_rad for c in after]), axis=0)
    max_step = run.profile.velocity_rad_s * 0.1 + 1e-6       # the live loop's limit for the longest frame gap
    assert np.all(np.abs(steps) <= max_step)
    assert np.abs(run.q_rad() - expected_q((-0.15, 1.25, -0.45))).max() < 0.1


def test_passthrough_ar_session_streams_too(rig):
    run, headset = rig
    page = headset.page.context.new_page()
    try:
        page.goto(run.url + "?emulate=1&mode=immersive-ar")
        page.wait_for_function("window.handteachPage && window.handteachPage.sent > 10", timeout=20000)
        status = json.loads(page.evaluate("JSON.stringify(window.handteachPage)"))
        assert status["sessionMode"] == "immersive-ar" and status["error"] is None
        assert status["framesWithHands"] > 0
        assert page.evaluate("!document.getElementById('enter-ar').hidden")   # offered where supported
    finally:
        page.close()
