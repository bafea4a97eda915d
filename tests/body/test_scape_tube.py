"""SCAPE maths and model on the synthetic articulated tube (exact, fast)."""

import numpy as np
import pytest

from scapecap.body import learn, scape, tube
from scapecap.body.model import ScapeModel
from scapecap.errors import InputError


@pytest.fixture(scope="module")
def data():
    return tube.tube_dataset(np.random.default_rng(0), n_poses=40, n_shapes=30)


@pytest.fixture(scope="module")
def model(data):
    arr = learn.learn_arrays(
        data["template"], data["faces"], data["vertex_parts"], data["parents"], ["a", "b", "c"],
        data["pose_meshes"], data["shape_meshes"], data["shape_joints"],
        pose_rotations=data["pose_rotations"], pose_joints=data["pose_joints"],
    )
    return ScapeModel.from_arrays(arr)


def test_procrustes_recovers_rotations(data):
    rot = scape.procrustes_rotations(
        data["template"], data["pose_meshes"][:5], data["vertex_parts"], 3
    )
    # the middle of each segment moves rigidly; Procrustes is close to the skeleton rotation
    ang = np.arccos(np.clip((np.einsum("kpij,kpij->kp", rot, data["pose_rotations"][:5]) - 1) / 2, -1, 1))
    assert ang.max() < 0.15
    np.testing.assert_allclose(rot[0], np.broadcast_to(np.eye(3), (3, 3, 3)), atol=1e-9)


def test_deformation_solver_exact_for_affine():
    v, f, parts, _, _ = tube.tube_template()
    a = scape.triangle_edges(v, f)
    m = np.array([[1.1, 0.2, 0.0], [0.0, 0.9, 0.1], [0.05, 0.0, 1.2]])
    pairs = scape.same_part_face_adjacency(f, scape.face_parts_from_vertex_parts(f, parts))
    x = scape.DeformationSolver(a, pairs, reg_weight=1e-9).solve(np.einsum("ij,tje->tie", m, a)[None])
    np.testing.assert_allclose(np.einsum("tij,tje->tie", x[0], a), np.einsum("ij,tje->tie", m, a), atol=1e-6)


def test_rest_mesh_is_template(model, data):
    z = np.zeros(model.n_betas)
    np.testing.assert_allclose(model.mesh(z, np.zeros(model.n_dof), np.zeros(3)), data["template"], atol=1e-4)
    np.testing.assert_allclose(model.tpose(z), data["template"], atol=1e-4)


def test_heldout_poses(model, data):
    rng = np.random.default_rng(1)
    z = np.zeros(model.n_betas)
    for _ in range(5):
        q = rng.uniform(-0.9, 0.9, 9)
        gt, _, _ = tube.tube_pose(data["template"], data["joints"], q, data["parents"])
        err = np.linalg.norm(model.mesh(z, q, np.zeros(3)) - gt, axis=1).mean()
        assert err < 1e-3


def test_heldout_shapes_projected(model, data):
    rng = np.random.default_rng(2)
    params = np.column_stack([rng.uniform(0.85, 1.15, 4), rng.uniform(0.7, 1.4, (4, 3))])
    meshes = np.array([tube.tube_shape(data["template"], data["joints"], p)[0] for p in params])
    betas = learn.project_shapes(model, meshes)
    for b, gt in zip(betas, meshes):
        assert np.linalg.norm(model.tpose(b) - gt, axis=1).mean() < 2e-3


def test_translation_and_joints(model, data):
    z = np.zeros(model.n_betas)
    q = np.zeros(model.n_dof)
    t = np.array([0.3, -0.2, 0.1])
    np.testing.assert_allclose(model.mesh(z, q, t), data["template"] + t, atol=1e-4)
    np.testing.assert_allclose(model.joints(z, q, t), data["joints"] + t, atol=2e-3)


def test_batch_matches_single(model):
    rng = np.random.default_rng(3)
    b = rng.normal(size=(3, model.n_betas)) * model.beta_std
    q = rng.uniform(-0.5, 0.5, (3, model.n_dof))
    t = rng.normal(size=(3, 3))
    many = model.meshes(b, q, t)
    for i in range(3):
        np.testing.assert_allclose(many[i], model.mesh(b[i], q[i], t[i]), atol=1e-5)


