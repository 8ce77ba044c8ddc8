"""Objects located by their ArUco markers in a calibrated fixed camera's frames.

A scene file gives each object's markers (``[[objects.textures]]`` with ``marker = {...}``:
dictionary, id, size, and through its face the marker's pose on the object; see
:mod:`handteach.robot.textures`). :class:`MarkerObjectPoses` is an ObjectPoseSource: it is fed
the workspace camera's frames (``feed``, from the thread that reads the camera) and gives
each object's pose in the base frame, lightly filtered, stamped with the frame it was last
seen in, with a quality figure (0–1).

Never a guess: an object whose marker is not in the newest frame has no pose (the replay
waits for one, or refuses); a marker whose id appears twice in a frame, or that touches the
image's edge, gives no pose and is reported; so is a single marker whose two mirror-image
pose solutions (a small square seen nearly face-on) cannot be told apart by their
reprojection, unless the object stands upright on the table (``upright``: its z axis up),
which picks one.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from handteach.robot.object_pose import ObjectPoseReading
from handteach.robot.scene import Scene

FloatArray = NDArray[np.float64]

EDGE_PX = 3.0                  # a marker corner this near the image's edge: the marker may be cut
AMBIGUITY_RATIO = 2.0          # IPPE's second solution must reproject this much worse to be ruled out
UPRIGHT_MAX_DEG = 30.0         # with ``upright``: a solution tilted more than this from up is not it
MAX_REPROJECTION_PX = 1.5      # worse: the corners do not fit the marker (blur, a bent print)
REACH_MODULES = 0.5            # the profile across an edge: half a module each side
OUTLIER_PX = 0.15              # a marker of several reprojecting worse than this, and ...
OUTLIER_RATIO = 2.5            # ... this many times the others, is left out (its corners are off)
JUMP_M = 0.01                  # the filter restarts when a sighting is this far from its estimate
JUMP_DEG = 5.0


class MarkerError(ValueError):
    """The objects' markers cannot be told apart (two with one dictionary and id); names them."""


@dataclass(frozen=True)
class ObjectMarker:
    object_name: str
    dictionary: str
    marker_id: int
    size_m: float
    T_marker_to_object: FloatArray

    def corners_m(self) -> FloatArray:
        """(4, 3) corners in the marker frame, OpenCV's order (IPPE_SQUARE's)."""
        h = self.size_m / 2.0
        return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])

    def corners_in_object(self) -> FloatArray:
        T = self.T_marker_to_object
        return self.corners_m() @ T[:3, :3].T + T[:3, 3]


def scene_object_markers(scene: Scene) -> list[ObjectMarker]:
    """The markers on the scene's objects (table markers are not objects'); MarkerError when two
    share a dictionary and id."""
    markers: list[ObjectMarker] = []
    owner: dict[tuple[str, int], str] = {}
    for obj in scene.objects:
        for decal in obj.textures:
            if decal.marker is None:
                continue
            key = (decal.marker.dictionary, decal.marker.id)
            if key in owner:
                raise MarkerError(f"{scene.file_name}: {owner[key]!r} and {obj.name!r} both carry marker {key[1]} of "
                                  f"{key[0]}: a camera cannot tell them apart")
            owner[key] = obj.name
            markers.append(ObjectMarker(obj.name, decal.marker.dictionary, decal.marker.id, decal.marker.size_m,
                                        decal.T_decal_to_parent))
    return markers


@dataclass(frozen=True)
class Sighting:
    """One object in one frame."""

    object_name: str
    T_object_to_base: FloatArray
    reprojection_px: float
    side_px: float                     # the smallest marker's mean side in the image
    markers: int
    resolved_by_upright: bool          # two solutions fitted alike; upright picked one
    quality: float


@dataclass(frozen=True)
class FrameReport:
    stamp_s: float
    seen: dict[str, Sighting] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)      # duplicates, cut markers, ambiguous ones


