"""The simulated workspace camera: a scene camera's view of a running simulated arm.

The image is drawn in a child process of its own (:mod:`.sim_render`, OpenGL on the CPU
where there is no GPU): the physics' thread, the window's and the capture's never wait for a
frame to be rasterised, and the interpreter lock is not held while it is. Each frame, this
side samples the arm's state through ``state_provider() -> (q_rad, gripper_width_m,
{object: (position_m, quaternion_xyzw)})`` (objects left out stand where the scene file puts
them), sends it over (a few hundred bytes) and receives the image back: JPEG bytes
compressed in the child (``transport="jpeg"``, the default: nothing but bytes cross over) or
raw BGR pixels through shared memory (``transport="shm"``; the capture then compresses them
in this process). An image's ``capture_time_s`` is ``time.monotonic()`` when its state was
sampled; its ``frame_id`` is ``<camera>_optical`` (see :mod:`handteach.robot.scene_camera`).

``sim_camera_source(device, scene, camera_name)`` makes one for a :class:`SimDevice` or a
:class:`SimProcessDevice`.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any

import numpy as np
from numpy.typing import NDArray

from handteach.child_process import spawn_context
from handteach.devices.cameras.base import MAX_CAMERA_RATE_HZ, CameraError, CameraImage, CameraSource
from handteach.robot.profile import RobotProfile
from handteach.robot.scene import Scene
from handteach.robot.scene_camera import SceneCamera, SceneCameraError, check_camera_links

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
ObjectPoses = dict[str, tuple[Any, Any]]
StateProvider = Callable[[], tuple[Any, float, ObjectPoses]]

START_TIMEOUT_S = 60.0        # spawning, importing, loading and simplifying the arm's meshes
POLL_SLICE_S = 0.02           # a read waits in slices this long, so close() wakes it
TRANSPORTS = ("jpeg", "shm")


def _serve(connection: Connection, profile: RobotProfile, scene: Scene, camera_name: str, transport: str,
           jpeg_quality: int, shm_name: str, max_faces_per_link: int | None, raster_threads: int) -> None:
    """The renderer's process: one request, one image, until the parent closes or goes."""
    from handteach.thread_priority import SIM_CAMERA_NICE, lower_this_threads_priority

    lower_this_threads_priority(SIM_CAMERA_NICE)   # before the GL context: its rasteriser threads inherit it
    shm = None
    try:
        import cv2

        from handteach.devices.cameras.sim_render import SimSceneRenderer

        renderer = SimSceneRenderer(profile, scene, max_faces_per_link, raster_threads)
        camera = scene.camera(camera_name)
        out: NDArray[np.uint8] | None = None
        if transport == "shm":
            from multiprocessing import shared_memory

            # the parent made it and unlinks it (a spawned child shares its resource tracker)
            shm = shared_memory.SharedMemory(name=shm_name)
            out = np.ndarray((camera.height_px, camera.width_px, 3), dtype=np.uint8, buffer=shm.buf)
    except Exception as exc:   # the parent reports it
        connection.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    connection.send(("ready", {"gl_renderer": renderer.gl_renderer, "triangles": renderer.triangles}))
    encode = [int(cv2.IMWRITE_JPEG_QUALITY), int(jpeg_quality)]
    try:
        while True:
            try:
                message = connection.recv()
            except (EOFError, OSError):
                return
            if message[0] == "close":
                return
            _, seq, q_rad, gripper_width_m, poses = message
            started_s = time.perf_counter()
            try:
                image = renderer.render(camera, np.asarray(q_rad, dtype=float), gripper_width_m, poses, out)
                payload: Any = None
                if transport == "jpeg":
                    ok, data = cv2.imencode(".jpg", image, encode)
                    if not ok:
                        raise RuntimeError("could not compress the image to JPEG")
                    payload = data.tobytes()
                answer: tuple[Any, ...] = ("frame", seq, (time.perf_counter() - started_s) * 1000.0, payload)
            except Exception as exc:
                answer = ("error", f"{type(exc).__name__}: {exc}")
            try:
                connection.send(answer)
            except (BrokenPipeError, OSError):
                return               # the parent closed while this frame was drawn
    finally:
        renderer.close()
        if shm is not None:
            shm.close()


