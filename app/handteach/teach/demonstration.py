"""What a recorded demonstration holds.

Each step is what Seed B records: the joint command of the arm group and whether the
gripper is closed, with its time since the recording started. Beside the steps a
recording keeps the raw hand observations it was made from and the context needed to
trust it later: robot, joint names, the mapping and calibration in use, app version,
creation time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from handteach.hand.landmarks import NUM_LANDMARKS, HandObservation
from handteach.teach.camera_record import CameraTrack, measure_camera
from handteach.teach.integrity import RecordingIntegrity, measure_integrity, observation_stamp

FloatArray = NDArray[np.float64]


# the grasp modes a step may carry (teach.modes.Mode values; kept here so reading needs no machine)
STEP_MODES = ("approach", "grasp", "transport", "release")


class DemonstrationError(ValueError):
    """A demonstration's content is inconsistent (wrong joint count, NaN, time going back)."""


@dataclass(frozen=True)
class ObjectPose:
    """Where a movable scene object was: position [m] and quaternion (x, y, z, w), arm base frame."""

    position_m: FloatArray
    quaternion_xyzw: FloatArray

    def to_json(self) -> list[float]:
        return [round(float(v), 6) for v in (*self.position_m, *self.quaternion_xyzw)]

    @classmethod
    def from_json(cls, raw: Any) -> ObjectPose:
        try:
            values = np.asarray(raw, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            values = np.zeros(0)
        if values.shape != (7,) or not np.all(np.isfinite(values)):
            raise DemonstrationError("an object pose needs 7 finite numbers (x y z qx qy qz qw)")
        return cls(values[:3], values[3:])


@dataclass(frozen=True)
class DemoStep:
    """One recorded arm command, and (optionally) what the arm and scene were doing then."""

    t_s: float                  # since the recording started [s]
    q_rad: FloatArray           # arm group, profile joint order
    gripper_closed: bool
    # optional, written when the device could tell (the sim always can); older files lack them
    measured_q_rad: FloatArray | None = None     # the arm's joint positions when the command left
    gripper_width_m: float | None = None         # measured finger opening
    objects: dict[str, ObjectPose] = field(default_factory=dict)   # movable objects' poses
    # the grasp mode (approach | grasp | transport | release) when recorded through the mode
    # machine; None in recordings without it (older files, the joint mapping without a scene)
    mode: str | None = None
    grasp_margin: float | None = None   # the GWS margin during transport, where known
    # per-stage latency of the command [s] (landmarks, mapping, command, state); empty if unknown.
    # "state" ends when the measured joints first showed the command; missing when they never did
    latency_s: dict[str, float] = field(default_factory=dict)
    state_unseen: str | None = None     # why the joints never showed it (teach.latency.UNSEEN_REASONS)

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"t_s": float(self.t_s), "q_rad": [float(v) for v in self.q_rad],
                               "gripper_closed": bool(self.gripper_closed)}
        # written only when present: a step without them is byte-for-byte the old format
        if self.measured_q_rad is not None:
            out["measured_q_rad"] = [float(v) for v in self.measured_q_rad]
        if self.gripper_width_m is not None:
            out["gripper_width_m"] = float(self.gripper_width_m)
        if self.objects:
            out["objects"] = {name: pose.to_json() for name, pose in self.objects.items()}
        if self.mode is not None:
            out["mode"] = self.mode
        if self.grasp_margin is not None and math.isfinite(self.grasp_margin):
            out["grasp_margin"] = float(self.grasp_margin)
        if self.latency_s:
            out["latency_s"] = {k: round(float(v), 6) for k, v in self.latency_s.items() if math.isfinite(v)}
        if self.state_unseen is not None:
            out["state_unseen"] = self.state_unseen
        return out

    @classmethod
    def from_json(cls, raw: dict[str, Any]) -> DemoStep:
        q = np.asarray(raw["q_rad"], dtype=float)
        closed = raw["gripper_closed"]
        if not isinstance(closed, bool):
            raise DemonstrationError("gripper_closed must be true or false")
        measured = raw.get("measured_q_rad")
        width = raw.get("gripper_width_m")
        objects = raw.get("objects", {})
        if not isinstance(objects, dict):
            raise DemonstrationError("objects must map names to poses")
        mode = raw.get("mode")
        if mode is not None and mode not in STEP_MODES:
            raise DemonstrationError(f"unknown grasp mode {mode!r} (known: {', '.join(STEP_MODES)})")
        margin = raw.get("grasp_margin")
        if margin is not None and not isinstance(margin, int | float):
            raise DemonstrationError(f"grasp_margin must be a number, not {margin!r}")
        latency = raw.get("latency_s", {})
        if not isinstance(latency, dict):
            raise DemonstrationError("latency_s must be an object")
        unseen = raw.get("state_unseen")
        if unseen is not None and not isinstance(unseen, str):
            raise DemonstrationError(f"state_unseen must be a reason, not {unseen!r}")
        return cls(float(raw["t_s"]), q, closed,
                   None if measured is None else np.asarray(measured, dtype=float),
                   None if width is None else float(width),
                   {str(name): ObjectPose.from_json(pose) for name, pose in objects.items()},
                   mode=mode, grasp_margin=None if margin is None else float(margin),
                   latency_s={str(k): float(v) for k, v in latency.items()}, state_unseen=unseen)

    def with_state_seen(self, state_s: float | None, unseen: str | None) -> DemoStep:
        """This step once its command's last stage is known: its latency, or why it was never seen."""
        if state_s is not None:
            return replace(self, latency_s={**self.latency_s, "state": float(state_s)}, state_unseen=None)
        return replace(self, state_unseen=unseen or "unknown")