def test_bad_input(model):
    z = np.zeros(model.n_betas)
    q = np.zeros(model.n_dof)
    with pytest.raises(ValueError, match=rf"\({model.n_betas},\)"):
        model.mesh(np.zeros(model.n_betas + 1), q, np.zeros(3))
    with pytest.raises(ValueError, match=rf"\({model.n_dof},\)"):
        model.mesh(z, np.zeros(2), np.zeros(3))
    with pytest.raises(ValueError, match="NaN"):
        model.mesh(z, np.full(model.n_dof, np.nan), np.zeros(3))
    with pytest.raises(ValueError, match=r"\(B, "):
        model.meshes(z, q, np.zeros(3))


def test_save_load_roundtrip(model, tmp_path):
    p = tmp_path / "m.npz"
    model.save(p)
    m2 = ScapeModel.load(p)
    rng = np.random.default_rng(4)
    b, q = rng.normal(size=model.n_betas) * model.beta_std, rng.uniform(-0.5, 0.5, model.n_dof)
    np.testing.assert_allclose(m2.mesh(b, q, np.zeros(3)), model.mesh(b, q, np.zeros(3)), atol=1e-6)


def test_missing_model_file(tmp_path):
    with pytest.raises(InputError, match="not found"):
        ScapeModel.load(tmp_path / "nope.npz")


def test_lowres_model(data):
    ts = learn.TrainingSet(
        data["template"], data["faces"], data["vertex_parts"], data["parents"], ["a", "b", "c"],
        data["pose_meshes"], data["shape_meshes"], data["shape_joints"],
        pose_rotations=data["pose_rotations"], pose_joints=data["pose_joints"],
    )
    m = ScapeModel.from_arrays(learn.learn_model(ts, lowres_faces=600))
    lo = m.lowres
    assert lo is not None and lo.n_faces <= 600 and lo.n_betas == m.n_betas
    z = np.zeros(m.n_betas)
    q = np.random.default_rng(5).uniform(-0.6, 0.6, m.n_dof)
    full = m.mesh(z, q, np.zeros(3))
    low = lo.mesh(z, q, np.zeros(3))
    np.testing.assert_allclose(low, full[lo.vertex_map], atol=3e-3)
    # the same beta is the same body at both resolutions
    b = m.beta_mean + 2 * m.beta_std * np.random.default_rng(9).standard_normal(m.n_betas)
    np.testing.assert_allclose(lo.beta_std, m.beta_std)
    d = np.linalg.norm(lo.tpose(b) - m.tpose(b)[lo.vertex_map], axis=1)
    assert d.mean() < 2e-3
    up = lo.upsample(low)
    assert up.shape == full.shape
    assert np.linalg.norm(up - full, axis=1).mean() < 5e-3


def test_sheet_renders(model, tmp_path):
    from scapecap.body import scape_sheet as sheet
    from scapecap.io.files import read_image

    p = sheet.write_sheet(model, tmp_path / "sheet.png")
    img = read_image(p)
    assert img.ndim == 3 and img.shape[0] >= 3 * 200
    assert (img < 250).any(axis=2).mean() > 0.02  # something was drawn


def test_fused_rhs_matches_reference(model):
    rng = np.random.default_rng(6)
    b = rng.normal(size=(4, model.n_betas)) * model.beta_std
    q = rng.uniform(-0.8, 0.8, (4, model.n_dof))
    jr = model.rest_joints(b)
    rot, _ = model.kinematics.forward_kinematics(q, jr[:, : model.n_parts])
    fast = model._mesh_from_rotations(b, rot)
    ref = model._mesh_from_rotations_reference(b, rot)
    np.testing.assert_allclose(fast, ref, atol=2e-5)


def test_learning_is_deterministic(data):
    args = (data["template"], data["faces"], data["vertex_parts"], data["parents"], ["a", "b", "c"],
            data["pose_meshes"][:10], data["shape_meshes"][:8], data["shape_joints"][:8])
    a1 = learn.learn_arrays(*args, pose_rotations=data["pose_rotations"][:10])
    a2 = learn.learn_arrays(*args, pose_rotations=data["pose_rotations"][:10])
    assert a1.keys() == a2.keys()
    for k in a1:
        np.testing.assert_array_equal(a1[k], a2[k], err_msg=k)


