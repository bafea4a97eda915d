"""Benchmark of ``subtract-background``: camera-frames per second and IoU against MOG2.

On a toy take (4 cameras, 640x480, shadows, noise, flicker; :mod:`scapecap.background.toy`)
and, when the ``synth`` stage is installed, on a take made by ``scapecap synth``. MOG2 is run
as ``--method mog2`` does (its variance floor set to the estimated sensor noise, the plate fed
first, the same clean-up) and once with OpenCV's default variance floor. The throughput rows
are wall clock of ``python -m scapecap subtract-background TAKE --force --jobs 2`` in a fresh
process (Python start-up, imports, checks, worker start-up, model building, PNG decoding,
scoring against the truth, mask writing and the summary included), and once more without its
fixed cost (the run on one frame per camera subtracted); the machine's load average is
reported alongside, since other processes on a shared box slow it down. The CPU-bound rate (2 cores divided by the CPU seconds spent per
camera-frame, workers and start-up included) estimates what 2 otherwise idle cores achieve.
"""

from __future__ import annotations

import os
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from scapecap.background.model import Thresholds
from scapecap.background.subtract import Options, input_defaults, subtract_take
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
    """CPU time of this process, seconds (the workers report theirs per camera-frame)."""
    me = resource.getrusage(resource.RUSAGE_SELF)
    return me.ru_utime + me.ru_stime


def _run(root, method, jobs, **kw):
    take = Take.open(root)
    out = Path(root) / "masks_bench"
    t0, c0 = time.perf_counter(), _cpu_seconds()
    results = subtract_take(take, options=Options(method=method, **kw), masks_dir=out, jobs=jobs, force=True)
    dt = time.perf_counter() - t0
    _run.cpu = _cpu_seconds() - c0 + sum(r.cpu_s for r in results)
    per_cam = {c: float(np.mean([r.iou for r in results if r.camera == c])) for c in take.camera_names}
    return results, dt, per_cam


def cli_wall(root, jobs: int = 2, frames: str | None = None) -> tuple[int, float]:
    """(camera-frames, wall seconds) of ``python -m scapecap subtract-background ROOT --force``
    in a fresh process, as a user runs it (masks into ``ROOT/masks_cli``). ``cli_wall.cpu``:
    the CPU seconds of that process and its workers."""
    import subprocess
    import sys

    take = Take.open(root)
    n = len(take.camera_names) * len(take.select_frames(frames))
    cmd = [sys.executable, "-m", "scapecap", "subtract-background", str(root), "--force", "--jobs", str(jobs),
           "-o", str(Path(root) / "masks_cli")]
    if frames is not None:
        cmd += ["--frames", frames]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(Path(__file__).resolve().parents[2]),
                                                                    os.environ.get("PYTHONPATH")])))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    dt = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cli_wall.cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    if r.returncode != 0:
        raise RuntimeError(f"subtract-background failed: {r.stderr.strip()[-300:]}")
    return n, dt


def steady_cpu_ms(root, repeats: int = 2) -> float:
    """CPU milliseconds per camera-frame in steady state (models built, one process): read the
    frame, classify, clean up, score against the truth, write the mask."""
    import cv2

    from scapecap.background.subtract import _horprasert_chunk, _init_worker

    take = Take.open(root)
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory(prefix="scapecap-bg-steady-") as tmp:
        _init_worker(take, Options(), Path(tmp), True)
        for cam in take.camera_names:  # warm-up: build the models
            _horprasert_chunk(cam, take.frame_names[:1])
        c0, n = time.process_time(), 0
        for _ in range(repeats):
            for cam in take.camera_names:
                n += len(_horprasert_chunk(cam, take.frame_names))
        return (time.process_time() - c0) / n * 1e3


def bench_take(root, label: str, jobs: int = 2) -> list[dict]:
    rows = []
    ms = steady_cpu_ms(root)
    rows.append({"name": f"{label}: horprasert steady-state CPU per cam-frame", "value": ms, "unit": "ms", "target": ""})
    rows.append({"name": f"{label}: horprasert steady-state rate on 2 idle cores (2000 / ms)", "value": 2000.0 / ms,
                 "unit": "cam-frames/s", "target": ">= 100"})
    results, dt, ious = _run(root, "horprasert", jobs)
    n_all, t_all = cli_wall(root, jobs)
    rows.append({"name": f"{label}: horprasert camera-frames/s, CLI wall clock (jobs={jobs}, everything included)",
                 "value": n_all / t_all, "unit": "cam-frames/s", "target": ">= 100"})
    rows.append({"name": f"{label}: horprasert CLI CPU-bound rate, everything included (2 / CPU s per cam-frame)",
                 "value": 2 * n_all / cli_wall.cpu, "unit": "cam-frames/s", "target": ">= 100"})
    n_one, t_one = cli_wall(root, jobs, frames="0:1")
    rows.append({"name": f"{label}: CLI fixed cost: Python start-up, imports, checks, workers, models (1 frame per camera)",
                 "value": t_one, "unit": "s", "target": ""})
    if n_all > n_one and t_all > t_one:
        rows.append({"name": f"{label}: horprasert camera-frames/s, CLI wall clock without the fixed cost (jobs={jobs})",
                     "value": (n_all - n_one) / (t_all - t_one), "unit": "cam-frames/s", "target": ">= 100"})
    rows.append({"name": f"{label}: horprasert camera-frames/s, subtract_take() in this process (jobs={jobs})",
                 "value": len(results) / dt, "unit": "cam-frames/s", "target": ""})
    rows.append({"name": f"{label}: horprasert end-to-end CPU-bound rate incl. start-up (2 / CPU s per cam-frame)",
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
    rows = bench_take(root, "synth 4 cams")
    rows += _bench_jpeg(root, Path(root).parent / "synth_jpeg", "synth 4 cams as JPEG q90")
    return rows


def _bench_jpeg(root, dst, label: str, quality: int = 90) -> list[dict]:
    """The same take with frames and plates stored as JPEG: mean IoU of both methods with the
    CLI's settings for lossy input, and of horprasert without the halo's blend test
    (``halo_alpha`` 0) or with the lossless noise floor."""
    import shutil

    import cv2

    top = str(Path(root))
    shutil.copytree(root, dst, ignore=lambda d, names: [n for n in names if d == top and n.startswith("masks")])
    for p in list((dst / "frames").rglob("*.png")) + list((dst / "background").rglob("*.png")):
        cv2.imwrite(str(p.with_suffix(".jpg")), cv2.imread(str(p)), [cv2.IMWRITE_JPEG_QUALITY, quality])
        p.unlink()
    rows = []
    lossy = input_defaults(Take.open(dst))  # as the CLI picks them for JPEG frames
    for method, what, kw in (("horprasert", "horprasert", {"thresholds": Thresholds(**lossy)}),
                             ("horprasert", "horprasert with --halo-alpha 0 (the luma test alone)",
                              {"thresholds": Thresholds(**lossy, halo_alpha=0.0)}),
                             ("horprasert", "horprasert with the lossless --sigma-floor",
                              {"thresholds": Thresholds(**{**lossy, "sigma_floor": Thresholds().sigma_floor})}),
                             ("mog2", "mog2", {"thresholds": Thresholds(**lossy)})):
        _, _, ious = _run(dst, method, 2, **kw)
        rows.append({"name": f"{label}: {what} mean IoU (min camera {min(ious.values()):.4f})",
                     "value": float(np.mean(list(ious.values()))), "unit": "",
                     "target": ">= 0.97" if what == "horprasert" else ""})
    return rows
