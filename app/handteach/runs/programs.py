"""A program with two branches, end to end in the simulator: the demo hand teaches two
pick-and-places to two destinations, then shows the gesture that chooses one, and the cube is
judged where it came to rest.

- Teach (as the validation does, through the whole hand pipeline): ``to_A`` in the Seed-B scene
  (the destination marker at A), ``to_B`` in the same scene with the destination at B.
- Run :data:`TWO_BRANCH_PROGRAM` (``choose``: thumbs up → ``play to_A``, victory → ``play to_B``,
  both adapted to where the cube is now) on a fresh Seed-B simulator, the demo hand making the
  gesture when the program starts waiting (:class:`~handteach.tracking.gesture_act.DemoGestureDirector`).
- Judge: the cube's centre against the chosen branch's destination, in the table plane, within
  the scene's tolerance (1 cm).

The simulator runs on its fast clock; the gestures come in wall time (about a second to hold).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from handteach.robot.profile import load_profile
from handteach.robot.scene import Scene, load_scene
from handteach.teach.program import Program, ProgramEvent, ProgramRun, ProgramRunner, RunnerOptions, parse_program
from handteach.teach.store import DemoLibrary

DESTINATION_B_M = (0.24, -0.02, 0.0)   # B: 13 cm from A, inside the PincherX-100's reach
TWO_BRANCH_PROGRAM = """\
name = "two destinations"
adapt = true
steps = [
    "gripper open",
    "choose 30",
    "  on thumbs_up",
    "    play to_A",
    "  on victory",
    "    play to_B",
    "end",
    "home",
]
"""
BRANCH_DEMOS = {"thumbs_up": "to_A", "victory": "to_B"}


def scene_with_destination(scene: Scene, position_m: tuple[float, float, float]) -> Scene:
    """The scene with its destination marker moved."""
    target = scene.target
    assert target is not None
    objects = tuple(replace(o, position_m=position_m) if o.name == target.name else o for o in scene.objects)
    return replace(scene, objects=objects)


def teach_two_destinations(folder: Path, robot: str = "px100") -> dict[str, tuple[float, float]]:
    """Record to_A and to_B into the library folder; returns each one's destination (x, y) [m]."""
    from handteach.runs.validation import record_demonstration

    profile = load_profile(robot)
    scene = load_scene("seed_b")
    assert scene.target is not None
    folder.mkdir(parents=True, exist_ok=True)
    record_demonstration(profile, scene, folder, stem="to_A")
    record_demonstration(profile, scene_with_destination(scene, DESTINATION_B_M), folder, stem="to_B")
    a = scene.target.position_m
    return {"to_A": (float(a[0]), float(a[1])), "to_B": (DESTINATION_B_M[0], DESTINATION_B_M[1])}


@dataclass
class BranchRun:
    gesture: str
    run: ProgramRun
    cube_m: tuple[float, float, float]
    errors_mm: dict[str, float] = field(default_factory=dict)   # cube centre to each destination
    chose: str | None = None

    def to_json(self) -> dict[str, Any]:
        return {"gesture": self.gesture, "outcome": self.run.outcome, "chose": self.chose,
                "error": self.run.error, "cube_m": [round(v, 4) for v in self.cube_m],
                "placement_error_mm": {k: round(v, 2) for k, v in self.errors_mm.items()},
                "wall_s": round(self.run.wall_s, 2), "ignored_gestures": len(self.run.ignored_gestures)}


def run_branch(program: Program, library: DemoLibrary, gesture: str, destinations: dict[str, tuple[float, float]],
               robot: str = "px100", log_path: Path | None = None,
               on_event: Callable[[ProgramEvent], None] | None = None) -> BranchRun:
    """One run of the program on a fresh Seed-B simulator, the demo hand showing ``gesture``
    whenever the program waits."""
    from handteach.devices.sim import SimDevice
    from handteach.tracking.gesture_act import DemoGestureDirector, GestureFeed
    from handteach.tracking.sources import DemoSource

    profile = load_profile(robot)
    scene = load_scene("seed_b")
    arm = SimDevice(profile, scene=scene, realtime=False)
    arm.connect()
    source = DemoSource(paced=True, render=False)
    source.open()
    director = DemoGestureDirector(source, [gesture] * 4)

    def events(event: ProgramEvent) -> None:
        if event.kind == "waiting":
            director.show_next()
        if on_event is not None:
            on_event(event)

    try:
        runner = ProgramRunner(program, arm, library, RunnerOptions(), on_event=events, log_path=log_path)
        feed = GestureFeed(source, runner.post_gesture)
        feed.start()
        try:
            record = runner.run()
        finally:
            feed.stop()
        arm.advance(0.5)
        cube = arm.object_pose("cube")[0]
    finally:
        arm.disconnect()
        source.close()
    errors = {name: float(np.hypot(cube[0] - xy[0], cube[1] - xy[1])) * 1000.0 for name, xy in destinations.items()}
    chose = record.branches[0]["chose"] if record.branches else None
    return BranchRun(gesture, record, (float(cube[0]), float(cube[1]), float(cube[2])), errors, chose)


def two_branch_run(folder: Path, robot: str = "px100") -> dict[str, Any]:
    """Teach both demonstrations, run the program once per branch; the figures as JSON."""
    started = time.perf_counter()
    library = DemoLibrary(folder)
    destinations = teach_two_destinations(folder, robot)
    program, problems = parse_program(TWO_BRANCH_PROGRAM, library.names(), name="two destinations")
    if program is None:
        raise RuntimeError("; ".join(str(p) for p in problems))
    runs = [run_branch(program, library, gesture, destinations, robot, folder / "two.runs.jsonl")
            for gesture in BRANCH_DEMOS]
    tolerance_mm = load_scene("seed_b").target_tolerance_m * 1000.0
    out = {"robot": robot, "tolerance_mm": tolerance_mm, "destinations_m": destinations,
           "branches": [r.to_json() for r in runs],
           "placed": {r.gesture: r.errors_mm[BRANCH_DEMOS[r.gesture]] <= tolerance_mm for r in runs},
           "wall_s": round(time.perf_counter() - started, 1)}
    return out
