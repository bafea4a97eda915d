from dataclasses import replace

import numpy as np
import pytest

from fit_toy_take import TRUE_POSE, TRUE_T, toy_likelihoods
from scapecap.fit.frame import FitConfig, body_space, default_stages, dof_group, fit_frame
from scapecap.fit.toy import ToyModel
from scapecap.render.cost import Likelihood
from scapecap.render.silhouette import SilhouetteRenderer
from scapecap.render.standin import ring_cameras


@pytest.fixture(scope="module")
def setup():
    model, liks = toy_likelihoods()
    yield model, liks
    for lk in liks:
        lk.release()


def test_body_space_layout_and_groups():
    m = ToyModel()
    s = body_space(m)
    assert s.dim == 2 + 7 + 3
    b, p, t = s.split(np.arange(s.dim, dtype=float))
    assert b.tolist() == [0, 1] and p.shape == (7,) and t.tolist() == [9, 10, 11]
    np.testing.assert_array_equal(s.join(b, p, t), np.arange(s.dim))
    assert s.groups[2] == "root" and s.groups[4] == "arms" and s.groups[6] == "legs" and s.groups[3] == "torso"
    assert dof_group("l_knee_flex") == "legs" and dof_group("head_lat") == "torso"
    assert s.free(False).all() and s.free(False).shape == (s.dim,)
    np.testing.assert_array_equal(s.free(True), ~s.mask("shape"))
    stages, refine = default_stages(s, FitConfig(evaluations=1500, particles=40))
    total = sum(st.evaluations for st in stages) + refine
    assert abs(total - 1500) <= 80
    assert stages[0].level == 0 and stages[-1].level == 1
    assert not stages[1].active[:2].any()  # limbs stage leaves the shape alone


def test_fit_improves_cost_from_perturbed_start_and_is_deterministic(setup):
    model, liks = setup
    cfg = FitConfig(evaluations=300, particles=20, rounds=3, polish=0.0, contour_iterations=0)  # their own tests
    start = TRUE_POSE + np.array([0.15, 0.1, -0.2, 0.2, 0.15, -0.15, 0.2])
    a = fit_frame(model, liks, start, TRUE_T + 0.03, np.random.default_rng(5), cfg, frame="f")
    rec = a.record
    assert rec["cost"] < 0.5 * rec["init_cost"]
    assert rec["precision"] > 0.9 and rec["recall"] > 0.9
    assert rec["evaluations"] <= 300 * cfg.rounds + 15
    assert len(rec["rounds"]) == 3 and rec["cost"] == min(r["cost"] for r in rec["rounds"])
    assert sum(r["evaluations"] for r in rec["rounds"]) == rec["evaluations"]
    one = fit_frame(model, liks, start, TRUE_T + 0.03, np.random.default_rng(5), replace(cfg, rounds=1))
    assert one.record["evaluations"] <= 305 and one.record["cost"] >= rec["cost"]
    assert set(["betas", "pose", "translation", "joints", "cost", "precision", "recall", "evaluations",
                "seconds", "format_version", "frame"]) <= set(rec)
    assert len(rec["joints"]) == 15 and "l_knee" in rec["joints"]
    costs = [h[1] for h in rec["history"] if h[2] == 2]
    assert min(costs) == pytest.approx(rec["cost"])
    steps = [h[0] for h in rec["history"]]
    assert steps == sorted(steps) and steps[-1] <= rec["evaluations"]
    b = fit_frame(model, liks, start, TRUE_T + 0.03, np.random.default_rng(5), cfg, frame="f")
    np.testing.assert_array_equal(a.x, b.x)
    assert a.record["cost"] == b.record["cost"]


def test_fixed_shape_is_kept_and_no_refine(setup):
    model, liks = setup
    beta = np.array([0.5, -0.5])
    cfg = FitConfig(evaluations=120, particles=20, refine=False)
    r = fit_frame(model, liks, TRUE_POSE, TRUE_T, np.random.default_rng(0), cfg, beta=beta)
    np.testing.assert_array_equal(r.record["betas"], beta)
    assert r.record["refine"]["evaluations"] == 0 and r.record["shared_shape"]


