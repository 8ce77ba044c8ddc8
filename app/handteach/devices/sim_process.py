"""The realtime simulated arm in a process of its own, behind the same Device interface.

Why: in the window, the physics thread ran 240 steps a second of Python and PyBullet holding
the interpreter lock (a quarter of all the time the lock was held), and the window's thread
waited for the lock behind it. In a child process the physics has an interpreter of its own;
the window's process keeps only the calls that cross over (a state read, a command: ~0.1 ms).

The child serves one call at a time and every call is short: a blocking move or gripper
command is sent as a non-blocking one and waited for here, so a stop, a state read or a
command from another thread is answered during it. The child ends when this side
disconnects, or when this process dies (its end of the pipe closes).
"""

from __future__ import annotations

import logging
import multiprocessing
import threading
import time
from multiprocessing.connection import Connection
from typing import Any

import numpy as np
from numpy.typing import NDArray

from handteach.child_process import spawn_context
from handteach.devices.base import CommandReport, Device, DeviceError, DeviceState
from handteach.robot.profile import RobotProfile
from handteach.robot.scene import Scene, load_scene

FloatArray = NDArray[np.float64]

START_TIMEOUT_S = 60.0      # spawning, importing PyBullet, loading the URDF and scene
CALL_TIMEOUT_S = 5.0        # no answer in this long: the simulator is lost
WAIT_POLL_S = 0.005
START_ATTEMPTS = 2           # a failed start is tried once more before the error reaches the operator

_log = logging.getLogger(__name__)

# what the child answers; anything else is refused there
_CALLS = frozenset({
    "state", "move_to", "set_gripper", "stop", "object_pose", "movable_object_poses", "finger_contacts",
    "link_poses", "reset_object", "set_joint_positions_now", "show_state", "motion_over", "motion_settled",
    "sim_time_s", "arm_contacts", "restore_objects", "set_out_fixed_objects", "last_command_target",
    "placed_object_poses",
})


def _serve(connection: Connection, profile: RobotProfile, scene: Scene | None) -> None:
    """The child's main thread: the arm's realtime physics runs on its own thread, this answers calls."""
    from handteach.native_output import native_stdout_to_stderr
    from handteach.thread_priority import hand_over_the_interpreter_quickly

    hand_over_the_interpreter_quickly()   # a call waits at most 1 ms for the physics thread
    try:
        with native_stdout_to_stderr():   # PyBullet's banner: the parent's stdout may be --json
            from handteach.devices.sim import SimDevice

            sim = SimDevice(profile, scene=scene, realtime=True)
            sim.connect()
    except Exception as exc:  # the parent reports it
        connection.send(("error", "DeviceError", f"the simulator did not start: {exc}"))
        return
    connection.send(("ok", None))
    reflexes_at_move = sim._reflexes    # a reflex since the last move ends the wait for it

    def motion_over() -> tuple[bool, float]:
        """Whether the move has ended (settled, or stopped by a reflex), as SimDevice.wait_for_motion
        reads it, and the sim time left until its planned end [s]."""
        with sim._lock:
            if sim._segment is None:
                return True, 0.0
            left_s = sim._move_end_s() - sim.sim_time_s
            if left_s > 0.0:
                return False, left_s
            return bool(sim._settled() or sim._reflexes != reflexes_at_move), 0.0

    try:
        while True:
            try:
                name, args, kwargs = connection.recv()
            except (EOFError, OSError):
                return                              # the parent is gone
            if name == "close":
                connection.send(("ok", None))
                return
            try:
                if name not in _CALLS:
                    raise DeviceError(f"the simulator has no call '{name}'")
                if name == "motion_over":
                    value: Any = motion_over()
                elif name == "motion_settled":
                    with sim._lock:
                        value = sim._segment is None or sim._settled()
                elif name == "sim_time_s":
                    value = sim.sim_time_s
                else:
                    if name == "move_to":
                        reflexes_at_move = sim._reflexes
                    value = getattr(sim, name)(*args, **kwargs)
                connection.send(("ok", value))
            except Exception as exc:
                connection.send(("error", type(exc).__name__, str(exc)))
    finally:
        sim.disconnect()


