#!/usr/bin/python3
"""The ROS side of handteach: a small process run by the Python that has rospy.

It imports only the standard library, rospy, genpy/genmsg and actionlib, so it runs under the
system's ROS Python (Debian's ``python3-rospy``) while the application runs in its own
environment, and it can run on the robot's computer over ssh. It speaks JSON lines: the first
line on stdin is its configuration, every later line an order; every line it prints is an
event. Three roles:

- ``driver``: a client of a real arm driver (Interbotix xs_sdk, franka_ros, any ros_control
  joint trajectory controller): it reads the JointState topic, publishes the arm's
  trajectories and drives the gripper.
- ``arm``: the ROS face of a simulated arm (``handteach ros-sim``): it offers the same topics
  and actions as the real driver and forwards what it receives to the simulation.
- ``camera``: a workspace camera on a ``sensor_msgs/Image`` or ``CompressedImage`` topic. Images
  are too big for JSON: each ``frame`` event line gives its payload's size, and the image's bytes
  follow the line as they are (see ``CameraForwarder``).

The driver also forwards the objects' poses when asked (order ``object_poses``): each object's
newest ``geometry_msgs/PoseStamped`` becomes an ``object_pose`` event, at most ``max_rate_hz`` a
second per object; poses in another frame than the arm's base frame, or with non-finite values,
are refused and counted (``object_pose_refused``); a topic of another type is named
(``object_pose_problem``).

If the master cannot be reached, or goes away, it prints an ``error``/``lost`` event naming
the master and exits; it never waits forever.
"""

from __future__ import annotations

import json
import math
import os
import sys
import threading
import time
import xmlrpc.client

EXIT_NO_ROS = 3
EXIT_MASTER = 4
EXIT_SETUP = 5

_out_lock = threading.Lock()


_private_out = None   # the camera role's own binary channel (see use_private_stdout)


def emit(event: str, **fields: object) -> None:
    line = json.dumps({"ev": event, **fields})
    with _out_lock:
        if _private_out is not None:
            _private_out.write(line.encode() + b"\n")
            _private_out.flush()
            return
        sys.stdout.write(line + "\n")
        sys.stdout.flush()


def use_private_stdout() -> None:
    """Keep stdout for our events and frames alone: anything else printed goes to stderr.

    The camera role puts binary frames on stdout; a stray line from a library in the middle of
    one would break the stream, so file descriptor 1 is moved to a private descriptor first.
    """
    global _private_out
    sys.stdout.flush()
    private_fd = os.dup(1)
    os.dup2(2, 1)
    _private_out = os.fdopen(private_fd, "wb", buffering=1 << 20)


def fail(code: int, message: str) -> None:
    emit("error", message=message)
    os._exit(code)   # rospy's threads would keep the process alive


# -- the master ----------------------------------------------------------------------------
class _TimeoutTransport(xmlrpc.client.Transport):
    def __init__(self, timeout_s: float) -> None:
        super().__init__()
        self.timeout_s = timeout_s

    def make_connection(self, host):  # type: ignore[no-untyped-def]
        connection = super().make_connection(host)
        connection.timeout = self.timeout_s
        return connection


def master_proxy(uri: str, timeout_s: float = 1.0) -> xmlrpc.client.ServerProxy:
    return xmlrpc.client.ServerProxy(uri, transport=_TimeoutTransport(timeout_s))


def master_reachable(uri: str, timeout_s: float = 1.0) -> str | None:
    """None if the master answers, else why not."""
    try:
        code, _, _ = master_proxy(uri, timeout_s).getPid("/handteach")
    except (TimeoutError, OSError, xmlrpc.client.Error) as exc:
        return f"no ROS master at {uri} ({exc.__class__.__name__}: {exc})"
    if code != 1:
        return f"the process at {uri} is not a ROS master"
    return None


def watch_master(uri: str, period_s: float = 0.25, misses: int = 2) -> None:
    """Exit with a 'lost' event once the master stops answering (SIGKILL, network)."""
    missed = 0
    while True:
        time.sleep(period_s)
        problem = master_reachable(uri, timeout_s=0.5)
        missed = missed + 1 if problem else 0
        if missed >= misses:
            emit("lost", message=f"lost the ROS master at {uri}")
            os._exit(EXIT_MASTER)


# -- message classes -----------------------------------------------------------------------
def _split_full_text(full_text: str) -> tuple[str, dict[str, str]]:
    parts = full_text.split("\n" + "=" * 80 + "\n")
    deps = {}
    for dep in parts[1:]:
        header, _, body = dep.partition("\n")
        deps[header[5:].strip()] = body
    return parts[0], deps


def _definitions(*classes):  # type: ignore[no-untyped-def]
    defs: dict[str, str] = {}
    for cls in classes:
        core, deps = _split_full_text(cls._full_text)
        defs.setdefault(cls._type, core)
        for name, text in deps.items():
            defs.setdefault(name, text)
    return defs


_AUTOGEN = "# ====== DO NOT MODIFY! AUTOGENERATED FROM AN ACTION DEFINITION ======\n"