def _walking_state(space):
    from scapecap.body import skeleton as sk

    pose = np.zeros(sk.N_POSE)
    for name, v in (("root_twist", 0.7), ("l_shoulder_flex", 0.4), ("r_shoulder_flex", -0.3), ("l_elbow_flex", 0.5),
                    ("l_hip_flex", 0.35), ("r_hip_flex", -0.2), ("r_knee_flex", 0.6), ("torso_lat", 0.05)):
        pose[sk.pose_index(name)] = v
    return space.join(np.zeros(space.n_betas), pose, [0.2, -0.1, 0.95])


def test_twin_state_puts_each_joint_where_its_other_side_was(scape):
    from scapecap.body import skeleton as sk
    from scapecap.fit.frame import _swap_sides, twin_state

    space = body_space(scape)
    x = _walking_state(space)
    tw = twin_state(scape, space, x)
    b, p, t = space.split(x)
    bt, pt, tt = space.split(tw)
    np.testing.assert_array_equal(bt, b)
    assert np.all(tw >= space.lower - 1e-9) and np.all(tw <= space.upper + 1e-9)
    k = sk.pose_index("root_twist")
    assert np.cos(pt[k] - p[k]) < -0.95  # turned round
    j = scape.joints(b, p, t)[_swap_sides(scape.joint_names)]
    jt = scape.joints(bt, pt, tt)
    err = np.linalg.norm(jt - j, axis=1)
    names = list(scape.joint_names)
    assert err[names.index("pelvis")] < 0.02 and err[names.index("neck")] < 0.02, err
    # a knee bent backward cannot be copied onto a twin facing the other way: a compromise there,
    # but far nearer than the angles-only twin
    simple = scape.joints(b, sk.front_back_twin(p), t)
    assert err.mean() < 0.3 * np.linalg.norm(simple - j, axis=1).mean(), err


def test_batched_jacobian_gives_scipys_2_point_numbers():
    from scipy.optimize import least_squares
    from scipy.optimize._numdiff import approx_derivative

    from scapecap.fit.frame import _batched_jacobian

    calls = []

    def batch(xs):  # (N, 3) -> (N, 4), nonlinear, one call for all the points
        xs = np.atleast_2d(xs)
        calls.append(len(xs))
        return np.stack([np.sin(xs[:, 0]) * xs[:, 1], xs[:, 1] ** 3, np.exp(xs[:, 2]) - xs[:, 0], xs.sum(1)], 1)

    def fun(x):
        return batch(x)[0]

    bounds = (np.array([-1.0, 0.0, -np.inf]), np.array([1.0, 2.0, 0.5]))
    jac = _batched_jacobian(fun, batch, 1e-4, bounds)
    if jac == "2-point":
        pytest.skip("this scipy's approx_derivative has no workers argument")
    for x in (np.array([0.3, 1.2, -0.4]), np.array([1.0, 0.0, 0.5]), np.array([0.0, 2.0, 0.0])):  # inside, at bounds
        calls.clear()
        got = jac(x)
        assert calls == [1, 3]  # f0, then the 3 perturbed points at once
        want = approx_derivative(fun, x, method="2-point", rel_step=1e-4, bounds=bounds)
        np.testing.assert_array_equal(got, want)
    x0 = np.array([0.5, 1.5, 0.2])
    a = least_squares(fun, x0, bounds=bounds, diff_step=1e-4, max_nfev=50)
    b = least_squares(fun, x0, bounds=bounds, diff_step=1e-4, max_nfev=50, jac=jac)
    np.testing.assert_array_equal(a.x, b.x)


def test_shape_directions_are_cached_per_model(scape):
    from scapecap.fit.frame import shape_directions

    d = shape_directions(scape)
    assert getattr(scape, "_fit_shape_directions", None) is not None
    d[:] = 0.0  # callers get a copy
    again = shape_directions(scape)
    assert again.shape == (2, scape.n_betas)
    np.testing.assert_allclose(np.linalg.norm(again, axis=1), 1.0)
    assert abs(float(again[0] @ again[1])) < 1e-9
    np.testing.assert_array_equal(again, shape_directions(scape))


