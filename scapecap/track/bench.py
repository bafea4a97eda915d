"""``make bench`` rows of the cylinder tracker: seconds per frame for 4 cameras (target <= 5 s).

Set-up: 4 cameras of 640x480 in a ring, the cylinder body walking, its own silhouettes as the
observed masks (no SCAPE model needed); default :class:`TrackSettings` (working scale 0.25).
Timed with wall clock on whatever this machine is doing; the first frame (initialization) and
the tracked frames are reported apart.
"""

from __future__ import annotations

import os
import time

import numpy as np

from scapecap.cpus import default_jobs
from scapecap.track.model import CylinderBody
from scapecap.track.parallel import WORKER_BYTES, InitPool
from scapecap.track.synthetic import render_masks, ring_cameras, walking_states
from scapecap.track.tracker import Tracker, TrackSettings, track_frames


def bench_tracking(frames: int = 4, seed: int = 0, settings: TrackSettings = TrackSettings(), jobs: int = 1) -> dict:
    """Track a synthetic 4-view walk; timings (s), evaluations, mean joint error (m) and the first
    frame's state. ``jobs`` > 1: the initialization's searches in that many worker processes
    (:class:`scapecap.track.parallel.InitPool`; their start-up is in the first frame's time)."""
    body = CylinderBody.default()
    cams = ring_cameras(4, (640, 480))
    truth = walking_states(body, frames)
    masks = render_masks(body, cams, truth)
    tracker = Tracker(cams, settings, body=body, undistort=False)
    if jobs > 1:
        InitPool(tracker, jobs)
    try:
        t0 = time.perf_counter()
        results = list(track_frames(tracker, [(f"{k:06d}", list(masks[k]), None) for k in range(frames)], seed=seed))
        total = time.perf_counter() - t0
    finally:
        tracker.release()
    errs = [np.linalg.norm(tracker.body.joints(r.state) - body.joints(truth[k]), axis=1).mean()
            for k, r in enumerate(results)]
    tracked = results[1:]
    evals = sum(r.evaluations for r in tracked)
    secs = sum(r.seconds for r in tracked)
    return {
        "init_s": results[0].seconds,
        "frame_s": secs / max(len(tracked), 1),
        "evals_per_frame": evals / max(len(tracked), 1),
        "evals_per_s": evals / secs if secs > 0 else float("nan"),
        "joint_error_m": float(np.mean(errs)),
        "total_s": total,
        "first_state": results[0].state,
    }


def bench() -> list[dict]:
    """Rows ``{name, value, unit, target}``."""
    r = bench_tracking()
    cores = os.cpu_count()
    pre = f"track-cylinders 4 views 640x480 (scale 0.25, {TrackSettings.particles}x{TrackSettings.layers}, {cores} cores)"
    jobs = default_jobs(WORKER_BYTES)
    par = []
    if jobs > 1:  # the first frame again, its searches side by side (the CLI's default --jobs)
        p = bench_tracking(frames=1, jobs=jobs)
        same = bool(np.array_equal(p["first_state"], r["first_state"]))
        par = [{"name": f"{pre}: first frame with --jobs {jobs} (worker start-up included)", "value": p["init_s"],
                "unit": "s", "target": ""},
               {"name": f"{pre}: first frame, --jobs {jobs} time over --jobs 1 (the runs above, back to back)",
                "value": round(p["init_s"] / r["init_s"], 2), "unit": "x", "target": ""},
               {"name": f"{pre}: first frame with --jobs {jobs}: the same state as --jobs 1",
                "value": "yes" if same else "no", "unit": "", "target": ""}]
    return [
        {"name": f"{pre}: seconds per tracked frame", "value": r["frame_s"], "unit": "s", "target": "<= 5"},
        {"name": f"{pre}: first frame (automatic initialization)", "value": r["init_s"], "unit": "s", "target": ""},
        {"name": f"{pre}: cost evaluations per frame", "value": r["evals_per_frame"], "unit": "hyp", "target": ""},
        {"name": f"{pre}: cost evaluations per second", "value": r["evals_per_s"], "unit": "hyp/s", "target": ""},
        {"name": f"{pre}: mean joint error (cylinder body on its own silhouettes)",
         "value": 1000 * r["joint_error_m"], "unit": "mm", "target": "<= 60"},
    ] + par