class SimCameraSource(CameraSource):
    """A scene camera's images of a simulated arm, drawn in a child process at ≤ ``rate_hz``."""

    def __init__(self, profile: RobotProfile, scene: Scene, camera_name: str, state_provider: StateProvider,
                 rate_hz: float = MAX_CAMERA_RATE_HZ, transport: str = "jpeg", jpeg_quality: int = 90,
                 max_faces_per_link: int | None = None, raster_threads: int | None = None) -> None:
        from handteach.devices.cameras.sim_render import DEFAULT_FACES_PER_LINK, DEFAULT_RASTER_THREADS
        from handteach.robot.kinematics import LinkKinematics

        try:
            self.camera: SceneCamera = scene.camera(camera_name)
        except KeyError as exc:
            raise CameraError(str(exc.args[0])) from None
        self.kinematics = LinkKinematics(profile)
        try:
            check_camera_links([self.camera], self.kinematics.link_names, profile.name, scene.file_name)
        except SceneCameraError as exc:
            raise CameraError(str(exc)) from None
        if not 0 < rate_hz <= MAX_CAMERA_RATE_HZ:
            raise ValueError(f"camera rate {rate_hz} Hz: between 0 and {MAX_CAMERA_RATE_HZ:g} Hz")
        if transport not in TRANSPORTS:
            raise ValueError(f"transport {transport!r}: one of {', '.join(TRANSPORTS)}")
        self.profile = profile
        self.scene = scene
        self.state_provider = state_provider
        self.rate_hz = float(rate_hz)
        self._period_s = 1.0 / self.rate_hz
        self.transport = transport
        self.jpeg_quality = int(jpeg_quality)
        self.max_faces_per_link = DEFAULT_FACES_PER_LINK if max_faces_per_link is None else max_faces_per_link
        self.raster_threads = DEFAULT_RASTER_THREADS if raster_threads is None else int(raster_threads)
        self.label = f"sim:{self.camera.name}"
        self.frame_id = self.camera.frame_id
        self.renderer_info: dict[str, Any] = {}
        self.render_ms: deque[float] = deque(maxlen=300)   # the child's time per frame (drawing + JPEG)
        self.frames = 0
        self.state_failures = 0
        self.last_state: tuple[FloatArray, float] | None = None   # (q_rad, gripper width) of the last frame
        self._process: Any = None
        self._connection: Connection | None = None
        self._shm: Any = None
        self._io_lock = threading.Lock()
        self._closed = threading.Event()
        self._pending: tuple[int, float, FloatArray, float] | None = None   # seq, capture time, q, width
        self._seq = 0
        self._next_due_s = 0.0

    # -- the camera's model ----------------------------------------------------------------------
    def K(self) -> FloatArray:
        """The 3x3 intrinsic matrix of the images (see :mod:`handteach.robot.scene_camera`)."""
        return self.camera.K()

    def T_camera_to_base(self, q_rad: FloatArray | None = None, gripper_width_m: float | None = None) -> FloatArray:
        """T_camera_to_base of the optical frame: for the arm at ``q_rad`` (a link-mounted camera),
        by default where the arm was for the last frame."""
        if not self.camera.link:
            return self.camera.T_camera_to_base()
        if q_rad is None:
            if self.last_state is None:
                raise CameraError(f"{self.label}: no frame yet, so no arm state to place the camera with")
            q_rad, width = self.last_state
            gripper_width_m = width if gripper_width_m is None else gripper_width_m
        width_m = self.profile.gripper.open_width_m if gripper_width_m is None else gripper_width_m
        return self.kinematics.link_pose(q_rad, width_m, self.camera.link) @ self.camera.T_camera_to_parent

    # -- lifecycle --------------------------------------------------------------------------------
    def open(self) -> None:
        if self._connection is not None:
            return
        self._closed.clear()
        shm_name = ""
        if self.transport == "shm":
            from multiprocessing import shared_memory

            self._shm = shared_memory.SharedMemory(create=True, size=self.camera.width_px * self.camera.height_px * 3)
            shm_name = self._shm.name
        # spawned, not forked: the window's process has Qt's and the tracker's threads
        context = spawn_context()
        ours, theirs = context.Pipe()
        process = context.Process(
            target=_serve, name=f"handteach-camera-{self.camera.name}", daemon=True,
            args=(theirs, self.profile, self.scene, self.camera.name, self.transport, self.jpeg_quality, shm_name,
                  self.max_faces_per_link, self.raster_threads))
        process.start()
        theirs.close()
        try:
            if not ours.poll(START_TIMEOUT_S):
                raise CameraError(f"{self.label}: the renderer did not start within {START_TIMEOUT_S:.0f} s")
            try:
                answer = ours.recv()
            except (EOFError, OSError):
                raise CameraError(f"{self.label}: the renderer ended at its start (exit code "
                                  f"{process.exitcode})") from None
            if answer[0] != "ready":
                raise CameraError(f"{self.label}: the renderer did not start: {answer[1]}")
        except CameraError:
            process.kill()
            process.join(2.0)
            ours.close()
            self._release_shm()
            raise
        self.renderer_info = dict(answer[1])
        self._process, self._connection = process, ours
        self._pending = None
        self._next_due_s = 0.0

    def close(self) -> None:
        self._closed.set()               # a waiting read returns within POLL_SLICE_S
        with self._io_lock:
            connection, process = self._connection, self._process
            self._connection = self._process = None
            self._pending = None
        if connection is not None:
            try:
                connection.send(("close",))
            except (OSError, ValueError):
                pass
            connection.close()
        if process is not None:
            process.join(3.0)
            if process.is_alive():
                process.kill()
                process.join(2.0)
        self._release_shm()

    def _release_shm(self) -> None:
        if self._shm is not None:
            try:
                self._shm.close()
                self._shm.unlink()
            except (OSError, BufferError):
                log.debug("releasing the camera's shared memory", exc_info=True)
            self._shm = None

    # -- frames -----------------------------------------------------------------------------------
    def read(self, timeout_s: float) -> CameraImage | None:
        deadline_s = time.monotonic() + max(float(timeout_s), 0.0)
        with self._io_lock:
            connection = self._connection
            if connection is None or self._closed.is_set():
                return None
            if self._pending is None and not self._request(connection, deadline_s):
                return None
            while not connection.poll(max(min(deadline_s - time.monotonic(), POLL_SLICE_S), 0.0)):
                if self._closed.is_set() or time.monotonic() >= deadline_s:
                    return None          # the request stays pending: the next read takes its image
                if not self._process.is_alive():
                    raise CameraError(f"{self.label}: the renderer's process ended (exit code "
                                      f"{self._process.exitcode})")
            try:
                answer = connection.recv()
            except (EOFError, OSError):
                raise CameraError(f"{self.label}: the renderer's process ended") from None
            assert self._pending is not None
            seq, capture_time_s, q_rad, width_m = self._pending
            self._pending = None
            if answer[0] == "error":
                raise CameraError(f"{self.label}: the renderer failed: {answer[1]}")
            _, answered_seq, render_ms, payload = answer
            if answered_seq != seq:
                raise CameraError(f"{self.label}: the renderer answered frame {answered_seq} for {seq}")
            self.render_ms.append(float(render_ms))
            self.frames += 1
            self.last_state = (q_rad, width_m)
            if self.transport == "jpeg":
                return CameraImage(capture_time_s, jpeg=bytes(payload), frame_id=self.frame_id)
            shape = (self.camera.height_px, self.camera.width_px, 3)
            image = np.ndarray(shape, dtype=np.uint8, buffer=self._shm.buf).copy()
            return CameraImage(capture_time_s, image_bgr=image, frame_id=self.frame_id)

    def _request(self, connection: Connection, deadline_s: float) -> bool:
        """Wait for the next frame's time, sample the state and send it; False: nothing sent (yet)."""
        now_s = time.monotonic()
        if now_s < self._next_due_s:
            if self._next_due_s > deadline_s:
                self._closed.wait(max(deadline_s - now_s, 0.0))
                return False
            if self._closed.wait(self._next_due_s - now_s):
                return False
        try:
            q_rad, width_m, poses = self.state_provider()
        except Exception as exc:      # an arm that cannot be read leaves a gap, not a dead camera
            self.state_failures += 1
            log.debug("%s: the arm's state could not be read: %s", self.label, exc)
            self._closed.wait(max(min(deadline_s - time.monotonic(), self._period_s), 0.0))
            return False
        capture_time_s = time.monotonic()
        period_s = self._period_s
        # the next frame one period after this one was due (a steady rate), never in the past
        self._next_due_s = max(self._next_due_s + period_s, capture_time_s)
        if self._next_due_s - capture_time_s > period_s:
            self._next_due_s = capture_time_s + period_s
        q = np.asarray(q_rad, dtype=float).reshape(-1)
        message_poses = {str(name): (tuple(float(v) for v in position), tuple(float(v) for v in quaternion))
                         for name, (position, quaternion) in (poses or {}).items()}
        self._seq += 1
        connection.send(("render", self._seq, tuple(float(v) for v in q), float(width_m), message_poses))
        self._pending = (self._seq, capture_time_s, q, float(width_m))
        return True