@dataclass(frozen=True)
class RecordedObservation:
    """A raw hand observation, timed like the steps."""

    t_s: float
    observation: HandObservation

    def to_json(self) -> dict[str, Any]:
        o = self.observation
        return {
            "t_s": float(self.t_s),
            "image_px": np.asarray(o.image_px, dtype=float).round(3).tolist(),
            "world_m": np.asarray(o.world_m, dtype=float).round(6).tolist(),
            "handedness": o.handedness,
            "score": float(o.score),
            "capture_time_s": float(o.capture_time_s),
            "image_size": [int(o.image_size[0]), int(o.image_size[1])],
            "frame_index": int(o.frame_index),
        }

    @classmethod
    def from_json(cls, raw: dict[str, Any]) -> RecordedObservation:
        image_px = np.asarray(raw["image_px"], dtype=float)
        world_m = np.asarray(raw["world_m"], dtype=float)
        if image_px.shape != (NUM_LANDMARKS, 3) or world_m.shape != (NUM_LANDMARKS, 3):
            raise DemonstrationError("a hand observation needs 21 landmarks")
        w, h = raw["image_size"]
        obs = HandObservation(
            image_px=image_px, world_m=world_m, handedness=str(raw["handedness"]),
            score=float(raw["score"]), capture_time_s=float(raw["capture_time_s"]),
            image_size=(int(w), int(h)), frame_index=int(raw.get("frame_index", -1)),
        )
        return cls(float(raw["t_s"]), obs)


MODALITIES = ("camera", "vr", "demo")


def source_modality(source: str) -> str:
    """How the hand was tracked, from a source spec: ``demo``, ``vr`` (a headset) or ``camera``
    (a webcam, video or image through MediaPipe); "" when the source is not known."""
    if not source:
        return ""
    if source == "demo":
        return "demo"
    if source == "vr" or source.startswith("vr:"):
        return "vr"
    return "camera"


@dataclass(frozen=True)
class DemoInfo:
    """Context of a recording, written before its first step."""

    robot: str
    joint_names: tuple[str, ...]
    app_version: str
    created_utc: str                          # ISO 8601
    source: str = ""                          # what the hand came from: webcam:0, a video, demo
    mapping: dict[str, Any] = field(default_factory=dict)       # name and parameters
    calibration: dict[str, Any] = field(default_factory=dict)   # camera → workspace, if any
    scene: str = ""                           # the sim's scene (objects' sizes, colours); "" unknown
    # camera, vr or demo: which way of tracking the hand made it, so modalities can be compared;
    # derived from source when not given (and for files written before it existed)
    modality: str = ""
    nominal_rate_hz: float | None = None      # the source's promised rate (camera fps): integrity compares
    # where the scene's objects were set out, by name (x y z qx qy qz qw, base frame), where that was
    # not the scene file's layout (a generated episode's scene); a simulator replay sets them out so
    layout: dict[str, ObjectPose] = field(default_factory=dict)
    # how a generated episode came about (its source demonstration, seed, placement); {} when taught
    provenance: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.modality:
            object.__setattr__(self, "modality", source_modality(self.source))
        elif self.modality not in MODALITIES:
            raise DemonstrationError(f"modality must be one of {', '.join(MODALITIES)}, not {self.modality!r}")

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"robot": self.robot, "joint_names": list(self.joint_names),
                               "app_version": self.app_version, "created_utc": self.created_utc,
                               "source": self.source, "mapping": self.mapping, "calibration": self.calibration,
                               "modality": self.modality}
        if self.scene:
            out["scene"] = self.scene
        if self.nominal_rate_hz is not None:
            out["nominal_rate_hz"] = float(self.nominal_rate_hz)
        if self.layout:
            out["layout"] = {name: pose.to_json() for name, pose in self.layout.items()}
        if self.provenance:
            out["provenance"] = self.provenance
        return out

    @classmethod
    def from_json(cls, raw: dict[str, Any]) -> DemoInfo:
        names = raw["joint_names"]
        if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
            raise DemonstrationError("joint_names must be a list of names")
        mapping = raw.get("mapping", {})
        calibration = raw.get("calibration", {})
        if not isinstance(mapping, dict) or not isinstance(calibration, dict):
            raise DemonstrationError("mapping and calibration must be objects")
        rate = raw.get("nominal_rate_hz")
        if rate is not None and not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
            raise DemonstrationError(f"nominal_rate_hz must be a positive number, not {rate}")
        layout = raw.get("layout", {})
        provenance = raw.get("provenance", {})
        if not isinstance(layout, dict) or not isinstance(provenance, dict):
            raise DemonstrationError("layout and provenance must be objects")
        return cls(
            robot=str(raw["robot"]), joint_names=tuple(names), app_version=str(raw["app_version"]),
            created_utc=str(raw["created_utc"]), source=str(raw.get("source", "")),
            mapping=mapping, calibration=calibration, scene=str(raw.get("scene", "")),
            modality=str(raw.get("modality", "")), nominal_rate_hz=None if rate is None else float(rate),
            layout={str(name): ObjectPose.from_json(pose) for name, pose in layout.items()}, provenance=provenance,
        )


