import numpy as np
import pytest

from scapecap.fit.search import Stage, anneal_temperature, importance_search
from scapecap.fit.anneal import effective_sample_size


def quadratic(center, scale):
    def cost(x):
        return np.sum(((np.atleast_2d(x) - center) * scale) ** 2, axis=1)
    return cost


def test_finds_known_optimum_on_toy_problem():
    d = 8
    center = np.linspace(-0.5, 0.5, d)
    cost = quadratic(center, np.linspace(1, 3, d))
    st = [Stage("all", np.ones(d, bool), 30, 40)]
    r = importance_search([cost], np.zeros(d), np.full(d, 0.4), np.full(d, -2.0), np.full(d, 2.0), st,
                          np.random.default_rng(0))
    assert r.evaluations == 30 * 40 - 29  # the elite is not re-evaluated after the first iteration
    np.testing.assert_allclose(r.best, center, atol=0.05)
    assert r.cost < 1e-2 * cost(np.zeros((1, d)))[0]


def test_same_seed_same_result_and_bounds_respected():
    d = 5
    cost = quadratic(np.full(d, 3.0), np.ones(d))  # optimum outside the box
    st = [Stage("a", np.ones(d, bool), 5, 20)]
    lo, hi = np.full(d, -1.0), np.full(d, 1.0)
    a = importance_search([cost], np.zeros(d), np.ones(d), lo, hi, st, np.random.default_rng(3))
    b = importance_search([cost], np.zeros(d), np.ones(d), lo, hi, st, np.random.default_rng(3))
    np.testing.assert_array_equal(a.best, b.best)
    assert np.all(a.best <= 1.0) and np.all(a.best >= -1.0)
    assert np.all(a.best > 0.5)  # pushed towards the optimum on the boundary


def test_partition_moves_only_active_dims_and_levels_are_used():
    d = 4
    calls = {0: 0, 1: 0}

    def make(level):
        base = quadratic(np.ones(d), np.ones(d))

        def f(x):
            calls[level] += len(x)
            return base(x)
        return f

    active = np.array([True, True, False, False])
    st = [Stage("first", active, 4, 10, level=0), Stage("fine", active, 2, 10, level=1)]
    r = importance_search([make(0), make(1)], np.zeros(d), np.ones(d), np.full(d, -3.0), np.full(d, 3.0), st,
                          np.random.default_rng(1))
    np.testing.assert_array_equal(r.best[2:], 0.0)
    assert calls[0] > 0 and calls[1] > 0 and r.level == 1
    assert calls[0] + calls[1] == r.evaluations


def test_temperature_gives_half_survival():
    c = np.random.default_rng(0).uniform(0, 1, 200)
    t, w = anneal_temperature(c, survival=0.5)
    assert t > 0
    assert abs(effective_sample_size(w) / 200 - 0.5) < 0.02
    np.testing.assert_allclose(w.sum(), 1.0)


def test_empty_stages_rejected():
    with pytest.raises(ValueError, match="stages"):
        importance_search([quadratic(0, 1)], np.zeros(2), np.ones(2), -np.ones(2), np.ones(2), [],
                          np.random.default_rng(0))