def test_chain_candidates_bend_the_elbow_and_keep_the_wrist_near(scape):
    from scapecap.fit.frame import chain_candidates, chain_scans

    space = body_space(scape)
    x = _walking_state(space)
    names = list(space.names)
    cands = chain_candidates(scape, space, x, width=0.6, points=7)
    assert len(cands) == 4  # two arms, two legs
    elbow = names.index("l_elbow_flex")
    arm = cands[0]
    assert np.ptp(arm[:, elbow]) > 0.8
    others = np.ones(space.dim, bool)
    others[[names.index(f"l_{n}") for n in ("elbow_flex", "shoulder_flex", "shoulder_abd", "shoulder_twist")]] = False
    np.testing.assert_array_equal(arm[:, others], np.repeat(x[None], len(arm), 0)[:, others])
    wrist = scape.joint_names.index("l_wrist")
    b, p, t = space.split(arm)
    moved = np.linalg.norm(scape.joints_batch(b, p, t)[:, wrist] - scape.joints(*space.split(x))[wrist], axis=1)
    alone = np.repeat(x[None], len(arm), 0)
    alone[:, elbow] = arm[:, elbow]
    b, p, t = space.split(alone)
    unmoved = np.linalg.norm(scape.joints_batch(b, p, t)[:, wrist] - scape.joints(*space.split(x))[wrist], axis=1)
    # (a straighter elbow makes the arm longer: the wrist cannot stay exactly)
    assert np.all(moved <= unmoved + 1e-9) and moved.mean() < 0.7 * unmoved.mean()
    # the scan goes where a cost wants the elbow (here: 0.35 rad more bent), and only if it is better

    def cost(xs):
        return np.abs(xs[:, elbow] - (x[elbow] + 0.35))

    x2, c2, evals, hist = chain_scans(cost, scape, space, x, float(cost(x[None])[0]), width=0.6, points=13)
    assert abs(x2[elbow] - (x[elbow] + 0.35)) < 0.06 and c2 < 0.06 and evals > 0 and hist[-1][1] == c2
    x3, c3, _, _ = chain_scans(cost, scape, space, x, -1.0)
    np.testing.assert_array_equal(x3, x)
    assert c3 == -1.0


def test_length_candidates_lengthen_the_upper_arm_and_keep_the_hands(scape):
    from scapecap.fit.frame import length_candidates, limb_length_directions, shape_directions

    space = body_space(scape)
    x = _walking_state(space)
    dirs = limb_length_directions(scape)
    assert set(dirs) == {"arms", "legs"}
    h = shape_directions(scape)[0]
    for d in dirs.values():
        assert abs(np.linalg.norm(d) - 1) < 1e-9 and abs(d @ h) < 1e-9  # at a fixed height
    arms, legs = length_candidates(scape, space, x, steps=(-1.0, 1.0))
    names = list(scape.joint_names)
    off = scape.n_parts

    def upper_arm(states):
        b = space.split(states)[0]
        j = scape.rest_joints(b)
        return np.linalg.norm(j[:, off + names.index("l_shoulder")] - j[:, off + names.index("l_elbow")], axis=1)

    ua = upper_arm(arms)
    assert ua[1] - ua[0] > 0.01  # 2 prior stds lengthen the upper arm by more than 1 cm
    b, p, t = space.split(arms)
    j = scape.joints_batch(b, p, t)
    j0 = scape.joints(*space.split(x))
    for n in ("l_wrist", "r_wrist"):
        assert np.linalg.norm(j[:, names.index(n)] - j0[names.index(n)], axis=1).max() < 0.005
    assert np.all(np.abs(arms[:, space.names.index("l_elbow_flex")] - x[space.names.index("l_elbow_flex")]) > 1e-3)
    b, p, t = space.split(legs)
    j = scape.joints_batch(b, p, t)
    assert np.linalg.norm(j[:, names.index("l_ankle")] - j0[names.index("l_ankle")], axis=1).max() < 0.005


@pytest.fixture(scope="module")
def scape_frame(scape):
    """The walking state's silhouettes in 4 small views, and the three likelihood levels."""
    space = body_space(scape)
    x = _walking_state(space)
    b, p, t = space.split(x)
    cams = ring_cameras(4, (200, 150), radius_m=3.5)
    r = SilhouetteRenderer(cams, scape.faces)
    masks = r.render(scape.mesh(b, p, t))
    r.release()
    liks = (Likelihood(cams, masks, scape.lowres.faces, 0.5, a=0.5), Likelihood(cams, masks, scape.lowres.faces, 1.0, a=0.5),
            Likelihood(cams, masks, scape.faces, 1.0, a=0.5))
    yield space, x, liks
    for lk in liks:
        lk.release()


