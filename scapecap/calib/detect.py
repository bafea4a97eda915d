"""Board corner detection: ChArUco (``cv2.aruco.CharucoDetector``) and checkerboards
(``cv2.findChessboardCornersSB``), rejecting partial, collinear and blurred detections.

Corner ids index :meth:`scapecap.calib.board.Board.object_points` (board frame, corner 0 origin).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from scapecap.calib.board import Board

#: Default: a detection needs at least this fraction of the board's corners.
MIN_CORNER_FRACTION = 0.5
#: Default: reject images whose estimated edge blur (Gaussian sigma, pixels) exceeds this.
MAX_BLUR_PX = 2.5


@dataclass(frozen=True)
class Detection:
    """Board corners found in one image.

    ids : (N,) int, corner ids (index into ``board.object_points()``), increasing.
    corners : (N, 2) float64, pixels (distorted image, pixel centre convention).
    blur_px : float, estimated edge blur (Gaussian sigma, pixels).
    """

    ids: np.ndarray
    corners: np.ndarray
    blur_px: float


def _gray(image: np.ndarray) -> np.ndarray:
    if image.ndim == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return np.ascontiguousarray(image)


def _aruco_parameters():
    p = cv2.aruco.DetectorParameters()
    p.adaptiveThreshWinSizeMin = 3
    p.adaptiveThreshWinSizeStep = 4
    p.minMarkerPerimeterRate = 0.01
    return p


def estimate_blur_px(gray: np.ndarray, corners: np.ndarray) -> float:
    """Edge blur of the board region as a Gaussian sigma in pixels.

    A step edge of contrast C blurred by a Gaussian of sigma s has a peak gradient
    C / (s sqrt(2 pi)); C and the peak gradient are robust percentiles inside the convex hull
    of the detected corners. A sharp image reads about 0.7-1 px (pixel sampling and the
    Sobel kernel).
    """
    hull = cv2.convexHull(corners.astype(np.float32).reshape(-1, 1, 2))
    mask = np.zeros(gray.shape, np.uint8)
    cv2.fillConvexPoly(mask, np.round(hull).astype(np.int32), 1)
    x, y, w, h = cv2.boundingRect(np.round(hull).astype(np.int32))
    if w < 4 or h < 4:
        return float("inf")
    g = gray[y:y + h, x:x + w].astype(np.float32)
    m = mask[y:y + h, x:x + w] > 0
    gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3) / 8
    gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3) / 8
    mag = np.hypot(gx, gy)[m]
    vals = g[m]
    if mag.size < 16:
        return float("inf")
    contrast = np.percentile(vals, 95) - np.percentile(vals, 5)
    peak = np.percentile(mag, 99)
    if peak <= 0:
        return float("inf")
    return float(contrast / (peak * np.sqrt(2 * np.pi)))


def _fix_checkerboard_order(gray, pts, nx, ny):
    """Reorder checkerboard corners so that corner 0 is next to the black outer square (0, 0)
    and the grid is right-handed in the image (x then y turning clockwise on screen, as the
    printed face seen from the front)."""
    grid = pts.reshape(ny, nx, 2)
    ex, ey = grid[0, 1] - grid[0, 0], grid[1, 0] - grid[0, 0]
    if ex[0] * ey[1] - ex[1] * ey[0] < 0:  # mirrored ordering: reverse the rows' direction
        grid = grid[:, ::-1]

    def outer_square(g):
        return g[0, 0] - 0.5 * (g[0, 1] - g[0, 0]) - 0.5 * (g[1, 0] - g[0, 0])

    def sample(p):
        x, y = int(round(p[0])), int(round(p[1]))
        if not (1 <= x < gray.shape[1] - 1 and 1 <= y < gray.shape[0] - 1):
            return np.nan
        return float(gray[y - 1:y + 2, x - 1:x + 2].mean())

    first = sample(outer_square(grid))
    last = sample(outer_square(grid[::-1, ::-1]))
    if np.isfinite(first) and np.isfinite(last) and first > last:
        grid = grid[::-1, ::-1]
    return grid.reshape(-1, 2)


def detect_board(board: Board, image: np.ndarray, min_corner_fraction: float = MIN_CORNER_FRACTION,
                 max_blur_px: float = MAX_BLUR_PX, detector=None) -> tuple[Detection | None, str]:
    """Find the board's corners in one image.

    Parameters
    ----------
    board : Board
    image : (H, W) or (H, W, 3) uint8 (BGR)
    min_corner_fraction : float
        Reject partial detections with fewer corners than this fraction of the board's.
    max_blur_px : float
        Reject detections whose :func:`estimate_blur_px` exceeds this.
    detector : cv2.aruco.CharucoDetector, optional (reuse across images)

    Returns
    -------
    (Detection, '') or (None, reason) where reason is 'no board', 'partial (k of N corners)',
    'collinear corners' or 'blurred (sigma x.x px)'.
    """
    gray = _gray(image)
    n_all = board.n_corners
    if board.type == "charuco":
        det = detector or make_detector(board)
        corners, ids, _, _ = det.detectBoard(gray)
        if ids is None or len(ids) == 0:
            return None, "no board"
        ids = ids.ravel().astype(int)
        corners = corners.reshape(-1, 2).astype(np.float64)
        order = np.argsort(ids)
        ids, corners = ids[order], corners[order]
    else:
        nx, ny = board.inner_corners
        flags = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
        ok, pts = cv2.findChessboardCornersSB(gray, (nx, ny), flags=flags)
        if not ok or pts is None:
            return None, "no board"
        pts = pts.reshape(-1, 2).astype(np.float32)
        grid = pts.reshape(ny, nx, 2)
        step = float(np.median(np.linalg.norm(np.diff(grid, axis=1), axis=2)))  # square size, px
        win = int(np.clip(0.3 * step, 2, 10))
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-3)
        pts = cv2.cornerSubPix(gray, pts.reshape(-1, 1, 2), (win, win), (-1, -1), crit).reshape(-1, 2)
        corners = _fix_checkerboard_order(gray, pts.astype(np.float64), nx, ny)
        ids = np.arange(n_all)
    if len(ids) < max(6, int(np.ceil(min_corner_fraction * n_all))):
        return None, f"partial ({len(ids)} of {n_all} corners)"
    nx = board.inner_corners[0]
    if len(np.unique(ids % nx)) < 2 or len(np.unique(ids // nx)) < 2:
        return None, "collinear corners"
    blur = estimate_blur_px(gray, corners)
    if blur > max_blur_px:
        return None, f"blurred (sigma {blur:.1f} px)"
    return Detection(ids, corners, blur), ""


def make_detector(board: Board):
    """A reusable ``cv2.aruco.CharucoDetector`` for a charuco board (None for checkerboards)."""
    if board.type != "charuco":
        return None
    return cv2.aruco.CharucoDetector(board.cv_board(), detectorParams=_aruco_parameters())
