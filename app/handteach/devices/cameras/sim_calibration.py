"""A calibration board in front of the simulated workspace camera: where an operator would hold
it, and the pictures the camera takes of it (what the calibration tests and bench feed the
same code a real camera's frames go through).

The board is drawn as a flat picture at an exact size (:meth:`SimSceneRenderer.add_plane`),
so its corners are where the pinhole model puts them and the calibrations can be checked
against the scene camera's K and pose.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from handteach.devices.cameras.sim_render import SimSceneRenderer
from handteach.robot.scene_camera import SceneCamera
from handteach.vision.charuco import BoardSpec, board_on_table

FloatArray = NDArray[np.float64]
BOARD_PLANE = "calibration_board"


def axis_angle(axis: FloatArray, angle_rad: float) -> FloatArray:
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle_rad) * K + (1.0 - math.cos(angle_rad)) * K @ K


@dataclass(frozen=True)
class HeldBoard:
    """One pose of the board: the sheet's frame in the base frame, and its tilt to the camera."""

    T_sheet_to_base: FloatArray
    tilt_deg: float


def held_board_poses(camera: SceneCamera, spec: BoardSpec, count: int, rng: np.random.Generator,
                     distance_m: tuple[float, float] | None = None, max_tilt_deg: float = 50.0,
                     min_tilt_deg: float = 0.0, tilt_axis_deg: float | None = None,
                     T_camera_to_base: FloatArray | None = None) -> list[HeldBoard]:
    """``count`` poses an operator might hold the board at in front of a fixed camera: its centre
    somewhere over the image, ``distance_m`` away (default: where the sheet spans 40–75 % of
    the image's width), tilted up to ``max_tilt_deg`` about a random
    axis in the image plane (or ``tilt_axis_deg``: all about one axis), turned in its plane; the
    whole sheet in view and above the table."""
    T_cam = camera.T_camera_to_base() if T_camera_to_base is None else np.asarray(T_camera_to_base, dtype=float)
    K = camera.K()
    w, h = spec.image_extent_m()
    if distance_m is None:
        span = w / camera.width_px * float(K[0, 0])       # the distance at which the sheet fills the width
        distance_m = (span / 0.75, span / 0.4)
    sheet_corners = np.array([[-w / 2, -h / 2, 0.0], [w / 2, -h / 2, 0.0], [w / 2, h / 2, 0.0], [-w / 2, h / 2, 0.0]])
    poses: list[HeldBoard] = []
    for _ in range(200 * count):
        if len(poses) == count:
            break
        d = rng.uniform(*distance_m)
        u = rng.uniform(0.15, 0.85) * camera.width_px
        v = rng.uniform(0.15, 0.85) * camera.height_px
        centre = d * np.linalg.solve(K, np.array([u, v, 1.0]))
        tilt = rng.uniform(min_tilt_deg, max_tilt_deg)
        axis_deg = rng.uniform(0.0, 180.0) if tilt_axis_deg is None else tilt_axis_deg
        axis = np.array([math.cos(math.radians(axis_deg)), math.sin(math.radians(axis_deg)), 0.0])
        # facing the camera: the sheet's z (out of the paper) towards it, its x along the image's x
        R = axis_angle(axis, math.radians(tilt)) @ np.diag([1.0, -1.0, -1.0]) \
            @ axis_angle(np.array([0.0, 0.0, 1.0]), rng.uniform(-0.4, 0.4))
        T_sheet_cam = np.eye(4)
        T_sheet_cam[:3, :3], T_sheet_cam[:3, 3] = R, centre
        corners_cam = sheet_corners @ R.T + centre
        if np.any(corners_cam[:, 2] < 0.15):
            continue
        uv = corners_cam @ K.T
        uv = uv[:, :2] / uv[:, 2:3]
        if np.any(uv < 4) or np.any(uv[:, 0] > camera.width_px - 5) or np.any(uv[:, 1] > camera.height_px - 5):
            continue
        T = T_cam @ T_sheet_cam
        if np.any((sheet_corners @ T[:3, :3].T + T[:3, 3])[:, 2] < 0.01):
            continue       # it would go through the table
        poses.append(HeldBoard(T, tilt))
    if len(poses) < count:
        raise ValueError(f"camera {camera.name}: found only {len(poses)} of {count} board poses in view")
    return poses


class SimBoardCamera:
    """The scene's renderer with the board added: pictures of the board at given poses, the arm at
    its home pose and the objects where the scene puts them (or where given)."""

    def __init__(self, renderer: SimSceneRenderer, spec: BoardSpec) -> None:
        self.renderer = renderer
        self.spec = spec
        renderer.add_plane(BOARD_PLANE, spec.image(), *spec.image_extent_m())

    def image(self, camera: SceneCamera, T_sheet_to_base: FloatArray | None, q_rad: FloatArray | None = None,
              gripper_width_m: float | None = None, object_poses: dict | None = None) -> NDArray[np.uint8]:
        profile = self.renderer.profile
        q = profile.home_rad if q_rad is None else q_rad
        width = profile.gripper.open_width_m if gripper_width_m is None else gripper_width_m
        planes = {} if T_sheet_to_base is None else {BOARD_PLANE: T_sheet_to_base}
        return self.renderer.render(camera, q, width, object_poses, plane_poses=planes)

    def images(self, camera: SceneCamera, poses: list[HeldBoard]) -> Iterator[NDArray[np.uint8]]:
        for pose in poses:
            yield self.image(camera, pose.T_sheet_to_base)