def test_fit_turns_a_front_back_confused_start_round(scape, scape_frame):
    """A tracker that has the subject facing backwards: the twin start finds the right heading
    (without it, this start stays turned round)."""
    from scapecap.body import skeleton as sk
    from scapecap.fit.frame import twin_state

    space, x, liks = scape_frame
    p = space.split(x)[1]
    _, pf, tf = space.split(twin_state(scape, space, x))
    k = sk.pose_index("root_twist")
    res = fit_frame(scape, liks, pf, tf, np.random.default_rng(0), FitConfig(evaluations=400, shape_grid=3))
    fitted = space.split(res.x)[1]
    assert np.cos(fitted[k] - p[k]) > np.cos(0.4), (fitted[k], p[k])
    assert res.record["precision"] > 0.85 and res.record["recall"] > 0.85
    first = res.record["rounds"][0]["evaluations"]
    curve = [h[1] for h in res.record["history"] if h[2] == 0 and h[0] <= first]
    assert all(b <= a + 1e-15 for a, b in zip(curve, curve[1:]))  # best so far, across the twin probes too


def test_scans_keep_a_fixed_shape(scape, scape_frame):
    space, x, liks = scape_frame
    b, p, t = space.split(x)
    beta = np.full(space.n_betas, 0.1) * space.beta_std
    res = fit_frame(scape, liks, p + 0.05, t, np.random.default_rng(1), FitConfig(evaluations=200), beta=beta)
    np.testing.assert_array_equal(space.split(res.x)[0], beta)


def test_default_stages_put_the_pose_before_the_shape():
    s = body_space(ToyModel())
    shape = s.mask("shape")
    stages, refine = default_stages(s, FitConfig(evaluations=1500))
    names = [st.name for st in stages]
    assert names == ["torso", "limbs0", "shape+torso", "limbs", "all", "fine"]
    assert not stages[0].active[shape].any() and not stages[1].active[shape].any() and stages[2].active[shape].all()
    assert abs(sum(st.evaluations for st in stages) + refine - 1500) < 20
    old = [st.name for st in default_stages(s, FitConfig(evaluations=1500, pose_first=False))[0]]
    assert old == ["shape+torso", "limbs", "all", "fine"]


def test_arm_scan_brings_back_a_forearm_left_in_the_wrong_place(scape, scape_frame):
    """A state with the right arm swung forward and bent (as a tracker can leave a forearm hidden
    in the torso's silhouette): the arm grid (`arm_scan`) puts it back near the observed one,
    lowering the cost at both levels; the chain scans alone do not get there."""
    from scapecap.fit.frame import ARM_GRID, arm_candidates, arm_scan, batch_cost, chain_scans, lowres_beta_map

    space, x, liks = scape_frame
    names = list(space.names)
    cands = arm_candidates(scape, space, x)
    assert len(cands) == 2 and all(c.shape == (int(np.prod([len(v) for v in ARM_GRID.values()])), space.dim)
                                   for c in cands)
    moved = [names.index(f"r_{k}") for k in ARM_GRID]
    other = np.setdiff1d(np.arange(space.dim), moved)
    np.testing.assert_array_equal(cands[1][:, other], np.repeat(x[None, other], len(cands[1]), 0))
    assert np.all(cands[1][:, moved] >= space.lower[moved]) and np.all(cands[1][:, moved] <= space.upper[moved])
    wrong = x.copy()
    wrong[names.index("r_shoulder_flex")] += 1.3
    wrong[names.index("r_elbow_flex")] = 1.6
    cost = batch_cost(scape.lowres, liks[1], space, beta_map=lowres_beta_map(scape))
    c0 = float(cost(wrong[None])[0])
    jn = list(scape.joint_names).index("r_wrist")

    def wrist_error(state):
        return np.linalg.norm(scape.joints(*space.split(state))[jn] - scape.joints(*space.split(x))[jn])

    fine = batch_cost(scape, liks[2], space)
    xa, ca, na, hist = arm_scan(cost, fine, scape, space, wrong, c0)
    xc, cc, _, _ = chain_scans(cost, scape, space, wrong, c0, lengths=False)
    assert ca < c0 and ca < cc and len(hist) in (2, 4) and na >= sum(len(c) for c in cands)  # a pass per move
    assert wrist_error(xa) < 0.5 * wrist_error(wrong) and wrist_error(xa) < wrist_error(xc)
    assert fine(xa[None])[0] < fine(wrong[None])[0]
    # a state that is already right stays as it is
    xr, cr, _, _ = arm_scan(cost, fine, scape, space, x, float(cost(x[None])[0]))
    np.testing.assert_array_equal(xr, x)


