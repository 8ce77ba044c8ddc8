"""Triangle meshes of a robot's links, for drawing: one merged mesh per link, in the link frame.

The URDF's visual geometry is read by Pinocchio (its meshes through coal, so STL, DAE and OBJ
files load alike); boxes, cylinders and spheres become triangle meshes here. The 3D view moves
each link with a single transform per frame. Plain numpy arrays, no Qt: the view hands them to
OpenGL.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int32]

DEFAULT_RGBA = (0.7, 0.7, 0.72, 1.0)
# Triangles a link keeps in the 3D view: the Panda's visual meshes (~6000 a link) cost a software
# renderer ~100 ms a frame; at 1500 its links still read as themselves.
VIEW_FACES_PER_LINK = 1500


@dataclass(frozen=True)
class TriMesh:
    vertices_m: FloatArray     # (n, 3)
    faces: IntArray            # (m, 3) indices into vertices_m

    def transformed(self, T: FloatArray) -> TriMesh:
        v = self.vertices_m @ T[:3, :3].T + T[:3, 3]
        return TriMesh(v, self.faces)

    @staticmethod
    def merge(meshes: list[TriMesh]) -> TriMesh:
        if not meshes:
            return TriMesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int32))
        offsets = np.cumsum([0] + [len(m.vertices_m) for m in meshes[:-1]])
        v = np.concatenate([m.vertices_m for m in meshes])
        f = np.concatenate([m.faces + o for m, o in zip(meshes, offsets, strict=True)]).astype(np.int32)
        return TriMesh(v, f)


def simplified(mesh: TriMesh, max_faces: int) -> TriMesh:
    """The mesh with at most ``max_faces`` triangles, by vertex clustering.

    Vertices are snapped to a grid and each cell's vertices merged into their mean; triangles
    that collapse are dropped. The cell starts at 1/128 of the mesh's extent and grows by a quarter until
    the count fits. Good enough for a shaded view (a software renderer draws every triangle on
    the GUI thread: the Panda's visual meshes have ~6000 a link), never used for collision.
    """
    if len(mesh.faces) <= max_faces or len(mesh.vertices_m) == 0:
        return mesh
    lo, hi = mesh.vertices_m.min(axis=0), mesh.vertices_m.max(axis=0)
    cell_m = float(np.max(hi - lo)) / 128.0
    result = mesh
    while len(result.faces) > max_faces and cell_m > 0.0:
        keys = np.floor((mesh.vertices_m - lo) / cell_m).astype(np.int64)
        _, cluster, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
        cluster = cluster.reshape(-1)
        centres = np.zeros((len(counts), 3))
        np.add.at(centres, cluster, mesh.vertices_m)
        centres /= counts[:, None]
        faces = cluster[mesh.faces]
        keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
        faces = faces[keep]
        # the same triangle from several collapsed ones: keep one (orientation preserved)
        _, first = np.unique(np.sort(faces, axis=1), axis=0, return_index=True)
        result = TriMesh(centres, faces[np.sort(first)].astype(np.int32))
        cell_m *= 1.25
    return result


@dataclass(frozen=True)
class LinkMesh:
    link: str
    mesh: TriMesh              # in the link frame
    rgba: tuple[float, float, float, float]


# -- primitives ------------------------------------------------------------------------------
def box_mesh(size_m: tuple[float, float, float] | FloatArray) -> TriMesh:
    """A box centred on the origin; 24 vertices so each face shades flat."""
    hx, hy, hz = 0.5 * np.asarray(size_m, dtype=float)
    corners = np.array([[x, y, z] for x in (-hx, hx) for y in (-hy, hy) for z in (-hz, hz)])
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    vertices: list[FloatArray] = []
    faces: list[tuple[int, int, int]] = []
    for quad in quads:
        base = len(vertices)
        vertices.extend(corners[list(quad)])
        faces.extend([(base, base + 1, base + 2), (base, base + 2, base + 3)])
    return TriMesh(np.array(vertices), np.array(faces, dtype=np.int32))


def cylinder_mesh(radius_m: float, length_m: float, segments: int = 24) -> TriMesh:
    """A closed cylinder along z, centred on the origin (the URDF convention)."""
    angles = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    ring = np.stack([radius_m * np.cos(angles), radius_m * np.sin(angles)], axis=1)
    h = 0.5 * length_m
    bottom = np.column_stack([ring, np.full(segments, -h)])
    top = np.column_stack([ring, np.full(segments, h)])
    centres = np.array([[0.0, 0.0, -h], [0.0, 0.0, h]])
    v = np.concatenate([bottom, top, centres])
    cb, ct = 2 * segments, 2 * segments + 1
    faces = []
    for i in range(segments):
        j = (i + 1) % segments
        faces += [(i, j, segments + j), (i, segments + j, segments + i)]
        faces += [(cb, j, i), (ct, segments + i, segments + j)]
    return TriMesh(v, np.array(faces, dtype=np.int32))


def sphere_mesh(radius_m: float, rows: int = 12, cols: int = 18) -> TriMesh:
    theta = np.linspace(0.0, np.pi, rows + 1)
    phi = np.linspace(0.0, 2.0 * np.pi, cols, endpoint=False)
    v = np.array([[radius_m * np.sin(t) * np.cos(p), radius_m * np.sin(t) * np.sin(p), radius_m * np.cos(t)]
                  for t in theta for p in phi])
    faces = []
    for r in range(rows):
        for c in range(cols):
            a, b = r * cols + c, r * cols + (c + 1) % cols
            faces += [(a, a + cols, b), (b, a + cols, b + cols)]
    return TriMesh(v, np.array(faces, dtype=np.int32))


def disc_mesh(radius_m: float, thickness_m: float = 0.002, segments: int = 32) -> TriMesh:
    return cylinder_mesh(radius_m, thickness_m, segments)


def _geometry_mesh(geometry: object) -> TriMesh | None:
    """A triangle mesh of one coal shape (in its own frame), or None for shapes not drawn."""
    if isinstance(geometry, coal.Box):
        return box_mesh(2.0 * np.asarray(geometry.halfSide, dtype=float))
    if isinstance(geometry, coal.Cylinder):
        return cylinder_mesh(float(geometry.radius), 2.0 * float(geometry.halfLength))
    if isinstance(geometry, coal.Sphere):
        return sphere_mesh(float(geometry.radius))
    if isinstance(geometry, coal.BVHModelBase):
        vertices = np.asarray(geometry.vertices(), dtype=float)
        faces = np.array([[t[0], t[1], t[2]] for t in (geometry.tri_indices(i) for i in range(geometry.num_tris))],
                         dtype=np.int32).reshape(-1, 3)
        return TriMesh(vertices, faces) if len(faces) else None
    return None


def load_link_meshes(urdf_path: Path, package_dir: Path | None = None,
                     max_faces_per_link: int | None = None) -> list[LinkMesh]:
    """One merged mesh per URDF link that has visuals, in that link's frame.

    ``max_faces_per_link`` simplifies detailed meshes for drawing (see ``simplified``).

    ``package://name/...`` mesh paths are looked up in ``package_dir`` and its parent (an arm
    folder may be the package itself or hold it); plain paths are relative to the URDF.
    A mesh's scale is applied by coal as it loads the file.
    """
    urdf_path = Path(urdf_path)
    package_dir = Path(package_dir or urdf_path.parent)
    model = pin.buildModelFromUrdf(str(urdf_path))
    visual = pin.buildGeomFromUrdf(model, str(urdf_path), pin.GeometryType.VISUAL,
                                   package_dirs=[str(package_dir), str(package_dir.parent)])
    parts: dict[str, list[TriMesh]] = {}
    colours: dict[str, tuple[float, float, float, float]] = {}
    for obj in visual.geometryObjects:
        mesh = _geometry_mesh(obj.geometry)
        if mesh is None:
            continue
        frame = model.frames[obj.parentFrame]
        # the visual's placement is given in its joint's frame; the view draws in the link's
        T_visual_to_link = frame.placement.inverse() * obj.placement
        parts.setdefault(frame.name, []).append(mesh.transformed(T_visual_to_link.homogeneous))
        if frame.name not in colours and obj.overrideMaterial:
            colours[frame.name] = tuple(float(c) for c in obj.meshColor)  # type: ignore[assignment]
    result = []
    for link, meshes in parts.items():
        merged = TriMesh.merge(meshes)
        if max_faces_per_link is not None:
            merged = simplified(merged, max_faces_per_link)
        result.append(LinkMesh(link, merged, colours.get(link, DEFAULT_RGBA)))
    return result
