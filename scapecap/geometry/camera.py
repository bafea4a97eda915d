"""The pinhole camera with OpenCV's lens distortion model.

Frames and conventions (DESIGN.md): world right-handed, +Z up, meters; camera frame OpenCV
(x right, y down, z forward), ``x_cam = R @ x_world + t``; pixel (0, 0) is the centre of the
top-left pixel. Only :meth:`Camera.opengl_projection` converts to OpenGL conventions.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

#: Distortion vector lengths accepted (OpenCV: k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4]]]; also
#: k1 alone or k1 k2, radial only, as simpler tools write them; and 14, OpenCV's tilted-sensor
#: model, when its two tilt angles are 0).
DIST_LENGTHS = (0, 1, 2, 4, 5, 8, 12, 14)
#: Tolerance on ``R @ R.T == I`` and ``det(R) == 1``.
ORTHONORMAL_TOL = 1e-6


def _as_matrix(value, shape, name):
    a = np.asarray(value, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"{name} must be {shape}; got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return a


@dataclass(frozen=True, eq=False)
class Camera:
    """A calibrated camera.

    Parameters
    ----------
    name : str
        Camera name, as the take's ``frames/<name>/`` folder.
    size_wh : (2,) int
        Image width and height, pixels.
    K : (3, 3) float64
        Intrinsic matrix, pixels.
    dist : (D,) float64
        OpenCV distortion coefficients, D in ``DIST_LENGTHS`` (stored padded to at least 5; 14 stored as 12).
    R : (3, 3) float64
        World -> camera rotation (orthonormal, det +1).
    t : (3,) float64
        World -> camera translation, meters.
    """

    name: str
    size_wh: tuple
    K: np.ndarray
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"camera name must be a non-empty string; got {self.name!r}")
        size = tuple(int(v) for v in np.asarray(self.size_wh).ravel())
        if len(size) != 2 or min(size) <= 0:
            raise ValueError(f"image size must be two positive integers (width, height); got {self.size_wh!r}")
        K = _as_matrix(self.K, (3, 3), "K")
        if K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0, 0, 1]) or K[1, 0] != 0 or K[2, 0] != 0:
            raise ValueError("K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0")
        dist = np.asarray(self.dist, dtype=np.float64).ravel()
        if dist.size not in DIST_LENGTHS:
            raise ValueError(f"dist must have one of {DIST_LENGTHS} coefficients; got {dist.size}")
        if not np.all(np.isfinite(dist)):
            raise ValueError("dist contains NaN or infinite values")
        if dist.size == 14:
            if np.any(dist[12:] != 0):
                raise ValueError("dist: the tilted-sensor model (14 coefficients with tilt angles) is not supported")
            dist = dist[:12]
        if dist.size < 5:
            dist = np.concatenate([dist, np.zeros(5 - dist.size)])
        R = _as_matrix(self.R, (3, 3), "R")
        if np.abs(R @ R.T - np.eye(3)).max() > ORTHONORMAL_TOL or abs(np.linalg.det(R) - 1) > ORTHONORMAL_TOL:
            raise ValueError("R is not a rotation (orthonormal with determinant +1)")
        t = np.asarray(self.t, dtype=np.float64).ravel()
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise ValueError(f"t must be 3 finite numbers; got shape {t.shape}")
        for key, value in (("size_wh", size), ("K", K), ("dist", dist), ("R", R), ("t", t)):
            if isinstance(value, np.ndarray):
                value.setflags(write=False)
            object.__setattr__(self, key, value)

    # ------------------------------------------------------------------ basic geometry
    @property
    def width(self) -> int:
        return self.size_wh[0]

    @property
    def height(self) -> int:
        return self.size_wh[1]

    @property
    def center(self) -> np.ndarray:
        """(3,) float64, meters, world frame: the optical centre ``-R.T @ t``."""
        return -self.R.T @ self.t

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.dist != 0))

    def replace(self, **changes) -> "Camera":
        """A copy with some fields changed (``name``, ``size_wh``, ``K``, ``dist``, ``R``, ``t``)."""
        values = dict(name=self.name, size_wh=self.size_wh, K=self.K, dist=self.dist, R=self.R, t=self.t)
        values.update(changes)
        return Camera(**values)

    def scaled(self, factor: float) -> "Camera":
        """The same camera for an image resized by ``factor`` (e.g. 0.5 for 320x240 from 640x480).

        Pixel centres map as ``u' = factor * (u + 0.5) - 0.5``.
        """
        return self.resized((int(round(self.width * factor)), int(round(self.height * factor))))

    def resized(self, size_wh) -> "Camera":
        """The same camera for its image resized to ``size_wh`` = (w, h) pixels, each axis by its
        own factor ``sx = w / width``, ``sy = h / height``; pixel centres map as
        ``u' = sx * (u + 0.5) - 0.5`` (and likewise v). Distortion is unchanged (it acts on
        normalized coordinates)."""
        w, h = (int(v) for v in size_wh)
        sx, sy = w / self.width, h / self.height
        K = self.K.copy()
        K[0, 0] *= sx
        K[0, 1] *= sx
        K[0, 2] = sx * (K[0, 2] + 0.5) - 0.5
        K[1, 1] *= sy
        K[1, 2] = sy * (K[1, 2] + 0.5) - 0.5
        return self.replace(size_wh=(w, h), K=K)

    def to_camera(self, points_world: np.ndarray) -> np.ndarray:
        """World points to the camera frame.

        points_world : (..., 3) float, meters, world frame -> (..., 3) float64, camera frame.
        """
        p = np.asarray(points_world, dtype=np.float64)
        return p @ self.R.T + self.t  # x_cam = R x + t

    # ------------------------------------------------------------------ projection
    def distort_normalized(self, xy: np.ndarray) -> np.ndarray:
        """Apply OpenCV's distortion to normalized coordinates.

        xy : (..., 2) float, ideal normalized coordinates (X/Z, Y/Z) -> (..., 2) distorted ones.
        """
        d = np.zeros(12)
        d[: self.dist.size] = self.dist
        k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = d
        x, y = xy[..., 0], xy[..., 1]
        r2 = x * x + y * y
        r4 = r2 * r2
        r6 = r4 * r2
        radial = (1 + k1 * r2 + k2 * r4 + k3 * r6) / (1 + k4 * r2 + k5 * r4 + k6 * r6)
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) + s1 * r2 + s2 * r4
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y + s3 * r2 + s4 * r4
        return np.stack([xd, yd], axis=-1)

    def project(self, points_world: np.ndarray, distort: bool = True) -> np.ndarray:
        """Project world points to pixels (equal to ``cv2.projectPoints``).

        Parameters
        ----------
        points_world : (..., 3) float, meters, world frame.
        distort : bool
            False gives the ideal (undistorted) pinhole projection.

        Returns
        -------
        (..., 2) float64 pixels; points at or behind the camera plane give NaN.
        """
        pc = self.to_camera(points_world)
        z = pc[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = pc[..., :2] / z[..., None]
        xy[z <= 0] = np.nan
        if distort and self.has_distortion:
            xy = self.distort_normalized(xy)
        K = self.K
        u = K[0, 0] * xy[..., 0] + K[0, 1] * xy[..., 1] + K[0, 2]
        v = K[1, 1] * xy[..., 1] + K[1, 2]
        return np.stack([u, v], axis=-1)

    def depth(self, points_world: np.ndarray) -> np.ndarray:
        """(..., 3) world points -> (...,) depth along the optical axis, meters."""
        return self.to_camera(points_world)[..., 2]

    def undistort_points(self, pixels: np.ndarray) -> np.ndarray:
        """Distorted pixels to ideal (undistorted) pixels of the same K.

        pixels : (N, 2) float pixels -> (N, 2) float64 pixels (Gauss-Newton inversion of the
        distortion, converged to ~1e-9 px within the image).
        """
        px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        if not self.has_distortion or px.size == 0:
            return px.copy()
        Kinv = np.linalg.inv(self.K)
        target = np.c_[px, np.ones(len(px))] @ Kinv.T  # distorted normalized coordinates
        target = target[:, :2]
        norm = target.copy()
        eps = 1e-7
        for _ in range(20):  # Gauss-Newton on distort(norm) = target, 2x2 Jacobian per point
            f = self.distort_normalized(norm) - target
            if np.nanmax(np.abs(f)) < 1e-15:
                break
            jx = (self.distort_normalized(norm + [eps, 0]) - self.distort_normalized(norm - [eps, 0])) / (2 * eps)
            jy = (self.distort_normalized(norm + [0, eps]) - self.distort_normalized(norm - [0, eps])) / (2 * eps)
            det = jx[:, 0] * jy[:, 1] - jy[:, 0] * jx[:, 1]
            dx = (jy[:, 1] * f[:, 0] - jy[:, 0] * f[:, 1]) / det
            dy = (-jx[:, 1] * f[:, 0] + jx[:, 0] * f[:, 1]) / det
            norm = norm - np.stack([dx, dy], axis=1)
        K = self.K
        return np.stack([K[0, 0] * norm[:, 0] + K[0, 1] * norm[:, 1] + K[0, 2], K[1, 1] * norm[:, 1] + K[1, 2]], axis=-1)

    def rays(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Back-project (distorted) pixels to rays in the world.

        pixels : (N, 2) float pixels.

        Returns
        -------
        origins : (N, 3) float64, meters, world frame (the camera centre).
        directions : (N, 3) float64, unit vectors, world frame.
        """
        ideal = self.undistort_points(pixels)
        Kinv = np.linalg.inv(self.K)
        d_cam = np.concatenate([ideal, np.ones((len(ideal), 1))], axis=1) @ Kinv.T
        d = d_cam @ self.R  # R.T @ d_cam
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return np.broadcast_to(self.center, d.shape).copy(), d

    # ------------------------------------------------------------------ images
    def undistort_maps(self) -> tuple[np.ndarray, np.ndarray]:
        """Maps for ``cv2.remap`` from a distorted image to the ideal image of the same K and size.

        Returns (map_x, map_y), each (H, W) float32. Callers cache them (they depend on the camera only).
        """
        return cv2.initUndistortRectifyMap(self.K, self.dist, None, self.K, self.size_wh, cv2.CV_32FC1)

    def undistort_image(self, image: np.ndarray, maps=None) -> np.ndarray:
        """An image (H, W[, C]) as an ideal pinhole camera with the same K would see it (bilinear)."""
        mx, my = maps if maps is not None else self.undistort_maps()
        return cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)

    def undistort_mask(self, mask: np.ndarray, maps=None) -> np.ndarray:
        """A binary mask (H, W) bool/uint8 undistorted with nearest-neighbour sampling -> (H, W) bool."""
        mx, my = maps if maps is not None else self.undistort_maps()
        m = np.asarray(mask).astype(np.uint8)
        return cv2.remap(m, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT) > 0

    # ------------------------------------------------------------------ OpenGL
    def opengl_projection(self, near: float = 0.05, far: float = 50.0) -> np.ndarray:
        """The OpenGL model-view-projection matrix of the ideal (undistorted) camera.

        ``clip = P @ V @ [x_world, 1]`` with ``V = diag(1, -1, -1, 1) @ [R | t]`` (OpenCV camera to
        OpenGL eye: y and z flipped) and, for image size (w, h),

            P = [[2 fx / w, -2 s / w, 1 - 2 (cx + 0.5) / w, 0],
                 [0,         2 fy / h, 2 (cy + 0.5) / h - 1, 0],
                 [0, 0, -(far + near) / (far - near), -2 far near / (far - near)],
                 [0, 0, -1, 0]]

        so that pixel u (centre convention) lands at window x = u + 0.5 and the image comes out
        upright in GL (window row 0 at the bottom): flip rows after ``glReadPixels``.

        Returns (4, 4) float64, row-major (transpose for a column-major GL uniform).
        """
        w, h = self.size_wh
        fx, s, cx = self.K[0]
        fy, cy = self.K[1, 1], self.K[1, 2]
        P = np.array(
            [
                [2 * fx / w, -2 * s / w, 1 - 2 * (cx + 0.5) / w, 0],
                [0, 2 * fy / h, 2 * (cy + 0.5) / h - 1, 0],
                [0, 0, -(far + near) / (far - near), -2 * far * near / (far - near)],
                [0, 0, -1, 0],
            ]
        )
        V = np.eye(4)
        V[:3, :3] = self.R
        V[:3, 3] = self.t
        V = np.diag([1.0, -1.0, -1.0, 1.0]) @ V
        return P @ V


