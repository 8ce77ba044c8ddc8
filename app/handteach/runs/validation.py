"""Seed B's validation, in simulation: teach one pick-and-place, replay it N times, judge each.

(a) Record: the demo hand acts out a pick-and-place; each of its frames goes through the live
    loop (One Euro filter → features → Seed-B mapping → rate limit → the live sim arm) and the
    teach state machine (R … R), which writes the MCAP demonstration.
(b) Replay: the file is read back and played for N cycles on a fresh Seed-B scene on the
    simulator's fast clock; before each cycle the cube is put back on the platform, jittered
    by up to ``placement_noise_m`` (a cube whose centre would leave the platform's top is set
    down on the table beside it). A cycle the replay does not finish (the drift watchdog
    stopped the arm, a pose was refused) is a failed cycle: the arm and the cube are reset to
    where the validation started them and the next cycle replays from the approach.
(c) Judge each cycle as Seed B did: success when the cube rests within the target tolerance
    (±1 cm) of the destination and was not dropped; otherwise not_picked, dropped,
    outside_target or stopped, each with a reason.
(d) Table 2: trials, successes, failures, success rate, cycle time mean and std (from the
    start of the pick motion to the end of the release, on the sim clock).

A 4-joint arm (the PX100) is taught through Seed B's joint mapping in the Seed-B scene. An arm
with 6 or more joints (the Panda) is taught through the Cartesian retargeting and the grasp
mode machine: a demo hand moves its wrist along a Cartesian pick-and-place (top-down, in the
Seed-B layout moved in front of the arm), the recording stores the grasp modes, and every
replayed cycle must go through the recorded mode sequence.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from handteach.robot.pick_place import pick_and_place_targets
from handteach.robot.profile import RobotProfile, load_profile
from handteach.robot.scene import Scene, SceneObject, load_scene
from handteach.teach.demonstration import DemoInfo, Demonstration
from handteach.teach.playback import PlaybackEvent, PlaybackOptions, PlaybackResult, Player, waypoint_indices
from handteach.teach.store import DemoLibrary, read_demonstration

if TYPE_CHECKING:
    from handteach.devices.sim import SimDevice

FloatArray = np.ndarray
OUTCOMES = ("success", "not_picked", "dropped", "outside_target", "stopped", "refused")
FAILURES = OUTCOMES[1:]
# what ended a stopped cycle: the drift watchdog, or the player's refusal or failure (a refused
# pose, an approach that did not settle)
STOP_KINDS = ("drift_watchdog", "playback_failed")
# the cube stays within the PX100's reach on the table (its fingers reach ~0.29 m from the
# base; the Seed-B cube sits 0.23 m out)
MAX_PLACEMENT_NOISE_M = 0.06
LIFT_MIN_M = 0.01                   # a cube that rose less than this was not picked
# a cube set down on the table beside its platform: this far from the platform's side
TABLE_CLEARANCE_M = 0.002


@dataclass(frozen=True)
class ValidationConfig:
    robot: str = "px100"
    cycles: int = 50
    seed: int = 0
    placement_noise_m: float = 0.0      # cube reset jitter: uniform in a disc of this radius
    fps: float = 30.0                   # the demo hand's frame rate while teaching
    # Seed B's replay: every step 0.6 s; the 30 Hz recording is thinned to waypoints 0.1 rad apart
    playback: PlaybackOptions = field(default_factory=lambda: PlaybackOptions(
        approach_time_s=3.0, step_time_s=0.6, timing="fixed", waypoint_spacing_rad=0.1))
    settle_s: float = 0.5               # after each cycle, before the cube is judged
    demo_dir: Path | None = None        # where the taught demonstration is saved (default: temp)
    scene: str | None = None            # None: seed_b for the joint mapping, seed_b_panda for Cartesian
    yaw_noise_deg: float = 0.0          # the cube (and its support) turned by up to ± this before each cycle
    move_target: bool = False           # the destination is shifted by up to placement_noise_m as well
    adapt: bool = False                 # replay adapted to where the objects are (teach.adapt), not as recorded
    # where --adapt learns the objects' poses: "sim" (the simulator's bodies) or "camera" (the scene's
    # workspace camera, calibrated from board views, finding the objects by their markers)
    object_poses: str = "sim"


@dataclass(frozen=True)
class CycleResult:
    index: int
    outcome: str
    placement_error_mm: float           # cube centre to target centre, in the table plane
    cycle_time_s: float | None          # start of the pick motion → end of the release (sim)
    cube_start_m: tuple[float, float, float]
    lifted_m: float                     # highest rise of the cube above its start
    grasp_contacts: int                 # finger links touching the cube once the gripper closed
    grasp_offset_mm: float | None       # cube centre from the tool centre along the closing axis
    mode_sequence: tuple[str, ...] = ()  # the recorded grasp modes the replay went through
    judged_modes: tuple[str, ...] = ()   # the modes the mode machine saw in the replay (sim-judged)
    reason: str | None = None           # why the cycle failed, in words (None: success)
    stop_kind: str | None = None        # a stopped cycle: one of STOP_KINDS
    drift: dict[str, Any] | None = None  # a cycle the watchdog stopped: its report

    def to_json(self) -> dict[str, Any]:
        return {"index": self.index, "outcome": self.outcome, "reason": self.reason,
                "stop": None if self.stop_kind is None else {"kind": self.stop_kind, "drift": self.drift},
                "grasp_contacts": self.grasp_contacts,
                "mode_sequence": list(self.mode_sequence), "judged_modes": list(self.judged_modes),
                "grasp_offset_mm": None if self.grasp_offset_mm is None else round(self.grasp_offset_mm, 2),
                "placement_error_mm": round(self.placement_error_mm, 3),
                "cycle_time_s": None if self.cycle_time_s is None else round(self.cycle_time_s, 4),
                "cube_start_m": [round(v, 4) for v in self.cube_start_m], "lifted_m": round(self.lifted_m, 4)}


@dataclass
class ValidationResult:
    config: ValidationConfig
    cycles: list[CycleResult]
    demo_path: Path
    demo_steps: int
    waypoints: int
    record_sim_s: float
    sim_s: float
    wall_s: float
    scene: str = "seed_b"
    mapping: str = "joint"
    demo_modes: tuple[str, ...] = ()     # the grasp mode sequence of the recording
    record_failed_grasps: tuple[str, ...] = ()   # reasons of failed grasps while teaching
    camera_calibration: Any = None       # object_poses "camera": its calibration against the scene camera

    @property
    def modes_reproduced(self) -> int:
        """Cycles whose replay went through the recorded mode sequence."""
        return sum(1 for c in self.cycles if c.mode_sequence == self.demo_modes)

    @property
    def modes_judged_alike(self) -> int:
        """Cycles in which the mode machine, watching the replay, saw the recorded modes."""
        return sum(1 for c in self.cycles if c.judged_modes == self.demo_modes)

    @property
    def successes(self) -> int:
        return sum(1 for c in self.cycles if c.outcome == "success")

    def failures(self) -> dict[str, int]:
        return {k: sum(1 for c in self.cycles if c.outcome == k) for k in FAILURES}

    def cycle_times(self) -> list[float]:
        return [c.cycle_time_s for c in self.cycles if c.cycle_time_s is not None]

    def to_json(self) -> dict[str, Any]:
        times = np.array(self.cycle_times())
        errors = np.array([c.placement_error_mm for c in self.cycles])
        # where the cube was put down: the cycles that released it (success or outside the target)
        placed = np.array([c.placement_error_mm for c in self.cycles if c.outcome in ("success", "outside_target")])
        total = len(self.cycles)
        return {
            "total": total,
            "cycles": total,
            "successes": self.successes,
            "adapt": self.config.adapt,
            "object_poses": self.config.object_poses if self.config.adapt else None,
            "camera_calibration": None if self.camera_calibration is None else {
                "views": self.camera_calibration.views_kept,
                "fx_err_pct": self.camera_calibration.fx_err_pct,
                "extrinsics_err_mm": self.camera_calibration.extrinsics_err_mm,
                "extrinsics_err_deg": self.camera_calibration.extrinsics_err_deg},
            "yaw_noise_deg": self.config.yaw_noise_deg,
            "move_target": self.config.move_target,
            "placement_error_mm_mean": float(placed.mean()) if placed.size else None,
            "placement_error_mm_max": float(placed.max()) if placed.size else None,
            "refused": [{"cycle": c.index, "reason": c.reason} for c in self.cycles if c.outcome == "refused"],
            "failures": self.failures(),
            "success_rate": self.successes / total if total else 0.0,
            "cycle_time_mean_s": float(times.mean()) if times.size else None,
            "cycle_time_std_s": float(times.std(ddof=1)) if times.size > 1 else 0.0,
            "placement_error_mm": {"mean": float(errors.mean()) if errors.size else None,
                                   "max": float(errors.max()) if errors.size else None},
            "sim_s": self.sim_s,
            "wall_s": self.wall_s,
            "sim_per_wall": self.sim_s / self.wall_s if self.wall_s > 0 else None,
            "placement_noise_m": self.config.placement_noise_m,
            "seed": self.config.seed,
            "robot": self.config.robot,
            "scene": self.scene,
            "mapping": self.mapping,
            "modes_reproduced": self.modes_reproduced if self.demo_modes else None,
            "modes_judged_alike": self.modes_judged_alike if self.demo_modes else None,
            "demonstration": {"path": str(self.demo_path), "steps": self.demo_steps,
                              "waypoints": self.waypoints, "record_sim_s": self.record_sim_s,
                              "mode_sequence": list(self.demo_modes),
                              "failed_grasps": list(self.record_failed_grasps)},
            "cycle_results": [c.to_json() for c in self.cycles],
        }

    def _replay_words(self) -> str:
        if not self.config.adapt:
            return "as recorded"
        c = self.camera_calibration
        if self.config.object_poses != "camera" or c is None:
            return "adapted to the objects (the simulator's poses)"
        return (f"adapted to the objects as the workspace camera finds them by their markers (calibrated: "
                f"fx {c.fx_err_pct:+.2f} %, pose {c.extrinsics_err_mm:.1f} mm / {c.extrinsics_err_deg:.2f}°)")

    def table(self) -> str:
        j = self.to_json()
        fail = ", ".join(f"{k} {v}" for k, v in j["failures"].items())
        mean = j["cycle_time_mean_s"]
        how = "Cartesian retargeting + grasp modes" if self.mapping == "cartesian" else "Seed-B joint mapping"
        lines = [
            f"Table 2 — pick-and-place validation (simulated {self.config.robot}, scene {self.scene}, {how})",
            f"  placement noise        {self.config.placement_noise_m * 1000:.1f} mm, "
            f"±{self.config.yaw_noise_deg:.0f}°{', destination moved' if self.config.move_target else ''}",
            f"  replay                 {self._replay_words()}",
            f"  total trials           {j['total']}",
            f"  successful trials      {j['successes']}",
            f"  failures               {j['total'] - j['successes']} ({fail})",
            f"  success rate           {100 * j['success_rate']:.1f} %",
            f"  mean cycle time        {mean:.3f} s" if mean is not None else "  mean cycle time        -",
            f"  cycle time std         {j['cycle_time_std_s']:.4f} s",
            f"  placement error        mean {j['placement_error_mm']['mean']:.2f} mm, "
            f"max {j['placement_error_mm']['max']:.2f} mm",
            f"  demonstration          {self.demo_steps} steps recorded, {self.waypoints} replayed "
            f"({self.demo_path.name})",
            f"  sim time / wall time   {self.sim_s:.1f} s / {self.wall_s:.1f} s = "
            f"{j['sim_per_wall']:.1f}x",
        ]
        if self.demo_modes:
            lines.insert(-1, f"  grasp modes            {' → '.join(self.demo_modes)}; reproduced in "
                             f"{self.modes_reproduced}/{j['total']} cycles, seen alike by the mode machine "
                             f"in {self.modes_judged_alike}/{j['total']}")
        failed = [c for c in self.cycles if c.outcome != "success"]
        for c in failed[:10]:
            lines.append(f"  cycle {c.index:3d} {c.outcome:15s} error {c.placement_error_mm:.1f} mm, "
                         f"lifted {c.lifted_m * 1000:.0f} mm, cube start {np.round(c.cube_start_m, 4).tolist()}")
            lines.append(f"            {c.reason}")
        if len(failed) > 10:
            lines.append(f"  ... and {len(failed) - 10} more failed cycles (see --json)")
        return "\n".join(lines)


# -- (a) the demonstration ---------------------------------------------------------------------
def record_demonstration(profile: RobotProfile, scene: Scene, folder: Path, fps: float = 30.0,
                         stem: str = "validation-pick-and-place") -> tuple[Path, float]:
    """Teach the pick-and-place through the whole hand pipeline; returns (file, sim seconds)."""
    from handteach import __version__
    from handteach.devices.sim import SimDevice
    from handteach.mapping.seed_b import SeedBMapping
    from handteach.teach.live import LiveController
    from handteach.teach.machine import TeachMachine, TeachState
    from handteach.teach.step_probe import device_probe
    from handteach.teach.store import now_utc_iso
    from handteach.tracking.demo_hand import DemoHand, demo_script_from_joint_targets

    mapping = SeedBMapping(profile=profile)
    hand = DemoHand(demo_script_from_joint_targets(pick_and_place_targets(profile, scene)))
    library = DemoLibrary(folder)

    def make_info() -> DemoInfo:
        return DemoInfo(profile.name, profile.arm_joints, __version__, now_utc_iso(), source="demo",
                        mapping={"name": mapping.name, **mapping.config.to_json()}, scene=scene.name,
                        nominal_rate_hz=fps)

    live_arm = SimDevice(profile, scene=scene)
    # the measured state and the parts' poses beside each step: where the cube stood when it was
    # grasped is the recording's own, wherever the scene was set out
    teach = TeachMachine(make_info, lambda info, on_error: library.create_writer(info, stem, on_error=on_error),
                         probe=device_probe(live_arm))
    live_arm.connect()
    try:
        controller = LiveController(live_arm, mapping, clock=lambda: live_arm.sim_time_s)
        controller.add_observer(teach.on_command)
        controller.add_state_observer(teach.on_state_seen)
        if not teach.press("R").accepted:
            raise RuntimeError(teach.snapshot().message)
        frames = int(hand.duration_s * fps) + 1
        start_s = live_arm.sim_time_s
        for i in range(frames):
            t = start_s + i / fps
            observation = hand.observation_at(i / fps, t, i)
            if observation is not None:
                teach.on_observation(observation)
            controller.step(observation)
            live_arm.advance(1.0 / fps)
        teach.press("R")
        sim_s = live_arm.sim_time_s
    finally:
        live_arm.disconnect()
    if teach.state is not TeachState.IDLE or teach.last_path is None:
        raise RuntimeError("the recording did not end")
    if not teach.wait_recorder_closed(10.0):
        raise RuntimeError("the demonstration file was not finished in time")
    return teach.last_path, sim_s


CARTESIAN_SCENE = "seed_b_panda"
# robot metres per hand metre: the hand's 18 cm of travel covers the 46 cm from the start pose
# down to the table, with the whole hand in the camera's view
CARTESIAN_MOTION_SCALE = 2.5
# the gripper sets the cube down on the table: its fingers may come this close to it
TABLE_GRIPPER_CLEARANCE_M = 0.005


def record_cartesian_demonstration(profile: RobotProfile, scene: Scene, folder: Path, fps: float = 30.0,
                                   stem: str = "validation-pick-and-place"
                                   ) -> tuple[Path, float, list[str]]:
    """Teach the pick-and-place through the Cartesian retargeting and the grasp modes.

    Returns (file, sim seconds, reasons of failed grasps while teaching).
    """
    from handteach import __version__
    from handteach.devices.sim import SimDevice
    from handteach.mapping.cartesian import CartesianMapping
    from handteach.mapping.retarget.collision_limit import TABLE
    from handteach.mapping.workspace import WorkspaceTransform
    from handteach.robot.pick_place import cartesian_pick_and_place_targets
    from handteach.teach.live import CommandEvent, LiveControlConfig, LiveController
    from handteach.teach.machine import TeachMachine, TeachState
    from handteach.teach.modes import Mode, ModeMachine, ModeTransition
    from handteach.teach.step_probe import device_probe
    from handteach.teach.store import now_utc_iso
    from handteach.tracking.cartesian_demo_hand import CartesianDemoHand

    transform = WorkspaceTransform(scale=CARTESIAN_MOTION_SCALE)
    mapping = CartesianMapping(profile, scene, transform)
    collision = mapping.retargeter.collision
    if collision is not None:
        collision.set_clearance(collision.gripper_links, TABLE, TABLE_GRIPPER_CLEARANCE_M)
    library = DemoLibrary(folder)
    failed: list[str] = []

    def make_info() -> DemoInfo:
        return DemoInfo(profile.name, profile.arm_joints, __version__, now_utc_iso(), source="demo",
                        mapping={"name": mapping.name, "scene": scene.name, "motion_scale": transform.scale},
                        calibration=transform.to_dict(), scene=scene.name, nominal_rate_hz=fps)

    live_arm = SimDevice(profile, scene=scene)
    live_arm.connect()
    try:
        def on_transition(transition: ModeTransition) -> None:
            if transition.after is Mode.APPROACH and transition.before in (Mode.GRASP, Mode.TRANSPORT):
                failed.append(transition.reason)

        modes = ModeMachine(mapping.robot, scene, mapping.retargeter, live_arm, on_transition=on_transition)

        def mode_now() -> tuple[str | None, float | None]:
            snap = modes.snapshot()
            return snap.mode.value, snap.grasp_margin

        teach = TeachMachine(make_info, lambda info, on_error: library.create_writer(info, stem, on_error=on_error),
                             mode_source=mode_now, probe=device_probe(live_arm))
        # the demo hand has no tracking noise to smooth; the filter's lag while the fingers come up
        # would anchor the clutch on a wrist estimate some mm off (2.5x that at the tool)
        controller = LiveController(live_arm, mapping, LiveControlConfig(filter_landmarks=False),
                                    clock=lambda: live_arm.sim_time_s)

        def update_modes(event: CommandEvent) -> None:
            modes.update(event.q_rad, event.gripper_closed, live_arm.sim_time_s, mapping.last_recommendation)

        controller.add_observer(update_modes)        # before the recorder: the step gets this mode
        controller.add_observer(teach.on_command)
        controller.add_state_observer(teach.on_state_seen)
        tool_start = mapping.robot.frame_pose(live_arm.state().q_rad)[:3, 3]
        hand = CartesianDemoHand(cartesian_pick_and_place_targets(scene), tool_start, transform)
        if not teach.press("R").accepted:
            raise RuntimeError(teach.snapshot().message)
        frames = int(hand.duration_s * fps) + 1
        start_s = live_arm.sim_time_s
        for i in range(frames):
            observation = hand.observation_at(i / fps, start_s + i / fps, i)
            teach.on_observation(observation)
            controller.step(observation)
            live_arm.advance(1.0 / fps)
        teach.press("R")
        sim_s = live_arm.sim_time_s
        if controller.stats.observer_errors:
            raise RuntimeError(f"{controller.stats.observer_errors} mode or recorder updates failed while teaching")
    finally:
        live_arm.disconnect()
    if teach.state is not TeachState.IDLE or teach.last_path is None:
        raise RuntimeError("the recording did not end")
    if not teach.wait_recorder_closed(10.0):
        raise RuntimeError("the demonstration file was not finished in time")
    return teach.last_path, sim_s, failed


# -- (b, c) replay and judge ---------------------------------------------------------------------
class CycleJudge:
    """Follows one cycle through the playback events and the cube's pose."""

    def __init__(self, device: Any, scene: Scene, judge_modes: bool = False) -> None:
        from handteach.robot.kinematics import RobotModel

        self.device = device
        self.scene = scene
        self.cube = scene.get("cube")
        # the mode machine run on the replay itself, judged from the sim (finger contacts, the
        # cube moving with the gripper): do the replayed grasps really go as the recorded modes say?
        self._model = RobotModel(device.profile) if judge_modes else None
        self.mode_machine: Any = None
        target = scene.target
        assert target is not None
        self.target_xy = np.asarray(target.position_m[:2], dtype=float)
        self.reset(np.asarray(self.cube.position_m, dtype=float))

    def reset(self, start_m: FloatArray, cycle: int = -1) -> None:
        self.cycle = cycle                # the cycle being judged (-1: none yet)
        self.start_m = start_m
        self.max_rise_m = 0.0
        self.t_start: float | None = None
        self.t_release_end: float | None = None
        self.held_at_release: bool | None = None
        self.grasp_contacts = 0
        self.grasp_offset_mm: float | None = None
        self.modes: list[str] = []
        self._gripper_closed = False
        if self._model is not None:
            from handteach.teach.modes import ModeMachine

            self.mode_machine = ModeMachine(self._model, self.scene, None, self.device)

    def judged_modes(self) -> tuple[str, ...]:
        if self.mode_machine is None:
            return ()
        return ("approach", *(t.after.value for t in self.mode_machine.transitions))

    def on_event(self, event: PlaybackEvent) -> None:
        if event.kind == "cycle_start":
            self.t_start = event.time_s
            return
        if event.kind == "mode" and event.mode is not None:
            self.modes.append(event.mode)
        if self.mode_machine is not None and event.kind in ("step", "gripper", "gripper_done", "cycle_done"):
            if event.kind == "gripper" and event.gripper_closed is not None:
                self._gripper_closed = event.gripper_closed
            self.mode_machine.update(self.device.state().q_rad, self._gripper_closed, event.time_s)
        pos, _ = self.device.object_pose("cube")
        self.max_rise_m = max(self.max_rise_m, float(pos[2] - self.start_m[2]))
        if event.kind == "gripper_done" and event.gripper_closed is True and self.grasp_offset_mm is None:
            # centred grasp: the cube's centre on the tool centre point between the finger pads
            T_tcp_to_base = self.device.link_poses()[self.device.profile.ee_frame]
            offset = T_tcp_to_base[:3, :3].T @ (pos - T_tcp_to_base[:3, 3])
            self.grasp_offset_mm = abs(float(offset[1])) * 1000.0
            self.grasp_contacts = self.device.finger_contacts("cube")
        elif event.kind == "gripper" and event.gripper_closed is False and self.held_at_release is None:
            self.held_at_release = self.device.finger_contacts("cube") == 2
        elif event.kind == "gripper_done" and event.gripper_closed is False and self.t_release_end is None:
            self.t_release_end = event.time_s

    def result(self, index: int) -> CycleResult:
        """A cycle the replay finished, judged by where the cube came to rest."""
        pos, _ = self.device.object_pose("cube")
        error_m = float(np.linalg.norm(pos[:2] - self.target_xy))
        half = 0.5 * float(self.cube.size_m[2])
        # resting flat on the table: centre at half the edge, top face up
        height_off_m = float(pos[2]) - half
        upright = abs(height_off_m) < 0.005
        tolerance_m = self.scene.target_tolerance_m
        reason: str | None = None
        if self.max_rise_m < LIFT_MIN_M:
            outcome = "not_picked"
            reason = (f"the cube rose {max(self.max_rise_m, 0.0) * 1000:.0f} mm at most (a pick lifts it "
                      f"{LIFT_MIN_M * 1000:.0f} mm or more); {self.grasp_contacts} finger(s) on it when the "
                      "gripper closed")
        elif not self.held_at_release:
            outcome = "dropped"
            reason = ("the cube was lifted but not held between both fingers when the gripper opened"
                      if self.held_at_release is False else "the cube was lifted but the gripper never opened")
        elif error_m > tolerance_m or not upright:
            outcome = "outside_target"
            reason = (f"the cube rests {error_m * 1000:.1f} mm from the target (tolerance "
                      f"{tolerance_m * 1000:.0f} mm)" if error_m > tolerance_m else
                      f"the cube is not flat on the table (its centre {height_off_m * 1000:+.0f} mm off)")
        else:
            outcome = "success"
        cycle_time = (self.t_release_end - self.t_start
                      if self.t_start is not None and self.t_release_end is not None else None)
        return self._cycle_result(index, outcome, error_m, cycle_time, reason)

    def stopped(self, index: int, playback: PlaybackResult) -> CycleResult:
        """A cycle the replay did not finish: why it stopped, and where the cube was then."""
        pos, _ = self.device.object_pose("cube")
        error_m = float(np.linalg.norm(pos[:2] - self.target_xy))
        kind = "drift_watchdog" if playback.drift is not None else "playback_failed"
        return self._cycle_result(index, "stopped", error_m, None, playback.failed or "the replay stopped", kind,
                                  playback.drift.to_json() if playback.drift is not None else None)

    def refused(self, index: int, reason: str) -> CycleResult:
        """A cycle refused before anything moved (its adaptation or its preflight)."""
        pos, _ = self.device.object_pose("cube")
        return self._cycle_result(index, "refused", float(np.linalg.norm(pos[:2] - self.target_xy)), None, reason)

    def _cycle_result(self, index: int, outcome: str, error_m: float, cycle_time_s: float | None,
                      reason: str | None, stop_kind: str | None = None,
                      drift: dict[str, Any] | None = None) -> CycleResult:
        return CycleResult(index, outcome, error_m * 1000.0, cycle_time_s,
                           tuple(float(v) for v in self.start_m), self.max_rise_m,  # type: ignore[arg-type]
                           self.grasp_contacts, self.grasp_offset_mm, tuple(self.modes), self.judged_modes(),
                           reason, stop_kind, drift)


