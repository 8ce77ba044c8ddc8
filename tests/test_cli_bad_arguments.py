"""Every subcommand that ``handteach --help`` lists refuses bad arguments at once: a non-zero
exit, a message that names the bad value, no traceback, and no file written anywhere.

The subcommands and their options are read from the help texts, so a new subcommand is
covered as soon as it is registered (and fails here if no bad argument is known for it).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from handteach.robot.profile import load_profile
from handteach.teach.demonstration import DemoInfo, Demonstration, DemoStep
from handteach.teach.store import write_demonstration

CASE_TIMEOUT_S = 90.0


def _cli(*argv: str, cwd: Path, timeout_s: float = CASE_TIMEOUT_S) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen", PYTHONUNBUFFERED="1")
    return subprocess.run([sys.executable, "-m", "handteach.cli", *argv], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=timeout_s)


def _listed(help_text: str) -> list[str]:
    """The sub-parsers an argparse help lists under its COMMAND/ACTION argument (indented by
    four spaces, where options and plain positionals have two)."""
    section = help_text.split("positional arguments:", 1)[-1].split("options:", 1)[0]
    return re.findall(r"(?m)^ {4}([a-z][a-z0-9_-]*)(?:\s{2,}|$)", section) if "positional" in help_text else []


def _options(help_text: str) -> set[str]:
    return set(re.findall(r"(?m)^\s+(--[a-z][a-z0-9-]*)", help_text))


@dataclass(frozen=True)
class Places:
    """Paths that are wrong in each of the ways a user gets them wrong."""

    root: Path
    text_file: Path        # a text file where a demonstration or a video belongs
    regular_file: Path     # a file where a folder belongs
    good_demo: Path        # a real demonstration, so that play's options are what is refused

    @property
    def missing_dir(self) -> Path:
        return self.root / "no-such-folder"

    @property
    def under_file(self) -> Path:
        return self.regular_file / "inside"

    @property
    def good_program(self) -> Path:
        """A program that checks (one step: home), so that program run's options are what is refused."""
        return self.root / "home.toml"


def _option_cases(command: str, option: str, p: Places) -> list[tuple[list[str], str]]:
    """(arguments, the bad value the message must name) for an option, by its name."""
    text, missing, under = str(p.text_file), str(p.missing_dir), str(p.under_file)
    table: dict[str, list[str]] = {
        "--robot": ["no-such-arm"],
        "--source": [f"{missing}/clip.mp4", text, "webcam:x"],
        "--device": ["warp-drive"],
        "--out": [f"{missing}/take.mcap", f"{under}/take.mcap"],
        "--keep-demo": [f"{under}/demos"],
        "--dir": [f"{under}/library"],
        "--screenshot": [f"{under}/shot.png"],
        "--save": ["../outside"],
        "--only": ["no-such-section"],
        "--mapping": ["telepathy"],
        "--size": ["big"],
        "--timing": ["warp"],
        "--cycles": ["0"],
        "--loop": ["0"],
        "--duration": ["-1"],
        "--hold": ["-1"],
        "--timeout": ["-1"],
        "--quit-after": ["-1"],
        "--placement-noise": ["5"],
        "--approach-time": ["99"],
        "--trials": ["0"],
        "--margin": ["5"],
        "--grip-force": ["-1"],
        "--fps": ["0"],
        "--camera-size": ["big"],
        "--replay": ["-1"],
        "--minutes": ["0"],
        "--vr-every": ["-1"],
        "--keep": [f"{under}/soak"],
    }
    # where a command's option means something else: export --out is a new folder (made with
    # its parents), so only a place under a regular file is wrong there
    special: dict[tuple[str, str], list[str]] = {
        ("export", "--out"): [f"{under}/dataset"],
        ("report", "--out"): [f"{missing}/report.html", f"{under}/report.html"],
        ("generate", "--out"): [f"{under}/generated"],     # a new folder, made with its parents
    }
    values = special.get((command, option), table.get(option, []))
    return [([option, value], value) for value in values]


