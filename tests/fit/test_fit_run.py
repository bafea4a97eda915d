import json
import os

import numpy as np
import pytest
from click.testing import CliRunner

from fit_toy_take import make_toy_take
from scapecap.fit.cli import command
from scapecap.fit import run as fit_run

ARGS = ["--model", "toy", "--evaluations", "100", "--particles", "20"]


def invoke(*args):
    return CliRunner().invoke(command, [str(a) for a in args] + ARGS)


def test_fit_outputs_skip_force(toy_take):
    r = invoke(toy_take)
    assert r.exit_code == 0, r.output
    out = toy_take / "out"
    for f in ("000000", "000001"):
        rec = json.loads((out / "fit" / f"{f}.json").read_text())
        assert rec["format_version"] == 1 and rec["frame"] == f
        assert (out / "fit" / f"{f}.ply").stat().st_size > 1000
        assert (out / "overlays" / f"{f}.jpg").is_file()
    assert (out / "convergence.png").is_file()
    summ = json.loads((out / "summary.json").read_text())
    assert len(summ["frames"]) == 2 and summ["mean"]["cylinder_recall"] == pytest.approx(0.7)
    assert "Cylinder Model" in r.output and "SCAPE Model" in r.output
    assert not list(out.rglob("*.tmp"))
    mtime = (out / "fit" / "000000.json").stat().st_mtime_ns
    r2 = invoke(toy_take)
    assert r2.exit_code == 0 and "skipped 2" in r2.output
    assert (out / "fit" / "000000.json").stat().st_mtime_ns == mtime
    r3 = invoke(toy_take, "--force", "--frames", "0")
    assert r3.exit_code == 0
    assert (out / "fit" / "000000.json").stat().st_mtime_ns != mtime


def test_on_todo_counts_the_frames_left_to_fit(toy_take):
    """The CLI's progress bar total: frames to fit, without those already fitted."""
    from scapecap.fit.frame import FitConfig

    config = FitConfig(evaluations=100, particles=20)
    seen = []
    fit_run.fit_take(toy_take, config=config, model_path="toy", frames="0", on_todo=seen.append)
    fit_run.fit_take(toy_take, config=config, model_path="toy", on_todo=seen.append)
    fit_run.fit_take(toy_take, config=config, model_path="toy", on_todo=seen.append)
    fit_run.fit_take(toy_take, config=config, model_path="toy", force=True, frames="1", on_todo=seen.append)
    assert seen == [1, 1, 0, 1]


def test_failed_frame_reported_others_go_on(tmp_path):
    take = make_toy_take(tmp_path / "t", n_frames=3, empty=("000001",))
    r = invoke(take)
    assert r.exit_code == 1
    assert "000001" in r.output and "every mask is empty" in r.output
    assert (take / "out" / "fit" / "000000.json").is_file() and (take / "out" / "fit" / "000002.json").is_file()
    assert not (take / "out" / "fit" / "000001.json").exists()
    summ = json.loads((take / "out" / "summary.json").read_text())
    assert "000001" in summ["failed"]


def test_a_frame_missing_one_mask_is_fitted_on_the_other_views_and_says_so(tmp_path):
    from scapecap.io.calibration import read_calibration
    from scapecap.io.files import write_image

    take = make_toy_take(tmp_path / "t", n_frames=2)
    cams = read_calibration(take / "calibration.yaml")
    for c in cams:  # the frames name the take's frames (a take of masks alone needs them all)
        for f in ("000000", "000001"):
            write_image(take / "frames" / c.name / f"{f}.png", np.zeros((c.height, c.width, 3), np.uint8))
    cam = cams[1].name
    (take / "masks" / cam / "000001.png").unlink()
    r = invoke(take)
    assert r.exit_code == 0, r.output
    assert f"frame 000001: warning: no mask for {cam}; fitted on 2 of 3 views" in r.output
    assert "000000: warning: no mask" not in r.output  # (the toy fit may still be named a poor fit)
    recs = [json.loads((take / "out" / "fit" / f"{f}.json").read_text()) for f in ("000000", "000001")]
    assert "missing_masks" not in recs[0] and recs[1]["missing_masks"] == [cam]


