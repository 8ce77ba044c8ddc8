"""Programs: demonstrations, gripper moves and pauses strung together, chosen by hand gestures.

The file
--------
A program is a TOML file. Its steps are an array of strings, one step a string, so that every
step has a line of its own and every problem can name it::

    name = "sort by gesture"          # optional; the file's stem otherwise
    adapt = true                      # replays adapted to where the objects are now (default true)
    steps = [
        "home",
        "gripper open",
        "repeat 3",
        "  choose 20",                # wait up to 20 s for one of the gestures below
        "    on thumbs_up",
        "      play to_A",
        "    on victory",
        "      play to_B",
        "    on timeout",
        "      home",
        "  end",
        "  pause 1.5",
        "end",
        "wait gesture thumbs_down",
        "repeat until gesture fingers_3",
        "  play shake",
        "  pause 2",
        "end",
    ]

Steps (indentation inside the strings is for the reader only; blocks close with ``end``):

``play NAME``                      replay the demonstration NAME of the library (the rest of the line)
``home``                           the arm to its home pose
``gripper open`` / ``gripper close``
``pause S``                        hold still for S seconds (S ≥ 0)
``wait gesture G [S]``             wait until gesture G is held; with S: at most S seconds (S > 0), then
                                   the program ends with the outcome ``timeout``
``choose [S]`` … ``end``           wait for one of the gestures of its ``on G`` branches and run that
                                   branch; with S, after S seconds the ``on timeout`` branch runs (none:
                                   the program goes on after the ``end``)
``repeat N`` … ``end``             the body N times (N ≥ 1, a whole number)
``repeat until gesture G`` … ``end``  the body again and again; the loop ends after an iteration in
                                   which G was held while the arm stood still (a ``pause`` in the body
                                   gives the operator the time to show it)

G is one of :data:`~handteach.hand.gestures.PROGRAM_GESTURES`; the teaching poses (``open_palm``,
``fist``) are refused, and so is a ``choose`` that offers one pose under two names (``pointing``
and ``fingers_1``, ``victory`` and ``fingers_2``). A number may end in ``s`` (``pause 1.5s``).

:func:`check_program` reads a file and lists every problem with its line: TOML that does not
parse, a key it does not know or of the wrong type, an unknown step, demonstration or gesture,
an argument of the wrong type or sign, a block without its ``end``, an ``end`` or ``on`` out of
place.

Running one (:class:`ProgramRunner`)
------------------------------------
- **Nothing moves before the preflight**: the replays the program may come to first (the first
  ``play`` of each path through the first ``choose``) are loaded, adapted where ``adapt = true``
  and checked against the arm and the scene before the first step; a refusal ends the run with
  the step's line, the arm untouched. Every replay is then checked again by the player just
  before it moves (and a real arm's first replay of a recording is rehearsed in the simulator).
- **Live control off**: the runner holds the arm's control (``ArmControl``) for the whole run,
  under the replay's name, so no live command reaches the arm between its steps either.
- **Gestures made while the arm moves are ignored**: an event posted during a replay (or a home
  or gripper move), or whose hold began during one, is dropped and counted; it can neither
  answer a wait nor choose a branch. A wait only takes gestures fired after it began. A hand
  lost while waiting just means no gesture: the wait goes on (till its timeout).
- **STOP**: :meth:`ProgramRunner.stop` from any thread ends the program at once: a replay stops
  (the player holds the arm), a wait or pause ends, the arm is told to hold.
- **Log**: each run is one JSON line (steps with their lines, the branches taken, the gestures
  ignored, the outcome) appended to ``<program>.runs.jsonl`` beside the file (or where the caller
  says).

Gesture events come from whatever watches the hand (:meth:`ProgramRunner.post_gesture`, safe from
any thread): a :class:`~handteach.hand.gesture_hold.GestureTracker` fed by the tracker's
observations. Their times are capture times, on the clock the runner is given (``time.monotonic``
by default, as the frame sources stamp them).
"""

from __future__ import annotations

import json
import queue
import re
import threading
import time
import tomllib
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from handteach.hand.gesture_hold import GestureEvent
from handteach.hand.gestures import COUNT_ALIASES, GESTURE_NAMES, PROGRAM_GESTURES
from handteach.teach.playback import PLAYBACK, PlaybackClock, PlaybackOptions, PlaybackResult, Player, clock_for

if TYPE_CHECKING:
    from handteach.devices.base import Device
    from handteach.robot.scene import Scene
    from handteach.teach.demonstration import Demonstration
    from handteach.teach.store import DemoLibrary

SUFFIX = ".toml"
RUN_LOG_SUFFIX = ".runs.jsonl"
STEP_WORDS = ("play", "home", "gripper", "pause", "wait", "choose", "on", "repeat", "end")
KEYS: dict[str, tuple[type, str]] = {
    "name": (str, "a text"),
    "description": (str, "a text"),
    "adapt": (bool, "true or false"),
    "steps": (list, "an array of step texts"),
}


# -- steps ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Play:
    line: int
    name: str            # a demonstration of the library

    def text(self) -> str:
        return f"play {self.name}"


@dataclass(frozen=True)
class Home:
    line: int

    def text(self) -> str:
        return "home"


