"""Iterated importance sampling with annealing (paper section 4), partitioned and coarse to fine.

The search state is a flat vector ``s`` (for the body fit: ``(beta, joint angles, T)``, see
:mod:`scapecap.fit.frame`). The target is

    f^(k)(s) = p(I | s)^t(k) p(s),     -log p(I | s) = cost(s)   (eq. 5, lower is better)

with ``p(s)`` a Gaussian on some dimensions (the shape coefficients) times the box of the
joint limits. At iteration k the importance function is the mixture of Gaussians at the
weighted particles of iteration k-1,

    g^(k)(s) = sum_i pi_i N(s; s_i, Sigma^(k)),    s_i ~ g^(k),   pi_i ∝ f^(k)(s_i) / g^(k)(s_i),

and the first one is a Gaussian at the starting point (the tracked pose and the mean shape).
The temperature t(k) is chosen by bisection so that the effective sample size
``1 / sum pi_i^2`` is ``survival * N`` (about half of the samples get resampled); the
temperature and the resampling helpers are those of :mod:`scapecap.fit.anneal` (shared with
the cylinder tracker).

Beyond the paper, for accuracy per evaluation:

* *Partitions* (:class:`Stage`): a stage samples only its active dimensions (e.g. shape and
  torso first, then the limbs); inactive dimensions are inherited from the resampled parent.
* *Coarse to fine*: each stage names a cost level (0: low-resolution mesh and image, 1: full);
  the best state found so far is carried across levels and re-scored at the new one.
* *Elitism*: the best state found is kept in the particle set, so the returned state is the
  best evaluated one (the search is used as an optimizer).

Everything random comes from one ``np.random.Generator``: the same seed gives the same result.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from scapecap.fit.anneal import annealed_weights, annealing_exponent, reflect_into, systematic_resample

#: A batch cost function: (N, D) states -> (N,) costs (lower is better; eq. 5).
BatchCost = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Stage:
    """One phase of the search.

    Parameters
    ----------
    name : str, for reports.
    active : (D,) bool, the dimensions this stage samples.
    iterations : int, importance-sampling iterations.
    particles : int, samples per iteration (one cost evaluation each).
    level : int, index of the cost function to use (0 coarse, 1 fine, ...).
    spread : float, multiplier of the starting standard deviations at this stage's first iteration.
    """

    name: str
    active: np.ndarray
    iterations: int
    particles: int
    level: int = 0
    spread: float = 1.0

    @property
    def evaluations(self) -> int:
        return int(self.iterations * self.particles)


@dataclass
class SearchResult:
    """Outcome of :func:`importance_search`.

    best : (D,) float64, the lowest-cost state evaluated at the last stage's level.
    cost : float, its cost at that level.
    evaluations : int, cost evaluations spent (all levels).
    history : list of (evaluations, best cost at the current level, level), one per iteration.
    particles : (N, D) float64 and weights (N,) of the last iteration.
    """

    best: np.ndarray
    cost: float
    evaluations: int
    history: list = field(default_factory=list)
    particles: np.ndarray | None = None
    weights: np.ndarray | None = None
    level: int = 0


def anneal_temperature(costs: np.ndarray, log_extra: np.ndarray | None = None,
                       survival: float = 0.5) -> tuple[float, np.ndarray]:
    """Temperature t (``annealing_exponent`` of :mod:`scapecap.fit.anneal`: ESS / N = ``survival``)
    and the normalized weights ``∝ exp(-t (cost - min) + log_extra)``.

    Parameters
    ----------
    costs : (N,) float, -log p(I|s); non-finite costs get weight 0.
    log_extra : (N,) float or None, log prior (minus log importance density), not annealed.
    survival : float in (0, 1].
    """
    t = annealing_exponent(costs, survival)
    w = annealed_weights(costs, t)
    if log_extra is not None:
        e = np.asarray(log_extra, dtype=np.float64)
        lw = np.log(np.maximum(w, 1e-300)) + e - np.max(e)
        lw[w <= 0] = -np.inf
        w = np.exp(lw - np.max(lw))
        w /= w.sum()
    return t, w


def _log_mixture(x: np.ndarray, centres: np.ndarray, weights: np.ndarray, std: np.ndarray) -> np.ndarray:
    """log sum_i w_i N(x; c_i, diag(std^2)) for x (M, A), centres (N, A) -> (M,), up to a constant."""
    z = (x[:, None, :] - centres[None, :, :]) / std  # (M, N, A)
    lg = -0.5 * np.einsum("mna,mna->mn", z, z) + np.log(np.maximum(weights, 1e-300))[None, :]
    m = lg.max(axis=1, keepdims=True)
    return (m + np.log(np.exp(lg - m).sum(axis=1, keepdims=True)))[:, 0]


def _log_prior(x: np.ndarray, prior_mean, prior_std) -> np.ndarray:
    if prior_std is None:
        return np.zeros(len(x))
    s = np.asarray(prior_std, dtype=np.float64)
    use = np.isfinite(s) & (s > 0)
    if not use.any():
        return np.zeros(len(x))
    z = (x[:, use] - prior_mean[use]) / s[use]
    return -0.5 * np.sum(z * z, axis=1)


def importance_search(cost_fns: Sequence[BatchCost], x0, std0, lower, upper, stages: Sequence[Stage],
                      rng: np.random.Generator, prior_mean=None, prior_std=None, survival: float = 0.5,
                      kernel: float = 0.9, shrink: float = 0.93, min_std=None, mean_fraction: float = 0.4,
                      importance_correction: bool = False,
                      progress: Callable[[int], None] | None = None) -> SearchResult:
    """Minimize a batch cost by annealed iterated importance sampling (see the module docstring).

    Parameters
    ----------
    cost_fns : sequence of BatchCost, one per level; ``(N, D) -> (N,)``.
    x0 : (D,) float, centre of the first importance function (tracked pose, mean shape).
    std0 : (D,) float, its standard deviations (per dimension, in that dimension's units).
    lower, upper : (D,) float, box of the prior (joint limits); +-inf where unbounded.
    stages : sequence of Stage.
    rng : np.random.Generator.
    prior_mean, prior_std : (D,) float or None; Gaussian prior on the dimensions where std is finite.
    survival : float, wanted effective sample size fraction when choosing the temperature.
    kernel : float, kernel width of the next importance mixture as a fraction of the weighted
        particle spread per dimension (Sigma^(k+1) = diag((kernel * spread)^2)).
    shrink : float, the kernel width never grows and shrinks at least by this factor per iteration.
    min_std : (D,) float or None, floor of the kernel width (default std0 / 50).
    mean_fraction : float in [0, 1), weight of one extra mixture component at the weighted mean of
        the particles (recombination: averages out the noise of the unimportant dimensions;
        0 gives the paper's mixture exactly).
    importance_correction : bool, divide the weights by g(s) as the paper writes (pi = f / g). Off
        by default: on a 46-D toy problem it left the cost 50 % higher at 1,500 evaluations
        (it rewards samples from sparse regions, which helps sampling f but not minimizing it).
    progress : callable(evaluations_done_in_this_call) or None.
    """
    x0 = np.asarray(x0, dtype=np.float64)
    d = x0.size
    std0 = np.broadcast_to(np.asarray(std0, dtype=np.float64), (d,)).copy()
    lower = np.broadcast_to(np.asarray(lower, dtype=np.float64), (d,))
    upper = np.broadcast_to(np.asarray(upper, dtype=np.float64), (d,))
    if min_std is None:
        min_std = std0 / 50.0
    min_std = np.broadcast_to(np.asarray(min_std, dtype=np.float64), (d,))
    pmean = np.zeros(d) if prior_mean is None else np.asarray(prior_mean, dtype=np.float64)
    if not stages:
        raise ValueError("stages must name at least one Stage")
    x0 = np.clip(x0, lower, upper)

    evaluations = 0
    history = []
    best, best_cost, level = x0.copy(), np.inf, None
    particles, weights = x0[None, :].copy(), np.ones(1)

    def evaluate(xs, lvl):
        nonlocal evaluations
        c = np.asarray(cost_fns[lvl](xs), dtype=np.float64).reshape(len(xs))
        evaluations += len(xs)
        if progress is not None:
            progress(len(xs))
        return np.where(np.isfinite(c), c, np.inf)

    for stage in stages:
        active = np.asarray(stage.active, dtype=bool).reshape(d)
        if not active.any() or stage.iterations <= 0 or stage.particles <= 0:
            continue
        if level is not None and stage.level != level:
            best_cost = float(evaluate(best[None], stage.level)[0])  # re-score across levels
        level = stage.level
        n = int(stage.particles)
        std = np.maximum(std0 * stage.spread, min_std)
        first = True
        for _ in range(stage.iterations):
            if first:
                # The stage's first importance function: a Gaussian around the best state so far
                # (around x0 for the very first stage), with inactive dims from the parents.
                centres, cw = best[None, :], np.ones(1)
                parents = np.zeros(n, dtype=int)
                base = np.repeat(best[None, :], n, axis=0)
            else:
                # the mixture of the paper, plus (optionally) a component at the weighted mean
                mean = weights @ particles
                centres = np.vstack([particles, mean[None]])
                cw = np.concatenate([weights * (1.0 - mean_fraction), [mean_fraction]])
                parents = systematic_resample(cw / cw.sum(), rng, n)
                base = centres[parents].copy()
            noise = rng.standard_normal((n, d)) * std
            xs = base.copy()
            xs[:, active] = base[:, active] + noise[:, active]
            xs = reflect_into(xs, lower, upper)
            xs[0] = best  # elitism: the best state survives (x0 itself at the very first iteration)
            costs = evaluate(xs, level) if best_cost == np.inf else np.concatenate(
                [[best_cost], evaluate(xs[1:], level)])
            log_extra = _log_prior(xs, pmean, prior_std)
            if importance_correction:
                log_extra = log_extra - _log_mixture(xs[:, active], centres[:, active], cw, std[active])
            t, w = anneal_temperature(costs, log_extra, survival)
            i = int(np.argmin(costs))
            if costs[i] < best_cost or best_cost == np.inf:
                best, best_cost = xs[i].copy(), float(costs[i])
            particles, weights = xs, w
            history.append((evaluations, best_cost, level))
            # next kernel: weighted spread of the particles, shrunk, floored
            mu = w @ xs
            spread = np.sqrt(np.maximum(w @ (xs - mu) ** 2, 0.0))
            std = np.where(active, np.clip(kernel * spread, min_std, std * shrink), std)
            first = False

    return SearchResult(best=best, cost=float(best_cost), evaluations=evaluations, history=history,
                        particles=particles, weights=weights, level=level or 0)
