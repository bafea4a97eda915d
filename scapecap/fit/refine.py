"""Deterministic local refinement after the stochastic search: a batched pattern search.

Each sweep evaluates, in one batch, the moves ``x +- step_d e_d`` of every dimension whose step
is still above its floor, plus the combined move along all improving directions. The best move
is taken; dimensions whose two moves both failed halve their step, dimensions that improved
grow it a little. The refinement stops when the budget is spent, when every step is at its
floor, or when a sweep's gain per evaluation falls below ``min_gain_per_evaluation`` (so that
it is kept only while it lowers the cost faster than the evaluations would elsewhere).
No randomness: the same start gives the same result.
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
