"""A ChArUco board: its spec, its printable image (PNG, PDF at exact size) and its detection.

Board frame (OpenCV's): origin at the top-left corner of the top-left square, **x to the right**
along the board's columns, **y down** its rows, **z into the board** (away from who looks at
it). A chessboard corner ``i`` is at ``board.getChessboardCorners()[i]``; corner 0 is where
the first two rows and columns of squares meet.

The printed sheet has a white margin of ``margin_m`` around the squares. Its image has a whole
number of pixels a square and a margin of a whole number of pixels, so the picture's extent
in metres is exact (:meth:`BoardSpec.image_extent_m`); :meth:`BoardSpec.T_board_to_sheet` puts
the board frame in the sheet's (centre, x right, y up, z out of the paper: a texture's frame,
see :mod:`handteach.robot.textures`).

A spec on the command line: ``COLSxROWS:SQUARE_MM:MARKER_MM[:DICTIONARY]``, e.g.
``7x5:33:25:DICT_5X5_100`` (the default: A4).
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
GrayImage = NDArray[np.uint8]

DEFAULT_BOARD_TEXT = "7x5:33:25:DICT_5X5_100"
PX_PER_SQUARE = 120            # texels a square gets in the printable image (≈ 87 dpi at 35 mm: sharp on paper)
MM_PER_INCH = 25.4
PT_PER_M = 72.0 / 0.0254       # PDF points per metre
PAPER_M = {"a4": (0.210, 0.297), "letter": (0.2159, 0.2794), "a3": (0.297, 0.420)}


class BoardError(ValueError):
    """A board spec is wrong; the message says what and what is accepted."""


@dataclass(frozen=True)
class BoardSpec:
    squares_x: int = 7             # squares along the board's x (columns)
    squares_y: int = 5             # ... and y (rows)
    square_m: float = 0.033        # a chessboard square's side
    marker_m: float = 0.025        # an ArUco marker's side inside a white square (black border included)
    dictionary: str = "DICT_5X5_100"   # not the objects' DICT_4X4_50: a board's markers are never taken for an object's
    margin_m: float = 0.01         # the white border around the squares (narrower: the outer corners are found worse)

    @property
    def text(self) -> str:
        return (f"{self.squares_x}x{self.squares_y}:{self.square_m * 1000:g}:{self.marker_m * 1000:g}:"
                f"{self.dictionary}")

    @property
    def corner_count(self) -> int:
        return (self.squares_x - 1) * (self.squares_y - 1)

    @property
    def size_m(self) -> tuple[float, float]:
        """The squares' extent along x and y (the margin not included)."""
        return self.squares_x * self.square_m, self.squares_y * self.square_m

    def board(self) -> Any:
        """The ``cv2.aruco.CharucoBoard``."""
        import cv2

        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_m, self.marker_m, dictionary)

    def corners_m(self) -> FloatArray:
        """(n, 3) chessboard corners in the board frame, by corner id."""
        return np.asarray(self.board().getChessboardCorners(), dtype=float).reshape(-1, 3)

    # -- the printable picture --------------------------------------------------------------------
    def margin_px(self, px_per_square: int = PX_PER_SQUARE) -> int:
        return int(round(self.margin_m / self.square_m * px_per_square))

    def image(self, px_per_square: int = PX_PER_SQUARE) -> GrayImage:
        """The sheet's picture, grey, rows from the top: the squares and the white margin."""
        margin = self.margin_px(px_per_square)
        w, h = self.squares_x * px_per_square, self.squares_y * px_per_square
        inner = self.board().generateImage((w, h), marginSize=0, borderBits=1)
        sheet = np.full((h + 2 * margin, w + 2 * margin), 255, dtype=np.uint8)
        sheet[margin:margin + h, margin:margin + w] = inner
        return sheet

    def image_extent_m(self, px_per_square: int = PX_PER_SQUARE) -> tuple[float, float]:
        """The sheet picture's width and height [m] (exact: a whole number of pixels a square)."""
        margin = self.margin_px(px_per_square)
        m_per_px = self.square_m / px_per_square
        return ((self.squares_x * px_per_square + 2 * margin) * m_per_px,
                (self.squares_y * px_per_square + 2 * margin) * m_per_px)

    def T_board_to_sheet(self, px_per_square: int = PX_PER_SQUARE) -> FloatArray:
        """The board frame (top-left corner, x right, y down, z into the paper) in the sheet's
        frame (centre of the picture, x right, y up, z out of the paper)."""
        sheet_w, sheet_h = self.image_extent_m(px_per_square)
        margin_m = self.margin_px(px_per_square) * self.square_m / px_per_square
        T = np.eye(4)
        T[:3, :3] = np.diag([1.0, -1.0, -1.0])
        T[:3, 3] = (-sheet_w / 2 + margin_m, sheet_h / 2 - margin_m, 0.0)
        return T


