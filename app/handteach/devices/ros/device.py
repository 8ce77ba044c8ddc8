"""A real arm over ROS 1, behind the same Device interface as the simulator.

rospy lives in the system's ROS Python, not in the application's environment, so the ROS
work happens in an agent process (``agent.py``) that this device starts and talks to over
JSON lines. Every move is planned here, with the same time profile as the simulated arm:
a quintic from where the arm is commanded to be (or, at rest, where it is measured), stretched
to the velocity and acceleration limits; every point is checked against the joint limits
before it is handed over; a start too far from the measured state is refused.

The same agent forwards the objects' poses from their PoseStamped topics (``object_poses()``),
so an adapted replay over ROS needs no second process.

The arm's driver can die or freeze while the master stays up: no joint state for
``state_timeout_s`` and the arm is lost (``connected`` false, ``state().error`` says so, every
command refused) until joint states come again, from the same driver or one started anew; the
first move then starts from where the arm is measured, never from the old plan. How late each
joint state arrives (its stamp against its receipt, less the least seen since connecting, so a
driver on another computer with its own clock is not "late") is ``state().late_s``; the live loop
holds on late states rather than command from them.
"""

from __future__ import annotations

import threading
import time
from collections import deque

import numpy as np

from handteach.devices.base import CommandReport, Device, DeviceError, DeviceState, FloatArray, check_target
from handteach.devices.ros.link import AgentLink, Event
from handteach.devices.ros.object_poses import RosObjectPoses
from handteach.devices.ros.settings import RosSettings, ros_settings
from handteach.robot.profile import RobotProfile
from handteach.robot.scene import Scene
from handteach.robot.trajectory import MotionPlan, QuinticSegment, plan_within_limits

PLANS_KEPT = 100   # 3 s of live commands at 30 Hz


