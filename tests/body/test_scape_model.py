"""The shipped default SCAPE model (skipped when scapecap/data/scape_default.npz is missing)."""


import numpy as np
import pytest

from scapecap.body.model import DEFAULT_PATH, FORMAT_VERSION, ScapeModel

pytestmark = pytest.mark.skipif(not DEFAULT_PATH.is_file(), reason="default model not built (make model)")


@pytest.fixture(scope="module")
def model():
    return ScapeModel.load()


def _assets():
    from scapecap.body import assets

    if not assets.assets_available():
        pytest.skip("MakeHuman assets not available")


def test_contents(model):
    assert model.faces.shape == (26756, 3)
    assert model.template.shape == (13380, 3)
    assert model.part_labels.shape == (13380,) and set(np.unique(model.part_labels)) == set(range(15))
    assert model.n_dof == 35 and model.pose_limits.shape == (35, 2)
    assert model.beta_std.shape == (model.n_betas,) and np.all(model.beta_std > 0)
    md = model.metadata
    assert md["format_version"] == FORMAT_VERSION and md["variance_kept"] >= 0.95
    assert np.all(np.diff(md["variance_explained"]) >= -1e-12)
    lo = model.lowres
    assert lo is not None and 2000 <= lo.n_faces <= 4000 and lo.n_betas == model.n_betas


def test_joint_names_and_shapes(model):
    j = model.joints(np.zeros(model.n_betas), np.zeros(model.n_dof), np.zeros(3))
    assert j.shape == (15, 3)
    assert model.joint_names[:3] == ["pelvis", "neck", "head"] and len(model.joint_names) == 15


def test_rest_mesh_and_joints_match_template(model):
    _assets()
    from scapecap.body import bodies, skeleton

    tv, tf = bodies.template()
    z = np.zeros(model.n_betas)
    assert np.linalg.norm(model.mesh(z, np.zeros(model.n_dof), np.zeros(3)) - tv, axis=1).max() < 1e-3
    _, named = skeleton.rest_joints(bodies.default_body())
    err = np.linalg.norm(model.joints(z, np.zeros(model.n_dof), np.zeros(3)) - named, axis=1)
    assert err.max() < 5e-3


def test_heldout_poses(model):
    _assets()
    from scapecap.body import scape_bench as bench, scape_data

    poses, meshes, _ = scape_data.heldout_poses(n=4)
    assert bench.heldout_pose_error(model, poses, meshes) < 5e-3


def test_heldout_bodies(model):
    _assets()
    from scapecap.body import scape_bench as bench, scape_data

    meshes, _ = scape_data.heldout_shapes(n=4)
    err, betas = bench.heldout_shape_error(model, meshes)
    assert err < 5e-3
    assert np.all(np.abs(betas / model.beta_std) < 6)


def test_heldout_bodies_in_heldout_poses(model):
    """The structured pose offsets pose unseen bodies close to their skinned truth (measured
    4.8 mm with the shipped model; 7.5 mm with the paper's Q learned on the template alone)."""
    _assets()
    from scapecap.body import scape_bench as bench, scape_data

    assert model.pose_model == "structured" and model.n_pose_shape_terms == model.n_betas
    rest, q, t, posed = scape_data.heldout_posed_bodies(n=6)
    assert bench.posed_body_error(model, rest, q, t, posed) < 6e-3


def test_translation_moves_mesh(model):
    rng = np.random.default_rng(0)
    b = rng.normal(size=model.n_betas) * model.beta_std
    q = rng.uniform(model.pose_limits[:, 0], model.pose_limits[:, 1]) * 0.3
    t = np.array([0.5, -1.0, 0.2])
    np.testing.assert_allclose(model.mesh(b, q, t), model.mesh(b, q, np.zeros(3)) + t, atol=1e-5)


def test_lowres_upsample(model):
    lo = model.lowres
    z = np.zeros(model.n_betas)
    q = np.zeros(model.n_dof)
    up = lo.upsample(lo.mesh(z, q, np.zeros(3)))
    assert np.linalg.norm(up - model.template, axis=1).mean() < 3e-3


def test_bad_input(model):
    with pytest.raises(ValueError, match=rf"\({model.n_betas},\)"):
        model.mesh(np.zeros(3), np.zeros(model.n_dof), np.zeros(3))
    with pytest.raises(ValueError, match=r"\(35,\)"):
        model.mesh(np.zeros(model.n_betas), np.zeros(37), np.zeros(3))
    with pytest.raises(ValueError, match="NaN"):
        model.tpose(np.full(model.n_betas, np.nan))


def test_joints_close_to_mesh_regressed_joints(model):
    rng = np.random.default_rng(1)
    b = model.beta_mean + rng.normal(size=model.n_betas) * model.beta_std * 0.5
    q = rng.uniform(model.pose_limits[:, 0], model.pose_limits[:, 1]) * 0.3
    t = np.array([0.1, 0.2, 0.0])
    js = model.joints(b, q, t)
    jm = model.regress_joints(model.mesh(b, q, t))
    assert js.shape == (15, 3)
    assert np.linalg.norm(js - jm, axis=1).mean() < 0.02


def test_joints_of_heldout_poses(model):
    _assets()
    from scapecap.body import trainset

    ms = trainset.heldout_pose_set(0, 2)
    z = np.zeros((len(ms), model.n_betas))
    err = np.linalg.norm(model.joints_batch(z, ms.poses, ms.translations) - ms.joints, axis=2)
    assert err.mean() < 1e-3


def test_lowres_shares_shape_coordinates(model):
    lo = model.lowres
    b = model.beta_mean + 2 * model.beta_std * np.random.default_rng(2).standard_normal(model.n_betas)
    q = np.random.default_rng(3).uniform(model.pose_limits[:, 0], model.pose_limits[:, 1]) * 0.3
    t = np.array([0.2, 0.0, 0.1])
    d = np.linalg.norm(lo.mesh(b, q, t) - model.mesh(b, q, t)[lo.vertex_map], axis=1)
    assert d.mean() < 5e-3
