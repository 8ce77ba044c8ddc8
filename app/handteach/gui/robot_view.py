"""3D view of the arm in its scene.

Link meshes are built once from the URDF; each frame only their transforms change
(``set_link_poses``). Scene objects, a translucent ghost of the commanded target, the
recommended grasp and the recorded path of a demonstration are optional overlays.

The GUI thread only records what to draw and paints finished images: the drawing itself
runs on the view's render thread (``robot_render``), because without a GPU a frame costs
the CPU several milliseconds, and the window must not stall for them.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from pyqtgraph.opengl.GLViewWidget import GLViewMixin
from PySide6 import QtCore, QtGui, QtWidgets

from handteach.gui.robot_render import (
    ADAPTED_PATH_RGBA,
    BACKGROUND,
    GHOST_RGBA,
    GRASP_RGBA,
    MAX_REDRAW_HZ,
    PATH_RGBA,
    Camera,
    RobotRenderer,
    SharedViewState,
    surface_format,
)
from handteach.gui.worker_thread import end_worker_thread
from handteach.robot.meshes import VIEW_FACES_PER_LINK, LinkMesh, load_link_meshes
from handteach.robot.profile import RobotProfile
from handteach.robot.scene import Scene

__all__ = ["ADAPTED_PATH_RGBA", "GHOST_RGBA", "GRASP_RGBA", "MAX_REDRAW_HZ", "PATH_RGBA", "RobotView"]

FloatArray = NDArray[np.float64]


class _CameraRig(GLViewMixin, QtCore.QObject):
    """pyqtgraph's orbit camera and its mouse handling, on the GUI thread; the renderer gets copies."""

    def __init__(self, view: RobotView) -> None:
        self._owner: RobotView | None = None
        super().__init__()
        self._owner = view

    def width(self) -> int:
        return max(self._owner.width(), 1) if self._owner is not None else 1

    def height(self) -> int:
        return max(self._owner.height(), 1) if self._owner is not None else 1

    def devicePixelRatioF(self) -> float:  # noqa: N802 (Qt's name)
        return self._owner.devicePixelRatioF() if self._owner is not None else 1.0

    def update(self) -> None:
        if self._owner is not None:
            self._owner._camera_moved()

    def camera(self) -> Camera:
        centre = self.opts["center"]
        return Camera((centre.x(), centre.y(), centre.z()), float(self.opts["distance"]),
                      float(self.opts["elevation"]), float(self.opts["azimuth"]), float(self.opts["fov"]))


