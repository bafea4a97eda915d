"""Background model: noise estimate, distortions against a direct formula, shadow labels."""

import numpy as np
import pytest

from scapecap.background.cleanup import clean_mask, fill_small_holes, keep_largest
from scapecap.background.model import (BackgroundModel, Classifier, Thresholds, classify, distortions,
                                       estimate_noise_sigma, fit_background_model)


def _plate(rng, h=60, w=80):
    yy, xx = np.mgrid[0:h, 0:w]
    base = np.stack([80 + 40 * np.sin(xx / 7.0), 120 + 30 * np.cos(yy / 5.0), 150 + 0 * xx], axis=-1)
    return base.astype(np.float64)


def test_noise_sigma_recovers_added_noise():
    rng = np.random.default_rng(0)
    clean = _plate(rng, 120, 160)
    for sigma in (2.0, 5.0):
        img = np.clip(np.round(clean + rng.normal(0, sigma, clean.shape)), 0, 255).astype(np.uint8)
        est = estimate_noise_sigma(img)
        assert est.shape == (3,)
        np.testing.assert_allclose(est, sigma, rtol=0.2)


def test_noise_sigma_bad_shape():
    with pytest.raises(ValueError, match="must be"):
        estimate_noise_sigma(np.zeros((2, 2, 3)))


def test_distortions_match_direct_formula():
    rng = np.random.default_rng(1)
    mean = rng.uniform(20, 230, (7, 9, 3)).astype(np.float32)
    spread = rng.uniform(1, 6, (7, 9, 3)).astype(np.float32)
    model = BackgroundModel(mean, spread, 1)
    frame = rng.integers(0, 256, (7, 9, 3)).astype(np.uint8)
    alpha, cd = distortions(model, frame)
    a2, cd2 = Classifier(model, Thresholds(ncc=0)).distortions(frame)
    I, E, s = frame.astype(np.float64), mean.astype(np.float64), spread.astype(np.float64)
    # alpha minimises sum_c ((I - a E) / s)^2
    ref_alpha = (I * E / s**2).sum(-1) / ((E / s) ** 2).sum(-1)
    ref_cd = np.sqrt((((I - ref_alpha[..., None] * E) / s) ** 2).sum(-1))
    np.testing.assert_allclose(alpha, ref_alpha, rtol=1e-4)
    np.testing.assert_allclose(cd, ref_cd, rtol=1e-3, atol=1e-2)
    np.testing.assert_allclose(a2, ref_alpha, rtol=1e-4)
    np.testing.assert_allclose(cd2, ref_cd, rtol=1e-3, atol=1e-2)


def test_shadow_and_gain_are_background_but_colour_change_is_foreground():
    rng = np.random.default_rng(2)
    plate = np.clip(_plate(rng) + rng.normal(0, 2, (60, 80, 3)), 0, 255).astype(np.uint8)
    model = fit_background_model([plate])
    frame = plate.astype(np.float64) * 1.04  # exposure flicker everywhere
    frame[:, :30] *= 0.6  # a cast shadow on the left
    frame[20:40, 50:70] = (40, 200, 60)  # a green object
    frame = np.clip(np.round(frame + rng.normal(0, 2, frame.shape)), 0, 255).astype(np.uint8)
    fg, shadow, highlight = classify(model, frame)
    assert fg[22:38, 52:68].all()
    # raw labels: noise alone exceeds cd = 3 noise std devs at about exp(-4.5) = 1.1 % of pixels
    assert fg[:, :30].mean() < 0.03
    assert shadow[:, :30].mean() > 0.95
    assert fg[:, 30:50].mean() < 0.03
    mask = clean_mask(fg) > 0
    assert mask[:, :48].sum() == 0 and mask[22:38, 52:68].all()
    assert not (fg & shadow).any() and not (shadow & highlight).any()


