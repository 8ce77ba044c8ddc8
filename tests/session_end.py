"""How a test run ends (a pytest plugin, loaded by conftest.py).

After the summary the process ends at once when Qt was used: tearing PySide6 down (closed
windows with GL views, Qt's GL context, widgets whose wrappers the interpreter frees last) can
crash at interpreter exit after every test has passed, which would turn a green run red.

Ending at once skips the interpreter's exit handlers, and pytest-xvfb stops its virtual display
in one of them: so the display is stopped here first, and any other child process the run left
is ended, whichever way the process then ends.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path

import pytest

CHILD_GRACE_S = 3.0      # how long a child has to end on SIGTERM before it is killed

_exit_status = 0


def child_processes() -> dict[int, str]:
    """This process's live children, pid → command name (read from Linux's /proc; elsewhere none)."""
    children = {}
    me = os.getpid()
    for stat_path in Path("/proc").glob("[0-9]*/stat"):
        try:
            stat = stat_path.read_text()
        except OSError:
            continue            # ended meanwhile
        name = stat[stat.index("(") + 1:stat.rindex(")")]
        state, ppid = stat[stat.rindex(")") + 2:].split()[:2]
        if int(ppid) == me and state != "Z":     # a zombie has ended, only not been waited for
            children[int(stat_path.parent.name)] = name
    return children


def end_child_processes(grace_s: float = CHILD_GRACE_S) -> dict[int, str]:
    """SIGTERM every live child but multiprocessing's helpers, SIGKILL those still there after
    ``grace_s``; returns those ended."""
    children = {pid: name for pid, name in child_processes().items() if pid not in _ends_with_this_process()}
    for pid in children:
        _signal(pid, signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    while (alive := set(children) & set(child_processes())) and time.monotonic() < deadline:
        time.sleep(0.02)
    for pid in alive:
        _signal(pid, signal.SIGKILL)
    return children


def _ends_with_this_process() -> set[int]:
    """multiprocessing's helpers: each ends by itself once this process has gone (its pipe from here
    closes) and cleans up what was left to it then; the resource tracker ignores SIGTERM."""
    pids = set()
    for module_name, helper_name, pid_attribute in (("multiprocessing.resource_tracker", "_resource_tracker", "_pid"),
                                                    ("multiprocessing.forkserver", "_forkserver", "_forkserver_pid")):
        helper = getattr(sys.modules.get(module_name), helper_name, None)
        pid = getattr(helper, pid_attribute, None)
        if isinstance(pid, int):
            pids.add(pid)
    return pids


def _signal(pid: int, signum: int) -> None:
    try:
        os.kill(pid, signum)
    except ProcessLookupError:
        pass


def _stop_the_virtual_display(config: pytest.Config) -> None:
    """pytest-xvfb's own stop (it also gives DISPLAY back), which it leaves to an exit handler."""
    if not config.pluginmanager.has_plugin("xvfb"):
        return
    import pytest_xvfb

    pytest_xvfb.shutdown_xvfb()


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    global _exit_status
    _exit_status = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config: pytest.Config) -> None:
    # Qt's event loop must not run between here and the exit: it would find its display gone
    _stop_the_virtual_display(config)
    left = end_child_processes()
    if left:
        listed = ", ".join(f"{name} ({pid})" for pid, name in sorted(left.items()))
        print(f"ended the child processes the tests left: {listed}", file=sys.stderr)
    if "PySide6.QtWidgets" in sys.modules:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_exit_status)
