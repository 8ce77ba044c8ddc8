"""The objects' poses from ROS: one ``geometry_msgs/PoseStamped`` topic per object.

The ROS agent subscribes the topics and sends each object's newest pose as an event; this class
keeps them as ObjectPoseReadings for the adapted replay. A pose's stamp is when the agent
received it, on this process's ``time.monotonic()`` clock (the message's header stamp is kept as
well, but it is on the publisher's clock). A lost link or a silent publisher leaves the last
readings in place: they only grow old, and ``fresh_poses`` refuses them by their age.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from handteach.devices.ros.link import Event
from handteach.robot.object_pose import ObjectPoseReading


@dataclass(frozen=True)
class RosPoseDetail:
    """What the last accepted message on an object's topic said besides the pose."""

    topic: str
    frame_id: str
    header_stamp_s: float     # the publisher's stamp (ROS time, its clock)
    received_wall_s: float    # when the agent received it (the agent's wall clock)


class RosObjectPoses:
    """An ObjectPoseSource fed by the ROS agent's ``object_pose*`` events.

    Get one from ``RosDevice.object_poses(scene)``; it rides on the device's agent link.
    """

    name = "ROS topics"

    def __init__(self, topics: dict[str, str], base_frame: str,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._lock = threading.Lock()
        self.base_frame = base_frame
        self._topics: dict[str, str] = {}
        self._readings: dict[str, ObjectPoseReading] = {}
        self._details: dict[str, RosPoseDetail] = {}
        self._refused: dict[str, dict[str, int]] = {}    # object -> reason -> messages refused
        self._refusal_messages: dict[str, str] = {}      # object -> the last refusal's explanation
        self._problems: dict[str, str] = {}              # object -> its topic's trouble (wrong type)
        self.link_error: str | None = None               # why no poses can arrive now (master lost, …)
        self.subscribed = False                          # the agent confirmed the subscriptions
        self.set_topics(topics)

    @property
    def topics(self) -> dict[str, str]:
        with self._lock:
            return dict(self._topics)

    def set_topics(self, topics: dict[str, str]) -> None:
        """The topics to read from now on; an object whose topic changed starts without a pose."""
        with self._lock:
            for name in list(self._readings):
                if topics.get(name) != self._topics.get(name):
                    self._readings.pop(name, None)
                    self._details.pop(name, None)
            for table in (self._refused, self._refusal_messages, self._problems):
                for name in [n for n in table if n not in topics]:
                    del table[name]
            self._topics = dict(topics)
            self.subscribed = False

    # -- ObjectPoseSource --------------------------------------------------------------------
    def poses(self) -> dict[str, ObjectPoseReading]:
        with self._lock:
            return dict(self._readings)

    def now_s(self) -> float:
        return float(self._clock())

    # -- what went wrong -------------------------------------------------------------------
    def refused_counts(self) -> dict[str, dict[str, int]]:
        """Messages refused so far, per object and reason ("frame", "not_finite", "not_unit_quaternion")."""
        with self._lock:
            return {name: dict(counts) for name, counts in self._refused.items()}

    def problems(self) -> dict[str, str]:
        """Per object, why its topic gives nothing usable (a message type mismatch)."""
        with self._lock:
            return {name: message for name, message in self._problems.items() if message}

    def detail(self, name: str) -> RosPoseDetail | None:
        with self._lock:
            return self._details.get(name)

    def diagnosis(self, name: str) -> str:
        """Why the object may have no fresh pose, for an operator; "" when nothing is known against it."""
        with self._lock:
            topic = self._topics.get(name)
            if topic is None:
                return (f"no pose topic for '{name}' (object_pose_topics in the arm's profile, or ros_pose_topic "
                        "in the scene)")
            reasons = []
            if self.link_error:
                reasons.append(self.link_error)
            if self._problems.get(name):
                reasons.append(self._problems[name])
            if self._refused.get(name):
                counts = ", ".join(f"{n} {reason}" for reason, n in sorted(self._refused[name].items()))
                reasons.append(f"{topic}: refused {counts} ({self._refusal_messages.get(name, '')})")
            if not reasons and name not in self._readings:
                reasons.append(f"nothing received on {topic} yet")
            return "; ".join(reasons)

    # -- events from the agent -------------------------------------------------------------
    def on_event(self, event: Event) -> None:
        """Take an agent event (any kind: the ones not about object poses are ignored)."""
        kind = event.get("ev")
        if kind == "object_pose":
            self._on_pose(event)
        elif kind == "object_pose_refused":
            with self._lock:
                if self._topics.get(str(event["object"])) == event.get("topic"):
                    name = str(event["object"])
                    self._refused.setdefault(name, {})[str(event["reason"])] = int(event["count"])
                    self._refusal_messages[name] = str(event.get("message", ""))
        elif kind == "object_pose_problem":
            with self._lock:
                if self._topics.get(str(event["object"])) == event.get("topic"):
                    self._problems[str(event["object"])] = str(event.get("message") or "")
        elif kind == "object_poses":
            with self._lock:
                self.subscribed = dict(event.get("topics", {})) == self._topics
        elif kind in ("lost", "error", "closed"):
            self.lost(str(event.get("message") or "the ROS link closed"))

    def lost(self, message: str) -> None:
        """No more poses will come (the poses held grow stale)."""
        with self._lock:
            self.link_error = message
            self.subscribed = False

    def resumed(self) -> None:
        with self._lock:
            self.link_error = None

    def _on_pose(self, event: Event) -> None:
        name, topic = str(event["object"]), str(event["topic"])
        position = np.asarray(event["position"], dtype=float)
        quaternion = np.asarray(event["quaternion_xyzw"], dtype=float)
        if position.shape != (3,) or quaternion.shape != (4,) or not np.all(np.isfinite(position)):
            return   # the agent refuses these; a malformed event is not a pose either
        norm = float(np.linalg.norm(quaternion))
        if not np.isfinite(norm) or norm < 0.5:
            return
        stamp_s = self.now_s() - max(float(event.get("age_s", 0.0)), 0.0)
        reading = ObjectPoseReading(position, quaternion / norm, stamp_s, source=f"ros:{topic}")
        with self._lock:
            if self._topics.get(name) != topic:
                return   # from a subscription that has just been replaced
            self._readings[name] = reading
            self._details[name] = RosPoseDetail(topic, str(event.get("frame_id", "")), float(event.get("stamp", 0.0)),
                                                float(event.get("recv", 0.0)))
