"""A CPU reference rasterizer for binary silhouettes (the fallback when no GL context exists).

Coverage rule (the same as OpenGL/Direct3D): a pixel belongs to a triangle when its *centre*
lies strictly inside, or exactly on an edge that is a *top* or *left* edge (top-left rule), so
two triangles sharing an edge never both claim, nor both miss, a pixel centre on it. The
silhouette is the union of all triangles (no even-odd cancellation, unlike ``cv2.fillPoly``
with many polygons, see DESIGN.md).

Pixel (0, 0) is the centre of the top-left pixel (DESIGN.md conventions), so pixel column ``i``
has its centre at ``x = i`` in the camera's pixel coordinates.

Vectorized: triangles are grouped by the size of their pixel bounding box and each group is
tested as one (N, S, S) numpy array, in chunks of bounded memory.
"""

from __future__ import annotations

import numpy as np

#: Upper bound on elements of one (N, S, S) test array (memory ~ 5 arrays of this size).
CHUNK_ELEMENTS = 1 << 21


def rasterize_triangles(tri_px: np.ndarray, image_hw) -> np.ndarray:
    """Union of 2D triangles as a binary mask.

    Parameters
    ----------
    tri_px : (F, 3, 2) float, pixels (x right, y down), pixel centres at integers.
        Non-finite triangles are skipped.
    image_hw : (2,) int
        Height and width of the mask.

    Returns
    -------
    (H, W) bool
    """
    h, w = int(image_hw[0]), int(image_hw[1])
    out = np.zeros((h, w), dtype=bool)
    tri = np.asarray(tri_px, dtype=np.float64)
    if tri.ndim != 3 or tri.shape[1:] != (3, 2):
        raise ValueError(f"tri_px must be (F, 3, 2); got {tri.shape}")
    tri = tri[np.all(np.isfinite(tri), axis=(1, 2))]
    if len(tri) == 0:
        return out
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    area2 = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    keep = area2 != 0
    tri, area2 = tri[keep], area2[keep]
    # orient every triangle so that area2 > 0 (clockwise on screen with y down)
    flip = area2 < 0
    tri[flip] = tri[flip][:, [0, 2, 1]]
    # integer pixel-centre bounding box, clipped to the image
    x0 = np.maximum(np.ceil(tri[..., 0].min(1)), 0).astype(np.int64)
    x1 = np.minimum(np.floor(tri[..., 0].max(1)), w - 1).astype(np.int64)
    y0 = np.maximum(np.ceil(tri[..., 1].min(1)), 0).astype(np.int64)
    y1 = np.minimum(np.floor(tri[..., 1].max(1)), h - 1).astype(np.int64)
    valid = (x1 >= x0) & (y1 >= y0)
    tri, x0, x1, y0, y1 = tri[valid], x0[valid], x1[valid], y0[valid], y1[valid]
    if len(tri) == 0:
        return out
    size = np.maximum(x1 - x0, y1 - y0) + 1
    bucket = np.ceil(np.log2(size)).astype(np.int64)  # S = 2**bucket >= size
    for k in np.unique(bucket):
        idx = np.nonzero(bucket == k)[0]
        s = 1 << int(k)
        per = max(1, CHUNK_ELEMENTS // (s * s))
        for start in range(0, len(idx), per):
            j = idx[start : start + per]
            _fill_group(out, tri[j], x0[j], y0[j], x1[j], y1[j], s)
    return out


def _fill_group(out, tri, x0, y0, x1, y1, s):
    """Rasterize N oriented triangles whose bounding boxes fit in s x s pixels into ``out``."""
    off = np.arange(s)
    px = (x0[:, None] + off)[:, None, :].astype(np.float64)  # (N, 1, S)
    py = (y0[:, None] + off)[:, :, None].astype(np.float64)  # (N, S, 1)
    inside = (px <= x1[:, None, None]) & (py <= y1[:, None, None])
    for i in range(3):
        v0 = tri[:, i]
        v1 = tri[:, (i + 1) % 3]
        dx = (v1[:, 0] - v0[:, 0])[:, None, None]
        dy = (v1[:, 1] - v0[:, 1])[:, None, None]
        # edge function, > 0 inside for area2 > 0
        e = dx * (py - v0[:, 1][:, None, None]) - dy * (px - v0[:, 0][:, None, None])
        owner = (dy < 0) | ((dy == 0) & (dx > 0))  # top or left edge (y down, clockwise)
        inside &= (e > 0) | ((e == 0) & owner)
    n, yy, xx = np.nonzero(inside)
    out[y0[n] + yy, x0[n] + xx] = True


def cull_back_faces(tri_px: np.ndarray) -> np.ndarray:
    """Keep triangles that face the camera, for meshes with outward counter-clockwise faces.

    tri_px : (F, 3, 2) pixels (y down) -> (F', 3, 2). An outward CCW face seen from outside
    appears clockwise on a y-down screen, i.e. with positive ``area2``.
    """
    a, b, c = tri_px[:, 0], tri_px[:, 1], tri_px[:, 2]
    area2 = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    return tri_px[area2 > 0]


def render_silhouette_cpu(camera, vertices: np.ndarray, faces: np.ndarray, cull: bool = True) -> np.ndarray:
    """Silhouette of a mesh in one ideal (undistorted) camera view.

    Parameters
    ----------
    camera : scapecap.geometry.camera.Camera
        Its K, R, t and image size; distortion is ignored (ideal pinhole, as the GL renderer).
    vertices : (V, 3) float, meters, world frame.
    faces : (F, 3) int, outward counter-clockwise when ``cull`` is True.
    cull : bool
        Drop back faces first (exact for closed meshes, about half the work).

    Returns
    -------
    (H, W) bool. Triangles with a vertex at or behind the camera plane are skipped.
    """
    px = camera.project(np.asarray(vertices, dtype=np.float64), distort=False)
    tri = px[np.asarray(faces)]
    if cull:
        tri = cull_back_faces(tri[np.all(np.isfinite(tri), axis=(1, 2))])
    return rasterize_triangles(tri, (camera.height, camera.width))
