"""A few source demonstrations made with the demo hand, as an operator would teach a handful: the
part (with its support) set out at a different place for each, the rest of the scene as its file
has it. The benchmark and the tests generate from these."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from handteach.robot.profile import load_profile
from handteach.robot.scene import Scene, load_scene
from handteach.runs.validation import record_cartesian_demonstration, record_demonstration

# where the part stands for each taught demonstration, from the scene file's place [m]
TEACHING_SHIFTS_M = ((0.0, 0.0), (0.02, -0.02), (-0.01, 0.02))   # each within the PX100's fixed-wrist reach
DEFAULT_SCENES = {"px100": "seed_b", "panda": "seed_b_panda"}


def shifted(scene: Scene, part: str, shift_m: tuple[float, float]) -> Scene:
    """The scene with the part, and the obstacle it stands on, shifted on the table."""
    obj = scene.get(part)
    moved = []
    for other in scene.objects:
        under = (other.role == "obstacle" and abs(other.position_m[0] - obj.position_m[0]) < 1e-6
                 and abs(other.position_m[1] - obj.position_m[1]) < 1e-6)
        if other.name == part or under:
            position = (other.position_m[0] + shift_m[0], other.position_m[1] + shift_m[1], other.position_m[2])
            other = replace(other, position_m=position)  # type: ignore[arg-type]
        moved.append(other)
    return replace(scene, objects=tuple(moved))


def teach_demonstrations(robot: str, folder: Path, count: int = 3, scene_name: str | None = None) -> list[Path]:
    """count demonstrations by the demo hand (at most len(TEACHING_SHIFTS_M)), saved in folder."""
    profile = load_profile(robot)
    base = load_scene(scene_name or DEFAULT_SCENES.get(robot, profile.default_scene))
    paths = []
    for i, shift_m in enumerate(TEACHING_SHIFTS_M[:count]):
        scene = shifted(base, "cube", shift_m)
        stem = f"taught-{robot}-{i + 1}"
        if profile.dof >= 6:
            path, _, _ = record_cartesian_demonstration(profile, scene, folder, stem=stem)
        else:
            path, _ = record_demonstration(profile, scene, folder, stem=stem)
        paths.append(Path(path))
    return paths


__all__ = ["TEACHING_SHIFTS_M", "shifted", "teach_demonstrations"]
