"""A simulated arm in PyBullet (DIRECT mode, no window of its own).

Two clocks:
- ``realtime=True``: a background thread steps the physics at wall-clock pace (the GUI).
- ``realtime=False``: time advances only when the caller asks (``advance``, a blocking
  ``move_to``), as fast as the machine allows (validation, tests, benchmarks).

The arm's joints follow the quintic time profile of :mod:`handteach.robot.trajectory`
through a computed-torque servo (the mass matrix from the model, torque limits from the
URDF); near a joint limit the joint is pinned by a velocity motor, and a collision reflex
holds the arm where a stop starts to give way under a saturated push into a contact. The
fingers are position motors with a force limit, so a closing gripper stops on an object and
squeezes it with that force.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from handteach.native_output import native_stdout_to_stderr

with native_stdout_to_stderr():  # PyBullet prints its build time on import
    import pybullet
    from pybullet_utils.bullet_client import BulletClient

from handteach.devices.base import CommandReport, Device, DeviceError, DeviceState, FloatArray, check_target
from handteach.robot.profile import RobotProfile
from handteach.robot.scene import Scene, SceneObject, load_scene
from handteach.robot.trajectory import MotionPlan, QuinticSegment, plan_within_limits
from handteach.thread_priority import PHYSICS_NICE, lower_this_threads_priority

# a URDF inertia this many times that of a solid box of the link's size is a placeholder
PLACEHOLDER_INERTIA_RATIO = 3.0
MIN_INERTIA_KG_M2 = 1e-6   # massless frames (a flange) get this, not zero
# a joint's stop holds this many times the torque of all the arm's servos together
HARD_STOP_FACTOR = 10.0
# a pinned joint that something blocks pushes on it with what its servo has left, at least this
# share of its torque limit (a pin with no force would not hold it against a sudden shove)
PIN_FLOOR = 0.1


@dataclass(frozen=True)
class SimConfig:
    timestep_s: float = 1.0 / 240.0     # PyBullet's default; contacts stay stable for small cubes
    # PyBullet uses 50; at 50 the Panda's 70 N fingers sink 5-8 mm into a held cube and it slips
    # 5 mm in a 1 s move, at 100 they sink 2 mm and it slips < 1 mm
    solver_iterations: int = 100
    arm_torque_nm: float | None = None  # None: each joint's URDF effort limit (87/12 N m Panda, 1-2 N m PX100)
    start_pose: str = "sleep"           # where a real arm is when its driver starts
    settle_tolerance_rad: float = 1e-3  # "arrived" for blocking moves
    servo_bandwidth_rad_s: float = 100.0  # stiffness of the joint servo loop (~16 Hz)
    integral_gain: float = 0.2          # removes the steady offset of a held load
    integral_zone_rad: float = 0.05     # integrate only this close to the reference (no wind-up when blocked)
    torque_headroom: float = 1.5        # torque limit >= this x the model's need for the profile
    limit_braking_factor: float = 2.0   # the joint-limit guard brakes at this multiple of the profile acceleration
    stop_time_s: float = 0.025          # braking time of stop(); a servo's emergency deceleration
    # Collision reflex (a real arm's: Franka's stops when a joint passes its limit): an arm that
    # pushes into something with saturated torque so that a stop yields by this much stops
    # and holds there (a free arm stays within 0.01 mrad of its stops)
    reflex_past_stop_rad: float = 5e-4
    with_ground: bool = True            # False: the arm in free space (limit tests, no table)


class SimDevice(Device):
    """PyBullet arm with a scene; see the module docstring for its clocks."""

    simulated = True

    def __init__(
        self,
        profile: RobotProfile,
        scene: str | Scene | None = None,
        realtime: bool = False,
        config: SimConfig | None = None,
    ) -> None:
        super().__init__(profile)
        self.config = config or SimConfig()
        self.scene: Scene = scene if isinstance(scene, Scene) else load_scene(scene or profile.default_scene)
        self.realtime = realtime
        self._lock = threading.RLock()
        self._client: BulletClient | None = None
        self._thread: threading.Thread | None = None
        self._running = threading.Event()
        self._sim_time_s = 0.0
        self.robot_id = -1
        self.object_ids: dict[str, int] = {}
        self._arm_joint_ids: list[int] = []
        self._finger_joint_ids: list[int] = []
        self.link_ids: dict[str, int] = {}
        self._segment: MotionPlan | None = None
        self._command_target: FloatArray | None = None   # the last move/stream target (not a stop's brake)
        self._stream_end: tuple[FloatArray, FloatArray] | None = None   # (q, v) of the last streamed sample
        self._gripper_target_value = profile.gripper.joint_value(profile.gripper.open_width_m)
        self._gripper_motor_value: float | None = None   # what the finger motors were last told
        self._error: str | None = None
        # called after every physics step, under the lock (measurements that must see each step)
        self._step_listeners: list[Callable[[], None]] = []
        self._placed: dict[str, tuple[FloatArray, FloatArray]] = {}   # reset_object's placements

    def add_step_listener(self, listener: Callable[[], None]) -> Callable[[], None]:
        """Call `listener` after every physics step (it may read state()); returns a remover."""
        with self._lock:
            self._step_listeners.append(listener)
        return lambda: self._step_listeners.remove(listener)

    # -- lifecycle -------------------------------------------------------------------------
    def connect(self) -> None:
        with self._lock:
            if self._client is not None:
                return
            with native_stdout_to_stderr():  # its URDF warnings go to stdout otherwise
                client = BulletClient(connection_mode=pybullet.DIRECT)
                client.setGravity(0, 0, -9.81)
                client.setTimeStep(self.config.timestep_s)
                client.setPhysicsEngineParameter(numSolverIterations=self.config.solver_iterations)
                self._client = client
                self._gripper_motor_value = None
                self._error = None
                if self.config.with_ground:
                    self._load_ground()
                self._load_robot()
                for obj in self.scene.objects:
                    self.object_ids[obj.name] = self._load_object(obj)
                self._placed = {}   # a new world stands as the scene file lays it out
                self._prepare_step()
            start = self.profile.sleep_rad if self.config.start_pose == "sleep" else self.profile.home_rad
            self._reset_arm(start)
        if self.realtime:
            self._running.set()
            self._thread = threading.Thread(target=self._realtime_loop, name="sim-physics", daemon=True)
            self._thread.start()

    def disconnect(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        with self._lock:
            if self._client is not None:
                self._client.disconnect()
                self._client = None

    @property
    def connected(self) -> bool:
        return self._client is not None

    @property
    def client(self) -> BulletClient:
        if self._client is None:
            raise DeviceError("the simulated arm is not connected")
        return self._client

    @property
    def sim_time_s(self) -> float:
        return self._sim_time_s

    # -- loading ---------------------------------------------------------------------------
    def _load_ground(self) -> None:
        c = self.client
        shape = c.createCollisionShape(pybullet.GEOM_PLANE)
        visual = c.createVisualShape(pybullet.GEOM_PLANE, rgbaColor=[0.8, 0.8, 0.8, 1])
        ground = c.createMultiBody(0, shape, visual, [0, 0, 0])
        c.changeDynamics(ground, -1, lateralFriction=0.6)
        self.object_ids["ground"] = ground

    def _load_robot(self) -> None:
        c = self.client
        c.setAdditionalSearchPath(str(self.profile.package_dir))
        flags = pybullet.URDF_USE_INERTIA_FROM_FILE
        self.robot_id = c.loadURDF(str(self.profile.urdf_path), [0, 0, 0], useFixedBase=True, flags=flags)
        names = {}
        for j in range(c.getNumJoints(self.robot_id)):
            info = c.getJointInfo(self.robot_id, j)
            names[info[1].decode()] = j
            self.link_ids[info[12].decode()] = j
            # motors are set explicitly below; switch off PyBullet's default velocity motors
            c.setJointMotorControl2(self.robot_id, j, pybullet.VELOCITY_CONTROL, force=0)
            # the servo model supplies all damping; Bullet's default would act as a drag
            c.changeDynamics(self.robot_id, j, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0)
        self.link_ids[c.getBodyInfo(self.robot_id)[0].decode()] = -1
        missing = [j for j in (*self.profile.arm_joints, *self.profile.gripper.joints) if j not in names]
        if missing:
            raise DeviceError(f"{self.profile.name} URDF lacks joints {missing}")
        self._arm_joint_ids = [names[j] for j in self.profile.arm_joints]
        self._finger_joint_ids = [names[j] for j in self.profile.gripper.joints]
        # inverse dynamics works on the movable joints only, in joint-index order
        movable = [j for j in range(c.getNumJoints(self.robot_id))
                   if c.getJointInfo(self.robot_id, j)[2] != pybullet.JOINT_FIXED]
        if len(movable) != len(self._arm_joint_ids) + len(self._finger_joint_ids):
            raise DeviceError(f"{self.profile.name}: every movable joint must be an arm or finger joint")
        self._num_dof = len(movable)
        self._replace_placeholder_inertias()
        self._arm_dof = np.array([movable.index(j) for j in self._arm_joint_ids])
        self._finger_dof = np.array([movable.index(j) for j in self._finger_joint_ids])
        # Torque limits come from the model: the URDF's effort limit of each arm joint
        effort = np.array([c.getJointInfo(self.robot_id, j)[10] for j in self._arm_joint_ids], dtype=float)
        cap = self.config.arm_torque_nm
        if cap is not None:
            effort = np.where(effort > 0, np.minimum(effort, cap), cap)
        if np.any(effort <= 0):
            raise DeviceError(f"{self.profile.name} URDF gives no effort limit for some arm joints; set arm_torque_nm")
        # ... but never below what the arm's own model needs to run the profile: gravity plus
        # every joint at its acceleration limit, with headroom for the servo's corrections.
        # (pybullet_data's panda.urdf gives every link a placeholder inertia of 0.1 kg m^2,
        # which puts 0.6 kg m^2 on joint 7: its 12 N m would not even reach 20 rad/s^2.)
        self._torque_limit = np.maximum(effort, self.config.torque_headroom * self._profile_torque_need())
        self._saturated = False
        self._reflexes = 0             # collision reflexes so far (a blocking move reports its own)
        self.last_reflex: str | None = None   # what the last reflex stopped on
        # PyBullet's joint stops at the profile's limits (the Panda's URDF ones are wider), with
        # the force of a mechanical stop: more than all the arm's servos together can press on it
        # ... and a joint pinned to its servo's velocity near a limit (see _engage_hard_stops)
        # with all the servos' torque: what presses on it, not ten times that into an obstacle
        self._pin_torque_nm = float(np.sum(self._torque_limit))
        stop_torque_nm = HARD_STOP_FACTOR * self._pin_torque_nm
        self._pinned = np.zeros(len(self._arm_joint_ids), dtype=bool)
        self._pin_force_nm = np.zeros(len(self._arm_joint_ids))   # each pin motor's force in the last step
        self._pin_blocked = np.zeros(len(self._arm_joint_ids), dtype=bool)   # ... cut to the servo's own
        for joint_id, low, high in zip(self._arm_joint_ids, self.profile.lower_rad, self.profile.upper_rad,
                                       strict=True):
            c.changeDynamics(self.robot_id, joint_id, jointLowerLimit=float(low), jointUpperLimit=float(high),
                             jointLimitForce=stop_torque_nm)
        self._stop_bounds = [(float(low), float(high)) for low, high in zip(self.profile.lower_rad,
                                                                            self.profile.upper_rad, strict=True)]
        for link in self._finger_joint_ids:
            c.changeDynamics(self.robot_id, link, lateralFriction=1.0, spinningFriction=0.03,
                             frictionAnchor=True)
        if len(self._finger_joint_ids) == 2:
            # The real grippers move both fingers through one mechanism; without this
            # coupling a held object drifts sideways between two independent motors.
            left, right = self._finger_joint_ids
            gear = c.createConstraint(self.robot_id, left, self.robot_id, right, pybullet.JOINT_GEAR,
                                      [1, 0, 0], [0, 0, 0], [0, 0, 0])
            c.changeConstraint(gear, gearRatio=-1, erp=0.2, maxForce=4 * self.profile.gripper.force_n)

    def _replace_placeholder_inertias(self) -> None:
        """Give links whose URDF inertia cannot belong to them the inertia of a solid box of their size.

        pybullet_data's panda.urdf gives every link 0.1 kg m^2, the 0.1 kg fingers and the
        massless flange included: 0.6 kg m^2 on joint 7, which makes the wrist sluggish and
        the fingers' contacts soft (a squeezed cube sinks into them by millimetres). A link's
        inertia larger than PLACEHOLDER_INERTIA_RATIO x that of a solid box filling its
        bounding box (isotropic: m (a^2 + b^2 + c^2) / 18) is taken for such a placeholder.
        """
        c = self.client
        for link in range(c.getNumJoints(self.robot_id)):
            mass, _, inertia = c.getDynamicsInfo(self.robot_id, link)[:3]
            low, high = c.getAABB(self.robot_id, link)
            box = mass * float(np.sum(np.square(np.subtract(high, low)))) / 18.0
            if max(inertia) > max(PLACEHOLDER_INERTIA_RATIO * box, MIN_INERTIA_KG_M2):
                c.changeDynamics(self.robot_id, link, localInertiaDiagonal=[max(box, MIN_INERTIA_KG_M2)] * 3)

    def _profile_torque_need(self, samples: int = 200) -> FloatArray:
        """Per arm joint, max over sampled poses of |gravity| + |M| @ acceleration limits [N m]."""
        c = self.client
        rng = np.random.default_rng(0)
        q_all = np.zeros(self._num_dof)
        q_all[self._finger_dof] = self._gripper_target_value
        zeros = [0.0] * self._num_dof
        need = np.zeros(len(self._arm_joint_ids))
        for _ in range(samples):
            q_all[self._arm_dof] = rng.uniform(self.profile.lower_rad, self.profile.upper_rad)
            g = np.asarray(c.calculateInverseDynamics(self.robot_id, q_all.tolist(), zeros, zeros))[self._arm_dof]
            M = np.asarray(c.calculateMassMatrix(self.robot_id, q_all.tolist()))[np.ix_(self._arm_dof, self._arm_dof)]
            need = np.maximum(need, np.abs(g) + np.abs(M) @ self.profile.acceleration_rad_s2)
        return need

    def _load_object(self, obj: SceneObject) -> int:
        c = self.client
        color = list(obj.color_rgba)
        if obj.role == "target":
            # a flat marker that nothing collides with
            visual = c.createVisualShape(pybullet.GEOM_CYLINDER, radius=obj.size_m[0], length=0.001,
                                         rgbaColor=color)
            return int(c.createMultiBody(0, -1, visual, list(obj.position_m)))
        half = list(obj.half_extents_m)
        shape = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
        visual = c.createVisualShape(pybullet.GEOM_BOX, halfExtents=half, rgbaColor=color)
        orientation = c.getQuaternionFromEuler([0, 0, obj.yaw_rad])
        body = c.createMultiBody(obj.mass_kg, shape, visual, list(obj.position_m), orientation)
        c.changeDynamics(body, -1, lateralFriction=obj.friction, spinningFriction=0.002,
                         rollingFriction=0.0001)
        return int(body)

    def _reset_arm(self, q: FloatArray) -> None:
        c = self.client
        for joint_id, value in zip(self._arm_joint_ids, q, strict=True):
            c.resetJointState(self.robot_id, joint_id, float(value), 0.0)
        for joint_id in self._finger_joint_ids:
            c.resetJointState(self.robot_id, joint_id, self._gripper_target_value, 0.0)
        self._segment = MotionPlan.hold(self._sim_time_s, np.asarray(q, dtype=float))
        self._stream_end = None
        self._integral_error = np.zeros(len(self._arm_joint_ids))
        self._saturated = False

    # -- stepping --------------------------------------------------------------------------
    def _prepare_step(self) -> None:
        """What every physics step uses and that never changes: the servo's constants, buffers,
        and the client's calls bound once (the client looks each call up anew otherwise)."""
        cfg, profile = self.config, self.profile
        c = self.client
        dt = cfg.timestep_s
        w = cfg.servo_bandwidth_rad_s
        self._velocity_low = -profile.velocity_rad_s
        self._half_w = 0.5 * w
        self._two_w = 2.0 * w
        self._integral_w3 = cfg.integral_gain * w**3
        self._integral_max = cfg.integral_zone_rad / max(cfg.integral_gain * w, 1e-9)
        braking = cfg.limit_braking_factor * profile.acceleration_rad_s2
        # _stoppable_speed's terms at the limit guard's deceleration
        self._brake_dt = -braking * dt
        self._brake_dt_squared = (braking * dt) ** 2
        self._two_brake = 2.0 * braking
        self._hard_stop_band = profile.velocity_rad_s**2 / (
            2.0 * cfg.limit_braking_factor * profile.acceleration_rad_s2)
        self._torque_low = -self._torque_limit
        self._q_all = np.zeros(self._num_dof)
        self._dq_all = np.zeros(self._num_dof)
        self._a_all = np.zeros(self._num_dof)      # the fingers' entries stay 0
        self._stop_low = np.array([b[0] for b in self._stop_bounds])
        self._stop_high = np.array([b[1] for b in self._stop_bounds])
        self._get_joint_states = c.getJointStates
        self._inverse_dynamics = c.calculateInverseDynamics
        self._motor_control_array = c.setJointMotorControlArray
        self._step_simulation = c.stepSimulation

    # -- stepping --------------------------------------------------------------------------
    def _step_once(self) -> None:
        segment = self._segment
        assert segment is not None
        lower, upper = self.profile.lower_rad, self.profile.upper_rad
        p, v, a = segment.sample(self._sim_time_s)
        # a replaced target started in motion may overshoot: the reference stops at the limit
        at_limit = (p <= lower) | (p >= upper)
        if at_limit.any():
            p = np.minimum(np.maximum(p, lower), upper)
            v = np.where(at_limit, 0.0, v)
            a = np.where(at_limit, 0.0, a)
        # Computed-torque control: PyBullet's position motors sag under gravity, which
        # would put the arm millimetres off its commanded poses. All gains act in joint
        # acceleration and are mapped to torque by the arm's own model (inverse dynamics and
        # mass matrix), so one law fits every arm.
        cfg = self.config
        dt = cfg.timestep_s
        arm = self._get_joint_states(self.robot_id, self._arm_joint_ids)
        q = np.array([s[0] for s in arm])
        dq = np.array([s[1] for s in arm])
        motor_torque = np.array([s[3] for s in arm])   # a pinned joint's: its pin motor's, last step
        error = p - q
        # Far from the reference (blocked, after a collision, a teleport) the servo returns at
        # no more than the joint speed limit; close to it this is the plain PD w^2 e + 2w (v - dq).
        v_des = v + np.minimum(np.maximum(self._half_w * error, self._velocity_low), self.profile.velocity_rad_s)
        # Integral only near the reference and while the torques are not saturated: no wind-up.
        if self._saturated:
            integral = self._integral_error + 0.0    # as adding zero increments: -0.0 reads +0.0
        else:
            integral = self._integral_error + np.where(np.abs(error) < cfg.integral_zone_rad, error * dt, 0.0)
        i_max = self._integral_max
        self._integral_error = np.minimum(np.maximum(integral, -i_max), i_max)
        a_cmd = a + self._two_w * (v_des - dq) + self._integral_w3 * self._integral_error
        # Joint-limit guard (PyBullet's URDF limits are soft and wider than the profile's): keep
        # every joint able to stop inside its range at limit_braking_factor x its acceleration limit.
        v_hi = self._stoppable_speed(upper - q, dt)
        v_lo = -self._stoppable_speed(q - lower, dt)
        a_low, a_high = (v_lo - dq) / dt, (v_hi - dq) / dt
        a_cmd = np.minimum(np.maximum(a_cmd, a_low), a_high)
        fingers = self._get_joint_states(self.robot_id, self._finger_joint_ids)
        q_all, dq_all, a_all = self._q_all, self._dq_all, self._a_all
        q_all[self._arm_dof], dq_all[self._arm_dof], a_all[self._arm_dof] = q, dq, a_cmd
        q_all[self._finger_dof] = [s[0] for s in fingers]
        dq_all[self._finger_dof] = [s[1] for s in fingers]
        tau = np.asarray(self._inverse_dynamics(self.robot_id, q_all.tolist(), dq_all.tolist(), a_all.tolist()))
        tau_arm = tau[self._arm_dof]
        limit = self._torque_limit
        self._saturated = bool((np.abs(tau_arm) > limit).any())
        if self._saturated:
            # Scale the commanded acceleration as a whole (not each torque on its own, which
            # turns the arm's motion sideways through the inertia coupling and can wedge it
            # against its limits), keeping gravity and Coriolis compensation.
            c = self.client
            M = np.asarray(c.calculateMassMatrix(self.robot_id, q_all.tolist()))[np.ix_(self._arm_dof, self._arm_dof)]
            Ma = M @ a_cmd
            h = tau_arm - Ma
            # ... but never the joint-limit guard's braking: a contact that loads the servo (the
            # arm pressed on the table) must not let a joint be pushed past its limit.
            a_cmd = np.minimum(np.maximum(self._feasible_scale(h, Ma, limit) * a_cmd, a_low), a_high)
            tau_arm = h + M @ a_cmd
        tau_arm = np.minimum(np.maximum(tau_arm, self._torque_low), limit)
        if self._collision_reflex(q):
            self._hold_here(q, dq)   # from the next step: the arm stops pushing
        self._engage_hard_stops(q, dq + a_cmd * dt, tau_arm, motor_torque)   # v: what the servo aims for
        self._motor_control_array(self.robot_id, self._arm_joint_ids, pybullet.TORQUE_CONTROL,
                                  forces=tau_arm.tolist())
        if self._gripper_motor_value != self._gripper_target_value:
            # PyBullet keeps a motor's setting: send it only when the target changes
            g = self.profile.gripper
            for joint_id in self._finger_joint_ids:
                # per-joint call: only setJointMotorControl2 takes a speed limit for one joint
                self.client.setJointMotorControl2(
                    self.robot_id, joint_id, pybullet.POSITION_CONTROL,
                    targetPosition=self._gripper_target_value, force=g.force_n,
                    positionGain=0.05, maxVelocity=g.speed_m_s,
                )
            self._gripper_motor_value = self._gripper_target_value
        self._step_simulation()
        self._sim_time_s += self.config.timestep_s
        for listener in self._step_listeners:
            listener()

    def _collision_reflex(self, q: FloatArray) -> bool:
        """True when the arm pushes into a contact so hard that a stop yields: stop it.

        Why: an arm whose servos press it, saturated, on the table with its joints at their
        stops (a fuzzed target below the table top, all joints at a limit) loads the contact
        with kilonewtons where the levers are short, and PyBullet's joint stops then give way
        by over 10 mrad (the Panda's wrist, levered by the waist dragging the hand over the
        table). A real arm does not keep pushing: its reflex stops it when a joint passes its
        limit. Here: saturated torque, a contact, and a joint more than reflex_past_stop_rad
        past its stop. The stop recovers within a few steps once the arm holds. (An arm that
        pushes on an obstacle without yielding a stop, e.g. one dragging its hand back over
        the table, goes on, and a blocking move reports "did not settle".)
        """
        if not self._saturated:
            return False
        past_stop_rad = float(np.max(np.maximum(q - self.profile.upper_rad, self.profile.lower_rad - q)))
        if past_stop_rad <= self.config.reflex_past_stop_rad:
            return False
        contacts = self.client.getContactPoints(self.robot_id)
        if not contacts:
            return False
        names = {body: name for name, body in self.object_ids.items()}
        links = {index: link for link, index in self.link_ids.items()}
        strongest = max(contacts, key=lambda point: point[9])
        self.last_reflex = (f"{links.get(strongest[3], 'a link')} on {names.get(strongest[2], 'an object')} "
                            f"({strongest[9]:.0f} N)")
        self._reflexes += 1
        return True

    def _hold_here(self, q: FloatArray, dq: FloatArray) -> None:
        """Brake to rest within stop_time_s from the measured motion and hold there (no wind-up)."""
        T = self.config.stop_time_s
        rest = np.clip(q + 0.5 * dq * T, self.profile.lower_rad, self.profile.upper_rad)
        self._segment = MotionPlan((QuinticSegment.plan(self._sim_time_s, q, dq, np.zeros_like(q), rest, T),))
        self._stream_end = None
        self._integral_error[:] = 0.0

    def _engage_hard_stops(self, q: FloatArray, v_next: FloatArray, tau_servo: FloatArray,
                           motor_torque: FloatArray) -> None:
        """Hold joints at their limits the way a mechanical stop does, against any contact.

        Why contact pushed joints past their limits: the guard brakes with the servo's torque,
        and a contact can press harder than that (a PX100 finger pushed on the table by the
        2 N m shoulder and elbow folds the 1 N m wrist). PyBullet's joint-limit constraint is
        solved with the contacts, but it acts only once a joint is already past its bound,
        after a whole step of the contact's push (tens of mrad on a light link), and then does
        not push it back. So within the guard's braking distance of a limit:

        - a joint the servo does not drive outwards gets the bound moved onto it: the
          constraint row is active and the joint cannot move outwards in this step;
        - a joint the servo drives towards the limit (at most at the guard's stoppable speed)
          moves at exactly that velocity, held to it by a velocity motor with the torque of all
          the servos together (no servo can press harder on it through a contact; the stop's
          strength would drive the arm into an obstacle so hard that the solver lets the
          joints next to it leak past their stops).

        The pin motor holds back a joint that a contact shoves towards its limit; it must not
        push one towards the limit that something blocks: a blocked Panda wrist pinned with all
        the servos' 470 N m pressed its hand on the table with 2.6 kN, which levered the joint
        next to it 10 mrad past its stop. So a pin that pushed towards the limit with more than
        what the joint's own servo has left (its torque limit less the servo's torque) pushes
        with no more than that in the next step: the joint presses on an obstacle as its servo
        would, and the full force returns once the motor no longer has to push it there.

        Both are solved with the contacts; the stop holds HARD_STOP_FACTOR x all the servos' torque.
        """
        lower, upper = self.profile.lower_rad, self.profile.upper_rad
        band = self._hard_stop_band     # where the limit guard brakes from full speed
        hold_high = (q >= upper) | ((q >= upper - band) & (v_next <= 0.0))
        hold_low = (q <= lower) | ((q <= lower + band) & (v_next >= 0.0))
        # past a limit the bound stays at it: the constraint's error correction pushes it back
        high = np.where(hold_high, np.minimum(q, upper), upper)
        low = np.where(hold_low, np.maximum(q, lower), lower)
        c = self.client
        # (pinned both ways for this step: inside the band a contact cannot backdrive it either)
        towards_upper = (q < upper) & (q >= upper - band) & (v_next > 0.0)
        towards_lower = (q > lower) & (q <= lower + band) & (v_next < 0.0)
        pinned = towards_upper | towards_lower
        if pinned.any() or self._pinned.any():
            limit_side = np.where(towards_upper, 1.0, -1.0)
            # what the joint's own servo has left to push with (a little at least: a held joint)
            servo_left_nm = np.maximum(self._torque_limit - np.abs(tau_servo), PIN_FLOOR * self._torque_limit)
            pushed_nm = np.where(self._pinned, limit_side * motor_torque, 0.0)   # towards the limit
            still_blocked = self._pin_blocked & (pushed_nm >= 0.99 * self._pin_force_nm)
            newly_blocked = ~self._pin_blocked & (pushed_nm > servo_left_nm)
            blocked = pinned & self._pinned & (still_blocked | newly_blocked)
            force = np.where(pinned, np.where(blocked, servo_left_nm, self._pin_torque_nm), 0.0)
            c.setJointMotorControlArray(self.robot_id, self._arm_joint_ids, pybullet.VELOCITY_CONTROL,
                                        targetVelocities=np.where(pinned, v_next, 0.0).tolist(),
                                        forces=force.tolist())
            self._pin_force_nm, self._pin_blocked = force, blocked
        self._pinned = pinned
        moved = (low != self._stop_low) | (high != self._stop_high)
        if moved.any():
            for i in np.flatnonzero(moved).tolist():
                bounds = (float(low[i]), float(high[i]))
                # PyBullet moves its limit constraint's bounds without rebuilding it
                c.changeDynamics(self.robot_id, self._arm_joint_ids[i], jointLowerLimit=bounds[0],
                                 jointUpperLimit=bounds[1])
                self._stop_bounds[i] = bounds
                self._stop_low[i], self._stop_high[i] = bounds

    def _stoppable_speed(self, distance: FloatArray, dt: float) -> FloatArray:
        """Highest speed towards a limit `distance` away from which the joint still stops
        before it at the limit guard's deceleration, counting the travel of the coming step;
        pushes back past it."""
        d = np.maximum(distance, 0.0)
        inside = self._brake_dt + np.sqrt(self._brake_dt_squared + self._two_brake * d)
        return np.where(distance >= 0.0, inside, distance / (2.0 * dt))

    @staticmethod
    def _feasible_scale(h: FloatArray, Ma: FloatArray, limit: FloatArray) -> float:
        """Largest s in [0, 1] with |h + s Ma| <= limit for every joint (0 if h alone exceeds it)."""
        s = 1.0
        for hj, mj, tj in zip(h, Ma, limit, strict=True):
            if abs(hj) >= tj:
                return 0.0
            if mj > 0:
                s = min(s, (tj - hj) / mj)
            elif mj < 0:
                s = min(s, (-tj - hj) / mj)
        return max(s, 0.0)

    def advance(self, seconds: float) -> None:
        """Run the physics for a span of sim time (fast clock only)."""
        if self.realtime:
            raise DeviceError("advance() is for the fast clock; the realtime clock runs by itself")
        steps = int(round(seconds / self.config.timestep_s))
        with self._lock:
            for _ in range(steps):
                self._step_once()

    def _realtime_loop(self) -> None:
        # the tracker goes first when the cores are busy: the sim keeps its clock by catching up
        lower_this_threads_priority(PHYSICS_NICE)
        wall_start = time.perf_counter()
        sim_start = self._sim_time_s
        max_catch_up_steps = 20  # after a stall, slow the sim down rather than spiral
        while self._running.is_set():
            lag = (time.perf_counter() - wall_start) - (self._sim_time_s - sim_start)
            steps = min(int(lag / self.config.timestep_s), max_catch_up_steps)
            if steps > 0:
                try:
                    with self._lock:
                        for _ in range(steps):
                            self._step_once()
                            # a catch-up runs steps back to back: let a thread waiting for the
                            # interpreter (the tracker's) in between, not after all of them
                            time.sleep(0)
                except Exception as exc:  # the arm must report, not vanish silently
                    self._error = f"simulation stopped: {exc}"
                    self._running.clear()
                    return
                if lag > 0.5:
                    wall_start = time.perf_counter()
                    sim_start = self._sim_time_s
            else:
                # sleep until the next step is due: fewer wake-ups competing with the tracker
                time.sleep(max(self.config.timestep_s - lag, 0.0005))

    # -- state -----------------------------------------------------------------------------
    def _read_joints(self) -> tuple[FloatArray, FloatArray, float]:
        c = self.client
        states = c.getJointStates(self.robot_id, self._arm_joint_ids)
        q = np.array([s[0] for s in states])
        dq = np.array([s[1] for s in states])
        fingers = c.getJointStates(self.robot_id, self._finger_joint_ids)
        width = self.profile.gripper.width_per_joint * float(np.mean([s[0] for s in fingers]))
        return q, dq, width

    def state(self) -> DeviceState:
        with self._lock:
            if self._client is None:
                zeros = np.zeros(self.profile.dof)
                return DeviceState(zeros, zeros.copy(), 0.0, False, False, self._sim_time_s, self._error)
            q, dq, width = self._read_joints()
            moving = bool(self._segment is not None and not self._segment.done(self._sim_time_s))
            return DeviceState(q, dq, width, True, moving, self._sim_time_s, self._error)

    # -- commands --------------------------------------------------------------------------
    def move_to(self, q_rad: FloatArray, moving_time_s: float = 2.0, blocking: bool = True) -> CommandReport:
        requested = np.asarray(q_rad, dtype=float).reshape(-1)
        target, clipped, refused = check_target(self.profile, requested)
        if target is None:
            return CommandReport(requested, None, moving_time_s, refused_reason=refused)
        if not np.isfinite(moving_time_s) or moving_time_s <= 0:
            return CommandReport(requested, None, moving_time_s, refused_reason="moving_time must be > 0")
        notes: list[str] = []
        with self._lock:
            if self._client is None:
                raise DeviceError("the simulated arm is not connected")
            if self._error is not None:   # the physics thread died: nothing would execute it
                raise DeviceError(self._error)
            assert self._segment is not None
            t = self._sim_time_s
            reflexes = self._reflexes
            p0, v0, a0 = self._segment.sample(t)
            self._stream_end = None
            self._command_target = target.copy()
            self._segment = plan_within_limits(t, p0, v0, a0, target, moving_time_s,
                                               self.profile.velocity_rad_s, self.profile.acceleration_rad_s2,
                                               self.profile.lower_rad, self.profile.upper_rad)
            duration = self._segment.duration_s
            if duration > moving_time_s + 1e-9:
                notes.append(f"slowed to {duration:.2f} s to respect velocity/acceleration limits")
        settled = self.wait_for_motion(duration + 1.0) if blocking else True
        if blocking and self._reflexes != reflexes:
            notes.append(f"blocked: stopped by the collision reflex, {self.last_reflex}; holding there")
        elif not settled:
            notes.append("did not settle at the target (blocked, or the simulation stopped)")
        return CommandReport(requested, target, duration, clipped, notes=tuple(notes))

    def stream_to(self, q_rad: FloatArray, v_rad_s: FloatArray, period_s: float) -> CommandReport:
        """One sample of a streamed joint trajectory: q reached with velocity v one period from now.

        Like franka_ros's position streaming with velocities: a controller running at a fixed
        rate (the retargeting QP) sends each step's position and velocity, ``q = q_prev + v T``.
        The reference moves with constant acceleration ``(v - v_prev) / T`` over each period,
        the controller's own, running half a period behind the samples (through ``q - v T / 2``,
        which keeps position and velocity consistent); a quintic through ``q`` itself would
        put acceleration spikes of about three times that inside every period. The position
        is checked like ``move_to``'s, the velocity clipped to the profile. Stream a last
        sample with v = 0 to come to rest.
        """
        requested = np.asarray(q_rad, dtype=float).reshape(-1)
        target, clipped, refused = check_target(self.profile, requested)
        if target is None:
            return CommandReport(requested, None, period_s, refused_reason=refused)
        v = np.asarray(v_rad_s, dtype=float).reshape(-1)
        if v.shape != target.shape or not np.isfinite(v).all():
            return CommandReport(requested, None, period_s, refused_reason="velocity must be finite, one per joint")
        if not np.isfinite(period_s) or period_s <= 0:
            return CommandReport(requested, None, period_s, refused_reason="period must be > 0")
        v = np.clip(v, -self.profile.velocity_rad_s, self.profile.velocity_rad_s)
        with self._lock:
            if self._client is None:
                raise DeviceError("the simulated arm is not connected")
            if self._error is not None:
                raise DeviceError(self._error)
            assert self._segment is not None
            t = self._sim_time_s
            if self._stream_end is not None and t >= self._segment.end_time_s - 1e-9:
                # the last sample was reached on time: continue from it in motion
                p0, v0 = self._stream_end
            else:
                p0, v0, _ = self._segment.sample(t)
            p1 = np.clip(target - 0.5 * period_s * v, self.profile.lower_rad, self.profile.upper_rad)
            a = (v - v0) / period_s
            self._segment = MotionPlan((QuinticSegment.plan(t, p0, v0, a, p1, period_s, v1=v, a1=a),))
            self._command_target = target.copy()
            self._stream_end = (p1, v.copy())
        return CommandReport(requested, target, period_s, clipped)

    def follow(self, plan: MotionPlan) -> None:
        """Play a trajectory that came from outside (the ROS arm); the caller checked its points."""
        with self._lock:
            if self._client is None:
                raise DeviceError("the simulated arm is not connected")
            self._segment = plan

    def reference(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The servo's setpoint now: position, velocity, acceleration."""
        with self._lock:
            assert self._segment is not None
            return self._segment.sample(self._sim_time_s)

    def wait_for_motion(self, timeout_s: float = 10.0) -> bool:
        """Block until the current move has ended and the joints have settled.

        The move's end is read again at every step: a collision reflex (or stop()) replaces
        it with a short brake. After a reflex's brake the wait ends (False unless settled):
        the move is over, the arm holds where it was stopped."""
        with self._lock:
            if self._segment is None:
                return True
            reflexes = self._reflexes
        if not self.realtime:
            with self._lock:
                while self._sim_time_s < self._move_end_s():
                    self._step_once()
                while (self._sim_time_s < self._move_end_s() + timeout_s and not self._settled()
                       and self._reflexes == reflexes):
                    self._step_once()
                return self._settled()
        deadline_wall = time.monotonic() + (self._move_end_s() - self._sim_time_s) + timeout_s
        while time.monotonic() < deadline_wall:
            with self._lock:
                if self._sim_time_s >= self._move_end_s() and (self._settled() or self._reflexes != reflexes):
                    return self._settled()
            time.sleep(0.002)
        return False

    def _move_end_s(self) -> float:
        assert self._segment is not None
        return self._segment.end_time_s

    def _settled(self) -> bool:
        assert self._segment is not None
        q, _, _ = self._read_joints()
        return bool(np.max(np.abs(q - self._segment.target_rad)) <= self.config.settle_tolerance_rad)

    def set_gripper(self, width_m: float, blocking: bool = False) -> float:
        g = self.profile.gripper
        if not np.isfinite(width_m):
            raise ValueError("gripper width must be finite")
        width = float(np.clip(width_m, g.closed_width_m, g.open_width_m))
        if self._error is not None:
            raise DeviceError(self._error)
        with self._lock:
            self._gripper_target_value = g.joint_value(width)
        if blocking:
            travel_s = g.travel_time_s()
            if self.realtime:
                time.sleep(travel_s)
            else:
                self.advance(travel_s)
        return width

    def stop(self) -> None:
        """Brake to rest within stop_time_s from the measured motion and hold there."""
        with self._lock:
            if self._client is None or self._segment is None:
                return
            q, dq, _ = self._read_joints()
            self._hold_here(q, dq)

    # -- scene access (validation, tests, the 3D view) ------------------------------------
    def object_pose(self, name: str) -> tuple[FloatArray, FloatArray]:
        """Position [m] and quaternion (x, y, z, w) of a scene object."""
        with self._lock:
            pos, quat = self.client.getBasePositionAndOrientation(self.object_ids[name])
        return np.array(pos), np.array(quat)

    @property
    def scene_name(self) -> str:
        return self.scene.name

    def movable_object_poses(self) -> dict[str, tuple[FloatArray, FloatArray]]:
        with self._lock:
            if self._client is None:
                return {}
            return {obj.name: self.object_pose(obj.name) for obj in self.scene.objects if obj.mass_kg > 0}

    def reset_object(self, name: str, position_m: FloatArray, yaw_rad: float = 0.0) -> None:
        """Place an object (as an operator sets out the parts): it is also where placed_object_poses()
        has it from now on."""
        with self._lock:
            c = self.client
            body = self.object_ids[name]
            quaternion = c.getQuaternionFromEuler([0, 0, yaw_rad])
            c.resetBasePositionAndOrientation(body, list(map(float, position_m)), quaternion)
            c.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0])
            self._placed[name] = (np.array(position_m, dtype=float), np.array(quaternion, dtype=float))

    def placed_object_poses(self) -> dict[str, tuple[FloatArray, FloatArray]]:
        """Where each object was last placed (the scene file's layout, then every reset_object), whatever
        the arm has done with it since: (position [m], quaternion xyzw) by name."""
        with self._lock:
            placed = {obj.name: (np.array(obj.position_m, dtype=float),
                                 np.array([0.0, 0.0, np.sin(obj.yaw_rad / 2), np.cos(obj.yaw_rad / 2)]))
                      for obj in self.scene.objects}
            placed.update({name: (p.copy(), q.copy()) for name, (p, q) in self._placed.items()})
            return placed

    def link_poses(self) -> dict[str, FloatArray]:
        """T_link_to_base of every link (URDF link frames) in the current state."""
        with self._lock:
            c = self.client
            poses: dict[str, FloatArray] = {}
            for link, index in self.link_ids.items():
                if index < 0:
                    pos, quat = c.getBasePositionAndOrientation(self.robot_id)
                else:
                    state = c.getLinkState(self.robot_id, index, computeForwardKinematics=True)
                    pos, quat = state[4], state[5]
                T = np.eye(4)
                T[:3, :3] = np.array(c.getMatrixFromQuaternion(quat)).reshape(3, 3)
                T[:3, 3] = pos
                poses[link] = T
            return poses

    def set_joint_positions_now(self, q_rad: FloatArray) -> None:
        """Teleport the arm (within limits) — for tests and scene resets, never for operation."""
        target, _, refused = check_target(self.profile, q_rad)
        if target is None:
            raise ValueError(refused)
        with self._lock:
            self._reset_arm(target)

    def show_state(self, q_rad: FloatArray, gripper_width_m: float,
                   objects: dict[str, tuple[FloatArray, FloatArray]]) -> None:
        """Put arm, fingers and objects where a recording says they were, without stepping the
        physics (rendering recorded states). The arm's joints are clipped to the limits."""
        target, _, refused = check_target(self.profile, q_rad)
        if target is None:
            raise ValueError(refused)
        with self._lock:
            c = self.client
            for joint_id, value in zip(self._arm_joint_ids, target, strict=True):
                c.resetJointState(self.robot_id, joint_id, float(value), 0.0)
            finger = self.profile.gripper.joint_value(float(gripper_width_m))
            for joint_id in self._finger_joint_ids:
                c.resetJointState(self.robot_id, joint_id, finger, 0.0)
            for name, (pos, quat) in objects.items():
                body = self.object_ids.get(name)
                if body is not None:
                    c.resetBasePositionAndOrientation(body, [float(v) for v in pos], [float(v) for v in quat])

    def last_command_target(self) -> FloatArray | None:
        """The target of the last move or streamed sample (a stop or a reflex's brake is none)."""
        with self._lock:
            return None if self._command_target is None else self._command_target.copy()

    def arm_contacts(self) -> dict[str, int]:
        """Scene objects touching any link of the arm or gripper, with their contact point counts."""
        with self._lock:
            if self._client is None:
                return {}
            touching: dict[str, int] = {}
            for name, body in self.object_ids.items():
                points = self.client.getContactPoints(self.robot_id, body)
                if points:
                    touching[name] = len(points)
            return touching

    def restore_objects(self, poses: dict[str, tuple[FloatArray, FloatArray]],
                        clearance_m: float | None = 0.005) -> list[str]:
        """Put movable objects at these poses, at rest. One that would overlap the arm where it stands
        (closer than clearance_m) stays where it is; the names of those are returned. None: wherever
        the arm is (a part put back between the fingers that held it)."""
        deferred: list[str] = []
        movable = {obj.name for obj in self.scene.objects if obj.mass_kg > 0}
        with self._lock:
            c = self.client
            for name, (position_m, quaternion_xyzw) in poses.items():
                body = self.object_ids.get(name)
                if body is None or name not in movable:
                    continue
                before = c.getBasePositionAndOrientation(body)
                c.resetBasePositionAndOrientation(body, [float(v) for v in position_m],
                                                  [float(v) for v in quaternion_xyzw])
                if clearance_m is not None and c.getClosestPoints(self.robot_id, body, clearance_m):
                    c.resetBasePositionAndOrientation(body, before[0], before[1])   # the arm is in the way
                    deferred.append(name)
                c.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0])
        return deferred

    def set_out_fixed_objects(self, poses: dict[str, tuple[FloatArray, FloatArray]]) -> None:
        fixed = {obj.name for obj in self.scene.objects if obj.mass_kg <= 0}
        with self._lock:
            for name, (position_m, quaternion_xyzw) in poses.items():
                body = self.object_ids.get(name)
                if body is None or name not in fixed:
                    continue
                self.client.resetBasePositionAndOrientation(body, [float(v) for v in position_m],
                                                            [float(v) for v in quaternion_xyzw])
                self._placed[name] = (np.array(position_m, dtype=float), np.array(quaternion_xyzw, dtype=float))

    def finger_contacts(self, object_name: str) -> int:
        """How many finger links touch a scene object."""
        with self._lock:
            body = self.object_ids[object_name]
            return sum(
                1 for link in self._finger_joint_ids
                if self.client.getContactPoints(self.robot_id, body, linkIndexA=link)
            )
