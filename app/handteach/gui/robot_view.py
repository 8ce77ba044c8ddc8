"""3D view of the arm in its scene (pyqtgraph.opengl).

Link meshes are built once from the URDF; each frame only their transforms change
(``set_link_poses``). Scene objects, a translucent ghost of the commanded target, the
recommended grasp and the recorded path of a demonstration are optional overlays.
"""

from __future__ import annotations

import time

import numpy as np
import pyqtgraph as pg
import pyqtgraph.opengl as gl
from numpy.typing import NDArray
from OpenGL import GL
from pyqtgraph.opengl import shaders
from pyqtgraph.opengl.GLViewWidget import GLViewMixin
from PySide6 import QtCore, QtGui, QtOpenGL, QtWidgets

from handteach.robot.meshes import (
    VIEW_FACES_PER_LINK,
    LinkMesh,
    TriMesh,
    box_mesh,
    disc_mesh,
    load_link_meshes,
    sphere_mesh,
)
from handteach.robot.profile import RobotProfile
from handteach.robot.scene import Scene, SceneObject

FloatArray = NDArray[np.float64]

GHOST_RGBA = (0.3, 0.75, 1.0, 0.18)
GRASP_RGBA = (1.0, 0.85, 0.1, 0.9)
PATH_RGBA = (1.0, 0.55, 0.1, 1.0)
BACKGROUND = (206, 211, 218)
# No multisampling: with a software renderer (no GPU, Xvfb) 4x MSAA costs the GUI thread
# ~10 ms a frame; jagged edges are the cheaper price.
GL_SAMPLES = 0
# The view redraws at most this often, and only when something moved: every frame is drawn
# on the GUI thread (by the CPU where there is no GPU), and an arm needs no more.
MAX_REDRAW_HZ = 30.0
# the PX100 is black: lift dark links off the floor so their shading stays readable
MIN_LINK_RGB = 0.2


# pyqtgraph's "shaded" lights from behind the camera's right shoulder with little ambient
# light, which leaves the black PX100 a silhouette; this one is a soft headlight.
# A compiled program belongs to one GL context; each view makes its own (see lit_shader).
_LIT_VERTEX = """
        uniform mat4 u_mvp;
        uniform mat3 u_normal;
        attribute vec4 a_position;
        attribute vec3 a_normal;
        attribute vec4 a_color;
        varying vec4 v_color;
        varying vec3 v_normal;
        void main() {
            v_normal = normalize(u_normal * a_normal);
            v_color = a_color;
            gl_Position = u_mvp * a_position;
        }
"""
_LIT_FRAGMENT = """
        #ifdef GL_ES
        precision mediump float;
        #endif
        varying vec4 v_color;
        varying vec3 v_normal;
        void main() {
            float key = max(dot(v_normal, normalize(vec3(0.35, 0.6, 1.0))), 0.0);
            float fill = max(dot(v_normal, normalize(vec3(-0.6, -0.2, 0.4))), 0.0);
            vec3 rgb = v_color.rgb * (0.35 + 0.6 * key + 0.2 * fill);
            gl_FragColor = vec4(min(rgb, vec3(1.0)), v_color.a);
        }
"""
_shader_count = 0


def lit_shader() -> shaders.ShaderProgram:
    global _shader_count
    _shader_count += 1
    return shaders.ShaderProgram(f"handteach_lit_{_shader_count}", [
        shaders.VertexShader(_LIT_VERTEX), shaders.FragmentShader(_LIT_FRAGMENT)])


def transform3d(T: FloatArray) -> pg.Transform3D:
    """A 4x4 homogeneous matrix (row-major numpy) as a pyqtgraph transform."""
    return pg.Transform3D(*np.asarray(T, dtype=float).reshape(-1).tolist())


# The ghost is drawn over everything, without depth test: where it nearly coincides with
# the arm, depth-tested translucent faces would flicker in stripes.
GHOST_GL_OPTIONS = {
    GL.GL_DEPTH_TEST: False,
    GL.GL_BLEND: True,
    GL.GL_CULL_FACE: False,
    "glBlendFunc": (GL.GL_SRC_ALPHA, GL.GL_ONE_MINUS_SRC_ALPHA),
}


def _mesh_item(mesh: TriMesh, rgba: tuple[float, ...], shader: shaders.ShaderProgram,
               translucent: bool = False, gl_options: object = None) -> gl.GLMeshItem:
    item = gl.GLMeshItem(
        vertexes=np.asarray(mesh.vertices_m, dtype=np.float32),
        faces=np.asarray(mesh.faces, dtype=np.uint32),
        color=tuple(rgba),
        smooth=False,
        shader=shader,
        glOptions=gl_options or ("translucent" if translucent else "opaque"),
    )
    return item