@dataclass(frozen=True)
class Gripper:
    line: int
    close: bool

    def text(self) -> str:
        return f"gripper {'close' if self.close else 'open'}"


@dataclass(frozen=True)
class Pause:
    line: int
    seconds: float

    def text(self) -> str:
        return f"pause {self.seconds:g}"


@dataclass(frozen=True)
class WaitGesture:
    line: int
    gesture: str
    timeout_s: float | None = None     # None: wait as long as it takes

    def text(self) -> str:
        return f"wait gesture {self.gesture}" + (f" {self.timeout_s:g}" if self.timeout_s is not None else "")


@dataclass(frozen=True)
class Branch:
    line: int               # the ``on`` line
    gesture: str            # a program gesture, or "timeout"
    steps: tuple[Step, ...]


@dataclass(frozen=True)
class Choose:
    line: int
    timeout_s: float | None
    branches: tuple[Branch, ...]          # one per gesture, in the file's order
    on_timeout: Branch | None = None

    @property
    def gestures(self) -> tuple[str, ...]:
        return tuple(b.gesture for b in self.branches)

    def text(self) -> str:
        return "choose" + (f" {self.timeout_s:g}" if self.timeout_s is not None else "")


@dataclass(frozen=True)
class Repeat:
    line: int
    count: int | None                     # None: until the gesture
    until: str | None
    steps: tuple[Step, ...]

    def text(self) -> str:
        return f"repeat {self.count}" if self.count is not None else f"repeat until gesture {self.until}"


Step = Play | Home | Gripper | Pause | WaitGesture | Choose | Repeat


@dataclass(frozen=True)
class Program:
    name: str
    steps: tuple[Step, ...]
    adapt: bool = True
    description: str = ""
    path: Path | None = None      # the file it was read from (None: built in memory)

    def plays(self) -> list[Play]:
        """Every play step, in the file's order (nested ones too)."""
        return [s for s in walk(self.steps) if isinstance(s, Play)]

    def first_plays(self) -> list[Play]:
        """The replays the program may come to before any other: the first of each path."""
        found: list[Play] = []
        _first_plays(self.steps, found)
        return found

    def step_lines(self) -> dict[int, str]:
        """line -> the step's text (for a display that lights the step being run)."""
        lines: dict[int, str] = {}
        for step in walk(self.steps):
            lines[step.line] = step.text()
        return lines


def outline(steps: Sequence[Step], depth: int = 0) -> list[tuple[int, int, str]]:
    """(line, depth, text) of every step and branch, in the file's order: what a display lists."""
    rows: list[tuple[int, int, str]] = []
    for step in steps:
        rows.append((step.line, depth, step.text()))
        if isinstance(step, Repeat):
            rows.extend(outline(step.steps, depth + 1))
        elif isinstance(step, Choose):
            for branch in (*step.branches, *((step.on_timeout,) if step.on_timeout else ())):
                rows.append((branch.line, depth + 1, f"on {branch.gesture}"))
                rows.extend(outline(branch.steps, depth + 2))
    return rows


def walk(steps: Iterable[Step]) -> Iterable[Step]:
    """Every step, depth first, in the file's order."""
    for step in steps:
        yield step
        if isinstance(step, Repeat):
            yield from walk(step.steps)
        elif isinstance(step, Choose):
            for branch in (*step.branches, *((step.on_timeout,) if step.on_timeout else ())):
                yield from walk(branch.steps)


def _first_plays(steps: Sequence[Step], found: list[Play]) -> bool:
    """Adds the first play of every path through steps; True when every path has met one."""
    for step in steps:
        if isinstance(step, Play):
            found.append(step)
            return True
        if isinstance(step, Repeat) and _first_plays(step.steps, found):
            return True
        if isinstance(step, Choose):
            branches = [*step.branches, *((step.on_timeout,) if step.on_timeout else ())]
            every = all([_first_plays(b.steps, found) for b in branches])   # each branch, no short cut
            # a choose that may time out without a branch lets the path go on past it
            if every and (step.timeout_s is None or step.on_timeout is not None):
                return True
    return False


# -- reading and checking ---------------------------------------------------------------------
@dataclass(frozen=True)
class ProgramProblem:
    line: int           # 1-based line of the file (0: the file as a whole)
    message: str

    def __str__(self) -> str:
        return f"line {self.line}: {self.message}" if self.line else self.message

    def to_json(self) -> dict[str, Any]:
        return {"line": self.line, "message": self.message}


class ProgramError(ValueError):
    """A program that cannot be run; ``problems`` names each with its line."""

    def __init__(self, problems: Sequence[ProgramProblem]) -> None:
        self.problems = tuple(problems)
        super().__init__("; ".join(str(p) for p in self.problems) or "not a program")


_KEY_RE = re.compile(r"^\s*([A-Za-z0-9_-]+)\s*=")
_TOML_LINE_RE = re.compile(r"line (\d+)")