def _action_texts(pkg: str, name: str, text: str) -> dict[str, str]:
    """The seven .msg texts genaction derives from <pkg>/<name>.action."""
    pieces: list[list[str]] = [[]]
    for line in text.split("\n"):
        if line.startswith("---"):
            pieces.append([])
        else:
            pieces[-1].append(line + "\n")
    if len(pieces) != 3:
        raise ValueError(f"{pkg}/{name}.action: expected goal --- result --- feedback")
    goal, result, feedback = ("".join(p) for p in pieces)
    n = name
    return {
        f"{pkg}/{n}Action": _AUTOGEN + f"\n{n}ActionGoal action_goal\n{n}ActionResult action_result\n"
                                       f"{n}ActionFeedback action_feedback\n",
        f"{pkg}/{n}Goal": _AUTOGEN + goal,
        f"{pkg}/{n}ActionGoal": _AUTOGEN + f"\nHeader header\nactionlib_msgs/GoalID goal_id\n{n}Goal goal\n",
        f"{pkg}/{n}Result": _AUTOGEN + result,
        f"{pkg}/{n}ActionResult": _AUTOGEN + f"\nHeader header\nactionlib_msgs/GoalStatus status\n{n}Result result\n",
        f"{pkg}/{n}Feedback": _AUTOGEN + feedback,
        f"{pkg}/{n}ActionFeedback": _AUTOGEN + f"\nHeader header\nactionlib_msgs/GoalStatus status\n"
                                               f"{n}Feedback feedback\n",
    }


def generate_classes(messages: dict[str, str], actions: dict[str, str]) -> dict[str, type]:
    """Classes for message types Debian does not package, from their .msg/.action text.

    The MD5 sums come out as catkin's would, so a real driver accepts the connection.
    """
    import genmsg.msg_loader as loader
    import genpy.dynamic
    from actionlib_msgs.msg import GoalID, GoalStatus
    from genmsg.gentools import compute_full_text, compute_md5
    from std_msgs.msg import Header

    defs = _definitions(Header, GoalID, GoalStatus)
    defs.update(messages)
    wanted = list(messages)
    for full_name, text in actions.items():
        pkg, name = full_name.split("/")
        defs.update(_action_texts(pkg, name, text))
        wanted.append(f"{pkg}/{name}Action")
    context = loader.MsgContext.create_default()
    for name, text in defs.items():
        loader.load_msg_from_string(context, text, name)
    for name in defs:
        loader.load_depends(context, context.get_registered(name), {})
    classes: dict[str, type] = {}
    for name in wanted:
        spec = context.get_registered(name)
        generated = genpy.dynamic.generate_dynamic(name, compute_full_text(context, spec))
        if generated[name]._md5sum != compute_md5(context, spec):
            raise ValueError(f"generated {name} has the wrong MD5 sum")
        for key, cls in generated.items():
            classes.setdefault(key, cls)
    return classes


class _DynamicService:
    pass


def generate_service(full_name: str, text: str) -> type:
    """A service class (request and response) from its .srv text, MD5 as catkin makes it."""
    import genmsg.msg_loader as loader
    import genpy.dynamic
    from genmsg.gentools import compute_full_text, compute_md5

    context = loader.MsgContext.create_default()
    spec = loader.load_srv_from_string(context, text, full_name)
    loader.load_depends(context, spec.request, {})
    loader.load_depends(context, spec.response, {})
    request = genpy.dynamic.generate_dynamic(full_name + "Request", compute_full_text(context, spec.request))
    response = genpy.dynamic.generate_dynamic(full_name + "Response", compute_full_text(context, spec.response))
    return type(full_name.split("/")[1], (_DynamicService,), {
        "_type": full_name, "_md5sum": compute_md5(context, spec),
        "_request_class": request[full_name + "Request"], "_response_class": response[full_name + "Response"]})


# -- shared helpers ------------------------------------------------------------------------
def check_topic_type(uri: str, topic: str, expected: str) -> None:
    """Refuse a topic that the graph already carries with another message type."""
    try:
        code, _, types = master_proxy(uri, 2.0).getTopicTypes("/handteach")
    except (TimeoutError, OSError, xmlrpc.client.Error):
        return   # the watchdog reports a lost master
    if code != 1:
        return
    for name, kind in types:
        if name == topic and kind != expected and kind != "*":
            fail(EXIT_SETUP, f"topic {topic} carries {kind}, handteach expects {expected} (message type mismatch)")


def subscribers_of(uri: str, topic: str) -> list[str]:
    try:
        code, _, state = master_proxy(uri, 2.0).getSystemState("/handteach")
    except (TimeoutError, OSError, xmlrpc.client.Error):
        return []
    if code != 1:
        return []
    return [n for n in next((nodes for name, nodes in state[1] if name == topic), []) if not n.startswith("/handteach")]


