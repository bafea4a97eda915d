import numpy as np
import pytest
import trimesh

from scapecap.measure import anthropometry as A


def test_box_volume_height_span_and_mass():
    m = trimesh.creation.box(extents=[0.4, 0.3, 1.8])
    m.apply_translation([0, 0, 0.9])
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    assert A.volume(v, f) == pytest.approx(0.4 * 0.3 * 1.8)
    assert A.height(v) == pytest.approx(1.8)
    assert A.arm_span(v) == pytest.approx(0.4)
    assert A.is_watertight(f)
    assert not A.is_watertight(f[:-1])


def test_cylinder_circumference():
    r = 0.15
    m = trimesh.creation.cylinder(radius=r, height=1.0, sections=256)
    m.apply_translation([0.05, -0.02, 0.5])
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    c = A.torso_circumference(v, f, 0.37)
    assert c == pytest.approx(2 * np.pi * r, rel=1e-3)
    assert np.isnan(A.torso_circumference(v, f, 1.5))  # plane misses the mesh


def test_torso_loop_chosen_among_several_and_convex_hull():
    torso = trimesh.creation.cylinder(radius=0.15, height=1.0, sections=128)
    torso.apply_translation([0, 0, 0.5])
    arm = trimesh.creation.cylinder(radius=0.04, height=1.0, sections=64)
    arm.apply_translation([0.4, 0, 0.5])
    m = trimesh.util.concatenate([torso, arm])
    c = A.torso_circumference(np.asarray(m.vertices), np.asarray(m.faces), 0.5, center_xy=(0, 0))
    assert c == pytest.approx(2 * np.pi * 0.15, rel=1e-3)
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5], [0.5, 0.1]])
    assert A.convex_perimeter(sq) == pytest.approx(4.0)


def test_crotch_height_of_two_legs():
    legs = []
    for x in (-0.12, 0.12):
        leg = trimesh.creation.box(extents=[0.12, 0.15, 0.8])
        leg.apply_translation([x, 0, 0.4])
        legs.append(leg)
    trunk = trimesh.creation.box(extents=[0.4, 0.2, 0.8])
    trunk.apply_translation([0, 0, 1.2])
    m = trimesh.util.concatenate(legs + [trunk])
    assert A.crotch_height(np.asarray(m.subdivide().subdivide().vertices)) == pytest.approx(0.8, abs=1e-6)


def test_vertex_deviation_and_summary():
    base = np.random.default_rng(0).normal(size=(50, 3))
    meshes = np.stack([base + [0.01, 0, 0], base - [0.01, 0, 0]])
    dev, mean, std = A.vertex_deviation(meshes)
    np.testing.assert_allclose(dev, 0.01)
    assert mean == pytest.approx(0.01) and std == pytest.approx(0.0, abs=1e-12)
    s = A.summarize([{"a": 1.0, "ok": True}, {"a": 3.0, "ok": True}])
    assert s["a"]["mean"] == 2.0 and s["a"]["std"] == 1.0 and "ok" not in s
    with pytest.raises(ValueError, match=r"\(K, V, 3\)"):
        A.vertex_deviation(base)
    cols = A.deviation_colours(dev)
    assert cols.shape == (50, 3) and cols.dtype == np.uint8


def test_select_frames_leaves_out_poor_fits_and_outliers():
    q = [0.98, 0.97, 0.90, 0.985, 0.975]
    span = [1.80, 1.81, 1.80, 1.79, 2.20]  # frame 4 fits well but measures 0.4 m off
    keep, why = A.select_frames(q, {"arm_span_m": span})
    assert keep.tolist() == [True, True, False, True, False]
    assert [i for i, _ in why] == [2, 4]
    assert "fit quality 0.900" in why[0][1] and "arm_span_m 2.200" in why[1][1]
    # a margin of 0.1 keeps frame 2; the floor keeps spreads of a few cm
    keep, _ = A.select_frames(q, {"arm_span_m": [1.80, 1.81, 1.80, 1.79, 1.82]}, margin=0.1)
    assert keep.all()
    # no quality (NaN) and fewer than 3 frames: nothing is tested, nothing left out
    keep, why = A.select_frames([np.nan, np.nan], {"arm_span_m": [1.0, 3.0]})
    assert keep.all() and why == []
    # NaN measurements are not tested; at least half of the frames stay
    keep, _ = A.select_frames([np.nan] * 4, {"h": [1.0, np.nan, 1.5, 2.0]})
    assert keep.tolist() == [True, True, True, True]
    keep, _ = A.select_frames([np.nan] * 6, {"h": [1.0, 1.0, 1.0, 2.0, 3.0, 4.0]}, floor=0.01)
    assert keep.sum() >= 3
    with pytest.raises(ValueError, match="values for 3 frames"):
        A.select_frames([1, 1, 1], {"h": [1.0, 2.0]})
    assert A.fit_quality({"precision": 0.9, "recall": 0.8}) == 0.8
    assert np.isnan(A.fit_quality({}))