def look_at(name: str, size_wh, K, eye, target, up=(0.0, 0.0, 1.0), dist=None) -> Camera:
    """A camera at ``eye`` looking at ``target`` (world frame, meters), image up along ``up``."""
    eye = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, dtype=np.float64))
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: viewing direction is parallel to up")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return Camera(name, tuple(size_wh), K, np.zeros(5) if dist is None else dist, R, -R @ eye)


def intrinsics(fx: float, fy: float, cx: float, cy: float, skew: float = 0.0) -> np.ndarray:
    """(3, 3) float64 K from focal lengths and principal point, pixels."""
    return np.array([[fx, skew, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def camera_scales(scale, n: int) -> tuple:
    """Per-camera image scales: ``scale`` (one float for all ``n`` cameras, or ``n`` floats),
    as a tuple of ``n`` positive floats."""
    arr = np.atleast_1d(np.asarray(scale, dtype=np.float64))
    if arr.ndim != 1 or arr.size not in (1, n):
        raise ValueError(f"scale must be one number or one per camera ({n}); got {scale!r}")
    if not np.all(arr > 0) or not np.all(np.isfinite(arr)):
        raise ValueError(f"scale must be > 0; got {scale!r}")
    return tuple(float(v) for v in np.broadcast_to(arr, (n,)))


def width_scales(cameras, max_width: float) -> tuple:
    """Per-camera scales that bring each camera wider than ``max_width`` pixels down to it, and
    leave the narrower ones at 1 (``max_width`` <= 0: all 1): each camera on its own, so a rig
    that mixes sizes keeps its small cameras' resolution."""
    return tuple(1.0 if max_width <= 0 or c.width <= max_width else float(max_width) / c.width for c in cameras)


def scaled_cameras(cameras, scales) -> list:
    """``camera.scaled(s)`` for each camera and its scale (the camera itself at 1)."""
    return [c.scaled(s) if s != 1.0 else c for c, s in zip(cameras, scales)]
