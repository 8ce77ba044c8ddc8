"""Programs: the file's checks by line, the runner's safety rules, and the two-branch goal in the
simulator (the demo hand teaches two destinations, then makes the gesture that chooses one)."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from handteach.hand.gesture_hold import GestureEvent
from handteach.teach.program import (
    Choose,
    ProgramEvent,
    ProgramRunner,
    Repeat,
    check_program,
    parse_program,
    read_run_log,
)

DEMOS = ["to_A", "to_B"]


def program_text(*steps: str, head: str = "") -> str:
    body = ",\n".join(f'    "{s}"' for s in steps)
    return f"{head}steps = [\n{body},\n]\n"


def lines_of(text: str, demos: list[str] | None = DEMOS) -> dict[int, str]:
    return {p.line: p.message for p in check_program(text, demos)}


# -- program check ----------------------------------------------------------------------------
def test_a_good_program_parses_with_its_lines_and_nesting() -> None:
    text = program_text("home", "choose 20", "  on thumbs_up", "    play to_A", "  on victory", "    play to_B",
                        "  on timeout", "    home", "end", "repeat until gesture fingers_3", "  pause 1s", "end",
                        head='name = "sort"\nadapt = true\n')
    program, problems = parse_program(text, DEMOS)
    assert problems == [] and program is not None
    assert program.name == "sort" and program.adapt
    home, choose, repeat = program.steps
    assert isinstance(choose, Choose) and choose.line == 5 and choose.timeout_s == 20
    assert [(b.gesture, b.line) for b in choose.branches] == [("thumbs_up", 6), ("victory", 8)]
    assert choose.on_timeout is not None and choose.on_timeout.line == 10
    assert isinstance(repeat, Repeat) and repeat.until == "fingers_3" and repeat.line == 13
    assert [p.name for p in program.first_plays()] == ["to_A", "to_B"]


@pytest.mark.parametrize(("steps", "line", "words"), [
    (("home", "jump 3"), 3, "unknown step 'jump'"),
    (("play nowhere",), 2, "unknown demonstration 'nowhere'"),
    (("wait gesture wave",), 2, "unknown gesture 'wave'"),
    (("wait gesture open_palm",), 2, "teaching pose"),
    (("home", "repeat 3", "  home"), 3, "has no 'end'"),
    (("choose", "  on victory", "    home"), 2, "has no 'end'"),
    (("home", "end"), 3, "'end' without"),
    (("on thumbs_up",), 2, "no open 'choose'"),
    (("choose", "  home", "  on victory", "    home", "end"), 3, "must come after an 'on GESTURE'"),
    (("choose", "  on pointing", "    home", "  on fingers_1", "    home", "end"), 5, "same pose"),
    (("choose", "  on victory", "    home", "  on timeout", "    home", "end"), 5, "needs a choose with a timeout"),
    (("pause x",), 2, "needs one number of seconds"),
    (("pause -2",), 2, "cannot be negative"),
    (("repeat 2.5", "  home", "end"), 2, "whole number"),
    (("repeat 0", "  home", "end"), 2, "at least once"),
    (("repeat -1", "  home", "end"), 2, "at least once"),
    (("wait gesture victory -3",), 2, "more than 0 s"),
    (("wait gesture victory soon",), 2, "number of seconds"),
    (("choose -5", "  on victory", "    home", "end"), 2, "more than 0 s"),
    (("gripper half",), 2, "'gripper open' or 'gripper close'"),
    (("play",), 2, "needs the name"),
])
def test_program_check_names_each_bad_step_by_its_line(steps: tuple[str, ...], line: int, words: str) -> None:
    problems = lines_of(program_text(*steps))
    assert line in problems, problems
    assert words in problems[line]


def test_wrong_types_of_keys_and_steps_are_named_by_line() -> None:
    text = 'name = 3\nadapt = "yes"\nspeed = 2\nsteps = [\n    "home",\n    42,\n    ["play", "to_A"],\n]\n'
    problems = lines_of(text)
    assert "'name' is a text" in problems[1]
    assert "'adapt' is true or false" in problems[2]
    assert "unknown key 'speed'" in problems[3]
    assert "not int 42" in problems[6]
    assert "not list" in problems[7]
    assert "an array of step texts" in lines_of('steps = "home"\n')[1]
    assert "no 'steps'" in lines_of('name = "x"\n')[0]


def test_a_toml_error_names_its_line() -> None:
    problems = check_program('name = "x"\nsteps = [\n  "home"\n  "pause 1",\n]\n')
    assert len(problems) == 1 and problems[0].line in (3, 4) and "not TOML" in problems[0].message


def test_the_demonstrations_are_checked_only_when_a_library_is_given() -> None:
    assert check_program(program_text("play anything"), None) == []
    assert check_program(program_text("play anything"), []) != []


def test_program_check_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from handteach.cli import main

    good, bad = tmp_path / "good.toml", tmp_path / "bad.toml"
    good.write_text(program_text("home", "pause 0.5", "gripper close"))
    bad.write_text(program_text("home", "fly", "repeat 2", "  play ghost"))
    assert main(["program", "check", str(good), "--dir", str(tmp_path)]) == 0
    assert "ok" in capsys.readouterr().out
    assert main(["program", "check", str(bad), "--dir", str(tmp_path), "--json"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert not out["ok"]
    assert [p["line"] for p in out["problems"]] == [3, 4, 5]
    assert main(["program", "check", str(tmp_path / "missing.toml")]) == 2


# -- the runner without an arm that moves -------------------------------------------------------
def _null_runner(text: str, tmp_path: Path, **kwargs: object) -> tuple[ProgramRunner, list[ProgramEvent], object]:
    from handteach.devices.null import NullDevice
    from handteach.robot.profile import load_profile
    from handteach.teach.store import DemoLibrary

    program, problems = parse_program(text, None)
    assert program is not None, problems
    device = NullDevice(load_profile("px100"))
    device.connect()
    events: list[ProgramEvent] = []
    runner = ProgramRunner(program, device, DemoLibrary(tmp_path), on_event=events.append,
                           log_path=tmp_path / "runs.jsonl", **kwargs)  # type: ignore[arg-type]
    return runner, events, device


def _post_when_waiting(runner: ProgramRunner, events: list[ProgramEvent], gestures: list[str],
                       delay_s: float = 0.05) -> threading.Thread:
    """A hand that answers each wait with the next gesture of the list (its hold begun after the wait)."""
    def answer() -> None:
        answered = 0
        deadline = time.monotonic() + 10.0
        while answered < len(gestures) and time.monotonic() < deadline:
            waits = [e for e in events if e.kind == "waiting"]
            if len(waits) > answered:
                time.sleep(delay_s)
                now = time.monotonic()
                runner.post_gesture(GestureEvent(gestures[answered], now, now - 0.01, 0.9, "Right"))
                answered += 1
            time.sleep(0.01)

    thread = threading.Thread(target=answer, daemon=True)
    thread.start()
    return thread


def test_a_choose_runs_the_branch_of_the_gesture_and_logs_it(tmp_path: Path) -> None:
    text = program_text("choose 5", "  on thumbs_up", "    pause 0.01", "  on victory", "    pause 0.02", "end",
                        "wait gesture fingers_3 5")
    runner, events, _ = _null_runner(text, tmp_path)
    _post_when_waiting(runner, events, ["victory", "fingers_3"])
    record = runner.run()
    assert record.outcome == "done", record.error
    assert record.branches == [{"line": 2, "chose": "victory", "branch_line": 5}]
    waiting = [e for e in events if e.kind == "waiting"]
    assert waiting[0].gestures == ("thumbs_up", "victory") and waiting[0].timeout_s == 5
    assert waiting[1].gestures == ("fingers_3",)
    assert [s["line"] for s in record.steps if s["line"]] == [2, 6, 8]
    logged = read_run_log(tmp_path / "runs.jsonl")
    assert logged[-1]["outcome"] == "done" and logged[-1]["branches"][0]["chose"] == "victory"


def test_a_lost_hand_while_waiting_just_waits_then_the_timeout_branch_runs(tmp_path: Path) -> None:
    text = program_text("choose 0.4", "  on thumbs_up", "    pause 0.01", "  on timeout", "    pause 0.01",
                        "end", "wait gesture thumbs_down 0.3")
    runner, _, _ = _null_runner(text, tmp_path)
    started = time.monotonic()
    record = runner.run()
    assert record.branches[0]["chose"] == "timeout" and record.branches[0]["branch_line"] == 5
    assert record.outcome == "timeout" and record.error_line == 8
    assert time.monotonic() - started >= 0.65


def test_a_gesture_shown_before_the_wait_does_not_answer_it(tmp_path: Path) -> None:
    runner, _, _ = _null_runner(program_text("pause 0.3", "wait gesture thumbs_up 0.4"), tmp_path)
    now = time.monotonic()
    runner.post_gesture(GestureEvent("thumbs_up", now, now - 0.5, 0.9, "Right"))
    assert runner.run().outcome == "timeout"


def test_repeat_n_and_repeat_until_a_gesture(tmp_path: Path) -> None:
    text = program_text("repeat 3", "  pause 0.01", "end", "repeat until gesture fingers_3", "  pause 0.15", "end")
    runner, events, _ = _null_runner(text, tmp_path)

    def show_after_a_while() -> None:
        time.sleep(0.4)
        now = time.monotonic()
        runner.post_gesture(GestureEvent("fingers_3", now, now - 0.01, 0.9, "Right"))

    threading.Thread(target=show_after_a_while, daemon=True).start()
    record = runner.run()
    assert record.outcome == "done"
    counts = {s["line"]: s.get("iterations") for s in record.steps if s["step"].startswith("repeat")}
    assert counts[2] == 3 and counts[5] >= 2


def test_stop_while_waiting_ends_the_program_and_holds_the_arm(tmp_path: Path) -> None:
    runner, events, device = _null_runner(program_text("home", "wait gesture thumbs_up"), tmp_path)
    held = []
    device.stop = lambda: held.append(time.monotonic())  # type: ignore[attr-defined]

    def stop_when_waiting() -> None:
        while not any(e.kind == "waiting" for e in events):
            time.sleep(0.01)
        time.sleep(0.1)
        runner.stop()

    threading.Thread(target=stop_when_waiting, daemon=True).start()
    started = time.monotonic()
    record = runner.run()
    assert record.outcome == "stopped" and time.monotonic() - started < 5.0
    assert held, "the arm was not told to hold"
    assert device.arm_control.owner is None     # control handed back once the program ended


def test_the_program_holds_the_arm_control_so_live_commands_are_refused(tmp_path: Path) -> None:
    runner, events, device = _null_runner(program_text("pause 0.3"), tmp_path)
    seen: list[bool] = []

    def try_live() -> None:
        while not any(e.kind == "step" for e in events):
            time.sleep(0.005)
        with device.arm_control.commanding("live") as allowed:   # type: ignore[attr-defined]
            seen.append(allowed)

    threading.Thread(target=try_live, daemon=True).start()
    assert runner.run().outcome == "done"
    assert seen == [False]


# -- in the simulator ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def taught(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, tuple[float, float]]]:
    from handteach.runs.programs import teach_two_destinations

    folder = tmp_path_factory.mktemp("programs")
    return folder, teach_two_destinations(folder)


@pytest.mark.parametrize("gesture", ["thumbs_up", "victory"])
def test_two_branches_chosen_by_the_demo_hand_place_the_cube_on_their_destinations(taught, gesture: str) -> None:
    from handteach.runs.programs import BRANCH_DEMOS, TWO_BRANCH_PROGRAM, run_branch
    from handteach.teach.store import DemoLibrary

    folder, destinations = taught
    library = DemoLibrary(folder)
    program, problems = parse_program(TWO_BRANCH_PROGRAM, library.names())
    assert program is not None, problems
    result = run_branch(program, library, gesture, destinations, log_path=folder / f"{gesture}.runs.jsonl")
    assert result.run.outcome == "done", result.run.error
    assert result.chose == gesture
    wanted, other = BRANCH_DEMOS[gesture], next(n for n in DEMOS if n != BRANCH_DEMOS[gesture])
    assert result.errors_mm[wanted] < 10.0, result.to_json()
    assert result.errors_mm[other] > 100.0
    assert abs(result.cube_m[2] - 0.02) < 0.005          # resting flat on the table
    logged = read_run_log(folder / f"{gesture}.runs.jsonl")[-1]
    assert logged["branches"][0]["chose"] == gesture and logged["steps"][0]["step"] == "preflight"


def _sim_runner(folder: Path, text: str, events: list[ProgramEvent]) -> tuple[ProgramRunner, object]:
    from handteach.devices.sim import SimDevice
    from handteach.robot.profile import load_profile
    from handteach.robot.scene import load_scene
    from handteach.teach.store import DemoLibrary

    library = DemoLibrary(folder)
    program, problems = parse_program(text, library.names())
    assert program is not None, problems
    arm = SimDevice(load_profile("px100"), scene=load_scene("seed_b"), realtime=False)
    arm.connect()
    return ProgramRunner(program, arm, library, on_event=events.append, log_path=folder / "sim.runs.jsonl"), arm


def test_stop_while_playing_holds_the_arm_at_once(taught) -> None:
    folder, destinations = taught
    events: list[ProgramEvent] = []
    runner, arm = _sim_runner(folder, program_text("play to_A", "home"), events)
    try:
        def stop_mid_replay() -> None:
            # six seconds of sim time into the replay (it lasts about 19 s): on the fast clock the
            # wall time it takes depends on the machine's load
            while not any(e.kind == "replay" for e in events):
                time.sleep(0.005)
            t0 = arm.sim_time_s
            while arm.sim_time_s < t0 + 6.0:
                time.sleep(0.005)
            runner.stop()

        threading.Thread(target=stop_mid_replay, daemon=True).start()
        record = runner.run()
        assert record.outcome == "stopped"
        assert record.replays[0]["stopped"]
        assert not any(s["step"] == "home" for s in record.steps)      # nothing after the STOP
        q_stop = arm.state().q_rad.copy()
        arm.advance(1.0)
        assert float(np.max(np.abs(arm.state().q_rad - q_stop))) < 0.02      # it holds there
        cube = arm.object_pose("cube")[0]
        assert np.hypot(cube[0] - destinations["to_A"][0], cube[1] - destinations["to_A"][1]) > 0.05
    finally:
        arm.disconnect()


def test_gestures_made_during_a_replay_are_ignored(taught) -> None:
    folder, _ = taught
    events: list[ProgramEvent] = []
    runner, arm = _sim_runner(folder, program_text("play to_A", "wait gesture thumbs_up 0.5"), events)
    posted: list[float] = []

    def gesture_during_replay() -> None:
        while not any(e.kind == "replay" for e in events):
            time.sleep(0.005)
        t0 = arm.sim_time_s
        while arm.sim_time_s < t0 + 3.0:      # well into the replay, whatever the machine's load
            time.sleep(0.005)
        now = time.monotonic()
        runner.post_gesture(GestureEvent("thumbs_up", now, now - 0.5, 0.9, "Right"))
        posted.append(now)

    try:
        threading.Thread(target=gesture_during_replay, daemon=True).start()
        record = runner.run()
    finally:
        arm.disconnect()
    assert posted and record.replays[0]["ok"]
    assert record.outcome == "timeout"         # the wait after the replay was not answered by it
    assert [g["gesture"] for g in record.ignored_gestures] == ["thumbs_up"]


def test_a_refused_first_replay_moves_nothing(taught) -> None:
    folder, _ = taught
    events: list[ProgramEvent] = []
    runner, arm = _sim_runner(folder, program_text("gripper close", "home", "play to_A"), events)
    try:
        arm.reset_object("cube", np.array([0.45, 0.35, 0.02]), 0.0)     # far out of the PX100's reach
        arm.advance(0.2)
        q0 = arm.state().q_rad.copy()
        width0 = arm.state().gripper_width_m
        record = runner.run()
        assert record.outcome == "failed" and record.error_line == 4, record.error
        assert "nothing moved" in (record.error or "")
        assert [s["step"] for s in record.steps] == []
        arm.advance(1.0)
        assert float(np.max(np.abs(arm.state().q_rad - q0))) < 1e-3
        assert abs(arm.state().gripper_width_m - width0) < 1e-3
    finally:
        arm.disconnect()