class RobotView(QtWidgets.QWidget):
    """The arm's links moved by transforms, plus its scene and overlays."""

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.setFocusPolicy(QtCore.Qt.FocusPolicy.ClickFocus)
        self.setAttribute(QtCore.Qt.WidgetAttribute.WA_OpaquePaintEvent)
        self.setMinimumSize(320, 240)
        self._shared = SharedViewState()
        self._image: QtGui.QImage | None = None
        self._profile: RobotProfile | None = None
        self._link_names: list[str] = []
        self._last_poses: dict[str, FloatArray] = {}
        self._last_ghost_poses: dict[str, FloatArray] | None = None
        self._last_object_poses: dict[str, FloatArray] = {}
        self._grasp_shown = False
        self.path_points_m: FloatArray | None = None
        self.adapted_path_m: FloatArray | None = None
        self.marker: object = None
        self.error = ""
        self.frames_drawn = 0          # link-pose changes: what the arm did
        self.frames_shown = 0          # rendered images painted
        self.camera = _CameraRig(self)
        # Qt wants offscreen surfaces made on the GUI thread; the render thread draws on it
        self._surface = QtGui.QOffscreenSurface()
        self._surface.setFormat(surface_format())
        self._surface.create()
        self._thread = QtCore.QThread()
        self._thread.setObjectName("robot-view-render")
        self.renderer = RobotRenderer(self._shared, self._surface)
        self.renderer.moveToThread(self._thread)
        self._thread.started.connect(self.renderer.start)
        self.renderer.frame_ready.connect(self._on_frame)
        self.renderer.failed.connect(self._on_failed)
        self._thread.start()
        self._closed = False
        # a view deleted without shutdown() (its window destroyed) still ends its thread:
        # a QThread destroyed while running aborts the process
        thread, renderer = self._thread, self.renderer
        self.destroyed.connect(lambda *_: end_worker_thread(renderer, thread, 3000))
        self.reset_view()

    # -- content ---------------------------------------------------------------------------
    def set_robot(self, profile: RobotProfile, meshes: list[LinkMesh] | None = None) -> None:
        """Build the link meshes (once per arm) and a hidden ghost copy."""
        self._profile = profile
        if meshes is None:
            meshes = load_link_meshes(profile.urdf_path, profile.package_dir, VIEW_FACES_PER_LINK)
        self._link_names = [m.link for m in meshes]
        self._last_poses = {}
        self._last_ghost_poses = None
        self._shared.update(meshes=tuple(meshes), link_poses={}, ghost_poses=None)
        self.reset_view()

    def set_scene(self, scene: Scene | None) -> None:
        self._last_object_poses = {}
        self._shared.update(scene=scene, object_poses={})

    def set_arm_visible(self, visible: bool) -> None:
        self._shared.update(arm_visible=bool(visible))

    @property
    def link_names(self) -> list[str]:
        return list(self._link_names)

    # -- per-frame updates -----------------------------------------------------------------
    def set_link_poses(self, poses: dict[str, FloatArray]) -> None:
        """Move every link by its T_link_to_base; a still arm costs no redraw."""
        known = {name: T for name, T in poses.items() if name in self._link_names}
        if not known or all(_same_pose(self._last_poses.get(name), T) for name, T in known.items()):
            return
        self._last_poses = {**self._last_poses, **{name: np.array(T, copy=True) for name, T in known.items()}}
        self._shared.update(link_poses=self._last_poses)
        self.frames_drawn += 1

    def set_object_poses(self, poses: dict[str, FloatArray]) -> None:
        """T_object_to_base of movable scene objects (the cube while it is carried)."""
        if not poses or all(_same_pose(self._last_object_poses.get(name), T) for name, T in poses.items()):
            return
        self._last_object_poses = {**self._last_object_poses,
                                   **{name: np.array(T, copy=True) for name, T in poses.items()}}
        self._shared.update(object_poses=self._last_object_poses)

    def set_ghost_poses(self, poses: dict[str, FloatArray] | None) -> None:
        """The commanded target as a translucent arm; None hides it."""
        last = self._last_ghost_poses
        if poses is None:
            if last is not None:
                self._last_ghost_poses = None
                self._shared.update(ghost_poses=None)
            return
        if last is not None and poses.keys() == last.keys() \
                and all(_same_pose(last[name], T) for name, T in poses.items()):
            return
        self._last_ghost_poses = {name: np.array(T, copy=True) for name, T in poses.items()}
        self._shared.update(ghost_poses=self._last_ghost_poses)

    @property
    def ghost_shown(self) -> bool:
        return self._last_ghost_poses is not None

    def set_path(self, points_m: FloatArray | None) -> None:
        """The end-effector path of the selected demonstration, (n, 3) in the base frame."""
        points = None if points_m is None or len(points_m) < 2 else np.array(points_m, dtype=float)
        self.path_points_m = points
        self._shared.update(path_points_m=points)

    def set_adapted_path(self, points_m: FloatArray | None) -> None:
        """The path P takes adapted to where the objects are now, (n, 3) in the base frame; None hides it."""
        points = None if points_m is None or len(points_m) < 2 else np.array(points_m, dtype=float)
        self.adapted_path_m = points
        self._shared.update(adapted_path_m=points)

    def set_marker(self, marker: object) -> None:
        """Mark a point of the path (a step the preflight refused): (position [m], text), or None."""
        self.marker = marker
        position = None
        if marker is not None:
            position = np.asarray(marker[0] if isinstance(marker, tuple) else marker, dtype=float).reshape(3)
        self._shared.update(marker_m=position)

    def set_grasp(self, T_grasp_to_base: FloatArray | None, radius_m: float = 0.012) -> None:
        """Highlight the recommended grasp point; None hides it (this runs on every 30 Hz status)."""
        if T_grasp_to_base is None:
            if self._grasp_shown:
                self._grasp_shown = False
                self._shared.update(grasp_pose=None)
            return
        state = self._shared.state
        if state.grasp_radius_m != radius_m:
            self._shared.update(grasp_radius_m=float(radius_m))
        if self._grasp_shown and state.grasp_pose is not None and _same_pose(state.grasp_pose, T_grasp_to_base):
            return
        self._grasp_shown = True
        self._shared.update(grasp_pose=np.array(T_grasp_to_base, dtype=float, copy=True))

    # -- camera ----------------------------------------------------------------------------
    def reset_view(self) -> None:
        """Look at the workspace from the front-left, a little above the table."""
        reach, centre_height, distance = 0.35, 0.2, 2.0
        if self._profile is not None and self._profile.dof > 5:
            reach, centre_height, distance = 0.9, 0.45, 1.6   # a Panda-sized arm stands about 1 m tall
        self.camera.setCameraPosition(pos=QtGui.QVector3D(reach * 0.4, 0.0, reach * centre_height),
                                      distance=reach * distance, elevation=30, azimuth=-40)
        spacing = 0.05 if reach < 0.5 else 0.1
        self._shared.update(grid_size_m=reach * 3.0, grid_spacing_m=spacing)

    def _camera_moved(self) -> None:
        if hasattr(self, "_shared"):
            self._shared.update(camera=self.camera.camera())

    def mousePressEvent(self, event: QtGui.QMouseEvent) -> None:  # noqa: N802 (Qt's name)
        self.camera.mousePressEvent(event)

    def mouseMoveEvent(self, event: QtGui.QMouseEvent) -> None:  # noqa: N802 (Qt's name)
        self.camera.mouseMoveEvent(event)

    def mouseReleaseEvent(self, event: QtGui.QMouseEvent) -> None:  # noqa: N802 (Qt's name)
        self.camera.mouseReleaseEvent(event)

    def wheelEvent(self, event: QtGui.QWheelEvent) -> None:  # noqa: N802 (Qt's name)
        self.camera.wheelEvent(event)

    # -- the rendered image ----------------------------------------------------------------
    def resizeEvent(self, event: QtGui.QResizeEvent) -> None:  # noqa: N802 (Qt's name)
        super().resizeEvent(event)
        self._shared.update(size_px=(self.width(), self.height()), pixel_ratio=float(self.devicePixelRatioF()))

    def showEvent(self, event: QtGui.QShowEvent) -> None:  # noqa: N802 (Qt's name)
        super().showEvent(event)
        self._shared.update(visible=True, size_px=(self.width(), self.height()),
                            pixel_ratio=float(self.devicePixelRatioF()))

    def hideEvent(self, event: QtGui.QHideEvent) -> None:  # noqa: N802 (Qt's name)
        super().hideEvent(event)
        self._shared.update(visible=False)

    @QtCore.Slot(QtGui.QImage)
    def _on_frame(self, image: QtGui.QImage) -> None:
        self._image = image
        self.frames_shown += 1
        self.update()

    @QtCore.Slot(str)
    def _on_failed(self, message: str) -> None:
        self.error = message
        self.update()

    def paintEvent(self, event: QtGui.QPaintEvent) -> None:  # noqa: N802 (Qt's name)
        painter = QtGui.QPainter(self)
        image = self._image
        if image is None:
            painter.fillRect(self.rect(), QtGui.QColor(*BACKGROUND))
            if self.error:
                painter.drawText(self.rect(), int(QtCore.Qt.AlignmentFlag.AlignCenter), self.error)
        elif image.deviceIndependentSize().toSize() == self.size():
            painter.drawImage(0, 0, image)    # the usual case: a copy, no scaling
        else:
            painter.fillRect(self.rect(), QtGui.QColor(*BACKGROUND))
            painter.drawImage(QtCore.QRectF(self.rect()), image)   # while a resize is being drawn
        painter.end()

    def grab_image(self) -> QtGui.QImage:
        """The latest rendered view."""
        if self._image is None:
            blank = QtGui.QImage(self.size(), QtGui.QImage.Format.Format_RGB32)
            blank.fill(QtGui.QColor(*BACKGROUND))
            return blank
        return self._image.copy()

    # -- end -------------------------------------------------------------------------------
    def shutdown(self) -> None:
        """Release the GL context and end the render thread (idempotent)."""
        if self._closed:
            return
        self._closed = True
        end_worker_thread(self.renderer, self._thread, 3000)
        self._surface.destroy()

    def closeEvent(self, event: QtGui.QCloseEvent) -> None:  # noqa: N802 (Qt's name)
        self.shutdown()
        super().closeEvent(event)


def _same_pose(last: FloatArray | None, T: FloatArray) -> bool:
    """Moved by less than 10 µm / 10 µrad: not worth a frame."""
    return last is not None and bool(np.max(np.abs(last - T)) < 1e-5)
