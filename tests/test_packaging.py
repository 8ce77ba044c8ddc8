"""The desktop entry installs for the current user and points at this checkout."""

from __future__ import annotations

import configparser
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from handteach.cli import main

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(shutil.which("uv") is None, reason="the entry launches through uv")
def test_install_and_remove_desktop_entry(tmp_path: Path) -> None:
    env = {**os.environ, "HOME": str(tmp_path), "XDG_DATA_HOME": str(tmp_path / "share")}
    script = REPO / "packaging" / "install-desktop-entry.sh"
    subprocess.run(["bash", str(script)], check=True, env=env, capture_output=True)
    entry = tmp_path / "share" / "applications" / "handteach.desktop"
    icon = tmp_path / "share" / "icons" / "hicolor" / "scalable" / "apps" / "handteach.svg"
    assert icon.is_file() and icon.read_text().startswith("<?xml")
    parser = configparser.ConfigParser(interpolation=None)
    parser.read(entry)
    desktop = parser["Desktop Entry"]
    assert desktop["Type"] == "Application" and desktop["Icon"] == "handteach"
    assert f'--project "{REPO}" handteach' in desktop["Exec"]
    subprocess.run(["bash", str(script), "--remove"], check=True, env=env, capture_output=True)
    assert not entry.exists() and not icon.exists()


def test_desktop_entry_can_start_the_bundle(tmp_path: Path) -> None:
    env = {**os.environ, "HOME": str(tmp_path), "XDG_DATA_HOME": str(tmp_path / "share")}
    script = REPO / "packaging" / "install-desktop-entry.sh"
    bundle = tmp_path / "opt" / "handteach"
    bundle.mkdir(parents=True)
    missing = subprocess.run(["bash", str(script), "--bundle", str(bundle)], env=env, capture_output=True, text=True)
    assert missing.returncode != 0 and str(bundle) in missing.stderr      # no executable in it: refused
    assert not (tmp_path / "share" / "applications" / "handteach.desktop").exists()
    program = bundle / "handteach"
    program.write_text("#!/bin/sh\n")
    program.chmod(0o755)
    subprocess.run(["bash", str(script), "--bundle", str(bundle)], check=True, env=env, capture_output=True)
    parser = configparser.ConfigParser(interpolation=None)
    parser.read(tmp_path / "share" / "applications" / "handteach.desktop")
    assert parser["Desktop Entry"]["Exec"].startswith(f'"{program}"')


def test_version_flag(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.strip().startswith("handteach 0.")


def test_robots_command_lists_both_arms(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["robots"]) == 0
    out = capsys.readouterr().out
    assert "px100" in out and "panda" in out and "shoulder" in out
