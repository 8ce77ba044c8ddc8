"""The 3D view's renderer: pyqtgraph's GL items drawn into an offscreen framebuffer on a thread of its own.

Without a GPU every frame is rasterised by the CPU: 5–20 ms a frame on a 2-core machine,
more while the hand tracker keeps both cores busy. Drawn on the GUI thread, every frame was
a stall of the window. Here the GUI thread only records what should be drawn (``ViewState``,
replaced values, never mutated ones) and paints the finished image; this thread owns the GL
context and every GL item, and draws at most ``MAX_REDRAW_HZ`` frames a second, and only when
something changed.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field, replace

import numpy as np
import pyqtgraph as pg
import pyqtgraph.opengl as gl
from numpy.typing import NDArray
from OpenGL import GL
from pyqtgraph.opengl import shaders
from pyqtgraph.opengl.GLViewWidget import GLViewMixin
from PySide6 import QtCore, QtGui, QtOpenGL

from handteach.robot.meshes import LinkMesh, TriMesh, box_mesh, disc_mesh, sphere_mesh
from handteach.robot.scene import Scene, SceneObject
from handteach.thread_priority import RENDER_NICE, lower_this_threads_priority

FloatArray = NDArray[np.float64]

GHOST_RGBA = (0.3, 0.75, 1.0, 0.18)
GRASP_RGBA = (1.0, 0.85, 0.1, 0.9)
PATH_RGBA = (1.0, 0.55, 0.1, 1.0)
ADAPTED_PATH_RGBA = (0.1, 0.65, 0.25, 1.0)   # the path P takes adapted to where the objects are now
MARKER_RGBA = (0.9, 0.1, 0.1, 1.0)
GRID_RGBA = (90, 95, 110, 140)
BACKGROUND = (206, 211, 218)
# The view redraws at most this often, and only when something moved: an arm needs no more,
# and every frame costs the CPU where there is no GPU.
MAX_REDRAW_HZ = 30.0
# the PX100 is black: lift dark links off the floor so their shading stays readable
MIN_LINK_RGB = 0.2

# pyqtgraph's "shaded" lights from behind the camera's right shoulder with little ambient
# light, which leaves the black PX100 a silhouette; this one is a soft headlight.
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

# The ghost is drawn over everything, without depth test: where it nearly coincides with
# the arm, depth-tested translucent faces would flicker in stripes.
GHOST_GL_OPTIONS = {
    GL.GL_DEPTH_TEST: False,
    GL.GL_BLEND: True,
    GL.GL_CULL_FACE: False,
    "glBlendFunc": (GL.GL_SRC_ALPHA, GL.GL_ONE_MINUS_SRC_ALPHA),
}


def lit_shader() -> shaders.ShaderProgram:
    """A program of its own for each renderer: a compiled program belongs to the context it was made in."""
    global _shader_count
    _shader_count += 1
    return shaders.ShaderProgram(f"handteach_lit_{_shader_count}", [
        shaders.VertexShader(_LIT_VERTEX), shaders.FragmentShader(_LIT_FRAGMENT)])


def transform3d(T: FloatArray) -> pg.Transform3D:
    """A 4x4 homogeneous matrix (row-major numpy) as a pyqtgraph transform."""
    return pg.Transform3D(*np.asarray(T, dtype=float).reshape(-1).tolist())


def surface_format() -> QtGui.QSurfaceFormat:
    fmt = QtGui.QSurfaceFormat.defaultFormat()
    fmt.setDepthBufferSize(24)
    # no multisampling: with a software renderer 4x MSAA costs ~10 ms a frame
    fmt.setSamples(0)
    return fmt


@dataclass(frozen=True)
class Camera:
    """Where the view looks from (pyqtgraph's orbit camera)."""

    center_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    distance_m: float = 1.0
    elevation_deg: float = 30.0
    azimuth_deg: float = -40.0
    fov_deg: float = 60.0


@dataclass(frozen=True)
class ViewState:
    """Everything the view draws. The GUI thread replaces fields; the renderer reads a snapshot."""

    meshes: tuple[LinkMesh, ...] = ()
    arm_visible: bool = True
    link_poses: dict[str, FloatArray] = field(default_factory=dict)
    ghost_poses: dict[str, FloatArray] | None = None
    scene: Scene | None = None
    object_poses: dict[str, FloatArray] = field(default_factory=dict)
    path_points_m: FloatArray | None = None
    adapted_path_m: FloatArray | None = None
    marker_m: FloatArray | None = None
    grasp_pose: FloatArray | None = None
    grasp_radius_m: float = 0.012
    grid_size_m: float = 1.0
    grid_spacing_m: float = 0.05
    camera: Camera = Camera()
    size_px: tuple[int, int] = (0, 0)
    pixel_ratio: float = 1.0
    visible: bool = False             # a hidden view (a wizard page not shown) draws nothing


# Which parts of the scene a changed field rebuilds (a new arm also needs its poses again).
_DEPENDENTS = {"meshes": {"link_poses", "ghost_poses", "arm_visible"}, "scene": {"object_poses"},
               "grasp_radius_m": {"grasp_pose"}}


class SharedViewState:
    """The GUI's wishes and which fields changed since the renderer last looked, under a lock."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._state = ViewState()
        self._changed: set[str] = set()

    @property
    def state(self) -> ViewState:
        with self._lock:
            return self._state

    def update(self, **fields: object) -> None:
        with self._lock:
            self._state = replace(self._state, **fields)  # type: ignore[arg-type]
            self._changed.update(fields)

    def take(self) -> tuple[ViewState, set[str]]:
        with self._lock:
            changed, self._changed = self._changed, set()
            return self._state, changed


class _OffscreenView(GLViewMixin, QtCore.QObject):
    """pyqtgraph's view logic (camera, item tree) without a window: the renderer draws it into a framebuffer."""

    def __init__(self) -> None:
        self._size_px = (1, 1)
        super().__init__()

    def width(self) -> int:
        return self._size_px[0]

    def height(self) -> int:
        return self._size_px[1]

    def devicePixelRatioF(self) -> float:  # noqa: N802 (Qt's name)
        return 1.0

    def isValid(self) -> bool:  # noqa: N802 (Qt's name): items are added with the context current
        return True

    def update(self) -> None:
        """Items ask for a redraw on every change; the renderer draws when the state changed."""

    def context(self) -> QtGui.QOpenGLContext | None:
        return QtGui.QOpenGLContext.currentContext()

    def drawItemTree(self, item: object = None, useItemNames: bool = False) -> None:  # noqa: N802, N803 (pyqtgraph's names)
        """The scene's lit meshes drawn by ``_LitMeshItem.draw``; every other item (the grid, a
        path, a marker) the way pyqtgraph draws it."""
        if item is not None or useItemNames:
            super().drawItemTree(item, useItemNames=useItemNames)
            return
        projection, model_view = self.currentProjection(), self.currentModelView()
        stack = self._modelViewStack
        if self.default_vao.isCreated():
            self.default_vao.bind()     # as pyqtgraph's own tree walk does before its items
        mesh_drawn = False
        for top in sorted((i for i in self.items if i.parentItem() is None), key=_depth_value):
            if not top.visible():
                continue
            if type(top) is _LitMeshItem:
                top.draw(projection, model_view * top.transform())
                mesh_drawn = True
                continue
            if mesh_drawn:
                GL.glUseProgram(0)   # as pyqtgraph's own paint leaves it for the next item
                mesh_drawn = False
            stack.append(model_view * top.transform())
            try:
                super().drawItemTree(top)
            finally:
                stack.pop()
        if mesh_drawn:
            GL.glUseProgram(0)


def _depth_value(item: gl.GLGraphicsItem.GLGraphicsItem) -> float:
    return float(item.depthValue())


class _LitMeshItem(gl.GLMeshItem):
    """pyqtgraph's mesh item drawn with a fraction of its interpreter steps.

    Without a GPU the frames are drawn by the CPU, and pyqtgraph's item paint asks the driver
    for every attribute and uniform location, the context for its extensions and the shader for
    its uniforms on every frame, all holding the interpreter lock (~0.2 ms an item, a dozen
    items a frame, 25 frames a second): the window's thread waited for it. Here the locations
    are looked up once and the frame draws with the calls it needs. Same buffers, shader, GL
    options and pixels as ``GLMeshItem.paint``.
    """

    # program, a_position, a_normal, a_color, u_mvp, u_normal
    _locations: tuple[int, int, int, int, int, int] | None = None

    def draw(self, projection: QtGui.QMatrix4x4, model_view: QtGui.QMatrix4x4) -> None:
        if not self.opts["drawFaces"] or self.opts["drawEdges"]:
            self._paint_with_pyqtgraph(model_view)
            return
        self.setupGLState()
        dirty = self.parseMeshData()
        if dirty:
            self.upload_vertex_buffers(dirty)
        if self.vertexes is None or self.normals is None or self.colors is not None:
            self._paint_with_pyqtgraph(model_view)
            return
        locations = self._locations
        if locations is None:
            context = QtGui.QOpenGLContext.currentContext()
            program = self.shader().program(es2_compat=context.hasExtension(b"GL_ARB_ES2_compatibility"))
            locations = self._locations = (
                program, GL.glGetAttribLocation(program, "a_position"), GL.glGetAttribLocation(program, "a_normal"),
                GL.glGetAttribLocation(program, "a_color"), GL.glGetUniformLocation(program, "u_mvp"),
                GL.glGetUniformLocation(program, "u_normal"))
        program, a_position, a_normal, a_color, u_mvp, u_normal = locations
        GL.glUseProgram(program)
        GL.glUniformMatrix4fv(u_mvp, 1, False, np.array((projection * model_view).data(), dtype=np.float32))
        GL.glUniformMatrix3fv(u_normal, 1, False, np.array(model_view.normalMatrix().data(), dtype=np.float32))
        self.m_vbo_position.bind()
        GL.glVertexAttribPointer(a_position, 3, GL.GL_FLOAT, False, 0, None)
        self.m_vbo_normal.bind()
        GL.glVertexAttribPointer(a_normal, 3, GL.GL_FLOAT, False, 0, None)
        self.m_vbo_normal.release()
        GL.glEnableVertexAttribArray(a_position)
        GL.glEnableVertexAttribArray(a_normal)
        color = self.opts["color"]
        GL.glVertexAttrib4f(a_color, *(color.getRgbF() if isinstance(color, QtGui.QColor) else color))
        faces = self.faces
        if faces is None:
            GL.glDrawArrays(GL.GL_TRIANGLES, 0, int(np.prod(self.vertexes.shape[:-1])))
        else:
            self.m_ibo_faces.bind()
            GL.glDrawElements(GL.GL_TRIANGLES, faces.size, GL.GL_UNSIGNED_INT, None)
            self.m_ibo_faces.release()
        GL.glDisableVertexAttribArray(a_position)
        GL.glDisableVertexAttribArray(a_normal)

    def _paint_with_pyqtgraph(self, model_view: QtGui.QMatrix4x4) -> None:
        view = self.view()
        view._modelViewStack.append(model_view)
        try:
            self.paint()
        finally:
            view._modelViewStack.pop()


def _mesh_item(mesh: TriMesh, rgba: tuple[float, ...], shader: shaders.ShaderProgram,
               gl_options: object = "opaque") -> _LitMeshItem:
    return _LitMeshItem(vertexes=np.asarray(mesh.vertices_m, dtype=np.float32),
                         faces=np.asarray(mesh.faces, dtype=np.uint32), color=tuple(rgba), smooth=False,
                         shader=shader, glOptions=gl_options)


def _object_mesh(obj: SceneObject) -> TriMesh:
    if obj.role == "target":
        # a flat disc just above the table so the grid does not hide it
        lift = np.eye(4)
        lift[2, 3] = 0.001
        return disc_mesh(obj.size_m[0]).transformed(lift)
    return box_mesh(obj.size_m)


class RobotRenderer(QtCore.QObject):
    """Lives on the render thread: owns the GL context, the items and the framebuffer."""

    frame_ready = QtCore.Signal(QtGui.QImage)
    failed = QtCore.Signal(str)

    def __init__(self, shared: SharedViewState, surface: QtGui.QOffscreenSurface) -> None:
        super().__init__()
        self._shared = shared
        self._surface = surface
        self._context: QtGui.QOpenGLContext | None = None
        self._fbo: QtOpenGL.QOpenGLFramebufferObject | None = None
        self._view: _OffscreenView | None = None
        self._timer: QtCore.QTimer | None = None
        self._links: dict[str, gl.GLMeshItem] = {}
        self._ghost: dict[str, gl.GLMeshItem] = {}
        self._objects: dict[str, gl.GLMeshItem] = {}
        self._path_item: gl.GLLinePlotItem | None = None
        self._adapted_path_item: gl.GLLinePlotItem | None = None
        self._marker_item: gl.GLScatterPlotItem | None = None
        self._grasp_item: gl.GLMeshItem | None = None
        self._grid: gl.GLGridItem | None = None
        self._force_frame = True          # the first frame draws even if nothing changed yet
        self._pending: set[str] = set()
        self.frames_rendered = 0          # read from the GUI thread (a plain int)
        self.last_frame_ms = 0.0

    # -- thread entry and exit ---------------------------------------------------------------
    @QtCore.Slot()
    def start(self) -> None:
        lower_this_threads_priority(RENDER_NICE)   # before the context: its rasteriser threads inherit it
        context = QtGui.QOpenGLContext()
        context.setFormat(surface_format())
        share = QtGui.QOpenGLContext.globalShareContext()
        if share is not None:
            context.setShareContext(share)
        if not context.create() or not context.makeCurrent(self._surface):
            self.failed.emit("OpenGL is not available: the 3D view cannot draw")
            return
        self._context = context
        view = _OffscreenView()
        view.setBackgroundColor(BACKGROUND)
        self._view = view
        self._shader = lit_shader()
        grid = gl.GLGridItem()
        grid.setColor(GRID_RGBA)
        view.addItem(grid)
        self._grid = grid
        self._timer = QtCore.QTimer(self)
        self._timer.setTimerType(QtCore.Qt.TimerType.PreciseTimer)
        self._timer.setInterval(int(1000.0 / MAX_REDRAW_HZ))
        self._timer.timeout.connect(self._tick)
        self._timer.start()

    @QtCore.Slot()
    def _shutdown_in_thread(self) -> None:
        if self._timer is not None:
            self._timer.stop()
        if self._context is not None and self._context.makeCurrent(self._surface):
            if self._view is not None:
                self._view.clear()
            self._fbo = None          # deletes the framebuffer while its context is current
            self._context.doneCurrent()
        self._context = None

    # -- drawing -----------------------------------------------------------------------------
    @QtCore.Slot()
    def _tick(self) -> None:
        state, changed = self._shared.take()
        self._pending |= changed      # kept until a frame can be drawn (a hidden view draws none)
        if not self._pending and not self._force_frame:
            return
        width_px = int(round(state.size_px[0] * state.pixel_ratio))
        height_px = int(round(state.size_px[1] * state.pixel_ratio))
        if self._context is None or self._view is None or width_px < 2 or height_px < 2 or not state.visible:
            return
        changed, self._pending, self._force_frame = self._pending, set(), False
        started_s = time.perf_counter()
        self._context.makeCurrent(self._surface)
        self._apply(state, changed)
        if self._fbo is None or (self._fbo.width(), self._fbo.height()) != (width_px, height_px):
            self._fbo = QtOpenGL.QOpenGLFramebufferObject(
                width_px, height_px, QtOpenGL.QOpenGLFramebufferObject.Attachment.Depth)
        self._fbo.bind()
        self._view._size_px = (width_px, height_px)
        GL.glViewport(0, 0, width_px, height_px)
        self._view.paint(region=(0, 0, width_px, height_px), viewport=(0, 0, width_px, height_px))
        # Without a GPU the rasteriser draws the frame only now. toImage() would wait for it
        # holding the interpreter lock (every Python thread, the window's included, then waits
        # for the whole frame); glFinish through PyOpenGL waits with the lock released.
        GL.glFinish()
        image = self._fbo.toImage()
        self._fbo.release()
        image.setDevicePixelRatio(state.pixel_ratio)
        self.frames_rendered += 1
        self.last_frame_ms = (time.perf_counter() - started_s) * 1000.0
        self.frame_ready.emit(image)

    def _apply(self, state: ViewState, changed: set[str]) -> None:
        for name in list(changed):
            changed |= _DEPENDENTS.get(name, set())
        if "meshes" in changed:
            self._build_arm(state.meshes)
        if "scene" in changed:
            self._build_scene(state.scene)
        if "path_points_m" in changed:
            self._path_item = self._set_line(self._path_item, state.path_points_m, PATH_RGBA, 2.0)
        if "adapted_path_m" in changed:
            self._adapted_path_item = self._set_line(self._adapted_path_item, state.adapted_path_m,
                                                     ADAPTED_PATH_RGBA, 3.0)
        if "marker_m" in changed:
            self._set_marker(state.marker_m)
        if "grasp_radius_m" in changed and self._grasp_item is not None:
            self._remove(self._grasp_item)
            self._grasp_item = None
        if "link_poses" in changed:
            _move(self._links, state.link_poses)
        if "arm_visible" in changed:
            for item in self._links.values():
                item.setVisible(state.arm_visible)
        if "ghost_poses" in changed:
            self._set_ghost(state.ghost_poses)
        if "object_poses" in changed:
            _move(self._objects, state.object_poses)
        if "grasp_pose" in changed:
            self._set_grasp(state.grasp_pose, state.grasp_radius_m)
        if changed & {"grid_size_m", "grid_spacing_m"} and self._grid is not None:
            self._grid.setSize(state.grid_size_m, state.grid_size_m)
            self._grid.setSpacing(state.grid_spacing_m, state.grid_spacing_m)
        if "camera" in changed and self._view is not None:
            camera = state.camera
            self._view.opts.update(center=pg.Vector(*camera.center_m), distance=camera.distance_m,
                                   elevation=camera.elevation_deg, azimuth=camera.azimuth_deg, fov=camera.fov_deg)

    def _add(self, item: gl.GLGraphicsItem.GLGraphicsItem) -> None:
        assert self._view is not None
        self._view.addItem(item)

    def _remove(self, item: gl.GLGraphicsItem.GLGraphicsItem) -> None:
        if self._view is not None and item in self._view.items:
            self._view.removeItem(item)

    def _build_arm(self, meshes: tuple[LinkMesh, ...]) -> None:
        for item in (*self._links.values(), *self._ghost.values()):
            self._remove(item)
        self._links.clear()
        self._ghost.clear()
        for link_mesh in meshes:
            # pure white meshes (the Panda) would vanish against the background; tone them down
            rgba = tuple(min(max(c, MIN_LINK_RGB), 0.8) for c in link_mesh.rgba[:3]) + (1.0,)
            item = _mesh_item(link_mesh.mesh, rgba, self._shader)
            self._add(item)
            self._links[link_mesh.link] = item
            ghost = _mesh_item(link_mesh.mesh, GHOST_RGBA, self._shader, gl_options=GHOST_GL_OPTIONS)
            ghost.setDepthValue(10)   # after the opaque scene
            ghost.setVisible(False)
            self._add(ghost)
            self._ghost[link_mesh.link] = ghost

    def _build_scene(self, scene: Scene | None) -> None:
        for item in self._objects.values():
            self._remove(item)
        self._objects.clear()
        for obj in scene.objects if scene is not None else ():
            # opaque: overlapping translucent faces of flat markers draw as streaks
            item = _mesh_item(_object_mesh(obj), (*obj.color_rgba[:3], 1.0), self._shader)
            item.setTransform(transform3d(obj.pose()))
            self._add(item)
            self._objects[obj.name] = item

    def _set_ghost(self, poses: dict[str, FloatArray] | None) -> None:
        for name, item in self._ghost.items():
            if poses is None or name not in poses:
                item.setVisible(False)
                continue
            item.setTransform(transform3d(poses[name]))
            item.setVisible(True)

    def _set_line(self, item: gl.GLLinePlotItem | None, points_m: FloatArray | None,
                  rgba: tuple[float, ...], width: float) -> gl.GLLinePlotItem | None:
        """A path drawn anew (or removed: None, or fewer than two points); returns its item."""
        if item is not None:
            self._remove(item)
            item = None
        if points_m is not None and len(points_m) >= 2:
            item = gl.GLLinePlotItem(pos=np.asarray(points_m, dtype=np.float32), color=rgba,
                                     width=width, antialias=True, mode="line_strip")
            self._add(item)
        return item

    def _set_marker(self, position_m: FloatArray | None) -> None:
        if self._marker_item is not None:
            self._remove(self._marker_item)
            self._marker_item = None
        if position_m is not None:
            self._marker_item = gl.GLScatterPlotItem(pos=np.asarray(position_m, dtype=np.float32).reshape(1, 3),
                                                     color=MARKER_RGBA, size=14.0, pxMode=True)
            self._add(self._marker_item)

    def _set_grasp(self, T_grasp_to_base: FloatArray | None, radius_m: float) -> None:
        """The sphere is built once per radius and then moved or hidden (it follows a 30 Hz status)."""
        if T_grasp_to_base is None:
            if self._grasp_item is not None:
                self._grasp_item.setVisible(False)
            return
        if self._grasp_item is None:
            self._grasp_item = _mesh_item(sphere_mesh(radius_m), GRASP_RGBA, self._shader, gl_options="translucent")
            self._add(self._grasp_item)
        self._grasp_item.setTransform(transform3d(T_grasp_to_base))
        self._grasp_item.setVisible(True)


def _move(items: dict[str, gl.GLMeshItem], poses: dict[str, FloatArray]) -> None:
    for name, T in poses.items():
        item = items.get(name)
        if item is not None:
            item.setTransform(transform3d(T))
