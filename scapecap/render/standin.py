"""Stand-in scene for tests and benchmarks: a capsule "body" and a ring of cameras.

Until the SCAPE body exists, a union of closed capsules of similar size and triangle count
(~26.9k triangles for ``'full'``, ~3.5k for ``'low'``) has the renderer's costs of a body mesh.
"""

from __future__ import annotations

import numpy as np

from scapecap.geometry.camera import intrinsics, look_at

#: (height, radius, centre) of each capsule, meters, world frame (+Z up): torso, head, legs, arms.
_PARTS = (
    (0.50, 0.17, (0.0, 0.0, 1.10)),
    (0.15, 0.10, (0.0, 0.0, 1.60)),
    (0.70, 0.07, (0.12, 0.0, 0.45)),
    (0.70, 0.07, (-0.12, 0.0, 0.45)),
    (0.55, 0.045, (0.30, 0.0, 1.05)),
    (0.55, 0.045, (-0.30, 0.0, 1.05)),
)
#: trimesh capsule ``count`` per resolution.
_COUNTS = {"full": (56, 40), "low": (24, 12)}


def standin_body(resolution: str = "full"):
    """A closed, outward-CCW capsule body of about a person's size.

    Parameters
    ----------
    resolution : {'full', 'low'}
        'full': 26,880 triangles (like the 26,756 of the MakeHuman body), 'low': 3,456.

    Returns
    -------
    vertices : (V, 3) float64, meters, world frame.
    faces : (F, 3) int64.
    """
    import trimesh

    if resolution not in _COUNTS:
        raise ValueError(f"resolution must be one of {sorted(_COUNTS)}; got {resolution!r}")
    meshes = []
    for h, r, c in _PARTS:
        m = trimesh.creation.capsule(height=h, radius=r, count=list(_COUNTS[resolution]))
        m.apply_translation(c)
        meshes.append(m)
    mesh = trimesh.util.concatenate(meshes)
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def ring_cameras(n: int = 4, size_wh=(640, 480), radius_m: float = 4.0, height_m: float = 1.3,
                 target=(0.0, 0.0, 0.9), focal_px: float | None = None, dist=None, phase: float = 0.3):
    """``n`` cameras on a horizontal circle looking at ``target`` (a studio ring).

    focal_px defaults to 0.94 * width (about 56 degrees horizontal field of view).
    Returns a list of Camera named cam0..cam{n-1}.
    """
    w, h = int(size_wh[0]), int(size_wh[1])
    f = 0.94 * w if focal_px is None else float(focal_px)
    K = intrinsics(f, f, (w - 1) / 2.0, (h - 1) / 2.0)
    cams = []
    for i, ang in enumerate(np.linspace(0.0, 2 * np.pi, n, endpoint=False) + phase):
        eye = (radius_m * np.cos(ang), radius_m * np.sin(ang), height_m)
        cams.append(look_at(f"cam{i}", (w, h), K, eye, target, dist=dist))
    return cams
