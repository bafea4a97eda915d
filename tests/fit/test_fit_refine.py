import numpy as np

from scapecap.fit.refine import pattern_search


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
