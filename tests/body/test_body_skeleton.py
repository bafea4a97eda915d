"""The 15-part skeleton: tree, DOF table, forward kinematics, parts and joints."""

import numpy as np
import pytest

from scapecap.body import assets, bodies, skeleton as S

needs_assets = pytest.mark.skipif(not assets.assets_available(),
                                  reason="anny 0.6.2 wheel missing (run `make assets`)")


def _toy_joints():
    rng = np.random.default_rng(0)
    return rng.normal(size=(15, 3))


def test_tables_shapes():
    assert len(S.PART_NAMES) == 15 and S.PART_PARENTS[0] == -1
    assert all(S.PART_PARENTS[k] < k for k in range(1, 15))
    assert len(S.JOINT_NAMES) == 15 and S.JOINT_NAMES[0] == "pelvis"
    lim = S.pose_limits()
    assert lim.shape == (S.N_POSE, 2) == (35, 2) and len(S.pose_names()) == 35
    assert np.all(lim[:, 0] < 0) and np.all(lim[:, 1] > 0)  # the rest pose is inside
    ax = S.dof_axes()
    np.testing.assert_allclose(np.linalg.norm(ax, axis=1), 1.0, atol=1e-12)
    # hinges: one DOF at the knees, elbow = flex + forearm twist
    assert [n for n in S.POSE_NAMES if n.startswith("l_knee")] == ["l_knee_flex"]


def test_fk_zero_pose_is_rest():
    J = _toy_joints()
    G, C = S.forward_kinematics(np.zeros(35), J)
    np.testing.assert_allclose(G, np.broadcast_to(np.eye(3), (15, 3, 3)), atol=1e-15)
    np.testing.assert_allclose(C, J, atol=1e-15)
    G, C = S.forward_kinematics(np.zeros(35), J, translation=[1.0, 2.0, 3.0])
    np.testing.assert_allclose(C, J + [1.0, 2.0, 3.0], atol=1e-15)


def test_fk_child_rotates_about_its_joint():
    J = _toy_joints()
    pose = np.zeros(35)
    i = S.pose_index("l_elbow_flex")
    pose[i] = 0.7
    G, C = S.forward_kinematics(pose, J)
    lower, hand = S.PART_NAMES.index("l_lower_arm"), S.PART_NAMES.index("l_hand")
    R = S.rodrigues(S.dof_axes()[i], 0.7)
    np.testing.assert_allclose(G[lower], R, atol=1e-12)
    np.testing.assert_allclose(G[hand], R, atol=1e-12)  # the hand follows
    np.testing.assert_allclose(C[lower], J[lower], atol=1e-12)  # the elbow stays
    np.testing.assert_allclose(C[hand], J[lower] + R @ (J[hand] - J[lower]), atol=1e-12)
    # parts not below the elbow do not move
    for k in (0, 1, 2, 3, 6, 9):
        np.testing.assert_allclose(G[k], np.eye(3), atol=1e-15)


def test_fk_batch_matches_single():
    J = _toy_joints()
    P = np.random.default_rng(1).uniform(-1, 1, size=(4, 35))
    G, C = S.forward_kinematics(P, J)
    assert G.shape == (4, 15, 3, 3) and C.shape == (4, 15, 3)
    G2, C2 = S.forward_kinematics(P[2], J)
    np.testing.assert_allclose(G[2], G2, atol=1e-14)
    np.testing.assert_allclose(C[2], C2, atol=1e-14)
    np.testing.assert_allclose(G @ np.swapaxes(G, -1, -2), np.broadcast_to(np.eye(3), G.shape),
                               atol=1e-12)


def test_fk_bad_input():
    with pytest.raises(ValueError, match=r"\(\.\.\., 35\)"):
        S.forward_kinematics(np.zeros(34), _toy_joints())
    with pytest.raises(ValueError, match="NaN"):
        S.forward_kinematics(np.full(35, np.nan), _toy_joints())
    with pytest.raises(ValueError, match=r"15, 3"):
        S.forward_kinematics(np.zeros(35), np.zeros((14, 3)))


def test_mirror_symmetric_pose():
    # a symmetric skeleton and the same angles on both sides give a mirror-symmetric pose
    J = np.zeros((15, 3))
    J[[0, 1, 2]] = [[0, 0, 0.9], [0, 0.02, 1.0], [0, 0, 1.45]]
    left = {3: [0.17, 0, 1.32], 4: [0.33, 0, 1.14], 5: [0.45, -0.18, 1.0],
            9: [0.1, 0, 0.87], 10: [0.14, -0.03, 0.47], 11: [0.18, -0.02, 0.07]}
    for k, p in left.items():
        J[k] = p
        J[k + 3] = [-p[0], p[1], p[2]]
    pose = np.random.default_rng(2).uniform(-0.8, 0.8, size=35)
    pose[:9] = 0
    names = S.POSE_NAMES
    for i, n in enumerate(names):
        if n.startswith("r_"):
            pose[i] = pose[names.index("l_" + n[2:])]
    _, C = S.forward_kinematics(pose, J)
    for k in left:
        np.testing.assert_allclose(C[k + 3], C[k] * [-1, 1, 1], atol=1e-12)


