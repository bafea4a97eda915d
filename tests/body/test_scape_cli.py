"""`scapecap learn` (click command) and registered-mesh reading."""

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner

from scapecap.body import cli, tube
from scapecap.errors import InputError


def _write(path, v, f):
    trimesh.Trimesh(v, f, process=False).export(str(path))


@pytest.fixture()
def folder(tmp_path):
    v, f, _, _, _ = tube.tube_template()
    (tmp_path / "pose").mkdir()
    (tmp_path / "shape").mkdir()
    _write(tmp_path / "template.ply", v, f)
    for i in range(2):
        _write(tmp_path / "pose" / f"{i}.ply", v + 0.001 * i, f)
        _write(tmp_path / "shape" / f"{i}.ply", v * (1 + 0.01 * i), f)
    return tmp_path


def test_read_registered_meshes(folder):
    tv, tf, pm, sm = cli.read_registered_meshes(folder, folder / "template.ply")
    assert pm.shape == (2,) + tv.shape and sm.shape == (2,) + tv.shape
    np.testing.assert_allclose(pm[1], tv + 0.001, atol=1e-6)


def test_vertex_count_mismatch_names_file(folder):
    v, f, _, _, _ = tube.tube_template(n_rings=30)
    _write(folder / "shape" / "bad.ply", v, f)
    with pytest.raises(InputError, match=r"bad\.ply.*vertices"):
        cli.read_registered_meshes(folder, folder / "template.ply")


def test_faces_mismatch_names_file(folder):
    v, f, _, _, _ = tube.tube_template()
    _write(folder / "pose" / "flipped.ply", v, f[:, ::-1])
    with pytest.raises(InputError, match=r"flipped\.ply.*faces"):
        cli.read_registered_meshes(folder, folder / "template.ply")


def test_cli_rejects_non_makehuman_template(folder, tmp_path):
    r = CliRunner().invoke(cli.command, ["--meshes", str(folder), "--template", str(folder / "template.ply"),
                                         "-o", str(tmp_path / "m.npz")])
    assert isinstance(r.exception, InputError) and "MakeHuman body topology" in str(r.exception)


def test_cli_needs_template(folder, tmp_path):
    r = CliRunner().invoke(cli.command, ["--meshes", str(folder), "-o", str(tmp_path / "m.npz")])
    assert isinstance(r.exception, InputError) and "--template" in str(r.exception)


@pytest.mark.slow
def test_cli_learns_small_model_from_assets(tmp_path):
    from scapecap.body import assets
    from scapecap.body.model import ScapeModel

    if not assets.assets_available():
        pytest.skip("MakeHuman assets not available")
    out = tmp_path / "m.npz"
    r = CliRunner().invoke(cli.command, ["--poses", "4", "--bodies", "6", "--lowres-faces", "2500", "-o", str(out)])
    assert r.exit_code == 0, r.output
    m = ScapeModel.load(out)
    assert m.n_faces == 26756 and m.lowres is not None


@pytest.mark.slow
def test_cli_learns_from_registered_makehuman_meshes(tmp_path):
    from scapecap.body import assets, bodies, trainset
    from scapecap.body.model import ScapeModel

    if not assets.assets_available():
        pytest.skip("MakeHuman assets not available")
    tv, tf = bodies.template()
    (tmp_path / "pose").mkdir()
    (tmp_path / "shape").mkdir()
    _write(tmp_path / "template.obj", tv, tf)
    ps = trainset.pose_set(n_random=0)
    for i in range(0, len(ps), 8):
        _write(tmp_path / "pose" / f"{i:03d}.ply", ps.vertices[i], tf)
    for i, v in enumerate(trainset.shape_set(n=4).vertices):
        _write(tmp_path / "shape" / f"{i:03d}.obj", v, tf)
    out = tmp_path / "m.npz"
    r = CliRunner().invoke(cli.command, ["--meshes", str(tmp_path), "--template", str(tmp_path / "template.obj"),
                                         "--lowres-faces", "0", "-o", str(out)])
    assert r.exit_code == 0, r.output
    m = ScapeModel.load(out)
    assert m.metadata["pose_rotations"] == "procrustes"
    np.testing.assert_allclose(m.tpose(np.zeros(m.n_betas)), tv, atol=1e-3)


def test_cli_components_or_variance_not_both(tmp_path):
    r = CliRunner().invoke(cli.command, ["--components", "10", "--variance", "0.9", "-o", str(tmp_path / "m.npz")])
    assert isinstance(r.exception, InputError) and "give one of them" in str(r.exception)
    assert not (tmp_path / "m.npz").exists()