def _key_lines(text: str) -> dict[str, int]:
    """Top-level key -> its line (the first line that sets it outside a multi-line string)."""
    lines: dict[str, int] = {}
    in_multiline: str | None = None
    for number, line in enumerate(text.splitlines(), 1):
        if in_multiline is not None:
            if line.count(in_multiline) % 2 == 1:
                in_multiline = None
            continue
        match = _KEY_RE.match(line)
        if match:
            lines.setdefault(match.group(1), number)
        for quote in ('"""', "'''"):
            if line.count(quote) % 2 == 1:
                in_multiline = quote
    return lines


def _element_lines(text: str, key_line: int) -> list[int]:
    """The line each element of the array set on key_line starts at (a small TOML scanner:
    strings, comments, nested brackets)."""
    lines = text.splitlines(keepends=True)
    body = "".join(lines[key_line - 1:])
    line = key_line
    i = body.index("=") + 1 if "=" in body else 0
    depth = 0
    expect = False        # the next token starts an element of the top array
    starts: list[int] = []
    n = len(body)
    while i < n:
        c = body[i]
        if c == "\n":
            line += 1
            i += 1
            continue
        if c in " \t\r":
            i += 1
            continue
        if c == "#":
            while i < n and body[i] != "\n":
                i += 1
            continue
        if depth == 1 and expect and c != "]":
            starts.append(line)
            expect = False
        if c in "\"'":
            triple = body.startswith(c * 3, i)
            quote = c * 3 if triple else c
            i += len(quote)
            while i < n and not body.startswith(quote, i):
                if body[i] == "\\" and c == '"':
                    i += 1
                if i < n and body[i] == "\n":
                    line += 1
                i += 1
            i += len(quote)
            continue
        if c == "[":
            depth += 1
            if depth == 1:
                expect = True
        elif c == "]":
            depth -= 1
            if depth <= 0:
                break
        elif c == "," and depth == 1:
            expect = True
        elif depth == 0:
            break          # not an array
        i += 1
    return starts


def _number(word: str) -> float | None:
    try:
        value = float(word.removesuffix("s"))
    except ValueError:
        return None
    return value if value == value and abs(value) != float("inf") else None


def _gesture_problem(word: str, known: Sequence[str]) -> str | None:
    if word in known:
        return None
    if word in GESTURE_NAMES:
        return (f"'{word}' is a teaching pose (the live loop's), not a program gesture; "
                f"program gestures: {', '.join(known)}")
    return f"unknown gesture '{word}' (program gestures: {', '.join(known)})"


@dataclass
class _Block:
    kind: Literal["top", "repeat", "choose"]
    line: int
    steps: list[Step] = field(default_factory=list)
    count: int | None = None
    until: str | None = None
    timeout_s: float | None = None
    branches: list[tuple[int, str, list[Step]]] = field(default_factory=list)   # (line, gesture, steps)


