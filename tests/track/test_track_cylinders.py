import numpy as np
import pytest

from scapecap.body import skeleton as sk
from scapecap.track.cost import axis_distances, penetration, penetration_pairs
from scapecap.track.cylinders import CylinderGeometry, geometry_from_mesh, pose_points
from scapecap.track.model import STATE_DIM, CylinderBody


@pytest.fixture(scope="module")
def body():
    return CylinderBody.default()


def _volume(v, f):
    return np.sum(np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]]))) / 6


def test_template_is_closed_outward_cones(body):
    v, f, part = body.geometry.template(12)
    assert v.shape == (15 * 26, 3) and f.shape == (15 * 48, 3) and part.shape == (len(v),)
    g = body.geometry
    for p in range(15):
        sel = np.flatnonzero(part == p)
        fp = f[np.all(np.isin(f, sel), axis=1)]
        assert len(fp) == 48
        # every edge is shared by exactly two faces (closed), positive volume ~ truncated elliptic cone
        edges = np.sort(np.concatenate([fp[:, [0, 1]], fp[:, [1, 2]], fp[:, [2, 0]]]), axis=1)
        _, counts = np.unique(edges, axis=0, return_counts=True)
        assert np.all(counts == 2)
        r = g.radii[p]
        approx = np.pi * g.lengths[p] * (r[0, 0] * r[0, 1] + r[1, 0] * r[1, 1]) / 2
        assert 0.7 * approx < _volume(v, fp) < 1.2 * approx


def test_body_proportions(body):
    assert 1.5 < body.height < 1.95
    lengths = dict(zip(sk.PART_NAMES, body.geometry.lengths))
    assert 0.3 < lengths["l_upper_leg"] < 0.55 and 0.2 < lengths["l_upper_arm"] < 0.4
    np.testing.assert_allclose(body.geometry.radii[3], body.geometry.radii[6], atol=1e-5)  # left/right symmetric (float16 model storage)
    big = body.scaled(1.1)
    assert abs(big.height - 1.1 * body.height) < 1e-9
    np.testing.assert_allclose(big.geometry.radii, 1.1 * body.geometry.radii)


def test_rest_state_poses_nothing(body):
    s = np.zeros(STATE_DIM)
    np.testing.assert_allclose(body.vertices(s), body.rest_vertices, atol=1e-12)
    np.testing.assert_allclose(body.joints(s), body.named_rest, atol=1e-12)
    s[-3:] = [0.5, -0.2, 0.1]
    np.testing.assert_allclose(body.vertices(s), body.rest_vertices + [0.5, -0.2, 0.1], atol=1e-12)
    batch = np.zeros((3, STATE_DIM))
    batch[:, sk.pose_index("l_knee_flex")] = [0.0, 0.5, 1.0]
    single = np.stack([body.vertices(b) for b in batch])
    np.testing.assert_allclose(body.vertices(batch), single)
    with pytest.raises(ValueError, match=str(STATE_DIM)):
        body.vertices(np.zeros(5))


def test_pose_points_rigid_rotation():
    R = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    rot = np.broadcast_to(np.eye(3), (2, 3, 3)).copy()
    rot[1] = R
    J = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    out = pose_points(np.array([[2.0, 0, 0], [0.5, 0, 0]]), np.array([1, 0]), J, rot, J + [0, 0, 1])
    np.testing.assert_allclose(out, [[1.0, 1, 1], [0.5, 0, 1]])


def test_geometry_from_mesh_recovers_cylinder():
    rng = np.random.default_rng(0)
    th = rng.uniform(0, 2 * np.pi, 4000)
    z = rng.uniform(0, 0.5, 4000)
    pts = np.column_stack([0.08 * np.cos(th), 0.08 * np.sin(th), z])
    g = geometry_from_mesh(pts, np.zeros(4000, int), ["limb"], np.array([[0.0, 0, 0.5]]), np.array([-1]),
                           vertical_parts=("limb",), round_parts=("limb",))
    assert abs(g.lengths[0] - 0.49) < 0.02
    np.testing.assert_allclose(g.radii[0], 0.08, atol=0.006)
    with pytest.raises(ValueError, match="vertices"):
        geometry_from_mesh(pts[:2], np.zeros(2, int), ["limb"], np.zeros((1, 3)), np.array([-1]))
    with pytest.raises(ValueError, match=r"radii must be \(1, 2, 2\)"):
        CylinderGeometry(("a",), np.zeros((1, 3)), np.ones((1, 3)), np.ones((1, 2)), np.array([[1.0, 0, 0]]))


def test_axis_distance_closed_form_matches_brute_force():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(100, 2, 3)), rng.normal(size=(100, 2, 3))
    t = np.linspace(0, 1, 201)[:, None]
    pa = a[:, :1] + t * (a[:, 1:] - a[:, :1])
    pb = b[:, :1] + t * (b[:, 1:] - b[:, :1])
    brute = np.linalg.norm(pa[:, :, None] - pb[:, None], axis=-1).min(axis=(1, 2))
    d = axis_distances(a, b)
    assert np.all(d <= brute + 1e-9) and np.max(brute - d) < 3e-3
    # parallel segments
    np.testing.assert_allclose(axis_distances(np.array([[0.0, 0, 0], [1, 0, 0]]), np.array([[0.0, 1, 0], [1, 1, 0]])), 1.0)


def test_penetration_penalty(body):
    pairs, d0 = penetration_pairs(body)
    assert len(pairs) > 50 and np.all(d0 > 0)
    parents = sk.PART_PARENTS
    assert not any(parents[i] == j or parents[j] == i for i, j in pairs)
    rest = np.zeros((1, STATE_DIM))
    assert penetration(body.segments(rest), pairs, d0)[0] == 0.0
    crossed = rest.copy()  # left thigh swung across the right one
    crossed[0, sk.pose_index("l_hip_abd")] = -0.4
    crossed[0, sk.pose_index("l_hip_twist")] = 0.0
    crossed[0, sk.pose_index("r_hip_abd")] = -0.4
    assert penetration(body.segments(crossed), pairs, d0)[0] > 0.05


def test_pose_prior():
    from scapecap.track.cost import neutral_pose, pose_prior

    q = np.zeros((3, STATE_DIM))
    q[:, : sk.N_POSE] = neutral_pose()
    q[1, sk.pose_index("root_twist")] = 2.0  # the root is free
    q[2, sk.pose_index("l_shoulder_flex")] = 1.0
    p = pose_prior(q)
    assert p[0] == 0 and p[1] == 0 and p[2] > 0
    lim = sk.pose_limits()[sk.pose_index("l_shoulder_flex")]
    np.testing.assert_allclose(p[2], (1.0 / (lim[1] - lim[0])) ** 2)
