"""Triangle-mesh helpers shared by the stages: input checks and closest points on triangles."""

from __future__ import annotations

import numpy as np


def check_mesh(vertices, faces):
    """Validated ``(vertices (V, 3) float64, faces (F, 3) int)`` of a triangle mesh.

    Raises ValueError naming the expected shape for wrong shapes, out-of-range face indices or
    non-finite vertices.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vertices must be (V, 3); got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"faces must be (F, 3); got {f.shape}")
    if f.size and (not np.issubdtype(f.dtype, np.integer) or f.min() < 0 or f.max() >= len(v)):
        raise ValueError(f"faces must be integer indices in [0, {len(v)}); got {f.dtype} in [{f.min()}, {f.max()}]")
    if not np.isfinite(v).all():
        raise ValueError("vertices must be finite; got NaN or inf")
    return v, f.astype(np.int64)


def closest_points_on_triangles(p, a, b, c):
    """Closest points on triangles (a, b, c) to points p, all ``(N, 3)``; returns barycentric
    weights ``(N, 3)`` (Ericson, Real-Time Collision Detection, 5.1.5)."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    n = len(p)
    w = np.zeros((n, 3))
    den = va + vb + vc
    den = np.where(np.abs(den) < 1e-30, 1e-30, den)
    w[:, 1], w[:, 2] = vb / den, vc / den
    w[:, 0] = 1 - w[:, 1] - w[:, 2]
    done = np.zeros(n, bool)

    def setw(mask, w0, w1, w2):
        m = mask & ~done
        w[m, 0], w[m, 1], w[m, 2] = w0[m], w1[m], w2[m]
        done[m] = True

    one, zero = np.ones(n), np.zeros(n)
    setw((d1 <= 0) & (d2 <= 0), one, zero, zero)
    setw((d3 >= 0) & (d4 <= d3), zero, one, zero)
    setw((d6 >= 0) & (d5 <= d6), zero, zero, one)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = d1 / (d1 - d3)
        setw((vc <= 0) & (d1 >= 0) & (d3 <= 0), 1 - t, t, zero)
        t = d2 / (d2 - d6)
        setw((vb <= 0) & (d2 >= 0) & (d6 <= 0), 1 - t, zero, t)
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        setw((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), zero, 1 - t, t)
    return w