def board_on_table(spec: BoardSpec, center_xy_m: tuple[float, float], yaw_rad: float
                   ) -> tuple[FloatArray, FloatArray]:
    """A board lying face up on the table (z = 0), the sheet's centre at ``center_xy_m`` in the
    base frame, turned by ``yaw_rad`` about z (0: its columns along +x): (T_sheet_to_base,
    T_board_to_base)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    T_sheet = np.eye(4)
    T_sheet[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    T_sheet[:2, 3] = center_xy_m
    return T_sheet, T_sheet @ spec.T_board_to_sheet()


def parse_board_spec(text: str) -> BoardSpec:
    """``COLSxROWS:SQUARE_MM:MARKER_MM[:DICTIONARY]``; BoardError says what is wrong."""
    import cv2

    usage = f"a board is COLSxROWS:SQUARE_MM:MARKER_MM[:DICTIONARY], e.g. {DEFAULT_BOARD_TEXT}"
    parts = text.strip().split(":")
    if len(parts) not in (3, 4):
        raise BoardError(f"board '{text}': {usage}")
    try:
        cols, rows = (int(v) for v in parts[0].lower().split("x"))
        square_mm, marker_mm = float(parts[1]), float(parts[2])
    except ValueError:
        raise BoardError(f"board '{text}': {usage}") from None
    dictionary = parts[3] if len(parts) == 4 else BoardSpec.dictionary
    if not (3 <= cols <= 30 and 3 <= rows <= 30):
        raise BoardError(f"board '{text}': 3 to 30 squares a side (has {cols}x{rows})")
    if not (math.isfinite(square_mm) and math.isfinite(marker_mm) and 0 < marker_mm < square_mm <= 500):
        raise BoardError(f"board '{text}': the marker must be smaller than the square, both positive millimetres")
    if not (dictionary.startswith("DICT_") and "X" in dictionary and hasattr(cv2.aruco, dictionary)):
        raise BoardError(f"board '{text}': {dictionary!r} is not an OpenCV ArUco dictionary (e.g. DICT_5X5_100)")
    count = int(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)).bytesList.shape[0])
    needed = cols * rows // 2
    if needed > count:
        raise BoardError(f"board '{text}': {cols}x{rows} needs {needed} markers, {dictionary} has {count}")
    return BoardSpec(cols, rows, square_mm / 1000.0, marker_mm / 1000.0, dictionary)


# -- writing it ---------------------------------------------------------------------------------------
def write_board_png(spec: BoardSpec, path: Path, px_per_square: int = PX_PER_SQUARE) -> Path:
    """The picture as a PNG whose resolution (pHYs) prints it at its exact size."""
    from PIL import Image

    dpi = px_per_square / (spec.square_m * 1000.0 / MM_PER_INCH)
    Image.fromarray(spec.image(px_per_square)).save(path, dpi=(dpi, dpi))
    return path


def _pdf_text(text: str) -> str:
    return text.replace("\\", "\\\\").replace("(", "\\(").replace(")", "\\)")


def board_pdf_bytes(spec: BoardSpec, paper: str = "a4", px_per_square: int = PX_PER_SQUARE) -> bytes:
    """A one-page PDF with the board at its exact size, centred on the paper, and a caption
    (what it is, print at 100 %, measure a square). BoardError if it does not fit the paper."""
    if paper not in PAPER_M:
        raise BoardError(f"paper '{paper}': one of {', '.join(PAPER_M)}")
    image = spec.image(px_per_square)
    width_m, height_m = spec.image_extent_m(px_per_square)
    page_w, page_h = PAPER_M[paper]
    # the long side along the paper's long side; 1 cm all round and 1.5 cm more for the caption
    if max(width_m, height_m) > page_h - 0.02 or min(width_m, height_m) > page_w - 0.025:
        raise BoardError(f"board {spec.text} ({width_m * 1000:.0f} x {height_m * 1000:.0f} mm) does not fit on "
                         f"{paper} with room for a caption: choose a larger paper or smaller squares")
    if width_m > height_m:        # landscape
        page_w, page_h = page_h, page_w
    pw, ph = page_w * PT_PER_M, page_h * PT_PER_M
    iw, ih = width_m * PT_PER_M, height_m * PT_PER_M
    x0, y0 = (pw - iw) / 2, (ph - ih) / 2 + 8.0
    caption = (f"ChArUco {spec.squares_x}x{spec.squares_y} {spec.dictionary}: squares {spec.square_m * 1000:g} mm, "
               f"markers {spec.marker_m * 1000:g} mm. Print at 100 % (actual size) and check a square.")
    content = (f"q {iw:.4f} 0 0 {ih:.4f} {x0:.4f} {y0:.4f} cm /Board Do Q\n"
               f"BT /F1 9 Tf {x0:.2f} {y0 - 16:.2f} Td ({_pdf_text(caption)}) Tj ET\n").encode()
    pixels = zlib.compress(image.tobytes(), 9)
    objects = [
        b"<< /Type /Catalog /Pages 2 0 R >>",
        b"<< /Type /Pages /Kids [3 0 R] /Count 1 >>",
        (f"<< /Type /Page /Parent 2 0 R /MediaBox [0 0 {pw:.4f} {ph:.4f}] /Contents 4 0 R "
         f"/Resources << /XObject << /Board 5 0 R >> /Font << /F1 6 0 R >> >> >>").encode(),
        b"<< /Length %d >>\nstream\n" % len(content) + content + b"\nendstream",
        (f"<< /Type /XObject /Subtype /Image /Width {image.shape[1]} /Height {image.shape[0]} "
         f"/ColorSpace /DeviceGray /BitsPerComponent 8 /Interpolate false /Filter /FlateDecode "
         f"/Length {len(pixels)} >>\nstream\n").encode() + pixels + b"\nendstream",
        b"<< /Type /Font /Subtype /Type1 /BaseFont /Helvetica >>",
    ]
    out = bytearray(b"%PDF-1.4\n%\xe2\xe3\xcf\xd3\n")
    offsets = []
    for number, body in enumerate(objects, start=1):
        offsets.append(len(out))
        out += b"%d 0 obj\n" % number + body + b"\nendobj\n"
    xref = len(out)
    out += b"xref\n0 %d\n0000000000 65535 f \n" % (len(objects) + 1)
    out += b"".join(b"%010d 00000 n \n" % offset for offset in offsets)
    out += b"trailer\n<< /Size %d /Root 1 0 R >>\nstartxref\n%d\n%%%%EOF\n" % (len(objects) + 1, xref)
    return bytes(out)


def pdf_page_size_m(data: bytes) -> tuple[float, float]:
    """The MediaBox of a PDF written by :func:`board_pdf_bytes`, in metres (for checks)."""
    head = data.split(b"/MediaBox [", 1)[1].split(b"]", 1)[0]
    _, _, w, h = (float(v) for v in head.split())
    return w / PT_PER_M, h / PT_PER_M


def write_board_pdf(spec: BoardSpec, path: Path, paper: str = "a4") -> Path:
    path.write_bytes(board_pdf_bytes(spec, paper))
    return path


def png_dpi(path: Path) -> tuple[float, float]:
    """The resolution a PNG's pHYs chunk gives (for checks), in dots per inch."""
    data = path.read_bytes()
    at = data.find(b"pHYs")
    if at < 0:
        raise ValueError(f"{path.name} has no resolution")
    x, y, unit = struct.unpack(">IIB", data[at + 4:at + 13])
    if unit != 1:
        raise ValueError(f"{path.name}: resolution without a unit")
    return x * 0.0254, y * 0.0254


