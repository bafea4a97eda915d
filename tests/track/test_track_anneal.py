import numpy as np
import pytest

from scapecap.fit.anneal import (AnnealedSearch, anneal_step, annealed_weights, annealing_exponent,
                                 effective_sample_size, reflect_into, systematic_resample)


def rosen_like(p):
    # separable quadratic bowl with a minimum at (0.3, -0.2, 0.5, 0.1) plus a shallow ripple
    target = np.array([0.3, -0.2, 0.5, 0.1])
    d = p - target
    return np.sum(d * d, axis=1) + 0.01 * np.sum(np.sin(20 * p) ** 2, axis=1)


def test_search_finds_minimum_of_known_function():
    search = AnnealedSearch(lower=-np.ones(4), upper=np.ones(4), particles=150, layers=12, noise=0.2)
    res = search.run(rosen_like, np.zeros(4), np.random.default_rng(0))
    np.testing.assert_allclose(res.best, [0.3, -0.2, 0.5, 0.1], atol=0.05)
    assert res.best_cost < rosen_like(np.zeros((1, 4)))[0]
    assert np.all(np.diff(res.layer_best) <= 0)
    assert res.evaluations == 150 * 13 + 1


def test_multimodal_escapes_local_minimum():
    # two wells: a shallow one at -0.6 near the start and the deeper one at +0.7
    def f(p):
        x = p[:, 0]
        return np.minimum((x + 0.6) ** 2 + 0.3, 2 * (x - 0.7) ** 2)
    search = AnnealedSearch(lower=[-1.0], upper=[1.0], particles=100, layers=10, noise=0.5)
    res = search.run(f, np.array([-0.6]), np.random.default_rng(1))
    assert abs(res.best[0] - 0.7) < 0.05


@pytest.mark.parametrize("survival", [0.3, 0.5, 0.8])
def test_exponent_gives_requested_survival(survival):
    costs = np.random.default_rng(2).gamma(2.0, 3.0, size=500)
    beta = annealing_exponent(costs, survival)
    rate = effective_sample_size(annealed_weights(costs, beta)) / costs.size
    assert beta > 0
    assert abs(rate - survival) < 0.01
    # resampling by those weights keeps about ESS distinct particles (a loose check)
    idx = systematic_resample(annealed_weights(costs, beta), np.random.default_rng(3))
    assert 0.4 * survival < np.unique(idx).size / costs.size <= 1.0


def test_exponent_edge_cases():
    assert annealing_exponent(np.ones(10)) == 0.0
    assert annealing_exponent(np.array([1.0, np.inf, 2.0, 3.0])) > 0
    with pytest.raises(ValueError, match="survival"):
        annealing_exponent(np.arange(3.0), survival=0)
    with pytest.raises(ValueError, match="empty"):
        annealing_exponent(np.array([]))


def test_search_layers_report_half_survival():
    search = AnnealedSearch(lower=-np.ones(4), upper=np.ones(4), particles=200, layers=5, noise=0.2)
    res = search.run(rosen_like, np.zeros(4), np.random.default_rng(0))
    np.testing.assert_allclose(res.survival, 0.5, atol=0.02)


def test_determinism():
    search = AnnealedSearch(lower=-np.ones(4), upper=np.ones(4), particles=50, layers=4)
    a = search.run(rosen_like, np.zeros(4), np.random.default_rng(7))
    b = search.run(rosen_like, np.zeros(4), np.random.default_rng(7))
    c = search.run(rosen_like, np.zeros(4), np.random.default_rng(8))
    np.testing.assert_array_equal(a.best, b.best)
    np.testing.assert_array_equal(a.particles, b.particles)
    assert not np.array_equal(a.particles, c.particles)


def test_noise_shrinks_and_bounds_hold():
    search = AnnealedSearch(lower=[0.0, -np.inf], upper=[1.0, np.inf], scale=[1.0, 2.0], noise=0.3, decay=0.5)
    np.testing.assert_allclose(search.sigma(0), [0.3, 0.6])
    np.testing.assert_allclose(search.sigma(2), [0.075, 0.15])
    rng = np.random.default_rng(0)
    p, beta, rate, w = anneal_step(np.full((100, 2), 0.95), np.linspace(0, 1, 100), [0.5, 0.5],
                                   search.lower, search.upper, rng)
    assert p.shape == (100, 2) and np.all((p[:, 0] >= 0) & (p[:, 0] <= 1))
    np.testing.assert_allclose(reflect_into(np.array([[1.2, -0.1]]), [0, 0], [1, 1]), [[0.8, 0.1]])


def test_frozen_dof_and_start_set():
    search = AnnealedSearch(lower=-np.ones(2), upper=np.ones(2), scale=[1.0, 0.0], particles=20, layers=3)
    start = np.column_stack([np.linspace(-1, 1, 40), np.full(40, 0.25)])
    res = search.run(lambda p: (p[:, 0] - 0.5) ** 2, start, np.random.default_rng(0))
    assert res.particles.shape == (20, 2)
    np.testing.assert_allclose(res.particles[:, 1], 0.25)


def test_bad_inputs():
    with pytest.raises(ValueError, match="scale"):
        AnnealedSearch(lower=[0.0], upper=[np.inf])
    search = AnnealedSearch(lower=[0.0], upper=[1.0], particles=10, layers=1)
    with pytest.raises(ValueError, match=r"return \(10,\)"):
        search.run(lambda p: np.zeros(3), np.array([0.5]), np.random.default_rng(0))
    with pytest.raises(ValueError, match="start"):
        search.run(lambda p: p[:, 0], np.zeros((3, 2)), np.random.default_rng(0))
