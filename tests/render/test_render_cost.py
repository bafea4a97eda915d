import numpy as np
import pytest

from scapecap.geometry.camera import intrinsics, look_at
from scapecap.render import context
from scapecap.render.cost import (
    HYPOTHESIS_MASK,
    Likelihood,
    ObservedSilhouettes,
    bbox,
    cropped_distance_map,
    distance_map,
    union_box,
    view_terms,
)
from scapecap.render.silhouette import SilhouetteRenderer
from scapecap.render.standin import ring_cameras, standin_body

gl = pytest.mark.skipif(context.shared_context() is None, reason="no EGL context")


def cam(w=80, h=60, name="c"):
    return look_at(name, (w, h), intrinsics(80, 80, (w - 1) / 2, (h - 1) / 2), [0, -3, 1], [0, 0, 1])


def rect(h, w, y0, y1, x0, x1):
    m = np.zeros((h, w), bool)
    m[y0:y1, x0:x1] = True
    return m


def obs_terms(observed, model, a=0.75):
    o = ObservedSilhouettes([observed], [cam(observed.shape[1], observed.shape[0])], undistort=False)
    (th, ti), = o.terms([model])
    return th, ti, o.cost([model], a)


def test_identical_silhouettes_cost_exactly_zero():
    m = rect(60, 80, 10, 40, 20, 50)
    th, ti, c = obs_terms(m, m)
    assert th == 0.0 and ti == 0.0 and c == 0.0


def test_model_inside_costs_only_recall_term():
    obs = rect(60, 80, 10, 50, 10, 60)
    model = rect(60, 80, 20, 40, 20, 40)
    th, ti, c = obs_terms(obs, model, a=0.75)
    assert th == 0.0 and ti > 0.0
    assert c == pytest.approx(0.25 * ti)


def test_model_covering_costs_only_precision_term_and_value():
    obs = rect(60, 80, 20, 40, 20, 40)
    model = rect(60, 80, 20, 40, 20, 45)  # 5 extra columns at distances 1..5
    th, ti, c = obs_terms(obs, model, a=0.6)
    assert ti == 0.0
    diag, n = np.hypot(80, 60), 80 * 60
    assert th == pytest.approx(20 * (1 + 2 + 3 + 4 + 5) / diag / n, rel=1e-6)
    assert c == pytest.approx(0.6 * th)


def test_disjoint_and_empty_cases():
    obs = rect(60, 80, 10, 20, 10, 20)
    th, ti, _ = obs_terms(obs, np.zeros_like(obs))
    assert th == 0.0 and ti == pytest.approx(100 / (80 * 60))  # distance 1 diagonal per pixel
    th, ti, _ = obs_terms(obs, rect(60, 80, 40, 50, 60, 70))
    assert th > 0 and ti > 0


def test_cost_grows_monotonically_with_shift():
    obs = rect(60, 80, 15, 45, 20, 40)
    costs = [obs_terms(obs, np.roll(obs, s, axis=1))[2] for s in range(0, 25, 2)]
    assert costs[0] == 0.0
    assert all(b > a for a, b in zip(costs, costs[1:]))


def test_cropped_distance_map_equals_full():
    rng = np.random.default_rng(1)
    for _ in range(5):
        m = np.zeros((70, 90), bool)
        y, x = rng.integers(5, 60), rng.integers(5, 80)
        m[y : y + rng.integers(2, 9), x : x + rng.integers(2, 9)] = True
        m[rng.integers(0, 70, 5), rng.integers(0, 90, 5)] = True
        other = rect(70, 90, 30, 50, 10, 30)
        box = union_box(bbox(m), bbox(other))
        # equal up to float32 rounding of the square roots
        np.testing.assert_allclose(cropped_distance_map(m, box), distance_map(m)[box[0]:box[1], box[2]:box[3]],
                                   rtol=1e-6, atol=0)
        # the chamfer map of the hypotheses: the same on the crop, within 5 % of the exact one
        full = distance_map(m, HYPOTHESIS_MASK)
        np.testing.assert_array_equal(cropped_distance_map(m, box, HYPOTHESIS_MASK), full[box[0]:box[1], box[2]:box[3]])
        exact = distance_map(m)
        far = exact > 0
        assert np.all(np.abs(full[far] / exact[far] - 1) < 0.05) and np.all(full[~far] == 0)
        d_obs = np.minimum(distance_map(other) / np.hypot(90, 70), 1).astype(np.float32)
        th, ti = view_terms(m, d_obs, other, bbox(other), np.hypot(90, 70))
        assert ti == pytest.approx(full[other].sum() / np.hypot(90, 70) / m.size, rel=1e-6)
        assert th == pytest.approx(d_obs[m].sum() / m.size, rel=1e-6)


