"""The simulator's child process starts whatever another thread is importing meanwhile.

OpenCV's loader puts its own package folders at the front of ``sys.path`` while ``cv2`` is
imported; a child spawned then found OpenCV's ``typing`` package and died importing numpy (half
of a newcomer's first starts, where the tracking thread imports ``cv2`` for the default source).
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from handteach.child_process import clean_import_path
from handteach.devices.base import DeviceError
from handteach.devices.sim_process import SimProcessDevice
from handteach.robot.profile import load_profile


def _shadowing_package(folder: Path) -> Path:
    """A package folder holding a ``typing`` package that breaks whoever imports it, as OpenCV's does."""
    package = folder / "loader_like"
    (package / "typing").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "typing" / "__init__.py").write_text(
        "raise ImportError('the typing package of a loader folder was imported instead of the standard library')\n")
    return package


def test_package_folders_are_left_out_of_a_child_path(tmp_path: Path) -> None:
    package = _shadowing_package(tmp_path)
    inner = package / "python-3.11"
    inner.mkdir()
    plain = tmp_path / "plain"
    plain.mkdir()
    paths = [str(package), str(inner), "", str(plain), str(plain), *sys.path]
    clean = clean_import_path(paths)
    assert str(package) not in clean and str(inner) not in clean
    assert clean[:2] == ["", str(plain)], "other entries keep their order, each once"
    assert all(entry in clean for entry in sys.path if entry not in (str(package), str(inner)))


def test_the_simulator_starts_while_a_loader_folder_heads_the_path(tmp_path: Path) -> None:
    """Deterministic form of the race: the shadowing folder is at the front when the child is spawned."""
    package = _shadowing_package(tmp_path)
    sys.path.insert(0, str(package))
    device = SimProcessDevice(load_profile("px100"))
    try:
        device.connect()
    finally:
        sys.path.remove(str(package))
    try:
        assert device.state().connected
        assert device.start_failures == []
    finally:
        device.disconnect()


def test_the_simulator_starts_while_another_thread_imports_cv2() -> None:
    """The race itself, in fresh interpreters: a thread imports cv2 while the arm's process is spawned."""
    script = textwrap.dedent("""
        import threading, time
        from handteach.child_process import install_clean_spawn
        from handteach.devices.sim_process import SimProcessDevice
        from handteach.robot.profile import load_profile

        install_clean_spawn()
        device = SimProcessDevice(load_profile("px100"))
        importer = threading.Thread(target=lambda: __import__("cv2"))
        importer.start()
        time.sleep(0.002)
        device.connect()
        importer.join()
        print("connected", device.state().connected, "failures", len(device.start_failures))
        device.disconnect()
    """)
    for _ in range(2):
        done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr[-2000:]
        assert "connected True failures 0" in done.stdout, done.stdout + done.stderr[-2000:]


def test_a_simulator_that_cannot_start_is_tried_twice_and_says_why(monkeypatch: pytest.MonkeyPatch) -> None:
    device = SimProcessDevice(load_profile("px100"))
    attempts: list[int] = []

    def failing_start() -> None:
        attempts.append(1)
        raise DeviceError("the simulator ended at its start (exit code 1)")

    monkeypatch.setattr(device, "_start", failing_start)
    with pytest.raises(DeviceError, match="did not start, twice: .*exit code 1.*uv sync"):
        device.connect()
    assert len(attempts) == 2 and len(device.start_failures) == 2
    assert not device.connected
