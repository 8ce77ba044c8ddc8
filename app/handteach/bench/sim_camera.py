"""Benchmark ``sim_camera``: the simulated workspace camera at 640x480, for each arm's default scene.

Per arm (its default scene's first camera):

- render: the renderer alone, in this process (draw and read back, one rasteriser thread):
  frames/s of several runs, their median (``render_fps``) and the frame time [ms];
- source: the camera as the application runs it (a child process, 30 Hz, JPEG made there)
  of a realtime simulated arm in this process, in blocks with the camera on and off in turn:
  the frames/s delivered (``camera_fps``), the child's time per frame (drawing + JPEG,
  ``child_frame_ms``), the physics' pace with and without the camera: sim time / wall time
  (``realtime_factor_on/off``) and the 99th percentile of how far the sim's clock falls behind
  the wall's between its steps (``physics_lag_p99_ms_on/off``);
- stress: the same beside a physics loop on the fast clock (``advance`` a 30th of a second at
  a time, as fast as it goes): its steps per second with the camera against without it
  (``fast_slowdown``: 0.1 = 10 % fewer) and the camera's frames/s then (``fast_camera_fps``:
  the camera's process yields the cores, it runs nicer than the physics);
- transport: this process's CPU time per frame [ms] with the JPEG made in the child
  (``parent_cpu_ms_jpeg``) and with raw frames through shared memory compressed here by the
  capture thread (``parent_cpu_ms_shm``), the camera alone at 30 Hz.

The figures depend on what else runs: the load average is printed with them.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from typing import Any

import numpy as np

ROBOTS = ("px100", "panda")


def _render_fps(profile: Any, scene: Any, runs: int, frames: int) -> tuple[list[float], float, int]:
    from handteach.devices.cameras.sim_render import SimSceneRenderer

    rng = np.random.default_rng(0)
    with SimSceneRenderer(profile, scene) as renderer:
        camera = scene.camera()
        renderer.render(camera, profile.home_rad, profile.gripper.open_width_m)   # warm up (shader JIT)
        rates, frame_ms = [], []
        for _ in range(runs):
            poses = [profile.clip(profile.home_rad + rng.uniform(-0.3, 0.3, profile.dof)) for _ in range(frames)]
            started = time.perf_counter()
            for q in poses:
                t0 = time.perf_counter()
                renderer.render(camera, q, profile.gripper.open_width_m)
                frame_ms.append((time.perf_counter() - t0) * 1000.0)
            rates.append(frames / (time.perf_counter() - started))
        return rates, statistics.median(frame_ms), renderer.triangles


def _physics_steps_per_s(device: Any, seconds: float) -> float:
    chunk_s = 1.0 / 30.0
    steps = 0
    started = time.perf_counter()
    while time.perf_counter() - started < seconds:
        device.advance(chunk_s)
        steps += int(round(chunk_s / device.config.timestep_s))
    return steps / (time.perf_counter() - started)


def _wait_for_frames(capture: Any, count: int, step: Any = None) -> None:
    deadline = time.monotonic() + 60.0
    while capture.stats.captured < count and time.monotonic() < deadline:
        if step is None:
            time.sleep(0.02)
        else:
            step()


def _realtime_beside_camera(profile: Any, scene: Any, blocks: int, block_s: float) -> dict[str, Any]:
    """The arm's realtime physics (as the window runs it) with the camera on and off, in turns."""
    from handteach.devices.cameras.capture import CameraCapture
    from handteach.devices.cameras.sim_camera import sim_camera_source
    from handteach.devices.sim import SimDevice

    device = SimDevice(profile, scene=scene, realtime=True)
    device.connect()
    lags_ms: list[float] = []
    origin: list[float] = []

    def listen() -> None:    # after every physics step: how far the sim's clock is behind the wall's
        now = time.perf_counter()
        if not origin:
            origin.extend((now, device.sim_time_s))
        lags_ms.append(((now - origin[0]) - (device.sim_time_s - origin[1])) * 1000.0)

    try:
        targets = [profile.home_rad, profile.clip(profile.home_rad + 0.4)]
        source = sim_camera_source(device, scene, "")
        off: list[tuple[float, float]] = []
        on: list[tuple[float, float]] = []
        delivered: list[float] = []
        for block in range(2 * blocks):
            camera_on = block % 2 == 1
            device.move_to(targets[block % 2], block_s, blocking=False)
            capture = CameraCapture(source, source.camera.name) if camera_on else None
            if capture is not None:
                capture.start()
                _wait_for_frames(capture, 2)
                n0, t0 = capture.stats.captured, time.perf_counter()
            lags_ms.clear()
            origin.clear()
            remove = device.add_step_listener(listen)
            wall0, sim0 = time.perf_counter(), device.sim_time_s
            time.sleep(block_s)
            factor = (device.sim_time_s - sim0) / (time.perf_counter() - wall0)
            remove()
            lag = float(np.percentile(np.array(lags_ms) - min(lags_ms), 99)) if lags_ms else float("nan")
            (on if camera_on else off).append((factor, lag))
            if capture is not None:
                delivered.append((capture.stats.captured - n0) / (time.perf_counter() - t0))
                capture.stop()
        return {
            "camera_fps": round(statistics.median(delivered), 1),
            "child_frame_ms": round(statistics.median(source.render_ms), 1) if source.render_ms else None,
            "realtime_factor_off": round(statistics.median(f for f, _ in off), 3),
            "realtime_factor_on": round(statistics.median(f for f, _ in on), 3),
            "physics_lag_p99_ms_off": round(statistics.median(lag for _, lag in off), 1),
            "physics_lag_p99_ms_on": round(statistics.median(lag for _, lag in on), 1),
            "triangles_child": source.renderer_info.get("triangles"),
        }
    finally:
        device.disconnect()