# -- the whole calibration on the simulator -------------------------------------------------------
@dataclass(frozen=True)
class TableBoardLayout:
    """Where a simulated check lays the board on the table for an arm's default scene: clear of
    the objects, in the camera's view. The Panda's camera is ~1.1 m from the table and sees it
    at a grazing angle: an A3 board of 60 mm squares; the PincherX-100's is ~0.6 m: A4."""

    board: str
    placements: tuple[tuple[tuple[float, float], float], ...]     # ((x, y) [m], yaw [rad]) each


TABLE_BOARDS = {
    "px100": TableBoardLayout("7x5:33:25:DICT_5X5_100", (((0.30, 0.0), 0.0), ((0.35, -0.02), 0.3))),
    "panda": TableBoardLayout("6x4:60:45:DICT_5X5_100", (((0.65, 0.0), -0.51), ((0.62, 0.02), -0.3))),
}
INTRINSICS_BOARD = "7x5:33:25:DICT_5X5_100"


@dataclass(frozen=True)
class SimCalibration:
    intrinsics: Any
    extrinsics: Any
    views_offered: int
    views_kept: int


def calibrate_in_sim(renderer: SimSceneRenderer, camera: SceneCamera, rng: np.random.Generator, views: int = 24,
                     layout: TableBoardLayout | None = None) -> SimCalibration:
    """Intrinsics from ``views`` held boards, then extrinsics from the board on the table, through
    the same detection and fits as a real camera's frames."""
    from handteach.vision.charuco import BoardDetector, parse_board_spec
    from handteach.vision.extrinsics import extrinsics_from_board
    from handteach.vision.intrinsics import ViewCollection, calibrate_intrinsics

    spec = parse_board_spec(INTRINSICS_BOARD)
    detector = BoardDetector(spec)
    board_camera = SimBoardCamera(renderer, spec)
    collection = ViewCollection(spec, (camera.width_px, camera.height_px))
    poses = held_board_poses(camera, spec, views, rng)
    for image in board_camera.images(camera, poses):
        collection.offer(detector.detect(image))
    intrinsics = calibrate_intrinsics(collection)
    layout = layout or TABLE_BOARDS[renderer.profile.name]
    table_spec = parse_board_spec(layout.board)
    table_detector = BoardDetector(table_spec)
    table_camera = SimBoardCamera(renderer, table_spec)
    table_views = []
    for center, yaw in layout.placements:
        T_sheet, T_board = board_on_table(table_spec, center, yaw)
        table_views.append((table_detector.detect(table_camera.image(camera, T_sheet)), T_board))
    extrinsics = extrinsics_from_board(intrinsics, table_spec, table_views)
    return SimCalibration(intrinsics, extrinsics, len(poses), len(collection.views))


# the table around each arm's pick-and-place where a check puts the cube (clear of the arm's base)
PLACEMENT_REGIONS = {"px100": ((0.10, -0.25), (0.30, 0.25)), "panda": ((0.35, -0.25), (0.65, 0.30))}


@dataclass(frozen=True)
class PlacementErrors:
    placements: int
    found: int
    position_mm: tuple[float, ...]      # per sighting
    yaw_deg: tuple[float, ...]
    problems: tuple[str, ...]           # what the frames reported (duplicates, covered markers, ...)


def locate_cube_in_sim(renderer: SimSceneRenderer, camera: SceneCamera, source: Any, rng: np.random.Generator,
                       placements: int, object_name: str = "cube") -> PlacementErrors:
    """Put the object at random places (on the table in the arm's region, every fourth back on its
    start), one frame each through ``source`` (a MarkerObjectPoses), against where it was put."""
    profile = renderer.profile
    start = np.array(renderer.scene.get(object_name).position_m)
    half_height = 0.5 * renderer.scene.get(object_name).size_m[2]
    low, high = PLACEMENT_REGIONS.get(profile.name, ((0.1, -0.25), (0.3, 0.25)))
    errors, yaws, problems = [], [], []
    for i in range(placements):
        yaw = float(rng.uniform(-math.pi, math.pi))
        position = start if i % 4 == 0 else np.array([*rng.uniform(low, high), half_height])
        image = renderer.render(camera, profile.home_rad, profile.gripper.open_width_m,
                                {object_name: (tuple(position), (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)))})
        report = source.feed(image, stamp_s=float(i))
        problems.extend(report.problems)
        reading = source.poses().get(object_name)
        if reading is None:
            continue
        errors.append(1000.0 * float(np.linalg.norm(reading.position_m - position)))
        yaws.append(math.degrees(abs((reading.yaw_rad - yaw + math.pi) % (2 * math.pi) - math.pi)))
    return PlacementErrors(placements, len(errors), tuple(errors), tuple(yaws), tuple(problems))


