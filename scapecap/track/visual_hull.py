"""Visual hull by voxel carving: where the subject stands, how tall it is, which way it faces.

Used to place the cylinder body automatically in the first frame (no markers) and after a lost
track. Conventions (DESIGN.md): world +Z up, floor at z = 0, meters.

A voxel is kept when every camera that sees it (its centre projects inside the image, in front of
the camera) finds foreground within the voxel's projected radius: the test uses each mask's
distance transform, so a coarse grid does not lose thin limbs (coarse pass: slack of the voxel's
circumscribed sphere; fine pass: half a voxel). Voxels seen by fewer than
``min_views`` cameras are dropped. Carving runs coarse to fine: a coarse grid over the whole
capture volume, its largest connected component, then a fine grid over that component's box.

The heading (yaw about +Z) follows the body convention: heading 0 means facing -Y (the
MakeHuman rest pose), ``front = (sin h, -cos h, 0)``. A standing body is wider across the
shoulders than from front to back, so the front direction is the horizontal direction of least
spread of the hull; :func:`heading_candidates` searches the orientations for it and returns it
with its front/back twin (the hull cannot tell them apart).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from scapecap.geometry.camera import Camera
from scapecap.render.cost import distance_transform

#: Default carving volume height above the floor, meters.
VOLUME_TOP_M = 2.5
#: Voxel sides of the coarse and fine passes, meters.
COARSE_VOXEL_M = 0.08
FINE_VOXEL_M = 0.025
#: Voxel side of the slab carved under the hull to find the floor (:func:`floor_height`), meters.
FLOOR_VOXEL_M = 0.01
#: Frames of a take (spread evenly over it, :func:`spread_frames`) whose hulls give the floor.
FLOOR_FRAMES = 5


@dataclass(frozen=True)
class VisualHull:
    """A carved visual hull.

    Attributes
    ----------
    points : (K, 3) float64, meters, world frame
        Centres of the occupied voxels.
    voxel : float
        Voxel side, meters.
    views : int
        Number of cameras that carved.
    """

    points: np.ndarray
    voxel: float
    views: int

    @property
    def empty(self) -> bool:
        return self.points.shape[0] == 0

    @property
    def volume_m3(self) -> float:
        return float(self.points.shape[0] * self.voxel ** 3)

    @property
    def centroid(self) -> np.ndarray:
        """(3,) mean of the voxel centres, meters, world frame."""
        return self.points.mean(axis=0)

    @property
    def height(self) -> float:
        """Top of the hull above the floor (z = 0), meters: the highest voxel centre (the carving
        keeps voxels within half a voxel of the silhouettes' cone, so this is unbiased to ~voxel/2)."""
        return float(self.points[:, 2].max())

    @property
    def bottom(self) -> float:
        return float(self.points[:, 2].min())

    def principal_axes(self) -> tuple[np.ndarray, np.ndarray]:
        """(3,) standard deviations, descending, and (3, 3) axes as columns (PCA of the voxel centres)."""
        d = self.points - self.centroid
        w, v = np.linalg.eigh(d.T @ d / max(len(d), 1))
        order = np.argsort(w)[::-1]
        return np.sqrt(np.maximum(w[order], 0)), v[:, order]


def front_direction(heading: float | np.ndarray) -> np.ndarray:
    """(..., 3) world front direction of a body with yaw ``heading`` (radians): (sin h, -cos h, 0)."""
    h = np.asarray(heading, dtype=np.float64)
    return np.stack([np.sin(h), -np.cos(h), np.zeros_like(h)], axis=-1)


def default_volume(cameras: list[Camera], top: float = VOLUME_TOP_M) -> tuple[np.ndarray, np.ndarray]:
    """Box (lower (3,), upper (3,)) to carve in: the floor region the cameras look at.

    Each optical axis is met with the floor (or, for a camera looking up or level, its closest point
    to the vertical line through the cameras' mean position); the box spans those points, padded by
    1 m, and is clipped to lie within the cameras' horizontal ring.
    """
    centers = np.array([c.center for c in cameras])
    mid = centers.mean(axis=0)
    hits = []
    for c in cameras:
        axis = c.R[2]  # optical axis in the world
        if axis[2] < -1e-3:
            s = -c.center[2] / axis[2]
        else:
            d = mid[:2] - c.center[:2]
            s = max(float(d @ axis[:2]) / max(float(axis[:2] @ axis[:2]), 1e-9), 0.0)
        hits.append(c.center + s * axis)
    hits = np.array(hits)
    lo = hits[:, :2].min(axis=0) - 1.0
    hi = hits[:, :2].max(axis=0) + 1.0
    if len(cameras) >= 2:
        lo = np.maximum(lo, centers[:, :2].min(axis=0))
        hi = np.minimum(hi, centers[:, :2].max(axis=0))
        bad = lo >= hi
        lo[bad], hi[bad] = hits[:, :2].min(axis=0)[bad] - 1.0, hits[:, :2].max(axis=0)[bad] + 1.0
    return np.array([lo[0], lo[1], 0.0]), np.array([hi[0], hi[1], top])


def _grid(lower, upper, voxel):
    axes = [np.arange(lo + 0.5 * voxel, hi, voxel) for lo, hi in zip(lower, upper)]
    shape = tuple(len(a) for a in axes)
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return pts, shape


def mask_distance_maps(masks) -> list:
    """Per camera the distance (pixels) to the mask's foreground, (H, W) float32 (3x3 chamfer),
    or None for a missing or empty mask: what :func:`carve_points` reads."""
    return _distance_maps([m if (m is not None and np.any(m)) else None for m in masks])


def _distance_maps(masks):
    out = []
    for m in masks:
        if m is None:
            out.append(None)
            continue
        bg = np.where(np.asarray(m, dtype=bool), 0, 255).astype(np.uint8)
        out.append(distance_transform(bg, 3))
    return out


def carve_points(points: np.ndarray, cameras: list[Camera], distance_maps, radius: float,
                 min_views: int = 2) -> np.ndarray:
    """(K,) bool: which voxel centres (K, 3) survive carving (module docstring).

    ``radius`` (meters) is the slack around each centre: foreground within its projection keeps it.
    """
    keep = np.ones(points.shape[0], dtype=bool)
    seen = np.zeros(points.shape[0], dtype=np.int32)
    for cam, dmap in zip(cameras, distance_maps):
        if dmap is None:
            continue
        depth = cam.depth(points)
        front = depth > 0.05
        uv = np.nan_to_num(cam.project(points), nan=-1.0, posinf=-1.0, neginf=-1.0)
        uv = np.clip(uv, -1.0, 1e6)
        u = np.round(uv[:, 0]).astype(np.int64)
        v = np.round(uv[:, 1]).astype(np.int64)
        h, w = dmap.shape
        inside = front & (u >= 0) & (u < w) & (v >= 0) & (v < h)
        seen += inside
        r_pix = cam.K[0, 0] * radius / np.maximum(depth, 1e-6) + 0.75
        d = np.full(points.shape[0], np.inf)
        d[inside] = dmap[v[inside], u[inside]]
        keep &= ~inside | (d <= r_pix)
    return keep & (seen >= min_views)


def carve(cameras: list[Camera], masks, volume=None, coarse: float = COARSE_VOXEL_M,
          fine: float = FINE_VOXEL_M, min_views: int = 2, distance_maps=None) -> VisualHull:
    """Visual hull of one frame's masks.

    Parameters
    ----------
    cameras : list of Camera, C
    masks : list of C (H, W) bool arrays or None (a camera without a mask does not carve)
    volume : (lower (3,), upper (3,)), optional
        Box to carve in, meters, world frame; default :func:`default_volume`.
    coarse, fine : float
        Voxel sides of the two passes, meters.
    min_views : int
        A voxel must be seen by at least this many cameras with masks (capped at their number).
    distance_maps : list of C (H, W) float32 or None, optional
        The masks' :func:`mask_distance_maps`, when the caller has them already.

    Returns
    -------
    VisualHull
        Fine voxels of the largest connected component (empty if nothing survives).
    """
    if len(masks) != len(cameras):
        raise ValueError(f"need one mask (or None) per camera: {len(cameras)} cameras, {len(masks)} masks")
    for cam, m in zip(cameras, masks):
        if m is not None and np.shape(m) != (cam.height, cam.width):
            raise ValueError(f"mask of camera '{cam.name}' must be ({cam.height}, {cam.width}); got {np.shape(m)}")
    views = sum(m is not None and bool(np.any(m)) for m in masks)
    min_views = max(1, min(min_views, views))
    lower, upper = default_volume(cameras) if volume is None else (np.asarray(volume[0], float), np.asarray(volume[1], float))
    dmaps = mask_distance_maps(masks) if distance_maps is None else distance_maps
    if views == 0:
        return VisualHull(np.zeros((0, 3)), fine, 0)
    pts, shape = _grid(lower, upper, coarse)
    occ = carve_points(pts, cameras, dmaps, 0.5 * np.sqrt(3) * coarse, min_views).reshape(shape)
    labels, n = ndimage.label(occ)
    if n == 0:
        return VisualHull(np.zeros((0, 3)), fine, views)
    sizes = ndimage.sum(occ, labels, index=np.arange(1, n + 1))
    comp = pts.reshape(shape + (3,))[labels == (1 + int(np.argmax(sizes)))]
    lo = np.maximum(comp.min(axis=0) - coarse, lower)
    hi = np.minimum(comp.max(axis=0) + coarse, upper)
    pts, shape = _grid(lo, hi, fine)
    occ = carve_points(pts, cameras, dmaps, 0.5 * fine, min_views).reshape(shape)
    labels, n = ndimage.label(occ)
    if n == 0:
        return VisualHull(np.zeros((0, 3)), fine, views)
    sizes = ndimage.sum(occ, labels, index=np.arange(1, n + 1))
    keep = labels == (1 + int(np.argmax(sizes)))
    return VisualHull(pts.reshape(shape + (3,))[keep], fine, views)


def heading_candidates(hull: VisualHull, n_angles: int = 72) -> np.ndarray:
    """Two headings (radians, front/back twins) from a search over ``n_angles`` orientations.

    For each heading h in [0, pi) the spread of the hull's horizontal coordinates along
    ``front_direction(h)`` is measured; the heading of least spread and that heading + pi are
    returned (the body is thinner front to back than across the shoulders).
    """
    if hull.empty:
        raise ValueError("the visual hull is empty")
    xy = hull.points[:, :2] - hull.centroid[:2]
    h = np.arange(n_angles) * np.pi / n_angles
    spread = np.var(xy @ front_direction(h)[:, :2].T, axis=0)
    best = float(h[int(np.argmin(spread))])
    return np.array([best, best + np.pi])


def spread_frames(names: list, n: int = FLOOR_FRAMES) -> list:
    """Up to ``n`` of ``names``, spread evenly over them (the first and last among them), in order."""
    if not names:
        return []
    return [names[i] for i in sorted({int(round(x)) for x in np.linspace(0, len(names) - 1, min(n, len(names)))})]


def whole_in_view(mask) -> bool:
    """Whether a (H, W) bool mask (or None) holds a silhouette that touches no image border."""
    if mask is None or not np.any(mask):
        return False
    m = np.asarray(mask, dtype=bool)
    return not (m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any())


def floor_height(cameras: list[Camera], frames_masks, half_width: float = 1.5, half_height: float = 2.5,
                 min_height: float = 0.8) -> tuple[float, list[float]]:
    """Height of the floor under a standing or walking subject, in a world whose +Z is up.

    Only the views whose silhouette touches no image border carve (:func:`whole_in_view`): a
    camera that cuts the feet off would put the floor at its cut. A frame with fewer than two
    such views is skipped. Each frame's visual hull is carved in a box around the rig's
    convergence point (:func:`scapecap.geometry.world.convergence_point`, ``+-half_width`` across,
    ``+-half_height`` up and down; the floor need not be at z = 0). The hull's lowest layer is
    carved again in a slab of 1 cm voxels (:data:`FLOOR_VOXEL_M`); a kept centre lies within half
    a voxel outside the silhouettes' cone, so the soles are the lowest kept centre plus half a
    voxel. The floor is the median of the frames' soles (at least one foot is down in most frames
    of a walk). On synthetic takes it comes out 0.5-2 cm low: the hull reaches a little below
    the soles.

    Parameters
    ----------
    cameras : list of Camera, C, in a z-up world.
    frames_masks : iterable of per-frame lists of C (H, W) bool masks (or None).
    min_height : a hull lower than this (meters) is not a person: that frame is skipped.

    Returns
    -------
    (floor_z, soles) : the floor's z (meters, world frame) and each used frame's sole height.
        Raises ValueError when no frame gives a hull.
    """
    from scapecap.geometry.world import convergence_point

    centre = convergence_point(cameras)
    span = np.array([half_width, half_width, half_height])
    volume = (centre - span, centre + span)
    soles = []
    for masks in frames_masks:
        masks = [m if whole_in_view(m) else None for m in masks]
        if sum(m is not None for m in masks) < 2:
            continue
        dmaps = mask_distance_maps(masks)
        hull = carve(cameras, masks, volume, distance_maps=dmaps)
        if hull.empty or hull.height - hull.bottom < min_height:
            continue
        # the lowest 2.5 cm voxel only brackets the soles: carve a 1 cm slab around it
        low = hull.points[hull.points[:, 2] < hull.bottom + 0.5 * hull.voxel]
        lo = np.append(low[:, :2].min(axis=0) - hull.voxel, hull.bottom - 2.0 * hull.voxel)
        hi = np.append(low[:, :2].max(axis=0) + hull.voxel, hull.bottom + 2.0 * hull.voxel)
        pts, _ = _grid(lo, hi, FLOOR_VOXEL_M)
        keep = carve_points(pts, cameras, dmaps, 0.5 * FLOOR_VOXEL_M, min(2, hull.views))
        if not keep.any():
            continue
        # a kept centre lies within the slack (half a slab voxel) of the silhouettes' cone
        soles.append(float(pts[keep, 2].min()) + 0.5 * FLOOR_VOXEL_M)
    if not soles:
        raise ValueError("no frame's silhouettes carve a person-sized visual hull (from two or more views that "
                         "see the whole silhouette)")
    return float(np.median(soles)), soles
