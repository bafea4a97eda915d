from dataclasses import replace

import numpy as np
import pytest

from scapecap.fit.contour import bilinear, boundary_points, contour_refine, rim_vertices, signed_distance, view_data
from scapecap.fit.frame import (FitConfig, batch_cost, body_space, contour_refine_state, fit_frame, level_costs,
                                refine_steps)
from scapecap.render.cost import Likelihood
from scapecap.render.silhouette import SilhouetteRenderer
from scapecap.render.standin import ring_cameras


def _square(h=40, w=50, box=(10, 30, 15, 40)):
    m = np.zeros((h, w), bool)
    m[box[0]:box[1], box[2]:box[3]] = True
    return m


def test_signed_distance_is_negative_inside_positive_outside_and_small_on_the_boundary():
    m = _square()
    sd = signed_distance(m)
    assert sd.dtype == np.float32 and sd.shape == m.shape
    assert sd[20, 27] < -5 and sd[2, 2] > 5
    assert abs(sd[20, 15]) <= 1.0 and abs(sd[20, 14]) <= 1.0  # the first pixel in and the last one out
    np.testing.assert_allclose(sd[20, 0:14], np.arange(15, 1, -1), atol=1e-4)  # distance along the row


def test_bilinear_is_exact_on_a_linear_field_and_clamps_to_the_image():
    yy, xx = np.mgrid[0:20, 0:30].astype(np.float32)
    f = 2 * xx + 3 * yy + 1
    pts = np.array([[3.25, 4.5], [10.0, 10.0], [28.9, 18.2]])
    val, grad = bilinear(f, pts)
    np.testing.assert_allclose(val, 2 * pts[:, 0] + 3 * pts[:, 1] + 1, atol=1e-4)
    np.testing.assert_allclose(grad, [[2, 3]] * 3, atol=1e-5)
    far, _ = bilinear(f, np.array([[-5.0, -5.0]]))
    assert abs(far[0] - 1.0) < 1e-3


def test_boundary_points_lie_on_the_boundary_about_spacing_apart():
    m = _square()
    pts = boundary_points(m, spacing=3)
    sd = signed_distance(m)
    assert len(pts) == pytest.approx(2 * (20 + 25) / 3, abs=3)
    assert np.all(np.abs(sd[pts[:, 1].astype(int), pts[:, 0].astype(int)]) <= 1.0)
    assert len(boundary_points(np.zeros((10, 10), bool))) == 0


def test_rim_vertices_are_the_ones_on_the_rendered_boundary():
    m = _square()
    proj = np.array([[15.0, 20.0], [27.0, 20.0], [39.0, 12.0], [5.0, 5.0], [np.nan, 3.0], [-4.0, 20.0]])
    np.testing.assert_array_equal(rim_vertices(m, proj), [0, 2])


SIZE = (400, 300)


@pytest.fixture(scope="module")
def scape_truth(scape):
    """A walking state with a shape away from the mean, its silhouettes in 4 small views and the
    three likelihood levels."""
    from scapecap.body import skeleton as sk

    space = body_space(scape)
    pose = np.zeros(sk.N_POSE)
    for name, v in (("root_twist", 0.7), ("l_shoulder_flex", 0.4), ("r_shoulder_flex", -0.3), ("l_elbow_flex", 0.5),
                    ("l_hip_flex", 0.35), ("r_hip_flex", -0.2), ("r_knee_flex", 0.6)):
        pose[sk.pose_index(name)] = v
    beta = np.zeros(space.n_betas)
    beta[:4] = np.array([1.5, -1.2, 1.0, 0.8]) * space.beta_std[:4]
    x = space.join(beta, pose, [0.2, -0.1, 0.95])
    cams = ring_cameras(4, SIZE, radius_m=3.5)
    r = SilhouetteRenderer(cams, scape.faces)
    masks = r.render(scape.mesh(*space.split(x)))
    r.release()
    liks = (Likelihood(cams, masks, scape.lowres.faces, 0.5, a=0.5),
            Likelihood(cams, masks, scape.lowres.faces, 1.0, a=0.5),
            Likelihood(cams, masks, scape.faces, 1.0, a=0.5))
    yield space, x, liks
    for lk in liks:
        lk.release()


