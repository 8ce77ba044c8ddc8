"""Benchmark ``vr``: the VR headset source, with an emulated Quest 3 in headless Chromium.

1. The page live: the emulated headset streams one message per XR frame while its right hand
   sweeps left and right in the activation pose; the server → live loop → simulated PX100 runs
   as ``teleop --source vr`` does → messages per second sustained, and the server-side latency
   from a message's arrival to the arm's command, p50/p99.
2. The server's capacity: a client on this machine sends valid messages as fast as the socket
   takes them → messages per second accepted (the headroom above a headset's 72–120 Hz).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import threading
import time
from typing import Any

import numpy as np

LIVE_S = 8.0
QUICK_LIVE_S = 3.0
SWEEP_PERIOD_S = 1.0              # the hand goes to the other side this often
CAPACITY_MESSAGES = 3000


def _live(duration_s: float) -> dict[str, Any]:
    from handteach.bench.emulated_headset import EmulatedHeadset
    from handteach.runs.vr_teleop import VrTeleopRun

    with VrTeleopRun(port=0) as run, EmulatedHeadset(run.url) as headset:
        headset.set_tracked("left", False)
        headset.set_hand("right", (0.0, 1.2, -0.45))
        headset.wait(1.0)                                   # the arm takes up the hand
        stats = run.source.server.stats
        accepted0, dropped0, t0 = stats.accepted, stats.dropped, time.monotonic()
        page0 = headset.status()["sent"]
        side = 1.0
        while time.monotonic() - t0 < duration_s:
            headset.set_hand("right", (0.12 * side, 1.2, -0.45))
            side = -side
            headset.wait(min(SWEEP_PERIOD_S, max(0.0, duration_s - (time.monotonic() - t0))))
        elapsed = time.monotonic() - t0
        commands = run.log.commands_since(t0)
        # the page goes away mid-motion: how long until the arm is told to hold
        headset.set_hand("right", (0.12 * side, 1.2, -0.45))
        headset.wait(0.2)
        holds_before = len(run.log.hold_times_s)
        t_gone = time.monotonic()
        headset.disconnect()
        headset.wait(0.5)
        holds = [t for t in run.log.hold_times_s[holds_before:] if t >= t_gone]
        latencies_ms = np.array([c.latency_s for c in commands]) * 1000.0
        return {
            "seconds": round(elapsed, 2),
            "page_sent": headset.status()["sent"] - page0,
            "accepted": stats.accepted - accepted0,
            "dropped": stats.dropped - dropped0,
            "messages_per_s": round((stats.accepted - accepted0) / elapsed, 1),
            "commands": len(commands),
            "disconnect_to_hold_ms": round((holds[0] - t_gone) * 1000.0, 1) if holds else None,
            "latency_ms": {"p50": round(float(np.percentile(latencies_ms, 50)), 2) if commands else None,
                           "p99": round(float(np.percentile(latencies_ms, 99)), 2) if commands else None},
        }


def _capacity(count: int) -> dict[str, Any]:
    import aiohttp

    from handteach.tracking.vr_hand_poses import hand_joints_m
    from handteach.tracking.vr_server import VrServer

    joints = hand_joints_m((0.0, 1.2, -0.45)).round(5).tolist()
    texts = [json.dumps({"type": "hands", "seq": i, "t": i / 90.0, "hands": [{"handedness": "right",
                                                                               "joints": joints}]})
             for i in range(count)]
    server = VrServer(0)
    server.start()
    try:
        async def send() -> float:
            async with aiohttp.ClientSession() as session, session.ws_connect(
                    f"http://127.0.0.1:{server.port}/ws") as ws:
                t0 = time.monotonic()
                for text in texts:
                    await ws.send_str(text)
                while server.stats.accepted < count and time.monotonic() - t0 < 60.0:
                    await asyncio.sleep(0.005)
                return time.monotonic() - t0

        result: list[float] = []
        thread = threading.Thread(target=lambda: result.append(asyncio.run(send())))
        thread.start()
        thread.join(90.0)
        elapsed = result[0] if result else float("nan")
        return {"messages": count, "accepted": server.stats.accepted,
                "messages_per_s": round(server.stats.accepted / elapsed, 1)}
    finally:
        server.stop()


def run(args: argparse.Namespace) -> dict[str, Any]:
    from handteach.bench.emulated_headset import HeadsetError

    quick = getattr(args, "quick", False)
    try:
        live = _live(QUICK_LIVE_S if quick else LIVE_S)
    except HeadsetError as exc:      # no chromium or no playwright here: say so, run the rest
        return {"error": str(exc)}
    capacity = _capacity(CAPACITY_MESSAGES // 3 if quick else CAPACITY_MESSAGES)
    return {"live": live, "capacity": capacity, "load_average_1min": round(os.getloadavg()[0], 2)}


def table(result: dict[str, Any]) -> str:
    if "error" in result:
        return f"not measured: {result['error']}"
    live, cap = result["live"], result["capacity"]
    lat = live["latency_ms"]
    rows = [
        ("headset", "emulated Quest 3 (iwer) in headless chromium, right hand sweeping ±0.12 m"),
        ("page → server, sustained", f"{live['messages_per_s']:.1f} messages/s over {live['seconds']} s "
                                     f"({live['page_sent']} sent, {live['accepted']} accepted)"),
        ("  newest-only: skipped", f"{live['dropped']} (a command per message otherwise)"),
        ("arrival→command", f"p50 {lat['p50']} ms, p99 {lat['p99']} ms over {live['commands']} commands"),
        ("page disconnects → arm holds", f"{live['disconnect_to_hold_ms']} ms (goal ≤ 100)"),
        ("server capacity", f"{cap['messages_per_s']:.0f} messages/s ({cap['accepted']}/{cap['messages']} "
                            "from a local client)"),
        ("machine load (1 min)", f"{result['load_average_1min']} on {os.cpu_count()} cores"),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)