@dataclass(frozen=True)
class Placement:
    """Where a cycle's scene is set, as an operator placing the next part would: the cube (with
    the support it stands on) shifted and turned, the destination shifted."""

    cube_shift_m: tuple[float, float] = (0.0, 0.0)
    cube_turn_rad: float = 0.0
    target_shift_m: tuple[float, float] = (0.0, 0.0)


def draw_placements(cycles: int, seed: int, placement_noise_m: float, yaw_noise_deg: float,
                    move_target: bool) -> list[Placement]:
    """Every cycle's placement, drawn up front (so a cycle's scene does not depend on earlier ones):
    shifts uniform in a disc of placement_noise_m, turns uniform in ±yaw_noise_deg."""
    rng = np.random.default_rng(seed)
    return [draw_placement(rng, placement_noise_m, yaw_noise_deg, move_target) for _ in range(cycles)]


def draw_placement(rng: np.random.Generator, placement_noise_m: float, yaw_noise_deg: float,
                   move_target: bool) -> Placement:
    """One placement from rng: the cube's shift, its turn, then the destination's shift."""
    def shift() -> tuple[float, float]:
        if placement_noise_m <= 0:
            return (0.0, 0.0)
        r, phi = placement_noise_m * np.sqrt(rng.uniform()), rng.uniform(0.0, 2.0 * np.pi)
        return (float(r * np.cos(phi)), float(r * np.sin(phi)))

    cube = shift()
    turn = float(np.radians(rng.uniform(-yaw_noise_deg, yaw_noise_deg))) if yaw_noise_deg > 0 else 0.0
    target = shift() if move_target else (0.0, 0.0)
    return Placement(cube, turn, target)


