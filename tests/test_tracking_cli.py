"""The headless commands: ``handteach track``, ``handteach teleop`` and the tracking benchmark."""

from __future__ import annotations

import argparse
import json

from handteach import cli


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_track_demo_json(capsys):
    code, out, _ = run_cli(capsys, "track", "demo", "--fast", "--json")
    assert code == 0
    result = json.loads(out)
    assert {"frames", "detected", "fps", "latency_ms"} <= result.keys()
    from handteach.tracking.demo_hand import DemoHand, default_demo_script

    act_frames = int(DemoHand(default_demo_script()).duration_s * 30.0)   # the whole act at 30 fps
    assert abs(result["frames"] - act_frames) <= 2
    assert result["detected"] == result["frames"]                  # the demo hand is always in view
    assert result["latency_ms"]["p50"] <= result["latency_ms"]["p99"]


def test_track_real_image(capsys, shared_data):
    code, out, _ = run_cli(capsys, "track", str(shared_data / "mediapipe_samples_thumb_up.jpg"), "--json")
    assert code == 0
    assert json.loads(out)["frames"] == json.loads(out)["detected"] == 1


def test_track_missing_camera_is_a_clear_error(capsys):
    code, _, err = run_cli(capsys, "track", "webcam:57")
    assert code == 2 and "camera 57 could not be opened" in err


def test_teleop_demo_drives_the_simulated_arm(capfd):
    # capfd: what native code (PyBullet) prints on the real stdout must not spoil the JSON
    code, out, _ = run_cli(capfd, "teleop", "--source", "demo", "--device", "sim", "--fast", "--json")
    assert code == 0
    result = json.loads(out)
    assert result["commands"] > 300 and result["dropped"] == 0
    assert result["inactive_frames"] > 0                           # the fist at the start and the end
    assert result["latency_ms"]["p50"] is not None
    # the arm moved away from the sleep pose it starts in (how far depends on the machine's
    # speed: --fast frames come as fast as they are made, the simulated arm runs in real time)
    sleep = [0.0, -1.88, 1.5, 0.8]
    assert max(abs(a - b) for a, b in zip(result["final_q_rad"], sleep, strict=True)) > 0.1


def test_teleop_refuses_an_arm_the_mapping_does_not_fit(capsys):
    code, _, err = run_cli(capsys, "teleop", "--robot", "panda", "--mapping", "joint", "--device", "null")
    assert code == 2 and "4-joint" in err and "--mapping cartesian" in err


def test_teleop_drives_the_panda_through_the_retargeting_qp(capfd):
    # paced like a camera, so the real-time arm has the time to follow
    code, out, _ = run_cli(capfd, "teleop", "--source", "demo", "--robot", "panda", "--device", "sim",
                           "--duration", "7", "--json")
    assert code == 0
    result = json.loads(out)
    assert result["mapping"] == "cartesian" and result["commands"] > 50
    from handteach.robot.profile import load_profile

    panda = load_profile("panda")
    final = result["final_q_rad"]
    assert panda.within_limits(final, tol=1e-3)
    assert max(abs(a - b) for a, b in zip(final, panda.sleep_rad, strict=True)) > 0.05, "the arm followed the hand"


def test_tracking_bench_section_reports_its_keys(shared_data):
    from handteach.bench import tracking

    result = tracking.run(argparse.Namespace(quick=True))
    assert {"mediapipe_fps", "pipeline_fps", "ratio", "latency_ms"} <= result.keys()
    assert result["frames"] == tracking.QUICK_FRAMES == result["detected"]
    assert 0.0 < result["ratio"] <= 1.5
    # the ratio is the median of interleaved pairs' ratios (one pair in a quick run)
    assert len(result["ratio_runs"]) == result["rounds"] == 1
    assert abs(result["ratio"] - result["ratio_runs"][0]) < 1e-3
    assert abs(result["ratio"] - result["pipeline_fps"] / result["mediapipe_fps"]) < 5e-3   # fps are rounded
    paced = result["paced_720p"]
    assert paced["tracked"] + paced["dropped"] + paced["dropped_at_start"] == paced["captured"] == tracking.QUICK_FRAMES
    assert set(result["latency_ms"]) == {"p50", "p99"}
    assert "ratio" in tracking.table(result)
