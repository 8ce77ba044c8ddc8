"""A recorded workspace camera on a data set's frame grid.

Dataset frame k (at k / fps after the first step) takes the camera frame nearest to it in
capture time. The distance is the price of pairing a camera with its own clock to the grid: it
is measured per episode, reported, and bounded (a camera that stopped leaves a gap no nearest
frame can fill honestly, and the export refuses it).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from handteach.devices.cameras.capture import decode_jpeg
from handteach.teach.demonstration import Demonstration
from handteach.teach.store import read_camera_frames

# a dataset frame further than this from every camera frame is a gap the export refuses
MAX_CAMERA_PAIRING_S = 0.5


@dataclass(frozen=True)
class CameraPairing:
    """Which recorded camera frame each dataset frame of one episode shows."""

    camera: str
    frame_of: NDArray[np.int64]       # per dataset frame: the camera frame's index in the file
    distance_s: NDArray[np.float64]   # |camera capture time − dataset frame time|

    @property
    def max_distance_s(self) -> float:
        return float(self.distance_s.max()) if len(self.distance_s) else 0.0

    def figures(self) -> dict[str, float | str | int]:
        return {"camera": self.camera, "frames_used": int(len(np.unique(self.frame_of))),
                "max_pairing_s": round(self.max_distance_s, 4),
                "mean_pairing_s": round(float(self.distance_s.mean()) if len(self.distance_s) else 0.0, 4)}


def pair_camera(demo: Demonstration, camera: str, length: int, fps: int) -> CameraPairing:
    """The nearest camera frame for each of ``length`` dataset frames; raises ValueError across a gap."""
    track = demo.cameras.get(camera)
    if track is None or not track.times_s:
        raise ValueError(f"no '{camera}' camera frames recorded")
    times = np.asarray(track.times_s, dtype=float)
    grid = demo.steps[0].t_s + np.arange(length, dtype=float) / fps
    after = np.clip(np.searchsorted(times, grid), 0, len(times) - 1)
    before = np.clip(after - 1, 0, len(times) - 1)
    nearest = np.where(np.abs(times[before] - grid) <= np.abs(times[after] - grid), before, after)
    distance = np.abs(times[nearest] - grid)
    k = int(np.argmax(distance))
    if distance[k] > MAX_CAMERA_PAIRING_S:
        raise ValueError(f"camera '{camera}' has no frame within {distance[k]:.2f} s of {grid[k] - grid[0]:.2f} s "
                         f"(a gap in the camera; the export does not invent frames); trim it out")
    return CameraPairing(camera, nearest.astype(np.int64) + track.first_index, distance)


def paired_frames_rgb(path: Path, pairing: CameraPairing, size_px: tuple[int, int]) -> Iterator[NDArray[np.uint8]]:
    """The dataset frames' images, RGB at ``size_px`` (width, height), read from the file in order."""
    import cv2

    frames = read_camera_frames(path, pairing.camera)
    index, image = -1, None
    for wanted in pairing.frame_of:
        while index < wanted:
            try:
                recorded = next(frames)
            except StopIteration:
                raise ValueError(f"camera '{pairing.camera}': the file ends before frame {int(wanted)}") from None
            index += 1
            if index == wanted:
                bgr = decode_jpeg(recorded.jpeg)
                if (bgr.shape[1], bgr.shape[0]) != tuple(size_px):
                    bgr = np.asarray(cv2.resize(bgr, tuple(size_px), interpolation=cv2.INTER_AREA), dtype=np.uint8)
                image = np.ascontiguousarray(bgr[:, :, ::-1])
        assert image is not None
        yield image
