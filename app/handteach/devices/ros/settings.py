"""What the ROS backend needs to know about one installation: master, topics, message texts.

Read from the ``[ros]`` section of the arm's profile; ``{robot_name}`` in a topic is replaced
by the installation's robot name (Interbotix namespaces everything under it). The objects' pose
topics come from the profile's ``object_pose_topics`` table, extended or overridden per object by
a scene's ``ros_pose_topic``.
"""

from __future__ import annotations

import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from handteach.robot.profile import ProfileError, RobotProfile
from handteach.robot.scene import Scene

DRIVERS = ("interbotix", "trajectory")
TOPIC_KEYS = ("joint_states", "joint_group_command", "gripper_command", "joint_trajectory_command",
              "gripper_action_ns", "gripper_joint_states", "operating_modes")
# The Python with rospy: Debian's python3-rospy is built for its own /usr/bin/python3.
DEFAULT_ROS_PYTHON = "/usr/bin/python3"


def agent_path() -> Path:
    return Path(__file__).with_name("agent.py")


def default_master_uri() -> str:
    return os.environ.get("ROS_MASTER_URI", "http://127.0.0.1:11311")


def resolve_master_uri(master_uri: str | None) -> str:
    """The master to use: the one given, else $ROS_MASTER_URI, else the local default; checked for form."""
    uri = master_uri or default_master_uri()
    if not uri.startswith("http://") or ":" not in uri.removeprefix("http://"):
        raise ValueError(f"ROS master URI {uri!r} must look like http://HOST:PORT")
    return uri


def resolve_ros_python(python: str | None) -> str:
    """The Python with rospy: the one given, else $HANDTEACH_ROS_PYTHON, else Debian's."""
    return python or os.environ.get("HANDTEACH_ROS_PYTHON", DEFAULT_ROS_PYTHON)


@dataclass(frozen=True)
class RosSettings:
    driver: str                       # "interbotix" (xs_sdk) or "trajectory" (ros_control / franka_ros)
    master_uri: str
    robot_name: str
    topics: dict[str, str]
    messages: dict[str, str]          # type -> .msg text, for types Debian does not package
    actions: dict[str, str]           # type -> .action text
    services: dict[str, str]          # type -> .srv text
    options: dict[str, str] = field(default_factory=dict)   # driver details (group name, PWM, …)
    python: str = DEFAULT_ROS_PYTHON
    command_rate_hz: float = 100.0    # trajectory point spacing; every point is checked against the limits
    setup_timeout_s: float = 5.0      # a driver that does not show up within this is an error
    watchdog_s: float = 0.5           # the agent holds the arm when the application goes silent this long
    # object name -> its PoseStamped topic (a perception node's output), from the profile
    object_pose_topics: dict[str, str] = field(default_factory=dict)
    # the frame_id an object pose must carry (or none): the agent has no tf to transform others
    base_frame: str = ""
    object_pose_rate_hz: float = 30.0  # at most this many poses per object cross the pipe each second

    def agent_config(self, role: str, arm_joints: tuple[str, ...]) -> dict[str, Any]:
        return {
            "role": role, "kind": self.driver, "master_uri": self.master_uri, "topics": self.topics,
            "messages": self.messages, "actions": self.actions, "services": self.services,
            "arm_joints": list(arm_joints),
            "node_name": "handteach_arm" if role == "arm" else "handteach", "setup_timeout_s": self.setup_timeout_s,
            "watchdog_s": self.watchdog_s, **self.options,
        }

    def pose_topics_for(self, scene: Scene | None = None) -> dict[str, str]:
        """Each object's pose topic: the profile's, then the scene's ``ros_pose_topic`` per object."""
        topics = dict(self.object_pose_topics)
        if scene is None:
            return topics
        for obj in scene.objects:
            if obj.ros_pose_topic:
                topics[obj.name] = _topic_name(obj.ros_pose_topic, self.robot_name, f"scene {scene.name!r}: {obj.name}")
        return topics

    def object_poses_order(self, topics: dict[str, str]) -> dict[str, Any]:
        """The agent's order to subscribe these pose topics (and drop any others)."""
        return {"op": "object_poses", "topics": topics, "base_frame": self.base_frame,
                "max_rate_hz": self.object_pose_rate_hz}


# ROS 1 graph resource names (rosgraph.names): rospy itself only warns about an illegal one
_LEGAL_TOPIC = re.compile(r"^[~/A-Za-z][\w/]*$")


def _topic_name(raw: object, robot_name: str, where: str) -> str:
    topic = str(raw).replace("{robot_name}", robot_name)
    if not _LEGAL_TOPIC.match(topic) or "//" in topic:
        raise ProfileError(f"{where}: {topic!r} is not a legal ROS topic name")
    return topic


def ros_settings(profile: RobotProfile, master_uri: str | None = None, robot_name: str | None = None,
                 python: str | None = None) -> RosSettings:
    """The profile's ROS section for one installation."""
    path = profile.folder / "profile.toml"
    try:
        with path.open("rb") as f:
            raw = tomllib.load(f).get("ros", {})
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ProfileError(f"{path}: {exc}") from exc
    driver = str(raw.get("driver", ""))
    if driver not in DRIVERS:
        raise ProfileError(f"{profile.name}: [ros] driver must be one of {', '.join(DRIVERS)}, not {driver!r}")
    name = robot_name or str(raw.get("robot_name", profile.name))
    if not name.replace("_", "").isalnum():
        raise ProfileError(f"robot name {name!r}: letters, digits and _ only (it becomes a ROS namespace)")
    topics = {k: str(raw[k]).replace("{robot_name}", name) for k in TOPIC_KEYS if raw.get(k)}
    needed = ["joint_states"] + (["joint_group_command", "gripper_command", "operating_modes"]
                                 if driver == "interbotix"
                                 else ["joint_trajectory_command"])
    missing = [k for k in needed if k not in topics]
    if missing:
        raise ProfileError(f"{profile.name}: [ros] lacks {', '.join(missing)}")
    uri = resolve_master_uri(master_uri)

    def texts(table: str) -> dict[str, str]:
        out = {}
        for type_name, file in dict(raw.get(table, {})).items():
            text_path = profile.folder / str(file)
            if not text_path.is_file():
                raise ProfileError(f"{profile.name}: [ros.{table}] {type_name}: {text_path.name} not found")
            out[str(type_name)] = text_path.read_text()
        return out

    pose_table = raw.get("object_pose_topics", {})
    if not isinstance(pose_table, dict):
        raise ProfileError(f"{profile.name}: [ros] object_pose_topics must be a table of object = topic")
    pose_topics = {str(obj): _topic_name(topic, name, f"{profile.name}: [ros] object_pose_topics.{obj}")
                   for obj, topic in pose_table.items()}
    # Interbotix prefixes its frames with the robot name ("px100/base_link"): the ROS name may differ
    base_frame = str(raw.get("base_frame", profile.base_frame)).replace("{robot_name}", name)

    options = {k: v for k, v in raw.items() if k not in TOPIC_KEYS and not isinstance(v, dict)
               and k not in ("driver", "robot_name", "command_rate_hz", "base_frame", "object_pose_rate_hz")}
    return RosSettings(
        driver=driver, master_uri=uri, robot_name=name, topics=topics, messages=texts("messages"),
        actions=texts("actions"), services=texts("services"), options=options,
        python=resolve_ros_python(python),
        command_rate_hz=float(raw.get("command_rate_hz", 100.0)),
        object_pose_topics=pose_topics, base_frame=base_frame,
        object_pose_rate_hz=float(raw.get("object_pose_rate_hz", 30.0)),
    )
