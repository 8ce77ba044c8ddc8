"""Which of the application's threads yield when both cores are busy.

On a 2-core machine the hand tracker (MediaPipe's threads), the window and the physics all
want a core at once. The tracker and the window are what an operator feels; the physics
keeps its own clock (it catches up in larger steps), a frame decoded a few ms later is not
seen, and a 3D frame drawn a few ms later neither. Those threads lower their own priority;
in the window, so does the tracker, just below the GUI thread.
"""

from __future__ import annotations

import os
import sys
import threading

# how much nicer than the process (nice values: 0 normal, 19 the lowest): enough to yield,
# not so much as to starve
# In the window, the tracker (and MediaPipe's threads, started from it) yields to the GUI thread,
# which wakes for a few ms at a time: interleaved under Xvfb, the window's stall p99 went from
# 17-37 ms to 7-11 ms with it, at the same 30 fps tracked. Headless runs keep the tracker first.
TRACKER_IN_WINDOW_NICE = 2
PHYSICS_NICE = 5
CAPTURE_NICE = 3
RENDER_NICE = 4
# the simulated workspace camera's renderer (a process of its own) yields to all of the above:
# its image is stamped with the moment its state was sampled, so a frame drawn late is late, not wrong
SIM_CAMERA_NICE = 6


# How long a Python thread may keep the interpreter lock while another waits for it. MediaPipe
# hands its results to Python from its own threads, and the tracker's thread runs Python
# before and after each frame: each of those waits for the lock whenever the physics, the
# control step or the window runs Python, up to the whole interval (Python's default 5 ms,
# a third of a frame's tracking). 1 ms bounds that wait; the price is more frequent hand-overs
# between threads that all want the lock (the window's stalls were no longer for it when
# compared interleaved with 5 ms).
INTERPRETER_SWITCH_INTERVAL_S = 0.001


def hand_over_the_interpreter_quickly() -> None:
    """Bound how long a waiting thread waits for the interpreter lock (process-wide; only ever
    shortens the interval)."""
    if sys.getswitchinterval() > INTERPRETER_SWITCH_INTERVAL_S:
        sys.setswitchinterval(INTERPRETER_SWITCH_INTERVAL_S)


def lower_this_threads_priority(nicer_by: int) -> bool:
    """Make the calling thread (and the threads it starts from now on) this much nicer.

    False where the system has no per-thread priority or does not allow it: the thread then
    runs at the normal priority, which is correct, only less kind to the tracker.
    """
    if not hasattr(os, "setpriority"):
        return False
    try:
        # on Linux a thread is a task of its own: its id takes a nice value of its own
        thread_id = threading.get_native_id()
        os.setpriority(os.PRIO_PROCESS, thread_id, min(os.getpriority(os.PRIO_PROCESS, thread_id) + int(nicer_by), 19))
    except OSError:
        return False
    return True
