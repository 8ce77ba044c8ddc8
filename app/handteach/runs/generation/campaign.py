"""A generation run: attempts handed to workers, settled in attempt order, kept until the count.

The output folder holds the kept episodes (``gen-NNNNN.mcap``, NNNNN the attempt that made it)
and a ledger, ``generation.jsonl``: the settings on its first line, then one line per settled
attempt, kept or failed with its reason. An attempt's episode is written beside its final name
and moved there only once every earlier attempt is settled, so the kept episodes are the first
``count`` successes in attempt order whatever the workers' order, an interrupted run leaves only
whole episodes, and ``resume`` goes on from the first unsettled attempt without duplicates.
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from handteach.child_process import spawn_context
from handteach.paths import UnwritableFolderError, check_writable_folder, free_space_text, out_of_room
from handteach.robot.scene import load_scene
from handteach.runs.generation.episode import FAILURE_REASONS, NO_ROOM, AttemptJob, AttemptResult, run_attempt
from handteach.runs.generation.plan import GenerateConfig, GenerationError, SourceDemo, load_sources, plan_attempt
from handteach.teach.store import read_demonstration

LEDGER = "generation.jsonl"
CARRIED_FOLDER = "carried-sources"     # other arms' demonstrations carried onto this one
PART_SUFFIX = ".part"
EPISODE_PREFIX = "gen-"


def episode_name(index: int) -> str:
    return f"{EPISODE_PREFIX}{index:05d}"


@dataclass
class Progress:
    """How a generation stands, after each settled attempt."""

    requested: int
    kept: int
    attempts: int
    failures: dict[str, int]
    elapsed_s: float
    workers: int

    @property
    def success_rate(self) -> float:
        return self.kept / self.attempts if self.attempts else 0.0

    @property
    def episodes_per_minute(self) -> float:
        return 60.0 * self.kept / self.elapsed_s if self.elapsed_s > 0 else 0.0


@dataclass
class GenerationSummary:
    progress: Progress
    robot: str
    scene: str
    out: Path
    sources: list[SourceDemo]
    resumed_from: int                  # attempts settled before this run (0: a new run)
    sim_s: float                       # physics time of this run's attempts
    worker_wall_s: float               # the workers' time on them (their sum)
    attempts: list[AttemptResult] = field(default_factory=list)   # every settled attempt, this run's and before
    backend: str = "processes"
    complete: bool = True              # False: gave up (too many failures) or was stopped

    def to_json(self) -> dict[str, Any]:
        p = self.progress
        return {"requested": p.requested, "kept": p.kept, "attempts": p.attempts,
                "success_rate": round(p.success_rate, 4), "failures": p.failures,
                "episodes_per_minute": round(p.episodes_per_minute, 2), "workers": p.workers, "robot": self.robot,
                "out": str(self.out), "scene": self.scene, "backend": self.backend, "complete": self.complete,
                "resumed_from": self.resumed_from, "wall_s": round(p.elapsed_s, 2),
                "physics_realtime_factor": round(self.sim_s / self.worker_wall_s, 2) if self.worker_wall_s else None,
                "sources": [s.to_json() for s in self.sources]}


class AttemptRunner(Protocol):
    """Runs attempts somewhere (this machine's processes, a cluster)."""

    workers: int

    def submit(self, job: AttemptJob) -> Future[AttemptResult]: ...

    def close(self) -> None: ...


class ProcessRunner:
    """Attempts on this machine's processes, each a clean interpreter (spawned)."""

    backend = "processes"

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._pool = ProcessPoolExecutor(max_workers=workers, mp_context=spawn_context())

    def submit(self, job: AttemptJob) -> Future[AttemptResult]:
        return self._pool.submit(run_attempt, job)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class RayRunner:
    """Attempts on a Ray cluster: each task an attempt in a simulator of its own, writing its episode
    to the output folder (shared by the cluster's machines). ``address`` "auto" starts a local one."""

    backend = "ray"

    def __init__(self, workers: int, address: str = "auto") -> None:
        try:
            import ray
        except ImportError:
            raise GenerationError("--ray needs Ray: install handteach with its ray extra (handteach[ray])") from None
        self._ray = ray
        self._owned = not ray.is_initialized()
        if self._owned:
            try:
                if address == "auto":
                    ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False,
                             configure_logging=False)
                else:
                    ray.init(address=address, log_to_driver=False, configure_logging=False)
            except Exception as exc:   # an unreachable head, a cluster that will not start
                raise GenerationError(f"--ray {address}: cannot start or reach the cluster ({exc})") from None
        self.workers = workers
        self._attempt = ray.remote(num_cpus=1)(run_attempt)

    def submit(self, job: AttemptJob) -> Future[AttemptResult]:
        future: Future[AttemptResult] = self._attempt.remote(job).future()
        return future

    def close(self) -> None:
        if self._owned:
            self._ray.shutdown()


