"""The VR headset source: WebXR → MediaPipe joints, the virtual camera, the message checks, the
server over real sockets (HTTP and HTTPS) and ``handteach track vr:PORT``."""

from __future__ import annotations

import asyncio
import json
import math
import socket
import ssl
import threading
import time

import numpy as np
import pytest

from handteach.hand.features import compute_features
from handteach.hand.landmarks import Landmark
from handteach.hand.pose import CameraIntrinsics, HandPoseEstimator
from handteach.hand.webxr import (
    MEDIAPIPE_FROM_WEBXR,
    WEBXR_JOINTS,
    VirtualCamera,
    hand_observation,
    webxr_to_mediapipe,
)
from handteach.mapping.seed_b import SeedBMapping
from handteach.teach.demonstration import DemoInfo
from handteach.tracking.demo_hand import DemoHand, DemoKeyframe
from handteach.tracking.sources import SourceError, open_source
from handteach.tracking.vr_certificate import certificate_names, ensure_certificate
from handteach.tracking.vr_hand_poses import hand_joints_m
from handteach.tracking.vr_protocol import MAX_MESSAGE_BYTES, RefusedMessageError, parse_message
from handteach.tracking.vr_server import VrServer
from handteach.tracking.vr_source import VrSource, parse_vr_spec

RNG = np.random.default_rng(13)


def hands_message(seq: int, joints: np.ndarray | None, handedness: str = "right") -> str:
    hands = [] if joints is None else [{"handedness": handedness, "joints": np.asarray(joints).tolist()}]
    return json.dumps({"type": "hands", "seq": seq, "t": seq / 60.0, "hands": hands})


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# -- pure conversion ----------------------------------------------------------------------
def test_joint_names_and_index_map():
    assert len(WEBXR_JOINTS) == 25 and WEBXR_JOINTS[0] == "wrist" and WEBXR_JOINTS[-1] == "pinky-finger-tip"
    joints = RNG.normal(size=(25, 3))
    mp = webxr_to_mediapipe(joints)
    assert mp.shape == (21, 3)
    for k, j in enumerate(MEDIAPIPE_FROM_WEBXR):
        assert np.array_equal(mp[k], joints[j])
    # no metacarpal of a finger is used; every finger's MCP is its phalanx-proximal joint
    used = {WEBXR_JOINTS[j] for j in MEDIAPIPE_FROM_WEBXR}
    assert not any(name.endswith("finger-metacarpal") for name in used)
    assert WEBXR_JOINTS[MEDIAPIPE_FROM_WEBXR[Landmark.INDEX_MCP]] == "index-finger-phalanx-proximal"
    assert WEBXR_JOINTS[MEDIAPIPE_FROM_WEBXR[Landmark.PINKY_TIP]] == "pinky-finger-tip"
    for shape in ((24, 3), (25, 2), (21, 3)):
        with pytest.raises(ValueError, match="25 joints"):
            webxr_to_mediapipe(np.zeros(shape))


