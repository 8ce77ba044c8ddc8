"""Textures a scene file puts on its objects and its table: images and ArUco markers.

A texture is a flat rectangle (a *decal*) with its own frame, OpenCV's marker frame: origin at
the rectangle's centre, **x to the image's right, y to the image's up, z out of the surface**
(towards who looks at it). Its size is exact: an ArUco marker of ``size_m`` has its black
square (border included, OpenCV's ``markerLength``) ``size_m`` wide, with a white margin of
``margin_m`` around it (default one module, ``size_m / (bits + 2)``, what a detector needs to
find the border). Its corners in OpenCV's order (top-left, top-right, bottom-right,
bottom-left) are at ``(∓s/2, ±s/2, 0)`` in the decal frame: ``marker_corners_m``.

On an object (a box), a texture is centred on one face; the face's frame, by face:

======  ==============  ==================  ===========
face    x (image right)  y (image up)       z (out)
======  ==============  ==================  ===========
``+z``  +x               +y                 +z
``-z``  +x               −y                 −z
``+x``  +y               +z                 +x
``-x``  −y               +z                 −x
``+y``  −x               +z                 +y
``-y``  +x               +z                 −y
======  ==============  ==================  ===========

(side faces read upright; the top reads with its image up along the object's +y). An image
without ``size_m`` covers the whole face. On the table (z = 0), a texture is centred at
``center_m = [x, y]`` in the base frame, turned by ``yaw_rad`` about +z (0: image right = +x,
image up = +y), and needs its ``size_m``. In a scene file::

    [[objects.textures]]        # after the object's [[objects]] table
    face = "+z"
    marker = { dictionary = "DICT_4X4_50", id = 3, size_m = 0.03 }

    [[table.textures]]
    center_m = [0.3, 0.0]
    image = "poster.png"        # relative to the scene file
    size_m = [0.2, 0.1]         # width, height [m]
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
RGBAImage = NDArray[np.uint8]

FACES = ("+x", "-x", "+y", "-y", "+z", "-z")
# face -> (image right, image up, out) as object axes (0 x, 1 y, 2 z) with signs
_FACE_AXES: dict[str, tuple[tuple[int, float], tuple[int, float], tuple[int, float]]] = {
    "+z": ((0, 1.0), (1, 1.0), (2, 1.0)),
    "-z": ((0, 1.0), (1, -1.0), (2, -1.0)),
    "+x": ((1, 1.0), (2, 1.0), (0, 1.0)),
    "-x": ((1, -1.0), (2, 1.0), (0, -1.0)),
    "+y": ((0, -1.0), (2, 1.0), (1, 1.0)),
    "-y": ((0, 1.0), (2, 1.0), (1, -1.0)),
}
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")
OBJECT_TEXTURE_KEYS = frozenset({"face", "image", "marker", "size_m"})
TABLE_TEXTURE_KEYS = frozenset({"center_m", "yaw_rad", "image", "marker", "size_m"})
MARKER_KEYS = frozenset({"dictionary", "id", "size_m", "margin_m"})
MARKER_PX_PER_MODULE = 16     # texels a marker module (bit) gets: sharp far beyond any camera's need


class TextureError(ValueError):
    """A texture in a scene file is wrong; the message names the file, the owner and the field."""


@dataclass(frozen=True)
class ArucoMarker:
    dictionary: str        # an OpenCV predefined dictionary name, e.g. DICT_4X4_50
    id: int
    size_m: float          # the black square's side, border included (OpenCV's markerLength)
    margin_m: float        # white margin around it

    @property
    def bits(self) -> int:
        return int(self.dictionary.split("_")[1].split("X")[0])

    def image_rgba(self) -> RGBAImage:
        """The marker with its margin, as the decal's texture (rows from the image's top)."""
        import cv2

        modules = self.bits + 2
        px = MARKER_PX_PER_MODULE * modules
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        marker = cv2.aruco.generateImageMarker(dictionary, self.id, px, borderBits=1)
        margin_px = int(round(self.margin_m / self.size_m * px))
        gray = np.full((px + 2 * margin_px, px + 2 * margin_px), 255, dtype=np.uint8)
        gray[margin_px:margin_px + px, margin_px:margin_px + px] = marker
        return np.dstack([gray, gray, gray, np.full_like(gray, 255)])

    @property
    def extent_m(self) -> float:
        """The side of the texture: the marker and its margin, as drawn (the margin rounded to whole texels)."""
        px = MARKER_PX_PER_MODULE * (self.bits + 2)
        margin_px = int(round(self.margin_m / self.size_m * px))
        return self.size_m * (px + 2 * margin_px) / px


@dataclass(frozen=True)
class Decal:
    """A texture on a surface: an image file or an ArUco marker, at T_decal_to_parent."""

    owner: str                       # the object's name, or "table"
    # 4x4 as rows (a value, so scenes compare): in the object's frame, or the base frame for the table
    pose_in_parent: tuple[tuple[float, ...], ...]
    width_m: float                   # the texture's extent along the decal's x ...
    height_m: float                  # ... and y
    image_path: Path | None = None   # an image file (absolute)
    marker: ArucoMarker | None = None
    face: str = ""                   # the object's face ("" on the table)

    @property
    def T_decal_to_parent(self) -> FloatArray:
        return np.array(self.pose_in_parent, dtype=float)

    def image_rgba(self) -> RGBAImage:
        """The texture (rows from the image's top), RGBA uint8."""
        if self.marker is not None:
            return self.marker.image_rgba()
        import cv2

        assert self.image_path is not None
        image = cv2.imread(str(self.image_path), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise TextureError(f"texture of {self.owner}: cannot read the image {self.image_path}")
        if image.ndim == 2:
            image = cv2.cvtColor(image, cv2.COLOR_GRAY2RGBA)
        elif image.shape[2] == 3:
            image = cv2.cvtColor(image, cv2.COLOR_BGR2RGBA)
        else:
            image = cv2.cvtColor(image, cv2.COLOR_BGRA2RGBA)
        return np.ascontiguousarray(image, dtype=np.uint8)

    def marker_corners_m(self) -> FloatArray:
        """(4, 3) corners of the marker's black square in the decal frame, OpenCV's order
        (top-left, top-right, bottom-right, bottom-left)."""
        if self.marker is None:
            raise ValueError(f"the texture of {self.owner} is an image, not a marker")
        h = self.marker.size_m / 2.0
        return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])

    def marker_corners_in_parent(self) -> FloatArray:
        """(4, 3) marker corners in the object's frame (the base frame on the table)."""
        c = self.marker_corners_m()
        return c @ self.T_decal_to_parent[:3, :3].T + self.T_decal_to_parent[:3, 3]