def wait_for_reader(uri: str, publisher, topic: str, type_name: str, timeout_s: float) -> None:  # type: ignore[no-untyped-def]
    """The driver must subscribe our command topic and accept our message type."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if publisher.get_num_connections() > 0:
            return
        time.sleep(0.05)
    readers = subscribers_of(uri, topic)
    if readers:
        fail(EXIT_SETUP, f"{', '.join(readers)} subscribe{'s' if len(readers) == 1 else ''} {topic} but refused "
                         f"{type_name} (message type mismatch)")
    fail(EXIT_SETUP, f"nobody subscribes {topic}: wrong topic, or the arm's driver is not running")


def start_node(config: dict) -> None:
    uri = config["master_uri"]
    os.environ["ROS_MASTER_URI"] = uri   # also when run on another computer (over ssh)
    problem = master_reachable(uri, timeout_s=2.0)
    if problem:
        fail(EXIT_MASTER, problem)
    import rospy

    rospy.init_node(config.get("node_name", "handteach"), anonymous=True, disable_signals=True,
                    log_level=rospy.ERROR)
    threading.Thread(target=watch_master, args=(uri,), name="master-watch", daemon=True).start()


def read_orders(handle) -> None:  # type: ignore[no-untyped-def]
    """Run handle(order) for each stdin line; returns at end of input."""
    for line in sys.stdin:
        line = line.strip()
        if not line:
            continue
        try:
            order = json.loads(line)
        except ValueError:
            emit("warning", message=f"not a JSON order: {line[:80]}")
            continue
        if order.get("op") == "quit":
            return
        try:
            handle(order)
        except Exception as exc:   # a bad order must not end the arm's link
            emit("warning", message=f"order {order.get('op')!r} failed: {exc}")


# -- object poses: one PoseStamped topic per object --------------------------------------------
POSE_TYPE = "geometry_msgs/PoseStamped"


def pose_refusal(msg, base_frame: str) -> tuple[str, str] | None:  # type: ignore[no-untyped-def]
    """(reason, message) when a pose cannot be used as it is, else None.

    There is no tf lookup here: a pose must already be in the arm's base frame (an empty
    frame_id is taken as the base frame). A leading "/" (tf1 style) is ignored.
    """
    frame = msg.header.frame_id.lstrip("/")
    if frame and frame != base_frame.lstrip("/"):
        return "frame", f"frame_id {msg.header.frame_id!r} is not the arm's base frame {base_frame!r} (no tf lookup)"
    p, o = msg.pose.position, msg.pose.orientation
    values = (p.x, p.y, p.z, o.x, o.y, o.z, o.w)
    if not all(math.isfinite(v) for v in values):
        return "not_finite", "a position or orientation value is not finite"
    norm = math.sqrt(o.x * o.x + o.y * o.y + o.z * o.z + o.w * o.w)
    if abs(norm - 1.0) > 0.01:
        return "not_unit_quaternion", f"the orientation is not a unit quaternion (norm {norm:.3f})"
    return None


class ObjectPoseForwarder:
    """Subscribes each object's PoseStamped topic and forwards its newest pose as an event.

    rospy's queue of one keeps only the newest message; the sender thread then passes at most
    max_rate_hz poses per object to the application, so a fast perception node cannot flood
    the pipe. Refusals are counted per object and reason and reported at most once a second.
    """

    refusal_period_s = 1.0
    type_check_period_s = 1.0

    def __init__(self, uri: str) -> None:
        self.uri = uri
        self.lock = threading.Lock()
        self.wake = threading.Event()
        self.subscribers: dict[str, tuple[str, object]] = {}     # object -> (topic, rospy.Subscriber)
        self.base_frame = ""
        self.min_period_s = 1.0 / 30.0
        self.pending: dict[str, tuple[dict, float]] = {}          # object -> (event fields, monotonic receipt)
        self.last_sent_s: dict[str, float] = {}
        self.refused: dict[tuple[str, str], int] = {}             # (object, reason) -> messages refused
        self.refusal_news: dict[tuple[str, str], tuple[str, str]] = {}   # unreported: (topic, message)
        self.refusal_sent_s: dict[tuple[str, str], float] = {}
        self.problems: dict[str, str] = {}                        # object -> its topic's trouble
        threading.Thread(target=self._send, name="object-pose-send", daemon=True).start()
        threading.Thread(target=self._check_types, name="object-pose-types", daemon=True).start()

    def configure(self, order: dict) -> None:
        """Subscribe the order's {object: topic}; drop subscriptions no longer wanted."""
        import rospy
        from geometry_msgs.msg import PoseStamped

        wanted = {str(k): str(v) for k, v in dict(order.get("topics", {})).items()}
        with self.lock:
            self.base_frame = str(order.get("base_frame", ""))
            self.min_period_s = 1.0 / max(float(order.get("max_rate_hz", 30.0)), 1e-3)
            old = dict(self.subscribers)
        for name, (topic, subscriber) in old.items():
            if wanted.get(name) != topic:
                subscriber.unregister()   # type: ignore[attr-defined]
                with self.lock:
                    del self.subscribers[name]
                    self.pending.pop(name, None)
                    self.problems.pop(name, None)
                    for key in [k for k in self.refused if k[0] == name]:   # counts belong to one topic
                        del self.refused[key]
                        self.refusal_news.pop(key, None)
        subscribed = {}
        for name, topic in wanted.items():
            if name in old and old[name][0] == topic:
                subscribed[name] = topic
                continue
            try:
                subscriber = rospy.Subscriber(topic, PoseStamped, self._on_pose, callback_args=(name, topic),
                                              queue_size=1)
            except (ValueError, rospy.ROSException) as exc:   # an invalid name: that object only
                emit("object_pose_problem", object=name, topic=topic, message=f"cannot subscribe {topic}: {exc}")
                continue
            with self.lock:
                self.subscribers[name] = (topic, subscriber)
            subscribed[name] = topic
        emit("object_poses", topics=subscribed, base_frame=self.base_frame)
        self._check_types_once()

    def _on_pose(self, msg, args) -> None:  # type: ignore[no-untyped-def]
        name, topic = args
        received_s = time.monotonic()
        with self.lock:
            base_frame = self.base_frame
            if self.subscribers.get(name, ("",))[0] != topic:
                return   # a late message of a subscription just dropped
        refusal = pose_refusal(msg, base_frame)
        if refusal is not None:
            reason, message = refusal
            with self.lock:
                key = (name, reason)
                self.refused[key] = self.refused.get(key, 0) + 1
                self.refusal_news[key] = (topic, message)
            self.wake.set()
            return
        p, o = msg.pose.position, msg.pose.orientation
        fields = {"object": name, "topic": topic, "position": [p.x, p.y, p.z],
                  "quaternion_xyzw": [o.x, o.y, o.z, o.w], "stamp": msg.header.stamp.to_sec(),
                  "frame_id": msg.header.frame_id, "recv": time.time()}
        with self.lock:
            self.pending[name] = (fields, received_s)
        self.wake.set()

    def _send(self) -> None:
        """Pass on each object's newest pose, no more often than min_period_s; and new refusals."""
        timeout_s: float | None = None   # until the next held-back pose or refusal is due
        while True:
            self.wake.wait(timeout_s)
            self.wake.clear()
            now = time.monotonic()
            poses, refusals = [], []
            with self.lock:
                next_due = math.inf
                for name, (fields, received_s) in list(self.pending.items()):
                    due = self.last_sent_s.get(name, -math.inf) + self.min_period_s
                    if now >= due:
                        del self.pending[name]
                        self.last_sent_s[name] = now
                        poses.append((fields, received_s))
                    else:
                        next_due = min(next_due, due)
                for key, (topic, message) in list(self.refusal_news.items()):
                    due = self.refusal_sent_s.get(key, -math.inf) + self.refusal_period_s
                    if now >= due:
                        del self.refusal_news[key]
                        self.refusal_sent_s[key] = now
                        refusals.append((key, topic, message, self.refused[key]))
                    else:
                        next_due = min(next_due, due)
            for fields, received_s in poses:
                # the age since receipt is on this process's clock alone: the application needs no clock sync
                emit("object_pose", age_s=max(time.monotonic() - received_s, 0.0), **fields)
            for (name, reason), topic, message, count in refusals:
                emit("object_pose_refused", object=name, topic=topic, reason=reason, count=count, message=message)
            timeout_s = max(next_due - time.monotonic(), 0.0) if next_due < math.inf else None

    def _check_types(self) -> None:
        while True:
            time.sleep(self.type_check_period_s)
            self._check_types_once()

    def _check_types_once(self) -> None:
        """A publisher of another type never connects to our subscriber; the master tells its type."""
        with self.lock:
            subscribed = {name: topic for name, (topic, _) in self.subscribers.items()}
        if not subscribed:
            return
        try:
            code, _, types = master_proxy(self.uri, 1.0).getTopicTypes("/handteach")
        except (TimeoutError, OSError, xmlrpc.client.Error):
            return   # the master watch reports a lost master
        if code != 1:
            return
        carried = dict(types)
        for name, topic in subscribed.items():
            kind = carried.get(topic, POSE_TYPE)
            problem = "" if kind in (POSE_TYPE, "*") else (
                f"topic {topic} carries {kind}, handteach expects {POSE_TYPE} (message type mismatch)")
            with self.lock:
                if self.subscribers.get(name, ("",))[0] != topic or self.problems.get(name, "") == problem:
                    continue
                self.problems[name] = problem
            emit("object_pose_problem", object=name, topic=topic, message=problem or None)


