"""The studio pipeline of examples/Makefile, as a dry run (``make -n``): one command per stage per
take, in stage order, and a re-run that redoes only what is out of date."""

import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _dry_run(*args) -> list[str]:
    r = subprocess.run(["make", "-n", "-C", str(EXAMPLES), *args], capture_output=True, text=True, check=True)
    return [ln for ln in r.stdout.splitlines() if "scapecap" in ln]


def _take(root: Path) -> Path:
    (root / "frames" / "cam0").mkdir(parents=True)
    (root / "background").mkdir()
    (root / "frames" / "cam0" / "000000.png").write_bytes(b"")
    (root / "background" / "cam0.png").write_bytes(b"")
    return root


@pytest.mark.skipif(shutil.which("make") is None, reason="no make")
def test_the_pipeline_runs_each_stage_per_take_and_passes_the_fit_flags(tmp_path):
    a, b = _take(tmp_path / "a"), _take(tmp_path / "b")
    cmds = _dry_run(f"TAKES={a} {b}", "FIT_FLAGS=--full-finish --polish 0.5", "fit")
    assert [c.split()[1] for c in cmds] == ["subtract-background", "track-cylinders", "fit"] * 2
    fits = [c for c in cmds if c.split()[1] == "fit"]
    assert all(c.endswith("--force --full-finish --polish 0.5") for c in fits)
    assert {c.split()[2] for c in fits} == {str(a), str(b)}


@pytest.mark.skipif(shutil.which("make") is None, reason="no make")
def test_a_rerun_redoes_only_what_is_out_of_date(tmp_path):
    a = _take(tmp_path / "a")
    for rel in ("masks/summary.json", "track/cylinders.json"):
        (a / rel).parent.mkdir(parents=True)
        (a / rel).write_text("{}")
    later = time.time() + 5
    os.utime(a / "track" / "cylinders.json", (later, later))
    assert [c.split()[1] for c in _dry_run(f"TAKES={a}", "fit")] == ["fit"]
    os.utime(a / "frames" / "cam0" / "000000.png", (later + 5, later + 5))  # a new frame: all again
    assert [c.split()[1] for c in _dry_run(f"TAKES={a}", "fit")] == ["subtract-background", "track-cylinders", "fit"]