def test_too_dark_is_foreground():
    rng = np.random.default_rng(3)
    plate = np.clip(_plate(rng) + rng.normal(0, 2, (60, 80, 3)), 0, 255).astype(np.uint8)
    model = fit_background_model([plate])
    frame = plate.copy()
    frame[10:30, 10:30] = (plate[10:30, 10:30] * 0.25).astype(np.uint8)  # same hue, far darker than a shadow
    fg, shadow, _ = classify(model, frame, Thresholds(shadow_low=0.4))
    assert fg[10:30, 10:30].mean() > 0.95
    fg2, shadow2, _ = classify(model, frame, Thresholds(shadow_low=0.2))
    assert shadow2[10:30, 10:30].mean() > 0.95


def test_several_plates_use_their_variance():
    rng = np.random.default_rng(4)
    clean = _plate(rng)
    noise = np.ones((60, 80, 1)) * np.where(np.arange(80) < 40, 1.5, 8.0)[None, :, None]
    plates = [np.clip(np.round(clean + rng.normal(0, 1, clean.shape) * noise), 0, 255).astype(np.uint8) for _ in range(8)]
    model = fit_background_model(plates)
    assert model.n_plates == 8
    left, right = model.spread[:, 5:35].mean(), model.spread[:, 45:75].mean()
    assert right > 3 * left
    np.testing.assert_allclose(model.mean, np.mean(plates, axis=0), atol=0.5)
    # exposure flicker between plates is not taken for noise
    flick = [np.clip(np.round(p * g), 0, 255).astype(np.uint8) for p, g in zip(plates, np.linspace(0.9, 1.1, 8))]
    model2 = fit_background_model(flick)
    np.testing.assert_allclose(model2.spread[:, 5:35].mean(), left, rtol=0.15)


def test_model_bad_input():
    with pytest.raises(ValueError, match="at least one"):
        fit_background_model([])
    with pytest.raises(ValueError, match="one size"):
        fit_background_model([np.zeros((4, 4, 3), np.uint8), np.zeros((5, 4, 3), np.uint8)])
    model = fit_background_model([np.full((4, 4, 3), 100, np.uint8)])
    with pytest.raises(ValueError, match=r"\(4, 4, 3\)"):
        classify(model, np.zeros((5, 4, 3), np.uint8))
    with pytest.raises(ValueError, match="shadow_low"):
        Thresholds(shadow_low=1.2).validated()
    with pytest.raises(ValueError, match="median"):
        Thresholds(median=4).validated()


def test_texture_test_catches_same_hue_object():
    rng = np.random.default_rng(5)
    h, w = 60, 80
    tex = rng.uniform(-40, 40, (h, w, 1))
    plate = np.clip(np.round(np.array([100.0, 120.0, 140.0]) + tex + rng.normal(0, 1.5, (h, w, 3))), 0, 255).astype(np.uint8)
    model = fit_background_model([plate], sigma=1.5)
    frame = plate.astype(np.float64)
    frame[:, :30] *= 0.6  # a real shadow keeps the texture
    frame[20:40, 45:70] = np.array([100.0, 120.0, 140.0]) * 0.6  # a flat object of the same hue, shadow-dark
    frame = np.clip(np.round(frame + rng.normal(0, 1.5, frame.shape)), 0, 255).astype(np.uint8)
    fg_off, _, _ = classify(model, frame, Thresholds(ncc=0))
    fg_on, _, _ = classify(model, frame, Thresholds(ncc=0.5))
    assert fg_off[22:38, 47:68].mean() < 0.5
    assert fg_on[22:38, 47:68].mean() > 0.9
    assert fg_on[:, 3:27].mean() < 0.02