def test_virtual_camera_is_a_pinhole_seen_as_a_selfie():
    camera = VirtualCamera()
    for _ in range(200):
        centre = (RNG.uniform(-0.12, 0.12), RNG.uniform(1.1, 1.25), RNG.uniform(-0.55, -0.35))
        obs = hand_observation(hand_joints_m(centre), "right", 1.0, camera)
        assert obs.is_valid() and obs.handedness == "Right"
        depth = centre[2] - camera.position_m[2]
        # the wrist, projected by hand: x to the image's right as the hand goes right, y up as it rises
        wrist = obs.camera_m[Landmark.WRIST]
        assert obs.image_px[0, 0] == pytest.approx(320 + 450 * wrist[0] / wrist[2])
        assert obs.image_px[0, 1] == pytest.approx(240 + 450 * wrist[1] / wrist[2])
        assert wrist[2] == pytest.approx(depth, abs=0.05)
        # world landmarks keep the metric hand: wrist → middle knuckle stays its length
        assert np.linalg.norm(obs.world_m[9] - obs.world_m[0]) == pytest.approx(0.092, abs=0.002)
    near = compute_features(hand_observation(hand_joints_m((0, 1.2, -0.6)), "right", 0.0))
    far = compute_features(hand_observation(hand_joints_m((0, 1.2, -0.2)), "right", 0.0))
    assert near.prof_px > far.prof_px * 1.5          # reaching forward = nearer the camera = bigger
    left = compute_features(hand_observation(hand_joints_m((-0.2, 1.2, -0.4)), "right", 0.0))
    right = compute_features(hand_observation(hand_joints_m((0.2, 1.2, -0.4)), "right", 0.0))
    assert right.center_px[0] > left.center_px[0]
    assert hand_observation(hand_joints_m((0, 1.2, -1.3)), "left", 0.0).is_valid() is False   # behind the lens
    assert hand_observation(hand_joints_m((0, 2.2, -0.4)), "left", 0.0).is_valid() is False   # out of view
    with pytest.raises(ValueError, match="handedness"):
        hand_observation(hand_joints_m((0, 1.2, -0.4)), "Right", 0.0)


def test_vr_hand_drives_seed_b_the_way_the_camera_hand_does():
    """A hand moved right turns the waist the way a camera hand moved right in the image does;
    reaching forward leans the shoulder forward as a hand nearer the camera does; pinch closes."""
    mapping = SeedBMapping()
    waists = []
    for x in np.linspace(-0.25, 0.25, 11):
        f = compute_features(hand_observation(hand_joints_m((x, 1.2, -0.45)), "right", 0.0))
        assert f.active
        waists.append(mapping.joints_for_features(f)[0])
    assert np.all(np.diff(waists) < 0)
    demo = [mapping.joints_for_features(compute_features(
        DemoHand([DemoKeyframe((cx, 240.0), 110.0)]).observation_at(0.1, 0.0)))[0] for cx in (200.0, 440.0)]
    assert np.sign(waists[-1] - waists[0]) == np.sign(demo[1] - demo[0])
    shoulder = [mapping.joints_for_features(compute_features(
        hand_observation(hand_joints_m((0.0, 1.2, z)), "right", 0.0)))[1] for z in (-0.2, -0.6)]
    assert shoulder[1] > shoulder[0]
    pinch = compute_features(hand_observation(hand_joints_m((0.0, 1.2, -0.45), pinch=1.0), "right", 0.0))
    open_ = compute_features(hand_observation(hand_joints_m((0.0, 1.2, -0.45), pinch=0.0), "right", 0.0))
    assert mapping.pinch_closed(pinch) and not SeedBMapping().pinch_closed(open_)
    fist = compute_features(hand_observation(hand_joints_m((0.0, 1.2, -0.45), activation=0.0), "right", 0.0))
    assert not fist.active


def test_cartesian_pose_is_read_not_fitted():
    estimator = HandPoseEstimator(CameraIntrinsics(450.0, 450.0, 320.0, 240.0, (640, 480)))
    for _ in range(30):
        centre = (RNG.uniform(-0.12, 0.12), RNG.uniform(1.1, 1.25), RNG.uniform(-0.55, -0.35))
        obs = hand_observation(hand_joints_m(centre, pinch=RNG.uniform()), "right", 0.0)
        pose = estimator.estimate(obs)
        assert pose is not None and pose.reprojection_px == 0.0
        assert np.allclose(pose.wrist_cam_m, obs.camera_m[Landmark.WRIST])
        assert np.allclose(pose.R_hand_to_cam.T @ pose.R_hand_to_cam, np.eye(3), atol=1e-9)
        # the same landmarks fitted as a camera frame would be (PnP) land on the same wrist
        import dataclasses

        fitted = HandPoseEstimator(estimator.intrinsics).estimate(dataclasses.replace(obs, camera_m=None))
        assert fitted is not None
        assert np.linalg.norm(fitted.wrist_cam_m - pose.wrist_cam_m) < 0.01