class _GLWindow(GLViewMixin, QtOpenGL.QOpenGLWindow):
    """pyqtgraph's 3D view on a QOpenGLWindow of its own.

    A QOpenGLWidget makes Qt compose the whole main window through OpenGL on every repaint,
    which costs tens of milliseconds per frame with a software renderer; a native GL window
    in a container leaves the rest of the window raster-painted.
    """

    def __init__(self) -> None:
        super().__init__()
        surface = QtGui.QSurfaceFormat.defaultFormat()
        surface.setDepthBufferSize(24)   # a QOpenGLWindow has none unless asked
        surface.setSamples(GL_SAMPLES)
        self.setFormat(surface)
        # never take the keyboard: R/P/L/Space/Esc must reach the main window's shortcuts
        self.setFlag(QtCore.Qt.WindowType.WindowDoesNotAcceptFocus, True)
        # items call update() on every change (a link, the ghost, the grasp marker…); the
        # changes of one interval are drawn together in one frame
        self._redraw_pending = False
        self._redraw_timer = QtCore.QTimer(self)
        self._redraw_timer.setSingleShot(True)
        self._redraw_timer.setInterval(int(1000.0 / MAX_REDRAW_HZ))
        self._redraw_timer.timeout.connect(self._redraw_due)
        self._last_redraw_s = 0.0

    def update(self) -> None:  # type: ignore[override]
        """Ask for a redraw: now if the last one is an interval ago, else at the interval's end."""
        if not hasattr(self, "_redraw_timer"):   # called while the base classes set up
            super().update()
            return
        if self._redraw_pending:
            return
        wait_s = self._last_redraw_s + 1.0 / MAX_REDRAW_HZ - time.monotonic()
        if wait_s <= 0.0:
            self._redraw_due()
        else:
            self._redraw_pending = True
            self._redraw_timer.start(max(1, int(wait_s * 1000.0)))

    def _redraw_due(self) -> None:
        self._redraw_pending = False
        self._last_redraw_s = time.monotonic()
        super().update()

    def devicePixelRatioF(self) -> float:
        return float(self.devicePixelRatio())