def _fast_physics_beside_camera(profile: Any, scene: Any, blocks: int, block_s: float) -> dict[str, Any]:
    """A physics loop on the fast clock (as many steps a second as it gets) with the camera on and off."""
    from handteach.devices.cameras.capture import CameraCapture
    from handteach.devices.cameras.sim_camera import sim_camera_source
    from handteach.devices.sim import SimDevice

    device = SimDevice(profile, scene=scene, realtime=False)
    device.connect()
    try:
        targets = [profile.home_rad, profile.clip(profile.home_rad + 0.4)]
        source = sim_camera_source(device, scene, "")
        off, on, delivered = [], [], []
        for block in range(blocks):
            device.move_to(targets[block % 2], block_s, blocking=False)
            off.append(_physics_steps_per_s(device, block_s))
            capture = CameraCapture(source, source.camera.name)
            capture.start()
            try:
                _wait_for_frames(capture, 2, lambda: device.advance(1.0 / 30.0))
                n0, t0 = capture.stats.captured, time.perf_counter()
                on.append(_physics_steps_per_s(device, block_s))
                delivered.append((capture.stats.captured - n0) / (time.perf_counter() - t0))
            finally:
                capture.stop()
        return {
            "fast_camera_fps": round(statistics.median(delivered), 1),
            "fast_steps_per_s_off": round(statistics.median(off)),
            "fast_steps_per_s_on": round(statistics.median(on)),
            "fast_slowdown": round(1.0 - statistics.median(b / a for a, b in zip(off, on, strict=True)), 3),
        }
    finally:
        device.disconnect()


def _parent_cpu_ms(profile: Any, scene: Any, transport: str, seconds: float) -> float:
    from handteach.devices.cameras.capture import CameraCapture
    from handteach.devices.cameras.sim_camera import SimCameraSource

    rng = np.random.default_rng(1)

    def provider() -> tuple[Any, float, dict]:
        return profile.clip(profile.home_rad + rng.uniform(-0.3, 0.3, profile.dof)), 0.03, {}

    capture = CameraCapture(SimCameraSource(profile, scene, "", provider, transport=transport), "bench")
    capture.start()
    try:
        deadline = time.monotonic() + 60.0
        while capture.stats.captured < 2 and time.monotonic() < deadline:
            time.sleep(0.02)
        n0, c0 = capture.stats.captured, time.process_time()
        time.sleep(seconds)
        n1, c1 = capture.stats.captured, time.process_time()
    finally:
        capture.stop()
    return round((c1 - c0) * 1000.0 / max(n1 - n0, 1), 2)


