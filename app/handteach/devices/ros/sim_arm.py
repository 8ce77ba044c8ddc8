"""The simulated arm as a ROS arm: the real driver's interface, backed by PyBullet.

For the Interbotix driver it subscribes ``commands/joint_group`` (each goal is reached in the
time-based profile set through the ``set_operating_modes`` service, as the servos do) and
``commands/joint_single`` (gripper PWM: + opens, - closes, 0 stops) and publishes the JointState with the arm joints,
``gripper``, ``left_finger`` and ``right_finger``; for a joint trajectory controller it plays
``JointTrajectory`` messages from their header stamp and serves the franka_gripper ``move``
and ``grasp`` actions. JointState goes out at ``state_rate_hz`` (100 Hz), stamped with the
wall time of the physics state it shows. The physics runs on its own thread, paced to the
wall clock, so a trajectory starts exactly at its stamp.
"""

from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass

import numpy as np

from handteach.devices.base import FloatArray, check_target
from handteach.devices.ros.link import AgentLink, Event
from handteach.devices.ros.settings import RosSettings, ros_settings
from handteach.devices.sim import SimConfig, SimDevice
from handteach.robot.profile import RobotProfile
from handteach.robot.scene import Scene
from handteach.robot.trajectory import MotionPlan, QuinticSegment


@dataclass(frozen=True)
class GripperEvent:
    sim_time_s: float
    closing: bool
    width_m: float