def _mean_shape_start(space, x):
    """The contour tests' start: the mean shape at ``x``'s pose and T plus 0.03 noise (seed 0),
    and the coordinate units (the refinement's steps, shape x 3): ((D,), (D,))."""
    start = x.copy()
    start[:space.n_betas] = 0.0
    start[space.n_betas:] += np.random.default_rng(0).normal(0, 0.03, space.dim - space.n_betas)
    return start, refine_steps(space) * np.where(space.mask("shape"), 3.0, 1.0)


def test_contour_refinement_finds_the_shape_and_pose_together(scape, scape_truth):
    """From the mean shape at a slightly wrong pose, the contour steps lower the silhouette cost to
    a fifth and move the shape towards the truth: its rest mesh over twice as near the true one as
    the mean shape's.
    (The same seed giving the same fit is tested on the fit command, in fresh processes: inside
    a full pytest session this call's path once differed from a lone run's, so the bounds leave
    room for that.)"""
    space, x, liks = scape_truth
    fns, _ = level_costs(scape, liks, space)
    start, scale = _mean_shape_start(space, x)
    c0 = float(fns[1](start[None])[0])
    act = space.free(False)
    res = contour_refine_state(scape, liks[1], liks[2], space, fns[1], start, c0, scale, act, 15)
    # the kept cost is the state's cost as one of a batch of 3: a mesh drawn in another slot of the
    # renderer's framebuffer may differ by a pixel at an edge (measured: 1 pixel, 0.2 % of the cost)
    assert res.cost < 0.2 * c0 and res.cost == pytest.approx(float(fns[1](res.x[None])[0]), rel=5e-3)
    assert 4 <= res.evaluations == 4 * res.iterations
    assert [c for _, c in res.history] == sorted([c for _, c in res.history], reverse=True)
    # the shape, as the rest meshes' mean vertex distance to the true shape's (start: the mean shape)
    zero = np.zeros(scape.n_dof), np.zeros(3)
    rest = lambda s: scape.mesh(s[:space.n_betas], *zero)  # noqa: E731
    d = lambda s: float(np.linalg.norm(rest(s) - rest(x), axis=1).mean())  # noqa: E731
    assert d(res.x) < 0.5 * d(start), (d(res.x), d(start))  # measured 11.4 against 28.6 mm
    # with the shape fixed (--shared-shape) the shape stays as it is
    fixed = contour_refine_state(scape, liks[1], liks[2], space, fns[1], start, c0, scale, space.free(True), 5)
    np.testing.assert_array_equal(fixed.x[:space.n_betas], start[:space.n_betas])
    assert fixed.cost <= c0


def test_contour_steps_on_the_full_mesh_with_the_low_resolution_jacobian(scape, scape_truth, monkeypatch):
    """At the full level with ``lowres_jacobian``, the finite differences come from the
    low-resolution model (mapped onto the full vertices): the full model draws one mesh an
    iteration, and the steps still lower the cost and move the shape towards the truth."""
    space, x, liks = scape_truth
    fns, _ = level_costs(scape, liks, space)
    start, scale = _mean_shape_start(space, x)
    c0 = float(fns[2](start[None])[0])
    full_batches, low_batches = [], []
    full_meshes, low_meshes = type(scape).meshes, type(scape.lowres).meshes

    def spy(self, betas, *a, **k):
        (low_batches if self is scape.lowres else full_batches).append(np.atleast_2d(betas).shape[0])
        return (low_meshes if self is scape.lowres else full_meshes)(self, betas, *a, **k)

    monkeypatch.setattr(type(scape), "meshes", spy)
    res = contour_refine_state(scape, liks[2], liks[2], space, fns[2], start, c0, scale, space.free(False), 8,
                               lowres_jacobian=True)
    monkeypatch.undo()
    n = int(space.free(False).sum())
    assert res.iterations >= 2 and low_batches.count(n + 1) == res.iterations  # one Jacobian an iteration
    assert max(full_batches) <= 3  # the iteration's own mesh, and the batches of 3 steps the cost draws
    assert res.cost < 0.3 * c0, (res.cost, c0)  # measured 0.10
    zero = np.zeros(scape.n_dof), np.zeros(3)
    rest = lambda s: scape.mesh(s[:space.n_betas], *zero)  # noqa: E731
    d = lambda s: float(np.linalg.norm(rest(s) - rest(x), axis=1).mean())  # noqa: E731
    assert d(res.x) < 0.65 * d(start), (d(res.x), d(start))  # measured 15.2 against 28.6 mm