def test_joints_tube_posed(model, data):
    z = np.zeros(model.n_betas)
    q = np.random.default_rng(7).uniform(-0.5, 0.5, model.n_dof)
    _, jt, _ = tube.tube_pose(data["template"], data["joints"], q, data["parents"])
    np.testing.assert_allclose(model.joints(z, q, np.zeros(3)), jt, atol=2e-3)


def test_regress_joints_batch(model):
    rng = np.random.default_rng(8)
    b = rng.normal(size=(2, model.n_betas)) * model.beta_std
    q = rng.uniform(-0.5, 0.5, (2, model.n_dof))
    t = rng.normal(size=(2, 3))
    jb = model.joints_batch(b, q, t)
    assert jb.shape == (2, len(model.joint_names), 3)
    np.testing.assert_allclose(jb[1], model.joints(b[1], q[1], t[1]), atol=1e-9)
    jm = model.regress_joints(model.meshes(b, q, t))
    np.testing.assert_allclose(jm, jb, atol=5e-3)
    with pytest.raises(ValueError, match="vertices must be"):
        model.regress_joints(np.zeros((5, 3)))


def test_pose_deformations_pooled_over_bodies(data):
    """A second body posed in the training poses (``pose_bodies``): an unseen body like it is
    posed closer to its skinned truth than by the model learned from the template's poses alone."""
    from scapecap.body.learn import project_shapes

    args = (data["template"], data["faces"], data["vertex_parts"], data["parents"], ["a", "b", "c"])
    rest = dict(shape_meshes=data["shape_meshes"], shape_joints=data["shape_joints"])
    base = ScapeModel.from_arrays(learn.learn_arrays(*args, data["pose_meshes"], pose_rotations=data["pose_rotations"],
                                                     pose_joints=data["pose_joints"], **rest))
    bv, bj = tube.tube_shape(data["template"], data["joints"], (1.1, 1.4, 1.3, 1.4))
    pm, pj, pr = zip(*[tube.tube_pose(bv, bj, q, data["parents"]) for q in data["poses"]])
    k = len(data["poses"])
    pooled = ScapeModel.from_arrays(learn.learn_arrays(
        *args, np.concatenate([data["pose_meshes"], pm]), pose_rotations=np.concatenate([data["pose_rotations"], pr]),
        pose_joints=np.concatenate([data["pose_joints"], pj]), pose_bodies=bv[None],
        pose_body_index=np.r_[np.full(k, -1), np.zeros(k, int)], **rest))
    hv, hj = tube.tube_shape(data["template"], data["joints"], (1.05, 1.3, 1.35, 1.3))  # unseen, alike
    rng = np.random.default_rng(1)
    qs = rng.uniform(-0.9, 0.9, (6, 9))
    err = {}
    for name, m in (("base", base), ("pooled", pooled)):
        b = project_shapes(m, hv[None])[0]
        err[name] = np.mean([np.linalg.norm(m.mesh(b, q, np.zeros(3)) - tube.tube_pose(hv, hj, q, data["parents"])[0],
                                            axis=1).mean() for q in qs])
    assert err["pooled"] < 0.8 * err["base"]
    assert pooled.metadata["pose_bodies"] == 1 and "pose_bodies" not in base.metadata


