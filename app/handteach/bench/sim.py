"""Benchmark ``sim``: how the simulated arms follow their commands (both arms, fast clock).

Per arm (see :mod:`handteach.runs.sim_follow` for the measurements):

- reach: random middle-of-range targets, 3 s moves + 0.3 s of settling, in free space and in
  the arm's default scene (only targets whose joint path keeps 1 cm clear of the scene);
  the largest joint error per move, p50 and max over all moves;
- fuzz: fuzzed targets (beyond the limits, huge, NaN/inf, at and just past the limits;
  blocking and not), in free space and in the scene; the furthest any joint was measured
  past its limit after any physics step, overall and with the arm off contact;
- stream: the live loop's 30 Hz stream of small steps (moving time 0.3 s), in free space and
  in the scene (ramps 2 cm clear of it): lag behind the hand [ms] and overshoot past its
  final position [mrad], the worse of the two, and the scene's alone;
- speed: sim time / wall time over the reach moves (and per CPU second: these machines
  are shared, the wall clock also counts other processes).

Keys under ``sim.<robot>``: reach_err_rad_p50, reach_err_rad_max, beyond_limit_rad_max,
beyond_limit_free_rad_max, stream_lag_ms, overshoot_rad, stream_lag_scene_ms,
overshoot_scene_rad, realtime_factor, realtime_factor_cpu, moves, fuzz_steps.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

ROBOTS = ("px100", "panda")
QUICK_FUZZ_MOVES = 40


def _measure_robot(robot: str, quick: bool, seed: int) -> dict[str, Any]:
    from handteach.devices.sim import SimConfig, SimDevice
    from handteach.robot.profile import load_profile
    from handteach.runs.sim_follow import (
        PathChecker,
        StreamResult,
        fuzz_limits,
        limit_excursion_rad,
        middle_of_range,
        reach_errors_rad,
        reachable_targets,
        stream_follow,
    )

    profile = load_profile(robot)
    rng = np.random.default_rng(seed)
    reach_moves = 3 if quick else 12
    fuzz_moves = QUICK_FUZZ_MOVES if quick else 400
    sim_s = wall_s = cpu_s = 0.0
    errors: list[float] = []
    worst = worst_free = 0.0
    fuzz_steps = 0
    streams: dict[str, StreamResult] = {}
    for where in ("free", "scene"):
        config = SimConfig(with_ground=False) if where == "free" else SimConfig()
        scene = "table" if where == "free" else None
        device = SimDevice(profile, scene=scene, config=config)
        device.connect()
        targets = ([middle_of_range(profile, rng) for _ in range(reach_moves)] if where == "free" else
                   reachable_targets(profile, scene, config, device.state().q_rad, reach_moves, rng))
        touched_s = -np.inf

        def off_contact(dev: SimDevice = device) -> None:
            nonlocal touched_s, worst_free
            if dev.client.getContactPoints(dev.robot_id):
                touched_s = dev.sim_time_s
            elif dev.sim_time_s - touched_s > 0.1:
                worst_free = max(worst_free, limit_excursion_rad(profile, dev.state().q_rad))

        # speed over the reach moves alone (nothing but the arm and its scene steps)
        t0_wall, t0_cpu, t0_sim = time.perf_counter(), time.process_time(), device.sim_time_s
        errors.extend(reach_errors_rad(device, targets))
        wall_s += time.perf_counter() - t0_wall
        cpu_s += time.process_time() - t0_cpu
        sim_s += device.sim_time_s - t0_sim
        # the stream before the fuzz: it starts from a pose clear of the scene (the last target)
        checker = None if where == "free" else PathChecker(profile, scene, config)
        streams[where] = stream_follow(device, rng, trials=1 if quick else 4, checker=checker)
        if checker is not None:
            checker.close()
        remove = device.add_step_listener(off_contact)
        fuzz = fuzz_limits(device, rng, fuzz_moves, blocking_share=0.1)
        remove()
        worst, fuzz_steps = max(worst, fuzz.worst_rad), fuzz_steps + fuzz.steps
        device.disconnect()
    err = np.array(errors)
    return {
        "reach_err_rad_p50": float(np.median(err)),
        "reach_err_rad_max": float(np.max(err)),
        "beyond_limit_rad_max": worst,
        "beyond_limit_free_rad_max": worst_free,
        "stream_lag_ms": 1e3 * max(s.lag_s for s in streams.values()),
        "overshoot_rad": max(s.overshoot_rad for s in streams.values()),
        "stream_lag_scene_ms": 1e3 * streams["scene"].lag_s,
        "overshoot_scene_rad": streams["scene"].overshoot_rad,
        "realtime_factor": sim_s / wall_s,
        "realtime_factor_cpu": sim_s / max(cpu_s, 1e-9),
        "moves": int(err.size),
        "fuzz_steps": fuzz_steps,
    }


def run(args: argparse.Namespace) -> dict[str, Any]:
    quick = bool(getattr(args, "quick", False))
    return {robot: _measure_robot(robot, quick, seed=20 + i) for i, robot in enumerate(ROBOTS)}


def table(result: dict[str, Any]) -> str:
    rows = [
        ("reach error p50 [mrad]", "reach_err_rad_p50", 1e3, "{:.4f}"),
        ("reach error max [mrad]", "reach_err_rad_max", 1e3, "{:.4f}"),
        ("fuzz: past a limit, max [mrad]", "beyond_limit_rad_max", 1e3, "{:.2f}"),
        ("  ... off contact [mrad]", "beyond_limit_free_rad_max", 1e3, "{:.2f}"),
        ("stream lag [ms]", "stream_lag_ms", 1.0, "{:.0f}"),
        ("stream overshoot [mrad]", "overshoot_rad", 1e3, "{:.2f}"),
        ("  ... in the scene: lag [ms]", "stream_lag_scene_ms", 1.0, "{:.0f}"),
        ("  ... overshoot [mrad]", "overshoot_scene_rad", 1e3, "{:.2f}"),
        ("sim speed [x real time]", "realtime_factor", 1.0, "{:.1f}"),
        ("  ... per CPU second [x]", "realtime_factor_cpu", 1.0, "{:.1f}"),
        ("reach moves", "moves", 1, "{:d}"),
        ("fuzzed physics steps", "fuzz_steps", 1, "{:d}"),
    ]
    robots = list(result)
    width = max(len(r[0]) for r in rows)
    lines = [f"{'':<{width}}  " + "  ".join(f"{r:>10}" for r in robots)]
    for label, key, scale, fmt in rows:
        cells = []
        for robot in robots:
            value = result[robot][key]
            cells.append(fmt.format(value * scale if scale != 1 else value))
        lines.append(f"{label:<{width}}  " + "  ".join(f"{c:>10}" for c in cells))
    return "\n".join(lines)