def test_clean_mask_removes_specks_keeps_largest_fills_small_holes():
    m = np.zeros((100, 100), bool)
    m[20:80, 30:60] = True  # body
    m[40:43, 40:43] = False  # small hole (9 px, 0.5 % of the area): filled
    m[30:70, 62:70] = True  # arm, a separate component of ~ 1/6: kept
    m[5, 5] = m[90, 90] = True  # specks: removed
    m[85:92, 5:12] = True  # a small blob, < 5 % of the largest: dropped
    out = clean_mask(m) > 0
    assert out[41, 41] and out[50, 65] and not out[5, 5] and not out[90, 90] and not out[88, 8]
    assert abs(int(out[20:80, 30:60].sum()) - 60 * 30) < 40
    big_hole = np.zeros((100, 100), np.uint8)
    big_hole[10:90, 10:90] = 255
    big_hole[30:70, 30:70] = 0  # 1600 px hole in a 4800 px ring: kept
    assert fill_small_holes(big_hole, 0.01)[50, 50] == 0
    assert fill_small_holes(big_hole, 0.5)[50, 50] == 255
    assert keep_largest(np.zeros((5, 5), np.uint8), 0.1, 1).sum() == 0


def _flat_scene(h=60, w=80):
    """A flat plate of colour E with noise 2.0 (seed 6), its model, the noiseless frame of it and
    the rng to go on with: (E (3,), model, frame (h, w, 3) float, rng)."""
    rng = np.random.default_rng(6)
    E = np.array([100.0, 120.0, 140.0])
    plate = np.clip(np.round(E + rng.normal(0, 2.0, (h, w, 3))), 0, 255).astype(np.uint8)
    return E, fit_background_model([plate], sigma=2.0), np.broadcast_to(E, (h, w, 3)).copy(), rng


def test_local_cd_catches_dark_part_of_nearly_the_same_hue():
    E, model, frame, rng = _flat_scene()
    frame[:, :30] *= 0.6  # a shadow
    # a dark object whose colour is off the background's hue by about 2 noise spreads (2.8 levels)
    frame[20:40, 45:70] = E * 0.6 + np.array([4.5, -4.5, 0.5])
    frame = np.clip(np.round(frame + rng.normal(0, 2.0, frame.shape)), 0, 255).astype(np.uint8)
    fg_off, sh_off, _ = classify(model, frame, Thresholds(cd_local=0))
    fg_on, sh_on, _ = classify(model, frame, Thresholds(cd_local=2.0))
    assert fg_off[22:38, 47:68].mean() < 0.5
    assert fg_on[22:38, 47:68].mean() > 0.9
    assert fg_on[:, 3:27].mean() < 0.03 and sh_on[:, 3:27].mean() > 0.95


@pytest.mark.parametrize("exposure", [0.8, 1.0, 1.25])
def test_a_dark_part_of_nearly_the_same_hue_stays_foreground_at_another_exposure(exposure):
    """The frame darker or brighter than the plate (exposure or lighting drift): the colour
    offsets scale with it, so the classifier compares them at the plate's exposure; the dark
    object stays foreground and the shadow a shadow."""
    E, model, frame, rng = _flat_scene()
    frame[:, :20] *= 0.6  # a shadow (with the object, under half of the image: the exposure is their median)
    frame[20:40, 45:70] = E * 0.6 + np.array([5.0, -5.0, 0.5])  # about 2.5 noise spreads off the hue
    frame = np.clip(np.round(frame * exposure + rng.normal(0, 2.0, frame.shape)), 0, 255).astype(np.uint8)
    fg, sh, _ = classify(model, frame, Thresholds(cd_local=2.0))
    # measured (object found / background taken for foreground) at 0.8, 1.0, 1.25: 0.86 / 1.1 %,
    # 0.95 / 0.9 %, 0.97 / 0.7 %; with alpha alone divided by the exposure 0.07 / 0.0 %,
    # 0.95 / 0.9 %, 0.92 / 3.6 % (the sensor noise here stays the same, so at 0.8 the object
    # is truly fainter)
    assert fg[22:38, 47:68].mean() > 0.8, fg[22:38, 47:68].mean()
    assert fg[:, 3:17].mean() < 0.03 and sh[:, 3:17].mean() > 0.95
    assert fg[:, 25:40].mean() < 0.03


