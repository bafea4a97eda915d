import json

import click
import numpy as np
import pytest
from click.testing import CliRunner

from scapecap.cli import Group
from scapecap.io.calibration import write_calibration
from scapecap.io.files import write_image, write_yaml
from scapecap.track.cli import command
from scapecap.track.model import CylinderBody
from scapecap.track.synthetic import render_masks, ring_cameras, walking_states

FAST = ["--particles", "20", "--layers", "2", "--seed", "1"]


@click.group(cls=Group)
def cli():
    pass


cli.add_command(command)


@pytest.fixture(scope="module")
def rendered():
    body = CylinderBody.default()
    cams = ring_cameras(3, (120, 90))
    truth = walking_states(body, 2)
    return cams, render_masks(body, cams, truth)


def make_take(root, rendered, drop=(), rgb=True):
    cams, masks = rendered
    write_calibration(root / "calibration.yaml", cams)
    for k in range(masks.shape[0]):
        for c, cam in enumerate(cams):
            if rgb:  # a grey subject on a darker, textured background
                img = np.random.default_rng(k * 10 + c).integers(20, 60, (90, 120, 3)).astype(np.uint8)
                img[masks[k, c]] = (150, 160, 170)
                write_image(root / "frames" / cam.name / f"{k:06d}.png", img)
            if (k, cam.name) in drop:
                continue
            write_image(root / "masks" / cam.name / f"{k:06d}.png", (masks[k, c] * 255).astype(np.uint8))
    return root


def run(args):
    return CliRunner().invoke(cli, ["track-cylinders", *args])


def test_outputs_and_resume(tmp_path, rendered):
    take = make_take(tmp_path / "take", rendered, rgb=False)  # a take of masks only
    r = run([str(take), *FAST])
    assert r.exit_code == 0, r.output
    assert "2 of 2 frames tracked" in r.output
    assert "frame 000000: initializing from the visual hull" in r.output  # the bar says what takes long
    assert "frame 000001: initializing" not in r.output and "lost track" not in r.output
    doc = json.loads((take / "track" / "cylinders.json").read_text())
    assert doc["format_version"] == 1 and doc["cameras"] == ["cam0", "cam1", "cam2"]
    f0 = doc["frames"][0]
    assert f0["frame"] == "000000" and len(f0["pose"]) == 35 and len(f0["translation"]) == 3
    assert set(f0["joints"]) == {"pelvis", "neck", "head", "l_shoulder", "r_shoulder", "l_elbow", "r_elbow",
                                 "l_wrist", "r_wrist", "l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle"}
    assert 0 < f0["precision"] <= 1 and 0 < f0["recall"] <= 1 and f0["initialized"]
    assert (take / "track" / "overlays" / "000001.jpg").is_file()
    assert (take / "track" / "contact_sheet.jpg").is_file()
    # resumed run keeps the frames; --force re-tracks them identically (same seed)
    r2 = run([str(take), *FAST])
    assert r2.exit_code == 0 and json.loads((take / "track" / "cylinders.json").read_text())["frames"] == doc["frames"]
    r3 = run([str(take), *FAST, "--force", "--no-overlays", "-o", str(tmp_path / "again")])
    assert r3.exit_code == 0
    again = json.loads((tmp_path / "again" / "cylinders.json").read_text())
    np.testing.assert_allclose(again["frames"][1]["pose"], doc["frames"][1]["pose"], atol=1e-9)


def test_missing_and_empty_masks_are_named(tmp_path, rendered):
    take = make_take(tmp_path / "take", rendered, drop={(1, "cam2")})
    write_image(take / "masks" / "cam1" / "000000.png", np.zeros((90, 120), np.uint8))
    r = run([str(take), *FAST, "--no-overlays"])
    assert r.exit_code == 0, r.output
    assert "warning: frame 000001: camera cam2: mask missing" in r.stderr
    assert "warning: frame 000000: camera cam1: empty mask" in r.stderr
    assert "tracking with 2 of 3 views" in r.stderr
    doc = json.loads((take / "track" / "cylinders.json").read_text())
    assert doc["frames"][1]["views"] == ["cam0", "cam1"]


