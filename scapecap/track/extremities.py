"""Pose hypotheses from the visual hull's extremities: where the hands and feet stick out.

The tracker's broad search starts from the neutral pose (arms hanging) and must find every limb
by annealing; in a pose far from it (a running stride, arms spread) it can end with limbs
folded onto the body. The hull says where the limbs end: the points of the hull farthest, along
the hull, from its thickest voxel (the chest) are the hand and foot tips and the top of the head.

1. :func:`hull_extremities`: the voxels of the hull as a graph (26-neighbourhood, edges weighted
   by their length), geodesic distance from the voxel deepest inside the hull; the farthest voxel
   is an extremity, the voxels within ``suppress`` of its geodesic distance around it (its limb)
   are taken out, and so on.
2. :func:`extremity_hypotheses`: for each start state (a heading, the neutral pose, the pelvis
   above the hull centroid) each limb is bent towards each extremity by damped Gauss-Newton
   inverse kinematics (:func:`solve_ik`) on the cylinder body's hand and foot tips; the residuals
   give the best assignments of extremities to limbs (a limb may get none), and the assigned
   states are refined together, root and translation included. The tracker scores them by its
   silhouette cost and searches from the best (:meth:`scapecap.track.tracker.Tracker.initialize`).

Meters, world frame, +Z up (DESIGN.md).
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy import ndimage, sparse
from scipy.sparse.csgraph import dijkstra

from scapecap.body import skeleton as sk
from scapecap.track.model import FROZEN_DOFS, N_POSE, STATE_DIM, CylinderBody

#: Limbs whose tips are matched to extremities, with their tip part (``skeleton.PART_NAMES``).
LIMB_TIPS = (("l_arm", "l_hand"), ("r_arm", "r_hand"), ("l_leg", "l_foot"), ("r_leg", "r_foot"))
#: Cost (meters) of leaving a limb without an extremity, as if its tip were this far off.
NO_TARGET_M = 0.2


def hull_extremities(points: np.ndarray, voxel: float, k: int = 6, min_geodesic: float = 0.3,
                     suppress: float = 0.6) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``k`` extremities of a carved hull.

    points : (K, 3) voxel centres on a grid of side ``voxel`` (meters, as
    :class:`scapecap.track.visual_hull.VisualHull`). An extremity is the voxel of largest geodesic
    distance from the deepest voxel (the largest Euclidean distance to outside) among those left;
    after each, the voxels within ``suppress`` x its geodesic distance of it (along the hull) are
    left out. Extremities closer than ``min_geodesic`` meters to the deepest voxel are not
    returned.

    Returns (E, 3) extremity points and (E,) their geodesic distances, farthest first (E <= k).
    """
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < 2:
        return np.zeros((0, 3)), np.zeros(0)
    idx = np.round((pts - pts.min(axis=0)) / voxel).astype(np.int64)
    shape = tuple(idx.max(axis=0) + 1)
    grid = -np.ones(shape, np.int64)
    grid[tuple(idx.T)] = np.arange(len(pts))
    depth = ndimage.distance_transform_edt(np.pad(grid >= 0, 1))[1:-1, 1:-1, 1:-1][tuple(idx.T)]
    rows, cols, weights = [], [], []
    for d in itertools.product((-1, 0, 1), repeat=3):
        if d <= (0, 0, 0):
            continue
        j = idx + np.array(d)
        ok = np.all((j >= 0) & (j < np.array(shape)), axis=1)
        nb = np.full(len(pts), -1)
        nb[ok] = grid[tuple(j[ok].T)]
        m = nb >= 0
        rows.append(np.nonzero(m)[0])
        cols.append(nb[m])
        weights.append(np.full(int(m.sum()), voxel * float(np.linalg.norm(d))))
    graph = sparse.coo_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
                              shape=(len(pts), len(pts))).tocsr()
    geo = dijkstra(graph, directed=False, indices=int(np.argmax(depth)))
    alive = np.isfinite(geo)
    found = []
    for _ in range(k):
        cand = np.where(alive, geo, -1.0)
        e = int(np.argmax(cand))
        if cand[e] < min_geodesic:
            break
        found.append(e)
        reach = suppress * geo[e]
        near = dijkstra(graph, directed=False, indices=e, limit=reach)
        alive &= ~(near < reach)
    return pts[found], geo[found]


def tip_points(body: CylinderBody, states: np.ndarray) -> np.ndarray:
    """(..., 4, 3) hand and foot tips (``LIMB_TIPS`` order: the distal ends of the hand and foot
    cone axes) of states (..., D), meters, world frame."""
    seg = body.segments(states)
    parts = [sk.PART_NAMES.index(p) for _, p in LIMB_TIPS]
    return seg[..., parts, 1, :]