def _parse_steps(texts: Sequence[tuple[int, Any]], demonstrations: set[str] | None, gestures: Sequence[str],
                 problems: list[ProgramProblem]) -> tuple[Step, ...]:
    stack: list[_Block] = [_Block("top", 0)]

    def add(step: Step) -> None:
        block = stack[-1]
        if block.kind == "choose":
            if not block.branches:
                problems.append(ProgramProblem(step.line, "a step inside 'choose' must come after an "
                                                          "'on GESTURE' (or 'on timeout') line"))
                return
            block.branches[-1][2].append(step)
        else:
            block.steps.append(step)

    for line, raw in texts:
        def bad(message: str, at: int = line) -> None:
            problems.append(ProgramProblem(at, message))

        if not isinstance(raw, str):
            bad(f"a step is a text such as \"home\", not {type(raw).__name__} {raw!r}")
            continue
        words = raw.split()
        if not words:
            bad("an empty step")
            continue
        word, args = words[0].lower(), words[1:]
        if word == "play":
            name = raw.strip()[4:].strip()
            if not name:
                bad("'play' needs the name of a demonstration: play NAME")
            elif demonstrations is not None and name.removesuffix(".mcap") not in demonstrations:
                bad(f"unknown demonstration '{name}' (the library has: "
                    f"{', '.join(sorted(demonstrations)) or 'none'})")
            else:
                add(Play(line, name.removesuffix(".mcap")))
        elif word == "home":
            if args:
                bad(f"'home' takes nothing, not {' '.join(args)!r}")
            else:
                add(Home(line))
        elif word == "gripper":
            if len(args) != 1 or args[0].lower() not in ("open", "close"):
                bad(f"'gripper' is 'gripper open' or 'gripper close', not {raw.strip()!r}")
            else:
                add(Gripper(line, args[0].lower() == "close"))
        elif word == "pause":
            value = _number(args[0]) if len(args) == 1 else None
            if value is None:
                bad(f"'pause' needs one number of seconds: pause 1.5, not {raw.strip()!r}")
            elif value < 0:
                bad(f"a pause cannot be negative ({value:g} s)")
            else:
                add(Pause(line, value))
        elif word == "wait":
            if len(args) < 2 or args[0].lower() != "gesture" or len(args) > 3:
                bad(f"'wait' is 'wait gesture G [SECONDS]', not {raw.strip()!r}")
                continue
            problem = _gesture_problem(args[1], gestures)
            timeout = None
            if len(args) == 3:
                timeout = _number(args[2])
                if timeout is None:
                    bad(f"the timeout of a wait is a number of seconds, not {args[2]!r}")
                    continue
                if timeout <= 0:
                    bad(f"the timeout of a wait must be more than 0 s, not {timeout:g}")
                    continue
            if problem:
                bad(problem)
            else:
                add(WaitGesture(line, args[1], timeout))
        elif word == "choose":
            timeout = None
            if len(args) > 1:
                bad(f"'choose' is 'choose' or 'choose SECONDS', not {raw.strip()!r}")
            elif args:
                timeout = _number(args[0])
                if timeout is None:
                    bad(f"the timeout of a choose is a number of seconds, not {args[0]!r}")
                elif timeout <= 0:
                    bad(f"the timeout of a choose must be more than 0 s, not {timeout:g}")
                    timeout = None
            stack.append(_Block("choose", line, timeout_s=timeout))
        elif word == "on":
            block = stack[-1]
            if block.kind != "choose":
                bad("'on' starts a branch of a 'choose', and there is no open 'choose' here")
                continue
            if len(args) != 1:
                bad(f"a branch is 'on GESTURE' or 'on timeout', not {raw.strip()!r}")
                continue
            gesture = args[0]
            if gesture == "timeout":
                if block.timeout_s is None:
                    bad(f"'on timeout' needs a choose with a timeout (line {block.line}: 'choose SECONDS')")
            elif (problem := _gesture_problem(gesture, gestures)) is not None:
                bad(problem)
            taken = {g for _, g, _ in block.branches}
            alias = COUNT_ALIASES.get(gesture) or next((k for k, v in COUNT_ALIASES.items() if v == gesture), None)
            if gesture in taken:
                bad(f"the choose on line {block.line} has two branches for '{gesture}'")
            elif alias in taken:
                bad(f"'{gesture}' and '{alias}' are the same pose: a choose cannot tell them apart")
            block.branches.append((line, gesture, []))
        elif word == "repeat":
            block = _Block("repeat", line)
            if len(args) == 1:
                value = _number(args[0])
                if value is None or value != int(value) or args[0].endswith("s"):
                    bad(f"'repeat' needs a whole number of times: repeat 3, not {raw.strip()!r}")
                elif value < 1:
                    bad(f"a repeat runs at least once, not {int(value)} times")
                else:
                    block.count = int(value)
            elif len(args) == 3 and args[0].lower() == "until" and args[1].lower() == "gesture":
                problem = _gesture_problem(args[2], gestures)
                if problem:
                    bad(problem)
                block.until = args[2]
            else:
                bad(f"'repeat' is 'repeat N' or 'repeat until gesture G', not {raw.strip()!r}")
            stack.append(block)
        elif word == "end":
            if args:
                bad(f"'end' takes nothing, not {' '.join(args)!r}")
            if len(stack) == 1:
                bad("'end' without a 'repeat' or 'choose' to close")
                continue
            block = stack.pop()
            if block.kind == "repeat":
                if not block.steps:
                    bad(f"the repeat on line {block.line} has no steps", block.line)
                elif block.count is not None or block.until is not None:
                    add(Repeat(block.line, block.count, block.until, tuple(block.steps)))
            else:
                branches = [Branch(at, g, tuple(s)) for at, g, s in block.branches if g != "timeout"]
                on_timeout = next((Branch(at, g, tuple(s)) for at, g, s in block.branches if g == "timeout"), None)
                if not branches:
                    bad(f"the choose on line {block.line} has no 'on GESTURE' branch", block.line)
                else:
                    add(Choose(block.line, block.timeout_s, tuple(branches), on_timeout))
        else:
            bad(f"unknown step '{words[0]}' (steps: play, home, gripper, pause, wait gesture, choose … on … end, "
                "repeat … end)")
    for block in stack[1:]:
        problems.append(ProgramProblem(block.line, f"the {block.kind} opened here has no 'end'"))
    return tuple(stack[0].steps)


def parse_program(text: str, demonstrations: Iterable[str] | None = None,
                  gestures: Iterable[str] = PROGRAM_GESTURES, name: str = "program",
                  path: Path | None = None) -> tuple[Program | None, list[ProgramProblem]]:
    """The program in text and its problems (the program is None when there are any).

    demonstrations: the names a ``play`` may use (None: not checked); gestures: those a wait,
    a choose or a repeat may use."""
    known = tuple(gestures)
    problems: list[ProgramProblem] = []
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        match = _TOML_LINE_RE.search(str(exc))
        return None, [ProgramProblem(int(match.group(1)) if match else 0, f"not TOML: {exc}")]
    key_lines = _key_lines(text)
    for key, value in data.items():
        at = key_lines.get(key, 0)
        if key not in KEYS:
            problems.append(ProgramProblem(at, f"unknown key '{key}' (a program has: {', '.join(KEYS)})"))
            continue
        kind, words = KEYS[key]
        if not isinstance(value, kind):
            problems.append(ProgramProblem(at, f"'{key}' is {words}, not {type(value).__name__} {value!r}"))
    raw_steps = data.get("steps")
    if "steps" not in data:
        problems.append(ProgramProblem(0, "no 'steps' (steps = [\"home\", \"play NAME\", …])"))
    steps: tuple[Step, ...] = ()
    if isinstance(raw_steps, list):
        key_line = key_lines.get("steps", 0)
        starts = _element_lines(text, key_line) if key_line else []
        if len(starts) != len(raw_steps):
            starts = [key_line] * len(raw_steps)    # an odd layout: every step on the key's line
        names = set(demonstrations) if demonstrations is not None else None
        steps = _parse_steps(list(zip(starts, raw_steps, strict=True)), names, known, problems)
        if not steps and not problems:
            problems.append(ProgramProblem(key_line, "the program has no steps"))
    problems.sort(key=lambda p: p.line)
    if problems:
        return None, problems
    title = data.get("name") if isinstance(data.get("name"), str) else name
    return Program(str(title), steps, bool(data.get("adapt", True)), str(data.get("description", "")),
                   path), []