def test_an_empty_mask_in_one_view_is_left_out_and_said(tmp_path):
    """A failed segmentation (one camera's mask empty) must not pull the body out of that view."""
    from scapecap.io.calibration import read_calibration
    from scapecap.io.files import read_mask, write_image

    take = make_toy_take(tmp_path / "t", n_frames=2)
    cam = read_calibration(take / "calibration.yaml")[0].name
    path = take / "masks" / cam / "000001.png"
    write_image(path, np.zeros(read_mask(path).shape, np.uint8))
    r = invoke(take)
    assert r.exit_code == 0, r.output
    assert f"frame 000001: warning: empty mask for {cam} (no subject found there); fitted on 2 of 3 views" in r.output
    recs = [json.loads((take / "out" / "fit" / f"{f}.json").read_text()) for f in ("000000", "000001")]
    assert "empty_masks" not in recs[0] and recs[1]["empty_masks"] == [cam] and "missing_masks" not in recs[1]
    assert recs[1]["precision"] > 0.9 and recs[1]["recall"] > 0.9, recs[1]  # on the views with a subject


def test_missing_track_is_an_input_error(tmp_path):
    take = make_toy_take(tmp_path / "t", n_frames=1)
    (take / "track" / "cylinders.json").unlink()
    r = invoke(take)
    assert r.exit_code != 0 and "track-cylinders" in str(r.exception) + r.output


def test_interrupt_leaves_no_partial_json(toy_take, monkeypatch):
    def boom(path, img):
        raise KeyboardInterrupt

    monkeypatch.setattr(fit_run, "write_image", boom)
    with pytest.raises(KeyboardInterrupt):
        fit_run.fit_take(toy_take, config=fit_run.FitConfig(evaluations=60, particles=10), model_path="toy",
                         frames="0")
    assert not (toy_take / "out" / "fit" / "000000.json").exists()
    assert not list((toy_take / "out").rglob("*.tmp"))


def test_same_seed_same_result_and_jobs(tmp_path):
    take = make_toy_take(tmp_path / "t", n_frames=2)
    cfg = fit_run.FitConfig(evaluations=80, particles=16)
    a = fit_run.fit_take(take, tmp_path / "a", config=cfg, model_path="toy", seed=4)
    b = fit_run.fit_take(take, tmp_path / "b", config=cfg, model_path="toy", seed=4, jobs=2)
    for f in ("000000", "000001"):
        assert a.records[f]["pose"] == b.records[f]["pose"]
        assert a.records[f]["cost"] == b.records[f]["cost"]


def test_shared_shape(tmp_path):
    take = make_toy_take(tmp_path / "t", n_frames=2)
    cfg = fit_run.FitConfig(evaluations=80, particles=16)
    res = fit_run.fit_take(take, config=cfg, model_path="toy", shared=True)
    b0, b1 = res.records["000000"]["betas"], res.records["000001"]["betas"]
    assert b0 == b1 == res.summary["shared_beta"]