# -- messages -------------------------------------------------------------------------------
def random_joints() -> np.ndarray:
    return hand_joints_m((RNG.uniform(-0.4, 0.4), RNG.uniform(0.7, 1.7), RNG.uniform(-0.8, 0.0)),
                         pinch=RNG.uniform(), activation=RNG.uniform())


def test_valid_messages_parse_exactly():
    for seq in range(100):
        hands = [{"handedness": h, "joints": random_joints().tolist()}
                 for h in RNG.permutation(["right", "left"])[: RNG.integers(0, 3)]]
        message = parse_message(json.dumps({"type": "hands", "seq": seq, "t": seq * 0.013, "hands": hands}))
        assert message.seq == seq and len(message.hands) == len(hands)
        for raw, parsed in zip(hands, message.hands, strict=True):
            assert parsed.handedness == raw["handedness"]
            assert np.array_equal(parsed.joints_m, np.asarray(raw["joints"]))


def hostile_messages() -> list[tuple[str | bytes, str]]:
    good = json.loads(hands_message(1, random_joints()))
    joints = good["hands"][0]["joints"]
    out: list[tuple[str | bytes, str]] = [
        ("{not json", "not JSON"), ("[]", "JSON object"), ('"hands"', "JSON object"),
        (json.dumps({**good, "type": "hello"}), "type"), (json.dumps({**good, "seq": -1}), "seq"),
        (json.dumps({**good, "seq": "7"}), "seq"), (json.dumps({**good, "t": None}), "t must"),
        (json.dumps({**good, "hands": {}}), "hands must"),
        (json.dumps({**good, "hands": [good["hands"][0]] * 3}), "hands must"),
        (json.dumps({**good, "hands": [good["hands"][0]] * 2}), "two right"),
        (json.dumps({**good, "hands": [{"handedness": "both", "joints": joints}]}), "handedness"),
        (json.dumps({**good, "hands": [{"handedness": "right", "joints": joints[:24]}]}), "25 joints, got 24"),
        (json.dumps({**good, "hands": [{"handedness": "right", "joints": joints + [[0, 0, 0]]}]}), "got 26"),
        (json.dumps({**good, "hands": [{"handedness": "right", "joints": [j[:2] for j in joints]}]}), "a joint"),
        (json.dumps({**good, "hands": [{"handedness": "right", "joints": [[True, 0, 0]] * 25}]}), "a joint"),
        (hands_message(1, joints).replace(str(joints[3][1]), "NaN", 1), "non-finite"),
        (hands_message(1, joints).replace(str(joints[3][1]), "1e999", 1), "non-finite"),
        (hands_message(1, np.asarray(joints) * 1e6), "beyond"),
        ("x" * (MAX_MESSAGE_BYTES + 1), "bytes"),
        ("[" * 50_000, "not JSON"),            # nesting deeper than the parser goes
        (b"\xff\xfe\x00garbage", "not JSON"),
    ]
    for _ in range(100):   # random corruptions of a good message
        text = hands_message(1, random_joints())
        i = int(RNG.integers(0, len(text)))
        out.append((text[:i] + chr(int(RNG.integers(32, 127))) + text[i + 1:], ""))
        out.append((text[: int(RNG.integers(0, len(text) - 1))], ""))
    return out


def test_hostile_messages_are_refused_with_a_reason_never_a_crash():
    for text, reason in hostile_messages():
        try:
            parse_message(text)
        except RefusedMessageError as exc:
            assert reason in str(exc)
        else:
            assert reason == "", f"accepted: {str(text)[:80]}"      # a corruption that stayed valid


# -- the server over real sockets --------------------------------------------------------------
async def _send_all(port: int, texts: list[str | bytes], pause_s: float = 0.0, before_close=None) -> None:
    import aiohttp

    async with aiohttp.ClientSession() as session, session.ws_connect(f"http://127.0.0.1:{port}/ws") as ws:
        for text in texts:
            if isinstance(text, bytes):
                await ws.send_bytes(text)
            else:
                await ws.send_str(text)
            if pause_s:
                await asyncio.sleep(pause_s)
        await asyncio.sleep(0.2)
        if before_close is not None:
            before_close()