def test_bad_input_messages(tmp_path, rendered):
    take = make_take(tmp_path / "take", rendered)
    nomasks = make_take(tmp_path / "nomasks", rendered)
    import shutil

    shutil.rmtree(nomasks / "masks")
    r = run([str(nomasks), *FAST])
    assert r.exit_code == 2 and "no masks for any camera" in r.stderr and "subtract-background" in r.stderr
    bad = tmp_path / "pose.yaml"
    write_yaml(bad, {"pose": [0.0, 1.0]})
    r = run([str(take), *FAST, "--init", str(bad)])
    assert r.exit_code == 2 and "pose.yaml" in r.stderr and "expected 35" in r.stderr
    write_yaml(bad, {"pose": {"l_knee_bend": 1.0}})
    r = run([str(take), *FAST, "--init", str(bad)])
    assert r.exit_code == 2 and "unknown pose angle 'l_knee_bend'" in r.stderr
    r = run([str(take), *FAST, "--cameras", "cam0,cam9"])
    assert r.exit_code == 2 and "cam9" in r.stderr


def test_init_pose_file(tmp_path, rendered):
    take = make_take(tmp_path / "take", rendered)
    good = tmp_path / "start.yaml"
    write_yaml(good, {"pose": {"root_twist": 90.0}, "units": "deg"})
    r = run([str(take), *FAST, "--init", str(good), "--frames", "0", "--no-overlays"])
    assert r.exit_code == 0, r.output
    doc = json.loads((take / "track" / "cylinders.json").read_text())
    assert len(doc["frames"]) == 1 and doc["frames"][0]["initialized"]


def test_quality_against_truth(tmp_path, rendered):
    from scapecap.track.quality import evaluate_take

    take = make_take(tmp_path / "take", rendered, rgb=False)
    assert run([str(take), *FAST, "--no-overlays"]).exit_code == 0
    doc = json.loads((take / "track" / "cylinders.json").read_text())
    truth = {"frames": [{"frame": f["frame"], "joints": {k: [v[0] + 0.01, v[1], v[2]] for k, v in f["joints"].items()}}
                        for f in doc["frames"]]}
    (take / "truth").mkdir()
    (take / "truth" / "subject.json").write_text(json.dumps(truth))
    q = evaluate_take(take)
    assert q["evaluated"] == 2 and abs(q["mean_mm"] - 10.0) < 1e-6 and q["lost"] == 0
    assert set(q["per_joint_mm"]) == set(doc["joint_names"])


def test_a_floor_away_from_zero_is_tracked_there(tmp_path, rendered):
    """A calibration whose floor is at z = -0.9 (its origin higher): the tracker finds the floor,
    says so, tracks as on a floor at 0, and writes positions in the calibration's world (before,
    the joints were 20-22 cm off the truth's on average); a resumed run keeps the floor it found."""
    from scapecap.geometry.world import transform_cameras

    cams, masks = rendered
    body = CylinderBody.default()
    truth = [body.joints(s) for s in walking_states(body, 2)]  # the fixture's, (15, 3) each

    def joint_errors(doc, dz):  # per frame, the mean distance to the truth's joints moved by dz
        return [np.mean([np.linalg.norm(np.subtract(f["joints"][n], t[i] + [0.0, 0.0, dz]))
                         for i, n in enumerate(doc["joint_names"])]) for f, t in zip(doc["frames"], truth)]

    base = make_take(tmp_path / "base", rendered, rgb=False)
    assert run([str(base), *FAST, "--no-overlays"]).exit_code == 0
    ref = json.loads((base / "track" / "cylinders.json").read_text())
    assert ref["floor_z"] == 0.0 and max(joint_errors(ref, 0.0)) < 0.08
    low = make_take(tmp_path / "low", rendered, rgb=False)
    write_calibration(low / "calibration.yaml", transform_cameras(cams, np.eye(3), (0.0, 0.0, -0.9)))
    r = run([str(low), *FAST, "--no-overlays", "--frames", "0"])
    assert r.exit_code == 0, r.output
    assert "the floor is at z = -0.9" in r.stderr and "convert-calibration" in r.stderr
    r = run([str(low), *FAST, "--no-overlays"])  # resumes at frame 1
    assert r.exit_code == 0, r.output
    doc = json.loads((low / "track" / "cylinders.json").read_text())
    assert abs(doc["floor_z"] + 0.9) < 0.06
    assert max(joint_errors(doc, -0.9)) < 0.08
    again = tmp_path / "again"
    assert run([str(low), *FAST, "--no-overlays", "--force", "-o", str(again)]).exit_code == 0
    whole = json.loads((again / "cylinders.json").read_text())  # uninterrupted: the same track
    assert whole["floor_z"] == doc["floor_z"]
    np.testing.assert_allclose(whole["frames"][1]["translation"], doc["frames"][1]["translation"], atol=1e-9)
    np.testing.assert_allclose(whole["frames"][1]["pose"], doc["frames"][1]["pose"], atol=1e-9)