def device_state_provider(device: Any) -> StateProvider:
    """``state_provider`` for a simulated arm, in this process (SimDevice) or its own
    (SimProcessDevice): its joint positions and gripper width, and the poses of its movable
    objects (fixed ones stand where the scene file puts them)."""
    movable = getattr(device, "movable_object_poses", None)
    if movable is None:
        from handteach.devices.sim_object_poses import SimObjectPoses

        readings = SimObjectPoses(device)

        def poses() -> ObjectPoses:
            return {name: (r.position_m, r.quaternion_xyzw) for name, r in readings.poses().items()}
    else:
        poses = movable

    def provide() -> tuple[FloatArray, float, ObjectPoses]:
        if not device.connected:
            raise CameraError("the simulated arm is not connected")
        state = device.state()
        return state.q_rad, float(state.gripper_width_m), poses()
    return provide


def sim_camera_source(device: Any, scene: Scene | None = None, camera_name: str | None = None,
                      **options: Any) -> SimCameraSource:
    """The workspace camera ``camera_name`` ("" or None: the scene's first) of a simulated arm's scene
    (by default the device's own); ``options`` go to :class:`SimCameraSource` (rate_hz,
    transport, jpeg_quality, ...). Raises CameraError for an arm that is not simulated, a scene
    without that camera or a camera on a link the arm does not have."""
    if not getattr(device, "simulated", False):
        raise CameraError(f"sim:{camera_name or 'CAMERA'} needs a simulated arm; this one is "
                          f"{type(device).__name__}: use a webcam, a video file or a ROS topic")
    scene = scene if scene is not None else getattr(device, "scene", None)
    if scene is None:
        raise CameraError("the simulated arm has no scene to take the camera from")
    return SimCameraSource(device.profile, scene, camera_name or "", device_state_provider(device), **options)
