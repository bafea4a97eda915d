import numpy as np
import pytest

from scapecap.body import skeleton as sk
from scapecap.track.model import CylinderBody
from scapecap.track.synthetic import render_masks, ring_cameras, walking_states
from scapecap.track.tracker import Tracker, TrackSettings, track_frames, usable_views, wrap_angle

FAST = TrackSettings(particles=80, layers=6, init_particles=300, init_layers=12, init_restarts=1,
                     scale_to_subject=False)


@pytest.fixture(scope="module")
def setup():
    body = CylinderBody.default()
    cams = ring_cameras(4, (160, 120))
    truth = walking_states(body, 3)
    masks = render_masks(body, cams, truth)
    return body, cams, truth, masks


def _track(setup, settings=FAST, seed=0, init_state=None, frames=3):
    body, cams, truth, masks = setup
    tr = Tracker(cams, settings, body=body, undistort=False)
    try:
        out = list(track_frames(tr, [(f"{k:06d}", list(masks[k]), None) for k in range(frames)], seed=seed,
                                init_state=init_state))
    finally:
        tr.release()
    return out


def _joint_error(body, truth, state):
    return float(np.linalg.norm(body.joints(truth) - body.joints(state), axis=1).mean())


def test_automatic_initialization_and_tracking_recover_the_pose(setup):
    body, cams, truth, masks = setup
    res = _track(setup, frames=2)
    assert [r.frame for r in res] == ["000000", "000001"]
    assert res[0].initialized and not any(r.lost for r in res)
    errs = [_joint_error(body, truth[k], r.state) for k, r in enumerate(res)]
    assert np.mean(errs) < 0.075, errs
    assert errs[-1] < 0.08, errs
    assert abs(wrap_angle(res[-1].state[sk.pose_index("root_twist")] - truth[0, 2])) < 0.35
    assert all(r.evaluations > 0 and np.isfinite(r.cost) for r in res)


def test_start_pose_given(setup):
    body, cams, truth, masks = setup
    start = truth[0].copy()
    start[:sk.N_POSE] += np.random.default_rng(5).normal(0, 0.05, sk.N_POSE)
    start[-3:] = np.nan  # translation from the visual hull
    res = _track(setup, init_state=start, frames=1)
    assert res[0].initialized
    # seeds 0-3: 0.035-0.056 m (0.027-0.051 at the stronger prior and penetration weights of before)
    assert _joint_error(body, truth[0], res[0].state) < 0.065


def test_same_seed_same_result(setup):
    small = TrackSettings(particles=20, layers=2, init_particles=20, init_layers=2, init_restarts=1, headings=4,
                          scale_to_subject=False)
    a = _track(setup, small, seed=3, frames=2)
    b = _track(setup, small, seed=3, frames=2)
    c = _track(setup, small, seed=4, frames=2)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.state, y.state)
    assert not np.array_equal(a[1].state, c[1].state)


def test_missing_views_are_reported_and_skipped(setup):
    body, cams, truth, masks = setup
    m = list(masks[0])
    m[1] = None
    m[2] = np.zeros_like(m[2])
    m[3] = m[3].copy()
    m[3][:, :3] = True  # touching the border
    kept, warnings = usable_views("000007", [c.name for c in cams], m)
    assert kept[1] is None and kept[2] is None and kept[3] is not None
    assert any("frame 000007: camera cam1: mask missing" in w for w in warnings)
    assert any("frame 000007: camera cam2: empty mask" in w for w in warnings)
    assert any("camera cam3" in w and "partly outside" in w for w in warnings)
    small = TrackSettings(particles=20, layers=2, init_particles=20, init_layers=2, init_restarts=1, headings=4,
                          scale_to_subject=False)
    tr = Tracker(cams, small, body=body, undistort=False)
    try:
        r = tr.step("000000", [None] * 4, None, np.random.default_rng(0))
        assert r.state is None and r.lost and any("no usable view" in w for w in r.warnings)
        r = tr.step("000001", [masks[0][0], None, masks[0][2], None], None, np.random.default_rng(0))
        assert r.state is not None and r.views == ["cam0", "cam2"]
        assert any("tracking with 2 of 4 views (cam0, cam2)" in w for w in r.warnings)
    finally:
        tr.release()