def test_contour_refinement_keeps_the_start_when_no_step_lowers_the_cost():
    calls = []

    def cost_fn(xs):
        calls.append(len(xs))
        return np.full(len(xs), 5.0)

    m = _square()
    vd = [view_data(type("Cam", (), {"project": staticmethod(lambda p, distort=False: p[..., :2])})(), m)]
    verts = np.array([[15.0, 20.0, 0.0], [39.0, 12.0, 0.0], [27.0, 10.0, 0.0], [20.0, 29.0, 0.0]])

    def mesh_fn(xs):
        return verts[None] + np.asarray(xs)[:, None, :]

    res = contour_refine(cost_fn, mesh_fn, lambda v: [m], vd, np.zeros(3), 1.0, np.ones(3), -np.ones(3) * 9,
                         np.ones(3) * 9, np.array([True, True, False]), iterations=10, patience=2)
    np.testing.assert_array_equal(res.x, np.zeros(3))
    assert res.cost == 1.0 and res.iterations == 2 and res.evaluations == 8 and calls == [3, 3]


def test_fit_frame_records_the_contour_refinement_and_only_keeps_it_when_it_pays():
    from fit_toy_take import TRUE_POSE, TRUE_T, toy_likelihoods

    model, liks = toy_likelihoods()
    cfg = FitConfig(evaluations=200, particles=20, rounds=1, polish=0.0, contour_iterations=0)
    start = TRUE_POSE + np.array([0.15, 0.1, -0.2, 0.2, 0.15, -0.15, 0.2])
    plain = fit_frame(model, liks, start, TRUE_T + 0.03, np.random.default_rng(3), cfg)
    ctr = fit_frame(model, liks, start, TRUE_T + 0.03, np.random.default_rng(3), FitConfig(
        evaluations=200, particles=20, rounds=1, polish=0.0, contour_iterations=8))
    rec = ctr.record
    assert "contour" not in plain.record and rec["contour"]["iterations"] <= 8
    assert rec["cost"] <= plain.record["cost"] and rec["contour"]["kept"] == (rec["cost"] < plain.record["cost"])
    assert rec["evaluations"] == plain.record["evaluations"] + rec["contour"]["evaluations"]
    assert rec["contour"]["twin"] is False  # the toy model has no twin (not on the body skeleton)
    space = body_space(model)
    fine = batch_cost(model, liks[1], space)
    assert rec["cost"] == pytest.approx(float(fine(ctr.x[None])[0]))
    for lk in liks:
        lk.release()


def test_fit_frame_takes_the_front_back_twin_when_its_contour_steps_end_lower(scape, scape_truth):
    """Rounds that end facing backwards (a budget too small to turn round): the twin of their
    result, after the contour steps, wins and faces the right way."""
    from scapecap.body import skeleton as sk
    from scapecap.fit.frame import twin_state

    space, x, liks = scape_truth
    _, pf, tf = space.split(twin_state(scape, space, x))
    cfg = FitConfig(evaluations=60, particles=10, rounds=1, polish=0.0, twin=False, scans=0, scan_arms=False,
                    shape_grid=0, contour_iterations=10)
    res = fit_frame(scape, liks, pf, tf, np.random.default_rng(0), cfg)
    k = sk.pose_index("root_twist")
    p = space.split(x)[1]
    assert res.record["contour"]["twin"] is True
    assert np.cos(space.split(res.x)[1][k] - p[k]) > np.cos(0.3)
    off = fit_frame(scape, liks, pf, tf, np.random.default_rng(0), replace(cfg, contour_twin=False))
    assert off.record["contour"]["twin"] is False and np.cos(space.split(off.x)[1][k] - p[k]) < 0