def test_server_counts_refusals_keeps_the_newest_and_reports_the_headset_leaving():
    server = VrServer(0)
    server.start()
    try:
        hostile = [t for t, reason in hostile_messages() if reason]
        texts: list[str | bytes] = []
        for i, bad in enumerate(hostile):
            texts += [bad, hands_message(i, random_joints())]
        texts.append("y" * (4 * MAX_MESSAGE_BYTES))        # oversized but the connection stays
        texts.append(hands_message(10_000, hand_joints_m((0.1, 1.2, -0.4))))
        asyncio.run(_send_all(server.port, texts))
        s = server.stats
        assert s.invalid == len(hostile) + 1
        assert s.accepted == len(hostile) + 1 == s.detected
        # the newest message went first into the slot, then the page left: the reader learns that
        deadline = time.monotonic() + 2.0
        delivery = server.take(2.0)
        while delivery is not None and delivery.message is not None and time.monotonic() < deadline:
            delivery = server.take(2.0)
        assert delivery is not None and delivery.message is None
        assert s.connections == 1 and s.connected == 0
        assert s.dropped >= s.accepted - 1
        # a flood: thousands of messages, one slot; the reader gets the last one
        accepted_before = s.accepted
        flood = [hands_message(i, random_joints() if i % 7 else None) for i in range(3000)]
        newest = []

        def take_when_all_arrived() -> None:
            deadline = time.monotonic() + 20.0
            while s.accepted < accepted_before + 3000 and time.monotonic() < deadline:
                time.sleep(0.05)
            newest.append(server.take(0))

        asyncio.run(_send_all(server.port, flood, before_close=take_when_all_arrived))
        assert s.accepted == accepted_before + 3000
        assert newest[0] is not None and newest[0].message.seq == 2999
    finally:
        server.stop()
    assert not server.running


def test_source_delivers_observations_and_a_lost_hand_when_the_page_goes():
    source = VrSource(0)
    source.open()
    try:
        port = source.server.port
        received = []

        def read() -> None:
            for _ in range(4):
                received.append(source.read())

        reader = threading.Thread(target=read)
        reader.start()
        texts = [hands_message(0, hand_joints_m((0.1, 1.2, -0.4)), "left"),
                 json.dumps({"type": "hands", "seq": 1, "t": 0.1, "hands": [
                     {"handedness": "left", "joints": hand_joints_m((-0.1, 1.2, -0.4)).tolist()},
                     {"handedness": "right", "joints": hand_joints_m((0.2, 1.2, -0.4)).tolist()}]}),
                 hands_message(2, None)]
        asyncio.run(_send_all(port, texts, pause_s=0.1))
        reader.join(5.0)
        assert not reader.is_alive()
        first, both, empty, gone = received
        assert first.tracked and first.observation.handedness == "Left"
        assert both.observation.handedness == "Right"          # the right hand drives when both are seen
        assert both.observation.camera_m[Landmark.WRIST][0] > 0.1
        assert empty.observation is None and gone.observation is None
        assert first.capture_time_s < both.capture_time_s < gone.capture_time_s
        # stop() from another thread wakes a waiting read
        threading.Timer(0.2, source.interrupt).start()
        started = time.monotonic()
        assert source.read() is None and time.monotonic() - started < 2.0
    finally:
        source.close()


def test_bad_specs_and_a_taken_port_are_clear_errors():
    assert parse_vr_spec("vr") == (8765, False)
    assert parse_vr_spec("vr:9001") == (9001, False)
    assert parse_vr_spec("vr:9001:lan") == (9001, True)
    for bad in ("vr:", "vr:abc", "vr:70000", "vr:1:2:3", "vr:-5"):
        with pytest.raises(SourceError, match="vr"):
            parse_vr_spec(bad)
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(SourceError, match=f"127.0.0.1:{port}"):
            open_source(f"vr:{port}")


