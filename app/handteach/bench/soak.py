"""Soak: the window teaching for a shift, and the figures that show a leak or a stall.

The main window runs as an operator uses it, on the simulated PX100: every cycle (a minute)
the demo hand takes the arm, R records ``RECORD_S`` of it, R saves it, L and P replay it in a
loop until the cycle is nearly over, L lets the loop end at its cycle's end. Every
``vr_every``-th cycle is taught from the VR source instead, an emulated headset (headless
Chromium) streaming a hand that sweeps in the activation pose; the demo hand comes back after.

Measured: the application's resident memory (its own process and its simulator's, not the
emulated headset's browser) every few seconds, fitted for its growth after the first quarter
of the run; its threads and open files after every cycle, against those after the first cycle
(the warm-up: what a library starts once on first use stays, and is listed); the GUI thread's
longest stall (a 10 ms precise timer on it, from the arm first following the hand); every
recording read back (whole, its integrity); every replay cycle's outcome; and every error the
window reported (device, control, source) or a thread raised.

Without ``--gui`` the window runs offscreen (no display needed; its 3D view is not drawn);
the recordings go to a folder of their own, never the operator's library.
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

RECORD_S = 10.0
TICK_MS = 10
SAMPLE_S = 5.0                 # resident memory sampled this often
STALL_NOTED_MS = 50.0          # stalls longer than this are listed with what the soak was doing
QT_POOL_THREAD = "Thread (pooled)"
QT_POOL_EXPIRY_S = 40.0        # Qt's pool threads end after 30 s idle
SETTLE_S = 3.0                 # after a cycle, before its threads and files are counted
FOLLOW_LIMIT_S = 60.0          # the hand takes the arm within this (the demo hand's act: ~15 s)
REPLAY_MARGIN_S = 16.0         # the loop is let go this long before the cycle's end: one more cycle
WARMUP_SHARE = 0.25            # the memory growth is fitted after this share of the run
BENCH_MINUTES = (3.0, 2.0)     # the bench section's soak, and with --quick
GOALS = {"rss_growth_mb_per_h": 20.0, "stall_ms_max": 200.0}


@dataclass
class SoakConfig:
    minutes: float
    cycle_s: float = 60.0
    vr_every: int = 4          # every n-th cycle is taught with the emulated headset; 0: never
    show: bool = True          # False: the window runs offscreen

    @property
    def cycles(self) -> int:
        return max(1, int(round(self.minutes * 60.0 / self.cycle_s)))


def _status_kb(pid: int | str, key: str) -> float:
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as handle:
            for line in handle:
                if line.startswith(key + ":"):
                    return float(line.split()[1])
    except OSError:
        pass
    return 0.0


def application_rss_mb() -> float:
    """This process and its simulator child processes (not the emulated headset's browser)."""
    import multiprocessing

    pids: list[int | str] = ["self", *(p.pid for p in multiprocessing.active_children() if p.pid)]
    return sum(_status_kb(pid, "VmRSS") for pid in pids) / 1024.0


def thread_count() -> int:
    return len(os.listdir("/proc/self/task"))


def thread_names() -> list[str]:
    """Every thread of the process by its name (Python's, else the kernel's), for what a count adds."""
    named = {t.native_id: t.name for t in threading.enumerate() if t.native_id is not None}
    names = []
    for task in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{task}/comm", encoding="utf-8") as handle:
                comm = handle.read().strip()
        except OSError:
            continue
        names.append(named.get(int(task), comm))
    return sorted(names)


def open_file_count() -> int:
    return len(os.listdir("/proc/self/fd"))


def open_files() -> list[str]:
    """What each open file descriptor is (a path, a pipe, a socket), for what a count adds."""
    found = []
    for fd in os.listdir("/proc/self/fd"):
        try:
            found.append(os.readlink(f"/proc/self/fd/{fd}"))
        except OSError:
            continue
    return sorted("pipe" if t.startswith("pipe:") else "socket" if t.startswith("socket:") else t for t in found)


def _added(now: list[str], before: list[str]) -> list[str]:
    """What now holds more of than before (a multiset difference)."""
    from collections import Counter

    return sorted((Counter(now) - Counter(before)).elements())


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class SoakLog:
    started_s: float = field(default_factory=time.monotonic)
    rss: list[tuple[float, float]] = field(default_factory=list)        # (s since start, MB)
    errors: list[str] = field(default_factory=list)
    cycles: list[dict[str, Any]] = field(default_factory=list)
    phase: str = "warm-up"                                             # what the soak is doing now
    stalls: list[tuple[float, float, str]] = field(default_factory=list)   # (s, ms, phase) over STALL_NOTED_MS
    recordings: list[Path] = field(default_factory=list)
    replays: int = 0
    replays_ok: int = 0

    def error(self, text: str) -> None:
        self.errors.append(f"{time.monotonic() - self.started_s:7.1f} s  {text}")


class _Sampler(threading.Thread):
    """Resident memory every SAMPLE_S, off the GUI thread."""

    def __init__(self, log: SoakLog) -> None:
        super().__init__(name="soak-sampler", daemon=True)
        self.log = log
        self.halt = threading.Event()

    def run(self) -> None:
        while True:
            self.log.rss.append((time.monotonic() - self.log.started_s, application_rss_mb()))
            if self.halt.wait(SAMPLE_S):
                return


class _Headset(threading.Thread):
    """The emulated headset on a thread of its own (its browser driver is bound to it): a right
    hand shown as a fist, then in the activation pose sweeping slowly left and right."""

    def __init__(self, url: str, log: SoakLog) -> None:
        super().__init__(name="soak-headset", daemon=True)
        self.url = url
        self.log = log
        self.halt = threading.Event()
        self.streaming = threading.Event()

    def run(self) -> None:
        from handteach.bench.emulated_headset import EmulatedHeadset, HeadsetError

        headset = EmulatedHeadset(self.url)
        try:
            headset.start()
            headset.set_tracked("left", False)
            headset.set_hand("right", (0.0, 1.2, -0.45), activation=0.0)   # a fist: live control arms
            headset.wait(1.0)
            self.streaming.set()
            t0 = time.monotonic()
            while not self.halt.is_set():
                x = 0.08 * np.sin(2.0 * np.pi * (time.monotonic() - t0) / 8.0)
                headset.set_hand("right", (float(x), 1.2, -0.45), activation=1.0)
                headset.wait(0.1)
        except HeadsetError as exc:
            self.log.error(f"the emulated headset: {exc}")
        except Exception as exc:   # the page or the browser went away
            self.log.error(f"the emulated headset stopped: {type(exc).__name__}: {exc}")
        finally:
            headset.close()


class _Window:
    """The window and the event loop: waits spin Qt's loop, so the window runs on meanwhile."""

    def __init__(self, window: Any, log: SoakLog) -> None:
        self.window = window
        self.log = log

    def spin(self, seconds: float) -> None:
        from PySide6 import QtCore

        loop = QtCore.QEventLoop()
        QtCore.QTimer.singleShot(max(0, int(seconds * 1000)), loop.quit)
        loop.exec()

    def wait_until(self, condition: Callable[[], bool], limit_s: float, what: str | None) -> bool:
        """Spin until condition(); after limit_s an error (what was waited for), or quietly (None)."""
        deadline = time.monotonic() + limit_s
        while not condition():
            if time.monotonic() > deadline:
                if what is not None:
                    self.log.error(f"{what}: not within {limit_s:.0f} s")
                return False
            self.spin(0.05)
        return True

    @property
    def teach(self) -> Any:
        return self.window.control_worker.live_session.teach


def _cycle(w: _Window, index: int, config: SoakConfig, port: int,
           count: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    from handteach.teach.machine import TeachState

    started = time.monotonic()
    window, log = w.window, w.log
    vr = config.vr_every > 0 and index % config.vr_every == config.vr_every - 1
    headset: _Headset | None = None
    figures: dict[str, Any] = {"cycle": index, "source": "vr" if vr else "demo"}
    try:
        log.phase = f"cycle {index}: the hand taking the arm"
        if vr:
            log.phase = f"cycle {index}: the VR source starting"
            window.start_source(f"vr:{port}")
            headset = _Headset(f"http://localhost:{port}/", log)
            headset.start()
        if not w.wait_until(lambda: window.arm_following, FOLLOW_LIMIT_S, f"cycle {index}: the hand taking the arm"):
            return figures
        teach = w.teach
        before = teach.snapshot().selected
        log.phase = f"cycle {index}: recording"
        window.press_key("r")
        if not w.wait_until(lambda: teach.state is TeachState.RECORDING, 5.0, f"cycle {index}: R starting"):
            return figures
        w.spin(RECORD_S)
        log.phase = f"cycle {index}: saving"
        window.press_key("r")
        if not w.wait_until(lambda: teach.state is TeachState.IDLE and teach.snapshot().selected not in (None, before),
                            30.0, f"cycle {index}: the recording saved"):
            return figures
        if teach.last_path is not None:
            log.recordings.append(Path(teach.last_path))
        figures["recording"] = teach.snapshot().selected
        if not teach.loop:
            window.press_key("l")
        log.phase = f"cycle {index}: replaying"
        window.press_key("p")
        if not w.wait_until(lambda: teach.state is TeachState.PLAYING, 10.0, f"cycle {index}: P starting"):
            return figures
        w.wait_until(lambda: teach.state is not TeachState.PLAYING
                     or time.monotonic() - started >= config.cycle_s - REPLAY_MARGIN_S, config.cycle_s, None)
        if teach.loop:
            window.press_key("l")          # the loop ends at the end of the cycle it is in
        w.wait_until(lambda: teach.state is not TeachState.PLAYING, 120.0, f"cycle {index}: the replay ending")
        result = teach.last_result
        if result is not None:
            failed = result.failed is not None or result.stopped
            log.replays += result.cycles_done + (1 if failed else 0)
            log.replays_ok += result.cycles_done
            figures["replay_cycles"] = result.cycles_done
            if failed:
                log.error(f"cycle {index}: replay of {figures['recording']} "
                          f"{'stopped' if result.stopped else 'failed'}: {result.failed}")
    finally:
        if headset is not None:
            log.phase = f"cycle {index}: back to the demo hand"
            headset.halt.set()      # its browser closes on its own thread: the window runs on meanwhile
            w.wait_until(lambda: not headset.is_alive(), 30.0, f"cycle {index}: the emulated headset closing")
            window.start_source("demo")
        log.phase = f"cycle {index}: the rest of its minute"
        w.spin(max(SETTLE_S, started + config.cycle_s - time.monotonic()))   # a recording a minute
        # Qt's image-scaling pool threads (the VR page's QR code) end 30 s after their last use
        w.wait_until(lambda: QT_POOL_THREAD not in thread_names(), QT_POOL_EXPIRY_S, None)
        figures.update(seconds=round(time.monotonic() - started, 1), **count())
    return figures


def _check_recordings(paths: list[Path]) -> list[dict[str, Any]]:
    """Each recording read back from disk: whole (not recovered), its steps and integrity."""
    from handteach.teach.store import DemoFileError, read_demonstration

    out = []
    for path in paths:
        try:
            demo = read_demonstration(path)
        except DemoFileError as exc:
            out.append({"file": path.name, "complete": False, "problem": str(exc)})
            continue
        integrity = demo.integrity()
        complete = not demo.recovered and len(demo.steps) > 0 and integrity.clock_jumps == 0
        out.append({"file": path.name, "complete": complete, "steps": len(demo.steps),
                    "recovered": demo.recovered, "clock_jumps": integrity.clock_jumps,
                    "rate_hz": round(float(integrity.measured_rate_hz or 0.0), 1)})
    return out


def _growth_mb_per_h(samples: list[tuple[float, float]], minutes: float) -> float | None:
    """Resident memory growth fitted over the run after its warm-up share [MB/h]."""
    after = [(t, mb) for t, mb in samples if t >= WARMUP_SHARE * minutes * 60.0]
    if len(after) < 3:
        return None
    t, mb = np.array(after).T
    slope_mb_per_s = float(np.polyfit(t, mb, 1)[0])
    return round(slope_mb_per_s * 3600.0, 1)


def soak(config: SoakConfig, data_dir: Path | None = None) -> dict[str, Any]:
    """Run the soak (it creates the Qt application if there is none) and return its figures."""
    if not config.show:
        os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    from PySide6 import QtCore, QtWidgets

    QtCore.QCoreApplication.setAttribute(QtCore.Qt.ApplicationAttribute.AA_ShareOpenGLContexts)
    sys.setswitchinterval(0.001)   # as handteach gui does
    QtWidgets.QApplication.instance() or QtWidgets.QApplication(["handteach-soak"])
    from handteach.gui.gui_thread_gc import collect_garbage_on_gui_thread
    from handteach.gui.main_window import MainWindow
    from handteach.gui.settings import GuiSettings

    collect_garbage_on_gui_thread()
    log = SoakLog()
    previous_hook = threading.excepthook

    def thread_raised(args: threading.ExceptHookArgs) -> None:
        name = args.thread.name if args.thread else "?"
        log.error(f"thread {name} raised {args.exc_type.__name__}: {args.exc_value}")
        previous_hook(args)

    threading.excepthook = thread_raised
    own_dir = tempfile.TemporaryDirectory(prefix="handteach-soak-") if data_dir is None else None
    folder = Path(own_dir.name) if own_dir is not None else Path(data_dir or ".")
    folder.mkdir(parents=True, exist_ok=True)
    saved_env = os.environ.get("HANDTEACH_DATA_DIR")
    os.environ["HANDTEACH_DATA_DIR"] = str(folder)
    window = MainWindow(robot="px100", backend="sim", source="demo", connect=True, start_source=True,
                        settings=GuiSettings(source="demo"), remember=False)
    w = _Window(window, log)

    def reported(level: str, text: str) -> None:
        if level == "error":
            log.error(text)

    window.device_worker.message.connect(reported)
    window.control_worker.message.connect(reported)
    sources_hooked: set[int] = set()

    def hook_source() -> None:   # each source has its own worker; its errors are the window's too
        worker = window.tracking_worker
        if worker is not None and id(worker) not in sources_hooked:
            sources_hooked.add(id(worker))
            worker.error.connect(lambda text: log.error(f"source: {text}"))

    window.resize(1500, 900)
    window.show()
    lateness_ms: list[float] = []
    last_tick: list[float] = []
    timer = QtCore.QTimer()
    timer.setTimerType(QtCore.Qt.TimerType.PreciseTimer)
    timer.setInterval(TICK_MS)

    def tick() -> None:
        now = time.perf_counter()
        if last_tick:
            late_ms = max(0.0, (now - last_tick[0]) * 1000.0 - TICK_MS)
            lateness_ms.append(late_ms)
            if late_ms > STALL_NOTED_MS:
                log.stalls.append((round(time.monotonic() - log.started_s, 1), round(late_ms, 1), log.phase))
        last_tick[:] = [now]
        hook_source()

    timer.timeout.connect(tick)

    def count() -> dict[str, Any]:
        """Threads, open files and memory now."""
        return {"threads": thread_count(), "fds": open_file_count(), "rss_mb": round(application_rss_mb(), 1),
                "thread_names": thread_names(), "files": open_files()}
    sampler = _Sampler(log)
    port = _free_port()
    try:
        hook_source()
        w.wait_until(lambda: window.device_worker.device is not None and w.teach is not None
                     and window.arm_following, 120.0, "warm-up: the arm connected and following the demo hand")
        sampler.start()                  # before the first count: it is one of the threads counted
        timer.start()
        w.spin(2.0)
        before = count()
        log.started_s = time.monotonic()
        log.rss.clear()
        log.stalls.clear()
        lateness_ms.clear()
        for index in range(config.cycles):
            log.cycles.append(_cycle(w, index, config, port, count))
        timer.stop()
    finally:
        sampler.halt.set()
        window.close()
        w.spin(1.0)
        threading.excepthook = previous_hook
        if saved_env is None:
            os.environ.pop("HANDTEACH_DATA_DIR", None)
        else:
            os.environ["HANDTEACH_DATA_DIR"] = saved_env
    sampler.join(SAMPLE_S + 1.0)
    recordings = _check_recordings(log.recordings)
    if own_dir is not None:
        own_dir.cleanup()
    lateness = np.asarray(lateness_ms or [0.0])
    # the first cycle is the warm-up: what it makes once (a lazily started library thread) stays
    start = log.cycles[0] if len(log.cycles) > 1 else before
    rss = [mb for _, mb in log.rss] or [start["rss_mb"]]
    end = log.cycles[-1] if log.cycles else before
    return {
        "minutes": round((time.monotonic() - log.started_s) / 60.0, 2),
        "cycles": len(log.cycles),
        "vr_cycles": sum(1 for c in log.cycles if c["source"] == "vr"),
        "rss_mb_start": start["rss_mb"],
        "rss_mb_peak": round(max(rss), 1),
        "rss_mb_end": round(rss[-1], 1),
        "rss_growth_mb_per_h": _growth_mb_per_h(log.rss, config.minutes),
        "threads_start": start["threads"],
        "threads_end": end.get("threads", start["threads"]),
        "fds_start": start["fds"],
        "fds_end": end.get("fds", start["fds"]),
        "stall_ms_max": round(float(lateness.max()), 1),
        "stall_ms_p99": round(float(np.percentile(lateness, 99)), 1),
        "recordings": len(recordings),
        "recordings_complete": sum(1 for r in recordings if r["complete"]),
        "replays": log.replays,
        "replays_ok": log.replays_ok,
        "errors": len(log.errors),
        "error_messages": log.errors[:50],
        "stalls_over_50_ms": sorted(log.stalls, key=lambda stall: -stall[1])[:20],
        "threads_added": _added(end.get("thread_names", []), start["thread_names"]),
        "threads_gone": _added(start["thread_names"], end.get("thread_names", [])),
        "files_added": _added(end.get("files", []), start["files"]),
        "thread_names_start": start["thread_names"],
        "files_start": start["files"],
        "threads_before_warmup": before["threads"],
        "fds_before_warmup": before["fds"],
        "warmup_threads_added": _added(start["thread_names"], before["thread_names"]),
        "warmup_files_added": _added(start["files"], before["files"]),
        "files_gone": _added(start["files"], end.get("files", [])),
        "per_cycle": log.cycles,
        "recording_checks": recordings,
    }


def goals_met(result: dict[str, Any]) -> dict[str, bool]:
    growth = result["rss_growth_mb_per_h"]
    return {
        "rss_growth": growth is not None and growth <= GOALS["rss_growth_mb_per_h"],
        "threads_back": all(c.get("threads") == result["threads_start"] for c in result["per_cycle"][1:]),
        "fds_back": all(c.get("fds") == result["fds_start"] for c in result["per_cycle"][1:]),
        "stall": result["stall_ms_max"] <= GOALS["stall_ms_max"],
        "recordings_complete": result["recordings"] == result["recordings_complete"] == result["cycles"],
        "replays_ok": result["replays"] == result["replays_ok"] > 0,
        "no_errors": result["errors"] == 0,
    }


def run(args: argparse.Namespace) -> dict[str, Any]:
    """The bench section: a short soak in the window (needs a display, as the gui section)."""
    if sys.platform.startswith("linux") and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        raise SystemExit("handteach bench --gui needs a display: run it as  xvfb-run -a handteach bench --gui")
    from handteach.native_output import native_stdout_to_stderr

    minutes = BENCH_MINUTES[1] if getattr(args, "quick", False) else BENCH_MINUTES[0]
    with native_stdout_to_stderr():     # PyBullet's URDF warnings would break --json
        result = soak(SoakConfig(minutes=minutes, vr_every=2))
    result["goals_met"] = goals_met(result)
    return result


def table(result: dict[str, Any]) -> str:
    met = result.get("goals_met") or goals_met(result)
    mark = {True: "ok", False: "NOT MET"}
    rows = [
        ("run", f"{result['minutes']} min, {result['cycles']} cycles "
                f"({result['vr_cycles']} from the emulated headset)"),
        ("resident memory start / peak / end", f"{result['rss_mb_start']} / {result['rss_mb_peak']} / "
                                               f"{result['rss_mb_end']} MB"),
        ("memory growth (goal ≤ 20 MB/h)", f"{result['rss_growth_mb_per_h']} MB/h  {mark[met['rss_growth']]}"),
        ("threads start → end (goal: back after each cycle)",
         f"{result['threads_start']} → {result['threads_end']}  {mark[met['threads_back']]}"),
        ("open files start → end (goal: back after each cycle)",
         f"{result['fds_start']} → {result['fds_end']}  {mark[met['fds_back']]}"),
        ("longest GUI stall (goal ≤ 200 ms)", f"{result['stall_ms_max']} ms (p99 {result['stall_ms_p99']} ms)  "
                                              f"{mark[met['stall']]}"),
        ("recordings complete", f"{result['recordings_complete']}/{result['recordings']}  "
                                f"{mark[met['recordings_complete']]}"),
        ("replay cycles ok", f"{result['replays_ok']}/{result['replays']}  {mark[met['replays_ok']]}"),
        ("errors logged", f"{result['errors']}  {mark[met['no_errors']]}"),
    ]
    for cycle in result["per_cycle"]:
        rows.append((f"  cycle {cycle['cycle']} ({cycle['source']})",
                     f"{cycle.get('seconds')} s, {cycle.get('replay_cycles', 0)} replay cycles, threads "
                     f"{cycle.get('threads')}, files {cycle.get('fds')}, {cycle.get('rss_mb')} MB"))
    for at_s, ms, phase in result["stalls_over_50_ms"][:5]:
        rows.append(("  stall", f"{ms} ms at {at_s} s ({phase})"))
    if result["threads_added"] or result["threads_gone"]:
        rows.append(("  threads added / gone", f"{result['threads_added']} / {result['threads_gone']}"))
    if result["files_added"] or result["files_gone"]:
        rows.append(("  files added / gone", f"{result['files_added']} / {result['files_gone']}"))
    for text in result["error_messages"][:10]:
        rows.append(("  error", text))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)