class RobotView(QtWidgets.QWidget):
    """The arm's links moved by transforms, plus its scene and overlays."""

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.gl = _GLWindow()
        self.gl.setBackgroundColor(BACKGROUND)
        container = QtWidgets.QWidget.createWindowContainer(self.gl, self)
        container.setFocusPolicy(QtCore.Qt.FocusPolicy.NoFocus)
        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(container)
        self.setFocusPolicy(QtCore.Qt.FocusPolicy.ClickFocus)
        self.setMinimumSize(320, 240)
        self._shader = lit_shader()
        self._links: dict[str, gl.GLMeshItem] = {}
        self._last_poses: dict[str, FloatArray] = {}
        self._last_ghost_poses: dict[str, FloatArray] = {}
        self._last_object_poses: dict[str, FloatArray] = {}
        self._ghost: dict[str, gl.GLMeshItem] = {}
        self._objects: dict[str, gl.GLMeshItem] = {}
        self._profile: RobotProfile | None = None
        self._path_item: gl.GLLinePlotItem | None = None
        self._grasp_item: gl.GLMeshItem | None = None
        self._grasp_radius_m = 0.0
        self.frames_drawn = 0
        grid = gl.GLGridItem()
        grid.setSize(1.0, 1.0)
        grid.setSpacing(0.05, 0.05)
        grid.setColor((90, 95, 110, 140))
        self.addItem(grid)
        self._grid = grid
        self.reset_view()

    def addItem(self, item: gl.GLGraphicsItem.GLGraphicsItem) -> None:
        self.gl.addItem(item)

    def removeItem(self, item: gl.GLGraphicsItem.GLGraphicsItem) -> None:
        self.gl.removeItem(item)

    def set_arm_visible(self, visible: bool) -> None:
        for item in self._links.values():
            item.setVisible(visible)
        self.gl.update()

    # -- content ---------------------------------------------------------------------------
    def set_robot(self, profile: RobotProfile, meshes: list[LinkMesh] | None = None) -> None:
        """Build the link meshes (once per arm) and a hidden ghost copy."""
        for item in (*self._links.values(), *self._ghost.values()):
            self.removeItem(item)
        self._links.clear()
        self._ghost.clear()
        self._last_poses.clear()
        self._last_ghost_poses.clear()
        self._profile = profile
        if meshes is None:
            meshes = load_link_meshes(profile.urdf_path, profile.package_dir, VIEW_FACES_PER_LINK)
        for link_mesh in meshes:
            # pure white meshes (the Panda) would vanish against the background; tone them down
            rgba = tuple(min(max(c, MIN_LINK_RGB), 0.8) for c in link_mesh.rgba[:3]) + (1.0,)
            item = _mesh_item(link_mesh.mesh, rgba, self._shader)
            self.addItem(item)
            self._links[link_mesh.link] = item
            ghost = _mesh_item(link_mesh.mesh, GHOST_RGBA, self._shader, gl_options=GHOST_GL_OPTIONS)
            ghost.setDepthValue(10)   # after the opaque scene
            ghost.setVisible(False)
            self.addItem(ghost)
            self._ghost[link_mesh.link] = ghost
        self.reset_view()

    def set_scene(self, scene: Scene | None) -> None:
        for item in self._objects.values():
            self.removeItem(item)
        self._objects.clear()
        self._last_object_poses.clear()
        if scene is None:
            return
        for obj in scene.objects:
            # opaque: overlapping translucent faces of flat markers draw as streaks
            item = _mesh_item(self._object_mesh(obj), (*obj.color_rgba[:3], 1.0), self._shader)
            item.setTransform(transform3d(obj.pose()))
            self.addItem(item)
            self._objects[obj.name] = item

    @staticmethod
    def _object_mesh(obj: SceneObject) -> TriMesh:
        if obj.role == "target":
            # a flat disc just above the table so the grid does not hide it
            return disc_mesh(obj.size_m[0]).transformed(_translation((0.0, 0.0, 0.001)))
        return box_mesh(obj.size_m)

    @property
    def link_names(self) -> list[str]:
        return list(self._links)

    # -- per-frame updates -----------------------------------------------------------------
    def set_link_poses(self, poses: dict[str, FloatArray]) -> None:
        """Move every link by its T_link_to_base; a still arm costs no redraw."""
        changed = False
        for name, T in poses.items():
            item = self._links.get(name)
            if item is None:
                continue
            if _same_pose(self._last_poses.get(name), T):
                continue
            item.setTransform(transform3d(T))
            self._last_poses[name] = np.array(T, copy=True)
            changed = True
        if changed:
            self.frames_drawn += 1

    def set_object_poses(self, poses: dict[str, FloatArray]) -> None:
        """T_object_to_base of movable scene objects (the cube while it is carried)."""
        for name, T in poses.items():
            item = self._objects.get(name)
            if item is not None and not _same_pose(self._last_object_poses.get(name), T):
                item.setTransform(transform3d(T))
                self._last_object_poses[name] = np.array(T, copy=True)

    def set_ghost_poses(self, poses: dict[str, FloatArray] | None) -> None:
        """The commanded target as a translucent arm; None hides it."""
        for name, item in self._ghost.items():
            if poses is None or name not in poses:
                if item.visible():
                    item.setVisible(False)
                continue
            if not _same_pose(self._last_ghost_poses.get(name), poses[name]):
                item.setTransform(transform3d(poses[name]))
                self._last_ghost_poses[name] = np.array(poses[name], copy=True)
            if not item.visible():
                item.setVisible(True)

    def set_path(self, points_m: FloatArray | None) -> None:
        """The end-effector path of the selected demonstration, (n, 3) in the base frame."""
        if self._path_item is not None:
            self.removeItem(self._path_item)
            self._path_item = None
        if points_m is None or len(points_m) < 2:
            return
        self._path_item = gl.GLLinePlotItem(pos=np.asarray(points_m, dtype=np.float32), color=PATH_RGBA,
                                            width=2.0, antialias=True, mode="line_strip")
        self.addItem(self._path_item)

    def set_grasp(self, T_grasp_to_base: FloatArray | None, radius_m: float = 0.012) -> None:
        """Highlight the recommended grasp point; None hides it. The sphere is built once (per
        radius) and then only moved: this runs on every control status (30 Hz)."""
        if T_grasp_to_base is None:
            if self._grasp_item is not None and self._grasp_item.visible():
                self._grasp_item.setVisible(False)
            return
        if self._grasp_item is None or self._grasp_radius_m != radius_m:
            if self._grasp_item is not None:
                self.removeItem(self._grasp_item)
            self._grasp_item = _mesh_item(sphere_mesh(radius_m), GRASP_RGBA, self._shader, translucent=True)
            self._grasp_radius_m = radius_m
            self.addItem(self._grasp_item)
        self._grasp_item.setTransform(transform3d(T_grasp_to_base))
        if not self._grasp_item.visible():
            self._grasp_item.setVisible(True)

    # -- camera ----------------------------------------------------------------------------
    def reset_view(self) -> None:
        """Look at the workspace from the front-left, a little above the table."""
        reach, centre_height, distance = 0.35, 0.2, 2.0
        if self._profile is not None and self._profile.dof > 5:
            reach, centre_height, distance = 0.9, 0.45, 1.6   # a Panda-sized arm stands about 1 m tall
        self.gl.setCameraPosition(pos=QtGui.QVector3D(reach * 0.4, 0.0, reach * centre_height),
                                  distance=reach * distance, elevation=30, azimuth=-40)
        self._grid.setSize(reach * 3.0, reach * 3.0)
        self._grid.setSpacing(0.05 if reach < 0.5 else 0.1, 0.05 if reach < 0.5 else 0.1)

    def grab_image(self) -> QtGui.QImage:
        """The rendered view (QWidget.grab may leave GL areas black)."""
        return self.gl.grabFramebuffer()


def _same_pose(last: FloatArray | None, T: FloatArray) -> bool:
    """Moved by less than 10 µm / 10 µrad: not worth a frame."""
    return last is not None and bool(np.max(np.abs(last - T)) < 1e-5)


def _translation(xyz: tuple[float, float, float]) -> FloatArray:
    T = np.eye(4)
    T[:3, 3] = xyz
    return T
