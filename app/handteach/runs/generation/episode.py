"""One generation attempt, in a simulator of its own: the scene set out, the source adapted to it
with the adapted replay's code, executed in the physics (the arm's servo, the grasp, the
contacts), judged as the validation judges a cycle, and, if it succeeded, written as an ordinary
recording of what the arm did.

An attempt runs in a fresh simulator so its physics depends on nothing but the attempt itself
(a process pool and a cluster give the same episodes). The episode is written to ``part_path``;
the campaign moves it to its name once every earlier attempt is settled.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from handteach import __version__
from handteach.devices.sim import SimDevice
from handteach.devices.sim_object_poses import SimObjectPoses
from handteach.paths import free_space_text, out_of_room
from handteach.robot.kinematics import RobotModel
from handteach.robot.object_pose import ObjectPoseError
from handteach.robot.profile import RobotProfile, load_profile
from handteach.robot.scene import load_scene
from handteach.runs.generation.plan import AttemptPlan
from handteach.runs.validation import CycleJudge, place_scene
from handteach.teach.adapt import AdaptError, adapt_to_source
from handteach.teach.demonstration import DemoInfo, Demonstration, DemoStep, ObjectPose
from handteach.teach.playback import PlaybackEvent, PlaybackOptions, Player
from handteach.teach.step_probe import device_probe
from handteach.teach.store import now_utc_iso, read_demonstration, write_demonstration

# the generated episodes replay at the recorded pace; the first move is the shortest Seed B allows
GENERATION_PLAYBACK = PlaybackOptions(approach_time_s=2.0, timing="recorded", restore_objects=False,
                                      rehearse_on_real_arm=False)
SETTLE_S = 0.5                 # after the release, before the part is judged
LIMIT_TOLERANCE_RAD = 1e-3     # a measured joint past its limit by more than this is a breach
FAILURE_REASONS = ("refused", "not_picked", "dropped", "outside_target", "stopped", "limit", "error")
NO_ROOM = "no_room"   # the episode could not be written for want of room: the run's end, not the attempt's failure


@dataclass(frozen=True)
class AttemptJob:
    """What a worker needs for one attempt (plain values: it crosses a process boundary)."""

    plan: AttemptPlan
    seed: int
    robot: str
    scene: str
    part_path: str              # where a kept episode is written


@dataclass(frozen=True)
class AttemptResult:
    index: int
    outcome: str                # "success" or one of FAILURE_REASONS
    reason: str | None
    source: str
    part_xy_m: tuple[float, float]
    part_yaw_deg: float
    target_xy_m: tuple[float, float]
    distance_from_source_m: float
    placement_error_mm: float | None
    sim_s: float
    wall_s: float
    written: str | None = None  # the episode file, once kept

    @property
    def ok(self) -> bool:
        return self.outcome == "success"

    def to_json(self) -> dict[str, Any]:
        return {"attempt": self.index, "outcome": self.outcome, "reason": self.reason, "source": self.source,
                "part_xy_m": [round(v, 5) for v in self.part_xy_m], "part_yaw_deg": round(self.part_yaw_deg, 2),
                "target_xy_m": [round(v, 5) for v in self.target_xy_m],
                "distance_from_source_m": round(self.distance_from_source_m, 5),
                "placement_error_mm": None if self.placement_error_mm is None else round(self.placement_error_mm, 2),
                "sim_s": round(self.sim_s, 3), "wall_s": round(self.wall_s, 3),
                "episode": None if self.written is None else Path(self.written).name}

    @classmethod
    def from_json(cls, raw: dict[str, Any]) -> AttemptResult:
        error = raw.get("placement_error_mm")
        return cls(int(raw["attempt"]), str(raw["outcome"]), raw.get("reason"), str(raw["source"]),
                   (float(raw["part_xy_m"][0]), float(raw["part_xy_m"][1])), float(raw["part_yaw_deg"]),
                   (float(raw["target_xy_m"][0]), float(raw["target_xy_m"][1])),
                   float(raw["distance_from_source_m"]), None if error is None else float(error),
                   float(raw["sim_s"]), float(raw["wall_s"]), raw.get("episode"))


class EpisodeRecorder:
    """The executed episode at a steady rate (the source's, 30 Hz by default): at each sample the
    command the replay last sent, the arm's measured joints, its gripper and the movable parts
    where the physics has them; from the first pose to the part at rest after the release."""

    def __init__(self, arm: SimDevice, plan: Demonstration, rate_hz: float = 30.0) -> None:
        self.arm = arm
        self.plan = plan
        self.period_s = 1.0 / rate_hz
        self.steps: list[DemoStep] = []
        self._t0_s: float | None = None
        self._index = 0                       # the plan step the replay last sent
        self._detach: Any = None
        self._probe = device_probe(arm)
        self.limit_excess_rad = 0.0          # the furthest a measured joint went past its limit

    def on_event(self, event: PlaybackEvent) -> None:
        if event.kind == "cycle_start" and self._t0_s is None:
            self._t0_s = float(self.arm.sim_time_s)
            self._index = 0
            self._sample(self._t0_s)
            self._detach = self.arm.add_step_listener(self._on_physics_step)
        elif event.kind == "step":
            self._index = event.step

    def finish(self) -> None:
        """The last sample, with the part where it came to rest; no more after it."""
        if self._detach is not None:
            self._detach()
            self._detach = None
        if self._t0_s is not None:
            self._index = len(self.plan.steps) - 1
            self._sample(float(self.arm.sim_time_s))

    def _on_physics_step(self) -> None:
        assert self._t0_s is not None
        now_s = float(self.arm.sim_time_s)
        if now_s - self._t0_s >= len(self.steps) * self.period_s - 1e-9:
            self._sample(now_s)

    def _sample(self, time_s: float) -> None:
        assert self._t0_s is not None
        planned = self.plan.steps[self._index]
        seen = self._probe()          # what the recorder beside a live session stores with each step
        if seen.measured_q_rad is not None:
            q = seen.measured_q_rad
            self.limit_excess_rad = max(self.limit_excess_rad, float(np.max(np.abs(q - self.arm.profile.clip(q)))))
        t_s = max(time_s - self._t0_s, self.steps[-1].t_s if self.steps else 0.0)
        self.steps.append(DemoStep(t_s, np.asarray(planned.q_rad, dtype=float).copy(), planned.gripper_closed,
                                   measured_q_rad=seen.measured_q_rad, gripper_width_m=seen.gripper_width_m,
                                   objects=seen.objects, mode=planned.mode, grasp_margin=planned.grasp_margin))


_demo_cache: dict[str, Demonstration] = {}


def _source(path: str) -> Demonstration:
    """Each worker reads each source once."""
    demo = _demo_cache.get(path)
    if demo is None:
        demo = _demo_cache[path] = read_demonstration(Path(path))
    return demo


def run_attempt(job: AttemptJob) -> AttemptResult:
    """Set out, adapt, execute, judge; write the episode to job.part_path if it succeeded."""
    wall_start = time.perf_counter()
    plan = job.plan
    profile = load_profile(job.robot)
    scene = load_scene(job.scene)
    demo = _source(str(plan.source.path))
    arm = SimDevice(profile, scene=scene)
    target_xy = (0.0, 0.0)

    def result(outcome: str, reason: str | None, error_mm: float | None = None,
               written: str | None = None) -> AttemptResult:
        return AttemptResult(plan.index, outcome, reason, plan.source.name, plan.part_xy_m,
                             float(np.degrees(plan.part_yaw_rad)), target_xy, plan.distance_from_source_m,
                             error_mm, float(arm.sim_time_s), time.perf_counter() - wall_start, written)

    try:
        arm.connect()
        target_m = place_scene(arm, scene, plan.placement)
        target_xy = (float(target_m[0]), float(target_m[1]))
        layout = {obj.name: ObjectPose(*(np.asarray(v, dtype=float) for v in arm.object_pose(obj.name)))
                  for obj in scene.objects}
        judge = CycleJudge(arm, scene)
        judge.reset(arm.object_pose(plan.source.object_name)[0], plan.index)
        judge.target_xy = target_m[:2].copy()
        try:
            adapted, scene_now = adapt_to_source(demo, profile, scene, SimObjectPoses(arm), model=RobotModel(profile))
        except (AdaptError, ObjectPoseError) as exc:
            return result("refused", str(exc))
        recorder = EpisodeRecorder(arm, adapted.demo, demo.info.nominal_rate_hz or 30.0)
        judged: list[Any] = []

        def on_event(event: PlaybackEvent) -> None:
            judge.on_event(event)
            recorder.on_event(event)
            if event.kind == "cycle_done":
                arm.advance(SETTLE_S)
                recorder.finish()
                judged.append(judge.result(plan.index))

        outcome = Player(arm, GENERATION_PLAYBACK, scene=scene_now).play(adapted.demo, cycles=1, on_event=on_event)
        if not outcome.ok or not judged:
            kind = "refused" if not recorder.steps else "stopped"
            return result(kind, outcome.failed or "the replay stopped")
        cycle = judged[0]
        if recorder.limit_excess_rad > LIMIT_TOLERANCE_RAD:
            return result("limit", f"a joint went {recorder.limit_excess_rad:.4f} rad past its limit",
                          cycle.placement_error_mm)
        if cycle.outcome != "success":
            return result(cycle.outcome, cycle.reason, cycle.placement_error_mm)
        info = _episode_info(demo.info, profile, scene.name, layout, job, adapted.describe())
        part = Path(job.part_path)
        try:
            write_demonstration(part, Demonstration(info, recorder.steps))
        except OSError as exc:
            room = out_of_room(exc)
            if room is None:
                raise
            part.unlink(missing_ok=True)     # no half-written episode stays behind
            return result(NO_ROOM, f"{room} while writing {part.with_suffix('').name} in {part.parent} "
                                   f"({free_space_text(part.parent)})")
        return result("success", None, cycle.placement_error_mm, job.part_path)
    except Exception as exc:   # a physics or file failure is this attempt's, not the run's
        return result("error", f"{type(exc).__name__}: {exc}")
    finally:
        arm.disconnect()


def replay_episode(path: Path, settle_s: float = SETTLE_S) -> tuple[str, str | None, float]:
    """Replay a kept episode on a plain simulator of its arm and scene, as ``handteach play`` does (its
    layout set out, its part put back where it started), and judge it: (outcome, reason, placement error mm)."""
    demo = read_demonstration(path)
    profile = load_profile(demo.info.robot)
    scene = load_scene(demo.info.scene or profile.default_scene)
    arm = SimDevice(profile, scene=scene)
    arm.connect()
    try:
        judge = CycleJudge(arm, scene)
        part = next(iter(demo.steps[0].objects), "cube")
        judged: list[Any] = []

        def on_event(event: PlaybackEvent) -> None:
            if event.kind == "approach":   # the scene is set out by now
                judge.reset(arm.object_pose(part)[0], 0)
                if scene.target is not None:
                    judge.target_xy = arm.object_pose(scene.target.name)[0][:2].copy()
            judge.on_event(event)
            if event.kind == "cycle_done":
                arm.advance(settle_s)
                judged.append(judge.result(0))

        outcome = Player(arm, PlaybackOptions(), scene=scene).play(demo, cycles=1, on_event=on_event)
        if not outcome.ok or not judged:
            return "stopped", outcome.failed or "the replay stopped", float("nan")
        cycle = judged[0]
        return cycle.outcome, cycle.reason, cycle.placement_error_mm
    finally:
        arm.disconnect()


def _episode_info(source: DemoInfo, profile: RobotProfile, scene: str, layout: dict[str, ObjectPose],
                  job: AttemptJob, moved: str) -> DemoInfo:
    plan = job.plan
    provenance = {
        "generated_by": f"handteach {__version__} generate",
        "source": plan.source.name,
        "source_robot": plan.source.source_robot,
        "source_created_utc": source.created_utc,
        "seed": job.seed,
        "attempt": plan.index,
        "placement": {"part_shift_m": [round(v, 5) for v in plan.placement.cube_shift_m],
                      "part_turn_deg": round(float(np.degrees(plan.placement.cube_turn_rad)), 3),
                      "target_shift_m": [round(v, 5) for v in plan.placement.target_shift_m]},
        "distance_from_source_m": round(plan.distance_from_source_m, 5),
        "adapted": moved,
    }
    return replace(source, robot=profile.name, joint_names=profile.arm_joints, app_version=__version__,
                   created_utc=now_utc_iso(), source="generated", scene=scene, layout=layout,
                   provenance=provenance, modality=source.modality or "demo")


__all__ = ["AttemptJob", "AttemptResult", "EpisodeRecorder", "FAILURE_REASONS", "GENERATION_PLAYBACK", "NO_ROOM",
           "replay_episode", "run_attempt"]