def test_https_with_a_self_signed_certificate(tmp_path):
    cert, key = ensure_certificate(tmp_path, ["192.168.7.23"])
    assert {"localhost", "127.0.0.1", "192.168.7.23"} <= certificate_names(cert)
    assert oct(key.stat().st_mode & 0o777) == "0o600"
    again, _ = ensure_certificate(tmp_path, ["192.168.7.23"])
    assert again.read_bytes() == cert.read_bytes()                   # kept while it names every address
    moved, _ = ensure_certificate(tmp_path, ["10.1.2.3"])
    assert "10.1.2.3" in certificate_names(moved)                    # a new network: a new certificate
    server = VrServer(0, lan=True, host="127.0.0.1", cert_folder=tmp_path)
    server.start()
    try:
        assert server.url.startswith("https://")
        context = ssl.create_default_context(cafile=str(moved))
        import urllib.request

        with urllib.request.urlopen(f"https://localhost:{server.port}/", context=context, timeout=5) as reply:
            assert b"hands.js" in reply.read()
        with urllib.request.urlopen(f"https://127.0.0.1:{server.port}/hands.js", context=context,
                                    timeout=5) as reply:
            assert b"local-floor" in reply.read()
        # on the network the socket wants the key the URL (and its QR code) carries
        key = server.url.split("?key=", 1)[1]
        assert len(key) >= 16

        async def connect(query: str) -> int:
            import aiohttp

            async with aiohttp.ClientSession() as session:
                try:
                    async with session.ws_connect(f"wss://localhost:{server.port}/ws{query}", ssl=context) as ws:
                        await ws.send_str(hands_message(0, random_joints()))
                        await asyncio.sleep(0.2)
                        return 101
                except aiohttp.WSServerHandshakeError as exc:
                    return exc.status

        assert asyncio.run(connect("")) == 403
        assert asyncio.run(connect("?key=" + key[::-1])) == 403
        assert server.stats.invalid == 2 and server.stats.accepted == 0
        assert asyncio.run(connect("?key=" + key)) == 101
        assert server.stats.accepted == 1
    finally:
        server.stop()


def test_track_vr_json_counts_messages_and_refusals(capsys):
    from handteach import cli

    port = free_port()

    async def headset() -> None:
        import aiohttp

        for _ in range(100):                     # wait for the command's server
            try:
                async with aiohttp.ClientSession() as session, session.ws_connect(
                        f"http://127.0.0.1:{port}/ws") as ws:
                    t0 = time.monotonic()
                    for i in range(90):
                        await ws.send_str(hands_message(i, random_joints() if i % 3 else None))
                        if i % 10 == 0:
                            await ws.send_str(hands_message(i, np.full((25, 3), math.nan)))
                        await asyncio.sleep(max(0.0, t0 + (i + 1) / 60 - time.monotonic()))   # 60 Hz on the clock
                    return
            except aiohttp.ClientConnectionError:
                await asyncio.sleep(0.05)

    sender = threading.Thread(target=lambda: asyncio.run(headset()))
    sender.start()
    code = cli.main(["track", f"vr:{port}", "--duration", "3", "--json"])
    sender.join(10)
    out = capsys.readouterr()
    result = json.loads(out.out)
    assert code == 0
    assert f"http://localhost:{port}/" in out.err
    assert result["frames"] == 90 and result["detected"] == 60 and result["invalid"] == 9
    assert 40 < result["fps"] < 70                 # the 60 Hz the client streamed at, not per run time
    assert result["latency_ms"]["p50"] is not None


def test_recordings_store_their_modality_and_old_files_still_open():
    for source, modality in (("demo", "demo"), ("vr:8765", "vr"), ("webcam:0", "camera"), ("clip.mp4", "camera")):
        info = DemoInfo("px100", ("waist",), "t", "now", source=source)
        assert info.modality == modality
        assert DemoInfo.from_json(json.loads(json.dumps(info.to_json()))).modality == modality
    old = DemoInfo("px100", ("waist",), "t", "now", source="vr:9000").to_json()
    del old["modality"]
    assert DemoInfo.from_json(old).modality == "vr"
    from handteach.teach.demonstration import DemonstrationError

    with pytest.raises(DemonstrationError, match="modality"):
        DemoInfo.from_json({**old, "modality": "telepathy"})


