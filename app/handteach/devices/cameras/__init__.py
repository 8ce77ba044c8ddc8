"""Workspace cameras: sources that see the arm and the objects, and their capture thread.

Backends are imported only when chosen (``open_camera``)."""

from __future__ import annotations

from typing import Any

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


def open_camera(spec: CameraSpec, device: Any = None, ros_options: dict[str, Any] | None = None) -> CameraSource:
    """The source a spec names (not opened yet). ``device``: the arm, for ``sim`` (its scene's
    cameras render its state); ``ros_options``: the ROS connection (master_uri), for ``ros:``.
    Raises CameraError for a spec this set-up cannot serve."""
    frame_id = f"{spec.name}_optical"
    if spec.kind == "webcam":
        from handteach.devices.cameras.opencv_camera import WebcamCamera

        return WebcamCamera(int(spec.target), frame_id=frame_id)
    if spec.kind == "file":
        from handteach.devices.cameras.opencv_camera import VideoFileCamera

        return VideoFileCamera(spec.target, frame_id=frame_id)
    if spec.kind == "sim":
        if device is None or not hasattr(device, "scene"):
            raise CameraError(f"workspace camera {spec.text}: a simulated camera needs the simulated arm "
                              "(--device sim)")
        from handteach.devices.cameras.sim_camera import sim_camera_source

        return sim_camera_source(device, device.scene, spec.target or None)
    if spec.kind == "ros":
        from handteach.devices.cameras.ros_camera import ros_camera_source

        return ros_camera_source(spec.target, **(ros_options or {}))
    raise CameraError(f"workspace camera {spec.text}: unknown kind {spec.kind}")


__all__ = ["open_camera",
           "DEFAULT_CAMERA_NAME", "CameraEnded", "CameraError", "CameraFrame", "CameraImage", "CameraSource",
           "CameraSpec", "parse_camera_spec", "parse_camera_specs"]
