"""Workspace cameras: sources that see the arm and the objects, and their capture thread.

Backends are imported only when chosen (``open_camera``)."""

from __future__ import annotations

from handteach.devices.cameras.base import (
    DEFAULT_CAMERA_NAME,
    CameraEnded,
    CameraError,
    CameraFrame,
    CameraImage,
    CameraSource,
    CameraSpec,
    parse_camera_spec,
    parse_camera_specs,
)

__all__ = ["DEFAULT_CAMERA_NAME", "CameraEnded", "CameraError", "CameraFrame", "CameraImage", "CameraSource",
           "CameraSpec", "parse_camera_spec", "parse_camera_specs"]