class SimProcessDevice(Device):
    """The realtime PyBullet arm of :class:`~handteach.devices.sim.SimDevice`, run in a child process."""

    realtime = True
    simulated = True

    def __init__(self, profile: RobotProfile, scene: str | Scene | None = None) -> None:
        super().__init__(profile)
        self.scene: Scene = scene if isinstance(scene, Scene) else load_scene(scene or profile.default_scene)
        self._process: multiprocessing.process.BaseProcess | None = None
        self._connection: Connection | None = None
        self._call_lock = threading.Lock()
        self._error: str | None = None
        self.start_failures: list[str] = []   # why each start of the last connect() failed

    # -- lifecycle -------------------------------------------------------------------------
    def connect(self) -> None:
        """Start the simulator's process; a start that fails is tried once more, with the reason logged."""
        if self._connection is not None:
            return
        self.start_failures = []
        for attempt in range(START_ATTEMPTS):
            try:
                self._start()
                return
            except DeviceError as exc:
                self.start_failures.append(str(exc))
                if attempt + 1 < START_ATTEMPTS:
                    _log.warning("the simulated arm '%s' did not start (%s); trying once more",
                                 self.profile.name, exc)
        raise DeviceError(
            f"the simulated arm '{self.profile.name}' did not start, twice: {self.start_failures[-1]}. "
            "The simulator's own error is printed in the terminal that started handteach; if it names a "
            "missing module, run `uv sync` in the project folder, then connect again from the arm panel")

    def _start(self) -> None:
        # spawned, not forked: this process has Qt's and the tracker's threads; the child's
        # interpreter path is cleaned of what another thread's import may have put there
        context = spawn_context()
        ours, theirs = context.Pipe()
        process = context.Process(target=_serve, args=(theirs, self.profile, self.scene),
                                  name=f"handteach-sim-{self.profile.name}", daemon=True)
        process.start()
        theirs.close()
        if not ours.poll(START_TIMEOUT_S):
            process.kill()
            ours.close()
            raise DeviceError(f"the simulator did not start within {START_TIMEOUT_S:.0f} s")
        try:
            answer = ours.recv()
        except (EOFError, OSError) as exc:
            process.join(1.0)
            ours.close()
            raise DeviceError(f"the simulator ended at its start (exit code {process.exitcode})") from exc
        if answer[0] != "ok":
            process.join(2.0)
            ours.close()
            raise DeviceError(answer[2])
        self._process, self._connection, self._error = process, ours, None

    def disconnect(self) -> None:
        with self._call_lock:
            connection, process = self._connection, self._process
            self._connection = self._process = None
            if connection is None or process is None:
                return
            try:
                connection.send(("close", (), {}))
                if connection.poll(2.0):
                    connection.recv()
            except (EOFError, OSError):
                pass
            connection.close()
        process.join(3.0)
        if process.is_alive():
            process.kill()
            process.join(1.0)

    @property
    def connected(self) -> bool:
        return self._connection is not None

    def _call(self, name: str, *args: Any, **kwargs: Any) -> Any:
        with self._call_lock:
            connection = self._connection
            if connection is None:
                raise DeviceError(self._error or "the simulated arm is not connected")
            try:
                connection.send((name, args, kwargs))
                if not connection.poll(CALL_TIMEOUT_S):
                    raise DeviceError(f"the simulator did not answer '{name}' within {CALL_TIMEOUT_S:.0f} s")
                answer = connection.recv()
            except (EOFError, OSError, DeviceError) as exc:
                self._lose(f"simulation stopped: {exc or 'its process ended'}")
                raise DeviceError(self._error) from exc
        if answer[0] == "ok":
            return answer[1]
        kind, message = answer[1], answer[2]
        if kind == "ValueError":
            raise ValueError(message)
        if kind == "KeyError":
            raise KeyError(message)
        raise DeviceError(message)

    def _lose(self, reason: str) -> None:
        """The child died or hangs: forget it (under the call lock) and say why from now on."""
        self._error = reason
        connection, process = self._connection, self._process
        self._connection = self._process = None
        if connection is not None:
            connection.close()
        if process is not None and process.is_alive():
            process.kill()

    # -- the Device interface --------------------------------------------------------------
    def state(self) -> DeviceState:
        if self._connection is None:
            zeros = np.zeros(self.profile.dof)
            return DeviceState(zeros, zeros.copy(), 0.0, False, False, 0.0, self._error)
        state: DeviceState = self._call("state")
        return state

    def move_to(self, q_rad: FloatArray, moving_time_s: float = 2.0, blocking: bool = True) -> CommandReport:
        report: CommandReport = self._call("move_to", np.asarray(q_rad, dtype=float), moving_time_s, blocking=False)
        if blocking and report.sent:
            self.wait_for_motion()
        return report

    def wait_for_motion(self, timeout_s: float = 10.0) -> bool:
        """Block until the current move has ended and the joints have settled (or a reflex stopped it)."""
        over, left_s = self._call("motion_over")
        deadline = time.monotonic() + left_s + timeout_s
        while not over:
            if time.monotonic() > deadline:
                return False
            time.sleep(WAIT_POLL_S)
            over, _ = self._call("motion_over")
        return self._call("motion_settled")

    def set_gripper(self, width_m: float, blocking: bool = False) -> float:
        width: float = self._call("set_gripper", float(width_m), blocking=False)
        if blocking:
            time.sleep(self.profile.gripper.travel_time_s())
        return width

    def stop(self) -> None:
        if self._connection is not None:
            self._call("stop")

    @property
    def scene_name(self) -> str:
        return self.scene.name

    @property
    def sim_time_s(self) -> float:
        value: float = self._call("sim_time_s")
        return value

    def object_pose(self, name: str) -> tuple[FloatArray, FloatArray]:
        pose: tuple[FloatArray, FloatArray] = self._call("object_pose", name)
        return pose

    def movable_object_poses(self) -> dict[str, tuple[FloatArray, FloatArray]]:
        if self._connection is None:
            return {}
        poses: dict[str, tuple[FloatArray, FloatArray]] = self._call("movable_object_poses")
        return poses

    def finger_contacts(self, object_name: str) -> int:
        return int(self._call("finger_contacts", object_name))

    def arm_contacts(self) -> dict[str, int]:
        if self._connection is None:
            return {}
        contacts: dict[str, int] = self._call("arm_contacts")
        return contacts

    def restore_objects(self, poses: dict[str, tuple[FloatArray, FloatArray]],
                        clearance_m: float | None = 0.005) -> list[str]:
        deferred: list[str] = self._call("restore_objects", poses, clearance_m)
        return deferred

    def set_out_fixed_objects(self, poses: dict[str, tuple[FloatArray, FloatArray]]) -> None:
        self._call("set_out_fixed_objects", poses)

    def last_command_target(self) -> FloatArray | None:
        target: FloatArray | None = self._call("last_command_target")
        return target

    def link_poses(self) -> dict[str, FloatArray]:
        poses: dict[str, FloatArray] = self._call("link_poses")
        return poses

    def reset_object(self, name: str, position_m: FloatArray, yaw_rad: float = 0.0) -> None:
        self._call("reset_object", name, np.asarray(position_m, dtype=float), float(yaw_rad))

    def placed_object_poses(self) -> dict[str, tuple[FloatArray, FloatArray]]:
        poses: dict[str, tuple[FloatArray, FloatArray]] = self._call("placed_object_poses")
        return poses

    def set_joint_positions_now(self, q_rad: FloatArray) -> None:
        """Teleport the arm (within limits) — for tests and scene resets, never for operation."""
        self._call("set_joint_positions_now", np.asarray(q_rad, dtype=float))

    def show_state(self, q_rad: FloatArray, gripper_width_m: float,
                   objects: dict[str, tuple[FloatArray, FloatArray]]) -> None:
        self._call("show_state", np.asarray(q_rad, dtype=float), float(gripper_width_m), objects)