def test_precision_recall_hand_made():
    obs = rect(60, 80, 0, 10, 0, 10)  # 100 px
    model = rect(60, 80, 5, 15, 0, 10)  # 100 px, 50 overlap
    o = ObservedSilhouettes([obs, None, obs], [cam(), cam(name="d"), cam(name="e")], undistort=False)
    assert o.views == [0, 2]
    pr = o.precision_recall([model, rect(60, 80, 0, 10, 0, 5)])  # 2nd: 50 px inside
    assert pr["views"][0] == {"camera": "c", "precision": 0.5, "recall": 0.5}
    assert pr["views"][1]["precision"] == 1.0 and pr["views"][1]["recall"] == 0.5
    assert pr["precision"] == pytest.approx(100 / 150) and pr["recall"] == pytest.approx(0.5)
    assert o.precision_recall([np.zeros_like(obs)] * 2)["precision"] == 0.0


def test_bad_input():
    with pytest.raises(ValueError, match="one mask"):
        ObservedSilhouettes([None], [cam(), cam()])
    with pytest.raises(ValueError, match="every mask is None"):
        ObservedSilhouettes([None], [cam()])
    with pytest.raises(ValueError, match=r"\(60, 80\)"):
        ObservedSilhouettes([np.zeros((10, 10), bool)], [cam()])


def test_scaled_cost_is_comparable():
    obs = rect(120, 160, 30, 90, 40, 80)
    model = rect(120, 160, 30, 90, 50, 92)
    c1 = ObservedSilhouettes([obs], [cam(160, 120)], undistort=False).cost([model])
    o2 = ObservedSilhouettes([obs], [cam(160, 120)], scale=0.5, undistort=False)
    assert o2.masks[0].shape == (60, 80)
    model2 = rect(60, 80, 15, 45, 25, 46)
    assert o2.cost([model2]) == pytest.approx(c1, rel=0.15)


@gl
def test_bbox_word_scan_matches_the_byte_scan():
    def by_bytes(m):
        rows, cols = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
        return None if rows.size == 0 else (rows[0], rows[-1] + 1, cols[0], cols[-1] + 1)

    rng = np.random.default_rng(3)
    for _ in range(500):
        h, w = int(rng.integers(1, 40)), int(rng.integers(1, 7)) * 8
        m = np.zeros((h, w), bool)
        for _ in range(int(rng.integers(0, 4))):
            m[rng.integers(0, h), rng.integers(0, w)] = True
        assert bbox(m) == by_bytes(m)  # the 64-bit word path (width a multiple of 8)
        assert bbox(m[:, 1:]) == by_bytes(m[:, 1:])  # not contiguous: the byte path
    m = rect(48, 64, 5, 9, 63, 64)
    assert bbox(m) == (5, 9, 63, 64)


def test_likelihood_costs_over_several_readbacks_are_the_single_costs():
    v, f = standin_body("low")
    cams = ring_cameras(2, (160, 120))
    truth = SilhouetteRenderer(cams, f).render(v)
    L = Likelihood(cams, list(truth), f, undistort=False, renderer=SilhouetteRenderer(cams, f, max_batch=2))
    batch = v[None] + np.linspace(0, 0.1, 5)[:, None, None] * np.array([1.0, 0.3, 0.0])
    np.testing.assert_array_equal(L.costs(batch), [L.cost(b) for b in batch])
    L.renderer.release()


def test_likelihood_fast_path_missing_views_and_batch():
    v, f = standin_body("low")
    cams = ring_cameras(3, (160, 120))
    truth = SilhouetteRenderer(cams, f).render(v)
    masks = [truth[0], None, truth[2]]
    L = Likelihood(cams, masks, f, undistort=False)
    assert L.views == [0, 2]
    assert L.cost(v) == 0.0
    pr = L.precision_recall(v)
    assert pr["precision"] == 1.0 and pr["recall"] == 1.0 and len(pr["views"]) == 2
    shifts = np.array([0.0, 0.02, 0.05, 0.1, 0.2])
    batch = v[None] + shifts[:, None, None] * np.array([1.0, 0.3, 0.0])
    cs = L.costs(batch)
    assert cs.shape == (5,) and cs[0] == 0.0 and np.all(np.diff(cs) > 0)
    np.testing.assert_allclose(cs, [L.cost(b) for b in batch], rtol=1e-9, atol=0)
    assert L.evaluations == 1 + 5 + 5  # cost() and costs() count; precision_recall() does not
    coarse = Likelihood(cams, masks, f, scale=0.5, undistort=False)
    cc = coarse.costs(batch)
    assert np.all(np.diff(cc) > 0)
    # comparable across resolutions once the misfit exceeds the coarse pixel quantization
    np.testing.assert_allclose(cc[3:], cs[3:], rtol=0.3)
    L.set_masks([truth[0], truth[1], None])
    assert L.views == [0, 1] and L.cost(v) == 0.0
    L.release()
    coarse.release()