@needs_assets
def test_dof_axes_table_matches_assets():
    j, _, e = S._default_rest()
    np.testing.assert_allclose(S.compute_dof_axes(j, e), S.dof_axes(), atol=1e-5)


@needs_assets
def test_positive_angles_mean_what_the_table_says():
    v = bodies.default_body()
    J, _ = S.rest_joints(v)

    def moved(name, k, angle=0.3):
        p = np.zeros(35)
        p[S.pose_index(name)] = angle
        return S.forward_kinematics(p, J)[1][k] - J[k]

    assert moved("l_shoulder_flex", 4)[1] < -0.05  # elbow goes forward (-y)
    assert moved("l_shoulder_abd", 4)[2] > 0.05  # elbow goes up (away from the body)
    assert moved("r_shoulder_abd", 7)[2] > 0.05
    assert moved("l_hip_flex", 10)[1] < -0.05  # knee forward
    assert moved("l_knee_flex", 11)[1] > 0.05  # ankle backward
    assert moved("torso_flex", 2)[1] < -0.05  # head forward
    assert moved("root_twist", 3)[1] > 0  # turning left takes the left shoulder back (+y)


@needs_assets
def test_parts_connected_and_symmetric():
    import scipy.sparse as sp
    import scipy.sparse.csgraph as csg

    lab = S.vertex_parts()
    _, faces = bodies.template()
    assert lab.shape == (13380,) and set(lab) == set(range(15))
    fl = S.face_parts()
    assert fl.shape == (26756,)
    for k in range(15):
        fk = faces[fl == k]
        n = 13380
        e = np.concatenate([fk[:, [0, 1]], fk[:, [1, 2]], fk[:, [2, 0]]])
        A = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
        ncomp, comp = csg.connected_components(A, directed=False)
        used = np.unique(fk)
        assert np.unique(comp[used]).size == 1, S.PART_NAMES[k]
    counts = np.bincount(lab, minlength=15)
    for lname in S.PART_NAMES:
        if lname.startswith("l_"):
            assert counts[S.PART_NAMES.index(lname)] == counts[S.PART_NAMES.index("r_" + lname[2:])]


@needs_assets
def test_rest_joints_follow_shape_and_named_joints():
    v = bodies.default_body()
    J, N = S.rest_joints(v)
    assert J.shape == (15, 3) and N.shape == (15, 3)
    # limb named joints are the limb pivots
    for jn in ("l_shoulder", "r_elbow", "l_wrist", "r_hip", "l_knee", "r_ankle"):
        side, what = jn.split("_")
        part = {"shoulder": "upper_arm", "elbow": "lower_arm", "wrist": "hand", "hip": "upper_leg",
                "knee": "lower_leg", "ankle": "foot"}[what]
        np.testing.assert_allclose(N[S.JOINT_NAMES.index(jn)], J[S.PART_NAMES.index(f"{side}_{part}")])
    assert N[S.JOINT_NAMES.index("l_shoulder"), 0] > 0  # x = subject's left
    assert N[1, 2] < N[2, 2]  # neck below head
    tall = bodies.body_vertices(bodies.BodyParams(height=0.8))
    J2, _ = S.rest_joints(tall)
    assert J2[2, 2] > J[2, 2] + 0.05


@needs_assets
def test_tpose_arms_horizontal():
    v = bodies.default_body()
    J, N = S.rest_joints(v)
    p = S.tpose_angles(J)
    _, C = S.forward_kinematics(p, J)
    for sh, wr in ((3, 5), (6, 8)):
        d = C[wr] - C[sh]
        assert abs(d[2]) < 1e-3 and abs(d[1]) < 1e-3 and abs(d[0]) > 0.4
    lim = S.pose_limits()
    assert np.all(p >= lim[:, 0]) and np.all(p <= lim[:, 1])
    nj = S.named_joints(p, J, N)
    assert nj.shape == (15, 3)
    np.testing.assert_allclose(nj[S.JOINT_NAMES.index("l_wrist")], C[5], atol=1e-12)


def test_front_back_twin_turns_swaps_and_is_an_involution():
    rng = np.random.default_rng(5)
    pose = rng.uniform(-0.6, 0.6, size=(3, S.N_POSE))
    twin = S.front_back_twin(pose)
    k = S.pose_index("root_twist")
    np.testing.assert_allclose(np.cos(twin[:, k] - pose[:, k]), -1.0, atol=1e-12)
    for n in ("elbow_flex", "knee_flex", "shoulder_abd", "hip_twist"):
        np.testing.assert_array_equal(twin[:, S.pose_index("l_" + n)], pose[:, S.pose_index("r_" + n)])
    np.testing.assert_array_equal(twin[:, S.pose_index("torso_lat")], -pose[:, S.pose_index("torso_lat")])
    np.testing.assert_array_equal(twin[:, S.pose_index("torso_flex")], pose[:, S.pose_index("torso_flex")])
    back = S.front_back_twin(twin)
    np.testing.assert_allclose(np.cos(back - pose), 1.0, atol=1e-12)
    assert S.limb_dofs("l", "arm") == [S.pose_index(n) for n in S.POSE_NAMES if n.startswith("l_") and
                                       n.split("_")[1] in ("shoulder", "elbow", "wrist")]
