"""The simulated workspace camera's renderer: the arm, the objects and the table, offscreen with OpenGL.

PyBullet's own camera (TinyRenderer) takes ~80 ms a 640x480 frame on a 2-core machine; this
draws the URDF's visual meshes (simplified, see ``DEFAULT_FACES_PER_LINK``), the scene's
boxes, target discs and table top with their textures through a headless OpenGL context
(moderngl on EGL; without a GPU Mesa's llvmpipe rasterises on the CPU) in well under a frame
of a 30 Hz camera. Nothing is simulated here: the links are placed by the app's kinematics
from joint positions and a gripper width, the objects from their poses.

The image is exactly the pinhole model of :mod:`handteach.robot.scene_camera` (the projection
matrix is made from K, pixel centres where OpenCV has them), so what a detector finds in it
can be checked against the scene's geometry to a fraction of a pixel. Lighting is a fixed
key light and a fill light, Lambertian, no shadows.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from handteach.robot.kinematics import LinkKinematics
from handteach.robot.meshes import TriMesh, box_mesh, load_link_meshes
from handteach.robot.profile import RobotProfile
from handteach.robot.scene import Scene, SceneObject
from handteach.robot.scene_camera import SceneCamera, check_camera_links
from handteach.robot.textures import Decal

FloatArray = NDArray[np.float64]
BGRImage = NDArray[np.uint8]
ObjectPoses = dict[str, tuple[Any, Any]]     # name -> (position [m], quaternion xyzw), in the base frame

# Triangles a link keeps: the Panda's visual meshes have 7000-22000 a link (103 000 in all);
# at 2500 a link (~17 000 in all), shaded smoothly, its outline at 640x480 differs from the
# full meshes' by about 500 pixels, and a software rasteriser draws it in a fraction of the time.
DEFAULT_FACES_PER_LINK = 2500
# llvmpipe's rasteriser threads: one, so a camera never takes both cores of a small machine
DEFAULT_RASTER_THREADS = 1
NEAR_M = 0.01
FAR_M = 20.0
BACKGROUND_RGB = (0.80, 0.83, 0.87)
# the PX100 is black and the Panda white: keep both readable under the lights
MIN_LINK_RGB = 0.12
MAX_LINK_RGB = 0.85
CREASE_DEG = 40.0             # faces meeting at more than this keep a sharp edge
TARGET_LIFT_M = 0.0005         # the simulator's target disc is 1 mm thick, centred on the table top

_VERTEX = """
#version 330
uniform mat4 u_view_projection;
uniform mat4 u_model;
in vec3 in_position;
in vec3 in_normal;
in vec2 in_uv;
out vec3 v_normal;
out vec2 v_uv;
void main() {
    v_normal = mat3(u_model) * in_normal;
    v_uv = in_uv;
    gl_Position = u_view_projection * u_model * vec4(in_position, 1.0);
}
"""
# writes B, G, R into the first three channels: the framebuffer reads back as OpenCV's BGR
_FRAGMENT = """
#version 330
uniform vec4 u_color;
uniform bool u_textured;
uniform sampler2D u_texture;
in vec3 v_normal;
in vec2 v_uv;
out vec4 f_color;
void main() {
    vec3 n = normalize(v_normal);
    float key = abs(dot(n, normalize(vec3(0.4, 0.3, 1.0))));
    float fill = max(dot(n, normalize(vec3(-0.5, -0.6, 0.3))), 0.0);
    vec3 albedo = u_textured ? texture(u_texture, v_uv).rgb : u_color.rgb;
    vec3 rgb = min(albedo * (0.35 + 0.6 * key + 0.15 * fill), vec3(1.0));
    f_color = vec4(rgb.b, rgb.g, rgb.r, 1.0);
}
"""


def limit_raster_threads(threads: int = DEFAULT_RASTER_THREADS) -> None:
    """Tell Mesa's llvmpipe how many rasteriser threads to start (before the first context;
    a value already in the environment wins)."""
    os.environ.setdefault("LP_NUM_THREADS", str(int(threads)))


def quaternion_matrix(quaternion_xyzw: Any) -> FloatArray:
    x, y, z, w = (float(v) for v in quaternion_xyzw)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if n < 1e-12:
        return np.eye(3)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def pose_matrix(position_m: Any, quaternion_xyzw: Any) -> FloatArray:
    T = np.eye(4)
    T[:3, :3] = quaternion_matrix(quaternion_xyzw)
    T[:3, 3] = np.asarray(position_m, dtype=float)
    return T


def projection_from_K(K: FloatArray, width_px: int, height_px: int, near_m: float = NEAR_M,
                      far_m: float = FAR_M) -> FloatArray:
    """The OpenGL clip matrix of the optical frame (x right, y down, z forward) for intrinsics K,
    with rows read back from the top: pixel (u, v) of OpenCV's is framebuffer row v, column u."""
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    W, H = float(width_px), float(height_px)
    # clip = P · p_optical, w = z; window x = u + 1/2 and window y = v + 1/2 (pixel centres)
    return np.array([
        [2 * fx / W, 0.0, (2 * cx + 1) / W - 1.0, 0.0],
        [0.0, 2 * fy / H, (2 * cy + 1) / H - 1.0, 0.0],
        [0.0, 0.0, (far_m + near_m) / (far_m - near_m), -2 * far_m * near_m / (far_m - near_m)],
        [0.0, 0.0, 1.0, 0.0],
    ])


