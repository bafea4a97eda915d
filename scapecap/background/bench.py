"""Benchmark of ``subtract-background``: camera-frames per second and IoU against MOG2.

On a toy take (4 cameras, 640x480, shadows, noise, flicker; :mod:`scapecap.background.toy`)
and, when the ``synth`` stage is installed, on a take made by ``scapecap synth``. MOG2 is run
as ``--method mog2`` does (its variance floor set to the estimated sensor noise, the plate fed
first, the same clean-up) and once with OpenCV's default variance floor. Timings are
wall clock over the whole stage (worker start-up, PNG decoding and mask writing included) with
2 worker processes; the machine's load average is reported alongside, since other processes
on a shared box slow it down. The CPU-bound rate (2 cores divided by the CPU seconds spent per
camera-frame, workers and start-up included) estimates what 2 otherwise idle cores achieve.
"""

from __future__ import annotations

import os
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from scapecap.background.subtract import Options, subtract_take
from scapecap.background.toy import make_toy_take
from scapecap.io.files import read_mask
from scapecap.io.take import Take


def _shadow_fg(root, results) -> float | None:
    """Fraction of truth cast-shadow pixels (outside the person) that ended up in the masks."""
    hit = total = 0
    for r in results:
        p = Path(root) / "truth" / "shadow" / r.camera / f"{r.frame}.png"
        if not p.is_file():
            return None
        sh = read_mask(p)
        m = read_mask(Path(root) / "masks_bench" / r.camera / f"{r.frame}.png")
        hit += int((m & sh).sum())
        total += int(sh.sum())
    return hit / total if total else None


def _cpu_seconds() -> float:
    """CPU time of this process and its finished children (the pool's workers), seconds."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _run(root, method, jobs, **kw):
    take = Take.open(root)
    out = Path(root) / "masks_bench"
    t0, c0 = time.perf_counter(), _cpu_seconds()
    results = subtract_take(take, options=Options(method=method, **kw), masks_dir=out, jobs=jobs, force=True)
    dt = time.perf_counter() - t0
    _run.cpu = _cpu_seconds() - c0
    per_cam = {c: float(np.mean([r.iou for r in results if r.camera == c])) for c in take.camera_names}
    return results, dt, per_cam


def bench_take(root, label: str, jobs: int = 2) -> list[dict]:
    rows = []
    results, dt, ious = _run(root, "horprasert", jobs)
    rows.append({"name": f"{label}: horprasert camera-frames/s (jobs={jobs})", "value": len(results) / dt,
                 "unit": "cam-frames/s", "target": ">= 100"})
    rows.append({"name": f"{label}: horprasert CPU-bound rate on 2 idle cores (2 / CPU s per cam-frame)",
                 "value": 2 * len(results) / _run.cpu, "unit": "cam-frames/s", "target": ">= 100"})
    for cam, v in ious.items():
        rows.append({"name": f"{label}: horprasert IoU {cam}", "value": v, "unit": "", "target": ">= 0.97"})
    sf = _shadow_fg(root, results)
    if sf is not None:
        rows.append({"name": f"{label}: cast-shadow pixels in masks", "value": sf, "unit": "fraction", "target": "<= 0.01"})
    mres, mdt, mious = _run(root, "mog2", jobs)
    rows.append({"name": f"{label}: mog2 camera-frames/s", "value": len(mres) / mdt, "unit": "cam-frames/s", "target": ""})
    for cam, v in mious.items():
        rows.append({"name": f"{label}: mog2 IoU {cam}", "value": v, "unit": "", "target": ""})
    rows.append({"name": f"{label}: mean IoU horprasert - mog2", "value": float(np.mean(list(ious.values())) - np.mean(list(mious.values()))),
                 "unit": "", "target": "> 0"})
    sf = _shadow_fg(root, mres)
    if sf is not None:
        rows.append({"name": f"{label}: cast-shadow pixels in mog2 masks", "value": sf, "unit": "fraction", "target": ""})
    _, _, sious = _run(root, "mog2", jobs, mog2_noise_floor=False)
    rows.append({"name": f"{label}: mog2 with OpenCV's default variance floor, mean IoU", "value": float(np.mean(list(sious.values()))),
                 "unit": "", "target": ""})
    return rows


def bench(frames: int = 40, size_wh=(640, 480), synth: bool = True) -> list[dict]:
    """Rows (name, value, unit, target) for ``make bench``.

    ``frames`` per camera of the toy take (4 cameras of ``size_wh``); ``synth``: also bench a
    small take from ``scapecap synth`` when that stage is installed.
    """
    rows = [{"name": "load average (1 min) at start", "value": os.getloadavg()[0], "unit": "", "target": ""}]
    with tempfile.TemporaryDirectory(prefix="scapecap-bg-bench-") as tmp:
        root = make_toy_take(Path(tmp) / "toy", n_cameras=4, n_frames=frames, size_wh=size_wh, seed=5)
        rows += bench_take(root, f"toy 4x{size_wh[0]}x{size_wh[1]}")
        try:
            from scapecap.synth.cli import command as synth_command  # noqa: F401  (present once synth is merged)
        except ImportError:
            synth_command = None
        if synth and synth_command is not None:
            rows += _bench_synth(Path(tmp) / "synth")
    rows.append({"name": "load average (1 min) at end", "value": os.getloadavg()[0], "unit": "", "target": ""})
    return rows


def _bench_synth(root) -> list[dict]:
    from click.testing import CliRunner

    from scapecap.synth.cli import command as synth_command

    r = CliRunner().invoke(synth_command, [str(root), "--cameras", "4", "--frames", "6", "--motion", "walk", "--seed", "3"])
    if r.exit_code != 0 or not (Path(root) / "truth" / "masks").is_dir():
        return [{"name": "synth take", "value": f"not made: {str(r.exception or r.output)[:80]}", "unit": "", "target": ""}]
    return bench_take(root, "synth 4 cams")