def runner_for(ray_address: str | None) -> Callable[[int], AttemptRunner]:
    """This machine's processes, or a Ray cluster."""
    if ray_address is None:
        return ProcessRunner
    return lambda workers: RayRunner(workers, ray_address)


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


# -- the folder and its ledger ------------------------------------------------------------------------
def _ledger_lines(folder: Path) -> Iterator[dict[str, Any]]:
    path = folder / LEDGER
    with path.open(encoding="utf-8") as handle:
        for number, line in enumerate(handle, 1):
            if not line.strip():
                continue
            try:
                yield json.loads(line)
            except json.JSONDecodeError:
                # a line cut off by the interruption is the last one: its attempt runs again
                if handle.readline():
                    raise GenerationError(f"{path}: line {number} is damaged") from None
                return


def _settings_of(config: GenerateConfig, robot: str, scene: str, sources: list[SourceDemo]) -> dict[str, Any]:
    return {"settings": {**config.settings(), "robot": robot, "scene": scene,
                         "sources": [s.name for s in sources]}, "requested": config.count,
            "sources": [s.to_json() for s in sources]}


def check_folder(out: Path, resume: bool) -> None:
    """Before anything is written: the folder takes files, and holds no generation (or one to resume)."""
    try:
        check_writable_folder(out, create=True)
    except UnwritableFolderError as exc:
        raise GenerationError(f"--out: {exc}") from None
    ledger = out / LEDGER
    if not resume and (ledger.exists() or (out.is_dir() and any(out.glob(f"{EPISODE_PREFIX}*.mcap")))):
        raise GenerationError(f"{out} already holds a generation: --resume to finish it, or choose a new folder")
    if resume and not ledger.exists():
        raise GenerationError(f"{out} holds no generation to resume (no {LEDGER})")


def prepare_folder(config: GenerateConfig, header: dict[str, Any], resume: bool) -> list[AttemptResult]:
    """Check the output folder; returns the attempts already settled there (resume). A new run needs a
    folder without a generation; a resumed one the same settings."""
    out = config.out
    check_folder(out, resume)
    if not resume:
        return []
    ledger = out / LEDGER
    lines = list(_ledger_lines(out))
    if not lines or "settings" not in lines[0]:
        raise GenerationError(f"{ledger}: no settings on its first line")
    before = lines[0]["settings"]
    differ = [key for key in header["settings"] if before.get(key) != header["settings"][key]]
    if differ:
        raise GenerationError(f"{out} was generated with other settings ({', '.join(differ)} differ: "
                              f"{', '.join(f'{k} {before.get(k)!r}' for k in differ)}); resume with the same ones")
    settled = [AttemptResult.from_json(raw) for raw in lines[1:]]
    for part in out.glob(f"*{PART_SUFFIX}"):
        part.unlink()                 # an episode whose attempt was never settled: it runs again
    return settled


def _moved_not_settled(config: GenerateConfig, index: int, scene: str,
                       sources: list[SourceDemo]) -> AttemptResult | None:
    """The attempt's episode when it was moved to its name but the run stopped before the ledger had it."""
    path = config.out / f"{episode_name(index)}.mcap"
    if not path.exists():
        return None
    demo = read_demonstration(path)
    if demo.recovered or demo.info.provenance.get("attempt") != index:
        raise GenerationError(f"{path.name} is not attempt {index}'s whole episode: remove it and resume")
    plan = plan_attempt(config, index, scene, sources)
    destination = load_scene(scene).target
    target = None if destination is None else demo.info.layout.get(destination.name)
    target_xy = (0.0, 0.0) if target is None else (float(target.position_m[0]), float(target.position_m[1]))
    return AttemptResult(index, "success", None, plan.source.name, plan.part_xy_m, 0.0, target_xy,
                         plan.distance_from_source_m, None, 0.0, 0.0, str(path))


def _append(ledger: Path, record: dict[str, Any]) -> None:
    try:
        with ledger.open("a", encoding="utf-8") as handle:
            handle.write(json.dumps(record) + "\n")
            handle.flush()
            os.fsync(handle.fileno())
    except OSError as exc:
        room = out_of_room(exc)
        if room is None:
            raise
        raise GenerationError(_no_room_message(f"{room} while writing {ledger.name} in {ledger.parent} "
                                               f"({free_space_text(ledger.parent)})", ledger.parent)) from None


def _no_room_message(what: str, out: Path) -> str:
    return (f"{what}: generation stopped; every episode kept in {out} is whole, "
            "--resume goes on once there is room")