def _yaw_matrix(yaw_rad: float) -> FloatArray:
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s], [s, c]])


def _support_of(scene: Scene, position_m: FloatArray, half_height_m: float) -> SceneObject | None:
    """The obstacle whose top an object at position_m stands on (None: the table)."""
    for obstacle in scene.obstacles:
        top_m = obstacle.position_m[2] + obstacle.half_extents_m[2]
        local_m = _yaw_matrix(obstacle.yaw_rad).T @ (position_m[:2] - np.asarray(obstacle.position_m[:2]))
        if (abs(position_m[2] - half_height_m - top_m) < 0.005
                and np.all(np.abs(local_m) <= obstacle.half_extents_m[:2])):
            return obstacle
    return None


def place_scene(arm: SimDevice, scene: Scene, placement: Placement, settle_s: float = 0.1) -> FloatArray:
    """Set the cube (and its support, which moves and turns with it, so the cube always stands on
    something) and the destination as the placement says; returns the destination's centre [m]."""
    cube = scene.get("cube")
    home_m = np.asarray(cube.position_m, dtype=float)
    shift = np.array([*placement.cube_shift_m, 0.0])
    turn = _yaw_matrix(placement.cube_turn_rad)
    support = _support_of(scene, home_m, float(cube.half_extents_m[2]))
    if support is not None:
        centre_m = np.asarray(support.position_m, dtype=float)
        moved = centre_m.copy()
        moved[:2] = home_m[:2] + shift[:2] + turn @ (centre_m[:2] - home_m[:2])
        arm.reset_object(support.name, moved, support.yaw_rad + placement.cube_turn_rad)
    arm.reset_object("cube", home_m + shift, cube.yaw_rad + placement.cube_turn_rad)
    target = scene.target
    assert target is not None
    target_m = np.asarray(target.position_m, dtype=float) + np.array([*placement.target_shift_m, 0.0])
    arm.reset_object(target.name, target_m, target.yaw_rad)
    arm.advance(settle_s)   # let the cube settle on its support
    return target_m


