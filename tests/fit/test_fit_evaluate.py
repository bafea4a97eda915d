import numpy as np
import pytest
import trimesh

from scapecap.fit.evaluate import joint_error, sample_surface, surface_distance


def test_surface_distance_of_concentric_spheres():
    a = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    b = trimesh.creation.icosphere(subdivisions=4, radius=1.01)
    d = surface_distance(a.vertices, a.faces, b.vertices, b.faces, n=5000)
    assert d["mean"] == pytest.approx(0.01, abs=2e-3)
    z = surface_distance(a.vertices, a.faces, a.vertices, a.faces, n=5000)
    assert z["mean"] < 0.01
    p = sample_surface(a.vertices, a.faces, 100, seed=1)
    np.testing.assert_array_equal(p, sample_surface(a.vertices, a.faces, 100, seed=1))
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), 1.0, atol=2e-3)


def test_joint_error():
    assert joint_error({"a": [0, 0, 0], "b": [1, 0, 0]}, {"a": [0, 0, 0.1], "b": [1, 0, 0.3], "c": [0, 0, 0]}) \
        == pytest.approx(0.2)
    assert np.isnan(joint_error({"a": [0, 0, 0]}, {}))


def test_point_triangle_distance_regions():
    from scapecap.fit.evaluate import point_triangle_distance

    a, b, c = np.array([[0.0, 0, 0]]), np.array([[1.0, 0, 0]]), np.array([[0.0, 1, 0]])
    pts = np.array([[0.2, 0.2, 0.5], [-1, -1, 0], [2, 0, 0], [0.5, -1, 0], [1, 1, 0], [-1, 0.5, 0]])
    want = [0.5, np.sqrt(2), 1.0, 1.0, np.sqrt(2) / 2, 1.0]
    got = point_triangle_distance(pts, np.repeat(a, 6, 0), np.repeat(b, 6, 0), np.repeat(c, 6, 0))
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_line_minimum_finds_the_lowest_step():
    from scapecap.fit.evaluate import line_minimum

    steps = np.linspace(-1, 1, 21)
    x, d = np.array([1.0, 2.0]), np.array([0.0, 1.0])

    def cost(xs):  # lowest at x + 0.3 d
        return (xs[:, 1] - 2.3) ** 2 + xs[:, 0] ** 2

    assert steps[line_minimum(cost, x, d, steps)] == pytest.approx(0.3)


def test_project_tpose_recovers_a_shape_of_the_model(scape):
    from scapecap.fit.evaluate import project_tpose
    from scapecap.measure.tpose import tpose_mesh

    m = scape
    want = np.zeros(m.n_betas)
    want[:4] = [0.8, -0.5, 0.4, 0.3]
    want *= m.beta_std
    start = want + 0.3 * m.beta_std * np.where(np.arange(m.n_betas) % 2, 1.0, -1.0)
    v = tpose_mesh(m, want)[0] + [0.3, -0.2, 0.1]  # placement does not matter
    got = project_tpose(m, v, start)
    assert np.abs(tpose_mesh(m, got)[0] - tpose_mesh(m, want)[0]).max() < 2e-3


def test_model_floor_measures_the_likelihood_minimum(scape):
    """With a cost lowest at beta + 0.5 std along the arm-length direction, the floor reports that
    shape's arm span, and the height of beta itself (the height scan's minimum is at step 0)."""
    from scapecap.fit.evaluate import model_floor
    from scapecap.fit.frame import body_space, limb_length_directions
    from scapecap.measure.anthropometry import arm_span, height
    from scapecap.measure.tpose import tpose_mesh

    m = scape
    space = body_space(m)
    beta = np.zeros(m.n_betas)
    target = beta + 0.5 * limb_length_directions(m)["arms"] * m.beta_std
    frames = [{"frame": "f0", "pose": np.zeros(m.n_dof), "translation": np.zeros(3)}]

    def cost_for(frame):
        assert frame == "f0"
        return lambda xs: np.sum(((space.split(xs)[0] - target) / m.beta_std) ** 2, axis=1)

    floor = model_floor(m, beta, frames, cost_for, steps=np.linspace(-1, 1, 9))
    assert floor["arm_span_m"][0] == pytest.approx(arm_span(tpose_mesh(m, target)[0]), abs=1e-6)
    assert floor["height_m"][0] == pytest.approx(height(tpose_mesh(m, beta)[0]), abs=1e-6)
    assert floor["beta_arm_span_m"] < floor["arm_span_m"][0]


def test_truth_cost_ratio_compares_the_true_state_with_the_fit(scape):
    from scapecap.fit.evaluate import truth_cost_ratio
    from scapecap.fit.frame import body_space

    m = scape
    space = body_space(m)
    beta = 0.5 * m.beta_std
    frames = [{"frame": f, "pose": np.zeros(m.n_dof), "translation": [0.0, 0.0, t]}
              for f, t in (("a", 0.0), ("b", 1.0))]
    fits = {"a": {"betas": np.zeros(m.n_betas), "pose": np.zeros(m.n_dof), "translation": [0.0, 0.0, 0.0]},
            "b": {"betas": beta, "pose": np.zeros(m.n_dof), "translation": [0.0, 0.0, 3.0]}}

    def cost_for(frame):  # distance of (beta, tz) to a target state of that frame
        target = {"a": (beta, 0.5), "b": (beta, 2.0)}[frame]

        def cost(xs):
            b, _, t = space.split(xs)
            return np.sum(((b - target[0]) / m.beta_std) ** 2, axis=1) + (t[:, 2] - target[1]) ** 2 + 1.0
        return cost

    got = truth_cost_ratio(space, beta, frames + [{"frame": "c", "pose": np.zeros(m.n_dof), "translation": [0, 0, 0]}],
                           fits, cost_for)
    # a: the truth (beta, 0) costs 0.25 + 1, the fit (0, 0) n_betas * 0.25 + 0.25 + 1; b: both 1 + 1; c: no fit
    np.testing.assert_allclose(got, [1.25 / (0.25 * m.n_betas + 1.25), 1.0])