# -- driver role: client of a real arm -----------------------------------------------------
class Driver:
    def __init__(self, config: dict) -> None:
        import rospy
        from sensor_msgs.msg import JointState

        self.config = config
        self.rospy = rospy
        self.kind = config["kind"]
        self.topics = config["topics"]
        self.arm_joints = list(config["arm_joints"])
        self.lock = threading.Lock()
        self.latest: dict[str, float] = {}
        self.last_order_s = time.monotonic()
        self.held_for_silence = True   # nothing to hold before the first order
        self.gripper_target: tuple[float, float] | None = None   # (target finger value, sign)
        self.object_poses: ObjectPoseForwarder | None = None     # made on the first object_poses order
        uri = config["master_uri"]
        check_topic_type(uri, self.topics["joint_states"], "sensor_msgs/JointState")
        classes = generate_classes(config.get("messages", {}), config.get("actions", {}))
        self.classes = classes
        self.first_state = threading.Event()
        self.state_sub = rospy.Subscriber(self.topics["joint_states"], JointState, self._on_state, queue_size=10)
        if self.topics.get("gripper_joint_states"):
            rospy.Subscriber(self.topics["gripper_joint_states"], JointState, self._on_gripper_state, queue_size=10)
        timeout_s = float(config.get("setup_timeout_s", 5.0))
        if self.kind == "interbotix":
            group = classes["interbotix_xs_msgs/JointGroupCommand"]
            single = classes["interbotix_xs_msgs/JointSingleCommand"]
            self.Group, self.Single = group, single
            check_topic_type(uri, self.topics["joint_group_command"], group._type)
            self.group_pub = rospy.Publisher(self.topics["joint_group_command"], group, queue_size=10)
            self.single_pub = rospy.Publisher(self.topics["gripper_command"], single, queue_size=10)
            wait_for_reader(uri, self.group_pub, self.topics["joint_group_command"], group._type, timeout_s)
            wait_for_reader(uri, self.single_pub, self.topics["gripper_command"], single._type, timeout_s)
            # each move's duration is the servos' time-based profile, set through this service
            service = self.topics["operating_modes"]
            modes = generate_service("interbotix_xs_msgs/OperatingModes",
                                     config["services"]["interbotix_xs_msgs/OperatingModes"])
            try:
                rospy.wait_for_service(service, timeout=timeout_s)
            except rospy.ROSException:
                fail(EXIT_SETUP, f"no service {service}: wrong robot name, or the arm's driver is not running")
            self.set_modes = rospy.ServiceProxy(service, modes)
            self.profile_ms: tuple[int, int] | None = None
        else:
            from trajectory_msgs.msg import JointTrajectory

            check_topic_type(uri, self.topics["joint_trajectory_command"], "trajectory_msgs/JointTrajectory")
            self.traj_pub = rospy.Publisher(self.topics["joint_trajectory_command"], JointTrajectory, queue_size=10)
            wait_for_reader(uri, self.traj_pub, self.topics["joint_trajectory_command"],
                            "trajectory_msgs/JointTrajectory", timeout_s)
            self.move_client = self.grasp_client = None
            if self.topics.get("gripper_action_ns"):
                import actionlib

                ns = self.topics["gripper_action_ns"].rstrip("/")
                pkg = config.get("gripper_action_package", "franka_gripper")
                self.move_client = actionlib.SimpleActionClient(ns + "/move", classes[f"{pkg}/MoveAction"])
                self.grasp_client = actionlib.SimpleActionClient(ns + "/grasp", classes[f"{pkg}/GraspAction"])
                self.MoveGoal, self.GraspGoal = classes[f"{pkg}/MoveGoal"], classes[f"{pkg}/GraspGoal"]
                for client, name in ((self.move_client, "move"), (self.grasp_client, "grasp")):
                    if not client.wait_for_server(rospy.Duration(timeout_s)):
                        fail(EXIT_SETUP, f"no gripper action server at {ns}/{name} (wrong namespace, or the gripper "
                                         "node is not running)")
        if not self.first_state.wait(timeout_s):
            fail(EXIT_SETUP, f"no sensor_msgs/JointState on {self.topics['joint_states']} within {timeout_s:.0f} s "
                             "(wrong topic or robot name, or the driver is not running)")
        with self.lock:
            missing = [j for j in self.arm_joints if j not in self.latest]
        if missing:
            fail(EXIT_SETUP, f"JointState on {self.topics['joint_states']} lacks the joints {missing}")

    # state
    def _on_state(self, msg) -> None:  # type: ignore[no-untyped-def]
        stamp = msg.header.stamp.to_sec() or time.time()
        with self.lock:
            for name, value in zip(msg.name, msg.position, strict=False):
                self.latest[name] = float(value)
        self.first_state.set()
        emit("state", stamp=stamp, recv=time.time(), name=list(msg.name), position=[float(v) for v in msg.position],
             velocity=[float(v) for v in msg.velocity])
        self._gripper_check()

    def _on_gripper_state(self, msg) -> None:  # type: ignore[no-untyped-def]
        emit("gripper_state", name=list(msg.name), position=[float(v) for v in msg.position])

    def measured(self) -> list[float]:
        with self.lock:
            return [self.latest[j] for j in self.arm_joints]

    # orders
    def handle(self, order: dict) -> None:
        self.last_order_s = time.monotonic()
        op = order["op"]
        if op == "ping":
            return
        if op == "object_poses":   # not a motion order: the watchdog has nothing new to hold
            if self.object_poses is None:
                self.object_poses = ObjectPoseForwarder(self.config["master_uri"])
            self.object_poses.configure(order)
            return
        self.held_for_silence = False
        if op == "trajectory":
            self.send_trajectory(order)
        elif op == "goal":
            self.send_goal(order)
        elif op == "gripper":
            self.send_gripper(order)
        elif op == "hold":
            self.hold()
        else:
            emit("warning", message=f"unknown order {op!r}")

    def send_trajectory(self, order: dict) -> None:
        """A joint trajectory controller: the whole move as one JointTrajectory."""
        from genpy import Duration, Time
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

        msg = JointTrajectory()
        msg.header.stamp = Time.from_sec(float(order["stamp"]))
        msg.joint_names = self.arm_joints
        for i, t in enumerate(order["t"]):
            point = JointTrajectoryPoint()
            point.positions = order["p"][i]
            point.velocities = order["v"][i]
            point.accelerations = order["a"][i]
            point.time_from_start = Duration.from_sec(float(t))
            msg.points.append(point)
        self.traj_pub.publish(msg)
        emit("sent", id=order.get("id"), points=len(order["t"]))

    def send_goal(self, order: dict) -> None:
        """Interbotix: the move's duration as the servos' time profile, then the goal positions."""
        moving_ms = max(int(round(float(order["moving_time_s"]) * 1000.0)), 1)
        accel_ms = max(min(int(round(float(order.get("accel_time_s", 0.3)) * 1000.0)), moving_ms // 2), 0)
        if self.profile_ms != (moving_ms, accel_ms):
            self.set_modes(cmd_type="group", name=self.config.get("group_name", "arm"), mode="position",
                           profile_type="time", profile_velocity=moving_ms, profile_acceleration=accel_ms)
            self.profile_ms = (moving_ms, accel_ms)
        self.group_pub.publish(self.Group(name=self.config.get("group_name", "arm"), cmd=order["q"]))
        emit("sent", id=order.get("id"), points=1)

    def watch_orders(self) -> None:
        """Hold the arm once when the application goes silent (hung, or its link broke)."""
        watchdog_s = float(self.config.get("watchdog_s", 0.5))
        while True:
            time.sleep(0.05)
            if not self.held_for_silence and time.monotonic() - self.last_order_s > watchdog_s:
                self.held_for_silence = True
                emit("warning", message="watchdog: no orders from the application; holding the arm")
                self.hold()

    def hold(self) -> None:
        q = self.measured()
        if self.kind == "interbotix":
            self.send_goal({"q": q, "moving_time_s": 0.1, "accel_time_s": 0.05})
            return
        from genpy import Duration, Time
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

        msg = JointTrajectory()
        msg.header.stamp = Time.from_sec(0.0)
        msg.joint_names = self.arm_joints
        msg.points.append(JointTrajectoryPoint(positions=q, velocities=[0.0] * len(q),
                                               time_from_start=Duration.from_sec(0.05)))
        self.traj_pub.publish(msg)

    def send_gripper(self, order: dict) -> None:
        width, closing = float(order["width_m"]), bool(order["closing"])
        if self.kind == "interbotix":
            finger = float(order["finger_value"])
            pwm = abs(float(self.config.get("gripper_pwm", 250.0)))
            sign = -1.0 if closing else 1.0   # +PWM opens, -PWM closes (Interbotix)
            self.gripper_target = (finger, sign)
            self.single_pub.publish(self.Single(name=self.config.get("gripper_joint", "gripper"), cmd=sign * pwm))
            return
        if self.move_client is None:
            return
        if closing:
            goal = self.GraspGoal(width=width, speed=float(order.get("speed_m_s", 0.1)),
                                  force=float(order.get("force_n", 20.0)))
            goal.epsilon.inner = goal.epsilon.outer = float(order.get("epsilon_m", 0.08))
            self.grasp_client.send_goal(goal)
        else:
            self.move_client.send_goal(self.MoveGoal(width=width, speed=float(order.get("speed_m_s", 0.1))))

    def _gripper_check(self) -> None:
        """PWM keeps driving until told 0: stop at the target opening (Interbotix' own rule)."""
        if self.gripper_target is None:
            return
        finger_joint = self.config.get("finger_joint", "left_finger")
        with self.lock:
            value = self.latest.get(finger_joint)
        if value is None:
            return
        target, sign = self.gripper_target
        if (sign > 0 and value >= target) or (sign < 0 and value <= target):
            self.gripper_target = None
            self.single_pub.publish(self.Single(name=self.config.get("gripper_joint", "gripper"), cmd=0.0))


def run_driver(config: dict) -> None:
    driver = Driver(config)
    threading.Thread(target=driver.watch_orders, name="order-watch", daemon=True).start()
    emit("ready", joints=driver.arm_joints)
    read_orders(driver.handle)
    driver.hold()   # the application closed the link: the arm holds where it is


# -- arm role: the ROS face of the simulated arm ---------------------------------------------
class ArmNode:
    def __init__(self, config: dict) -> None:
        import rospy
        from sensor_msgs.msg import JointState

        self.config = config
        self.rospy = rospy
        self.kind = config["kind"]
        self.topics = config["topics"]
        classes = generate_classes(config.get("messages", {}), config.get("actions", {}))
        self.JointState = JointState
        self.state_pub = rospy.Publisher(self.topics["joint_states"], JointState, queue_size=10)
        self.gripper_state_pub = None
        if self.topics.get("gripper_joint_states"):
            self.gripper_state_pub = rospy.Publisher(self.topics["gripper_joint_states"], JointState, queue_size=10)
        self.pending: dict[int, threading.Event] = {}
        self.results: dict[int, bool] = {}
        self.next_id = 0
        self.lock = threading.Lock()
        if self.kind == "interbotix":
            rospy.Subscriber(self.topics["joint_group_command"], classes["interbotix_xs_msgs/JointGroupCommand"],
                             self._on_group, queue_size=100)
            rospy.Subscriber(self.topics["gripper_command"], classes["interbotix_xs_msgs/JointSingleCommand"],
                             self._on_single, queue_size=10)
            modes = generate_service("interbotix_xs_msgs/OperatingModes",
                                     config["services"]["interbotix_xs_msgs/OperatingModes"])
            self.modes_response = modes._response_class
            self.modes_server = rospy.Service(self.topics["operating_modes"], modes, self._on_modes)
        else:
            from trajectory_msgs.msg import JointTrajectory

            rospy.Subscriber(self.topics["joint_trajectory_command"], JointTrajectory, self._on_trajectory,
                             queue_size=10)
            if self.topics.get("gripper_action_ns"):
                import actionlib

                ns = self.topics["gripper_action_ns"].rstrip("/")
                pkg = config.get("gripper_action_package", "franka_gripper")
                self.Result = classes[f"{pkg}/MoveResult"]
                self.servers = []
                for name in ("move", "grasp"):
                    server = actionlib.SimpleActionServer(
                        f"{ns}/{name}", classes[f"{pkg}/{name.capitalize()}Action"],
                        execute_cb=lambda goal, name=name: self._execute(name, goal), auto_start=False)
                    server.start()
                    self.servers.append((name, server))

    def _on_group(self, msg) -> None:  # type: ignore[no-untyped-def]
        emit("group", recv=time.time(), name=msg.name, cmd=[float(v) for v in msg.cmd])

    def _on_modes(self, request):  # type: ignore[no-untyped-def]
        # the event goes out before the answer: the next command is seen after it
        emit("modes", recv=time.time(), cmd_type=request.cmd_type, name=request.name, mode=request.mode,
             profile_type=request.profile_type, profile_velocity=int(request.profile_velocity),
             profile_acceleration=int(request.profile_acceleration))
        return self.modes_response()

    def _on_single(self, msg) -> None:  # type: ignore[no-untyped-def]
        emit("single", recv=time.time(), name=msg.name, cmd=float(msg.cmd))

    def _on_trajectory(self, msg) -> None:  # type: ignore[no-untyped-def]
        emit("trajectory", recv=time.time(), stamp=msg.header.stamp.to_sec(), joint_names=list(msg.joint_names),
             t=[p.time_from_start.to_sec() for p in msg.points],
             p=[list(p.positions) for p in msg.points], v=[list(p.velocities) for p in msg.points],
             a=[list(p.accelerations) for p in msg.points])

    def _execute(self, name: str, goal) -> None:  # type: ignore[no-untyped-def]
        with self.lock:
            self.next_id += 1
            goal_id = self.next_id
            done = self.pending[goal_id] = threading.Event()
        emit("gripper_goal", id=goal_id, action=name, width=float(goal.width),
             force=float(getattr(goal, "force", 0.0)), speed=float(goal.speed))
        done.wait(30.0)
        server = dict(self.servers)[name]
        success = self.results.pop(goal_id, False)
        server.set_succeeded(self.Result(success=success, error="" if success else "gripper did not finish"))

    def handle(self, order: dict) -> None:
        op = order["op"]
        if op == "state":
            msg = self.JointState()
            msg.header.stamp = self.rospy.Time.from_sec(float(order["stamp"]))
            msg.name = order["name"]
            msg.position = order["position"]
            msg.velocity = order["velocity"]
            msg.effort = [0.0] * len(order["name"])
            self.state_pub.publish(msg)
            if self.gripper_state_pub is not None and order.get("gripper_name"):
                g = self.JointState()
                g.header.stamp = msg.header.stamp
                g.name = order["gripper_name"]
                g.position = order["gripper_position"]
                self.gripper_state_pub.publish(g)
        elif op == "gripper_done":
            with self.lock:
                self.results[int(order["id"])] = bool(order.get("success", True))
                event = self.pending.pop(int(order["id"]), None)
            if event is not None:
                event.set()
        else:
            emit("warning", message=f"unknown order {op!r}")


# -- camera role: one image topic, its frames as binary records on stdout ----------------------
IMAGE_TYPE = "sensor_msgs/Image"
COMPRESSED_IMAGE_TYPE = "sensor_msgs/CompressedImage"


def emit_frame(fields: dict, payload: bytes) -> None:
    """A ``frame`` event line with the payload's size, then the payload's bytes as they are."""
    line = json.dumps({"ev": "frame", "size": len(payload), **fields}).encode() + b"\n"
    with _out_lock:
        out = _private_out if _private_out is not None else sys.stdout.buffer
        out.write(line)
        out.write(payload)
        out.flush()


class CameraForwarder:
    """Subscribes one sensor_msgs/Image or CompressedImage topic and writes its newest frame.

    The topic's type comes from the master: a topic of another type is refused by name, a topic
    nobody publishes yet is waited for (and said so). rospy's callback only keeps the newest
    message; a sender thread writes it to stdout. When the application reads slower than the
    camera publishes, the pipe fills, the sender waits, and the frames replaced meanwhile are
    counted as dropped (each frame event carries the count).
    """

    lookup_period_s = 0.5
    type_check_period_s = 1.0

    def __init__(self, config: dict) -> None:
        self.uri = config["master_uri"]
        self.topic = str(config["topic"])
        self.cond = threading.Condition()
        self.newest = None            # (msg, time.monotonic() at receipt)
        self.received = 0
        self.dropped = 0
        self.kind: str | None = None
        self.subscriber = None

    def _lookup(self) -> tuple[list[str], str | None]:
        """(the topic's publishers, its type as the master has it); ([], None) if unknown."""
        try:
            proxy = master_proxy(self.uri, 2.0)
            code, _, state = proxy.getSystemState("/handteach")
            code_t, _, types = proxy.getTopicTypes("/handteach")
        except (TimeoutError, OSError, xmlrpc.client.Error):
            return [], None   # the master watch reports a lost master
        if code != 1 or code_t != 1:
            return [], None
        publishers = next((nodes for name, nodes in state[0] if name == self.topic), [])
        return list(publishers), dict(types).get(self.topic)

    def _refuse_other_type(self, kind: str | None) -> None:
        if kind is not None and kind not in (IMAGE_TYPE, COMPRESSED_IMAGE_TYPE, "*"):
            fail(EXIT_SETUP, f"topic {self.topic} carries {kind}, a workspace camera takes {IMAGE_TYPE} or "
                             f"{COMPRESSED_IMAGE_TYPE} (message type mismatch)")

    def start(self) -> None:
        publishers, kind = self._lookup()
        self._refuse_other_type(kind)
        threading.Thread(target=self._send, name="camera-send", daemon=True).start()
        if publishers and kind in (IMAGE_TYPE, COMPRESSED_IMAGE_TYPE):
            self._subscribe(kind)
            emit("ready", topic=self.topic, type=kind)
        else:
            emit("ready", topic=self.topic, type=None)
            emit("waiting", topic=self.topic, message=f"nobody publishes {self.topic} yet (master {self.uri}); "
                                                      "waiting for a publisher")
        threading.Thread(target=self._watch_type, name="camera-type", daemon=True).start()

    def _subscribe(self, kind: str) -> None:
        import rospy
        from sensor_msgs.msg import CompressedImage, Image

        self.kind = kind
        cls = Image if kind == IMAGE_TYPE else CompressedImage
        # a large buff_size: rospy's default (64 KiB) makes queue_size=1 lag behind on big messages
        self.subscriber = rospy.Subscriber(self.topic, cls, self._on_image, queue_size=1, buff_size=1 << 24,
                                           tcp_nodelay=True)

    def _watch_type(self) -> None:
        """Subscribe once a publisher shows up; refuse the topic if its type turns out wrong."""
        while True:
            time.sleep(self.lookup_period_s if self.kind is None else self.type_check_period_s)
            publishers, kind = self._lookup()
            self._refuse_other_type(kind)
            if self.kind is None and publishers and kind in (IMAGE_TYPE, COMPRESSED_IMAGE_TYPE):
                self._subscribe(kind)
                emit("subscribed", topic=self.topic, type=kind)

    def _on_image(self, msg) -> None:  # type: ignore[no-untyped-def]
        received_s = time.monotonic()
        with self.cond:
            if self.newest is not None:
                self.dropped += 1
            self.received += 1
            self.newest = (msg, received_s)
            self.cond.notify()

    def _send(self) -> None:
        while True:
            with self.cond:
                while self.newest is None:
                    self.cond.wait()
                msg, received_s = self.newest
                self.newest = None
                received, dropped = self.received, self.dropped
            header = msg.header
            fields = {"stamp": header.stamp.to_sec(), "frame_id": header.frame_id, "seq": int(header.seq),
                      "received": received, "dropped": dropped}
            if self.kind == IMAGE_TYPE:
                fields.update(encoding=msg.encoding, width=int(msg.width), height=int(msg.height),
                              step=int(msg.step), bigendian=int(msg.is_bigendian))
            else:
                fields.update(format=msg.format)
            data = msg.data if isinstance(msg.data, bytes) else bytes(msg.data)
            # time.monotonic() is the computer's clock, shared with a local application; the age
            # since receipt serves an application on another computer
            fields["received_mono"] = received_s
            fields["age_s"] = max(time.monotonic() - received_s, 0.0)
            try:
                emit_frame(fields, data)
            except (BrokenPipeError, OSError):
                os._exit(0)   # the application has gone


def run_camera(config: dict) -> None:
    CameraForwarder(config).start()
    read_orders(lambda order: None)   # nothing to order: the application only ends it


def main() -> None:
    line = sys.stdin.readline()
    try:
        config = json.loads(line)
    except ValueError:
        fail(EXIT_SETUP, "the first line must be the agent's JSON configuration")
    try:
        import rospy  # noqa: F401
    except ImportError as exc:
        fail(EXIT_NO_ROS, f"rospy is not importable by {sys.executable} ({exc}); install ROS 1's python3-rospy")
    if config.get("role") == "camera":
        use_private_stdout()
    start_node(config)
    try:
        if config["role"] == "driver":
            run_driver(config)
        elif config["role"] == "camera":
            run_camera(config)
        else:
            node = ArmNode(config)
            emit("ready")
            read_orders(node.handle)
    except SystemExit:
        raise
    except Exception as exc:
        fail(EXIT_SETUP, f"{exc.__class__.__name__}: {exc}")
    os._exit(0)


if __name__ == "__main__":
    main()