def _rows(T: FloatArray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in row) for row in T)


def face_frame(face: str, half_extents_m: FloatArray) -> tuple[FloatArray, float, float]:
    """T_face_to_object of a box face (see the table in the module docstring) and the face's
    width and height [m] along its x and y."""
    right, up, out = _FACE_AXES[face]
    R = np.zeros((3, 3))
    for column, (axis, sign) in enumerate((right, up, out)):
        R[axis, column] = sign
    T = np.eye(4)
    T[:3, :3] = R
    T[out[0], 3] = out[1] * float(half_extents_m[out[0]])
    return T, 2.0 * float(half_extents_m[right[0]]), 2.0 * float(half_extents_m[up[0]])


def _marker(raw: object, where: str) -> ArucoMarker:
    import cv2

    if not isinstance(raw, dict):
        raise TextureError(f"{where}: marker must be a table, e.g. {{ dictionary = \"DICT_4X4_50\", id = 3, "
                           "size_m = 0.03 }")
    unknown = sorted(set(raw) - MARKER_KEYS)
    if unknown:
        raise TextureError(f"{where}: marker has unknown field {', '.join(unknown)} "
                           f"(fields: {', '.join(sorted(MARKER_KEYS))})")
    name = raw.get("dictionary", "DICT_4X4_50")
    if not (isinstance(name, str) and name.startswith("DICT_") and "X" in name and not name.startswith("DICT_APRIL")
            and hasattr(cv2.aruco, name)):
        raise TextureError(f"{where}: marker.dictionary {name!r} is not an OpenCV ArUco dictionary "
                           "(e.g. DICT_4X4_50, DICT_5X5_100, DICT_6X6_250)")
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
    count = int(dictionary.bytesList.shape[0])
    marker_id = raw.get("id")
    if isinstance(marker_id, bool) or not isinstance(marker_id, int) or not 0 <= marker_id < count:
        raise TextureError(f"{where}: marker.id must be a whole number from 0 to {count - 1} in {name}, "
                           f"has {marker_id!r}")
    size = raw.get("size_m")
    if isinstance(size, bool) or not isinstance(size, int | float) or not 0.0 < float(size) < 10.0:
        raise TextureError(f"{where}: marker.size_m must be the black square's side in metres, has {size!r}")
    bits = int(name.split("_")[1].split("X")[0])
    margin = raw.get("margin_m", float(size) / (bits + 2))
    if isinstance(margin, bool) or not isinstance(margin, int | float) or not 0.0 <= float(margin) < 10.0:
        raise TextureError(f"{where}: marker.margin_m must be a width in metres (0 or more), has {margin!r}")
    return ArucoMarker(name, marker_id, float(size), float(margin))