def test_limb_hypotheses():
    from scapecap.track.tracker import LIMBS, limb_hypotheses

    state = np.random.default_rng(0).normal(0, 0.3, sk.N_POSE + 3)
    h = limb_hypotheses(state)
    assert h.shape == (10, sk.N_POSE + 3)
    legs_swapped = h[-1]
    np.testing.assert_array_equal(legs_swapped[LIMBS["l_leg"]], state[LIMBS["r_leg"]])
    np.testing.assert_array_equal(legs_swapped[LIMBS["r_leg"]], state[LIMBS["l_leg"]])
    untouched = np.setdiff1d(np.arange(state.size), LIMBS["l_leg"] + LIMBS["r_leg"])
    np.testing.assert_array_equal(legs_swapped[untouched], state[untouched])
    from scapecap.track.cost import neutral_pose

    np.testing.assert_array_equal(h[0][LIMBS["l_arm"]], neutral_pose()[LIMBS["l_arm"]])


def test_tracker_cost_uses_the_exact_distance_transform(setup):
    """The fit's likelihood uses the chamfer transform for C^H; the tracker's cost keeps the exact one."""
    import cv2

    from scapecap.render.cost import HYPOTHESIS_MASK, ObservedSilhouettes
    from scapecap.track.cost import TrackCost

    body, cams, states, all_masks = setup
    truth, masks = states[:1], list(all_masks[0])
    cost = TrackCost(body, cams, scale=1.0, undistort=False)
    try:
        cost.set_frame(masks)
        assert cost.observed.hypothesis_mask == cv2.DIST_MASK_PRECISE != HYPOTHESIS_MASK
        shifted = truth.copy()
        shifted[0, -3] += 0.05
        model = cost.render(shifted)[0]
        exact = ObservedSilhouettes(masks, cams, undistort=False, hypothesis_mask=cv2.DIST_MASK_PRECISE)
        chamfer = ObservedSilhouettes(masks, cams, undistort=False)
        assert cost.observed.cost(model, 0.5) == exact.cost(model, 0.5) != chamfer.cost(model, 0.5)
        assert chamfer.cost(model, 0.5) == pytest.approx(exact.cost(model, 0.5), rel=0.05)
    finally:
        cost.release()


def _initialize(setup, settings, seed):
    """One hull initialization of the first synthetic frame: (state, cost, evaluations)."""
    from scapecap.track.visual_hull import carve

    body, cams, truth, masks = setup
    tr = Tracker(cams, settings, body=body, undistort=False)
    try:
        tr.cost.set_frame(list(masks[0]))
        return tr.initialize(carve(cams, list(masks[0]), fine=0.03), np.random.default_rng(seed))
    finally:
        tr.release()


def test_heading_probes_only_lower_the_initialization_cost(setup):
    """The probes run after the rest of the initialization (same random draws before them), so the
    initialization with probes costs at most what it costs without, and spends their searches."""
    from dataclasses import replace

    alone = replace(FAST, init_limb_swaps=False)  # the swap branch runs probes of its own where it wins
    (s0, c0, e0), (s1, c1, e1) = [_initialize(setup, replace(alone, heading_probes=p), 3) for p in ((), (-0.3, 0.3))]
    assert c1 <= c0
    assert e1 - e0 >= 2 * FAST.init_particles * FAST.layers  # a full search per probe


def test_limb_swaps_only_lower_the_initialization_cost(setup):
    """The limb-swap branch draws from a spawned stream, so the rest of the initialization makes the
    same draws as without it: the cost can only fall, for at least the branch's local search."""
    from dataclasses import replace

    quick = replace(FAST, init_particles=100, init_layers=6)
    (s0, c0, e0), (s1, c1, e1) = [_initialize(setup, replace(quick, init_limb_swaps=w), 3) for w in (False, True)]
    assert c1 <= c0
    assert e1 - e0 >= quick.init_particles * quick.layers
    if c1 == c0:
        np.testing.assert_array_equal(s1, s0)


