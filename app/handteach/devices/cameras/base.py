"""The workspace camera's interface: sources that deliver images of the arm's workspace.

A workspace camera is not the hand camera: it looks at the arm and the objects, and what it
sees goes into every recording and dataset beside the joint states (as LeRobot's robots carry
their cameras). A source is opened explicitly, read from the one thread that owns it, and
closed from any thread (closing wakes a waiting read).
"""

from __future__ import annotations

import re
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

BGRImage = NDArray[np.uint8]

DEFAULT_CAMERA_NAME = "workspace"
MAX_CAMERA_RATE_HZ = 30.0
_NAME_RE = re.compile(r"^[a-z][a-z0-9_]{0,31}$")


class CameraError(RuntimeError):
    """A workspace camera cannot deliver (missing, unplugged, unreadable); the message says why."""


class CameraEnded(Exception):  # noqa: N818 (an end, not an error)
    """A finite camera (a video file) has no more frames."""


@dataclass(frozen=True)
class CameraImage:
    """One image as a source delivers it: raw pixels, or already compressed (a JPEG topic)."""

    capture_time_s: float              # time.monotonic() when the image was taken
    image_bgr: BGRImage | None = None  # (h, w, 3) BGR uint8
    jpeg: bytes | None = None          # a JPEG, when the source delivers one
    frame_id: str = ""                 # the camera's optical frame, if the source names one


@dataclass(frozen=True)
class CameraFrame:
    """A captured frame, compressed, on its way to the recorder and the preview."""

    camera: str                 # the camera's name (``workspace``, ``wrist``, ...)
    seq: int                    # 0, 1, 2, ... within this capture
    capture_time_s: float       # time.monotonic() when the image was taken
    frame_id: str
    width_px: int
    height_px: int
    jpeg: bytes


class CameraSource(ABC):
    """A stream of workspace images.

    ``read(timeout_s)`` returns the next image, or None when none came within the timeout (a
    camera may pause: the capture goes on waiting and reports the gap); it raises
    :class:`CameraEnded` at the end of a finite stream and :class:`CameraError` on failure.
    """

    label: str = "camera"            # for messages: "webcam 0", "ros:/camera/image_raw", ...
    rate_hz: float | None = None     # the nominal rate, if known
    frame_id: str = ""

    @abstractmethod
    def open(self) -> None: ...

    @abstractmethod
    def read(self, timeout_s: float) -> CameraImage | None: ...

    @abstractmethod
    def close(self) -> None: ...


@dataclass(frozen=True)
class CameraSpec:
    """``[NAME=]SPEC`` as the command line takes it: SPEC is ``webcam:N``, a video file,
    ``ros:TOPIC`` or ``sim[:CAMERA]``."""

    name: str
    kind: str                 # "webcam" | "file" | "ros" | "sim"
    target: str               # the webcam index, file path, topic, or scene camera ("" = the first)

    @property
    def text(self) -> str:
        target = {"webcam": f"webcam:{self.target}", "file": self.target, "ros": f"ros:{self.target}",
                  "sim": f"sim:{self.target}" if self.target else "sim"}[self.kind]
        return target if self.name == DEFAULT_CAMERA_NAME else f"{self.name}={target}"


def parse_camera_spec(text: str) -> CameraSpec:
    """Parse ``[NAME=]SPEC``; raises ValueError with what is wrong and what is accepted."""
    raw = text.strip()
    name = DEFAULT_CAMERA_NAME
    head, sep, rest = raw.partition("=")
    if sep and _NAME_RE.match(head):
        name, raw = head, rest.strip()
    elif sep and not (":" in head or "/" in head or "." in head):
        raise ValueError(f"workspace camera '{text}': the name '{head}' must be lowercase letters, digits or _ "
                         "(at most 32, starting with a letter)")
    accepted = "webcam:N, a video file, ros:TOPIC or sim[:CAMERA]"
    if not raw:
        raise ValueError(f"workspace camera '{text}': nothing after the name; give {accepted}")
    if raw.startswith("webcam:"):
        index = raw.split(":", 1)[1]
        if not index.isdigit():
            raise ValueError(f"workspace camera '{text}': webcam:N takes a camera number, e.g. webcam:1")
        return CameraSpec(name, "webcam", str(int(index)))
    if raw.startswith("ros:"):
        topic = raw.split(":", 1)[1]
        if not topic.startswith("/") or len(topic) < 2:
            raise ValueError(f"workspace camera '{text}': ros:TOPIC takes a topic name starting with /, "
                             "e.g. ros:/camera/color/image_raw")
        return CameraSpec(name, "ros", topic)
    if raw == "sim" or raw.startswith("sim:"):
        return CameraSpec(name, "sim", raw[4:] if raw.startswith("sim:") else "")
    if Path(raw).suffix:
        return CameraSpec(name, "file", raw)
    raise ValueError(f"workspace camera '{text}': not one of {accepted}")


def parse_camera_specs(texts: list[str] | None) -> list[CameraSpec]:
    """Several ``--workspace-camera`` options; two cameras with one name are refused."""
    specs = [parse_camera_spec(text) for text in texts or []]
    names = [spec.name for spec in specs]
    for name in names:
        if names.count(name) > 1:
            raise ValueError(f"two workspace cameras are named '{name}'; name them: --workspace-camera "
                             f"{name}=SPEC --workspace-camera other=SPEC")
    return specs