# -- the run ---------------------------------------------------------------------------------------------
def run_generation(config: GenerateConfig, demos: list[Path], resume: bool = False,
                   on_progress: Callable[[Progress], None] | None = None,
                   stop: threading.Event | None = None,
                   runner_factory: Callable[[int], AttemptRunner] | None = None,
                   ray_address: str | None = None) -> GenerationSummary:
    """Generate until config.count episodes are kept (or too many attempts failed, or stop is set)."""
    config.check()
    check_folder(config.out, resume)
    robot, scene, sources = load_sources(demos, config.robot, carried_dir=config.out / CARRIED_FOLDER)
    header = _settings_of(config, robot, scene, sources)
    settled = prepare_folder(config, header, resume)
    out = config.out
    out.mkdir(parents=True, exist_ok=True)
    ledger = out / LEDGER
    if not settled and not ledger.exists():
        _append(ledger, header)
    workers = config.workers or default_workers()
    kept = sum(1 for r in settled if r.ok)
    next_index = max((r.index for r in settled), default=-1) + 1
    # an episode moved to its name but not yet in the ledger (interrupted between the two) counts
    while kept < config.count and (adopted := _moved_not_settled(config, next_index, scene, sources)) is not None:
        settled.append(adopted)
        _append(ledger, adopted.to_json())
        kept += 1
        next_index += 1
    resumed_from = len(settled)
    max_attempts = max(20, int(config.max_attempts_per_episode * config.count))
    failures = {reason: sum(1 for r in settled if r.outcome == reason) for reason in FAILURE_REASONS}
    started = time.perf_counter()
    sim_s = worker_wall_s = 0.0

    def progress() -> Progress:
        return Progress(config.count, kept, len(settled), {k: v for k, v in failures.items() if v},
                        time.perf_counter() - started, workers)

    runner = (runner_factory or runner_for(ray_address))(workers)
    pending: dict[Future[AttemptResult], int] = {}
    done: dict[int, AttemptResult] = {}
    complete = kept >= config.count
    try:
        while kept < config.count and not (stop is not None and stop.is_set()):
            # keep every worker busy, a little ahead; never past what the count can still use
            while (len(pending) < 2 * workers and next_index < max_attempts
                   and kept + len(pending) + len(done) < config.count + 2 * workers):
                plan = plan_attempt(config, next_index, scene, sources)
                part = out / f"{episode_name(next_index)}.mcap{PART_SUFFIX}"
                pending[runner.submit(AttemptJob(plan, config.seed, robot, scene, str(part)))] = next_index
                next_index += 1
            if not pending:
                break                                   # the attempts are used up
            finished, _ = wait(list(pending), timeout=0.5, return_when=FIRST_COMPLETED)
            for future in finished:
                index = pending.pop(future)
                try:
                    done[index] = future.result()
                except Exception as exc:   # the worker died (killed, out of memory); an attempt itself never raises
                    raise GenerationError(f"a worker stopped during attempt {index} ({exc}); the kept episodes "
                                          f"are in {out}, --resume goes on") from None
            # settle in attempt order
            first_open = min([*pending.values(), next_index])
            for index in sorted(i for i in done if i < first_open):
                result = done.pop(index)
                sim_s += result.sim_s
                worker_wall_s += result.wall_s
                if result.ok and kept < config.count:
                    final = out / f"{episode_name(index)}.mcap"
                    Path(result.written or "").replace(final)
                    result = AttemptResult(**{**result.__dict__, "written": str(final)})
                    kept += 1
                elif result.ok:
                    Path(result.written or "").unlink(missing_ok=True)   # beyond the count: not settled
                    continue
                elif result.outcome == NO_ROOM:   # unsettled: a resume runs this attempt again
                    raise GenerationError(_no_room_message(result.reason or "no room", out))
                else:
                    failures[result.outcome] = failures.get(result.outcome, 0) + 1
                settled.append(result)
                _append(ledger, result.to_json())
                if on_progress is not None:
                    on_progress(progress())
            if kept >= config.count:
                complete = True
    finally:
        runner.close()
        for part in out.glob(f"*{PART_SUFFIX}"):
            part.unlink(missing_ok=True)
    return GenerationSummary(progress(), robot, scene, out, sources, resumed_from, sim_s, worker_wall_s,
                             settled, getattr(runner, "backend", "processes"), complete)


def read_generation(folder: Path) -> tuple[dict[str, Any], list[AttemptResult]]:
    """A generation folder's settings and settled attempts (the report)."""
    if not (folder / LEDGER).exists():
        raise GenerationError(f"{folder} holds no generation (no {LEDGER})")
    lines = list(_ledger_lines(folder))
    if not lines or "settings" not in lines[0]:
        raise GenerationError(f"{folder / LEDGER}: no settings on its first line")
    return lines[0], [AttemptResult.from_json(raw) for raw in lines[1:]]


__all__ = ["AttemptRunner", "GenerationSummary", "LEDGER", "ProcessRunner", "Progress", "RayRunner", "default_workers",
           "episode_name", "read_generation", "run_generation"]