def test_a_third_restart_only_lowers_the_initialization_cost(setup):
    """Restart k draws from stream k + 1 of the frame's generator: 3 restarts run the 2 of
    init_restarts=2 and one more, so the lowest cost can only fall, for at least one more
    restart's searches."""
    from dataclasses import replace

    quick = replace(FAST, init_particles=100, init_layers=6, heading_probes=(), init_extremities=False)
    (s2, c2, e2), (s3, c3, e3) = [_initialize(setup, replace(quick, init_restarts=r), 5) for r in (2, 3)]
    assert c3 <= c2
    # one more restart's searches (not the same work each: a limb-swap branch that wins adds
    # its twin and probes)
    assert e3 - e2 >= quick.init_particles * quick.init_layers


def test_swap_limbs_brings_back_a_stride_found_the_wrong_way_round(setup):
    """The initialization's local search from the limb hypotheses: a walking frame with the legs
    swapped (left leg forward where the right one is) comes back to the true stride."""
    from scapecap.track.tracker import LIMBS

    body, cams, truth, _ = setup
    left, right = LIMBS["l_leg"], LIMBS["r_leg"]
    x = truth[2].copy()
    x[sk.pose_index("l_hip_flex")], x[sk.pose_index("r_hip_flex")] = 0.45, -0.35  # a long stride
    x[sk.pose_index("l_knee_flex")], x[sk.pose_index("r_knee_flex")] = 0.15, 0.7
    masks = render_masks(body, cams, x[None])
    wrong = x.copy()
    wrong[left], wrong[right] = x[right], x[left]
    tr = Tracker(cams, FAST, body=body, undistort=False)
    try:
        tr.cost.set_frame(list(masks[0]))
        c_wrong = float(tr.cost.costs(wrong[None])[0])
        st, c, ev = tr.swap_limbs(wrong, c_wrong, np.random.default_rng(0))
        c_true = float(tr.cost.costs(x[None])[0])
    finally:
        tr.release()
    assert ev >= FAST.init_particles * FAST.layers
    assert c < c_wrong and c < 1.5 * c_true
    for dofs in (left, right):
        assert np.abs(st[dofs] - x[dofs]).max() < 0.5 * np.abs(wrong[dofs] - x[dofs]).max()


def test_each_camera_is_scaled_to_the_working_width_on_its_own(setup):
    """A mixed rig (320 and 640 pixels wide): each camera goes to 160 pixels, not both by the
    widest one's factor; the per-camera scales reach the cost's masks."""
    body, cams, truth, _ = setup
    mixed = [cams[0].scaled(2.0), cams[1].scaled(4.0), cams[2], cams[3].scaled(0.5)]  # 320, 640, 160, 80 px
    from scapecap.render.silhouette import SilhouetteRenderer

    with SilhouetteRenderer(mixed, body.faces) as r:
        masks = r.render(body.vertices(truth[:1])[0])  # a list: the views differ in size
    tr = Tracker(mixed, FAST, body=body, undistort=False)
    try:
        assert tr.work_scale == (0.5, 0.25, 1.0, 1.0)
        tr.cost.set_frame(list(masks))
        assert [m.shape for m in tr.cost.observed.masks] == [(120, 160)] * 3 + [(60, 80)]
        assert tr.cost.costs(truth[:1])[0] < tr.cost.costs(truth[:1] + 0.05)[0]
    finally:
        tr.release()
    fixed = Tracker(mixed, TrackSettings(scale=0.25), body=body, undistort=False)
    assert fixed.work_scale == (0.25,) * 4
    fixed.release()


