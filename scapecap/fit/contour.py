"""Contour refinement: Levenberg-Marquardt on silhouette-contour distances.

The silhouette cost of eq. 5 counts pixels: with the model's boundary on the image's, a move of
any one coordinate makes it worse in both directions (a kink), while a joint move of shape and
pose can go on down a long, narrow valley that random and coordinate searches rarely hit. On a
synthesized walk the cost fell steadily along the straight line from the stochastic search's
result to the true state (to 0.4-0.6 of it) while every coordinate move went uphill.

Distances between contours are smooth in the state instead, so a Gauss-Newton step sees the
valley. Per view (ideal pinhole images at the likelihood's scale, pixels):

- *model to image*: the model vertices that project onto the rendered silhouette's boundary (its
  rim), each at its signed distance to the observed boundary (positive outside the observed
  silhouette), sampled bilinearly from a signed distance field of the observed mask;
- *image to model*: points sampled along the observed boundary, each paired with its nearest rim
  vertex (within ``max_pair_px``), at the distance of that vertex from the observed boundary's
  tangent line through the point.

Both are functions of the projected rim vertices, whose Jacobian over the state is a finite
difference of the meshes alone (no rendering). The rim and the pairs are chosen again at every
iteration from one render. A step is kept only if the true cost (``cost_fn``) goes down, so the
contour residuals only propose directions.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import cv2
import numpy as np
from scipy.spatial import cKDTree


def signed_distance(mask: np.ndarray) -> np.ndarray:
    """(H, W) bool -> (H, W) float32 pixels: distance to the silhouette for pixels outside it,
    minus the distance to the background for pixels inside (about 0 on the boundary)."""
    m = np.asarray(mask, dtype=bool)
    out = cv2.distanceTransform((~m).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    inside = cv2.distanceTransform(m.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return (out - inside).astype(np.float32)


def bilinear(field_: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Values and gradients of an (H, W) image at (N, 2) pixel positions (x right, y down; pixel
    centres at integers), clamped to the image: ((N,), (N, 2))."""
    h, w = field_.shape
    x = np.clip(pts[:, 0], 0, w - 1.001)
    y = np.clip(pts[:, 1], 0, h - 1.001)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    f00, f10 = field_[y0, x0], field_[y0, x0 + 1]
    f01, f11 = field_[y0 + 1, x0], field_[y0 + 1, x0 + 1]
    val = (f00 * (1 - fx) + f10 * fx) * (1 - fy) + (f01 * (1 - fx) + f11 * fx) * fy
    gx = (f10 - f00) * (1 - fy) + (f11 - f01) * fy
    gy = (f01 - f00) * (1 - fx) + (f11 - f10) * fx
    return val.astype(np.float64), np.stack([gx, gy], axis=1).astype(np.float64)


def boundary_points(mask: np.ndarray, spacing: float = 3.0) -> np.ndarray:
    """Points along the outer boundaries of a bool mask, about every ``spacing`` pixels:
    (N, 2) float64 pixel positions (x, y)."""
    m = np.asarray(mask, dtype=np.uint8)
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    pts = [c.reshape(-1, 2)[:: max(1, int(round(spacing)))] for c in contours if len(c) >= 8]
    return np.concatenate(pts).astype(np.float64) if pts else np.zeros((0, 2))


def rim_vertices(mask: np.ndarray, projected: np.ndarray, tol: float = 1.0) -> np.ndarray:
    """Indices of the vertices whose projections (V, 2) pixels lie within ``tol`` pixels of the
    boundary of the rendered silhouette ``mask`` (H, W) bool: (K,) int64."""
    m = np.asarray(mask, dtype=bool)
    sd = signed_distance(m)
    val, _ = bilinear(sd, np.nan_to_num(projected, nan=-1e6))
    h, w = m.shape
    ok = np.isfinite(projected).all(axis=1)
    ok &= (projected[:, 0] >= 0) & (projected[:, 0] <= w - 1) & (projected[:, 1] >= 0) & (projected[:, 1] <= h - 1)
    return np.flatnonzero(ok & (np.abs(val) <= tol + 0.5))