# -- hand-eye: a small board on the gripper, seen at several arm poses --------------------------------
# a plate bolted to the flange: 12.5 x 10 cm of squares on the PX100, 20 x 16 cm on the Panda (its
# camera stands farther off); another dictionary than the parts' markers
GRIPPER_BOARDS = {"px100": "5x4:25:18:DICT_5X5_100", "panda": "5x4:40:30:DICT_5X5_100"}
GRIPPER_BOARD_PLANE = "gripper_board"
GRIPPER_BOARD_MIN_CORNERS = 8       # of its 12: a finger may hide a few
GRIPPER_BOARD_OFFSETS_M = (0.06, 0.09, 0.12, 0.15, 0.18)   # how far off the tool centre the plate may stand


@dataclass(frozen=True)
class HandEyeRun:
    extrinsics: Any                     # vision.extrinsics.Extrinsics (method "hand-eye")
    poses_offered: int
    poses_seen: int                     # the board found (enough corners) in the picture
    T_board_to_gripper_true: FloatArray


def gripper_board_mount(renderer: SimSceneRenderer, camera: SceneCamera, spec: BoardSpec) -> FloatArray:
    """T_sheet_to_gripper of a board plate fixed on the gripper: at home it faces the camera, as
    near the tool centre (towards the camera) as it is seen there, clear of the fingers."""
    from handteach.vision.charuco import BoardDetector

    profile = renderer.profile
    width = profile.gripper.open_width_m
    T_g = renderer.kinematics.link_pose(profile.home_rad, width, profile.ee_frame)
    to_camera = camera.T_camera_to_base()[:3, 3] - T_g[:3, 3]
    z = T_g[:3, :3].T @ (to_camera / np.linalg.norm(to_camera))       # the plate's normal, in the gripper
    x = np.cross(T_g[:3, :3].T @ np.array([0.0, 0.0, 1.0]), z)        # level at home
    x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-6 else np.array([1.0, 0.0, 0.0])
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    detector = BoardDetector(spec)
    for offset_m in GRIPPER_BOARD_OFFSETS_M:
        T[:3, 3] = offset_m * z
        image = renderer.render(camera, profile.home_rad, width, plane_poses={GRIPPER_BOARD_PLANE: T_g @ T})
        if detector.detect(image).count >= spec.corner_count * 3 // 4:
            return T.copy()
    raise ValueError(f"{profile.name}: the camera does not see a board on the gripper at home")


def hand_eye_arm_poses(profile: Any, rng: np.random.Generator, count: int, spread: float = 0.25) -> list[FloatArray]:
    """Arm poses around home for a hand-eye calibration: every joint within ``spread`` of its
    half range, so the wrist turns about several axes (the fit needs two at least)."""
    span = spread * (profile.upper_rad - profile.lower_rad) / 2.0
    return [profile.clip(profile.home_rad + rng.uniform(-span, span)) for _ in range(count)]


def hand_eye_in_sim(renderer: SimSceneRenderer, camera: SceneCamera, intrinsics: Any, rng: np.random.Generator,
                    poses: int = 24) -> HandEyeRun:
    """The camera's pose from a board on the gripper: the arm at ``poses`` random poses, the
    board found in each picture (where enough of it is seen), then ``cv2.calibrateHandEye``
    through :func:`handteach.vision.extrinsics.extrinsics_hand_eye`, with the gripper's poses
    from the arm's kinematics and the board's from its corners through ``intrinsics``."""
    from handteach.vision.charuco import BoardDetector, parse_board_spec
    from handteach.vision.extrinsics import board_pose_in_camera, extrinsics_hand_eye

    profile = renderer.profile
    spec = parse_board_spec(GRIPPER_BOARDS.get(profile.name, GRIPPER_BOARDS["panda"]))
    w_m, h_m = spec.image_extent_m()
    renderer.add_plane(GRIPPER_BOARD_PLANE, spec.image(), w_m, h_m)
    T_sheet_to_gripper = gripper_board_mount(renderer, camera, spec)   # needs the plate added
    detector = BoardDetector(spec)
    width = profile.gripper.open_width_m
    grippers, boards = [], []
    for q in hand_eye_arm_poses(profile, rng, poses):
        T_gripper = renderer.kinematics.link_pose(q, width, profile.ee_frame)
        image = renderer.render(camera, q, width, plane_poses={GRIPPER_BOARD_PLANE: T_gripper @ T_sheet_to_gripper})
        T_board = board_pose_in_camera(detector.detect(image), spec, intrinsics, min_corners=GRIPPER_BOARD_MIN_CORNERS)
        if T_board is not None:
            grippers.append(T_gripper)
            boards.append(T_board)
    extrinsics = extrinsics_hand_eye(grippers, boards)
    return HandEyeRun(extrinsics, poses, len(grippers), T_sheet_to_gripper @ spec.T_board_to_sheet())
