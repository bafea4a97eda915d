"""A low-resolution mesh for early search iterations (paper section 6.4), as a vertex subset.

Vertex clustering on a regular grid, done once on a template: the vertices in each grid cell
collapse onto one representative *original* vertex (the one nearest the cell's mean), the
triangles are renumbered, and collapsed or duplicate triangles are dropped. Because every
low-resolution vertex is an original vertex, any mesh in correspondence with the template
(every pose and shape of the SCAPE model) gives its low-resolution version as
``vertices[..., index, :]``: no second mesh rebuild. :class:`SilhouetteRenderer` accepts
``vertex_index`` for exactly this.

The result is not guaranteed manifold nor consistently oriented where thin parts (fingers)
collapse, so render it without back-face culling (``winding=None``); at ~3k triangles that is
still cheap.
"""

from __future__ import annotations

import numpy as np


def cluster_vertices(vertices: np.ndarray, faces: np.ndarray, cell_m: float):
    """Grid vertex clustering with original vertices as representatives.

    Parameters
    ----------
    vertices : (V, 3) float, meters (the template, any fixed pose).
    faces : (F, 3) int.
    cell_m : float, grid cell side, meters.

    Returns
    -------
    index : (V',) int64, original vertex indices kept, increasing.
    faces_low : (F', 3) int64, triangles over ``index`` positions (0..V'-1), orientation kept.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if not cell_m > 0:
        raise ValueError(f"cell_m must be > 0; got {cell_m!r}")
    cell = np.floor((v - v.min(axis=0)) / cell_m).astype(np.int64)
    _, label, counts = np.unique(cell, axis=0, return_inverse=True, return_counts=True)
    label = label.ravel()
    means = np.zeros((len(counts), 3))
    np.add.at(means, label, v)
    means /= counts[:, None]
    d = np.linalg.norm(v - means[label], axis=1)
    # representative of each cluster: its vertex nearest the cluster mean (ties: lowest index)
    order = np.lexsort((np.arange(len(v)), d, label))
    first = np.ones(len(order), bool)
    first[1:] = label[order][1:] != label[order][:-1]
    rep = np.empty(len(counts), np.int64)
    rep[label[order][first]] = order[first]
    fl = rep[label[f]]  # faces over original indices of representatives
    ok = (fl[:, 0] != fl[:, 1]) & (fl[:, 1] != fl[:, 2]) & (fl[:, 0] != fl[:, 2])
    fl = fl[ok]
    # drop duplicate triangles (same vertex set, either orientation)
    _, uniq = np.unique(np.sort(fl, axis=1), axis=0, return_index=True)
    fl = fl[np.sort(uniq)]
    index = np.unique(fl)
    pos = np.full(len(v), -1, np.int64)
    pos[index] = np.arange(len(index))
    return index, pos[fl]


def low_resolution(vertices: np.ndarray, faces: np.ndarray, target_faces: int = 3000, tol: float = 0.1):
    """:func:`cluster_vertices` with the cell size chosen (bisection) for about ``target_faces``.

    Returns ``(index, faces_low, cell_m)``; ``len(faces_low)`` is within ``tol`` of the target
    when the bisection converges (else the closest found).
    """
    v = np.asarray(vertices, dtype=np.float64)
    if target_faces >= len(faces):
        raise ValueError(f"target_faces ({target_faces}) must be below the mesh's {len(faces)} faces")
    extent = float(np.max(v.max(axis=0) - v.min(axis=0)))
    lo, hi = extent * 1e-4, extent
    best = None
    for _ in range(40):
        mid = np.sqrt(lo * hi)
        index, fl = cluster_vertices(v, faces, mid)
        n = len(fl)
        if best is None or abs(n - target_faces) < abs(len(best[1]) - target_faces):
            best = (index, fl, mid)
        if abs(n - target_faces) <= tol * target_faces:
            break
        if n > target_faces:
            lo = mid
        else:
            hi = mid
    return best
