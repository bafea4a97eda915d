"""Annealed importance-sampling search over a parameter vector (paper section 4; Deutscher & Reid 2005).

A generic, pure module shared by the cylinder tracker (``scapecap.track``) and the SCAPE fit
(``scapecap.fit``). It knows nothing about bodies or images: it minimizes a *batch cost*
``costs(particles (N, D)) -> (N,)`` (a negative log-likelihood plus prior, lower is better) over a
box of per-DOF ranges.

One annealing layer m (of M):

1. weight the particles by an annealed likelihood ``w_i ∝ exp(-beta_m * (c_i - min c))``;
2. choose ``beta_m`` by bisection so that the *survival rate* -- the effective sample size
   ``ESS = (sum w)^2 / sum w^2`` divided by N -- equals ``survival`` (default 0.5: about half the
   particles survive resampling, the paper's criterion; Deutscher's "particle survival rate"
   alpha). ESS/N falls monotonically from 1 at ``beta = 0`` towards 1/N as beta grows;
3. resample N particles (systematic resampling) by those weights;
4. diffuse each DOF with Gaussian noise ``sigma_m[d] = noise[d] * decay**m``, where ``noise`` is
   given in units of the DOF's ``scale`` (by default its range ``upper - lower``), so the noise
   shrinks layer by layer; results are reflected back into ``[lower, upper]``;
5. evaluate the costs of the new particles.

The estimate is the lowest-cost particle ever evaluated, or the weighted mean of the final
layer if that is better (it is evaluated too). Everything random comes from the
``np.random.Generator`` that the caller passes, so a seed gives the same result.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

CostsFn = Callable[[np.ndarray], np.ndarray]

#: Relative tolerance of the bisection on the survival rate.
SURVIVAL_TOL = 1e-3
#: Upper end of the bisection on beta, relative to 1 / (cost spread).
BETA_MAX_FACTOR = 1e6


def effective_sample_size(weights: np.ndarray) -> float:
    """ESS = (sum w)^2 / sum w^2 of non-negative weights (N,); between 1 and N."""
    w = np.asarray(weights, dtype=np.float64)
    s = w.sum()
    if not np.isfinite(s) or s <= 0:
        raise ValueError("weights must be non-negative with a positive finite sum")
    return float(s * s / np.sum(w * w))


def annealed_weights(costs: np.ndarray, beta: float) -> np.ndarray:
    """Normalized weights ``exp(-beta (c - min c))`` of costs (N,); infinite costs get weight 0."""
    c = np.asarray(costs, dtype=np.float64)
    finite = np.isfinite(c)
    if not finite.any():
        return np.full(c.shape, 1.0 / c.size)
    w = np.zeros_like(c)
    w[finite] = np.exp(-beta * (c[finite] - c[finite].min()))
    return w / w.sum()


def annealing_exponent(costs: np.ndarray, survival: float = 0.5, tol: float = SURVIVAL_TOL,
                       max_iter: int = 100) -> float:
    """The exponent beta >= 0 for which ESS(annealed_weights(costs, beta)) / N ~= ``survival``.

    Parameters
    ----------
    costs : (N,) float
        Costs of the particles (lower is better); non-finite costs count as weight 0.
    survival : float in (0, 1]
        Target survival rate ESS / N.

    Returns
    -------
    float
        beta found by bisection (on log beta); 0 if every finite cost is equal or survival is 1.
    """
    c = np.asarray(costs, dtype=np.float64).ravel()
    if c.size == 0:
        raise ValueError("costs must be (N,) with N >= 1; got an empty array")
    if not 0 < survival <= 1:
        raise ValueError(f"survival must be in (0, 1]; got {survival}")
    n = c.size
    finite = c[np.isfinite(c)]
    spread = finite.max() - finite.min() if finite.size else 0.0
    if spread <= 0 or survival >= 1:
        return 0.0

    def rate(beta):
        return effective_sample_size(annealed_weights(c, beta)) / n

    lo, hi = 0.0, 1.0 / spread
    while rate(hi) > survival and hi < BETA_MAX_FACTOR / spread:
        lo, hi = hi, hi * 4.0
    if rate(hi) > survival:  # cannot get that low (e.g. many exact ties at the minimum)
        return hi
    for _ in range(max_iter):
        mid = 0.5 * (lo + hi)
        r = rate(mid)
        if abs(r - survival) <= tol * survival:
            return mid
        if r > survival:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def systematic_resample(weights: np.ndarray, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Indices (n,) int drawn by systematic resampling from normalized weights (N,)."""
    w = np.asarray(weights, dtype=np.float64)
    n = w.size if n is None else int(n)
    cdf = np.cumsum(w)
    cdf /= cdf[-1]
    u = (rng.random() + np.arange(n)) / n
    return np.minimum(np.searchsorted(cdf, u, side="right"), w.size - 1)