def _lifted_leg_frame(scape):
    """A walking state with the left leg lifted forward and bent, its silhouettes in 4 small views
    and the three likelihood levels, and the same state with that leg hanging (as a tracker that
    lost it): (space, names, x, hanging, liks)."""
    space = body_space(scape)
    names = list(space.names)
    x = _walking_state(space)
    x[names.index("l_hip_flex")], x[names.index("l_knee_flex")] = 0.9, 1.3
    cams = ring_cameras(4, (200, 150), radius_m=3.5)
    r = SilhouetteRenderer(cams, scape.faces)
    masks = r.render(scape.mesh(*space.split(x)))
    r.release()
    liks = (Likelihood(cams, masks, scape.lowres.faces, 0.5, a=0.5),
            Likelihood(cams, masks, scape.lowres.faces, 1.0, a=0.5), Likelihood(cams, masks, scape.faces, 1.0, a=0.5))
    hanging = x.copy()
    hanging[names.index("l_hip_flex")], hanging[names.index("l_knee_flex")] = 0.0, 0.1
    return space, names, x, hanging, liks


def test_leg_grid_lifts_a_leg_the_tracker_left_hanging(scape):
    """The observed body stands on one leg with the other lifted forward and bent (a pose take):
    from the state with that leg hanging, the leg grid (``arm_scan`` with ``LEG_GRID``) finds it
    (the arm grid alone does not)."""
    from scapecap.fit.frame import ARM_GRID, LEG_GRID, arm_scan, batch_cost, lowres_beta_map

    space, names, x, hanging, liks = _lifted_leg_frame(scape)
    cost = batch_cost(scape.lowres, liks[0], space, beta_map=lowres_beta_map(scape))
    check = batch_cost(scape.lowres, liks[1], space, beta_map=lowres_beta_map(scape))
    c0 = float(cost(hanging[None])[0])
    xa, ca, _, _ = arm_scan(cost, check, scape, space, hanging, c0)
    xl, cl, na, hist = arm_scan(cost, check, scape, space, hanging, c0, grids=(ARM_GRID, LEG_GRID))
    assert len(hist) in (4, 8) and na >= 2 * np.prod([len(v) for v in LEG_GRID.values()])
    assert cl < 0.7 * c0 and cl < ca
    assert abs(xl[names.index("l_hip_flex")] - 0.9) < 0.35 and abs(xl[names.index("l_knee_flex")] - 1.3) < 0.45
    for lk in liks:
        lk.release()


