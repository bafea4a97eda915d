"""The fast synthesis path against straightforward reference implementations.

The reference pipeline is the unfused one: the recursive forward kinematics of the skeleton,
`scape.pose_features`, the eq.-1 edges of every triangle (`_mesh_from_rotations_reference`) and the
placement of `ScapeModel`'s docstring, step 4.
"""

import numpy as np
import pytest

from scapecap.body import scape
from scapecap.body import skeleton as S
from scapecap.body.model import DEFAULT_PATH, ScapeModel


def _fk_loop(pose, J, T=None):
    """The recursion ``G_k = G_parent L_k``, ``c'_k = c'_parent + G_parent (c_k - c_parent)``."""
    pose = np.asarray(pose, dtype=np.float64)
    J = np.asarray(J, dtype=np.float64)
    T = np.zeros(3) if T is None else np.asarray(T, dtype=np.float64)
    r = S.rodrigues(S.DOF_AXES, pose)
    L = np.broadcast_to(np.eye(3), pose.shape[:-1] + (S.N_PARTS, 3, 3)).copy()
    for i in range(S.N_POSE):
        L[..., S.DOF_PART[i], :, :] = L[..., S.DOF_PART[i], :, :] @ r[..., i, :, :]
    batch = np.broadcast_shapes(pose.shape[:-1], J.shape[:-2], T.shape[:-1])
    G = np.empty(batch + (S.N_PARTS, 3, 3))
    C = np.empty(batch + (S.N_PARTS, 3))
    L = np.broadcast_to(L, batch + (S.N_PARTS, 3, 3))
    J = np.broadcast_to(J, batch + (S.N_PARTS, 3))
    for k in range(S.N_PARTS):
        p = S.PART_PARENTS[k]
        if p < 0:
            G[..., k, :, :] = L[..., k, :, :]
            C[..., k, :] = J[..., k, :] + T
        else:
            G[..., k, :, :] = G[..., p, :, :] @ L[..., k, :, :]
            C[..., k, :] = C[..., p, :] + np.einsum("...ij,...j->...i", G[..., p, :, :], J[..., k, :] - J[..., p, :])
    return L[..., :, :, :], G, C


def test_vectorized_kinematics_match_recursion():
    rng = np.random.default_rng(0)
    lim = S.pose_limits()
    q = rng.uniform(lim[:, 0], lim[:, 1], (7, S.N_POSE))
    J = rng.normal(size=(7, S.N_PARTS, 3))
    T = rng.normal(size=(7, 3))
    L, G0, C0 = _fk_loop(q, J, T)
    np.testing.assert_allclose(S.local_rotations(q), L, atol=1e-14)
    G, C = S.forward_kinematics(q, J, T)
    np.testing.assert_allclose(G, G0, atol=1e-14)
    np.testing.assert_allclose(C, C0, atol=1e-13)
    # batch dimensions from the joints or the translation alone broadcast as before
    for args in ((q[0], J, None), (q[0], J[0], T), (q, J[0], None)):
        G, C = S.forward_kinematics(*args)
        _, G0, C0 = _fk_loop(*args)
        assert G.shape == G0.shape and C.shape == C0.shape
        np.testing.assert_allclose(G, G0, atol=1e-14)
        np.testing.assert_allclose(C, C0, atol=1e-13)


def _reference_meshes(m, betas, poses, translations):
    """Meshes ``(B, V, 3)`` by the unfused pipeline (float64 placement)."""
    jr = m.rest_joints(betas)
    _, rot, piv = _fk_loop(poses, jr[:, : m.n_parts])
    feats = scape.pose_features(rot, m.neighbors)
    y = m._mesh_from_rotations_reference(betas, rot, feats).astype(np.float64)
    c_rest = m._place0 + betas @ m._placeb + m._rest_offset + betas @ m._rest_offset_basis.T
    local = c_rest - jr[:, m.root]
    if m._place_coef is not None and m._place_coef.shape[0]:
        local = local + feats[m.root] @ m._place_coef
    c_pose = np.einsum("bij,bj->bi", rot[:, m.root], local) + piv[:, m.root]
    shift = c_pose + translations - y[:, m._place_idx].mean(1)
    return y + shift[:, None, :]


@pytest.mark.skipif(not DEFAULT_PATH.is_file(), reason="default model not built (make model)")
def test_fast_synthesis_matches_reference_default_model():
    model = ScapeModel.load()
    rng = np.random.default_rng(3)
    for m in (model, model.lowres):
        lim = m.pose_limits
        n = 11  # more than one chunk at full resolution, and a partial one
        b = rng.normal(size=(n, m.n_betas)) * m.beta_std * 2
        b[0] = 0.0  # the template body takes the beta = 0 branch
        q = rng.uniform(lim[:, 0], lim[:, 1], (n, m.n_dof))
        t = rng.normal(size=(n, 3))
        ref = _reference_meshes(m, b, q, t)
        got = m.meshes(b, q, t)
        assert got.dtype == np.float32 and got.shape == (n, m.n_vertices, 3)
        assert np.abs(got - ref).max() < 1e-5  # meters
        one = m.mesh(b[4], q[4], t[4])
        assert np.abs(one - ref[4]).max() < 1e-5
        # chunking does not change the result beyond float32 rounding: BLAS may sum in another
        # order for another batch size (seen: 1.7e-6 m at 2.8 m from the origin on an AMD EPYC)
        np.testing.assert_allclose(m._synthesize(b, q, t, chunk=3), got, atol=1e-5)


@pytest.mark.skipif(not DEFAULT_PATH.is_file(), reason="default model not built (make model)")
def test_repeated_betas_reuse_shape_terms_exactly():
    m = ScapeModel.load().lowres
    rng = np.random.default_rng(4)
    lim = m.pose_limits
    b = rng.normal(size=m.n_betas) * m.beta_std
    q = rng.uniform(lim[:, 0], lim[:, 1], (3, m.n_dof))
    t = np.zeros(3)
    first = [m.mesh(b, qi, t) for qi in q]  # the 2nd and 3rd calls hit the cache
    assert m._shape_cache is not None
    for qi, got in zip(q, first):
        m._shape_cache = None
        np.testing.assert_array_equal(m.mesh(b, qi, t), got)
        ref = _reference_meshes(m, b[None], qi[None], t[None])[0]
        assert np.abs(got - ref).max() < 1e-5
    # a different beta (same shape of input) is not served from the cache
    b2 = b.copy()
    b2[0] += 1.0
    m._shape_cache = None
    fresh = m.mesh(b2, q[0], t)
    m.mesh(b, q[0], t)
    np.testing.assert_array_equal(m.mesh(b2, q[0], t), fresh)
    assert np.abs(fresh - first[0]).max() > 1e-3


@pytest.mark.skipif(not DEFAULT_PATH.is_file(), reason="default model not built (make model)")
def test_batch_with_one_shape_matches_reference():
    model = ScapeModel.load()
    rng = np.random.default_rng(5)
    for m in (model, model.lowres):
        lim = m.pose_limits
        n = 10
        b = np.repeat(rng.normal(size=(1, m.n_betas)) * m.beta_std, n, axis=0)
        q = rng.uniform(lim[:, 0], lim[:, 1], (n, m.n_dof))
        t = rng.normal(size=(n, 3))
        m._shape_cache = None
        got = m.meshes(b, q, t)
        assert np.abs(got - _reference_meshes(m, b, q, t)).max() < 1e-5
        # the same as the meshes one by one
        for i in (0, n - 1):
            np.testing.assert_allclose(m.mesh(b[i], q[i], t[i]), got[i], atol=1e-6)
