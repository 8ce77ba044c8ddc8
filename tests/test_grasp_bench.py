"""Grasp stability in PyBullet: a fixed-seed aggressive carry of the tall box drops it with the
GWS constraint off and holds it (slip within 2 mm) with it on; the streamed joint reference
moves with the controller's own acceleration; the command refuses bad options by name."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator

import numpy as np
import pytest

from handteach.cli import main
from handteach.devices.sim import SimConfig, SimDevice
from handteach.mapping.retarget.retargeter import RetargetConfig, Retargeter
from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import load_profile
from handteach.robot.trajectory import QuinticSegment
from handteach.runs.grasp_bench import (
    TALL_BOX,
    GraspBenchConfig,
    GraspPlant,
    held_object_for,
    make_reference,
    run_trial,
)


@pytest.fixture(scope="module")
def bench() -> Iterator[tuple[GraspBenchConfig, GraspPlant, Retargeter]]:
    config = GraspBenchConfig()
    base = load_profile("panda")
    profile = dataclasses.replace(base, gripper=dataclasses.replace(base.gripper, force_n=config.grip_force_n))
    retargeter = Retargeter(RobotModel(profile), None, RetargetConfig(
        collision=False, task_rate_per_s=config.task_rate_per_s, dt_s=config.control_dt_s,
        grasp_margin=config.grasp_margin, grasp_cone_edges=config.cone_edges))
    plant = GraspPlant(profile, TALL_BOX)
    yield config, plant, retargeter
    plant.close()


def test_aggressive_carry_drops_without_the_constraint_and_holds_with_it(
        bench: tuple[GraspBenchConfig, GraspPlant, Retargeter]) -> None:
    config, plant, retargeter = bench
    q_home = plant.profile.home_rad
    breakaway = plant.measure_breakaway(q_home, config.grip_force_n)
    # PyBullet combines the pads' 1.0 with the box's 0.3: mu about 0.3 along the pads
    assert 0.25 < breakaway.mu < 0.35
    assert breakaway.torque_nm > 0.0
    plant.grasp(q_home, config.settle_s)
    held = held_object_for(TALL_BOX, breakaway, plant.held_width_m(), config.grip_force_n)
    # the fingers really closed on the 4 cm box, and it hangs on them
    assert held.contacts[0].position_m[1] - held.contacts[1].position_m[1] == pytest.approx(0.04, abs=0.003)
    assert plant.sim.finger_contacts(TALL_BOX.name) == 2
    reference, duration = make_reference(1.0, np.random.default_rng([config.seed, 9]))
    off = run_trial(plant, retargeter, None, reference, duration, config, 9, 1.0)
    on = run_trial(plant, retargeter, held, reference, duration, config, 9, 1.0)
    assert off.dropped
    assert not on.dropped
    assert on.slip_mm <= 2.0
    assert on.margin_min is not None and on.margin_min >= config.grasp_margin - 1e-3
    # holding on costs tracking: the constrained arm lags the reference more
    assert on.lag_mm_mean > off.lag_mm_mean


def test_a_gentle_carry_holds_either_way(bench: tuple[GraspBenchConfig, GraspPlant, Retargeter]) -> None:
    config, plant, retargeter = bench
    reference, duration = make_reference(0.0, np.random.default_rng([config.seed, 1]))
    trial = run_trial(plant, retargeter, None, reference, duration, config, 1, 0.0)
    assert not trial.dropped
    assert trial.slip_mm < 2.0
    assert trial.lag_mm_mean < 10.0


def test_streamed_segments_move_with_constant_acceleration() -> None:
    rng = np.random.default_rng(4)
    for _ in range(200):
        T = float(rng.uniform(0.002, 0.05))
        p0, v0, v1 = rng.normal(size=(3, 7))
        a = (v1 - v0) / T
        p1 = p0 + 0.5 * (v0 + v1) * T
        segment = QuinticSegment.plan(0.0, p0, v0, a, p1, T, v1=v1, a1=a)
        for t in rng.uniform(0.0, T, size=5):
            p, v, acc = segment.sample(t)
            assert np.allclose(acc, a, rtol=1e-6, atol=1e-6 * np.abs(a).max())
            assert np.allclose(v, v0 + a * t, atol=1e-9 + 1e-9 * np.abs(a).max())
            assert np.allclose(p, p0 + v0 * t + 0.5 * a * t * t, atol=1e-9)


def test_the_simulated_arm_follows_a_streamed_trajectory() -> None:
    profile = load_profile("panda")
    sim = SimDevice(profile, "table", config=SimConfig(start_pose="home"))
    sim.connect()
    try:
        rng = np.random.default_rng(8)
        amplitude = rng.uniform(0.05, 0.2, size=profile.dof)
        omega = rng.uniform(1.0, 4.0, size=profile.dof)
        dt = 1.0 / 60.0
        q_prev = profile.home_rad.copy()
        errors = []
        for k in range(1, 120):
            q = profile.home_rad + amplitude * np.sin(omega * k * dt)
            v = (q - q_prev) / dt
            report = sim.stream_to(q, v, dt)
            assert report.refused_reason is None
            sim.advance(dt)
            # the reference runs half a period behind the samples
            errors.append(np.abs(sim.state().q_rad - (q - 0.5 * dt * v)).max())
            q_prev = q
        assert max(errors) < 0.01
        refused = sim.stream_to(np.full(profile.dof, np.nan), np.zeros(profile.dof), dt)
        assert refused.refused_reason is not None
        refused = sim.stream_to(profile.home_rad, np.full(profile.dof, np.inf), dt)
        assert "velocity" in (refused.refused_reason or "")
    finally:
        sim.disconnect()


@pytest.mark.parametrize(("option", "value", "message"), [
    ("--trials", "0", "--trials"), ("--margin", "1.5", "--margin"), ("--grip-force", "-3", "--grip-force")])
def test_bad_options_are_refused_by_name(option: str, value: str, message: str,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["grasp-bench", option, value]) == 2
    err = capsys.readouterr().err
    assert message in err and value in err
    assert "Traceback" not in err


def test_two_trials_report_every_key(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["grasp-bench", "--trials", "2", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["trials"] == 2
    for arm in ("off", "on"):
        summary = result[arm]
        assert set(summary) >= {"drops", "drop_rate", "slip_mm_max", "lag_mm_mean"}
        assert summary["drop_rate"] == pytest.approx(summary["drops"] / 2)
        assert summary["slip_mm_max"] >= 0.0 and summary["lag_mm_mean"] >= 0.0
    assert result["on"]["drops"] == 0
    assert set(result["breakaway"]) == {"cube", "tall box"}
