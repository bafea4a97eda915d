"""The same meshes give the same eq. 5 costs in every process (OpenCV's IPP distance transform
did not: about 1e-10 apart between fresh interpreters, enough to change a fit)."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TAKE = ROOT / "examples" / "take01"
MODEL = ROOT / "scapecap" / "data" / "scape_default.npz"


@pytest.mark.skipif(not (TAKE / "truth" / "masks").is_dir() or not MODEL.is_file(),
                    reason="needs the shipped example and the default model")
def test_costs_are_the_same_bits_in_separate_processes():
    outs = []
    for _ in range(3):
        res = subprocess.run([sys.executable, str(Path(__file__).with_name("cost_in_process.py")), str(TAKE)],
                             cwd=ROOT, capture_output=True, text=True, check=True)
        outs.append(res.stdout.strip().splitlines()[-1])
    assert len(outs[0].split()) == 12
    assert outs[1] == outs[0] and outs[2] == outs[0]