def test_same_seed_same_result_in_separate_processes(tmp_path):
    """Fresh interpreters (as two `scapecap fit` runs are) give the same bits for the same seed."""
    import subprocess
    import sys
    from pathlib import Path

    take = make_toy_take(tmp_path / "t", n_frames=1, size_wh=(240, 180))
    root = Path(__file__).resolve().parents[2]
    code = "from scapecap.fit.cli import command; command()"
    recs = []
    for out, threads in (("a", None), ("b", "2"), ("c", "1")):  # a studio's OMP_NUM_THREADS does not matter
        env = {k: v for k, v in os.environ.items()
               if k not in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
        if threads:
            env["OMP_NUM_THREADS"] = threads
        subprocess.run([sys.executable, "-c", code, str(take), "-o", str(tmp_path / out), "--seed", "3", *ARGS],
                       check=True, cwd=root, capture_output=True, env=env)
        recs.append(json.loads((tmp_path / out / "fit" / "000000.json").read_text()))
    for r in recs[1:]:
        assert r["pose"] == recs[0]["pose"] and r["betas"] == recs[0]["betas"]
        assert r["cost"] == recs[0]["cost"] and r["history"] == recs[0]["history"]


def test_the_fit_command_pins_the_blas_threads_before_numpy_loads():
    """The same seed gave different fits with 1 and 2 BLAS threads (see ``scapecap.fit.cli``)."""
    import subprocess
    import sys

    code = ("import os, sys; import scapecap.fit.cli; "
            "print(os.environ['OMP_NUM_THREADS'], os.environ['OPENBLAS_NUM_THREADS'], 'numpy' in sys.modules)")
    env = dict(os.environ, OMP_NUM_THREADS="4", OPENBLAS_NUM_THREADS="4")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, env=env).stdout
    assert out.split() == ["1", "1", "True"]
    numpy_first = subprocess.run([sys.executable, "-c", "import scapecap.cli, sys; print('numpy' in sys.modules)"],
                                 check=True, capture_output=True, text=True).stdout
    assert numpy_first.strip() == "False"  # the CLI group loads numpy only with the stage's module


