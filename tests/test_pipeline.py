"""End to end through the CLI on a small synthesized take: every stage, chained through its files.

The default suite runs it at 320x240 with small budgets; the full-size run on the shipped example
(``make demo``) is the slow test below.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from scapecap.body.assets import assets_available
from scapecap.cli import main

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "scapecap" / "data" / "scape_default.npz"

pytestmark = pytest.mark.skipif(not (assets_available() and MODEL.is_file()),
                                reason="needs the MakeHuman asset wheel (make assets) and the embedded model")


def _cli(*args):
    result = CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return result.output


def test_every_stage_chained_on_a_small_take(tmp_path):
    take = tmp_path / "take"
    _cli("synth", take, "--cameras", 4, "--frames", 2, "--motion", "walk", "--seed", 3, "--boards", 0, "--size", "320x240")
    _cli("subtract-background", take, "--jobs", 1)
    assert len(list((take / "masks").glob("*/*.png"))) == 8
    _cli("track-cylinders", take, "--particles", 40, "--layers", 4, "--seed", 0)
    track = json.loads((take / "track" / "cylinders.json").read_text())
    assert len(track["frames"]) == 2
    _cli("fit", take, "--views", 4, "--evaluations", 200, "--seed", 0)
    fits = sorted((take / "out" / "fit").glob("*.json"))
    assert [p.stem for p in fits] == ["000000", "000001"]
    rec = json.loads(fits[0].read_text())
    assert rec["precision"] > 0.7 and rec["recall"] > 0.7
    assert set(rec["joints"]) >= {"pelvis", "head", "l_wrist", "r_ankle"}
    _cli("measure", take / "out", "--tpose")
    m = json.loads((take / "out" / "measurements.json").read_text())
    truth = json.loads((take / "truth" / "subject.json").read_text())
    assert abs(m["summary"]["height_m"]["mean"] - truth["height_m"]) < 0.15
    for fmt in ("obj", "ply", "glb", "bvh", "csv"):
        _cli("export", take / "out", "--format", fmt)
    exported = {p.suffix for p in (take / "out" / "export").iterdir()}
    assert exported >= {".obj", ".ply", ".glb", ".bvh", ".csv"}
    # a second run keeps what is done
    _cli("fit", take, "--views", 4, "--evaluations", 200, "--seed", 0)
    assert np.allclose(json.loads(fits[0].read_text())["pose"], rec["pose"])


@pytest.mark.slow
def test_make_demo_on_the_shipped_example(tmp_path):
    example = ROOT / "examples" / "take01"
    if not example.is_dir():
        pytest.skip("examples/take01 missing (make example)")
    out = subprocess.run([sys.executable, "-m", "scapecap.demo", str(example), str(tmp_path)], capture_output=True,
                         text=True, cwd=ROOT, timeout=1800)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "SCAPE Model" in out.stdout and "Height (mm)" in out.stdout