def test_structured_pose_offsets_depend_on_the_shape(data):
    """Structured pose offsets (``pose_model="structured"``): bodies unlike the template, posed in
    the training poses, teach how posing changes with the body; an unseen body is then posed
    much closer to its skinned truth than by the paper's linear Q pooled over the same meshes,
    and the fast synthesis matches the reference pipeline."""
    from scapecap.body.learn import project_shapes

    args = (data["template"], data["faces"], data["vertex_parts"], data["parents"], ["a", "b", "c"])
    k = len(data["poses"])
    bodies = [(1.1, 1.4, 1.3, 1.4), (0.9, 0.8, 0.85, 0.8), (1.05, 0.9, 1.35, 1.1), (0.95, 1.3, 0.8, 1.2)]
    meshes, joints, rots, rests = [data["pose_meshes"]], [data["pose_joints"]], [data["pose_rotations"]], []
    for params in bodies:
        bv, bj = tube.tube_shape(data["template"], data["joints"], params)
        pm, pj, pr = zip(*[tube.tube_pose(bv, bj, q, data["parents"]) for q in data["poses"]])
        meshes.append(pm), joints.append(pj), rots.append(pr), rests.append(bv)
    common = dict(shape_meshes=data["shape_meshes"], shape_joints=data["shape_joints"],
                  pose_rotations=np.concatenate(rots), pose_joints=np.concatenate(joints),
                  pose_bodies=np.stack(rests), n_components=4,
                  pose_body_index=np.concatenate([np.full(k, -1)] + [np.full(k, i) for i in range(len(bodies))]))
    pooled = ScapeModel.from_arrays(learn.learn_arrays(*args, np.concatenate(meshes), **common))
    shaped = ScapeModel.from_arrays(learn.learn_arrays(*args, np.concatenate(meshes), pose_model="structured",
                                                       **common))
    assert shaped.pose_model == "structured" and shaped.n_pose_shape_terms == 4  # default: all components
    assert pooled.pose_model == "linear" and pooled.n_pose_shape_terms == 0
    assert shaped.metadata["pose_shape_terms"] == 4 and "pose_shape_terms" not in pooled.metadata
    hv, hj = tube.tube_shape(data["template"], data["joints"], (1.0, 1.2, 1.1, 1.25))  # unseen
    qs = np.random.default_rng(2).uniform(-0.9, 0.9, (6, 9))
    err = {}
    for name, m in (("pooled", pooled), ("shaped", shaped)):
        b = project_shapes(m, hv[None])[0]
        err[name] = np.mean([np.linalg.norm(m.mesh(b, q, np.zeros(3)) - tube.tube_pose(hv, hj, q, data["parents"])[0],
                                            axis=1).mean() for q in qs])
    assert err["shaped"] < 0.3 * err["pooled"], err  # measured 0.53 -> 0.02 mm
    bb = np.repeat(project_shapes(shaped, hv[None]), 2, axis=0)
    rot, _ = shaped.kinematics.forward_kinematics(qs[:2], shaped.rest_joints(bb)[:, : shaped.n_parts])
    fast = shaped._mesh_from_rotations(bb, rot)
    ref = shaped._mesh_from_rotations_reference(bb, rot)
    np.testing.assert_allclose(fast - fast[:, :1], ref - ref[:, :1], atol=1e-5)
    with pytest.raises(ValueError, match="pose_shape_terms needs"):
        learn.learn_arrays(*args, np.concatenate(meshes), pose_shape_terms=2, **common)  # linear


def test_structured_pose_offsets_of_the_template_alone(model, data):
    """With no other bodies the structured offsets depend on the pose only, reproduce held-out
    poses of the template at least as well as the paper's Q, and survive a save/load."""
    arr = learn.learn_arrays(
        data["template"], data["faces"], data["vertex_parts"], data["parents"], ["a", "b", "c"],
        data["pose_meshes"], data["shape_meshes"], data["shape_joints"],
        pose_rotations=data["pose_rotations"], pose_joints=data["pose_joints"], pose_model="structured",
    )
    m = ScapeModel.from_arrays(arr)
    assert m.n_pose_shape_terms == 0 and "pose_shape_scale" not in arr
    rng = np.random.default_rng(4)
    qs = rng.uniform(-0.9, 0.9, (6, 9))
    z = np.zeros(m.n_betas)
    err = [np.mean([np.linalg.norm(mm.mesh(z, q, np.zeros(3)) - tube.tube_pose(data["template"], data["joints"], q,
                                                                            data["parents"])[0], axis=1).mean()
                    for q in qs]) for mm in (m, model)]
    assert err[0] <= 1.05 * err[1], err  # measured 5.7 and 6.2 micrometres
    bad = dict(arr, pose_shape_scale=np.ones(2, np.float32))
    with pytest.raises(InputError, match="shape terms"):
        ScapeModel.from_arrays(bad)