def solve_ik(body: CylinderBody, starts: np.ndarray, targets: np.ndarray, weights: np.ndarray, dofs,
             lower: np.ndarray, upper: np.ndarray, iterations: int = 12, damping: float = 1e-3,
             prior: float = 0.05, step: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    """Batched damped Gauss-Newton: move ``dofs`` of each start state so that its limb tips meet
    their targets.

    starts : (N, D) states. targets : (N, 4, 3) meters, one per ``LIMB_TIPS`` limb; weights :
    (N, 4), 0 where a limb has no target. dofs : indices into the state that move (the others
    stay). lower, upper : (D,) bounds (the step is clipped into them). ``prior`` (meters per
    radian) pulls the angles towards their start values, so that an unassigned limb or a redundant
    angle stays put. The Jacobian is by forward differences of ``step``.

    Returns (N, D) states and (N,) root-mean-square tip residuals over the weighted limbs, meters.
    """
    x = np.array(starts, dtype=np.float64)
    x0 = x.copy()
    targets = np.asarray(targets, dtype=np.float64)
    dofs = np.asarray(dofs)
    w = np.sqrt(np.asarray(weights, dtype=np.float64))[..., None]          # (N, 4, 1)
    lo, hi = np.asarray(lower, float)[dofs], np.asarray(upper, float)[dofs]
    n, m = len(x), len(dofs)
    reg = np.full(m, prior)
    reg[dofs >= N_POSE] = 0.0

    def batch(a, nd):                                                    # (N, ...) -> broadcastable
        return a.reshape(a.shape[:1] + (1,) * (nd - 2) + a.shape[1:])

    def residuals(states):                                               # (N, [m,] 12 + m)
        nd = states.ndim
        r = ((tip_points(body, states) - batch(targets, nd)) * batch(w, nd)).reshape(states.shape[:-1] + (12,))
        d = (states[..., dofs] - batch(x0[:, dofs], nd)) * reg
        return np.concatenate([r, d], axis=-1)

    eye = np.eye(m)
    for _ in range(iterations):
        r0 = residuals(x)                                                # (N, R)
        probe = np.repeat(x[:, None], m, axis=1)                         # (N, m, D)
        probe[:, np.arange(m), dofs] += step
        jac = (residuals(probe) - r0[:, None]) / step                    # (N, m, R)
        jtj = jac @ jac.transpose(0, 2, 1)                               # (N, m, m)
        g = jac @ r0[..., None]                                          # (N, m, 1)
        lam = damping * (np.trace(jtj, axis1=1, axis2=2)[:, None, None] / m + 1e-9)
        delta = -np.linalg.solve(jtj + lam * eye, g)[..., 0]
        x[:, dofs] = np.clip(x[:, dofs] + delta, lo, hi)
    tips = tip_points(body, x) - targets
    wsum = np.maximum(np.asarray(weights, float).sum(axis=1), 1e-9)
    rms = np.sqrt((np.sum(tips ** 2, axis=-1) * weights).sum(axis=1) / wsum)
    return x, rms


def _assignments(n_limbs: int, n_targets: int):
    """All injective partial maps limb -> target index (-1: none), as (M, n_limbs) int."""
    opts = range(-1, n_targets)
    out = [a for a in itertools.product(opts, repeat=n_limbs)
           if len([t for t in a if t >= 0]) == len({t for t in a if t >= 0})]
    return np.array(out, dtype=np.int64)


def extremity_hypotheses(body: CylinderBody, starts: np.ndarray, extremities: np.ndarray,
                         lower: np.ndarray, upper: np.ndarray, per_start: int = 3) -> np.ndarray:
    """(K, D) states whose hand and foot tips reach the hull's extremities (module docstring, 2).

    starts : (S, D) states to bend from (their root and translation are refined too).
    extremities : (E, 3) meters (:func:`hull_extremities`). For each start, the ``per_start``
    assignments of lowest summed squared per-limb residual (:data:`NO_TARGET_M` for a limb left
    without) are refined jointly. Ordered by start, then by assignment score; K <= S x per_start.
    """
    starts = np.atleast_2d(np.asarray(starts, dtype=np.float64))
    ext = np.asarray(extremities, dtype=np.float64)
    if len(ext) == 0 or len(starts) == 0:
        return np.zeros((0, STATE_DIM))
    s_n, e_n = len(starts), len(ext)
    frozen = {sk.pose_index(n) for n in FROZEN_DOFS}
    limb_dofs = [[i for i in sk.limb_dofs(limb[0], limb.split("_")[1]) if i not in frozen] for limb, _ in LIMB_TIPS]
    # per limb, each start bent towards each extremity: residual table (S, 4, E) and states
    table = np.zeros((s_n, len(LIMB_TIPS), e_n))
    bent = np.zeros((s_n, len(LIMB_TIPS), e_n, STATE_DIM))
    for li, dofs in enumerate(limb_dofs):
        x = np.repeat(starts, e_n, axis=0)                               # (S*E, D)
        tg = np.zeros((len(x), 4, 3))
        tg[:, li] = np.tile(ext, (s_n, 1))
        wt = np.zeros((len(x), 4))
        wt[:, li] = 1.0
        xs, rms = solve_ik(body, x, tg, wt, dofs, lower, upper)
        table[:, li] = rms.reshape(s_n, e_n)
        bent[:, li] = xs.reshape(s_n, e_n, STATE_DIM)
    assign = _assignments(len(LIMB_TIPS), e_n)                           # (M, 4)
    padded = np.concatenate([table, np.full((s_n, len(LIMB_TIPS), 1), NO_TARGET_M)], axis=2)
    score = (padded[:, np.arange(len(LIMB_TIPS))[None], assign] ** 2).sum(axis=2)   # (S, M)
    keep = np.argsort(score, axis=1, kind="stable")[:, :per_start]
    combos, targets, weights = [], [], []
    for si in range(s_n):
        for ai in keep[si]:
            x = starts[si].copy()
            tg, wt = np.zeros((4, 3)), np.zeros(4)
            for li, t in enumerate(assign[ai]):
                if t < 0:
                    continue
                x[limb_dofs[li]] = bent[si, li, t, limb_dofs[li]]
                tg[li], wt[li] = ext[t], 1.0
            combos.append(x)
            targets.append(tg)
            weights.append(wt)
    moving = [i for i in range(STATE_DIM) if i not in frozen]
    states, _ = solve_ik(body, np.array(combos), np.array(targets), np.array(weights), moving, lower, upper)
    return states