def measure_robot(robot: str, quick: bool = False) -> dict[str, Any]:
    """The sim_camera figures of one arm in its default scene (see the module docstring)."""
    from handteach.robot.profile import load_profile
    from handteach.robot.scene import load_scene

    profile = load_profile(robot)
    scene = load_scene(profile.default_scene)
    camera = scene.camera()
    rates, frame_ms, triangles = _render_fps(profile, scene, runs=3 if quick else 7, frames=15 if quick else 40)
    result: dict[str, Any] = {
        "scene": scene.name, "camera": camera.name, "size_px": [camera.width_px, camera.height_px],
        "triangles": triangles, "render_fps": round(statistics.median(rates), 1),
        "render_fps_runs": [round(r, 1) for r in rates], "render_frame_ms": round(frame_ms, 2),
    }
    blocks, seconds = (1, 1.0) if quick else (3, 2.5)
    result.update(_realtime_beside_camera(profile, scene, blocks, seconds))
    result.update(_fast_physics_beside_camera(profile, scene, blocks, seconds))
    result["parent_cpu_ms_jpeg"] = _parent_cpu_ms(profile, scene, "jpeg", seconds)
    result["parent_cpu_ms_shm"] = _parent_cpu_ms(profile, scene, "shm", seconds)
    return result


def run(options: argparse.Namespace) -> dict[str, Any]:
    quick = bool(getattr(options, "quick", False))
    result: dict[str, Any] = {"raster_threads": os.environ.get("LP_NUM_THREADS", "1")}
    for robot in ROBOTS:
        result[robot] = measure_robot(robot, quick)
    result["load_average_after"] = [round(x, 2) for x in os.getloadavg()] if hasattr(os, "getloadavg") else []
    return result


def table(result: dict[str, Any]) -> str:
    lines = [f"llvmpipe rasteriser threads: {result.get('raster_threads')}; load average after: "
             f"{result.get('load_average_after')}",
             f"{'arm':<7}{'tris':>7}{'render fps':>11}{'frame ms':>9}{'camera fps':>11}{'child ms':>9}"
             f"{'RTF off|on':>13}{'lag p99 ms off|on':>19}{'fast steps/s off→on':>21}{'(fps)':>7}"
             f"{'cpu ms jpeg|shm':>17}"]
    for robot in ROBOTS:
        r = result.get(robot)
        if not r:
            continue
        rtf = f"{r['realtime_factor_off']}|{r['realtime_factor_on']}"
        lag = f"{r['physics_lag_p99_ms_off']}|{r['physics_lag_p99_ms_on']}"
        fast = f"{r['fast_steps_per_s_off']}→{r['fast_steps_per_s_on']} ({-100 * r['fast_slowdown']:+.0f}%)"
        cpu = f"{r['parent_cpu_ms_jpeg']}|{r['parent_cpu_ms_shm']}"
        lines.append(f"{robot:<7}{r['triangles']:>7}{r['render_fps']:>11}{r['render_frame_ms']:>9}"
                     f"{r['camera_fps']:>11}{r['child_frame_ms']!s:>9}{rtf:>13}{lag:>19}{fast:>21}"
                     f"{r['fast_camera_fps']:>7}{cpu:>17}")
    lines.append("render fps: the renderer alone (median of runs); camera fps, child ms: the 30 Hz source of a "
                 "realtime arm; RTF, lag: that arm's physics without|with the camera; fast: a fast-clock physics "
                 "loop's steps/s without→with the camera (and the camera's fps then); cpu: this process's CPU "
                 "per frame")
    return "\n".join(lines)
