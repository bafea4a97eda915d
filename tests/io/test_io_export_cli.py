import csv
import json

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner

from scapecap.body import skeleton
from scapecap.fit.toy import ToyModel
from scapecap.io.export_cli import command, export, skeleton_motion
from scapecap.io.exporters import parse_glb
from scapecap.io.files import write_json


def write_fits(out, n=3):
    rng = np.random.default_rng(0)
    for k in range(n):
        write_json(out / "fit" / f"{k:06d}.json", {
            "format_version": 1, "frame": f"{k:06d}", "betas": rng.normal(0, 0.5, 2).tolist(),
            "pose": rng.normal(0, 0.2, 7).tolist(), "translation": [0.1 * k, 0, 0],
            "pose_names": list(ToyModel().dof_names)})


def test_obj_ply_glb_csv_round_trips(tmp_path):
    out = tmp_path / "out"
    write_fits(out)
    model = ToyModel()
    r = CliRunner().invoke(command, [str(out), "--format", "obj", "--format", "ply", "--format", "glb",
                                     "--format", "csv", "--model", "toy"])
    assert r.exit_code == 0, r.output
    exp = out / "export"
    rec = json.loads((out / "fit" / "000001.json").read_text())
    want = model.mesh(np.array(rec["betas"]), np.array(rec["pose"]), np.array(rec["translation"]))
    for ext in ("obj", "ply"):
        m = trimesh.load(str(exp / f"000001.{ext}"), process=False, force="mesh")
        np.testing.assert_allclose(np.asarray(m.vertices), want, atol=1e-5)
        assert len(m.faces) == len(model.faces)
    gltf, binary = parse_glb((exp / "sequence.glb").read_bytes())
    assert gltf["asset"]["version"] == "2.0" and len(binary) > 0
    rows = list(csv.DictReader((exp / "poses.csv").open()))
    assert [r_["frame"] for r_ in rows] == ["000000", "000001", "000002"]
    assert float(rows[1]["tx"]) == pytest.approx(0.1)
    assert float(rows[2]["root_twist"]) == pytest.approx(json.loads((out / "fit" / "000002.json").read_text())["pose"][0])


def test_obj_of_a_turned_world_is_in_the_calibrations_axes(tmp_path):
    """A fit made in a +Y-up calibration's world turned to +Z up (``world_turn``): the OBJ mesh is
    turned back to the calibration's axes, as fit's own .ply."""
    out = tmp_path / "out"
    write_fits(out, 1)
    turn = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # +Y up -> +Z up
    rec = json.loads((out / "fit" / "000000.json").read_text())
    write_json(out / "fit" / "000000.json", {**rec, "world_turn": turn.tolist()})
    assert export(out, "obj", model=ToyModel())
    model = ToyModel()
    want = model.mesh(np.array(rec["betas"]), np.array(rec["pose"]), np.array(rec["translation"]))
    m = trimesh.load(str(out / "export" / "000000.obj"), process=False, force="mesh")
    np.testing.assert_allclose(np.asarray(m.vertices), want @ turn, atol=1e-5)  # turn.T @ v per vertex


class FakeSkeletonModel:
    n_betas = 2

    def rest_joints(self, betas):
        from scapecap.body.skeleton import N_PARTS

        base = np.linspace([0, 0, 0.9], [0.2, 0.1, 1.6], N_PARTS)
        return np.repeat(base[None], len(betas), axis=0)


def test_skeleton_motion_for_bvh():
    rng = np.random.default_rng(1)
    recs = {f"{k}": {"betas": [0, 0], "pose": rng.normal(0, 0.1, skeleton.N_POSE).tolist(),
                     "translation": [0.01 * k, 0, 0]} for k in range(4)}
    m = skeleton_motion(FakeSkeletonModel(), recs)
    assert m["rotations"].shape == (4, skeleton.N_PARTS, 3, 3)
    np.testing.assert_allclose(m["root_positions"][2], [0.02, 0, 0.9])
    # forward kinematics of the BVH data equals the skeleton's
    rest = FakeSkeletonModel().rest_joints(np.zeros((1, 2)))[0]
    pose = np.array(recs["3"]["pose"])
    _, C = skeleton.forward_kinematics(pose, rest, np.array(recs["3"]["translation"]))
    G = [None] * skeleton.N_PARTS
    P = np.zeros((skeleton.N_PARTS, 3))
    for j, par in enumerate(m["parents"]):
        if par < 0:
            G[j], P[j] = m["rotations"][3, j], m["root_positions"][3]
        else:
            G[j] = G[par] @ m["rotations"][3, j]
            P[j] = P[par] + G[par] @ m["offsets"][j]
    np.testing.assert_allclose(P, C, atol=1e-9)
    from scapecap.io.exporters import bvh_text

    text = bvh_text(m["names"], m["parents"], m["offsets"], m["rotations"], m["root_positions"], fps=25)
    assert text.startswith("HIERARCHY") and "Frames: 4" in text


def test_export_without_fits_and_bad_format(tmp_path):
    from scapecap.errors import InputError

    with pytest.raises(InputError, match="no fitted frames"):
        export(tmp_path, "obj", model=ToyModel())
    with pytest.raises(InputError, match="--format"):
        export(tmp_path, "fbx", model=ToyModel())
