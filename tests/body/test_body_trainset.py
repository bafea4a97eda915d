"""Training / held-out mesh sets and the joint regressor."""

import numpy as np
import pytest

from scapecap.body import assets, bodies, skeleton as S, trainset as T

needs_assets = pytest.mark.skipif(not assets.assets_available(),
                                  reason="anny 0.6.2 wheel missing (run `make assets`)")


def test_pose_lists_within_limits_and_deterministic():
    lim = S.pose_limits()
    tr = T.walk_poses(12)
    assert tr.shape == (12, 35)
    r1 = T.random_poses(np.random.default_rng(0), 10)
    r2 = T.random_poses(np.random.default_rng(0), 10)
    np.testing.assert_array_equal(r1, r2)
    for p in (tr, r1):
        assert np.all(p >= lim[:, 0] - 1e-12) and np.all(p <= lim[:, 1] + 1e-12)
    with pytest.raises(ValueError, match="unknown pose angle"):
        T.pose_vector(l_knee_twist=1.0)


@needs_assets
def test_train_and_heldout_poses():
    tr, ho = T.train_poses(), T.heldout_poses()
    lim = S.pose_limits()
    assert len(tr) >= 70 and len(ho) >= 10
    for p in (tr, ho):
        assert np.all(p >= lim[:, 0] - 1e-12) and np.all(p <= lim[:, 1] + 1e-12)
    # diverse: every angle is exercised, no two poses equal, held-out disjoint from training
    assert np.all(np.abs(tr).max(axis=0) > 0.1)
    d = np.abs(tr[:, None] - tr[None]).max(axis=2) + np.eye(len(tr))
    assert d.min() > 1e-3
    assert np.abs(ho[:, None] - tr[None]).max(axis=2).min() > 1e-3
    np.testing.assert_array_equal(T.train_poses(), tr)


@needs_assets
def test_pose_set_small():
    ms = T.pose_set(n_random=2)
    assert ms.vertices.shape == (len(ms.poses), 13380, 3) and ms.vertices.dtype == np.float32
    assert len(ms) >= 50
    v, _ = bodies.template()
    np.testing.assert_allclose(ms.vertices[np.flatnonzero(~ms.poses.any(axis=1))],
                               np.broadcast_to(v, (int((~ms.poses.any(axis=1)).sum()),) + v.shape),
                               atol=1e-5)
    assert ms.joints.shape == (len(ms), 15, 3)


@needs_assets
def test_shape_sets_disjoint_deterministic():
    a = T.shape_params(5, seed=0, kind="train")
    b = T.shape_params(5, seed=0, kind="heldout")
    assert a == T.shape_params(5, seed=0, kind="train")
    assert not set(a) & set(b)
    g = np.array([p.gender for p in T.shape_params(40)])
    assert (g > 0.5).sum() > 5 and (g < 0.5).sum() > 5  # both sexes
    ms = T.shape_set(3)
    assert ms.vertices.shape == (3, 13380, 3)
    np.testing.assert_allclose(ms.vertices[:, :, 2].min(axis=1), 0.0, atol=1e-6)


@needs_assets
def test_joint_regressor_small_fit():
    rng = np.random.default_rng(1)
    train = bodies.body_vertices([bodies.sample_adult(rng) for _ in range(40)])
    Rp, Rn = S.fit_joint_regressor(train, k=64, ridge=1e-4)
    assert Rp.shape == (15, 13380) and Rn.shape == (15, 13380)
    np.testing.assert_allclose(np.asarray(Rp.sum(axis=1)).ravel(), 1.0, atol=1e-8)
    test = bodies.body_vertices(T.shape_params(4, kind="heldout"))
    J, N = S.rest_joints(test)
    Jh = np.stack([Rp @ v[:13380] for v in test])
    assert np.linalg.norm(Jh - J, axis=2).mean() < 0.01  # under 1 cm with a small fit


@needs_assets
def test_training_set_with_pose_bodies():
    """``pose_bodies``: the first shape-set bodies in the training poses too, indexed, with their
    own rotations (the same angles) and rest meshes; without it the template alone."""
    from scapecap.body import scape_data

    plain = scape_data.training_set(n_poses=0, n_shapes=3)
    ts = scape_data.training_set(n_poses=0, n_shapes=3, pose_bodies=2)
    k = len(plain.pose_meshes)
    assert plain.pose_bodies is None and plain.pose_body_index is None
    assert ts.pose_meshes.shape == (3 * k,) + plain.pose_meshes.shape[1:]
    np.testing.assert_array_equal(ts.pose_meshes[:k], plain.pose_meshes)
    np.testing.assert_array_equal(ts.pose_body_index, np.repeat([-1, 0, 1], k))
    np.testing.assert_allclose(ts.pose_bodies, ts.shape_meshes[:2])
    np.testing.assert_allclose(ts.pose_rotations[k:2 * k], plain.pose_rotations, atol=1e-12)
    assert ts.pose_joints.shape[0] == 3 * k
    # the meshes k..2k are body 0's: a part that moves rigidly (the head) keeps its rest distances
    head = np.flatnonzero(np.asarray(S.vertex_parts()) == S.PART_NAMES.index("head"))[:50]
    a, b = ts.pose_meshes[k][head], ts.pose_bodies[0][head]
    np.testing.assert_allclose(np.linalg.norm(a - a[0], axis=1), np.linalg.norm(b - b[0], axis=1), atol=2e-3)
    # pose_body_poses: each body in a share of the poses, together covering them all
    half = scape_data.training_set(n_poses=0, n_shapes=3, pose_bodies=2, pose_body_poses=k // 2)
    idx = half.pose_body_index
    assert np.sum(idx == -1) == k and np.sum(idx == 0) + np.sum(idx == 1) == k
    np.testing.assert_allclose(half.pose_rotations[idx == 0], plain.pose_rotations[0::2], atol=1e-12)
    np.testing.assert_allclose(half.pose_rotations[idx == 1], plain.pose_rotations[1::2], atol=1e-12)