def replay_and_judge(demo: Demonstration, profile: RobotProfile, scene: Scene, cycles: int,
                     options: PlaybackOptions, placement_noise_m: float = 0.0, seed: int = 0,
                     settle_s: float = 0.5, yaw_noise_deg: float = 0.0, move_target: bool = False,
                     adapt: bool = False, object_poses: str = "sim", on_camera: Any = None
                     ) -> tuple[list[CycleResult], float]:
    """Play the demonstration once per cycle on a fresh Seed-B sim, the scene placed anew before
    each cycle; returns (cycles, sim seconds).

    adapt: each cycle replays the demonstration adapted to where the simulator has the objects
    (teach.adapt); a cycle whose adaptation or preflight is refused counts as "refused" with the
    reason, nothing having moved. A cycle the replay does not finish is judged "stopped" with the
    player's reason; the arm is then put back where the sim started it. A plain replay refused
    before its first cycle moved raises RuntimeError: every cycle would be refused alike.
    object_poses "camera": the adaptation reads the objects from the scene's workspace camera
    (calibrated once, then one image per cycle); ``on_camera`` is given its calibration check.
    """
    from handteach.devices.sim import SimDevice
    from handteach.devices.sim_object_poses import SimObjectPoses
    from handteach.robot.kinematics import RobotModel
    from handteach.robot.object_pose import ObjectPoseError
    from handteach.teach.adapt import AdaptError, adapt_to_source, scene_at

    placements = draw_placements(cycles, seed, placement_noise_m, yaw_noise_deg, move_target)
    moved = placement_noise_m > 0 or yaw_noise_deg > 0 or move_target
    results: list[CycleResult] = []
    arm = SimDevice(profile, scene=scene)
    arm.connect()
    model = RobotModel(profile)
    pose_source: Any = None
    # the scene is placed here, not restored to the recording's
    options = replace(options, restore_objects=False)
    try:
        start_q_rad = arm.state().q_rad.copy()
        if adapt and object_poses == "camera":
            from handteach.devices.cameras.sim_marker_poses import SimMarkerPoses

            pose_source = SimMarkerPoses(arm, scene, seed=seed)
            if on_camera is not None:
                on_camera(pose_source.calibration)
        else:
            pose_source = SimObjectPoses(arm)
        judge = CycleJudge(arm, scene, judge_modes=bool(demo.mode_sequence()))
        for cycle, placement in enumerate(placements):
            target_m = place_scene(arm, scene, placement)
            judge.reset(arm.object_pose("cube")[0], cycle)
            judge.target_xy = target_m[:2].copy()
            to_play, scene_now = demo, scene
            if adapt:
                try:
                    adapted, scene_now = adapt_to_source(demo, profile, scene, pose_source, model=model)
                except (AdaptError, ObjectPoseError) as exc:
                    results.append(judge.refused(cycle, str(exc)))
                    continue
                to_play = adapted.demo
            elif moved:
                scene_now = scene_at(scene, SimObjectPoses(arm).poses())
            approached = False

            def on_event(event: PlaybackEvent, index: int = cycle) -> None:
                nonlocal approached
                approached = approached or event.kind == "approach"
                judge.on_event(event)
                if event.kind == "cycle_done":
                    arm.advance(settle_s)
                    results.append(judge.result(index))

            outcome = Player(arm, options, scene=scene_now).play(to_play, cycles=1, on_event=on_event)
            if outcome.ok:
                continue
            if not approached:
                if not (adapt or moved) and cycle == 0:
                    raise RuntimeError(f"playback refused the demonstration: {outcome.failed}")
                results.append(judge.refused(cycle, outcome.failed or "refused"))
                continue
            results.append(judge.stopped(cycle, outcome))
            _reset_arm(arm, start_q_rad)
        sim_s = arm.sim_time_s
    finally:
        if pose_source is not None and hasattr(pose_source, "close"):
            pose_source.close()
        arm.disconnect()
    return results, sim_s