@pytest.mark.parametrize("true, hanging", [
    # a high kick: the leg straight out in front (beyond the grid's old top of 0.9 rad)
    ({"l_hip_flex": 1.6, "l_knee_flex": 0.0}, {"l_hip_flex": 0.1, "l_knee_flex": 0.1}),
    # both arms raised overhead, out to the sides (the grid's old top was about level)
    ({"l_shoulder_abd": 2.0, "r_shoulder_abd": 2.0, "l_shoulder_flex": 0.0, "r_shoulder_flex": 0.0,
      "l_elbow_flex": 0.2, "r_elbow_flex": 0.2},
     {"l_shoulder_abd": -0.3, "r_shoulder_abd": -0.3, "l_elbow_flex": 0.2, "r_elbow_flex": 0.2}),
], ids=["kick", "arms-up"])
def test_limb_grids_reach_a_high_kick_and_arms_overhead(scape, true, hanging):
    """Limbs far from where a tracker left them: the grids of ``arm_scan`` reach them (on a
    synthesized pose take the kick's frame went from 26.7 to 2.9 mm surface distance, a frame
    with both arms overhead from 13.5 to 2.1 mm)."""
    from scapecap.fit.frame import ARM_GRID, LEG_GRID, arm_scan, batch_cost, lowres_beta_map

    space = body_space(scape)
    names = list(space.names)
    x = _walking_state(space)
    for k, v in true.items():
        x[names.index(k)] = v
    start = x.copy()
    for k, v in hanging.items():
        start[names.index(k)] = v
    cams = ring_cameras(4, (200, 150), radius_m=3.5)
    r = SilhouetteRenderer(cams, scape.faces)
    masks = r.render(scape.mesh(*space.split(x)))
    r.release()
    coarse, medium = (Likelihood(cams, masks, scape.lowres.faces, s, a=0.5) for s in (0.5, 1.0))
    cost, check = (batch_cost(scape.lowres, lk, space, beta_map=lowres_beta_map(scape)) for lk in (coarse, medium))
    c0 = float(cost(start[None])[0])
    xs, cs, _, _ = arm_scan(cost, check, scape, space, start, c0, grids=(ARM_GRID, LEG_GRID))
    assert cs < 0.5 * c0, (cs, c0)
    jn = list(scape.joint_names)
    ends = [jn.index(e) for e in ("l_wrist", "r_wrist", "l_ankle", "r_ankle")]

    def err(state):  # (4,) m, the hands' and feet's distances from the truth's
        return np.linalg.norm(scape.joints(*space.split(state))[ends] - scape.joints(*space.split(x))[ends], axis=1)

    assert np.all(err(xs) < 0.5 * err(start) + 0.05) and err(xs).max() < 0.15, (err(start), err(xs))
    for lk in (coarse, medium):
        lk.release()


def test_twin_probes_put_the_limbs_right_before_they_compare(scape):
    """A track turned round with a lifted leg left hanging (a lunge the tracker lost): only when
    each front/back probe gets the limb grid before the two are compared does the fit face the
    right way and lift the leg (``twin_limbs``)."""
    from scapecap.body import skeleton as sk
    from scapecap.fit.frame import twin_state

    space, names, x, hanging, liks = _lifted_leg_frame(scape)
    _, pf, tf = space.split(twin_state(scape, space, hanging))
    k, p = sk.pose_index("root_twist"), space.split(x)[1]
    cfg = FitConfig(evaluations=300, shape_grid=3, rounds=1, polish=0.0, contour_twin=False)
    on = fit_frame(scape, liks, pf, tf, np.random.default_rng(0), cfg)
    off = fit_frame(scape, liks, pf, tf, np.random.default_rng(0), replace(cfg, twin_limbs=False))
    q = space.split(on.x)[1]
    assert np.cos(q[k] - p[k]) > np.cos(0.3) and np.cos(space.split(off.x)[1][k] - p[k]) < 0
    assert abs(q[sk.pose_index("l_knee_flex")] - 1.3) < 0.4 and on.record["recall"] > 0.95 > off.record["recall"]
    for lk in liks:
        lk.release()


def test_polish_after_the_rounds_only_ever_lowers_the_cost_and_keeps_a_fixed_shape(setup):
    model, liks = setup
    cfg = FitConfig(evaluations=200, particles=20, rounds=2, polish=0.0, contour_iterations=0)
    start = TRUE_POSE + np.array([0.15, 0.1, -0.2, 0.2, 0.15, -0.15, 0.2])
    plain = fit_frame(model, liks, start, TRUE_T + 0.03, np.random.default_rng(3), cfg)
    pol = fit_frame(model, liks, start, TRUE_T + 0.03, np.random.default_rng(3), replace(cfg, polish=0.48))
    again = fit_frame(model, liks, start, TRUE_T + 0.03, np.random.default_rng(3), replace(cfg, polish=0.48))
    rec = pol.record
    assert "polish" not in plain.record
    assert [r["cost"] for r in rec["rounds"]] == [r["cost"] for r in plain.record["rounds"]]  # same rounds first
    assert rec["cost"] <= plain.record["cost"]
    assert rec["evaluations"] == plain.record["evaluations"] + rec["polish"]["evaluations"]
    assert rec["polish"]["evaluations"] in (97, 98) and rec["polish"]["gain"] >= 0
    assert rec["polish"]["kept"] == (rec["cost"] < plain.record["cost"])
    np.testing.assert_array_equal(pol.x, again.x)
    space = body_space(model)
    b, p, t = space.split(pol.x)
    np.testing.assert_allclose(pol.vertices, model.mesh(b, p, t), atol=1e-5)
    assert rec["betas"] == b.tolist() and rec["pose"] == p.tolist()
    steps = [h[0] for h in rec["history"]]
    assert steps == sorted(steps) and steps[-1] <= rec["evaluations"]
    beta = np.array([0.5, -0.5])
    fixed = fit_frame(model, liks, start, TRUE_T, np.random.default_rng(0), replace(cfg, polish=0.24), beta=beta)
    np.testing.assert_array_equal(fixed.record["betas"], beta)