def reflect_into(x: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Reflect values (..., D) at the bounds (D,) back into [lower, upper] (infinite bounds allowed)."""
    x = np.array(x, dtype=np.float64)
    lo = np.broadcast_to(lower, x.shape)
    hi = np.broadcast_to(upper, x.shape)
    for _ in range(2):
        below = x < lo
        x[below] = 2 * lo[below] - x[below]
        above = x > hi
        x[above] = 2 * hi[above] - x[above]
    return np.clip(x, lo, hi)


@dataclass
class AnnealResult:
    """What an annealed search returns.

    Attributes
    ----------
    best : (D,) float64
        Lowest-cost parameter vector found.
    best_cost : float
    particles : (N, D) float64
        Particle set after the last layer (for the next frame's prediction).
    costs : (N,) float64
        Their costs.
    weights : (N,) float64
        Their annealed, normalized weights at the last layer's exponent.
    betas, survival, layer_best : (M,) float64
        Per layer: exponent used, survival rate ESS/N achieved, best cost so far.
    evaluations : int
        Number of parameter vectors whose cost was evaluated.
    """

    best: np.ndarray
    best_cost: float
    particles: np.ndarray
    costs: np.ndarray
    weights: np.ndarray
    betas: np.ndarray
    survival: np.ndarray
    layer_best: np.ndarray
    evaluations: int


def _checked_costs(costs_fn: CostsFn, particles: np.ndarray) -> np.ndarray:
    c = np.asarray(costs_fn(particles), dtype=np.float64).ravel()
    if c.shape != (particles.shape[0],):
        raise ValueError(f"costs callback must return ({particles.shape[0]},); got {c.shape}")
    return np.where(np.isnan(c), np.inf, c)


def anneal_step(particles: np.ndarray, costs: np.ndarray, sigma: np.ndarray, lower: np.ndarray,
                upper: np.ndarray, rng: np.random.Generator, survival: float = 0.5, n: int | None = None):
    """One annealing layer's resample-and-diffuse (steps 1-4 of the module docstring).

    Parameters
    ----------
    particles : (N, D) float
    costs : (N,) float
        Costs of ``particles``.
    sigma : (D,) float
        Diffusion standard deviation per DOF, in the DOF's own units.
    lower, upper : (D,) float
        Bounds (may be infinite).
    rng : np.random.Generator
    survival : float
        Target ESS / N.
    n : int, optional
        Number of particles to draw (default N).

    Returns
    -------
    new_particles : (n, D) float64
        Resampled, diffused, reflected into the bounds (cost not yet evaluated).
    beta : float
    rate : float
        Survival rate ESS / N achieved.
    weights : (N,) float64
    """
    p = np.asarray(particles, dtype=np.float64)
    beta = annealing_exponent(costs, survival)
    w = annealed_weights(costs, beta)
    rate = effective_sample_size(w) / w.size
    idx = systematic_resample(w, rng, n)
    new = p[idx] + rng.standard_normal((idx.size, p.shape[1])) * np.asarray(sigma, dtype=np.float64)
    return reflect_into(new, lower, upper), beta, rate, w


@dataclass
class AnnealedSearch:
    """Annealed particle search over a D-dimensional box.

    Parameters
    ----------
    lower, upper : (D,) float
        Per-DOF bounds; infinite bounds are allowed where ``scale`` is given.
    scale : (D,) float or None
        Unit of the noise per DOF; default ``upper - lower`` (must then be finite). 0 freezes a DOF.
    particles : int
        N, number of particles per layer.
    layers : int
        M, number of annealing layers.
    noise : float or (D,) float
        Diffusion sigma at layer 0, as a fraction of ``scale``.
    decay : float
        Factor on the diffusion sigma from one layer to the next (0 < decay <= 1).
    survival : float
        Target survival rate ESS / N per layer (0.5: about half survive resampling).
    """

    lower: np.ndarray
    upper: np.ndarray
    scale: np.ndarray | None = None
    particles: int = 200
    layers: int = 10
    noise: float | np.ndarray = 0.1
    decay: float = 0.7
    survival: float = 0.5
    _scale: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        self.lower = np.asarray(self.lower, dtype=np.float64).ravel()
        self.upper = np.asarray(self.upper, dtype=np.float64).ravel()
        if self.lower.shape != self.upper.shape:
            raise ValueError(f"lower and upper must have the same shape (D,); got {self.lower.shape} and {self.upper.shape}")
        if np.any(self.lower > self.upper):
            raise ValueError("lower must be <= upper for every DOF")
        scale = self.upper - self.lower if self.scale is None else np.broadcast_to(
            np.asarray(self.scale, dtype=np.float64), self.lower.shape)
        if not np.all(np.isfinite(scale)) or np.any(scale < 0):
            raise ValueError("scale must be finite and >= 0 for every DOF (give scale where a bound is infinite)")
        self._scale = np.array(scale)
        if self.particles < 2 or self.layers < 1:
            raise ValueError(f"need particles >= 2 and layers >= 1; got {self.particles}, {self.layers}")
        if not 0 < self.decay <= 1:
            raise ValueError(f"decay must be in (0, 1]; got {self.decay}")

    @property
    def dim(self) -> int:
        return self.lower.size

    def sigma(self, layer: int) -> np.ndarray:
        """(D,) diffusion sigma of layer ``layer`` (0-based), in each DOF's units."""
        return np.asarray(self.noise, dtype=np.float64) * self._scale * self.decay ** layer

    def initial_particles(self, center: np.ndarray, rng: np.random.Generator, spread: float | np.ndarray = 1.0,
                          keep_center: bool = True) -> np.ndarray:
        """(N, D) particles around ``center`` (D,): Gaussian with sigma ``spread * sigma(0)``.

        ``keep_center`` puts ``center`` itself in as particle 0, so the search never ends worse.
        """
        c = np.asarray(center, dtype=np.float64).ravel()
        if c.shape != self.lower.shape:
            raise ValueError(f"center must be ({self.dim},); got {c.shape}")
        p = c + rng.standard_normal((self.particles, self.dim)) * (np.asarray(spread) * self.sigma(0))
        p = reflect_into(p, self.lower, self.upper)
        if keep_center:
            p[0] = np.clip(c, self.lower, self.upper)
        return p

    def run(self, costs_fn: CostsFn, start: np.ndarray, rng: np.random.Generator,
            progress: Callable[[int, int], None] | None = None, start_costs: np.ndarray | None = None) -> AnnealResult:
        """Minimize ``costs_fn`` starting from a centre (D,) or a particle set (N, D).

        Parameters
        ----------
        costs_fn : callable
            ``costs_fn(particles (K, D)) -> (K,)`` costs, lower is better; NaN counts as +inf.
        start : (D,) or (N, D) float
            A centre (particles are drawn around it, see :meth:`initial_particles`) or particles.
        rng : np.random.Generator
        progress : callable, optional
            ``progress(layer_done, layers)`` after each layer.
        start_costs : (N,) float, optional
            Known costs of a start particle set (e.g. the previous search's ``costs``), so it is
            not evaluated again (chained searches over different DOF subsets).
        """
        start = np.asarray(start, dtype=np.float64)
        if start.ndim == 1:
            particles = self.initial_particles(start, rng)
        elif start.ndim == 2 and start.shape[1] == self.dim:
            particles = reflect_into(start, self.lower, self.upper)
        else:
            raise ValueError(f"start must be ({self.dim},) or (N, {self.dim}); got {start.shape}")
        if start_costs is not None and start.ndim == 2:
            costs = np.asarray(start_costs, dtype=np.float64).ravel()
            if costs.shape != (particles.shape[0],):
                raise ValueError(f"start_costs must be ({particles.shape[0]},); got {costs.shape}")
            costs = np.where(np.isnan(costs), np.inf, costs)
            evaluations = 0
        else:
            costs = _checked_costs(costs_fn, particles)
            evaluations = particles.shape[0]
        i = int(np.argmin(costs))
        best, best_cost = particles[i].copy(), float(costs[i])
        betas, rates, layer_best = [], [], []
        for m in range(self.layers):
            particles, beta, rate, _ = anneal_step(particles, costs, self.sigma(m), self.lower, self.upper,
                                                   rng, self.survival, self.particles)
            costs = _checked_costs(costs_fn, particles)
            evaluations += particles.shape[0]
            i = int(np.argmin(costs))
            if costs[i] < best_cost:
                best, best_cost = particles[i].copy(), float(costs[i])
            betas.append(beta)
            rates.append(rate)
            layer_best.append(best_cost)
            if progress is not None:
                progress(m + 1, self.layers)
        beta = annealing_exponent(costs, self.survival)
        weights = annealed_weights(costs, beta)
        mean = reflect_into(weights @ particles, self.lower, self.upper)
        mean_cost = float(_checked_costs(costs_fn, mean[None])[0])
        evaluations += 1
        if mean_cost < best_cost:
            best, best_cost = mean, mean_cost
        return AnnealResult(best=best, best_cost=best_cost, particles=particles, costs=costs, weights=weights,
                            betas=np.array(betas), survival=np.array(rates), layer_best=np.array(layer_best),
                            evaluations=evaluations)