# -- finding it ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BoardView:
    """The board's chessboard corners found in one image."""

    corner_ids: NDArray[np.int32]     # (n,) ids into BoardSpec.corners_m()
    corners_px: FloatArray            # (n, 2) sub-pixel positions
    marker_count: int                 # markers found (each holds the two or four corners next to it)
    image_size: tuple[int, int]       # (width, height)

    @property
    def count(self) -> int:
        return int(len(self.corner_ids))


class BoardDetector:
    """Finds one board's corners in grey or BGR images (one thread uses it)."""

    def __init__(self, spec: BoardSpec) -> None:
        import cv2

        self.spec = spec
        self._board = spec.board()
        parameters = cv2.aruco.DetectorParameters()
        parameters.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE   # the corners are refined, not markers
        charuco = cv2.aruco.CharucoParameters()
        charuco.minMarkers = 2       # a corner counts only when both markers beside it agree
        charuco.tryRefineMarkers = True
        self._detector = cv2.aruco.CharucoDetector(self._board, charuco, parameters)

    def detect(self, image: NDArray[np.uint8]) -> BoardView:
        import cv2

        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        corners, ids, marker_corners, marker_ids = self._detector.detectBoard(gray)
        size = (int(gray.shape[1]), int(gray.shape[0]))
        markers = 0 if marker_ids is None else int(len(marker_ids))
        if ids is None or corners is None or len(ids) == 0:
            return BoardView(np.zeros(0, dtype=np.int32), np.zeros((0, 2)), markers, size)
        return BoardView(np.asarray(ids, dtype=np.int32).reshape(-1), np.asarray(corners, dtype=float).reshape(-1, 2),
                         markers, size)
