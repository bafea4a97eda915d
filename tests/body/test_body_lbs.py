"""Linear blend skinning driven by the 15-part skeleton."""

import numpy as np
import pytest

from scapecap.body import assets, bodies, lbs, skeleton as S

needs_assets = pytest.mark.skipif(not assets.assets_available(),
                                  reason="anny 0.6.2 wheel missing (run `make assets`)")


def test_skin_rigid_when_one_part():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(10, 3))
    w = np.zeros((10, 15))
    w[:, 4] = 1
    R = np.broadcast_to(np.eye(3), (15, 3, 3)).copy()
    R[4] = S.rodrigues(np.array([0, 0, 1.0]), 0.5)
    t = np.zeros((15, 3))
    t[4] = [1, 2, 3]
    np.testing.assert_allclose(lbs.skin(x, R, t, w), x @ R[4].T + t[4], atol=1e-12)
    with pytest.raises(ValueError, match="weights"):
        lbs.skin(x, R, t, w[:5])


@needs_assets
def test_part_weights_rows_sum_to_one():
    w = S.part_weights()
    assert w.shape == (19158, 15)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-9)


@needs_assets
def test_zero_pose_is_identity_and_translation():
    v = bodies.default_body()
    np.testing.assert_allclose(lbs.pose_body(v, np.zeros(35)), v, atol=1e-12)
    np.testing.assert_allclose(lbs.pose_body(v, np.zeros(35), [0.5, 0, 0]), v + [0.5, 0, 0],
                               atol=1e-12)


@needs_assets
def test_posed_body_and_joints_agree():
    v = bodies.default_body()
    J, N = S.rest_joints(v)
    pose = np.zeros(35)
    pose[S.pose_index("l_knee_flex")] = 1.2
    pose[S.pose_index("r_shoulder_abd")] = 1.0
    pose[S.pose_index("root_twist")] = 0.4
    x = lbs.pose_body(v, pose, [0.1, 0.2, 0.0])
    # the joint cubes are skinned too: the rest_joints of the posed body ~ the FK joints
    Jp, Np = S.rest_joints(x)
    nj = S.named_joints(pose, J, N, [0.1, 0.2, 0.0])
    assert np.abs(Np - nj).max() < 0.02
    # body-only vertices with given joints give the same result
    xb = lbs.pose_body(v[:13380], pose, [0.1, 0.2, 0.0], joints_rest=J)
    np.testing.assert_allclose(xb, x[:13380], atol=1e-12)
    # batch
    xs = lbs.pose_body(v, np.stack([np.zeros(35), pose]), np.array([[0, 0, 0], [0.1, 0.2, 0.0]]))
    np.testing.assert_allclose(xs[1], x, atol=1e-12)
    with pytest.raises(ValueError, match="joints_rest"):
        lbs.pose_body(v[:13380], pose)
