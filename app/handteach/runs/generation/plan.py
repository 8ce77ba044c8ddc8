"""What a generation starts from and what each of its attempts is: the source demonstrations
(checked once, refused by name), each attempt's scene drawn from its own seed, and the source
chosen for it.

Every attempt's draws come from ``(seed, attempt index)`` alone, so an attempt is the same
whichever worker runs it and whenever: a resumed or a distributed generation makes the same
episodes as one run straight through.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from handteach.paths import free_space_text, out_of_room
from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import ProfileError, RobotProfile, load_profile
from handteach.robot.scene import load_scene
from handteach.runs.validation import MAX_PLACEMENT_NOISE_M, Placement, draw_placement
from handteach.teach.adapt import AdaptError, AdaptOptions, find_segments, poses_then, smallest_turn
from handteach.teach.cross_arm import carry_onto_arm
from handteach.teach.demonstration import Demonstration
from handteach.teach.store import DemoFileError, read_demonstration, write_demonstration

SOURCE_CHOICES = ("nearest", "random")
# nearest source: a quarter turn of the part weighs as much as this shift [m per rad]
YAW_WEIGHT_M_PER_RAD = 0.05


class GenerationError(ValueError):
    """A generation refused before it starts: a source, an option or the output folder."""


@dataclass(frozen=True)
class GenerateConfig:
    count: int                          # kept episodes wanted
    out: Path
    placement_noise_m: float = 0.06     # the cube (with its support) shifted within a disc of this radius
    yaw_noise_deg: float = 45.0         # and turned by up to ± this
    move_target: bool = False           # the destination shifted within the same disc
    seed: int = 0
    robot: str | None = None            # None: the demonstrations' arm
    workers: int = 0                    # 0: the machine's cores
    choice: str = "nearest"             # which source an attempt adapts: nearest in object pose, or random
    # give up when this many attempts per wanted episode have not made the count
    max_attempts_per_episode: float = 5.0

    def check(self) -> None:
        if self.count <= 0:
            raise GenerationError(f"--count must be at least 1, not {self.count}")
        if not 0 <= self.placement_noise_m <= MAX_PLACEMENT_NOISE_M:
            raise GenerationError(f"--placement-noise is 0 … {MAX_PLACEMENT_NOISE_M:g} m, "
                                  f"not {self.placement_noise_m:g}")
        if not 0 <= self.yaw_noise_deg <= 180:
            raise GenerationError(f"--yaw-noise is 0 … 180 degrees, not {self.yaw_noise_deg:g}")
        if self.workers < 0:
            raise GenerationError(f"--workers must be 1 or more (0: the machine's cores), not {self.workers}")
        if self.choice not in SOURCE_CHOICES:
            raise GenerationError(f"--choose is one of {', '.join(SOURCE_CHOICES)}, not {self.choice!r}")

    def settings(self) -> dict[str, Any]:
        """What decides the episodes (a resumed run must have the same)."""
        return {"placement_noise_m": self.placement_noise_m, "yaw_noise_deg": self.yaw_noise_deg,
                "move_target": self.move_target, "seed": self.seed, "choice": self.choice}


@dataclass(frozen=True)
class SourceDemo:
    """A demonstration a generation starts from, with where its grasped object stood."""

    name: str
    path: Path
    robot: str
    scene: str
    modality: str
    object_name: str
    object_xy_m: tuple[float, float]
    object_yaw_rad: float
    made_on: str = ""                  # the arm it was taught on, where it was carried onto this one

    @property
    def source_robot(self) -> str:
        return self.made_on or self.robot

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "path": str(self.path), "robot": self.robot, "source_robot": self.source_robot,
                "scene": self.scene,
                "object": self.object_name, "object_xy_m": [round(v, 5) for v in self.object_xy_m],
                "object_yaw_deg": round(float(np.degrees(self.object_yaw_rad)), 2)}


def load_sources(paths: list[Path], robot: str | None,
                 carried_dir: Path | None = None) -> tuple[str, str, list[SourceDemo]]:
    """The source demonstrations checked: each readable, undamaged and with a grasp, all of one arm
    (or --robot) and one scene. Returns (arm, scene, sources); GenerationError names the first
    that cannot serve. With --robot, another arm's demonstrations are carried onto it (written to
    carried_dir, in the arm's default scene)."""
    if not paths:
        raise GenerationError("no demonstration to generate from")
    read = []
    for path in paths:
        try:
            demo = read_demonstration(path)
        except (DemoFileError, OSError, ValueError) as exc:
            raise GenerationError(f"{path.name}: cannot be read ({exc})") from None
        if demo.recovered:
            raise GenerationError(f"{path.name}: damaged ({demo.damage}); generate from whole recordings only")
        if not demo.steps:
            raise GenerationError(f"{path.name}: holds no steps")
        read.append((path, demo))
    arms: dict[str, list[str]] = {}
    for path, demo in read:
        arms.setdefault(demo.info.robot, []).append(path.stem)
    if robot is None and len(arms) > 1:
        listed = "; ".join(f"{arm}: {', '.join(names)}" for arm, names in sorted(arms.items()))
        raise GenerationError(f"the demonstrations are of more than one arm ({listed}): choose the arm with --robot")
    arm = robot or next(iter(arms))
    try:
        profile = load_profile(arm)
    except (ProfileError, FileNotFoundError) as exc:
        raise GenerationError(f"--robot {arm}: {exc}") from None
    model = RobotModel(profile)
    sources = []
    scenes: dict[str, list[str]] = {}
    for path, demo in read:
        made_on = ""
        if demo.info.robot != arm:
            if carried_dir is None:
                raise GenerationError(f"{path.name}: recorded on {demo.info.robot}, not {arm}")
            path, demo = _carried(path, demo, profile, carried_dir)
            made_on = demo.info.provenance.get("carried_from_robot", "")
        scene_name = demo.info.scene or profile.default_scene
        scenes.setdefault(scene_name, []).append(path.stem)
        try:
            scene = load_scene(scene_name)
        except (FileNotFoundError, ValueError) as exc:
            raise GenerationError(f"{path.name}: its scene {scene_name!r} cannot be loaded ({exc})") from None
        if scene.target is None or not scene.graspables:
            raise GenerationError(f"{path.name}: its scene {scene_name!r} has no part and destination to generate with")
        try:
            segments = find_segments(demo, model, scene)
        except AdaptError as exc:
            raise GenerationError(f"{path.name}: {exc}") from None
        if segments.release_index is None:
            raise GenerationError(f"{path.name}: the gripper never lets the part go; there is no placing to generate")
        then = poses_then(demo, segments, scene)[segments.object_name]
        sources.append(SourceDemo(path.stem, path, arm, scene_name, demo.info.modality, segments.object_name,
                                  (float(then.position_m[0]), float(then.position_m[1])), float(then.yaw_rad),
                                  made_on))
    if len(scenes) > 1:
        listed = "; ".join(f"{name}: {', '.join(names)}" for name, names in sorted(scenes.items()))
        raise GenerationError(f"the demonstrations were made in more than one scene ({listed}): generate each apart")
    return arm, next(iter(scenes)), sources


