"""A decimated template for the early search iterations (paper section 6.4's suggestion).

`decimate` simplifies a closed triangle mesh by quadric-error half-edge collapses (Garland and
Heckbert 1997, restricted to collapsing a vertex onto a neighbour), so the low-resolution
vertices are a *subset* of the template's: every registered training mesh restricted to that
subset is a registered low-resolution mesh, and the low-resolution SCAPE model is learned from
exactly the same bodies. `barycentric_map` gives the correspondence back: each full vertex as a
point (face, barycentric weights) on the low-resolution template.
"""

from __future__ import annotations

import heapq

import numpy as np
from scipy.spatial import cKDTree

from scapecap.geometry.mesh import closest_points_on_triangles  # re-exported

__all__ = ["decimate", "barycentric_map", "closest_points_on_triangles"]


def _plane_quadrics(v, f):
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    area2 = np.linalg.norm(n, axis=1)
    n = n / np.maximum(area2, 1e-30)[:, None]
    p = np.column_stack([n, -np.einsum("ij,ij->i", n, v[f[:, 0]])])
    return np.einsum("fi,fj->fij", p, p) * (0.5 * area2)[:, None, None]


def decimate(vertices, faces, target_faces, vertex_parts=None, boundary_penalty=10.0):
    """Simplify a closed manifold mesh by quadric half-edge collapses to about ``target_faces``.

    Parameters
    ----------
    vertices : (V, 3) float, meters
    faces : (F, 3) int, closed, consistently oriented
    target_faces : int
    vertex_parts : (V,) int or None; collapsing a vertex onto one of another part costs
        ``boundary_penalty`` times more, so part boundaries stay in place.

    Returns
    -------
    keep : (V',) int64, indices of the kept template vertices (increasing).
    faces_low : (F', 3) int64, triangles over the kept vertices (indices into ``keep``).
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.array(faces, dtype=np.int64)
    nv = len(v)
    vh = np.column_stack([v, np.ones(nv)])
    fq = _plane_quadrics(v, f)
    q = np.zeros((nv, 4, 4))
    np.add.at(q, f[:, 0], fq)
    np.add.at(q, f[:, 1], fq)
    np.add.at(q, f[:, 2], fq)
    # tiny isotropic term keeps flat regions well-posed
    scale = np.mean(np.linalg.norm(v[f[:, 1]] - v[f[:, 0]], axis=1)) ** 2
    q[:, :3, :3] += 1e-6 * scale * np.eye(3)
    vfaces = [set() for _ in range(nv)]
    for i, (a, b, c) in enumerate(f):
        vfaces[a].add(i)
        vfaces[b].add(i)
        vfaces[c].add(i)
    alive = np.ones(len(f), bool)
    valive = np.ones(nv, bool)
    parts = None if vertex_parts is None else np.asarray(vertex_parts)
    stamp = np.zeros(nv, np.int64)

    def neighbours(u):
        s = set()
        for fi in vfaces[u]:
            s.update(f[fi])
        s.discard(u)
        return s

    def cost(u, w):
        c = float(vh[w] @ (q[u] + q[w]) @ vh[w])
        if parts is not None and parts[u] != parts[w]:
            c = c * boundary_penalty + 1e-9 * scale
        return c

    heap = []
    for u in range(nv):
        for w in neighbours(u):
            heap.append((cost(u, w), u, w, 0))
    heapq.heapify(heap)
    n_faces = len(f)
    while n_faces > target_faces and heap:
        c, u, w, st = heapq.heappop(heap)
        if not (valive[u] and valive[w]) or st != stamp[u]:
            continue
        nu, nw = neighbours(u), neighbours(w)
        if w not in nu:
            continue
        if len(nu & nw) != 2:  # link condition for a closed manifold
            continue
        shared = vfaces[u] & vfaces[w]
        ok = True
        for fi in vfaces[u] - shared:
            tri = f[fi]
            old = np.cross(v[tri[1]] - v[tri[0]], v[tri[2]] - v[tri[0]])
            t2 = np.where(tri == u, w, tri)
            new = np.cross(v[t2[1]] - v[t2[0]], v[t2[2]] - v[t2[0]])
            nn = np.linalg.norm(new)
            if nn < 1e-12 or old @ new < 0.3 * np.linalg.norm(old) * nn:
                ok = False
                break
            # reject slivers: smallest angle-ish quality
            e = [np.linalg.norm(v[t2[(k + 1) % 3]] - v[t2[k]]) for k in range(3)]
            if nn / max(e) ** 2 < 0.05:
                ok = False
                break
        if not ok:
            continue
        for fi in shared:
            alive[fi] = False
            for x in f[fi]:
                vfaces[x].discard(fi)
            n_faces -= 1
        for fi in list(vfaces[u]):
            f[fi][f[fi] == u] = w
            vfaces[w].add(fi)
        vfaces[u] = set()
        valive[u] = False
        q[w] += q[u]
        for x in nu | {w}:
            if not valive[x]:
                continue
            stamp[x] += 1
            for y in neighbours(x):
                heapq.heappush(heap, (cost(x, y), x, y, stamp[x]))
        for y in neighbours(w):
            # edges y -> w changed cost too
            heapq.heappush(heap, (cost(y, w), y, w, stamp[y]))
    keep = np.nonzero(valive)[0]
    remap = -np.ones(nv, np.int64)
    remap[keep] = np.arange(len(keep))
    return keep, remap[f[alive]]


def barycentric_map(points, vertices_low, faces_low, k=8):
    """Each point as its closest point on the low-resolution mesh.

    Parameters
    ----------
    points : (N, 3) float, e.g. the full template's vertices.
    vertices_low : (V', 3) float; faces_low : (F', 3) int
    k : int, nearest low vertices whose incident faces are searched.

    Returns
    -------
    face : (N,) int64, weights : (N, 3) float64 (rows sum to 1), distance : (N,) float64.
    """
    p = np.asarray(points, dtype=np.float64)
    vl = np.asarray(vertices_low, dtype=np.float64)
    fl = np.asarray(faces_low)
    inc = [[] for _ in range(len(vl))]
    for i, tri in enumerate(fl):
        for x in tri:
            inc[x].append(i)
    _, nn = cKDTree(vl).query(p, k=min(k, len(vl)))
    best_d = np.full(len(p), np.inf)
    best_f = np.zeros(len(p), np.int64)
    best_w = np.zeros((len(p), 3))
    width = max(len(x) for x in inc)
    table = np.array([x + [x[0]] * (width - len(x)) for x in inc])  # (V', width)
    cand = table[nn].reshape(len(p), -1)  # (N, k*width)
    for j in range(cand.shape[1]):
        fi = cand[:, j]
        tri = vl[fl[fi]]
        w = closest_points_on_triangles(p, tri[:, 0], tri[:, 1], tri[:, 2])
        d = np.linalg.norm(np.einsum("nk,nkc->nc", w, tri) - p, axis=1)
        better = d < best_d
        best_d[better], best_f[better], best_w[better] = d[better], fi[better], w[better]
    return best_f, best_w, best_d
