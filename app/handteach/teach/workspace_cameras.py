"""The workspace cameras of a session: one capture thread each, feeding the recording.

Used alike by the window and the headless commands. Each camera captures on its own thread
from the moment it starts (the window previews it); its frames reach the teach machine, which
keeps them only while recording.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from handteach.devices.cameras import CameraError, CameraSpec, open_camera
from handteach.devices.cameras.capture import CameraCapture
from handteach.teach.machine import TeachMachine


class WorkspaceCameras:
    def __init__(self, captures: Sequence[CameraCapture] = (), specs: Sequence[CameraSpec] = ()) -> None:
        self.captures = list(captures)
        self.specs = list(specs)
        self._removers: list[Callable[[], None]] = []

    @classmethod
    def from_specs(cls, specs: Sequence[CameraSpec], device: Any = None,
                   ros_options: dict[str, Any] | None = None) -> WorkspaceCameras:
        """Build (not start) a capture per spec; raises CameraError naming the camera that cannot be."""
        captures = []
        for spec in specs:
            source = open_camera(spec, device=device, ros_options=ros_options)
            captures.append(CameraCapture(source, spec.name))
        return cls(captures, specs)

    def __bool__(self) -> bool:
        return bool(self.captures)

    @property
    def names(self) -> list[str]:
        return [capture.name for capture in self.captures]

    def start(self) -> None:
        """Open and start every camera; if one cannot start, the others are stopped and CameraError
        says which."""
        started: list[CameraCapture] = []
        for capture in self.captures:
            try:
                capture.start()
            except CameraError as exc:
                for other in started:
                    other.stop()
                raise CameraError(f"workspace camera '{capture.name}' ({capture.source.label}): {exc}") from None
            started.append(capture)

    def feed(self, teach: TeachMachine) -> None:
        """Send every camera's frames to the teach machine (kept while it records)."""
        for capture in self.captures:
            rate = capture.source.rate_hz

            def sink(frame: Any, rate: float | None = rate) -> None:
                teach.on_camera_frame(frame, rate)
            self._removers.append(capture.add_sink(sink))

    def stop(self) -> None:
        for remove in self._removers:
            remove()
        self._removers.clear()
        for capture in self.captures:
            capture.stop()

    def summary(self) -> dict[str, dict[str, Any]]:
        """Per camera: what it captured, its gaps and why it stopped (for --json and the log)."""
        out = {}
        for capture in self.captures:
            stats = capture.stats
            out[capture.name] = {
                "source": capture.source.label, "captured": stats.captured, "gaps": len(stats.gaps),
                "longest_gap_s": round(max((b - a for a, b in stats.gaps), default=0.0), 3),
                "ended": stats.ended, "error": stats.error}
        return out