def _carried(path: Path, demo: Demonstration, profile: RobotProfile, folder: Path) -> tuple[Path, Demonstration]:
    """Another arm's demonstration carried onto this arm's default scene, saved in folder."""
    try:
        source_profile = load_profile(demo.info.robot)
        source_scene = load_scene(demo.info.scene or source_profile.default_scene)
        carried = carry_onto_arm(demo, source_profile, source_scene, profile, load_scene(profile.default_scene))
    except (AdaptError, ProfileError, FileNotFoundError, ValueError) as exc:
        raise GenerationError(f"{path.name}: cannot be carried onto {profile.name}: {exc}") from None
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / f"{path.stem}-on-{profile.name}.mcap"
    out.unlink(missing_ok=True)          # made again alike on a resume
    try:
        write_demonstration(out, carried)
    except OSError as exc:
        out.unlink(missing_ok=True)
        room = out_of_room(exc)
        what = f"{room} ({free_space_text(folder)})" if room else (exc.strerror or str(exc))
        raise GenerationError(f"cannot write {out.name} in {folder}: {what}; nothing was generated") from None
    return out, read_demonstration(out)


@dataclass(frozen=True)
class AttemptPlan:
    """One attempt: its scene and the source it adapts."""

    index: int
    placement: Placement
    source: SourceDemo
    part_xy_m: tuple[float, float]      # where the part stands in this attempt's scene
    part_yaw_rad: float
    distance_from_source_m: float       # the part's shift from where the source found it


def plan_attempt(config: GenerateConfig, index: int, scene_name: str, sources: list[SourceDemo]) -> AttemptPlan:
    """Attempt ``index``'s scene and source, from (seed, index) alone."""
    rng = np.random.default_rng([config.seed, index])
    placement = draw_placement(rng, config.placement_noise_m, config.yaw_noise_deg, config.move_target)
    scene = load_scene(scene_name)
    part = scene.get(sources[0].object_name)
    xy = (float(part.position_m[0] + placement.cube_shift_m[0]), float(part.position_m[1] + placement.cube_shift_m[1]))
    yaw = float(part.yaw_rad + placement.cube_turn_rad)

    def distance_m(source: SourceDemo) -> float:
        return float(np.hypot(xy[0] - source.object_xy_m[0], xy[1] - source.object_xy_m[1]))

    def cost(source: SourceDemo) -> float:
        turn = smallest_turn(yaw - source.object_yaw_rad, AdaptOptions().box_symmetry_rad)
        return distance_m(source) + YAW_WEIGHT_M_PER_RAD * abs(turn)

    if config.choice == "random":
        source = sources[int(rng.integers(len(sources)))]
    else:
        source = min(sources, key=cost)
    return AttemptPlan(index, placement, source, xy, yaw, distance_m(source))


__all__ = ["GenerateConfig", "GenerationError", "SourceDemo", "AttemptPlan", "SOURCE_CHOICES", "load_sources",
           "plan_attempt"]