@dataclass
class Demonstration:
    """A recording: context, steps and the observations they came from."""

    info: DemoInfo
    steps: list[DemoStep] = field(default_factory=list)
    observations: list[RecordedObservation] = field(default_factory=list)
    # set by the reader: the file had no proper end and was read up to its damage
    recovered: bool = False
    damage: str | None = None
    # integrity figures as saved with the file (None: not saved, e.g. an interrupted recording)
    saved_integrity: dict[str, Any] | None = None
    # the workspace cameras recorded with it, by name: frame times only (the reader streams the pixels)
    cameras: dict[str, CameraTrack] = field(default_factory=dict)
    source_path: Path | None = None     # the file it was read from (its camera frames are read from there)

    @property
    def dof(self) -> int:
        return len(self.info.joint_names)

    @property
    def duration_s(self) -> float:
        return self.steps[-1].t_s - self.steps[0].t_s if self.steps else 0.0

    @property
    def gripper_events(self) -> int:
        """How many times the gripper state changes between steps."""
        return sum(1 for a, b in zip(self.steps, self.steps[1:], strict=False) if a.gripper_closed != b.gripper_closed)

    def mode_sequence(self) -> list[str]:
        """The grasp modes in the order the steps went through them (repeats collapsed)."""
        sequence: list[str] = []
        for step in self.steps:
            if step.mode is not None and (not sequence or sequence[-1] != step.mode):
                sequence.append(step.mode)
        return sequence

    def integrity(self) -> RecordingIntegrity:
        """As saved with the file, or measured now from the steps and observations."""
        if self.saved_integrity is not None:
            try:
                return RecordingIntegrity.from_json(self.saved_integrity)
            except (KeyError, TypeError, ValueError):
                pass   # an unreadable figure is measured again
        integrity = measure_integrity([s.t_s for s in self.steps],
                                      [observation_stamp(o.t_s, o.observation) for o in self.observations],
                                      self.info.nominal_rate_hz)
        if self.cameras:
            step_times = [s.t_s for s in self.steps]
            integrity = replace(
                integrity, cameras=tuple(measure_camera(track, step_times) for track in self.cameras.values()))
        return integrity

    def trimmed(self, trim_s: tuple[float, float] | None) -> Demonstration:
        """The steps (and observations) within [start, end] s since the first step; the same object
        when there is no trim. Times are kept as recorded."""
        if trim_s is None or not self.steps:
            return self
        t0 = self.steps[0].t_s
        start, end = t0 + trim_s[0] - 1e-9, t0 + trim_s[1] + 1e-9
        steps = [s for s in self.steps if start <= s.t_s <= end]
        if not steps:
            raise DemonstrationError(f"the trim {trim_s[0]:g}–{trim_s[1]:g} s keeps no step")
        observations = [o for o in self.observations if start <= o.t_s <= end]
        cameras = {}
        for name, track in self.cameras.items():
            skipped = sum(1 for t in track.times_s if t < start)
            cameras[name] = replace(track, times_s=[t for t in track.times_s if start <= t <= end],
                                    first_index=track.first_index + skipped)
        # the saved figures describe the whole file: the kept part is measured anew
        return Demonstration(self.info, steps, observations, self.recovered, self.damage, None, cameras,
                             self.source_path)

    def q_array(self) -> FloatArray:
        return np.array([s.q_rad for s in self.steps], dtype=float).reshape(len(self.steps), self.dof)

    def check_step(self, step: DemoStep) -> None:
        """Raise DemonstrationError unless the step can follow the ones already held."""
        if step.q_rad.shape != (self.dof,):
            raise DemonstrationError(f"step has {step.q_rad.size} joints, the robot {self.dof}")
        if not np.all(np.isfinite(step.q_rad)) or not math.isfinite(step.t_s):
            raise DemonstrationError("step holds a non-finite value")
        if step.measured_q_rad is not None and (step.measured_q_rad.shape != (self.dof,)
                                                or not np.all(np.isfinite(step.measured_q_rad))):
            raise DemonstrationError(f"step's measured joints are not {self.dof} finite values")
        if step.gripper_width_m is not None and not math.isfinite(step.gripper_width_m):
            raise DemonstrationError("step's gripper width is not finite")
        if self.steps and step.t_s < self.steps[-1].t_s:
            raise DemonstrationError("step time goes backwards")

    def append(self, step: DemoStep) -> None:
        self.check_step(step)
        self.steps.append(step)