def _shaded_vertices(mesh: TriMesh, crease_deg: float = CREASE_DEG) -> NDArray[np.float32]:
    """(3 m, 8) float32 rows position, normal, uv, each triangle with its own three vertices.

    A corner takes the mean normal of the faces around its vertex (area-weighted), so a
    simplified curved link shades smoothly, unless that mean is more than ``crease_deg`` off
    its own face's normal: there (a box's edge, a cylinder's rim) the face's own normal."""
    faces = np.asarray(mesh.faces, dtype=np.int64)
    v = np.asarray(mesh.vertices_m, dtype=float)[faces.reshape(-1)].reshape(-1, 3, 3)
    area_normal = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    length = np.linalg.norm(area_normal, axis=1, keepdims=True)
    face_normal = np.where(length > 1e-15, area_normal / np.maximum(length, 1e-15), np.array([0.0, 0.0, 1.0]))
    vertex_normal = np.zeros((len(mesh.vertices_m), 3))
    np.add.at(vertex_normal, faces.reshape(-1), np.repeat(area_normal, 3, axis=0))
    vertex_normal /= np.maximum(np.linalg.norm(vertex_normal, axis=1, keepdims=True), 1e-15)
    corner = vertex_normal[faces]                                         # (m, 3, 3)
    smooth = np.einsum("mcj,mj->mc", corner, face_normal) > math.cos(math.radians(crease_deg))
    normal = np.where(smooth[:, :, None], corner, face_normal[:, None, :])
    rows = np.zeros((len(v), 3, 8), dtype=np.float32)
    rows[:, :, :3] = v
    rows[:, :, 3:6] = normal
    return rows.reshape(-1, 8)


def _quad_vertices(width_m: float, height_m: float) -> NDArray[np.float32]:
    """A rectangle in its own xy plane, normal +z, centred; uv (0, 0) at the image's top-left."""
    w, h = width_m / 2.0, height_m / 2.0
    corners = [(-w, h, 0.0, 0.0), (w, h, 1.0, 0.0), (w, -h, 1.0, 1.0), (-w, -h, 0.0, 1.0)]
    rows = [(x, y, 0.0, 0.0, 0.0, 1.0, u, t) for (x, y, u, t) in (corners[i] for i in (0, 3, 2, 0, 2, 1))]
    return np.array(rows, dtype=np.float32)


def _disc_vertices(radius_m: float, segments: int = 48) -> NDArray[np.float32]:
    angles = np.linspace(0.0, 2 * np.pi, segments + 1)
    rows = []
    for a, b in zip(angles[:-1], angles[1:], strict=True):
        for x, y in ((0.0, 0.0), (radius_m * math.cos(a), radius_m * math.sin(a)),
                     (radius_m * math.cos(b), radius_m * math.sin(b))):
            rows.append((x, y, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0))
    return np.array(rows, dtype=np.float32)


@dataclass
class _Drawable:
    vao: Any
    color: tuple[float, float, float, float]
    texture: Any = None
    offset: tuple[float, float] = (0.0, 0.0)     # glPolygonOffset: the table behind, decals in front


