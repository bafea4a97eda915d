"""A studio ring of cameras around the subject, and lens distortion really applied to renders.

Frames and conventions: DESIGN.md (world +Z up, floor z = 0, meters; OpenCV camera frame).
The renderer draws an ideal pinhole image with the camera's own K on a canvas padded so that
every pixel of the distorted image has its ideal location inside it; :func:`distort_image`
then resamples it: for each distorted output pixel ``p`` the ideal location is
``Camera.undistort_points(p)`` (so ``Camera.project`` of a world point lands exactly where the
rendered point appears).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from scapecap.geometry.camera import Camera, intrinsics, look_at

#: Default image size (width, height), pixels.
DEFAULT_SIZE_WH = (640, 480)
#: Point every camera looks at (near the body's centre), meters, world frame.
LOOK_AT_M = (0.0, 0.0, 0.85)


def studio_ring(
    n_cameras: int = 4,
    rng: np.random.Generator | None = None,
    size_wh=DEFAULT_SIZE_WH,
    radius_m=(3.2, 3.8),
    height_m=(2.0, 2.5),
    focal_640=(500.0, 600.0),
    k1=(-0.10, -0.05),
) -> list[Camera]:
    """A ring of ``n_cameras`` cameras around the world origin looking at the body centre.

    Parameters
    ----------
    n_cameras : int >= 1
        Cameras, named ``cam0 .. cam{C-1}``, evenly spaced in azimuth (with small random jitter).
    rng : np.random.Generator
        Source of the per-camera jitter (radius, height, focal length, principal point, distortion).
    size_wh : (2,) int
        Image width and height, pixels.
    radius_m, height_m : (2,) float
        Ranges (low, high) of the horizontal distance to the origin and the height, meters.
    focal_640 : (2,) float
        Range of the focal length in pixels for a 640-pixel-wide image (scaled with the width).
    k1 : (2,) float
        Range of the first radial distortion coefficient (barrel: negative).

    Returns
    -------
    list of Camera, in ring order.
    """
    if int(n_cameras) < 1:
        raise ValueError(f"n_cameras must be >= 1; got {n_cameras}")
    rng = np.random.default_rng(0) if rng is None else rng
    w, h = (int(v) for v in size_wh)
    scale = w / 640.0
    phase = rng.uniform(0, 2 * math.pi)
    cams = []
    for i in range(int(n_cameras)):
        az = phase + 2 * math.pi * i / n_cameras + rng.uniform(-0.1, 0.1)
        r = rng.uniform(*radius_m)
        z = rng.uniform(*height_m)
        eye = np.array([r * math.cos(az), r * math.sin(az), z])
        target = np.asarray(LOOK_AT_M) + rng.uniform(-0.05, 0.05, 3)
        f = rng.uniform(*focal_640) * scale
        fy = f * (1 + rng.uniform(-0.003, 0.003))
        cx = (w - 1) / 2 + rng.uniform(-0.01, 0.01) * w
        cy = (h - 1) / 2 + rng.uniform(-0.01, 0.01) * h
        dist = np.array(
            [rng.uniform(*k1), rng.uniform(0.01, 0.03), rng.uniform(-5e-4, 5e-4), rng.uniform(-5e-4, 5e-4), 0.0]
        )
        cams.append(look_at(f"cam{i}", (w, h), intrinsics(f, fy, cx, cy), eye, target, dist=dist))
    return cams


@dataclass(frozen=True, eq=False)
class DistortionWarp:
    """How to turn an ideal render into the camera's distorted image.

    Attributes
    ----------
    render_camera : Camera
        The ideal (distortion-free) camera to render with: same focal lengths, principal point
        shifted by ``offset_xy``, padded canvas size.
    offset_xy : (2,) int
        Canvas padding on the left and top, pixels.
    map_x, map_y : (H, W) float32
        For each distorted output pixel, its location in the padded ideal canvas (``cv2.remap``).
    """

    render_camera: Camera
    offset_xy: tuple
    map_x: np.ndarray
    map_y: np.ndarray


def distortion_warp(camera: Camera, margin_px: int = 2) -> DistortionWarp:
    """The padded ideal render camera and remap maps for ``camera`` (see module docstring)."""
    w, h = camera.size_wh
    v, u = np.mgrid[0:h, 0:w]
    grid = np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float64)
    ideal = camera.undistort_points(grid)  # (H*W, 2) ideal pixels of the same K
    lo = np.floor(ideal.min(axis=0)) - margin_px
    hi = np.ceil(ideal.max(axis=0)) + margin_px
    ox, oy = int(max(0, -lo[0])), int(max(0, -lo[1]))
    cw = int(max(w, hi[0] + 1)) + ox
    ch = int(max(h, hi[1] + 1)) + oy
    K = camera.K.copy()
    K[0, 2] += ox
    K[1, 2] += oy
    render_cam = camera.replace(size_wh=(cw, ch), K=K, dist=np.zeros(5))
    map_x = (ideal[:, 0] + ox).reshape(h, w).astype(np.float32)
    map_y = (ideal[:, 1] + oy).reshape(h, w).astype(np.float32)
    return DistortionWarp(render_cam, (ox, oy), map_x, map_y)


def distort_image(image: np.ndarray, warp: DistortionWarp, interpolation: int = cv2.INTER_LINEAR) -> np.ndarray:
    """Resample an ideal render (padded canvas, (H', W'[, C])) into the distorted image (H, W[, C])."""
    return cv2.remap(image, warp.map_x, warp.map_y, interpolation, borderMode=cv2.BORDER_REPLICATE)