def test_an_initialization_in_worker_processes_is_the_one_in_this_process(setup):
    """The restarts and the extremity branch run side by side in an InitPool's processes and
    give the same state, cost and evaluations to the bit as one after the other here; a
    re-initialization (a second frame forced to lose the track) goes through the pool too."""
    from dataclasses import replace

    from scapecap.track.parallel import InitPool

    body, cams, truth, masks = setup
    quick = replace(FAST, init_particles=60, init_layers=4, init_restarts=2, heading_probes=(), jump_factor=0.0,
                    lost_floor=0.0)
    runs = []
    for jobs in (1, 2):
        tr = Tracker(cams, quick, body=body, undistort=False)
        if jobs > 1:
            InitPool(tr, jobs)
        try:
            runs.append(list(track_frames(tr, [(f"{k:06d}", list(masks[k]), None) for k in range(2)], seed=4)))
        finally:
            tr.release()
        assert tr.init_pool is None or tr.init_pool._executor is None  # released with the tracker
    (a0, a1), (b0, b1) = runs
    assert a1.reinitialized and b1.reinitialized
    for a, b in ((a0, b0), (a1, b1)):
        np.testing.assert_array_equal(a.state, b.state)
        assert (a.cost, a.evaluations) == (b.cost, b.evaluations)


def test_an_initialization_whose_workers_died_runs_here_with_a_warning(setup):
    """Workers killed between two initializations: one RuntimeWarning, and the searches run in
    this process to the same result as without a pool."""
    import os
    import signal
    from dataclasses import replace

    from scapecap.track.parallel import InitPool
    from scapecap.track.visual_hull import carve

    body, cams, truth, masks = setup
    quick = replace(FAST, init_particles=30, init_layers=2, init_restarts=2, headings=4, heading_probes=(),
                    init_limb_swaps=False, init_extremities=False)
    hull = carve(cams, list(masks[0]), fine=0.03)
    results = []
    for with_pool in (False, True):
        tr = Tracker(cams, quick, body=body, undistort=False)
        try:
            tr.cost.set_frame(list(masks[0]))
            if with_pool:
                pool = InitPool(tr, 2)
                tr.initialize(hull, np.random.default_rng(1))  # starts the workers
                for p in list(pool._executor._processes.values()):
                    os.kill(p.pid, signal.SIGKILL)
                with pytest.warns(RuntimeWarning, match="worker processes failed"):
                    results.append(tr.initialize(hull, np.random.default_rng(2)))
                assert pool.broken
            else:
                results.append(tr.initialize(hull, np.random.default_rng(2)))
        finally:
            tr.release()
    (s0, c0, e0), (s1, c1, e1) = results
    np.testing.assert_array_equal(s0, s1)
    assert (c0, e0) == (c1, e1)


def test_an_interrupt_while_the_workers_search_stops_them_at_once(setup, monkeypatch):
    """Ctrl-C while the parent waits for the searches: the workers are stopped at once (shutting
    the pool down would wait for the searches already queued) and the interrupt goes on up."""
    import concurrent.futures
    from dataclasses import replace

    from scapecap.track.parallel import InitPool
    from scapecap.track.visual_hull import carve

    body, cams, truth, masks = setup
    quick = replace(FAST, init_particles=30, init_layers=2, init_restarts=2, headings=4, heading_probes=(),
                    init_limb_swaps=False)
    hull = carve(cams, list(masks[0]), fine=0.03)
    tr = Tracker(cams, quick, body=body, undistort=False)
    try:
        tr.cost.set_frame(list(masks[0]))
        pool = InitPool(tr, 2)
        tr.initialize(hull, np.random.default_rng(1))  # starts the workers
        processes = list(pool._executor._processes.values())
        assert processes and all(p.is_alive() for p in processes)

        def interrupted(self, timeout=None):
            raise KeyboardInterrupt

        monkeypatch.setattr(concurrent.futures.Future, "result", interrupted)
        with pytest.raises(KeyboardInterrupt):
            tr.initialize(hull, np.random.default_rng(2))
        assert pool._executor is None and not any(p.is_alive() for p in processes)
    finally:
        monkeypatch.undo()
        tr.release()