def check_program(text: str, demonstrations: Iterable[str] | None = None,
                  gestures: Iterable[str] = PROGRAM_GESTURES) -> list[ProgramProblem]:
    """Every problem of a program's text, each with its line (empty: it can run)."""
    return parse_program(text, demonstrations, gestures)[1]


def load_program(path: Path, library: DemoLibrary | None = None,
                 gestures: Iterable[str] = PROGRAM_GESTURES) -> Program:
    """A program file, checked against the library's demonstrations; ProgramError with the problems."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ProgramError([ProgramProblem(0, f"cannot read {path.name}: {exc}")]) from exc
    program, problems = parse_program(text, library.names() if library is not None else None, gestures,
                                      name=path.stem.removesuffix(".program"), path=path)
    if program is None:
        raise ProgramError(problems)
    return program


def run_log_path(program_path: Path) -> Path:
    """Where a program file's runs are logged: beside it, ``<stem>.runs.jsonl``."""
    return program_path.with_name(program_path.stem + RUN_LOG_SUFFIX)


# -- running ----------------------------------------------------------------------------------
Outcome = Literal["done", "stopped", "failed", "timeout"]
EventKind = Literal["start", "step", "waiting", "gesture", "ignored", "branch", "replay", "done", "stopped",
                    "failed", "timeout"]


@dataclass(frozen=True)
class ProgramEvent:
    kind: EventKind
    line: int = 0                           # the step's line (0: the program as a whole)
    text: str = ""                          # the step's text, or what happened
    gestures: tuple[str, ...] = ()          # "waiting": what it waits for; "gesture", "branch": the one
    timeout_s: float | None = None          # "waiting": how long at most
    time_s: float = 0.0                     # on the runner's wall clock


@dataclass(frozen=True)
class RunnerOptions:
    # the replays' options; restore_objects is always off (a program's world goes on from step to step)
    playback: PlaybackOptions = field(default_factory=PlaybackOptions)
    home_time_s: float = 3.0            # moving time of a ``home`` step (stretched for a far arm)
    home_speed_rad_s: float = 0.5       # no joint faster than this on the way home
    max_pose_age_s: float = 1.0         # an adapted replay uses object poses at most this old
    poll_s: float = 0.05                # how often a wait looks at STOP


@dataclass
class ProgramRun:
    """One run of a program, as it is logged."""

    program: str
    outcome: Outcome | None = None
    error: str | None = None
    error_line: int | None = None
    started_utc: str = ""
    wall_s: float = 0.0
    device: str = ""
    steps: list[dict[str, Any]] = field(default_factory=list)      # each step run: line, step, result
    branches: list[dict[str, Any]] = field(default_factory=list)   # each choose: line, chose, branch line
    replays: list[dict[str, Any]] = field(default_factory=list)
    ignored_gestures: list[dict[str, Any]] = field(default_factory=list)   # made while the arm moved

    @property
    def ok(self) -> bool:
        return self.outcome == "done"

    def to_json(self) -> dict[str, Any]:
        return {"program": self.program, "utc": self.started_utc, "device": self.device, "outcome": self.outcome,
                "ok": self.ok, "error": self.error, "error_line": self.error_line, "wall_s": round(self.wall_s, 3),
                "branches": self.branches, "steps": self.steps, "replays": self.replays,
                "ignored_gestures": self.ignored_gestures}


class _StoppedError(Exception):
    pass


class _TimedOutError(Exception):
    def __init__(self, line: int, message: str) -> None:
        super().__init__(message)
        self.line = line


class _FailedError(Exception):
    def __init__(self, line: int, message: str) -> None:
        super().__init__(message)
        self.line = line


