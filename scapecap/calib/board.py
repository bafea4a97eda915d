"""Calibration boards: ChArUco (OpenCV aruco) and plain checkerboards, defined in YAML (DESIGN.md).

Board frame (used everywhere in :mod:`scapecap.calib`): origin at corner 0 (OpenCV's first
inner corner: charuco corner id 0, or the first corner ``findChessboardCornersSB`` returns),
x along the board's rows of corners (to the right on the printed image), y down the printed
image, z = x × y, i.e. *into* the printed face. The printed face therefore looks along -z.

A board lying on the floor printed face up defines the world (DESIGN.md): world x = board x,
world z = -board z (up, out of the face), world y = z × x = -board y, i.e.
``x_world = FLOOR_BOARD_TO_WORLD @ x_board``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from scapecap.errors import InputError
from scapecap.io.files import read_yaml, write_image

FORMAT_VERSION = 1
BOARD_TYPES = ("charuco", "checkerboard")
#: Rotation taking board-frame coordinates to world coordinates for the floor board (pose identity).
FLOOR_BOARD_TO_WORLD = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Board:
    """A planar calibration board.

    Parameters
    ----------
    type : str
        'charuco' or 'checkerboard'.
    squares : (2,) int
        Squares along the board's x and y (a checkerboard with inner corners (a, b) has (a+1, b+1)).
    square_m : float
        Square side, meters.
    marker_m : float
        Marker side, meters (charuco only; 0 for checkerboards).
    dictionary : str
        OpenCV aruco dictionary name, e.g. 'DICT_4X4_250' (charuco only).
    """

    type: str
    squares: tuple
    square_m: float
    marker_m: float = 0.0
    dictionary: str = ""
    source: str = "<board>"

    # ------------------------------------------------------------------ geometry
    @property
    def inner_corners(self) -> tuple[int, int]:
        """(nx, ny): corners along x and y."""
        return (self.squares[0] - 1, self.squares[1] - 1)

    @property
    def n_corners(self) -> int:
        nx, ny = self.inner_corners
        return nx * ny

    def object_points(self) -> np.ndarray:
        """(N, 3) float64, meters, board frame: corner ``i`` at ``(i % nx, i // nx, 0) * square_m``.

        Index i is the charuco corner id, or the index in ``findChessboardCornersSB``'s output.
        """
        nx, ny = self.inner_corners
        j, i = np.mgrid[0:ny, 0:nx]
        return np.stack([i.ravel(), j.ravel(), np.zeros(nx * ny)], axis=1) * self.square_m

    @property
    def centre(self) -> np.ndarray:
        """(3,) float64, meters, board frame: the centre of the corner grid (= of the squares)."""
        nx, ny = self.inner_corners
        return np.array([(nx - 1) / 2, (ny - 1) / 2, 0.0]) * self.square_m

    @property
    def extent_m(self) -> tuple[float, float]:
        """Printed area (width, height) in meters (all squares)."""
        return (self.squares[0] * self.square_m, self.squares[1] * self.square_m)

    # ------------------------------------------------------------------ OpenCV objects
    def aruco_dictionary(self):
        return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))

    def cv_board(self):
        """The ``cv2.aruco.CharucoBoard`` (charuco only)."""
        if self.type != "charuco":
            raise ValueError("cv_board: only charuco boards have an aruco board")
        return cv2.aruco.CharucoBoard(tuple(int(s) for s in self.squares), float(self.square_m), float(self.marker_m),
                                      self.aruco_dictionary())

    # ------------------------------------------------------------------ printing
    def printed_image(self, px_per_square: int = 100, margin_squares: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
        """The printable image and its mapping from the board frame.

        Returns
        -------
        image : (H, W) uint8, white margin around the squares.
        A : (2, 3) float64 affine map, board-frame (x, y) meters -> image pixel (u, v), pixel centre
            convention (pixel (0, 0) is the centre of the top-left pixel).
        """
        px = int(px_per_square)
        margin = int(round(margin_squares * px))
        sx, sy = self.squares
        w, h = sx * px + 2 * margin, sy * px + 2 * margin
        if self.type == "charuco":
            inner = self.cv_board().generateImage((sx * px, sy * px), marginSize=0, borderBits=1)
        else:
            j, i = np.mgrid[0:sy * px, 0:sx * px] // px
            inner = np.where((i + j) % 2 == 0, 0, 255).astype(np.uint8)  # square (0, 0) black
        image = np.full((h, w), 255, np.uint8)
        image[margin:margin + sy * px, margin:margin + sx * px] = inner
        ppm = px / self.square_m
        # corner 0 lies one square in from the squares' outer corner; the outer corner is at
        # pixel coordinate margin - 0.5 (edge of the pixel whose centre is `margin`).
        off = margin - 0.5 + px
        A = np.array([[ppm, 0.0, off], [0.0, ppm, off]])
        return image, A


#: The shipped ``calib/charuco_7x5.yaml`` (7 x 5 squares of 0.20 m, DICT_4X4_250), for code that
#: runs outside the repository (e.g. ``scapecap synth`` giving a take its board images).
DEFAULT_BOARD = {"format_version": 1, "type": "charuco", "squares": [7, 5], "square_m": 0.2, "marker_m": 0.15,
                 "dictionary": "DICT_4X4_250"}


def default_board() -> Board:
    """The default ChArUco board (same as ``calib/charuco_7x5.yaml``)."""
    return board_from_dict(DEFAULT_BOARD, "<default charuco_7x5>")


def read_board(path) -> Board:
    """Read a board definition ``calib/*.yaml`` (DESIGN.md); InputError naming file and field."""
    path = Path(path)
    doc = read_yaml(path)
    if not isinstance(doc, dict):
        raise InputError(f"{path}: expected a mapping with 'type' (charuco or checkerboard)")
    return board_from_dict(doc, str(path))


def board_from_dict(doc: dict, source: str = "<board>") -> Board:
    """A :class:`Board` from a parsed board document; InputError naming ``source`` and the field."""
    version = doc.get("format_version", FORMAT_VERSION)
    if version != FORMAT_VERSION:
        raise InputError(f"{source}: format_version: expected {FORMAT_VERSION}; got {version!r}")
    kind = doc.get("type")
    if kind not in BOARD_TYPES:
        raise InputError(f"{source}: type: expected one of {', '.join(BOARD_TYPES)}; got {kind!r}")

    def pair(key):
        v = doc.get(key)
        if (not isinstance(v, (list, tuple)) or len(v) != 2
                or not all(isinstance(x, int) and not isinstance(x, bool) for x in v)):
            raise InputError(f"{source}: {key}: expected two integers; got {v!r}")
        return tuple(v)

    def length(key):
        if key not in doc:
            raise InputError(f"{source}: missing key '{key}'")
        v = doc[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0:
            raise InputError(f"{source}: {key}: expected a positive length in meters; got {v!r}")
        if v > 10:
            raise InputError(f"{source}: {key}: {v} m is not a plausible board size (meters expected, not mm)")
        return float(v)

    square = length("square_m")
    if kind == "checkerboard":
        if "inner_corners" not in doc:
            raise InputError(f"{source}: missing key 'inner_corners' (checkerboard)")
        nx, ny = pair("inner_corners")
        if min(nx, ny) < 3:
            raise InputError(f"{source}: inner_corners: need at least 3 x 3; got {[nx, ny]}")
        if (nx + ny) % 2 == 0:
            raise InputError(f"{source}: inner_corners: {[nx, ny]} is ambiguous under a half turn; "
                             "use one even and one odd count (e.g. [9, 6])")
        return Board("checkerboard", (nx + 1, ny + 1), square, 0.0, "", source)
    if "squares" not in doc:
        raise InputError(f"{source}: missing key 'squares' (charuco)")
    sx, sy = pair("squares")
    if min(sx, sy) < 3:
        raise InputError(f"{source}: squares: need at least 3 x 3; got {[sx, sy]}")
    marker = length("marker_m")
    if marker >= square:
        raise InputError(f"{source}: marker_m: {marker} must be smaller than square_m {square}")
    name = doc.get("dictionary")
    if not isinstance(name, str) or not name.startswith("DICT_") or not hasattr(cv2.aruco, name):
        raise InputError(f"{source}: dictionary: not an OpenCV aruco dictionary name; got {name!r} (e.g. DICT_4X4_250)")
    board = Board("charuco", (sx, sy), square, marker, name, source)
    n_markers = (sx * sy) // 2
    size = board.aruco_dictionary().bytesList.shape[0]
    if n_markers > size:
        raise InputError(f"{source}: dictionary: {name} has {size} markers; the board needs {n_markers}")
    return board


def board_document(board: Board) -> dict:
    """The YAML document of a board (inverse of :func:`board_from_dict`)."""
    doc = {"format_version": FORMAT_VERSION, "type": board.type}
    if board.type == "checkerboard":
        doc["inner_corners"] = list(board.inner_corners)
        doc["square_m"] = board.square_m
    else:
        doc.update(squares=list(board.squares), square_m=board.square_m, marker_m=board.marker_m,
                   dictionary=board.dictionary)
    return doc


def write_board_image(path, board: Board, px_per_square: int = 100, margin_squares: float = 0.5) -> Path:
    """Write the printable board picture (PNG). Print it so that one square measures ``square_m``."""
    image, _ = board.printed_image(px_per_square, margin_squares)
    return write_image(path, image)