class RosSimArm:
    def __init__(self, profile: RobotProfile, master_uri: str | None = None, robot_name: str | None = None,
                 python: str | None = None, scene: str | Scene | None = None, state_rate_hz: float = 100.0,
                 config: SimConfig | None = None) -> None:
        self.profile = profile
        self.settings: RosSettings = ros_settings(profile, master_uri, robot_name, python)
        self.sim = SimDevice(profile, scene=scene, realtime=False, config=config)
        self.state_rate_hz = state_rate_hz
        self.link = AgentLink(self.settings, "arm", profile.arm_joints, self._on_event)
        self._events: queue.Queue[Event] = queue.Queue()
        self._running = threading.Event()
        self._thread: threading.Thread | None = None
        self._wall0_s = 0.0
        self._pending: list[tuple[float, MotionPlan]] = []      # trajectories waiting for their start
        self._gripper_done: list[tuple[float, int]] = []        # action goals finishing at a sim time
        self._profile_time_s = 2.0      # xs_sdk's default profile_velocity: 2000 ms
        self.command_starts_s: list[float] = []   # wall time at which each received move began
        self.received_s: list[float] = []         # wall time at which each arm command arrived over ROS
        self._playing: MotionPlan | None = None
        self.gripper_events: list[GripperEvent] = []
        self.refused: list[str] = []          # commands not executed, and why
        self.error: str | None = None

    # -- lifecycle -------------------------------------------------------------------------
    def start(self) -> None:
        self.sim.connect()
        try:
            self.link.start()
        except Exception:
            self.sim.disconnect()
            raise
        self._wall0_s = time.time() - self.sim.sim_time_s
        self._running.set()
        self._thread = threading.Thread(target=self._run, name="ros-sim-arm", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
            self._thread = None
        self.link.close()
        self.sim.disconnect()

    @property
    def alive(self) -> bool:
        return self._running.is_set() and self.link.alive and self.error is None

    def wall_time(self, sim_time_s: float) -> float:
        return self._wall0_s + sim_time_s

    # -- events from ROS -------------------------------------------------------------------
    def _on_event(self, event: Event) -> None:
        if event.get("ev") in ("lost", "error", "closed"):
            self.error = str(event.get("message"))
        self._events.put(event)

    def _handle(self, event: Event, now_s: float) -> None:
        kind = event.get("ev")
        if kind in ("trajectory", "group"):
            self.received_s.append(float(event["recv"]))
        if kind == "trajectory":
            self._on_trajectory(event, now_s)
        elif kind == "modes":
            self._on_modes(event)
        elif kind == "group":
            self._on_group(event, now_s)
        elif kind == "single":
            cmd = float(event["cmd"])
            g = self.profile.gripper
            if cmd > 0:
                self._gripper(now_s, False, g.open_width_m)
            elif cmd < 0:
                self._gripper(now_s, True, g.closed_width_m)
            else:   # PWM 0: the fingers stay where they are
                self.sim.set_gripper(self.sim.state().gripper_width_m)
        elif kind == "gripper_goal":
            width = float(event["width"])
            closing = event["action"] == "grasp"
            self._gripper(now_s, closing, width)
            self._gripper_done.append((now_s + self.profile.gripper.travel_time_s(), int(event["id"])))

    def _gripper(self, now_s: float, closing: bool, width_m: float) -> None:
        last = self.gripper_events[-1] if self.gripper_events else None
        if last is None or last.closing != closing:
            self.gripper_events.append(GripperEvent(now_s, closing, width_m))
        self.sim.set_gripper(width_m)

    def _checked(self, points: list[list[float]]) -> bool:
        for p in points:
            q, _, refused = check_target(self.profile, np.asarray(p, dtype=float))
            if q is None or np.any(np.abs(q - np.asarray(p)) > 1e-6):
                self.refused.append(f"a point outside the joint limits: {refused or 'out of range'}")
                return False
        return True

    def _on_trajectory(self, event: Event, now_s: float) -> None:
        names = list(event["joint_names"])
        if sorted(names) != sorted(self.profile.arm_joints):   # a controller rejects partial goals
            self.refused.append(f"trajectory for joints {names}")
            return
        order = [names.index(j) for j in self.profile.arm_joints]
        times = [float(t) for t in event["t"]]
        n = self.profile.dof

        def column(key: str) -> list[FloatArray]:
            rows = event[key]
            return [np.asarray(r, dtype=float)[order] if len(r) == n else np.zeros(n) for r in rows]

        positions, velocities, accelerations = column("p"), column("v"), column("a")
        if not positions or not self._checked([p.tolist() for p in positions]):
            return
        stamp = float(event["stamp"])
        start_s = max(stamp - self._wall0_s, now_s) if stamp > 0 else now_s
        self._pending.append((start_s, self._plan_from(start_s, times, positions, velocities, accelerations)))
        self.command_starts_s.append(self.wall_time(start_s))
        self._pending.sort(key=lambda item: item[0])

    def _plan_from(self, start_s: float, times: list[float], p: list[FloatArray], v: list[FloatArray],
                   a: list[FloatArray]) -> MotionPlan:
        """Segments through the points; the first leaves from the setpoint at the start (spliced
        as ros_control's joint trajectory controller does)."""
        before = self._plan_at(start_s)
        spliced = before.sample(start_s) if before is not None else self.sim.reference()
        segments = []
        t_prev, begin = 0.0, spliced
        for k, t in enumerate(times):
            if t <= t_prev + 1e-9:
                continue   # a point at the start: the setpoint is already there
            segments.append(QuinticSegment.through(start_s + t_prev, begin, (p[k], v[k], a[k]), t - t_prev))
            t_prev, begin = t, (p[k], v[k], a[k])
        return MotionPlan(tuple(segments)) if segments else MotionPlan.hold(start_s, p[-1])

    def _plan_at(self, t_s: float) -> MotionPlan | None:
        """The plan that will be playing at t_s: the newest pending one started by then, or the current one."""
        for start_s, plan in self._pending[::-1]:
            if start_s <= t_s:
                return plan
        return self._playing

    def _on_modes(self, event: Event) -> None:
        if event.get("name") == self.settings.options.get("group_name", "arm") and event.get("profile_type") == "time":
            self._profile_time_s = max(int(event["profile_velocity"]), 1) / 1000.0

    def _on_group(self, event: Event, now_s: float) -> None:
        cmd = np.asarray(event["cmd"], dtype=float)
        group = self.settings.options.get("group_name", "arm")
        if event.get("name") != group or cmd.size != self.profile.dof:
            # xs_sdk logs and ignores a command for another group or of the wrong length
            self.refused.append(f"joint_group command {event.get('name')!r} with {cmd.size} values")
            return
        if not self._checked([cmd.tolist()]):
            return
        # the servos' time-based profile: from where they are to the goal in profile_velocity ms
        self._playing = None
        self.command_starts_s.append(self.wall_time(now_s))
        self.sim.move_to(cmd, self._profile_time_s, blocking=False)

    def _follow(self, plan: MotionPlan) -> None:
        self._playing = plan
        self.sim.follow(plan)

    # -- the physics loop ------------------------------------------------------------------
    def _run(self) -> None:
        step_s = self.sim.config.timestep_s
        publish_every_s = 1.0 / self.state_rate_hz
        next_publish_s = self.sim.sim_time_s
        try:
            while self._running.is_set() and self.link.alive:
                now_s = self.sim.sim_time_s
                while True:
                    try:
                        self._handle(self._events.get_nowait(), now_s)
                    except queue.Empty:
                        break
                while self._pending and self._pending[0][0] <= now_s + 0.5 * step_s:
                    self._follow(self._pending.pop(0)[1])
                for done_s, goal_id in list(self._gripper_done):
                    if done_s <= now_s:
                        self._gripper_done.remove((done_s, goal_id))
                        self.link.send({"op": "gripper_done", "id": goal_id, "success": True})
                if now_s >= next_publish_s - 0.5 * step_s:
                    self._publish(now_s)
                    next_publish_s += publish_every_s
                lag_s = time.time() - self.wall_time(now_s)
                # behind: run the physics flat out (states keep their sim-time stamps, trajectories
                # start at their stamps); only after a long stall slip the clock instead
                if lag_s > 2.0:
                    self._wall0_s += lag_s
                    next_publish_s = now_s
                elif lag_s >= step_s:
                    self.sim.advance(step_s)
                else:
                    time.sleep(max(step_s - lag_s, 0.0005))
        except Exception as exc:   # report, never vanish
            self.error = f"the simulated ROS arm stopped: {exc}"
        finally:
            self._running.clear()

    def _publish(self, now_s: float) -> None:
        state = self.sim.state()
        g = self.profile.gripper
        finger = state.gripper_width_m / g.width_per_joint
        names = list(self.profile.arm_joints)
        position = [float(v) for v in state.q_rad]
        velocity = [float(v) for v in state.dq_rad_s]
        order: dict = {"op": "state", "stamp": self.wall_time(now_s)}   # type: ignore[type-arg]
        if self.settings.driver == "interbotix":
            # xs_sdk: joint_order, then the gripper's two fingers (+d and -d [m])
            names += [self.settings.options.get("gripper_joint", "gripper"), *g.joints]
            span = (g.open_width_m - g.closed_width_m) / g.width_per_joint
            servo_rad = (finger - g.closed_width_m / g.width_per_joint) / span * 1.5 - 0.75   # horn angle, approx.
            position += [servo_rad, finger, -finger]
            velocity += [0.0, 0.0, 0.0]
        else:
            order.update(gripper_name=list(g.joints), gripper_position=[finger] * len(g.joints))
        order.update(name=names, position=position, velocity=velocity)
        self.link.send(order)