def _reset_arm(arm: SimDevice, start_q_rad: FloatArray) -> None:
    """After a stopped cycle the arm may hold the cube or press on the platform: back where the
    sim started it (gripper open), so the next cycle starts as the first did (its scene is placed anew)."""
    arm.open_gripper()
    arm.set_joint_positions_now(start_q_rad)     # the fingers follow the gripper target at once
    arm.advance(0.1)


OBJECT_POSE_SOURCES = ("sim", "camera")


def check_object_poses(config: ValidationConfig, scene: Scene) -> None:
    """ValueError when ``config.object_poses`` cannot serve this validation: an unknown source, a
    camera without --adapt (nothing would read it), a scene without a workspace camera or
    markers, or a destination moved that carries no marker (the camera cannot see where)."""
    if config.object_poses not in OBJECT_POSE_SOURCES:
        raise ValueError(f"object poses from {config.object_poses!r}: choose one of {', '.join(OBJECT_POSE_SOURCES)}")
    if config.object_poses != "camera":
        return
    from handteach.vision.markers import scene_object_markers

    if not config.adapt:
        raise ValueError("object poses from the camera are read by the adapted replay: add --adapt")
    if not any(c.name == "workspace" for c in scene.cameras):
        raise ValueError(f"scene {scene.name} has no workspace camera to find the objects with")
    marked = {m.object_name for m in scene_object_markers(scene)}
    if not marked:
        raise ValueError(f"scene {scene.name}: no object carries a marker for the camera to find")
    if config.move_target and scene.target is not None and scene.target.name not in marked:
        raise ValueError(f"--move-target: the destination '{scene.target.name}' carries no marker, so the camera "
                         "cannot see where it was moved")