class RosDevice(Device):
    def __init__(
        self,
        profile: RobotProfile,
        master_uri: str | None = None,
        robot_name: str | None = None,
        python: str | None = None,
        lead_s: float = 0.02,                 # a trajectory starts this far ahead, so it arrives in time
        # the commanded start may differ this much from the measured state (as the replay's drift
        # watchdog allows): a replay at the recorded pace streams a move every frame, each starting
        # while the arm still trails the last, and a grasp squeezing a cube deflects the PX100's wrist
        # by ~0.11 rad; an arm blocked or pushed further is refused (a new start there would be no
        # continuation of what the servos were following)
        max_start_error_rad: float = 0.15,
        # no JointState for this long: the driver is lost (its node killed, frozen, unplugged);
        # the drivers publish at 30-100 Hz, so this is ten or more missed states
        state_timeout_s: float = 0.6,
        stop_time_s: float = 0.1,             # braking time of stop(), within the acceleration limits
    ) -> None:
        super().__init__(profile)
        self.settings: RosSettings = ros_settings(profile, master_uri, robot_name, python)
        self.lead_s = lead_s
        self.max_start_error_rad = max_start_error_rad
        self.state_timeout_s = state_timeout_s
        self.stop_time_s = stop_time_s
        self._lock = threading.Lock()
        self._link: AgentLink | None = None
        self._q: FloatArray | None = None
        self._dq = np.zeros(profile.dof)
        self._stamp_s = 0.0
        self._recv_s = 0.0
        self._recv_monotonic_s = 0.0                  # the same, on a clock no wall-clock jump moves
        self._least_transit_s: float | None = None   # least (receipt - stamp) since connecting
        self._late_s = 0.0                            # how much later than that the last state came
        self._silent = False                          # the last look found no joint state for too long
        self._width_m = profile.gripper.open_width_m
        self._width_cmd_m: float | None = None
        self._plan: MotionPlan | None = None
        # the plans of the last few seconds: a joint state is compared with the one in force when it
        # was measured (a late state would otherwise be held against a newer plan's start)
        self._plans: deque[MotionPlan] = deque(maxlen=PLANS_KEPT)
        self._error: str | None = None
        self._heartbeat: threading.Thread | None = None
        self._closing = threading.Event()
        self.command_starts_s: list[float] = []       # each trajectory's start time (wall clock)
        self.samples: list[tuple[float, FloatArray, float]] | None = None  # (stamp, q, width) when recording
        self._next_id = 0
        self._object_poses: RosObjectPoses | None = None   # made by object_poses(), kept across reconnects

    @property
    def name(self) -> str:
        return f"ROS {self.settings.master_uri}"

    # -- lifecycle -------------------------------------------------------------------------
    def connect(self) -> None:
        if self.connected:
            return
        self._error = None
        self._q = None
        self._set_plan(None)
        self._least_transit_s, self._late_s, self._silent = None, 0.0, False
        link = AgentLink(self.settings, "driver", self.profile.arm_joints, self._on_event)
        link.start()
        self._link = link
        deadline = time.monotonic() + 2.0
        while self._q is None and time.monotonic() < deadline:
            time.sleep(0.01)
        if self._q is None:
            link.close()
            self._link = None
            raise DeviceError(f"no joint state from {self.settings.topics['joint_states']}")
        self._closing.clear()
        self._heartbeat = threading.Thread(target=self._beat, name="ros-heartbeat", daemon=True)
        self._heartbeat.start()
        if self._object_poses is not None:
            self._subscribe_object_poses()   # a new agent knows nothing of the last one's subscriptions

    def disconnect(self) -> None:
        self._closing.set()
        link, self._link = self._link, None
        if link is not None:
            link.close()
        if self._heartbeat is not None:
            self._heartbeat.join(timeout=2.0)
            self._heartbeat = None

    @property
    def connected(self) -> bool:
        return self._link is not None and self._link.alive and self._error is None and self._silence() is None

    def _silence(self) -> str | None:
        """Why the arm is lost while its link is up: no joint state for too long (None: states flow)."""
        if self._q is None or self._link is None or self._closing.is_set():
            return None
        quiet_s = time.monotonic() - self._recv_monotonic_s
        if quiet_s <= self.state_timeout_s:
            return None
        self._silent = True
        return (f"lost the arm's driver: no joint state on {self.settings.topics['joint_states']} for "
                f"{quiet_s:.1f} s (its node ended or froze); nothing is sent until it publishes again")

    def _beat(self) -> None:
        """The agent holds the arm when these stop (the application hung or died)."""
        period_s = self.settings.watchdog_s / 3.0
        while not self._closing.wait(period_s):
            link = self._link
            if link is None or not link.alive:
                return
            try:
                link.send({"op": "ping"})
            except DeviceError:
                return

    # -- object poses ----------------------------------------------------------------------
    def object_poses(self, scene: Scene | None = None) -> RosObjectPoses:
        """The objects' poses from their PoseStamped topics, as an ObjectPoseSource.

        The topics are the profile's ``object_pose_topics``, each overridden or added to by the
        scene's ``ros_pose_topic``; the agent subscribes them now (or when connected). One source
        per device: a later call changes its topics. A lost link leaves its poses to grow stale.
        """
        topics = self.settings.pose_topics_for(scene)
        if self._object_poses is None:
            self._object_poses = RosObjectPoses(topics, self.settings.base_frame)
        else:
            self._object_poses.set_topics(topics)
        if self._link is not None and self._link.alive:
            self._subscribe_object_poses()
        return self._object_poses

    def _subscribe_object_poses(self) -> None:
        source, link = self._object_poses, self._link
        if source is None or link is None:
            return
        try:
            link.send(self.settings.object_poses_order(source.topics))
        except DeviceError as exc:
            source.lost(str(exc))
            return
        source.resumed()

    def _on_event(self, event: Event) -> None:
        kind = event.get("ev")
        if self._object_poses is not None:
            self._object_poses.on_event(event)
        if kind == "state":
            self._on_state(event)
        elif kind == "gripper_state":
            self._width_from(dict(zip(event["name"], event["position"], strict=False)))
        elif kind in ("lost", "error", "closed") and not self._closing.is_set():
            self._error = str(event.get("message") or "the ROS link closed")

    def _on_state(self, event: Event) -> None:
        positions = dict(zip(event["name"], event["position"], strict=False))
        velocities = dict(zip(event["name"], event["velocity"], strict=False)) if event["velocity"] else {}
        try:
            q = np.array([positions[j] for j in self.profile.arm_joints], dtype=float)
        except KeyError:
            return
        dq = np.array([velocities.get(j, 0.0) for j in self.profile.arm_joints], dtype=float)
        received_s = time.time()
        stamp_s = float(event["stamp"])
        resumed = False
        with self._lock:
            if self._silent:
                # the driver is back (or a new one): the old plan is no continuation of where it is
                self._set_plan(None)
                self._silent, resumed = False, True
            self._q, self._dq = q, dq
            self._stamp_s = stamp_s
            self._recv_s = received_s
            self._recv_monotonic_s = time.monotonic()
            transit_s = received_s - stamp_s
            if self._least_transit_s is None or transit_s < self._least_transit_s:
                self._least_transit_s = transit_s
            self._late_s = transit_s - self._least_transit_s
        link = self._link
        if resumed and link is not None:
            try:   # a frozen driver that wakes up must not go on with what it was sent before
                link.send({"op": "hold"})
            except DeviceError:
                pass
        self._width_from(positions)
        if self.samples is not None:
            self.samples.append((self._stamp_s, q, self._width_m))

    def _width_from(self, positions: dict[str, float]) -> None:
        values = [abs(positions[j]) for j in self.profile.gripper.joints if j in positions]
        if values:
            self._width_m = self.profile.gripper.width_per_joint * float(np.mean(values))

    # -- state -----------------------------------------------------------------------------
    def state(self) -> DeviceState:
        with self._lock:
            now_s = time.time()
            q = self._q.copy() if self._q is not None else np.zeros(self.profile.dof)
            moving = self._plan is not None and not self._plan.done(now_s)
            silence = self._silence()
            age_s = (now_s - self._recv_s) + self._late_s if self._q is not None else 0.0
            return DeviceState(q, self._dq.copy(), self._width_m, self.connected, moving,
                               self._stamp_s or now_s, self._error or silence, age_s, self._late_s)

    def _measured(self) -> FloatArray:
        if self._error is not None:
            raise DeviceError(self._error)
        silence = self._silence()
        if silence is not None:
            raise DeviceError(silence)
        if not self.connected or self._q is None:
            raise DeviceError("the ROS arm is not connected")
        return self._q.copy()

    # -- commands --------------------------------------------------------------------------
    def move_to(self, q_rad: FloatArray, moving_time_s: float = 2.0, blocking: bool = True) -> CommandReport:
        requested = np.asarray(q_rad, dtype=float).reshape(-1)
        target, clipped, refused = check_target(self.profile, requested)
        if target is None:
            return CommandReport(requested, None, moving_time_s, refused_reason=refused)
        if not np.isfinite(moving_time_s) or moving_time_s <= 0:
            return CommandReport(requested, None, moving_time_s, refused_reason="moving_time must be > 0")
        with self._lock:
            measured = self._measured()
            start_s = time.time() + self.lead_s
            plan = self._continue_from(start_s, measured)
            if isinstance(plan, str):
                return CommandReport(requested, None, moving_time_s, refused_reason=plan)
            p0, v0, a0 = plan
            new_plan = plan_within_limits(start_s, p0, v0, a0, target, moving_time_s,
                                          self.profile.velocity_rad_s, self.profile.acceleration_rad_s2,
                                          self.profile.lower_rad, self.profile.upper_rad)
            problem = self._send_plan(new_plan)
            if problem:
                return CommandReport(requested, None, moving_time_s, refused_reason=problem)
            self._set_plan(new_plan)
            self.command_starts_s.append(start_s)
        notes = []
        duration = new_plan.duration_s
        if duration > moving_time_s + 1e-9:
            notes.append(f"slowed to {duration:.2f} s to respect velocity/acceleration limits")
        if blocking:
            self._sleep_until(new_plan.end_time_s + 0.1)
        return CommandReport(requested, target, duration, clipped, notes=tuple(notes))

    def _continue_from(self, start_s: float, measured: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray] | str:
        """Where the new trajectory starts: the current one's setpoint (smooth), or the measured
        state at rest. A start too far from the measured state is refused (reason returned)."""
        rest = (measured, np.zeros_like(measured), np.zeros_like(measured))
        if self._plan is None:
            return rest
        p0, v0, a0 = self._plan.sample(start_s)
        if self._plan.done(start_s) and np.max(np.abs(p0 - measured)) > self.max_start_error_rad:
            return rest   # the last move ended short of its target (blocked): go on from where the arm is
        # the measured state is compared with where the arm was told to be when it was measured (its
        # stamp), not with the setpoint a lead ahead: in a fast move the two are apart by the
        # state's age times the speed, which is no sign of a blocked or pushed arm
        measured_at_s = self._stamp_s if 0.0 < self._stamp_s <= start_s else start_s
        then = self._setpoint_at(measured_at_s)
        error = np.abs(then - measured)
        worst = int(np.argmax(error))
        if error[worst] > self.max_start_error_rad:
            return (f"the trajectory would start {error[worst]:.3f} rad from the measured "
                    f"{self.profile.arm_joints[worst]} (allowed {self.max_start_error_rad:.3f}); stop() first")
        return p0, v0, a0

    def _set_plan(self, plan: MotionPlan | None) -> None:
        self._plan = plan
        if plan is None:
            self._plans.clear()
        else:
            self._plans.append(plan)

    def _setpoint_at(self, t_s: float) -> FloatArray:
        """Where the arm was told to be at t_s: by the plan in force then (the oldest kept, before them all)."""
        for plan in reversed(self._plans):
            if plan.start_time_s <= t_s:
                return plan.sample(t_s)[0]
        return self._plans[0].sample(t_s)[0]

    def _send_plan(self, plan: MotionPlan) -> str | None:
        """Sample the plan at the command rate, check every point, hand it to the agent."""
        assert self._link is not None
        dt = 1.0 / self.settings.command_rate_hz
        duration = plan.duration_s
        n = max(int(np.ceil(duration / dt - 1e-9)), 1)
        times = np.minimum(np.arange(n + 1) * dt, duration)
        points = [plan.sample(plan.start_time_s + t) for t in times]
        positions = np.array([p for p, _, _ in points])
        velocities = np.array([v for _, v, _ in points])
        accelerations = np.array([a for _, _, a in points])
        # a move replaced in motion may swing a hair past a limit: the setpoint stops there (as the sim's does)
        at_limit = (positions <= self.profile.lower_rad) | (positions >= self.profile.upper_rad)
        positions = np.clip(positions, self.profile.lower_rad, self.profile.upper_rad)
        velocities[at_limit] = 0.0
        accelerations[at_limit] = 0.0
        for p in positions:   # the last guard before anything leaves: every point within the limits
            sent, _, refused = check_target(self.profile, p)
            if sent is None or np.any(np.abs(sent - p) > 1e-9):
                return f"a trajectory point leaves the joint limits ({refused or 'clipped'})"
        if np.any(np.abs(velocities) > self.profile.velocity_rad_s * 1.001):
            return "a trajectory point exceeds the velocity limits"
        self._next_id += 1
        if self.settings.driver == "interbotix":
            # one goal; the servos' time-based profile makes the motion (as the simulated arm's does)
            self._link.send({"op": "goal", "id": self._next_id, "q": plan.target_rad.tolist(),
                             "moving_time_s": duration, "accel_time_s": min(0.3, 0.5 * duration)})
            return None
        self._link.send({
            "op": "trajectory", "id": self._next_id, "stamp": plan.start_time_s, "t": times.tolist(),
            "p": positions.tolist(), "v": velocities.tolist(), "a": accelerations.tolist(),
        })
        return None

    def _sleep_until(self, wall_s: float) -> None:
        while (remaining := wall_s - time.time()) > 0:
            problem = self._error or self._silence()
            if problem is not None:
                raise DeviceError(problem)
            time.sleep(min(remaining, 0.05))

    def set_gripper(self, width_m: float, blocking: bool = False) -> float:
        g = self.profile.gripper
        if not np.isfinite(width_m):
            raise ValueError("gripper width must be finite")
        width = float(np.clip(width_m, g.closed_width_m, g.open_width_m))
        problem = self._error or self._silence()
        if problem is not None:
            raise DeviceError(problem)
        if self._link is None:
            raise DeviceError("the ROS arm is not connected")
        previous = self._width_cmd_m if self._width_cmd_m is not None else self._width_m
        closing = width < previous
        self._link.send({"op": "gripper", "width_m": width, "closing": closing, "finger_value": g.joint_value(width),
                         "force_n": g.force_n, "speed_m_s": g.speed_m_s,
                         "epsilon_m": float(self.settings.options.get("grasp_epsilon_m", 0.08))})
        self._width_cmd_m = width
        if blocking:
            self._sleep_until(time.time() + g.travel_time_s())
        return width

    def stop(self) -> None:
        """Brake from the measured motion to rest and hold there."""
        with self._lock:
            if self._link is None or self._q is None or self._error is not None:
                return
            if self._silence() is not None:
                # the last state is no basis for a braking plan: the agent holds where it last heard
                # the arm, which a frozen driver takes up if it wakes
                try:
                    self._link.send({"op": "hold"})
                except DeviceError:
                    pass
                self._set_plan(None)
                return
            q, dq = self._q.copy(), self._dq.copy()
            start_s = time.time() + self.lead_s
            T = max(self.stop_time_s, float(np.max(1.9 * np.abs(dq) / self.profile.acceleration_rad_s2)))
            rest = np.clip(q + 0.5 * dq * T, self.profile.lower_rad, self.profile.upper_rad)
            plan = MotionPlan((QuinticSegment.plan(start_s, q, dq, np.zeros_like(q), rest, T),))
            try:
                if self._send_plan(plan) is None:
                    self._set_plan(plan)
                else:
                    self._link.send({"op": "hold"})
                    self._set_plan(None)
            except DeviceError:
                pass   # a lost link cannot move the arm either
