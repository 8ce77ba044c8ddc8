"""Workspace-camera frames in a demonstration file: Foxglove's CompressedImage, and their integrity.

Each camera's frames go on ``/workspace_camera/<name>/image`` as ``foxglove.CompressedImage``
(protobuf, the schema in the file), so Foxglove shows them beside the joint states and any
MCAP reader with protobuf can decode them. The image's timestamp and the message's log time are
the frame's capture time on the recording's clock.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np

CAMERA_TOPIC_PREFIX = "/workspace_camera/"
CAMERA_SCHEMA_NAME = "foxglove.CompressedImage"
CAMERA_SCHEMA_ENCODING = "protobuf"
CAMERA_MESSAGE_ENCODING = "protobuf"
# a camera pause longer than this many nominal frame periods is a gap
GAP_PERIODS = 3.0


def camera_topic(name: str) -> str:
    return f"{CAMERA_TOPIC_PREFIX}{name}/image"


def camera_of_topic(topic: str) -> str | None:
    """The camera's name for one of its topics; None for any other topic."""
    if topic.startswith(CAMERA_TOPIC_PREFIX) and topic.endswith("/image"):
        name = topic[len(CAMERA_TOPIC_PREFIX):-len("/image")]
        return name or None
    return None


def _file_descriptor_set() -> Any:
    """foxglove/CompressedImage.proto and its one dependency, as a FileDescriptorSet."""
    from google.protobuf import descriptor_pb2, timestamp_pb2

    proto = descriptor_pb2.FileDescriptorProto(name="foxglove/CompressedImage.proto", package="foxglove",
                                               syntax="proto3", dependency=["google/protobuf/timestamp.proto"])
    message = proto.message_type.add(name="CompressedImage")
    fields = descriptor_pb2.FieldDescriptorProto
    # field numbers as Foxglove's schema has them
    message.field.add(name="timestamp", number=1, label=fields.LABEL_OPTIONAL, type=fields.TYPE_MESSAGE,
                      type_name=".google.protobuf.Timestamp")
    message.field.add(name="frame_id", number=4, label=fields.LABEL_OPTIONAL, type=fields.TYPE_STRING)
    message.field.add(name="data", number=2, label=fields.LABEL_OPTIONAL, type=fields.TYPE_BYTES)
    message.field.add(name="format", number=3, label=fields.LABEL_OPTIONAL, type=fields.TYPE_STRING)
    timestamp = descriptor_pb2.FileDescriptorProto()
    timestamp_pb2.DESCRIPTOR.CopyToProto(timestamp)
    return descriptor_pb2.FileDescriptorSet(file=[timestamp, proto])


@lru_cache(maxsize=1)
def compressed_image_schema() -> bytes:
    """The schema record's data: a serialized FileDescriptorSet."""
    return bytes(_file_descriptor_set().SerializeToString())


@lru_cache(maxsize=1)
def _message_class() -> Any:
    from google.protobuf import descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    for proto in _file_descriptor_set().file:
        pool.Add(proto)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(CAMERA_SCHEMA_NAME))


def encode_compressed_image(stamp_ns: int, frame_id: str, jpeg: bytes) -> bytes:
    message = _message_class()(frame_id=frame_id, data=jpeg, format="jpeg")
    message.timestamp.seconds, message.timestamp.nanos = divmod(int(stamp_ns), 1_000_000_000)
    return bytes(message.SerializeToString())


@dataclass(frozen=True)
class DecodedImage:
    stamp_ns: int
    frame_id: str
    format: str
    data: bytes


def decode_compressed_image(payload: bytes) -> DecodedImage:
    """Raises ValueError for bytes that are not a CompressedImage with a JPEG."""
    from google.protobuf.message import DecodeError

    message = _message_class()()
    try:
        message.ParseFromString(payload)
    except DecodeError as exc:
        raise ValueError(f"a camera frame that is not a CompressedImage ({exc})") from None
    if message.format != "jpeg" or not message.data.startswith(b"\xff\xd8"):
        raise ValueError(f"a camera frame that is not a JPEG (format '{message.format}')")
    stamp_ns = int(message.timestamp.seconds) * 1_000_000_000 + int(message.timestamp.nanos)
    return DecodedImage(stamp_ns, str(message.frame_id), str(message.format), bytes(message.data))