@dataclass
class ViewData:
    """One view's fixed data: camera (scaled, ideal pinhole), observed signed distance field
    (H, W) float32, observed boundary points (N, 2) and their outward normals (N, 2)."""

    camera: object
    sdf: np.ndarray
    points: np.ndarray
    normals: np.ndarray


def view_data(camera, observed_mask: np.ndarray, spacing: float = 3.0) -> ViewData:
    """:class:`ViewData` of one observed (undistorted, scaled) mask."""
    sdf = signed_distance(observed_mask)
    pts = boundary_points(observed_mask, spacing)
    _, g = bilinear(sdf, pts)
    n = g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-9)
    return ViewData(camera=camera, sdf=sdf, points=pts, normals=n)


def residuals_and_jacobian(views, masks, verts0, dverts, max_pair_px: float = 15.0, tol: float = 1.0):
    """Contour residuals (pixels) at the linearization state and their Jacobian.

    views : list of :class:`ViewData`. masks : the model's rendered silhouettes there, one per view.
    verts0 : (V, 3) meters, the mesh there; dverts : (n, V, 3) meters per unit of each of the n
    search coordinates (finite differences).

    Returns (r (M,), J (M, n)).
    """
    rs, js = [], []
    for vd, mask in zip(views, masks):
        cam = vd.camera
        q0 = cam.project(verts0, distort=False)  # (V, 2)
        rim = rim_vertices(mask, q0, tol)
        if rim.size == 0:
            continue
        eps = 1e-3
        dq = (cam.project(verts0[None, rim] + eps * dverts[:, rim], distort=False) - q0[None, rim]) / eps  # (n, K, 2)
        val, grad = bilinear(vd.sdf, q0[rim])
        rs.append(val)
        js.append(np.einsum("nkc,kc->kn", dq, grad))
        if len(vd.points):
            dist, k = cKDTree(q0[rim]).query(vd.points)
            use = dist <= max_pair_px
            if use.any():
                p, nrm, kk = vd.points[use], vd.normals[use], k[use]
                rs.append(np.einsum("kc,kc->k", q0[rim][kk] - p, nrm))
                js.append(np.einsum("nkc,kc->kn", dq[:, kk], nrm))
    if not rs:
        return np.zeros(0), np.zeros((0, dverts.shape[0]))
    return np.concatenate(rs), np.concatenate(js)


@dataclass
class ContourResult:
    """What :func:`contour_refine` returns: the state, its cost, the cost evaluations spent,
    the iterations and the history [(evaluations, cost)]."""

    x: np.ndarray
    cost: float
    evaluations: int
    iterations: int
    history: list = field(default_factory=list)


