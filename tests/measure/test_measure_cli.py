import csv
import json

import numpy as np
import pytest
from click.testing import CliRunner

from scapecap.io.files import write_json
from scapecap.measure.cli import command


def write_fits(out, betas):
    for k, b in enumerate(betas):
        write_json(out / "fit" / f"{k:06d}.json", {"format_version": 1, "frame": f"{k:06d}", "betas": list(b),
                                                    "pose": [0.0] * 7, "translation": [0, 0, 0]})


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
    assert (out / "tpose.ply").is_file() and (out / "shape_deviation.ply").is_file()
    assert doc["shape_deviation_mm"]["mean"] > 0
    assert "Height (mm)" in r.output


def test_measure_without_fits_is_an_input_error(tmp_path):
    r = CliRunner().invoke(command, [str(tmp_path), "--model", "toy"])
    assert r.exit_code != 0 and "no fitted frames" in str(r.exception)
