"""A test run leaves no process behind: neither the virtual display pytest-xvfb starts nor a child
a test left running, also when the run ends its process at once after Qt was used (session_end)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

TESTS_DIR = Path(__file__).resolve().parent

# one window on the run's own virtual display; it notes the run's children (the display among
# them), leaves one more running, and marks whether the interpreter's exit handlers ran
A_GUI_TEST = """
    import atexit
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    from PySide6 import QtWidgets

    from session_end import child_processes

    REPORT = Path(os.environ["RUN_REPORT"])


    def test_a_window_on_the_virtual_display(qtbot):
        label = QtWidgets.QLabel("a window")
        qtbot.addWidget(label)
        label.show()
        qtbot.waitExposed(label)
        left_running = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
        children = child_processes()
        REPORT.write_text(json.dumps({
            "platform": QtWidgets.QApplication.platformName(),
            "children": {pid: [name, start_time(pid)] for pid, name in children.items()},
            "left_running": left_running.pid,
        }))
        atexit.register(lambda: REPORT.with_suffix(".exit-handlers-ran").touch())


    def start_time(pid):
        stat = Path(f"/proc/{pid}/stat").read_text()
        return stat[stat.rindex(")") + 2:].split()[19]    # field 22 of proc(5): start time
"""


def _running_since(pid: int) -> str | None:
    """The start time of a process still running (not ended, nor a zombie waiting to be waited for)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat[stat.rindex(")") + 2:].split()
    return None if fields[0] == "Z" else fields[19]


@pytest.mark.skipif(not sys.platform.startswith("linux") or shutil.which("Xvfb") is None,
                    reason="needs Linux's /proc and Xvfb")
def test_a_gui_run_that_ends_at_once_leaves_no_display_and_no_child(tmp_path) -> None:
    (tmp_path / "test_a_window.py").write_text(textwrap.dedent(A_GUI_TEST))
    report = tmp_path / "run.json"
    env = {**os.environ, "RUN_REPORT": str(report), "PYTHONPATH": str(TESTS_DIR),
           "QT_QPA_PLATFORM": "xcb"}
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "session_end", "-p", "no:cacheprovider",
                          "test_a_window.py"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    seen = json.loads(report.read_text()) if report.exists() else {}
    children = {int(pid): tuple(entry) for pid, entry in seen.get("children", {}).items()}
    still_there = [pid for pid, (_name, started) in children.items() if _running_since(pid) == started]
    for pid in still_there:       # a failing run must not leave them either
        os.kill(pid, signal.SIGKILL)
    assert run.returncode == 0 and "1 passed" in run.stdout, run.stdout + run.stderr
    assert seen["platform"] == "xcb"                               # the window was on the run's display
    assert "Xvfb" in {name for name, _started in children.values()}
    assert seen["left_running"] in children
    assert not (tmp_path / "run.exit-handlers-ran").exists(), "the run did not end at once"
    assert still_there == [], f"outlived the run: {[children[pid][0] for pid in still_there]}"