@dataclass
class CameraTrack:
    """What a demonstration holds of one camera, without its pixels (read them with
    ``read_camera_frames``)."""

    name: str
    frame_id: str = ""
    width_px: int = 0
    height_px: int = 0
    nominal_rate_hz: float | None = None
    times_s: list[float] = field(default_factory=list)    # capture times, recording clock [s]
    dropped: int = 0                                      # frames the writer could not keep up with
    first_index: int = 0      # the file's index of times_s[0] (a trimmed demonstration starts later)

    @property
    def frames(self) -> int:
        return len(self.times_s)

    @property
    def size_px(self) -> tuple[int, int]:
        return self.width_px, self.height_px


@dataclass(frozen=True)
class CameraIntegrity:
    """A camera's rate and gaps over a recording."""

    name: str
    frames: int
    nominal_rate_hz: float | None
    measured_rate_hz: float | None
    longest_gap_s: float             # the longest interval between two frames
    gap_at_s: float                  # where it starts [s, recording clock]
    gaps: int                        # intervals longer than GAP_PERIODS nominal periods
    dropped: int
    missing_s: float = 0.0           # no frame from the recording's start or up to its end for this long

    def warnings(self) -> list[str]:
        out = []
        if self.frames == 0:
            out.append(f"camera {self.name}: no frames")
            return out
        if self.gaps:
            out.append(f"camera {self.name}: {self.gaps} gap(s), longest {self.longest_gap_s:.2f} s "
                       f"at {self.gap_at_s:.1f} s")
        if self.dropped:
            out.append(f"camera {self.name}: {self.dropped} frame(s) dropped (the disk did not keep up)")
        if self.missing_s > 0.5:
            out.append(f"camera {self.name}: {self.missing_s:.1f} s of the recording without frames at its ends")
        return out

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "frames": self.frames, "nominal_rate_hz": self.nominal_rate_hz,
                "measured_rate_hz": self.measured_rate_hz, "longest_gap_s": round(self.longest_gap_s, 4),
                "gap_at_s": round(self.gap_at_s, 4), "gaps": self.gaps, "dropped": self.dropped,
                "missing_s": round(self.missing_s, 4)}

    @classmethod
    def from_json(cls, raw: dict[str, Any]) -> CameraIntegrity:
        def opt(key: str) -> float | None:
            value = raw.get(key)
            return None if value is None else float(value)

        return cls(str(raw["name"]), int(raw["frames"]), opt("nominal_rate_hz"), opt("measured_rate_hz"),
                   float(raw["longest_gap_s"]), float(raw.get("gap_at_s", 0.0)), int(raw["gaps"]),
                   int(raw.get("dropped", 0)), float(raw.get("missing_s", 0.0)))


def measure_camera(track: CameraTrack, step_times_s: Sequence[float] = ()) -> CameraIntegrity:
    """Rate and gaps of one camera; ``step_times_s`` (the recording's steps) show frames missing at its ends."""
    t = np.asarray(track.times_s, dtype=float)
    measured: float | None = None
    longest, gap_at, gaps = 0.0, 0.0, 0
    if len(t) >= 2:
        intervals = np.diff(t)
        span = float(t[-1] - t[0])
        measured = (len(t) - 1) / span if span > 0 else None
        k = int(np.argmax(intervals))
        longest, gap_at = float(intervals[k]), float(t[k])
        rate = track.nominal_rate_hz or measured or 30.0
        gaps = int(np.sum(intervals > GAP_PERIODS / rate))
    missing = 0.0
    if len(step_times_s) and len(t):
        missing = max(float(t[0] - step_times_s[0]), 0.0) + max(float(step_times_s[-1] - t[-1]), 0.0)
    elif len(step_times_s):
        missing = float(step_times_s[-1] - step_times_s[0])
    return CameraIntegrity(track.name, len(t), track.nominal_rate_hz, measured, longest, gap_at, gaps,
                           track.dropped, missing)
