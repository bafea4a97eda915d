"""A small contact-sheet picture of body meshes (for checking poses and shapes by eye).

A CPU painter's-algorithm renderer (triangles sorted far to near, filled one by one with
``cv2.fillConvexPoly``): slow-ish (~0.1 s a view) but with no OpenGL needed.
"""

from __future__ import annotations

import numpy as np

_PALETTE = np.array([
    [200, 200, 200], [70, 130, 180], [240, 200, 160], [60, 180, 75], [255, 225, 25],
    [245, 130, 48], [0, 130, 200], [145, 30, 180], [70, 240, 240], [230, 25, 75],
    [210, 245, 60], [250, 190, 190], [0, 128, 128], [170, 110, 40], [128, 128, 0]],
    dtype=np.float64)


def render_view(vertices, faces, face_labels=None, azimuth=0.0, size_hw=(320, 200),
                extent=None):
    """Orthographic, flat-shaded picture of one mesh seen from the front, turned by ``azimuth``.

    Parameters
    ----------
    vertices : (V, 3) float, meters, world frame (+Z up, subject facing -Y)
    faces : (F, 3) int
    face_labels : (F,) int, optional, colours per part
    azimuth : float, radians, rotation of the camera about +Z (0: looking at the front)
    size_hw : (height, width) pixels
    extent : (xmin, xmax, zmin, zmax), optional, the world window (default: fit the mesh)

    Returns
    -------
    (H, W, 3) uint8 BGR image
    """
    import cv2

    v = np.asarray(vertices, dtype=np.float64)
    c, s = np.cos(azimuth), np.sin(azimuth)
    # camera axes: right, depth (away from the viewer), up
    right = np.array([c, s, 0.0])
    depth = np.array([-s, c, 0.0])
    u, d, z = v @ right, v @ depth, v[:, 2]
    h, w = size_hw
    if extent is None:
        extent = (u.min(), u.max(), z.min(), z.max())
    x0, x1, z0, z1 = extent
    scale = 0.92 * min(w / max(x1 - x0, 1e-6), h / max(z1 - z0, 1e-6))
    px = (u - 0.5 * (x0 + x1)) * scale + w / 2
    py = h / 2 - (z - 0.5 * (z0 + z1)) * scale
    img = np.full((h, w, 3), 255, np.uint8)
    f = np.asarray(faces)
    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
    facing = n @ depth < 0  # outward normal towards the viewer
    light = np.clip(-(n @ (0.8 * depth - 0.3 * right + 0.5 * np.array([0, 0, 1.0]))), 0.15, 1)
    base = _PALETTE[np.asarray(face_labels) % len(_PALETTE)] if face_labels is not None else \
        np.full((len(f), 3), 190.0)
    col = (base * light[:, None])[:, ::-1]
    order = np.argsort(-d[f].mean(axis=1))
    pts = np.stack([px, py], axis=1)
    for i in order:
        if facing[i]:
            cv2.fillConvexPoly(img, np.round(pts[f[i]] * 4).astype(np.int32),
                               col[i].tolist(), lineType=cv2.LINE_AA, shift=2)
    return img


def contact_sheet(meshes, faces, face_labels=None, columns=8, size_hw=(240, 150),
                  azimuth=0.0, common_extent=True):
    """Tile pictures of many meshes into one image.

    Parameters
    ----------
    meshes : (N, V, 3) float, meters, world frame
    faces : (F, 3) int
    face_labels : (F,) int, optional
    columns : int
    size_hw : (height, width) of one tile, pixels
    azimuth : float, radians
    common_extent : bool, same world window for all tiles

    Returns
    -------
    (H, W, 3) uint8 BGR
    """
    m = np.asarray(meshes)
    ext = None
    if common_extent:
        r = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
        u = m @ r
        ext = (u.min(), u.max(), m[..., 2].min(), m[..., 2].max())
    tiles = [render_view(x, faces, face_labels, azimuth, size_hw, ext) for x in m]
    rows = -(-len(tiles) // columns)
    h, w = size_hw
    out = np.full((rows * h, columns * w, 3), 255, np.uint8)
    for i, t in enumerate(tiles):
        out[(i // columns) * h:(i // columns + 1) * h, (i % columns) * w:(i % columns + 1) * w] = t
    return out