def _stream(port: int, frames: int, joints_for) -> threading.Thread:
    """A client like the page: waits for the server, then sends ``frames`` messages at 60 Hz."""

    async def headset() -> None:
        import aiohttp

        for _ in range(200):
            try:
                async with aiohttp.ClientSession() as session, session.ws_connect(
                        f"http://127.0.0.1:{port}/ws") as ws:
                    for i in range(frames):
                        await ws.send_str(hands_message(i, joints_for(i)))
                        await asyncio.sleep(1 / 60)
                    return
            except aiohttp.ClientConnectionError:
                await asyncio.sleep(0.05)

    thread = threading.Thread(target=lambda: asyncio.run(headset()))
    thread.start()
    return thread


def test_record_from_the_headset_stores_modality_vr(capsys, tmp_path):
    from handteach import cli
    from handteach.teach.store import DemoLibrary

    port = free_port()
    out = tmp_path / "from-vr.mcap"
    # a fist, then the activation pose sweeping right: the arm follows and the steps are recorded
    sender = _stream(port, 150, lambda i: hand_joints_m((-0.1 + 0.002 * i, 1.2, -0.45),
                                                        activation=0.0 if i < 20 else 1.0))
    code = cli.main(["record", "--source", f"vr:{port}", "--duration", "4", "--out", str(out), "--json"])
    sender.join(10)
    summary = json.loads(capsys.readouterr().out)
    assert code == 0, summary
    assert summary["steps"] > 50
    demo = DemoLibrary(tmp_path).load(out)
    assert demo.info.modality == "vr" and demo.info.source == f"vr:{port}"
    waist = demo.q_array()[:, 0]
    assert waist[-1] < waist[0] - 0.3          # the hand went right: the waist turned to negative angles
    assert cli.main(["demos", "--dir", str(tmp_path), "list"]) == 0
    listing = capsys.readouterr().out
    assert "from-vr" in listing and " vr " in listing


def test_a_message_past_the_hard_limit_is_counted_and_the_server_goes_on():
    from handteach.tracking.vr_server import HARD_MESSAGE_LIMIT_BYTES

    server = VrServer(0)
    server.start()
    try:
        asyncio.run(_send_all(server.port, ["w" * (HARD_MESSAGE_LIMIT_BYTES + 10)]))
        deadline = time.monotonic() + 5.0
        while server.stats.invalid < 1 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert server.stats.invalid == 1 and "connection" in server.stats.last_refusal
        asyncio.run(_send_all(server.port, [hands_message(0, random_joints())]))   # a new page is served
        assert server.stats.accepted == 1
    finally:
        server.stop()


def test_teleop_cartesian_from_the_headset_reads_the_wrist_directly(capsys):
    """The Panda through the retargeting QP: the headset's 3D wrist, no pose fit, moves the arm."""
    from handteach import cli

    port = free_port()
    sender = _stream(port, 150, lambda i: hand_joints_m((0.002 * i, 1.2 + 0.001 * i, -0.45),
                                                        activation=0.0 if i < 20 else 1.0))
    code = cli.main(["teleop", "--source", f"vr:{port}", "--robot", "panda", "--mapping", "cartesian",
                     "--duration", "4", "--json"])
    sender.join(10)
    result = json.loads(capsys.readouterr().out)
    assert code == 0, result
    assert result["vr"]["accepted"] == 150 and result["vr"]["invalid"] == 0
    assert result["commands"] > 50
    from handteach.robot.profile import load_profile

    home = np.asarray(load_profile("panda").home_rad)
    assert np.abs(np.asarray(result["final_q_rad"]) - home).max() > 0.02
