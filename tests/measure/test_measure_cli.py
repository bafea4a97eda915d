import csv
import json

import numpy as np
import pytest
from click.testing import CliRunner

from scapecap.io.files import write_json
from scapecap.measure.cli import command


def write_fits(out, betas, quality=None):
    for k, b in enumerate(betas):
        rec = {"format_version": 1, "frame": f"{k:06d}", "betas": list(b), "pose": [0.0] * 7, "translation": [0, 0, 0]}
        if quality is not None:
            rec.update(precision=quality[k], recall=quality[k] + 0.01)
        write_json(out / "fit" / f"{k:06d}.json", rec)


def test_measure_writes_json_csv_and_meshes(tmp_path):
    out = tmp_path / "out"
    write_fits(out, [[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0]])
    r = CliRunner().invoke(command, [str(out), "--model", "toy", "--density", "1000"])
    assert r.exit_code == 0, r.output
    doc = json.loads((out / "measurements.json").read_text())
    assert doc["format_version"] == 1 and len(doc["frames"]) == 3
    h = [f["height_m"] for f in doc["frames"]]
    assert h[1] > h[0] > h[2]  # beta0 scales the height by 4 % per unit
    assert h[1] / h[0] == pytest.approx(1.04, rel=2e-3)
    assert doc["summary"]["height_m"]["mean"] == pytest.approx(np.mean(h))
    f0 = doc["frames"][0]
    assert f0["mass_kg"] == pytest.approx(1000 * f0["volume_m3"])
    rows = list(csv.DictReader((out / "measurements.csv").open()))
    assert [r_["frame"] for r_ in rows] == ["000000", "000001", "000002", "mean", "std"]
    assert doc["summary_frames"] == 3 and doc["excluded"] == [] and rows[0]["in_summary"] == "True"
    assert (out / "tpose.ply").is_file() and (out / "shape_deviation.ply").is_file()
    assert doc["shape_deviation_mm"]["mean"] > 0
    assert "Height (mm)" in r.output


def test_measure_without_fits_is_an_input_error(tmp_path):
    r = CliRunner().invoke(command, [str(tmp_path), "--model", "toy"])
    assert r.exit_code != 0 and "no fitted frames" in str(r.exception)


def test_measure_leaves_poor_fits_out_of_the_summary(tmp_path):
    out = tmp_path / "out"
    write_fits(out, [[0.0, 0.0], [0.5, 0.0], [3.0, 0.0], [0.2, 0.0]], quality=[0.97, 0.96, 0.80, 0.975])
    r = CliRunner().invoke(command, [str(out), "--model", "toy"])
    assert r.exit_code == 0, r.output
    doc = json.loads((out / "measurements.json").read_text())
    h = [f["height_m"] for f in doc["frames"]]
    assert [f["in_summary"] for f in doc["frames"]] == [True, True, False, True]
    assert doc["frames"][2]["fit_quality"] == pytest.approx(0.80)
    assert doc["summary"]["height_m"]["mean"] == pytest.approx(np.mean([h[0], h[1], h[3]]))
    assert doc["summary_frames"] == 3 and doc["excluded"][0]["frame"] == "000002"
    assert "3 of 4 frames" in r.output and "left out of the summary: frame 000002: fit quality 0.800" in r.output
    rows = list(csv.DictReader((out / "measurements.csv").open()))
    assert rows[2]["in_summary"] == "False" and float(rows[4]["height_m"]) == pytest.approx(np.mean([h[0], h[1], h[3]]))
    # --all-frames summarizes every frame; with a margin of 0.2 the poor fit's height (+12 %) is an outlier
    r = CliRunner().invoke(command, [str(out), "--model", "toy", "--all-frames"])
    assert r.exit_code == 0, r.output
    doc = json.loads((out / "measurements.json").read_text())
    assert doc["summary"]["height_m"]["mean"] == pytest.approx(np.mean(h)) and doc["excluded"] == []
    r = CliRunner().invoke(command, [str(out), "--model", "toy", "--quality-margin", "0.2"])
    doc = json.loads((out / "measurements.json").read_text())
    assert r.exit_code == 0 and doc["excluded"][0]["reason"].startswith("height_m")