def rotation_angle_deg(R: FloatArray) -> float:
    return math.degrees(math.acos(float(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


def quaternion_xyzw(R: FloatArray) -> FloatArray:
    """A unit quaternion (x, y, z, w) of a rotation matrix (w ≥ 0)."""
    import cv2

    rvec = cv2.Rodrigues(np.asarray(R, dtype=float))[0].reshape(3)
    angle = float(np.linalg.norm(rvec))
    if angle < 1e-12:
        return np.array([0.0, 0.0, 0.0, 1.0])
    axis = rvec / angle
    return np.array([*(axis * math.sin(angle / 2)), math.cos(angle / 2)])


def _matrix(rvec: Any, tvec: Any) -> FloatArray:
    import cv2

    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=float).reshape(3))[0]
    T[:3, 3] = np.asarray(tvec, dtype=float).reshape(3)
    return T


def refine_marker_corners(gray: NDArray[np.uint8], corners_px: FloatArray, modules: int, iterations: int = 2,
                          why: list[str] | None = None) -> FloatArray | None:
    """The marker's four corners as the intersections of its four outer edges, each edge a line
    fitted to where the image crosses halfway between the black border and the white margin.

    OpenCV's corner refinements are biased on a small marker's convex corners (``SUBPIX`` and
    ``CONTOUR`` pull them inwards by a few tenths of a pixel: centimetres of depth for a 3 cm
    marker at 0.8 m); a half-level crossing of a straight edge is not, for any symmetric blur.
    The profile across an edge reaches half a module each side (the border is one module
    wide, and so is the margin). None when an edge cannot be found (``why`` gets the reason)."""

    def fail(reason: str) -> None:
        if why is not None:
            why.append(reason)
    import cv2

    c = np.asarray(corners_px, dtype=float).reshape(4, 2)
    image = gray.astype(np.float32)
    for _ in range(iterations):
        side = float(np.mean(np.linalg.norm(c - np.roll(c, 1, axis=0), axis=1)))
        centre = c.mean(axis=0)
        lines = []
        outer_levels: list[float] = []
        for i in range(4):
            a, b = c[i], c[(i + 1) % 4]
            along = (b - a) / np.linalg.norm(b - a)
            normal = np.array([along[1], -along[0]])
            if normal @ ((a + b) / 2 - centre) < 0:
                normal = -normal                                  # outwards, into the white margin
            # a module across this edge (foreshortening makes it differ from edge to edge)
            width = abs(float(normal @ ((c[(i + 2) % 4] + c[(i + 3) % 4]) / 2 - a)))
            reach = REACH_MODULES * width / modules
            if reach < 0.6:
                fail("too small or seen too obliquely")
                return None
            offsets = np.linspace(-reach, reach, 29)
            ts = np.linspace(0.2, 0.8, max(6, int(np.linalg.norm(b - a) * 0.6)))
            base = a[None, :] + ts[:, None] * (b - a)[None, :]
            samples = base[:, None, :] + offsets[None, :, None] * normal[None, None, :]
            map_xy = samples.astype(np.float32)
            profile = cv2.remap(image, map_xy[..., 0], map_xy[..., 1], cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_REPLICATE).astype(float)
            points = []
            # the black and white levels of the whole edge (inner bits and the object beyond the
            # margin differ from row to row; the border and the margin do not)
            inner, outer = float(np.median(profile[:, 0])), float(np.median(profile[:, -1]))
            contrast = profile[:, -1] - profile[:, 0]
            if outer - inner < 20.0 or np.mean(contrast < 0.4 * (outer - inner)) > 0.3:
                fail("an edge without contrast all along (covered, glare)")
                return None
            outer_levels.append(outer)
            level = (inner + outer) / 2.0
            for k, row in enumerate(profile):
                above = np.nonzero(row >= level)[0]
                j = int(above[0]) if len(above) else 0
                if j == 0:
                    continue
                s = offsets[j - 1] + (level - row[j - 1]) / (row[j] - row[j - 1]) * (offsets[j] - offsets[j - 1])
                points.append(base[k] + s * normal)
            if len(points) < 4:
                fail("an edge not found")
                return None
            pts = np.asarray(points)
            mean = pts.mean(axis=0)
            direction = np.linalg.svd(pts - mean)[2][0]
            lines.append((mean, direction))
        if min(outer_levels) < 0.6 * max(outer_levels):
            fail("one side's margin is darker than the others' (something covers it)")
            return None
        refined = np.zeros((4, 2))
        for i in range(4):
            (p1, d1), (p2, d2) = lines[(i - 1) % 4], lines[i]      # corner i joins edge i-1 and edge i
            A = np.column_stack([d1, -d2])
            if abs(np.linalg.det(A)) < 1e-9:
                fail("two edges parallel")
                return None
            t = np.linalg.solve(A, p2 - p1)
            refined[i] = p1 + t[0] * d1
        if np.max(np.linalg.norm(refined - c, axis=1)) > 0.3 * side:
            fail("the edges' corners are far from the detected ones")
            return None
        c = refined
    return c


class MarkerObjectPoses:
    """An ObjectPoseSource: the objects' poses from their markers in a fixed camera's frames."""

    def __init__(self, markers: list[ObjectMarker], K: FloatArray, dist: FloatArray | None,
                 T_camera_to_base: FloatArray, camera_name: str = "workspace", upright: bool = True,
                 smoothing: float = 0.5, clock: Callable[[], float] = time.monotonic,
                 refinement: str = "CORNER_REFINE_NONE") -> None:
        import cv2

        keys = [(m.dictionary, m.marker_id) for m in markers]
        for key in keys:
            if keys.count(key) > 1:
                raise MarkerError(f"marker {key[1]} of {key[0]} is on two objects: a camera cannot tell them apart")
        self.name = f"camera:{camera_name} markers"
        self.markers = list(markers)
        self.K = np.asarray(K, dtype=float)
        self.dist = np.zeros(5) if dist is None else np.asarray(dist, dtype=float)
        self.T_camera_to_base = np.asarray(T_camera_to_base, dtype=float)
        self.upright = upright
        self.smoothing = smoothing             # weight of the newest sighting (1: no filtering)
        self._clock = clock
        self._by_key = {(m.dictionary, m.marker_id): m for m in self.markers}
        parameters = cv2.aruco.DetectorParameters()
        parameters.cornerRefinementMethod = getattr(cv2.aruco, refinement)
        self._detectors = {name: cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name)),
                                                         parameters)
                           for name in sorted({m.dictionary for m in self.markers})}
        self._modules = {name: int(name.split("_")[1].split("X")[0]) + 2 for name in self._detectors}
        self._lock = threading.Lock()
        self._readings: dict[str, ObjectPoseReading] = {}
        self._filtered: dict[str, FloatArray] = {}
        self.last_report = FrameReport(stamp_s=-math.inf)

    @classmethod
    def for_scene(cls, scene: Scene, K: FloatArray, dist: FloatArray | None, T_camera_to_base: FloatArray,
                  **kwargs: Any) -> MarkerObjectPoses:
        return cls(scene_object_markers(scene), K, dist, T_camera_to_base, **kwargs)

    # -- ObjectPoseSource ---------------------------------------------------------------------------
    def poses(self) -> dict[str, ObjectPoseReading]:
        with self._lock:
            return dict(self._readings)

    def now_s(self) -> float:
        return float(self._clock())

    # -- frames ---------------------------------------------------------------------------------------
    def feed(self, image: NDArray[np.uint8], stamp_s: float | None = None) -> FrameReport:
        """One frame (BGR or grey) taken at ``stamp_s`` (on this source's clock; default now)."""
        report = self.locate(image, self.now_s() if stamp_s is None else float(stamp_s))
        with self._lock:
            readings: dict[str, ObjectPoseReading] = {}
            for name, sighting in report.seen.items():
                T = self._filter(name, sighting.T_object_to_base)
                readings[name] = ObjectPoseReading(T[:3, 3].copy(), quaternion_xyzw(T[:3, :3]), report.stamp_s,
                                                   quality=sighting.quality, source=self.name)
            for name in set(self._filtered) - set(report.seen):
                del self._filtered[name]      # not seen now: no pose, and the filter starts afresh
            self._readings = readings
            self.last_report = report
        return report

    def _filter(self, name: str, T_new: FloatArray) -> FloatArray:
        old = self._filtered.get(name)
        a = self.smoothing
        if old is None or np.linalg.norm(T_new[:3, 3] - old[:3, 3]) > JUMP_M \
                or rotation_angle_deg(old[:3, :3].T @ T_new[:3, :3]) > JUMP_DEG:
            T = T_new.copy()
        else:
            import cv2

            T = np.eye(4)
            T[:3, 3] = a * T_new[:3, 3] + (1 - a) * old[:3, 3]
            delta = cv2.Rodrigues(old[:3, :3].T @ T_new[:3, :3])[0].reshape(3)
            T[:3, :3] = old[:3, :3] @ cv2.Rodrigues(a * delta)[0]
        self._filtered[name] = T
        return T

    def locate(self, image: NDArray[np.uint8], stamp_s: float) -> FrameReport:
        """The objects seen in one frame, unfiltered (no state changes)."""
        import cv2

        gray = np.asarray(image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
        h, w = gray.shape[:2]
        problems: list[str] = []
        found: dict[tuple[str, int], list[FloatArray]] = {}
        for dictionary, detector in self._detectors.items():
            corners, ids, _ = detector.detectMarkers(gray)
            if ids is None:
                continue
            for c, marker_id in zip(corners, ids.reshape(-1), strict=True):
                found.setdefault((dictionary, int(marker_id)), []).append(np.asarray(c, dtype=float).reshape(4, 2))
        per_object: dict[str, list[tuple[ObjectMarker, FloatArray]]] = {}
        refused: set[str] = set()
        for key, sightings in found.items():
            marker = self._by_key.get(key)
            if marker is None:
                continue                       # not an object's marker (a board, another set-up's)
            if len(sightings) > 1:
                problems.append(f"{len(sightings)} markers with id {key[1]} ({key[0]}) in view: no pose for "
                                f"{marker.object_name!r} (which is it?)")
                refused.add(marker.object_name)
                continue
            c = sightings[0]
            why: list[str] = []
            refined = refine_marker_corners(gray, c, self._modules[key[0]], why=why)
            if refined is None:
                problems.append(f"marker {key[1]} of {marker.object_name!r}: {why[0] if why else 'edges not found'}: "
                                "no pose from it")
                continue
            c = refined
            if np.any(c < EDGE_PX) or np.any(c[:, 0] > w - 1 - EDGE_PX) or np.any(c[:, 1] > h - 1 - EDGE_PX):
                problems.append(f"marker {key[1]} of {marker.object_name!r} touches the image's edge: no pose from it")
                continue
            per_object.setdefault(marker.object_name, []).append((marker, c))
        seen: dict[str, Sighting] = {}
        for name, items in per_object.items():
            if name in refused:
                continue
            sighting = self._solve(name, items, problems)
            if sighting is not None:
                seen[name] = sighting
        return FrameReport(stamp_s, seen, problems)

    def _solve(self, name: str, items: list[tuple[ObjectMarker, FloatArray]], problems: list[str]) -> Sighting | None:
        import cv2

        side_px = min(float(np.mean(np.linalg.norm(c - np.roll(c, 1, axis=0), axis=1))) for _, c in items)
        T_cam = self.T_camera_to_base
        resolved = False
        while len(items) > 1:
            fit = self._fit_markers(items)
            if fit is None:
                problems.append(f"the markers of {name!r} give no pose")
                return None
            T_object_to_camera, per_marker = fit
            worst = int(np.argmax(per_marker))
            others = np.delete(per_marker, worst)
            if per_marker[worst] <= max(OUTLIER_PX, OUTLIER_RATIO * float(np.median(others))):
                break
            items = items[:worst] + items[worst + 1:]     # one marker disagrees with the rest: its corners are off
        if len(items) == 1:
            marker, c = items[0]
            n, rvecs, tvecs, errors = cv2.solvePnPGeneric(marker.corners_m(), c, self.K, self.dist,
                                                          flags=cv2.SOLVEPNP_IPPE_SQUARE)
            if n == 0:
                problems.append(f"marker {marker.marker_id} of {name!r} gives no pose")
                return None
            inv = np.linalg.inv(marker.T_marker_to_object)
            candidates = [(float(np.asarray(e).reshape(-1)[0]), T_cam @ _matrix(r, t) @ inv)
                          for r, t, e in zip(rvecs, tvecs, errors, strict=True)]
            candidates.sort(key=lambda item: item[0])
            if self.upright:      # the object stands on the table: a solution far from upright is not it
                upright = [item for item in candidates
                           if rotation_angle_deg(_tilt_rotation(item[1])) <= UPRIGHT_MAX_DEG]
                if not upright:
                    problems.append(f"marker {marker.marker_id} of {name!r}: no pose that stands upright fits it: "
                                    "no pose")
                    return None
                resolved = upright[0] is not candidates[0]
                candidates = upright
            error, T = candidates[0]
            if len(candidates) > 1 and candidates[1][0] < AMBIGUITY_RATIO * max(error, 1e-3):
                if not self.upright:
                    problems.append(f"marker {marker.marker_id} of {name!r}: two poses fit it alike (seen too "
                                    "face-on or too small): no pose")
                    return None
                # both upright and alike: the more upright one (the table's plane decides)
                tilts = [rotation_angle_deg(_tilt_rotation(Tc)) for _, Tc in candidates]
                error, T = candidates[int(np.argmin(tilts))]
                resolved = True
        else:
            error = float(np.sqrt(np.mean(per_marker ** 2)))
            T = T_cam @ T_object_to_camera
        if error > MAX_REPROJECTION_PX:
            problems.append(f"the marker corners of {name!r} reproject {error:.1f} px off: no pose (blurred, bent?)")
            return None
        quality = min(1.0, side_px / 40.0) * math.exp(-error / 0.5) * (0.7 if resolved else 1.0)
        return Sighting(name, T, error, side_px, len(items), resolved, float(quality))


    def _fit_markers(self, items: list[tuple[ObjectMarker, FloatArray]]) -> tuple[FloatArray, FloatArray] | None:
        """T_object_to_camera from several markers' corners, and each marker's RMS reprojection [px]."""
        import cv2

        obj = np.vstack([m.corners_in_object() for m, _ in items])
        img = np.vstack([c for _, c in items])
        ok, rvec, tvec = cv2.solvePnP(obj, img, self.K, self.dist, flags=cv2.SOLVEPNP_SQPNP)
        if not ok:
            return None
        rvec, tvec = cv2.solvePnPRefineLM(obj, img, self.K, self.dist, rvec, tvec)
        projected, _ = cv2.projectPoints(obj, rvec, tvec, self.K, self.dist)
        squared = np.sum((projected.reshape(-1, 2) - img) ** 2, axis=1).reshape(-1, 4)
        return _matrix(rvec, tvec), np.sqrt(squared.mean(axis=1))


def _tilt_rotation(T_object_to_base: FloatArray) -> FloatArray:
    """The rotation taking the object's z axis to the base's (how far from upright it stands)."""
    z = T_object_to_base[:3, 2]
    up = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, up)
    s, c = float(np.linalg.norm(axis)), float(z @ up)
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    import cv2

    return np.asarray(cv2.Rodrigues(axis / s * math.atan2(s, c))[0], dtype=float)