@gl
def test_distorted_observations_are_undistorted():
    v, f = standin_body("low")
    ideal = ring_cameras(2, (320, 240), target=(0.0, 0.0, 0.4), radius_m=3.5)  # body near the top edge
    dist = np.array([-0.3, 0.1, 0.002, -0.001, 0.0])
    real = [c.replace(dist=dist) for c in ideal]
    ideal_masks = SilhouetteRenderer(ideal, f).render(v)
    # what the real (distorted) camera records: warp the ideal image by the lens model
    import cv2

    recorded = []
    for c, m in zip(real, ideal_masks):
        h, w = m.shape
        ys, xs = np.mgrid[0:h, 0:w]
        ideal_px = c.undistort_points(np.stack([xs.ravel(), ys.ravel()], -1).astype(float))
        mx = ideal_px[:, 0].reshape(h, w).astype(np.float32)
        my = ideal_px[:, 1].reshape(h, w).astype(np.float32)
        recorded.append(cv2.remap(m.astype(np.uint8), mx, my, cv2.INTER_NEAREST) > 0)
    assert (recorded[0] ^ ideal_masks[0]).sum() > 100  # the lens really moves the silhouette
    good = Likelihood(real, recorded, f).cost(v)
    naive = Likelihood(real, recorded, f, undistort=False).cost(v)
    assert good < 0.2 * naive
    pr = Likelihood(real, recorded, f).precision_recall(v)
    assert pr["precision"] > 0.97 and pr["recall"] > 0.97


@gl
def test_likelihood_nonfinite_and_picture():
    v, f = standin_body("low")
    cams = ring_cameras(2, (160, 120))
    truth = SilhouetteRenderer(cams, f).render(v + [0.05, 0, 0])
    L = Likelihood(cams, list(truth), f, undistort=False)
    bad = v.copy()
    bad[3] = np.nan
    assert L.cost(bad) == np.inf
    cs = L.costs(np.stack([v, bad, v]))
    assert cs[1] == np.inf and cs[0] == cs[2] == L.cost(v) and np.isfinite(cs[0])
    pic = L.overlap_picture(v)
    assert pic.dtype == np.uint8 and pic.shape[2] == 3
    colours = {tuple(c) for c in pic.reshape(-1, 3)}
    assert {(0, 0, 255), (255, 0, 0), (0, 255, 255)} <= colours
    L.release()


@gl
def test_likelihood_with_cameras_of_different_sizes():
    v, f = standin_body("low")
    cams = ring_cameras(2, (320, 240))
    cams = [cams[0], cams[1].scaled(0.5)]  # 320x240 and 160x120
    truth = SilhouetteRenderer(cams, f).render(v)
    assert isinstance(truth, list)
    L = Likelihood(cams, truth, f, undistort=False)
    assert L.cost(v) == 0.0
    batch = np.stack([v, v + [0.05, 0, 0]])
    cs = L.costs(batch)
    assert cs[0] == 0.0 and cs[1] > 0 and cs[1] == L.cost(batch[1])
    assert L.overlap_picture(batch[1]).shape[0] >= 240
    L.release()


@gl
def test_likelihood_with_a_scale_per_camera():
    """One camera searched at half size, the other at full size: each view's masks and renders
    take its own scale, and the cost of each view is its own scale's."""
    v, f = standin_body("low")
    cams = ring_cameras(2, (320, 240))
    truth = SilhouetteRenderer(cams, f).render(v)
    L = Likelihood(cams, list(truth), f, scale=(0.5, 1.0), undistort=False)
    assert L.renderer.scales == L.observed.scales == (0.5, 1.0)
    assert [m.shape for m in L.observed.masks] == [(120, 160), (240, 320)]
    moved = v + [0.03, 0, 0]
    both = L.costs(np.stack([v, moved]))
    assert both[0] < both[1] / 4  # the true mesh (downscaled masks: not exactly 0) against a 3 cm shift
    # the same costs as the views' own single-scale likelihoods, averaged over the views
    singles = [Likelihood([c], [t], f, scale=s, undistort=False).cost(moved)
               for c, t, s in zip(cams, truth, (0.5, 1.0))]
    assert both[1] == pytest.approx(np.mean(singles), rel=1e-9)
    with pytest.raises(ValueError, match="one per camera"):
        Likelihood(cams, list(truth), f, scale=(0.5, 1.0, 1.0), undistort=False)
    with pytest.raises(ValueError, match="> 0"):
        Likelihood(cams, list(truth), f, scale=(0.5, 0.0), undistort=False)
    L.release()
