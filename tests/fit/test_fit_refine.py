import numpy as np
import pytest

from scapecap.fit.refine import cma_search, pattern_search


def cost(x):
    x = np.atleast_2d(x)
    return np.sum((x - np.array([0.3, -0.2, 0.1])) ** 2 * np.array([1.0, 4.0, 9.0]), axis=1)


def test_pattern_search_converges_within_budget_and_is_deterministic():
    x0 = np.zeros(3)
    r = pattern_search(cost, x0, float(cost(x0)[0]), np.full(3, 0.2), -np.ones(3), np.ones(3), 400,
                       min_steps=np.full(3, 1e-4))
    assert r.evaluations <= 400
    np.testing.assert_allclose(r.x, [0.3, -0.2, 0.1], atol=2e-3)
    r2 = pattern_search(cost, x0, float(cost(x0)[0]), np.full(3, 0.2), -np.ones(3), np.ones(3), 400,
                        min_steps=np.full(3, 1e-4))
    np.testing.assert_array_equal(r.x, r2.x)
    assert [c for _, c in r.history] == sorted([c for _, c in r.history], reverse=True)


def test_inactive_dims_and_bounds():
    x0 = np.zeros(3)
    act = np.array([True, False, True])
    r = pattern_search(cost, x0, float(cost(x0)[0]), np.full(3, 0.2), np.array([-1, -1, -1.0]),
                       np.array([0.2, 1, 1.0]), 200, active=act)
    assert r.x[1] == 0.0
    assert r.x[0] <= 0.2 + 1e-12


def test_stops_when_gain_per_evaluation_is_low():
    x0 = np.array([0.3, -0.2, 0.1]) + 1e-3
    r = pattern_search(cost, x0, float(cost(x0)[0]), np.full(3, 0.05), -np.ones(3), np.ones(3), 1000,
                       min_gain_per_evaluation=1.0)
    assert r.stopped == "slow" and r.evaluations < 20


def ridge(x):
    """A kinked valley: |x0 - x1| + 0.05 (x0 + x1 - 1)^2 + x2^2 (minimum at (0.5, 0.5, 0)). At (0, 0, 0)
    every coordinate move is uphill in both directions; only the joint move (x0 and x1 together) goes down."""
    x = np.atleast_2d(x)
    return np.abs(x[:, 0] - x[:, 1]) + 0.05 * (x[:, 0] + x[:, 1] - 1.0) ** 2 + x[:, 2] ** 2


def test_cma_search_goes_down_a_kinked_valley_that_stalls_the_pattern_search():
    x0 = np.zeros(3)
    c0 = float(ridge(x0)[0])
    lo, hi = -np.ones(3), np.ones(3)
    p = pattern_search(ridge, x0, c0, np.full(3, 0.1), lo, hi, 600)
    r = cma_search(ridge, x0, c0, np.full(3, 0.1), lo, hi, 600, np.random.default_rng(0), sigma=1.0, popsize=8)
    assert p.cost > 0.045  # stuck at the kink
    assert r.cost < 0.01 and r.evaluations <= 600 and r.evaluations % 8 == 0
    assert np.all(r.x >= lo) and np.all(r.x <= hi)
    assert [c for _, c in r.history] == sorted([c for _, c in r.history], reverse=True)
    again = cma_search(ridge, x0, c0, np.full(3, 0.1), lo, hi, 600, np.random.default_rng(0), sigma=1.0, popsize=8)
    np.testing.assert_array_equal(r.x, again.x)


def test_cma_search_keeps_inactive_dims_bounds_and_the_start_when_nothing_is_better():
    x0 = np.zeros(3)
    act = np.array([True, False, True])
    hi = np.array([0.2, 1.0, 1.0])
    r = cma_search(cost, x0, float(cost(x0)[0]), np.full(3, 0.1), -np.ones(3), hi, 240,
                   np.random.default_rng(1), sigma=1.0, popsize=8, active=act)
    assert r.x[1] == 0.0 and r.x[0] <= 0.2 and r.cost < float(cost(x0)[0])
    best = np.array([0.3, -0.2, 0.1])
    s = cma_search(cost, best, 0.0, np.full(3, 0.1), -np.ones(3), np.ones(3), 80, np.random.default_rng(2))
    np.testing.assert_array_equal(s.x, best)
    assert s.cost == 0.0
    tiny = cma_search(cost, x0, 1.0, np.full(3, 0.1), -np.ones(3), np.ones(3), 5, np.random.default_rng(2),
                      popsize=8)
    assert tiny.evaluations == 0 and tiny.cost == 1.0


def test_cma_search_stops_when_gain_per_evaluation_is_low():
    x0 = np.array([0.3, -0.2, 0.1]) + 1e-4
    r = cma_search(cost, x0, float(cost(x0)[0]), np.full(3, 0.01), -np.ones(3), np.ones(3), 1000,
                   np.random.default_rng(0), popsize=8, min_gain_per_evaluation=1.0, window=3)
    assert r.stopped == "slow" and r.evaluations == 24


def test_cma_search_basis_identity_is_the_plain_search_and_a_basis_couples_the_moves():
    seen = []

    def valley(xs):  # lowest at (0.5, 0.5): (x0 + x1 - 1)^2 + 400 (x0 - x1)^2
        xs = np.atleast_2d(xs)
        seen.append(xs.copy())
        return (xs[:, 0] + xs[:, 1] - 1.0) ** 2 + 400.0 * (xs[:, 0] - xs[:, 1]) ** 2

    x0, lo, hi, sc = np.zeros(2), -np.ones(2), np.ones(2), np.full(2, 0.05)
    plain = cma_search(valley, x0, 1.0, sc, lo, hi, 48, np.random.default_rng(4), sigma=0.5, popsize=8)
    same = cma_search(valley, x0, 1.0, sc, lo, hi, 48, np.random.default_rng(4), sigma=0.5, popsize=8,
                      basis=np.eye(2))
    np.testing.assert_allclose(same.x, plain.x, atol=1e-12)
    assert same.cost == pytest.approx(plain.cost, abs=1e-12)
    seen.clear()
    # the first coordinate moves both dimensions together, the second x1 by a thousandth as much
    along = cma_search(valley, x0, 1.0, sc, lo, hi, 96, np.random.default_rng(4), sigma=0.5, popsize=8,
                       basis=np.array([[1.0, 0.0], [1.0, 1e-3]]))
    pts = np.concatenate(seen)
    assert np.abs(pts[:, 0] - pts[:, 1]).max() < 0.05 * np.abs(pts[:, 0]).max()  # samples along the valley
    assert along.cost < 0.5 and np.abs(along.x[0] - along.x[1]) < 0.01
    assert np.all(along.x >= lo) and np.all(along.x <= hi)
