"""Triangle meshes of a robot's links, read once from its URDF visuals.

Each link's visuals (boxes, cylinders, spheres, OBJ meshes) are merged into one mesh in
the link frame, so the 3D view moves a link with a single transform per frame. No Qt
here: the result is plain numpy arrays that the view hands to OpenGL.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int32]

DEFAULT_RGBA = (0.7, 0.7, 0.72, 1.0)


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
    vertices, faces = [], []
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


# -- OBJ -------------------------------------------------------------------------------------
def read_obj(path: Path) -> TriMesh:
    """Vertices and faces of a Wavefront OBJ file (polygons fanned into triangles).

    Only ``v`` and ``f`` records matter for a shaded view; texture coordinates, normals and
    materials are skipped.
    """
    vertices: list[tuple[float, float, float]] = []
    faces: list[tuple[int, int, int]] = []
    with Path(path).open("r", encoding="utf-8", errors="replace") as f:
        for line in f:
            if line.startswith("v "):
                parts = line.split()
                vertices.append((float(parts[1]), float(parts[2]), float(parts[3])))
            elif line.startswith("f "):
                idx = []
                for token in line.split()[1:]:
                    i = int(token.split("/", 1)[0])
                    # OBJ indices start at 1; negative ones count back from the last vertex
                    idx.append(i - 1 if i > 0 else len(vertices) + i)
                for k in range(1, len(idx) - 1):
                    faces.append((idx[0], idx[k], idx[k + 1]))
    if not vertices or not faces:
        raise ValueError(f"{path}: no triangles in this OBJ file")
    return TriMesh(np.array(vertices, dtype=float), np.array(faces, dtype=np.int32))


# -- URDF ------------------------------------------------------------------------------------
def _floats(text: str | None, n: int, default: float = 0.0) -> FloatArray:
    if not text:
        return np.full(n, default)
    values = np.array([float(t) for t in text.split()])
    if values.size != n:
        raise ValueError(f"expected {n} numbers, got '{text}'")
    return values


def rpy_matrix(rpy: FloatArray) -> FloatArray:
    """URDF fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def _origin(element: ET.Element) -> FloatArray:
    T = np.eye(4)
    origin = element.find("origin")
    if origin is not None:
        T[:3, :3] = rpy_matrix(_floats(origin.get("rpy"), 3))
        T[:3, 3] = _floats(origin.get("xyz"), 3)
    return T


def _resolve_mesh(filename: str, package_dir: Path, urdf_dir: Path) -> Path:
    if filename.startswith("package://"):
        rest = filename.removeprefix("package://")
        candidates = [package_dir / rest, package_dir / rest.split("/", 1)[-1]]
    elif filename.startswith("file://"):
        candidates = [Path(filename.removeprefix("file://"))]
    else:
        candidates = [urdf_dir / filename]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f"mesh '{filename}' not found")


def _geometry_mesh(geometry: ET.Element, package_dir: Path, urdf_dir: Path,
                   cache: dict[Path, TriMesh]) -> TriMesh | None:
    box = geometry.find("box")
    if box is not None:
        return box_mesh(_floats(box.get("size"), 3))
    cylinder = geometry.find("cylinder")
    if cylinder is not None:
        return cylinder_mesh(float(cylinder.get("radius", 0)), float(cylinder.get("length", 0)))
    sphere = geometry.find("sphere")
    if sphere is not None:
        return sphere_mesh(float(sphere.get("radius", 0)))
    mesh = geometry.find("mesh")
    if mesh is not None:
        path = _resolve_mesh(mesh.get("filename", ""), package_dir, urdf_dir)
        if path.suffix.lower() != ".obj":
            return None  # only OBJ is read; other formats are left out of the view
        if path not in cache:
            cache[path] = read_obj(path)
        scale = _floats(mesh.get("scale"), 3, default=1.0)
        base = cache[path]
        return TriMesh(base.vertices_m * scale, base.faces)
    return None


def load_link_meshes(urdf_path: Path, package_dir: Path | None = None) -> list[LinkMesh]:
    """One merged mesh per URDF link that has visuals, in that link's frame."""
    urdf_path = Path(urdf_path)
    package_dir = package_dir or urdf_path.parent
    root = ET.parse(urdf_path).getroot()
    materials: dict[str, tuple[float, float, float, float]] = {}
    for material in root.findall("material"):
        color = material.find("color")
        if color is not None and material.get("name"):
            materials[material.get("name", "")] = tuple(_floats(color.get("rgba"), 4))  # type: ignore[assignment]
    cache: dict[Path, TriMesh] = {}
    result = []
    for link in root.findall("link"):
        parts: list[TriMesh] = []
        rgba = None
        for visual in link.findall("visual"):
            geometry = visual.find("geometry")
            if geometry is None:
                continue
            mesh = _geometry_mesh(geometry, package_dir, urdf_path.parent, cache)
            if mesh is None:
                continue
            parts.append(mesh.transformed(_origin(visual)))
            material = visual.find("material")
            if rgba is None and material is not None:
                color = material.find("color")
                if color is not None:
                    rgba = tuple(_floats(color.get("rgba"), 4))
                    if material.get("name"):
                        materials.setdefault(material.get("name", ""), rgba)  # type: ignore[arg-type]
                else:
                    rgba = materials.get(material.get("name", ""))
        if parts:
            result.append(LinkMesh(link.get("name", ""), TriMesh.merge(parts), rgba or DEFAULT_RGBA))  # type: ignore[arg-type]
    return result