def _positional_cases(command: list[str], p: Places) -> list[tuple[list[str], str]]:
    text, missing = str(p.text_file), str(p.missing_dir)
    by_command: dict[tuple[str, ...], list[tuple[list[str], str]]] = {
        ("play",): [([text], text), ([f"{missing}/take.mcap"], f"{missing}/take.mcap"),
                    (["no-such-demo"], "no-such-demo")],
        ("track",): [([text], text), ([f"{missing}/clip.mp4"], f"{missing}/clip.mp4")],
        ("export",): [([text, "--out", str(p.root / "dataset")], text)],
        ("report",): [([text, "--out", str(p.root / "report.html")], text)],
        ("generate",): [([text, "--count", "2", "--out", str(p.root / "generated")], text.rsplit("/", 1)[-1])],
        ("demos", "show"): [([text], text), (["no-such-demo"], "no-such-demo")],
        ("demos", "delete"): [(["no-such-demo"], "no-such-demo")],
        ("demos", "rename"): [(["no-such-demo", "new-name"], "no-such-demo"), (["no-such-demo", "../up"], "../up")],
        ("demos", "tag"): [(["no-such-demo", "success"], "no-such-demo"), (["some-demo", "maybe"], "maybe")],
        ("demos", "trim"): [(["no-such-demo", "--start", "1"], "no-such-demo")],
        ("demos", "note"): [(["no-such-demo", "a note"], "no-such-demo")],
        ("program", "check"): [([text], "not TOML"), ([f"{missing}/cell.toml"], f"{missing}/cell.toml")],
        ("program", "run"): [([text], "not TOML"), ([f"{missing}/cell.toml"], f"{missing}/cell.toml")],
    }
    return by_command.get(tuple(command), [])


def _needs_positionals(command: list[str], p: Places) -> list[str]:
    """Valid fillers for required positionals, so an option's own refusal is what is tested."""
    # (a later --out under test wins over the filler's: argparse keeps the last one)
    return {("play",): [str(p.good_demo)],
            ("export",): [str(p.good_demo), "--out", str(p.root / "dataset")],
            ("report",): [str(p.good_demo), "--out", str(p.root / "report.html")],
            ("track",): ["demo"], ("demos", "show"): ["some-demo"],
            ("demos", "delete"): ["some-demo"], ("demos", "rename"): ["some-demo", "new-name"],
            ("demos", "tag"): ["some-demo", "success"], ("demos", "trim"): ["some-demo"],
            ("demos", "note"): ["some-demo", "a note"],
            ("program", "check"): [str(p.good_program)], ("program", "run"): [str(p.good_program)],
            ("generate",): [str(p.good_demo), "--count", "2", "--out", str(p.root / "generated")],
            ("soak",): ["--minutes", "1"],
            }.get(tuple(command), [])


def _all_cases(p: Places, unknown_commands: list[str]) -> dict[str, list[tuple[list[str], str]]]:
    top = _cli("--help", cwd=p.root, timeout_s=60).stdout
    commands = _listed(top)
    assert {"gui", "record", "play", "calibrate"} <= set(commands), top
    cases: dict[str, list[tuple[list[str], str]]] = {}
    for name in commands:
        help_text = _cli(name, "--help", cwd=p.root, timeout_s=60).stdout
        actions = _listed(help_text)
        paths = [[name, action] for action in actions] or [[name]]
        for path in paths:
            sub_help = help_text if path == [name] else _cli(*path, "--help", cwd=p.root, timeout_s=60).stdout
            key = " ".join(path)
            fill = _needs_positionals(path, p)
            found: list[tuple[list[str], str]] = [([*path, *fill, "--no-such-option"], "--no-such-option")]
            for option in sorted(_options(sub_help) | (_options(help_text) if path != [name] else set())):
                for args, bad in _option_cases(name, option, p):
                    # options of the parent (demos --dir) go before the action
                    parent = option in _options(help_text) and path != [name]
                    found.append(([name, *args, *path[1:], *fill] if parent else [*path, *fill, *args], bad))
            for args, bad in _positional_cases(path, p):
                found.append(([*path, *args], bad))
            if name == "gui":   # a window that does open must close again by itself
                found = [(argv if "--quit-after" in argv else [*argv, "--quit-after", "0.5"], bad)
                         for argv, bad in found]
            cases[key] = found
            # a command that takes more than --json must have bad arguments of its own here
            takes = _options(sub_help) - {"--help", "--json"} or re.search(r"(?m)^  [a-z]", sub_help.split(
                "positional arguments:", 1)[-1].split("options:", 1)[0]) if "positional" in sub_help else \
                _options(sub_help) - {"--help", "--json"}
            if takes and len(found) < 2:
                unknown_commands.append(key)
    return cases


