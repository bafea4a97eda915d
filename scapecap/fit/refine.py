"""Deterministic local refinement after the stochastic search: a batched pattern search.

Each sweep evaluates, in one batch, the moves ``x +- step_d e_d`` of every dimension whose step
is still above its floor, plus the combined move along all improving directions. The best move
is taken; dimensions whose two moves both failed halve their step, dimensions that improved
grow it a little. The refinement stops when the budget is spent, when every step is at its
floor, or when a sweep's gain per evaluation falls below ``min_gain_per_evaluation`` (so that
it is kept only while it lowers the cost faster than the evaluations would elsewhere).
No randomness: the same start gives the same result.

:func:`cma_search` is the other local search here: CMA-ES, which learns the joint moves the
coordinate moves miss (the fit's polish after the rounds); its only randomness is the generator
it is given.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np


@dataclass
class RefineResult:
    """x : (D,) float64 refined state; cost : float; evaluations : int; history : list of
    (evaluations, cost) after each sweep; stopped : str, why it stopped."""

    x: np.ndarray
    cost: float
    evaluations: int
    history: list = field(default_factory=list)
    stopped: str = ""


def pattern_search(cost_fn: Callable[[np.ndarray], np.ndarray], x0, cost0: float, steps, lower, upper,
                   max_evaluations: int, active=None, min_steps=None, grow: float = 1.25,
                   min_gain_per_evaluation: float = 0.0, directions=None, direction_steps=None,
                   progress: Callable[[int], None] | None = None) -> RefineResult:
    """Minimize ``cost_fn`` locally from ``x0`` (whose cost ``cost0`` is known).

    Parameters
    ----------
    cost_fn : (N, D) -> (N,) batch cost.
    x0 : (D,) start; cost0 : float, its cost.
    steps : (D,) initial step per dimension (its units).
    lower, upper : (D,) box; moves are clipped into it.
    max_evaluations : int, budget.
    active : (D,) bool or None (all), the dimensions to move.
    min_steps : (D,) floor of the steps (default steps / 16).
    grow : float, step factor after a successful move of that dimension.
    min_gain_per_evaluation : float, stop when a sweep lowers the cost by less than this per
        evaluation it spent.
    directions : (K, D) float or None, extra move directions (e.g. a joint rotation with the
        compensating rotations of its children), searched like the coordinate axes.
    direction_steps : (K,) initial steps along them (their floor: 1/16 of it).
    """
    x = np.asarray(x0, dtype=np.float64).copy()
    d = x.size
    steps = np.broadcast_to(np.asarray(steps, dtype=np.float64), (d,)).copy()
    lower = np.broadcast_to(np.asarray(lower, dtype=np.float64), (d,))
    upper = np.broadcast_to(np.asarray(upper, dtype=np.float64), (d,))
    active = np.ones(d, bool) if active is None else np.asarray(active, dtype=bool).reshape(d)
    min_steps = steps / 16.0 if min_steps is None else np.broadcast_to(np.asarray(min_steps, float), (d,)).copy()
    dirs = np.eye(d)[active]
    st = steps[active].copy()
    floor = min_steps[active].copy()
    if directions is not None and len(directions):
        extra = np.asarray(directions, dtype=np.float64).reshape(-1, d)
        es = np.broadcast_to(np.asarray(direction_steps, dtype=np.float64), (len(extra),))
        dirs = np.vstack([dirs, extra])
        st = np.concatenate([st, es])
        floor = np.concatenate([floor, es / 16.0])
    f = float(cost0)
    evaluations, history, stopped = 0, [], "budget"
    while True:
        idx = np.flatnonzero(st > floor)
        if idx.size == 0:
            stopped = "converged"
            break
        left = max_evaluations - evaluations
        if left < 2:
            break
        if 2 * idx.size + 1 > left:
            # not enough budget for a full sweep: the largest relative steps first
            order = np.argsort(-(st[idx] / np.maximum(floor[idx], 1e-300)), kind="stable")
            idx = idx[order[: (left - 1) // 2]]
            if idx.size == 0:
                break
        moves = dirs[idx] * st[idx, None]  # (K, D)
        cand = np.empty((2 * idx.size, d))
        cand[0::2] = x + moves
        cand[1::2] = x - moves
        cand = np.clip(cand, lower, upper)
        c = np.asarray(cost_fn(cand), dtype=np.float64)
        c = np.where(np.isfinite(c), c, np.inf)
        spent = len(cand)
        plus, minus = c[0::2], c[1::2]
        better = np.minimum(plus, minus) < f
        # combined move along every improving coordinate direction (axes only: they commute)
        combo = None
        axes = better & (idx < int(active.sum()))
        if axes.sum() >= 2:
            sign = np.where(plus < minus, 1.0, -1.0)
            combo = np.clip(x + (sign[axes, None] * moves[axes]).sum(axis=0), lower, upper)
            cc = float(np.asarray(cost_fn(combo[None]), dtype=np.float64)[0])
            spent += 1
        evaluations += spent
        if progress is not None:
            progress(spent)
        i = int(np.argmin(c))
        f_before = f
        if combo is not None and cc < min(c[i], f):
            x, f = combo, cc
        elif c[i] < f:
            x, f = cand[i].copy(), float(c[i])
        st[idx[better]] *= grow
        st[idx[~better]] *= 0.5
        history.append((evaluations, f))
        if (f_before - f) / spent < min_gain_per_evaluation:
            stopped = "slow"
            break
    return RefineResult(x=x, cost=f, evaluations=evaluations, history=history, stopped=stopped)


def cma_search(cost_fn: Callable[[np.ndarray], np.ndarray], x0, cost0: float, scale, lower, upper,
               max_evaluations: int, rng: np.random.Generator, sigma: float = 0.08, popsize: int = 12,
               active=None, min_gain_per_evaluation: float = 0.0, window: int = 6,
               progress: Callable[[int], None] | None = None, basis=None) -> RefineResult:
    """Minimize ``cost_fn`` locally from ``x0`` by CMA-ES (Hansen's (mu/mu_w, lambda) rules, full
    covariance) in the coordinates ``u = (x - x0) / scale`` of the ``active`` dimensions (or in
    ``z`` with ``u = basis @ z``, see ``basis``).

    Unlike the pattern search it learns the directions in which the dimensions must move
    together: the silhouette cost has kinks along the ridges where a model edge sits on an image
    edge, so a move of one coordinate is uphill in both directions while a joint move (shape and
    pose together) goes on down.

    Parameters
    ----------
    cost_fn : (N, D) -> (N,) batch cost. x0 : (D,) start; cost0 : float, its cost.
    scale : (D,) units of the search coordinates (e.g. the pattern search's first steps).
    lower, upper : (D,) box; samples are clipped into it (and their coordinates with them).
    max_evaluations : int, budget (whole generations of ``popsize``).
    rng : np.random.Generator (the only randomness: the same generator state, the same result).
    sigma : float, first step size in ``scale`` units.
    popsize : int, lambda, samples per generation (mu = lambda // 2 parents).
    active : (D,) bool or None (all).
    min_gain_per_evaluation : float, stop when the last ``window`` generations lowered the best
        cost by less than this per evaluation.
    window : int, generations of that check.
    basis : (n, n) invertible matrix over the active dimensions, or None (the identity): the search
        coordinates z give ``u = basis @ z`` (so ``x = x0 + scale * u``), a first covariance along
        known joint moves (:func:`scapecap.fit.frame.compensated_shape_basis`).

    Returns
    -------
    RefineResult; ``history`` has one (evaluations, best cost) per generation.
    """
    x0 = np.asarray(x0, dtype=np.float64)
    d = x0.size
    active = np.ones(d, bool) if active is None else np.asarray(active, dtype=bool).reshape(d)
    idx = np.flatnonzero(active)
    n = idx.size
    lam = max(4, int(popsize))
    if n == 0 or max_evaluations < lam:
        return RefineResult(x=x0.copy(), cost=float(cost0), evaluations=0, stopped="budget")
    sc = np.broadcast_to(np.asarray(scale, dtype=np.float64), (d,))[idx]
    lo = np.broadcast_to(np.asarray(lower, dtype=np.float64), (d,))[idx]
    hi = np.broadcast_to(np.asarray(upper, dtype=np.float64), (d,))[idx]
    base = x0[idx]
    if basis is not None:
        M = np.asarray(basis, dtype=np.float64).reshape(n, n)
        M_inv = np.linalg.inv(M)
    mu = lam // 2
    w = np.log(mu + 0.5) - np.log(np.arange(1, mu + 1))
    w /= w.sum()
    mueff = 1.0 / np.sum(w ** 2)
    cc = (4 + mueff / n) / (n + 4 + 2 * mueff / n)
    cs = (mueff + 2) / (n + mueff + 5)
    c1 = 2 / ((n + 1.3) ** 2 + mueff)
    cmu = min(1 - c1, 2 * (mueff - 2 + 1 / mueff) / ((n + 2) ** 2 + mueff))
    damps = 1 + 2 * max(0.0, np.sqrt((mueff - 1) / (n + 1)) - 1) + cs
    chi_n = np.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n * n))
    m, pc, ps = np.zeros(n), np.zeros(n), np.zeros(n)
    C, B, D = np.eye(n), np.eye(n), np.ones(n)
    sig = float(sigma)
    x, f = x0.copy(), float(cost0)
    evaluations, history, stopped, g = 0, [], "budget", 0
    while evaluations + lam <= max_evaluations:
        y = rng.standard_normal((lam, n)) @ (B * D).T
        z = m + sig * y
        pts = np.clip(base + (z if basis is None else z @ M.T) * sc, lo, hi)
        u = (pts - base) / sc  # the clipped samples' coordinates
        if basis is not None:
            u = u @ M_inv.T  # ... in z
        cand = np.repeat(x0[None], lam, axis=0)
        cand[:, idx] = pts
        c = np.asarray(cost_fn(cand), dtype=np.float64)
        c = np.where(np.isfinite(c), c, np.inf)
        evaluations += lam
        if progress is not None:
            progress(lam)
        order = np.argsort(c, kind="stable")
        if c[order[0]] < f:
            x, f = cand[order[0]].copy(), float(c[order[0]])
        history.append((evaluations, f))
        ys = (u[order[:mu]] - m) / sig
        yw = w @ ys
        m = m + sig * yw
        ps = (1 - cs) * ps + np.sqrt(cs * (2 - cs) * mueff) * (B @ ((B.T @ yw) / D))
        hsig = np.linalg.norm(ps) / np.sqrt(1 - (1 - cs) ** (2 * (g + 1))) / chi_n < 1.4 + 2 / (n + 1)
        pc = (1 - cc) * pc + hsig * np.sqrt(cc * (2 - cc) * mueff) * yw
        C = ((1 - c1 - cmu) * C + c1 * (np.outer(pc, pc) + (1 - hsig) * cc * (2 - cc) * C)
             + cmu * (ys.T * w) @ ys)
        sig *= float(np.exp((cs / damps) * (np.linalg.norm(ps) / chi_n - 1)))
        C = np.triu(C) + np.triu(C, 1).T
        ev, B = np.linalg.eigh(C)
        D = np.sqrt(np.maximum(ev, 1e-20))
        g += 1
        if min_gain_per_evaluation > 0 and g >= window:
            before = history[-window - 1][1] if len(history) > window else float(cost0)
            if (before - f) / (window * lam) < min_gain_per_evaluation:
                stopped = "slow"
                break
    return RefineResult(x=x, cost=f, evaluations=evaluations, history=history, stopped=stopped)