def _size(raw: dict, where: str) -> tuple[float, float] | None:
    if "size_m" not in raw:
        return None
    value = raw["size_m"]
    try:
        w, h = (float(v) for v in value)
    except (TypeError, ValueError):
        raise TextureError(f"{where}: size_m needs [width, height] in metres, has {value!r}") from None
    if not (math.isfinite(w) and math.isfinite(h) and w > 0 and h > 0):
        raise TextureError(f"{where}: size_m needs a positive width and height, has {value!r}")
    return w, h


def _content(raw: dict, where: str, folder: Path) -> tuple[Path | None, ArucoMarker | None]:
    if ("image" in raw) == ("marker" in raw):
        raise TextureError(f"{where}: give exactly one of image and marker")
    if "marker" in raw:
        if "size_m" in raw:
            raise TextureError(f"{where}: a marker's size is marker.size_m, not size_m")
        return None, _marker(raw["marker"], where)
    image = raw["image"]
    if not isinstance(image, str) or not image:
        raise TextureError(f"{where}: image must be a file name relative to the scene file, has {image!r}")
    path = (folder / image).resolve()
    if path.suffix.lower() not in IMAGE_SUFFIXES:
        raise TextureError(f"{where}: image {image!r} is not one of {', '.join(IMAGE_SUFFIXES)}")
    if not path.is_file():
        raise TextureError(f"{where}: image {image!r} not found (looked at {path})")
    return path, None


def _check_keys(raw: object, keys: frozenset[str], where: str) -> dict:
    if not isinstance(raw, dict):
        raise TextureError(f"{where}: must be a table")
    unknown = sorted(set(raw) - keys)
    if unknown:
        raise TextureError(f"{where}: unknown field {', '.join(unknown)} (fields: {', '.join(sorted(keys))})")
    return raw


def parse_object_textures(raw: object, owner: str, half_extents_m: FloatArray, file_name: str,
                          folder: Path) -> tuple[Decal, ...]:
    """An object's ``[[objects.textures]]``; raises :class:`TextureError` naming the file, object and field."""
    if raw is None:
        return ()
    if not isinstance(raw, list):
        raise TextureError(f"{file_name}: object {owner!r}: textures must be a list of tables ([[objects.textures]])")
    decals = []
    faces_used: set[str] = set()
    for i, entry in enumerate(raw):
        where = f"{file_name}: object {owner!r} textures[{i}]"
        entry = _check_keys(entry, OBJECT_TEXTURE_KEYS, where)
        face = entry.get("face")
        if face not in FACES:
            raise TextureError(f"{where}: face must be one of {', '.join(FACES)}, has {face!r}")
        if face in faces_used:
            raise TextureError(f"{where}: face {face} has a texture already")
        faces_used.add(face)
        image, marker = _content(entry, where, folder)
        T, face_w, face_h = face_frame(face, half_extents_m)
        if marker is not None:
            width = height = marker.extent_m
        else:
            width, height = _size(entry, where) or (face_w, face_h)
        if width > face_w + 1e-9 or height > face_h + 1e-9:
            what = "the marker with its margin" if marker is not None else "the image"
            raise TextureError(f"{where}: {what} ({width:.4g} x {height:.4g} m) does not fit on face {face} "
                               f"({face_w:.4g} x {face_h:.4g} m)")
        decals.append(Decal(owner, _rows(T), width, height, image, marker, face))
    return tuple(decals)


def parse_table_textures(raw: object, file_name: str, folder: Path) -> tuple[Decal, ...]:
    """The table's ``[[table.textures]]``; raises :class:`TextureError` naming the file and field."""
    if raw is None:
        return ()
    if not isinstance(raw, list):
        raise TextureError(f"{file_name}: table.textures must be a list of tables ([[table.textures]])")
    decals = []
    for i, entry in enumerate(raw):
        where = f"{file_name}: table textures[{i}]"
        entry = _check_keys(entry, TABLE_TEXTURE_KEYS, where)
        try:
            x, y = (float(v) for v in entry.get("center_m", ()))
        except (TypeError, ValueError):
            raise TextureError(f"{where}: center_m needs [x, y] in metres, has {entry.get('center_m')!r}") from None
        yaw = entry.get("yaw_rad", 0.0)
        if isinstance(yaw, bool) or not isinstance(yaw, int | float) or not math.isfinite(float(yaw)):
            raise TextureError(f"{where}: yaw_rad must be an angle in radians, has {yaw!r}")
        image, marker = _content(entry, where, folder)
        if marker is not None:
            width = height = marker.extent_m
        else:
            size = _size(entry, where)
            if size is None:
                raise TextureError(f"{where}: an image on the table needs size_m = [width, height]")
            width, height = size
        c, s = math.cos(float(yaw)), math.sin(float(yaw))
        T = np.eye(4)
        T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
        T[:3, 3] = (x, y, 0.0)
        decals.append(Decal("table", _rows(T), width, height, image, marker))
    return tuple(decals)