def contour_refine(cost_fn: Callable[[np.ndarray], np.ndarray], mesh_fn, render_fn, views, x0, cost0: float,
                   scale, lower, upper, active, iterations: int = 20, huber: float = 2.0, damping: float = 1e-2,
                   steps=(1.0, 0.5, 0.25), h: float = 0.05, patience: int = 3, prior_std=None,
                   prior_weight: float = 1.0, progress: Callable[[int], None] | None = None,
                   jacobian_fn: Callable[[np.ndarray], np.ndarray] | None = None) -> ContourResult:
    """Levenberg-Marquardt on the contour residuals, each step kept only if ``cost_fn`` drops.

    cost_fn : (N, D) -> (N,) the silhouette cost. mesh_fn : (N, D) -> (N, V, 3) meshes, meters.
    render_fn : (V, 3) mesh -> per-view rendered masks (in ``views`` order).
    views : list of :class:`ViewData`. x0 : (D,), cost0 its cost. scale : (D,) coordinate units
    (``x = x0 + scale * u`` on the ``active`` dims). lower, upper : (D,) box.
    iterations : LM iterations. huber : pixels, robust weight threshold. damping : LM lambda,
    relative to the mean diagonal of J^T J. steps : fractions of the LM step tried (one batch).
    h : finite-difference step, coordinate units. prior_std : (D,) or None, the Gaussian prior's
    std per dim about 0 (inf: none): each prior dim adds the residual ``x / prior_std`` with
    weight ``prior_weight`` (in squared pixels per squared std), so the directions the contours
    cannot see stay near the prior mean (the cost of the kept steps has no prior). patience : stop after this many iterations in a
    row without a kept step. jacobian_fn : (N, D) -> (N, V, 3), optional, a cheaper stand-in for
    ``mesh_fn`` in the finite differences (e.g. a low-resolution model's meshes mapped onto the
    full vertices): the rim and the residuals still come from ``mesh_fn``'s mesh, and since a
    step is kept only if ``cost_fn`` drops, an approximate Jacobian only changes the proposals.

    Each iteration spends one render (the rim) and ``len(steps)`` cost evaluations, all counted
    in ``evaluations``, and ``n + 1`` meshes (n active dims) for the Jacobian (of ``jacobian_fn``
    if given, plus one of ``mesh_fn``).
    """
    x0 = np.asarray(x0, np.float64)
    idx = np.flatnonzero(np.asarray(active, bool))
    sc = np.asarray(scale, np.float64)[idx]
    n = idx.size
    x, cost, ev, hist = x0.copy(), float(cost0), 0, []
    lam, misses, it = float(damping), 0, 0
    pw = np.zeros(n)
    if prior_std is not None:
        pw = np.sqrt(float(prior_weight)) / np.asarray(prior_std, np.float64)[idx]  # 1/inf -> 0
    while it < int(iterations) and n > 0 and misses < patience:
        it += 1
        xs = np.repeat(x[None], n + 1, axis=0)
        xs[1 + np.arange(n), idx] += h * sc  # row k + 1: coordinate k moved by h units
        xs = np.clip(xs, lower, upper)
        if jacobian_fn is None:
            meshes = np.asarray(mesh_fn(xs), np.float64)
            base = meshes[0]
        else:
            meshes = np.asarray(jacobian_fn(xs), np.float64)
            base = np.asarray(mesh_fn(xs[:1]), np.float64)[0]
        dverts = (meshes[1:] - meshes[0]) / h
        masks = render_fn(base)
        ev += 1
        r, J = residuals_and_jacobian(views, masks, base, dverts)
        if r.size < n:
            break
        a = np.abs(r)
        w = np.where(a <= huber, 1.0, huber / np.maximum(a, 1e-12))  # Huber weights (IRLS)
        if pw.any():  # the prior's rows, unweighted
            r = np.concatenate([r, pw * x[idx]])
            J = np.concatenate([J, np.diag(pw * sc)])
            w = np.concatenate([w, np.ones(n)])
        A = J.T @ (J * w[:, None])
        g = J.T @ (w * r)
        mu = lam * np.mean(np.diag(A))
        dz = -np.linalg.solve(A + mu * np.eye(n), g)
        cand = np.repeat(x[None], len(steps), axis=0)
        for s, f in enumerate(steps):
            cand[s, idx] += f * dz * sc
        cand = np.clip(cand, lower, upper)
        c = np.asarray(cost_fn(cand), np.float64)
        c = np.where(np.isfinite(c), c, np.inf)
        ev += len(steps)
        if progress is not None:
            progress(1 + len(steps))
        k = int(np.argmin(c))
        if c[k] < cost:
            x, cost = cand[k].copy(), float(c[k])
            lam, misses = max(lam / 3.0, 1e-4), 0
        else:
            lam, misses = lam * 10.0, misses + 1
        hist.append((ev, cost))
    return ContourResult(x=x, cost=cost, evaluations=ev, iterations=it, history=hist)
