"""MakeHuman asset reading and body generation (skipped without the anny wheel)."""

import numpy as np
import pytest

from scapecap.body import assets, bodies
from scapecap.errors import InputError

needs_assets = pytest.mark.skipif(not assets.assets_available(),
                                  reason="anny 0.6.2 wheel missing (run `make assets`)")


def test_missing_wheel_message(monkeypatch, tmp_path):
    monkeypatch.setenv("SCAPECAP_ANNY_WHEEL", str(tmp_path / "nope.whl"))
    with pytest.raises(InputError, match="make assets"):
        assets.wheel_path()


def test_bad_wheel_checksum(monkeypatch, tmp_path):
    bad = tmp_path / "anny-0.6.2-py3-none-any.whl"
    bad.write_bytes(b"not a wheel")
    monkeypatch.setenv("SCAPECAP_ANNY_WHEEL", str(bad))
    with pytest.raises(InputError, match="sha256"):
        assets.wheel_path()


@needs_assets
def test_template_counts_watertight_on_floor():
    v, f = bodies.template()
    assert v.shape == (13380, 3) and f.shape == (26756, 3)
    assert f.min() == 0 and f.max() == 13379
    # watertight: every undirected edge in exactly two triangles, each direction once
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    key = e[:, 0].astype(np.int64) * 20000 + e[:, 1]
    assert np.unique(key).size == key.size  # consistent winding: no directed edge twice
    rev = e[:, 1].astype(np.int64) * 20000 + e[:, 0]
    assert np.isin(rev, key).all()
    assert v[:, 2].min() == pytest.approx(0.0, abs=1e-12)
    assert 1.6 < v[:, 2].max() < 1.9  # meters
    # facing -Y: the nose/toes are in front (negative y), outward normals (positive volume)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    volume = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6
    assert 0.04 < volume < 0.09  # m^3, a ~60 kg body


@needs_assets
def test_obj_frame_conversion():
    m = assets.base_mesh()
    # the left hand (+x) and the face (-y) as the frame convention says
    head = m.vertices[:13380][m.vertices[:13380, 2] > 0.7]
    assert head[:, 1].min() < -0.1  # nose in front
    assert np.allclose(m.vertices[:13380, 0].max(), -m.vertices[:13380, 0].min(), atol=1e-4)


@needs_assets
def test_target_sparse_offsets():
    idx, d = assets.target("torso/measure-waist-circ-incr")
    assert idx.dtype == np.int32 and d.shape == (idx.size, 3)
    assert np.unique(idx).size == idx.size and idx.max() < 19158
    assert 0 < np.abs(d).max() < 0.1  # meters


@needs_assets
def test_local_modifiers_names():
    mods = assets.local_modifiers()
    for name in bodies.ADULT_LOCAL_MODIFIERS:
        assert name in mods, name
    neg, pos = mods["arms/upperarm-fat"]
    assert len(neg) == 2 and len(pos) == 2


@needs_assets
def test_macro_weights_formulas():
    w = bodies.target_weights(bodies.BodyParams(gender=1.0, age=0.75, muscle=0.5, weight=0.5))
    # age 0.75: old = 0.5, young = 0.5; male only
    assert w["macrodetails/universal-male-young-averagemuscle-averageweight"] == pytest.approx(0.5)
    assert w["macrodetails/universal-male-old-averagemuscle-averageweight"] == pytest.approx(0.5)
    assert not any("female" in k for k in w)
    f = bodies.word_factors(bodies.BodyParams(age=0.3))
    assert f["baby"] == 0 and f["young"] == pytest.approx((0.3 - 0.1875) / 0.3125)
    assert f["child"] == pytest.approx(1 - f["young"])


@needs_assets
def test_height_parameter_and_local_modifier_move_body():
    short = bodies.body_vertices(bodies.BodyParams(height=0.3))
    tall = bodies.body_vertices(bodies.BodyParams(height=0.7))
    assert tall[:13380, 2].max() > short[:13380, 2].max() + 0.15
    base = bodies.default_body()
    longarm = bodies.body_vertices(bodies.body_params({"arms/measure-upperarm-length": 0.7}))
    # helper joint cubes move with the shape (vertices beyond the body group)
    assert np.abs(longarm[13380:] - base[13380:]).max() > 0.005


@needs_assets
def test_batch_equals_single_and_sampling_deterministic():
    ps = [bodies.sample_adult(np.random.default_rng(7)) for _ in range(2)]
    assert ps[0] == ps[1]
    rng = np.random.default_rng(3)
    a, b = bodies.sample_adult(rng), bodies.sample_adult(rng)
    batch = bodies.body_vertices([a, b])
    np.testing.assert_allclose(batch[1], bodies.body_vertices(b), atol=1e-12)
    assert 0.4 <= a.age <= 1 and 0.3 <= a.height <= 0.7


def test_train_heldout_domains_differ():
    # no assets needed: parameters only
    a = bodies.sample_adult(np.random.default_rng(0), "train")
    b = bodies.sample_adult(np.random.default_rng(0), "heldout")
    assert a != b
    with pytest.raises(ValueError, match="kind"):
        bodies.sample_adult(np.random.default_rng(0), "test")