class ProgramRunner:
    """Runs one program on one device (blocking :meth:`run`, on the calling thread).

    post_gesture() and stop() are safe from any thread; on_event(ProgramEvent) is called on the
    running thread (the window lights the step, says what a wait waits for)."""

    def __init__(self, program: Program, device: Device, library: DemoLibrary,
                 options: RunnerOptions | None = None, *, scene: Scene | None = None,
                 clock: PlaybackClock | None = None, on_event: Callable[[ProgramEvent], None] | None = None,
                 log_path: Path | None = None, wall: Callable[[], float] = time.monotonic) -> None:
        self.program = program
        self.device = device
        self.library = library
        self.options = options or RunnerOptions()
        self.scene = scene
        self.clock = clock or clock_for(device)
        self.on_event = on_event or (lambda event: None)
        self.log_path = log_path if log_path is not None else (
            run_log_path(program.path) if program.path is not None else None)
        self.wall = wall
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._gestures: queue.SimpleQueue[GestureEvent] = queue.SimpleQueue()
        self._moving = False
        self._still_since_s = -float("inf")      # when the last motion step ended (wall clock)
        self._player: Player | None = None
        self._heard: list[GestureEvent] = []     # gestures made while the arm stood still, this run
        self._demos: dict[str, Demonstration] = {}
        self.current_line = 0
        self.waiting_for: tuple[str, ...] = ()
        self.run_record: ProgramRun | None = None

    # -- from any thread --------------------------------------------------------------------
    def post_gesture(self, event: GestureEvent) -> None:
        """A held gesture (its capture times on the runner's wall clock). One made while the arm
        moves is dropped and logged as ignored; a teaching pose is dropped silently."""
        if event.name not in PROGRAM_GESTURES:
            return               # the teaching poses (and the count of five) answer nothing here
        with self._lock:
            moving = self._moving
        if moving:
            self._ignore(event, "the arm was moving")
        else:
            self._gestures.put(event)

    def stop(self) -> None:
        """End the program now; the arm holds where it is."""
        self._stop.set()
        with self._lock:
            player = self._player
        if player is not None:
            player.stop()
        try:
            self.device.stop()
        except Exception:
            pass       # a lost arm cannot move either

    @property
    def stopped(self) -> bool:
        return self._stop.is_set()

    # -- the run ----------------------------------------------------------------------------
    def run(self) -> ProgramRun:
        from handteach.teach.store import now_utc_iso

        record = ProgramRun(self.program.name, started_utc=now_utc_iso(), device=self.device.name)
        self.run_record = record
        started = time.perf_counter()
        self._emit("start", 0, self.program.name)
        control = self.device.arm_control
        owned = False
        try:
            if self._stop.is_set():
                raise _StoppedError
            control.take(PLAYBACK)        # live control is off from here to the end
            owned = True
            self._preflight_first_replays()
            self._run_steps(self.program.steps)
            record.outcome = "done"
            self._emit("done", 0, "the program ran to its end")
        except _StoppedError:
            record.outcome = "stopped"
            self._hold()
            self._emit("stopped", self.current_line, "stopped")
        except _TimedOutError as exc:
            record.outcome, record.error, record.error_line = "timeout", str(exc), exc.line
            self._emit("timeout", exc.line, str(exc))
        except _FailedError as exc:
            record.outcome, record.error, record.error_line = "failed", str(exc), exc.line
            self._hold()
            self._emit("failed", exc.line, str(exc))
        except RuntimeError as exc:          # the arm is commanded by someone else, a lost device
            record.outcome, record.error, record.error_line = "failed", str(exc), self.current_line
            self._hold()
            self._emit("failed", self.current_line, str(exc))
        finally:
            if owned:
                control.release(PLAYBACK)
            self._set_moving(False)
            self.waiting_for = ()
            record.wall_s = time.perf_counter() - started
            self._write_log(record)
        return record

    def _emit(self, kind: EventKind, line: int, text: str, gestures: tuple[str, ...] = (),
              timeout_s: float | None = None) -> None:
        try:
            self.on_event(ProgramEvent(kind, line, text, gestures, timeout_s, self.wall()))
        except Exception:
            pass     # a display that fails must not leave the arm in a half-run program

    def _hold(self) -> None:
        try:
            self.device.stop()
        except Exception:
            pass

    def _check_stop(self) -> None:
        if self._stop.is_set():
            raise _StoppedError

    def _set_moving(self, moving: bool) -> None:
        with self._lock:
            self._moving = moving
            if not moving:
                self._still_since_s = self.wall()

    def _ignore(self, event: GestureEvent, why: str) -> None:
        record = self.run_record
        if record is not None:
            record.ignored_gestures.append({"gesture": event.name, "time_s": event.time_s, "why": why})
        self._emit("ignored", self.current_line, f"{event.name} ignored: {why}", (event.name,))

    def _accept(self, event: GestureEvent) -> None:
        """Kept when its hold began with the arm still (after the last motion ended)."""
        if event.started_s < self._still_since_s:
            self._ignore(event, "its hold began while the arm was moving")
        else:
            self._heard.append(event)

    def _drain(self) -> None:
        """The gestures posted since the last look."""
        while True:
            try:
                self._accept(self._gestures.get_nowait())
            except queue.Empty:
                return

    def _log_step(self, line: int, text: str, **result: Any) -> None:
        assert self.run_record is not None
        self.run_record.steps.append({"line": line, "step": text, "t_s": round(self.wall(), 3), **result})

    # -- steps ------------------------------------------------------------------------------
    def _run_steps(self, steps: Sequence[Step]) -> None:
        for step in steps:
            self._check_stop()
            self.current_line = step.line
            self._emit("step", step.line, step.text())
            if isinstance(step, Play):
                self._play(step)
            elif isinstance(step, Home):
                self._home(step)
            elif isinstance(step, Gripper):
                self._gripper(step)
            elif isinstance(step, Pause):
                if not self.clock.sleep(step.seconds, self._stop):
                    raise _StoppedError
                self._log_step(step.line, step.text())
            elif isinstance(step, WaitGesture):
                got = self._wait_for((step.gesture,), step.timeout_s, step.line, step.text())
                if got is None:
                    self._log_step(step.line, step.text(), gesture=None)
                    raise _TimedOutError(step.line, f"no {step.gesture} within {step.timeout_s:g} s")
                self._log_step(step.line, step.text(), gesture=got.name)
            elif isinstance(step, Choose):
                self._choose(step)
            elif isinstance(step, Repeat):
                self._repeat(step)

    def _wait_for(self, gestures: tuple[str, ...], timeout_s: float | None, line: int,
                  text: str) -> GestureEvent | None:
        """The first of these gestures fired from now on with the arm still (None: timed out)."""
        begun = self.wall()
        self.waiting_for = gestures
        self._emit("waiting", line, text, gestures, timeout_s)
        try:
            while True:
                self._check_stop()
                self._drain()
                for event in self._heard:
                    if event.name in gestures and event.time_s >= begun:
                        self._heard = [e for e in self._heard if e.time_s > event.time_s]
                        self._emit("gesture", line, event.name, (event.name,))
                        return event
                if timeout_s is not None and self.wall() - begun >= timeout_s:
                    return None
                wait_s = self.options.poll_s
                if timeout_s is not None:
                    wait_s = max(min(wait_s, begun + timeout_s - self.wall()), 0.0)
                try:
                    self._accept(self._gestures.get(timeout=wait_s) if wait_s > 0 else self._gestures.get_nowait())
                except queue.Empty:
                    pass
        finally:
            self.waiting_for = ()

    def _choose(self, step: Choose) -> None:
        assert self.run_record is not None
        got = self._wait_for(step.gestures, step.timeout_s, step.line, step.text())
        if got is None:
            self.run_record.branches.append({"line": step.line, "chose": "timeout",
                                             "branch_line": step.on_timeout.line if step.on_timeout else None})
            self._emit("branch", step.line, "timeout", ("timeout",))
            self._log_step(step.line, step.text(), chose="timeout")
            if step.on_timeout is not None:
                self._run_steps(step.on_timeout.steps)
            return
        branch = next(b for b in step.branches if b.gesture == got.name)
        self.run_record.branches.append({"line": step.line, "chose": got.name, "branch_line": branch.line})
        self._emit("branch", branch.line, got.name, (got.name,))
        self._log_step(step.line, step.text(), chose=got.name)
        self._run_steps(branch.steps)

    def _repeat(self, step: Repeat) -> None:
        iteration = 0
        while True:
            begun = self.wall()
            self._run_steps(step.steps)
            iteration += 1
            self.current_line = step.line
            if step.count is not None:
                if iteration >= step.count:
                    break
                continue
            self._drain()
            seen = next((e for e in self._heard if e.name == step.until and e.time_s >= begun), None)
            if seen is not None:
                self._heard = [e for e in self._heard if e.time_s > seen.time_s]
                self._emit("gesture", step.line, seen.name, (seen.name,))
                break
        self._log_step(step.line, step.text(), iterations=iteration)

    # -- motion -----------------------------------------------------------------------------
    def _scene(self) -> Scene | None:
        from handteach.robot.scene import load_scene

        if self.scene is not None:
            return self.scene
        own = getattr(self.device, "scene", None)
        if own is not None:
            return own  # type: ignore[no-any-return]
        try:
            return load_scene(self.device.profile.default_scene)
        except (FileNotFoundError, ValueError):
            return None

    def _demo(self, step: Play) -> Demonstration:
        from handteach.teach.demonstration import DemonstrationError
        from handteach.teach.store import DemoFileError

        if step.name not in self._demos:
            try:
                self._demos[step.name] = self.library.load_reviewed(step.name)[0]
            except (DemoFileError, DemonstrationError, OSError) as exc:
                raise _FailedError(step.line, f"cannot load '{step.name}': {exc}") from exc
        return self._demos[step.name]

    def _prepared(self, step: Play) -> tuple[Demonstration, Scene | None, str | None]:
        """The demonstration to play for this step now: adapted where the program says so."""
        demo, scene = self._demo(step), self._scene()
        if not self.program.adapt:
            return demo, scene, None
        from handteach.devices.sim_object_poses import object_pose_source
        from handteach.robot.object_pose import ObjectPoseError
        from handteach.teach.adapt import AdaptError, adapt_to_source

        if scene is None:
            raise _FailedError(step.line, "adapt = true needs a scene (where the objects are): none is known")
        source = object_pose_source(self.device, scene)
        if source is None:
            raise _FailedError(step.line, f"{self.device.name} gives no object poses: the adapted replay of "
                                     f"'{step.name}' cannot know where the parts are; nothing moved")
        try:
            adapted, scene_now = adapt_to_source(demo, self.device.profile, scene, source,
                                                 self.options.max_pose_age_s, wait_s=self.options.max_pose_age_s)
        except (AdaptError, ObjectPoseError) as exc:
            raise _FailedError(step.line, f"'{step.name}' not adapted: {exc}; nothing moved") from exc
        return adapted.demo, scene_now, adapted.describe()

    def _preflight_first_replays(self) -> None:
        """Before anything moves: the replays the program may come to first, checked as they
        would be played from here (adapted to the objects now)."""
        from handteach.teach.preflight import PreflightOptions, preflight

        plays = self.program.first_plays()
        for play in plays:
            demo, scene, _ = self._prepared(play)
            playback = self.options.playback
            checks = PreflightOptions(clearance_m=playback.clearance_m, approach_time_s=playback.approach_time_s,
                                      approach_speed_rad_s=playback.approach_speed_rad_s)
            try:
                report = preflight(demo, self.device.profile, scene, self.device.state().q_rad, checks)
            except Exception:      # an arm without a collision model: limits and approach only
                checks = replace(checks, check_collisions=False)
                report = preflight(demo, self.device.profile, scene, self.device.state().q_rad, checks)
            first = report.first
            if first is not None:
                raise _FailedError(play.line, f"preflight refused '{play.name}': {first.message()}; nothing moved")
        assert self.run_record is not None
        self.run_record.steps.append({"line": 0, "step": "preflight", "checked": [p.name for p in plays]})

    def _play(self, step: Play) -> None:
        assert self.run_record is not None
        demo, scene, adapted = self._prepared(step)
        self._check_stop()
        options = replace(self.options.playback, restore_objects=False)
        player = Player(self.device, options, clock=self.clock, scene=scene)
        self._emit("replay", step.line, f"playing {step.name}" + (f" ({adapted})" if adapted else ""))
        with self._lock:
            self._player = player
            self._moving = True
        self.device.arm_control.release(PLAYBACK)     # the player takes it under the same name
        try:
            if self._stop.is_set():
                raise _StoppedError
            result: PlaybackResult = player.play(demo, cycles=1)
        finally:
            self.device.arm_control.take(PLAYBACK)
            with self._lock:
                self._player = None
            self._set_moving(False)
        entry = {"line": step.line, "name": step.name, "ok": result.ok, "stopped": result.stopped,
                 "failed": result.failed, "adapted": adapted, "max_step_error_rad": result.max_step_error_rad}
        self.run_record.replays.append(entry)
        self._log_step(step.line, step.text(), ok=result.ok, failed=result.failed, adapted=adapted)
        self._log_replay(step.name, result)
        if result.stopped or self._stop.is_set():
            raise _StoppedError
        if not result.ok:
            raise _FailedError(step.line, f"the replay of '{step.name}' failed: {result.failed}")

    def _log_replay(self, name: str, result: PlaybackResult) -> None:
        from handteach.teach.store import DemoFileError

        try:
            self.library.record_replay(name, {"kind": "replay", "program": self.program.name,
                                              "robot": self.device.profile.name, "device": self.device.name,
                                              "ok": result.ok, "failed": result.failed})
        except (DemoFileError, OSError):
            pass

    def _move(self, line: int, text: str, send: Callable[[], float]) -> None:
        """A home or gripper step: sent, then waited for on the replay clock (STOP ends the wait)."""
        self._check_stop()
        self._set_moving(True)
        try:
            wait_s = send()
            if not self.clock.sleep(wait_s, self._stop):
                raise _StoppedError
        finally:
            self._set_moving(False)
        self._log_step(line, text)

    def _home(self, step: Home) -> None:
        import numpy as np

        profile = self.device.profile
        distance = float(np.max(np.abs(self.device.state().q_rad - profile.home_rad)))
        moving_time_s = max(self.options.home_time_s, distance / self.options.home_speed_rad_s)

        def send() -> float:
            report = self.device.move_to(profile.home_rad, moving_time_s, blocking=False)
            if not report.sent:
                raise _FailedError(step.line, f"the arm refused the home pose: {report.refused_reason}")
            return float(report.moving_time_s) + 0.2

        self._move(step.line, step.text(), send)

    def _gripper(self, step: Gripper) -> None:
        def send() -> float:
            if step.close:
                self.device.close_gripper(blocking=False)
            else:
                self.device.open_gripper(blocking=False)
            return float(self.device.profile.gripper.travel_time_s())

        self._move(step.line, step.text(), send)

    # -- the log ----------------------------------------------------------------------------
    def _write_log(self, record: ProgramRun) -> None:
        if self.log_path is None:
            return
        try:
            self.log_path.parent.mkdir(parents=True, exist_ok=True)
            with self.log_path.open("a", encoding="utf-8") as f:
                f.write(json.dumps(record.to_json()) + "\n")
        except OSError:
            pass        # a program in a folder that cannot be written to still runs


def read_run_log(path: Path) -> list[dict[str, Any]]:
    """Every run logged in a program's log, oldest first (lines that do not parse are skipped)."""
    runs: list[dict[str, Any]] = []
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError:
        return runs
    for line in text.splitlines():
        try:
            runs.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return runs


__all__ = ["Branch", "Choose", "Gripper", "Home", "Pause", "Play", "Program", "ProgramError", "ProgramEvent",
           "ProgramProblem", "ProgramRun", "ProgramRunner", "Repeat", "RunnerOptions", "Step", "WaitGesture",
           "check_program", "load_program", "outline", "parse_program", "read_run_log", "run_log_path", "walk"]