def _small_demo() -> Demonstration:
    rng = np.random.default_rng(7)
    profile = load_profile("px100")
    info = DemoInfo("px100", tuple(profile.arm_joints), "test", "2026-12-16T00:00:00+00:00", source="demo")
    demo = Demonstration(info)
    for i in range(20):
        demo.append(DemoStep(i / 30.0, profile.clip(rng.uniform(-0.5, 0.5, profile.dof)), i >= 10))
    return demo


def _files_under(*roots: Path) -> set[Path]:
    return {f for root in roots if root.exists() for f in root.rglob("*") if f.is_file()}


def test_every_subcommand_refuses_bad_arguments_at_once(tmp_path: Path) -> None:
    root = tmp_path / "work"
    root.mkdir()
    text = root / "notes.txt"
    text.write_text("these are notes, not a demonstration or a video\n" * 10)
    regular = root / "a-file"
    regular.write_text("a file where a folder was expected\n")
    good = write_demonstration(root / "good.mcap", _small_demo())
    places = Places(root, text, regular, good)
    places.good_program.write_text('steps = [\n    "home",\n]\n')
    data_dir = Path(os.environ["HANDTEACH_DATA_DIR"])
    # the user already has a demonstration library: a refusal must not touch it either
    before = _files_under(root, data_dir)

    bare: list[str] = []
    cases = _all_cases(places, bare)
    assert not bare, f"no bad argument known for: {bare} (add some to _option_cases/_positional_cases)"
    flat = [(argv, bad) for found in cases.values() for argv, bad in found]

    def check(case: tuple[list[str], str]) -> str | None:
        argv, bad = case
        try:
            run = _cli(*argv, cwd=root)
        except subprocess.TimeoutExpired:
            return f"{argv}: still running after {CASE_TIMEOUT_S:.0f} s instead of refusing"
        said = run.stdout + run.stderr
        problems = []
        if run.returncode == 0:
            problems.append("exit code 0")
        if "Traceback" in said:
            problems.append("a traceback")
        names = {bad, Path(bad).name} if "/" in bad else {bad}
        if not any(n in said for n in names):
            problems.append(f"the message does not name {bad!r}")
        return f"handteach {' '.join(argv)}: {', '.join(problems)}\n{said[-600:]}" if problems else None

    with ThreadPoolExecutor(max_workers=2) as pool:
        failures = [f for f in pool.map(check, flat) if f]
    assert not failures, "\n\n".join(failures)
    assert len(flat) >= 40
    after = _files_under(root, data_dir)
    assert after == before, f"files written by refused commands: {sorted(after - before)}"


@pytest.mark.parametrize("argv", [["play", "notes.txt"], ["demos", "show", "notes.txt"]])
def test_a_text_file_is_called_not_a_demonstration(tmp_path: Path, argv: list[str]) -> None:
    (tmp_path / "notes.txt").write_text("not a demonstration\n")
    run = _cli(*argv, cwd=tmp_path, timeout_s=60)
    assert run.returncode == 2
    assert "notes.txt: not a demonstration file" in run.stderr
    assert "usable name" not in run.stderr


def test_record_refuses_a_missing_folder_at_once_in_its_own_words(tmp_path: Path) -> None:
    out = tmp_path / "no-such-folder" / "take.mcap"
    # a whole recording would take --duration; a refusal comes before the arm or the source
    run = _cli("record", "--out", str(out), "--duration", "30", cwd=tmp_path, timeout_s=20)
    assert run.returncode == 2
    assert f"folder {out.parent} does not exist" in run.stderr
    for gui_word in ("R ignored", "press R", "key"):
        assert gui_word not in run.stderr
    assert not out.parent.exists()