class SimSceneRenderer:
    """Draws one arm in one scene from the scene's cameras. One thread uses it (it owns a GL context)."""

    def __init__(self, profile: RobotProfile, scene: Scene, max_faces_per_link: int | None = DEFAULT_FACES_PER_LINK,
                 raster_threads: int = DEFAULT_RASTER_THREADS) -> None:
        limit_raster_threads(raster_threads)
        import moderngl

        self.profile = profile
        self.scene = scene
        self.kinematics = LinkKinematics(profile)
        check_camera_links(scene.cameras, self.kinematics.link_names, profile.name, scene.file_name)
        try:
            # (moderngl's stub types each keyword setting as a dict)
            self.ctx = moderngl.create_standalone_context(backend="egl")  # type: ignore[arg-type]
        except Exception as egl_error:   # no EGL: a desktop's GLX context, if there is a display
            try:
                self.ctx = moderngl.create_standalone_context()
            except Exception:
                raise RuntimeError(f"no OpenGL context for the simulated camera (EGL: {egl_error})") from None
        self.gl_renderer = str(self.ctx.info.get("GL_RENDERER", "?"))
        self._program = self.ctx.program(vertex_shader=_VERTEX, fragment_shader=_FRAGMENT)
        # moderngl types a member as any of uniform, block, attribute or varying: these are uniforms
        self._uniforms: dict[str, Any] = {name: self._program[name] for name in (
            "u_view_projection", "u_model", "u_color", "u_textured", "u_texture")}
        self._uniforms["u_texture"].value = 0
        self._links: dict[str, _Drawable] = {}
        self.triangles = 0
        for link_mesh in load_link_meshes(profile.urdf_path, profile.package_dir, max_faces_per_link):
            r, g, b = (min(max(c, MIN_LINK_RGB), MAX_LINK_RGB) for c in link_mesh.rgba[:3])
            self._links[link_mesh.link] = _Drawable(self._vao(_shaded_vertices(link_mesh.mesh)), (r, g, b, 1.0))
            self.triangles += len(link_mesh.mesh.faces)
        self._objects: dict[str, tuple[_Drawable, list[tuple[_Drawable, FloatArray]]]] = {}
        for obj in scene.objects:
            self._objects[obj.name] = (self._object_drawable(obj),
                                       [(self._decal_drawable(d), d.T_decal_to_parent) for d in obj.textures])
        table = scene.table
        self._table = _Drawable(self._vao(_quad_vertices(*table.size_m)), table.color_rgba, offset=(1.0, 1.0))
        self._T_table = np.eye(4)
        self._T_table[:2, 3] = table.center_m
        self._table_decals = [(self._decal_drawable(d), d.T_decal_to_parent) for d in table.textures]
        self._framebuffers: dict[tuple[int, int], Any] = {}
        self._planes: dict[str, _Drawable] = {}

    # -- building ---------------------------------------------------------------------------------
    def _vao(self, rows: NDArray[np.float32]) -> Any:
        buffer = self.ctx.buffer(np.ascontiguousarray(rows, dtype=np.float32).tobytes())
        return self.ctx.vertex_array(self._program, [(buffer, "3f 3f 2f", "in_position", "in_normal", "in_uv")])

    def _object_drawable(self, obj: SceneObject) -> _Drawable:
        rgba = (*obj.color_rgba[:3], 1.0)   # opaque, as the 3D view draws them
        if obj.role == "target":
            return _Drawable(self._vao(_disc_vertices(obj.size_m[0])), rgba)
        return _Drawable(self._vao(_shaded_vertices(box_mesh(obj.size_m))), rgba)

    def _decal_drawable(self, decal: Decal) -> _Drawable:
        return self._textured_quad(decal.image_rgba(), decal.width_m, decal.height_m)

    def _textured_quad(self, image: NDArray[np.uint8], width_m: float, height_m: float) -> _Drawable:
        import moderngl

        if image.ndim == 2:
            image = np.dstack([image, image, image, np.full_like(image, 255)])
        elif image.shape[2] == 3:
            image = np.dstack([image, np.full(image.shape[:2], 255, dtype=np.uint8)])
        texture = self.ctx.texture((image.shape[1], image.shape[0]), 4, np.ascontiguousarray(image).tobytes())
        texture.build_mipmaps()
        texture.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
        texture.anisotropy = 8.0
        texture.repeat_x = texture.repeat_y = False
        return _Drawable(self._vao(_quad_vertices(width_m, height_m)), (1.0, 1.0, 1.0, 1.0),
                         texture=texture, offset=(-1.0, -1.0))

    def add_plane(self, name: str, image: NDArray[np.uint8], width_m: float, height_m: float) -> None:
        """A flat picture that is no part of the scene (a calibration board in someone's hands,
        lying on the table): ``image`` (grey, RGB or RGBA, rows from the top) covers exactly
        ``width_m`` x ``height_m`` centred on its frame (x right, y up, z out of the picture, as
        a texture's). Drawn only where ``render`` is given its pose (``plane_poses``)."""
        if name in self._planes:
            self._planes[name].vao.release()
            self._planes[name].texture.release()
        self._planes[name] = self._textured_quad(np.ascontiguousarray(image, dtype=np.uint8), width_m, height_m)

    def _framebuffer(self, width_px: int, height_px: int) -> Any:
        key = (width_px, height_px)
        if key not in self._framebuffers:
            self._framebuffers[key] = self.ctx.framebuffer(
                color_attachments=[self.ctx.renderbuffer(key, 4)], depth_attachment=self.ctx.depth_renderbuffer(key))
        return self._framebuffers[key]

    # -- drawing ----------------------------------------------------------------------------------
    def object_pose(self, obj: SceneObject, poses: ObjectPoses | None) -> FloatArray:
        """T_object_to_base: its pose from ``poses``, else where the scene file puts it (a target
        disc is drawn at the top of the simulator's 1 mm disc)."""
        pose = (poses or {}).get(obj.name)
        T = obj.pose() if pose is None else pose_matrix(*pose)
        if obj.role == "target":
            T = T.copy()
            T[:3, 3] += T[:3, 2] * TARGET_LIFT_M
        return T

    def camera_to_base(self, camera: SceneCamera, q_rad: FloatArray, gripper_width_m: float) -> FloatArray:
        if not camera.link:
            return camera.T_camera_to_base()
        return self.kinematics.link_pose(q_rad, gripper_width_m, camera.link) @ camera.T_camera_to_parent

    def render(self, camera: SceneCamera | str, q_rad: FloatArray, gripper_width_m: float,
               object_poses: ObjectPoses | None = None, out: NDArray[np.uint8] | None = None,
               plane_poses: dict[str, FloatArray] | None = None) -> BGRImage:
        """The camera's (h, w, 3) BGR image of the arm at ``q_rad`` with the gripper at
        ``gripper_width_m`` and the objects at ``object_poses`` (missing ones where the scene
        file puts them); ``out`` is filled if given (any writable buffer of h·w·3 bytes);
        ``plane_poses``: T_plane_to_base of pictures added with :meth:`add_plane`."""
        import moderngl

        if isinstance(camera, str):
            camera = self.scene.camera(camera)
        link_poses = self.kinematics.link_poses(np.asarray(q_rad, dtype=float), float(gripper_width_m))
        T_camera_to_base = (camera.T_camera_to_base() if not camera.link
                            else link_poses[camera.link] @ camera.T_camera_to_parent)
        T_base_to_camera = np.linalg.inv(T_camera_to_base)
        view_projection = projection_from_K(camera.K(), camera.width_px, camera.height_px) @ T_base_to_camera
        fbo = self._framebuffer(camera.width_px, camera.height_px)
        fbo.use()
        fbo.clear(*BACKGROUND_RGB[::-1], 1.0, depth=1.0)    # BGR, as the shader writes
        ctx = self.ctx
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.disable(moderngl.CULL_FACE)
        self._uniforms["u_view_projection"].write(view_projection.T.astype(np.float32).tobytes())
        self._draw(self._table, self._T_table)
        for decal, T_decal in self._table_decals:
            self._draw(decal, T_decal)
        for name, drawable in self._links.items():
            T_link = link_poses.get(name)
            if T_link is not None:
                self._draw(drawable, T_link)
        for obj in self.scene.objects:
            body, decals = self._objects[obj.name]
            T_object = self.object_pose(obj, object_poses)
            self._draw(body, T_object)
            for decal, T_decal in decals:
                self._draw(decal, T_object @ T_decal)
        for name, T_plane in (plane_poses or {}).items():
            self._draw(self._planes[name], np.asarray(T_plane, dtype=float))
        ctx.polygon_offset = (0.0, 0.0)
        shape = (camera.height_px, camera.width_px, 3)
        if out is None:
            out = np.empty(shape, dtype=np.uint8)
        fbo.read_into(out, components=3, alignment=1)
        return np.asarray(out, dtype=np.uint8).reshape(shape)

    def _draw(self, drawable: _Drawable, T_model: FloatArray) -> None:
        self.ctx.polygon_offset = drawable.offset
        self._uniforms["u_model"].write(np.asarray(T_model, dtype=np.float32).T.tobytes())
        self._uniforms["u_color"].value = drawable.color
        textured = drawable.texture is not None
        self._uniforms["u_textured"].value = textured
        if textured:
            drawable.texture.use(0)
        drawable.vao.render()

    def close(self) -> None:
        self.ctx.release()

    def __enter__(self) -> SimSceneRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