def test_region_of_interest_changes_no_silhouette(tmp_path):
    """Classifying only around the blocks that differ from the plate gives the same cleaned masks
    as classifying every pixel (also with JPEG-like settings: halo ring, several plates), nothing
    outside the region, and an empty mask for an empty frame."""
    from scapecap.background.cleanup import clean_mask
    from scapecap.background.toy import make_toy_take
    from scapecap.io.take import Take

    root = make_toy_take(tmp_path / "take", n_cameras=2, n_frames=2, size_wh=(322, 242), seed=4, n_plates=3)
    take = Take.open(root)
    for cam in take.camera_names:
        model = fit_background_model(take.background_plates(cam))
        for t in (Thresholds(), Thresholds(halo_px=2)):
            fast, full = Classifier(model, t, roi=True), Classifier(model, t, roi=False)
            assert fast.roi and not full.roi
            for frame in take.frame_names:
                img = take.read_frame(cam, frame)
                a, b = fast(img), full(img)
                ma, mb = clean_mask(a[0]), clean_mask(b[0])
                assert mb.sum() > 1000 * 255 and np.array_equal(ma, mb)
                for x, y in zip(a, b):
                    assert not (x & ~y).any()  # nothing labelled outside what the full test labels
        plate = take.background_plates(cam)[0]
        assert not fast(plate)[0].any()


def test_matte_alpha_of_a_blend():
    """A pixel that is 70 % the person's colour and 30 % the plate's: alpha 0.7; no person's
    colour nearby, or one too near the plate's: 0."""
    from scapecap.background.model import matte_alpha

    E = np.full((30, 40, 3), 120.0, np.float32)
    F = np.array([40.0, 90.0, 200.0], np.float32)
    frame = E.copy()
    fg = np.zeros((30, 40), bool)
    fg[5:25, 10:20] = True
    frame[fg] = F
    frame[5:25, 20] = 0.7 * F + 0.3 * E[0, 0]
    a = matte_alpha(frame, E, fg)
    np.testing.assert_allclose(a[8:22, 20], 0.7, atol=1e-5)
    np.testing.assert_allclose(a[8:22, 12:18], 1.0, atol=1e-5)
    assert np.all(a[:, 32:] == 0)  # no person within the window
    faint = E + 5.0  # 8.7 grey levels from the plate: under the contrast floor
    assert np.all(matte_alpha(np.where(fg[..., None], faint, E), E, fg) == 0)


def test_halo_ring_keeps_a_part_of_the_plates_luma_but_another_colour():
    """Lossy-input settings (halo ring): a square of the plate's luma but another colour loses
    its border ring to the luma test alone, and keeps it with the blend test (halo_alpha)."""
    E = np.full((60, 80, 3), 128.0)
    model = fit_background_model([np.clip(np.round(E + n), 0, 255).astype(np.uint8)
                                  for n in np.random.default_rng(2).normal(0, 1.5, (4, 60, 80, 3))])
    frame = E.copy()
    truth = np.zeros((60, 80), bool)
    truth[15:45, 20:60] = True
    gray = np.array([0.114, 0.587, 0.299])  # BGR luma weights
    colour = np.array([200.0, 100.0, 0.0])
    colour += 128.0 - colour @ gray  # the plate's luma, another chroma
    frame[truth] = colour
    frame = np.clip(np.round(frame), 0, 255).astype(np.uint8)
    alone, _, _ = classify(model, frame, Thresholds(halo_px=2, halo_alpha=0.0))
    kept, _, _ = classify(model, frame, Thresholds(halo_px=2))
    assert truth.sum() - alone.sum() > 200 and not np.any(alone & ~truth)  # the ring is gone
    assert np.array_equal(kept, truth)