def test_compensated_shape_basis_keeps_the_joints_nearer_than_the_shape_alone(scape):
    from scapecap.fit.frame import compensated_shape_basis, refine_steps

    space = body_space(scape)
    x = _walking_state(space)
    sc = refine_steps(space)
    act = np.ones(space.dim, bool)
    M = compensated_shape_basis(scape, space, x, sc, act)
    nb = space.n_betas
    np.testing.assert_array_equal(M[:, nb:], np.eye(space.dim)[:, nb:])  # pose and T coordinates as they were
    np.testing.assert_array_equal(M[:nb, :nb], np.eye(nb))  # a shape coordinate moves its own beta only

    def joints(xs):
        return scape.joints_batch(*space.split(np.atleast_2d(xs)))

    j0 = joints(x)[0]
    raw = np.repeat(x[None], nb, 0) + np.eye(space.dim)[:nb] * 4 * sc  # 1 prior std of each beta alone
    comp = x[None] + 4 * (M[:, :nb] * sc[:, None]).T  # the same with the pose and T following
    moved_raw = np.linalg.norm(joints(raw) - j0, axis=-1).mean(axis=1)
    moved_comp = np.linalg.norm(joints(comp) - j0, axis=-1).mean(axis=1)
    assert np.all(moved_comp <= moved_raw + 1e-4) and moved_comp.sum() < 0.7 * moved_raw.sum()
    fixed = space.free(True)  # --shared-shape: no shape coordinate, no basis
    assert compensated_shape_basis(scape, space, x, sc, fixed) is None


def test_the_full_finish_takes_the_contour_steps_and_the_polish_on_the_full_mesh():
    """finish_level=2: the steps after the rounds are scored by the full-resolution likelihood
    (history level 2, no separate scoring evaluation), the cost only goes down, and the count of
    evaluations adds up; finish_level=1 keeps them on the decimated mesh."""
    model, liks = toy_likelihoods(medium=True)
    cfg = FitConfig(evaluations=200, particles=20, rounds=1, polish=0.0, contour_iterations=0)
    start = TRUE_POSE + np.array([0.15, 0.1, -0.2, 0.2, 0.15, -0.15, 0.2])
    plain = fit_frame(model, liks, start, TRUE_T + 0.03, np.random.default_rng(3), cfg)
    n = len(plain.record["history"])
    runs = {}
    for level in (1, 2):
        c = replace(cfg, polish=0.3, contour_iterations=6, finish_level=level)
        runs[level] = fit_frame(model, liks, start, TRUE_T + 0.03, np.random.default_rng(3), c)
        rec = runs[level].record
        after = [h[2] for h in rec["history"][n:]]
        assert set(after) == ({2} if level == 2 else {1, 2})
        assert rec["cost"] <= plain.record["cost"]
        assert rec["evaluations"] == (plain.record["evaluations"] + rec["contour"]["evaluations"]
                                      + rec["polish"]["evaluations"])
        space = body_space(model)
        b, p, t = space.split(runs[level].x)
        assert rec["cost"] == pytest.approx(liks[2].cost(model.mesh(b, p, t)))
    assert runs[2].record["contour"]["kept"] == (runs[2].record["cost"] < plain.record["cost"])
    again = fit_frame(model, liks, start, TRUE_T + 0.03, np.random.default_rng(3),
                      replace(cfg, polish=0.3, contour_iterations=6, finish_level=2))
    np.testing.assert_array_equal(again.x, runs[2].x)
    for lk in liks:
        lk.release()