def test_search_scale_caps_the_search_width(tmp_path):
    from scapecap.fit.frame import FitConfig, search_scale
    from scapecap.geometry.camera import Camera

    def cam(w, h):
        return Camera(name="c", size_wh=(w, h), K=np.array([[w, 0, w / 2], [0, w, h / 2], [0, 0, 1.0]]))

    assert search_scale([cam(640, 480), cam(800, 600)], 800) == (1.0, 1.0)
    assert search_scale([cam(1280, 720), cam(640, 480)], 800) == pytest.approx((0.625, 1.0))  # each on its own
    assert search_scale([cam(1920, 1080)], 0) == (1.0,)
    # a fitter on cameras wider than max_width searches scaled down and scores at full resolution
    take = make_toy_take(tmp_path / "t")
    fitter = fit_run.FrameFitter(take, None, None, "toy")
    masks = fitter.take.read_masks("000000", None)
    width = max(c.width for c in fitter.take.cameras)
    liks = fitter.likelihoods(masks, FitConfig(max_width=width // 2, coarse_scale=0.5))
    assert [lk.renderer.scales for lk in liks] == [(0.25,) * 3, (0.5,) * 3, (1.0,) * 3]


def test_full_finish_polishes_on_the_full_mesh_at_its_own_budget(tmp_path):
    take = make_toy_take(tmp_path / "t", n_frames=1)
    r = invoke(take, "-o", tmp_path / "o", "--full-finish", "--contour", "4")
    assert r.exit_code == 0, r.output
    rec = json.loads((tmp_path / "o" / "fit" / "000000.json").read_text())
    last = sum(x["evaluations"] for x in rec["rounds"])
    assert {h[2] for h in rec["history"] if h[0] > last} == {2}
    assert rec["polish"]["evaluations"] <= 0.3 * 100 + 12
    r = invoke(take, "-o", tmp_path / "p", "--contour", "4")
    rec = json.loads((tmp_path / "p" / "fit" / "000000.json").read_text())
    last = sum(x["evaluations"] for x in rec["rounds"])
    assert 1 in {h[2] for h in rec["history"] if h[0] > last} and rec["polish"]["evaluations"] > 0.3 * 100 + 12


def test_a_frame_that_fits_its_silhouettes_poorly_is_pointed_out(tmp_path, monkeypatch):
    """A blob as large as the subject in one view's mask of frame 1 (a segmentation failure no
    body can explain): that frame's precision and recall fall far below the others' and the CLI
    names it, its overlay and the refit; the other frame is not named. (The toy fit's budget
    leaves even a good frame near 93 % precision: the floor is lowered to 80 % here.)"""
    from scapecap.fit.run import poor_fits
    from scapecap.io.calibration import read_calibration
    from scapecap.io.files import read_mask, write_image

    take = make_toy_take(tmp_path / "t", n_frames=2)
    cam = read_calibration(take / "calibration.yaml")[0].name
    path = take / "masks" / cam / "000001.png"
    m = read_mask(path).astype(bool)
    ys, xs = np.nonzero(m)
    h, w = ys.max() - ys.min() + 1, xs.max() - xs.min() + 1
    blob = np.zeros_like(m)
    x0 = 0 if xs.min() > m.shape[1] - xs.max() else m.shape[1] - w  # on the far side of the image
    blob[ys.min():ys.min() + h, x0:x0 + w] = True
    write_image(path, ((m | blob) * 255).astype(np.uint8))
    monkeypatch.setattr(fit_run, "POOR_FIT", 0.8)
    r = invoke(take, "--seed", "3")
    assert r.exit_code == 0, r.output
    recs = {f: json.loads((take / "out" / "fit" / f"{f}.json").read_text()) for f in ("000000", "000001")}
    assert [f for f, _, _ in poor_fits(recs)] == ["000001"], {f: (x["precision"], x["recall"]) for f, x in recs.items()}
    line = next(x for x in r.output.splitlines() if x.startswith("frame 000001: warning: the model matches"))
    assert str(take / "out" / "overlays" / "000001.jpg") in line and "--frames 000001 --seed 4 --force" in line
    assert "frame 000000: warning" not in r.output
    assert poor_fits({"a": {"precision": 0.96, "recall": 0.949}, "b": {"precision": 0.99, "recall": 0.99}, "c": {}},
                     floor=0.95) == [("a", 0.96, 0.949)]


def test_a_y_up_take_is_fitted_turned_and_written_back(tmp_path):
    """The toy take with its calibration written +Y up: the fit works in it turned to +Z up (the
    toy take's own world here), so pose and translation are those of the +Z-up take, while the
    .ply mesh and the joints are in the +Y-up world, and ``world_turn`` says so."""
    import trimesh

    from scapecap.geometry.world import transform_cameras
    from scapecap.io.calibration import read_calibration, write_calibration

    y_up = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])  # x' = x, y' = z, z' = -y
    plain = make_toy_take(tmp_path / "z", n_frames=1)
    turned = make_toy_take(tmp_path / "y", n_frames=1)
    write_calibration(turned / "calibration.yaml",
                      transform_cameras(read_calibration(plain / "calibration.yaml"), y_up, np.zeros(3)))
    from scapecap.errors import InputWarning

    assert invoke(plain).exit_code == 0
    with pytest.warns(InputWarning, match="not \\+Z up"):
        r = invoke(turned)
    assert r.exit_code == 0, r.output
    a = json.loads((plain / "out" / "fit" / "000000.json").read_text())
    b = json.loads((turned / "out" / "fit" / "000000.json").read_text())
    np.testing.assert_allclose(b["pose"], a["pose"], atol=1e-6)
    np.testing.assert_allclose(b["translation"], a["translation"], atol=1e-6)
    np.testing.assert_allclose(np.asarray(b["world_turn"]) @ y_up, np.eye(3), atol=1e-9)
    assert "world_turn" not in a
    for n, p in a["joints"].items():
        np.testing.assert_allclose(b["joints"][n], y_up @ p, atol=1e-6, err_msg=n)
    va = trimesh.load(str(plain / "out" / "fit" / "000000.ply"), process=False).vertices
    vb = trimesh.load(str(turned / "out" / "fit" / "000000.ply"), process=False).vertices
    np.testing.assert_allclose(vb, va @ y_up.T, atol=1e-5)
    assert json.loads((turned / "out" / "summary.json").read_text())["world_turn"] == b["world_turn"]