def run_validation(config: ValidationConfig) -> ValidationResult:
    wall_start = time.perf_counter()
    profile = load_profile(config.robot)
    cartesian = profile.dof >= 6
    if profile.dof != 4 and not cartesian:
        # taught through the joint (Seed B) mapping of a 4-joint arm, or Cartesian on 6+ joints
        raise ValueError(f"the validation needs a 4-joint arm like the px100 or a 6+ joint arm like the panda, "
                         f"not {profile.display_name} ({profile.dof} joints)")
    scene = load_scene(config.scene or (CARTESIAN_SCENE if cartesian else "seed_b"))
    check_object_poses(config, scene)
    failed_grasps: list[str] = []
    with tempfile.TemporaryDirectory(prefix="handteach-validate-") as tmp:
        folder = config.demo_dir if config.demo_dir is not None else Path(tmp)
        if cartesian:
            path, record_sim_s, failed_grasps = record_cartesian_demonstration(profile, scene, folder, config.fps)
        else:
            path, record_sim_s = record_demonstration(profile, scene, folder, config.fps)
        demo = read_demonstration(path)
        checks: list[Any] = []
        cycles, replay_sim_s = replay_and_judge(demo, profile, scene, config.cycles, config.playback,
                                                config.placement_noise_m, config.seed, config.settle_s,
                                                config.yaw_noise_deg, config.move_target, config.adapt,
                                                config.object_poses, checks.append)
    wall_s = time.perf_counter() - wall_start
    return ValidationResult(config, cycles, path, len(demo.steps),
                            len(waypoint_indices(demo, config.playback.waypoint_spacing_rad)),
                            record_sim_s, record_sim_s + replay_sim_s, wall_s, scene.name,
                            "cartesian" if cartesian else "joint", tuple(demo.mode_sequence()),
                            tuple(failed_grasps), checks[0] if checks else None)
