"""Benchmark of the fit (``make bench``): accuracy and speed on a synthesized take.

A take of a held-out MakeHuman subject (4 cameras, 640x480, noise and shadows) is synthesized
into ``bench-out/fit/take`` (once; reused), its masks computed by ``subtract-background``, the
initial poses by ``track-cylinders`` (or, when that stage is not available, the true poses
perturbed by 0.1 rad / 3 cm, marked in the row names), then ``fit`` at the default budget,
``measure`` and the evaluation against ``truth/`` (:mod:`scapecap.fit.evaluate`).

Rows, per-frame shapes and then ``--shared-shape``: height and arm span error (mean over
frames) and std over frames, silhouette precision and recall, mean surface distance, joint
error, seconds per frame (wall time of the fit divided by the frames, ``--jobs 2`` on 2 cores).
Then the body model's floor (:func:`floor_rows`): what a perfect search would find.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

BENCH_DIR = Path("bench-out") / "fit"


def _invoke(module: str, args: list[str]) -> None:
    """Run a stage's click command in a fresh process (stages fork worker pools and hold GL
    contexts: one process per stage keeps them apart)."""
    import subprocess
    import sys

    code = f"from {module} import command; command()"
    env = dict(os.environ)
    env.setdefault("OMP_NUM_THREADS", "1")
    res = subprocess.run([sys.executable, "-c", code, *[str(a) for a in args]], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    if res.returncode != 0:
        tail = "\n".join(res.stdout.strip().splitlines()[-5:])
        raise RuntimeError(f"{module} {' '.join(map(str, args))}: exit {res.returncode}: {tail}")


def perturbed_track(take: Path, rng: np.random.Generator, angle: float = 0.1, shift: float = 0.03) -> Path:
    """``track/cylinders.json`` from the truth poses plus noise (only when no tracker is available)."""
    from scapecap.io.files import read_json, write_json

    subject = read_json(take / "truth" / "subject.json")
    frames = []
    for f in subject["frames"]:
        p = np.asarray(f["pose"], float)
        t = np.asarray(f["translation"], float)
        frames.append({"frame": f["frame"], "pose": (p + rng.normal(0, angle, p.shape)).tolist(),
                       "translation": (t + rng.normal(0, shift, 3)).tolist()})
    path = take / "track" / "cylinders.json"
    write_json(path, {"format_version": 1, "source": "truth + noise (bench stand-in)", "frames": frames})
    return path


def _track_is_current(path: Path) -> bool:
    """Whether ``path`` (a cylinders.json) exists and was made with today's default tracker
    settings (a track kept from an older tracker would bench the fit from the old starts)."""
    import json

    from scapecap.track.tracker import TrackSettings

    try:
        made = json.loads(path.read_text()).get("settings")
    except (OSError, ValueError):
        return False
    return made == json.loads(json.dumps(TrackSettings().as_dict()))


def prepare_take(root: Path = BENCH_DIR, frames: int = 4, seed: int = 11) -> tuple[Path, str]:
    """The bench take with masks and a track; returns (take, how the track was made)."""
    take = root / "take"
    if not (take / "truth" / "subject.json").is_file():
        _invoke("scapecap.synth.cli", [take, "--cameras", 4, "--frames", frames, "--motion", "walk", "--seed", seed,
                                       "--boards", 0, "--force"])
    if not (take / "masks").is_dir():
        _invoke("scapecap.background.cli", [take, "--jobs", 2])
    track = "cylinders"
    if not _track_is_current(take / "track" / "cylinders.json"):
        try:
            _invoke("scapecap.track.cli", [take, "--force"])
        except RuntimeError:
            perturbed_track(take, np.random.default_rng(seed))
            track = "truth+noise"
    return take, track


def _fit_rows(take: Path, out: Path, ev: int, jobs: int, tag: str, extra: list) -> list[dict]:
    from scapecap.fit.evaluate import evaluate_take
    from scapecap.fit.frame import FULL_FINISH_POLISH, FitConfig

    t0 = time.perf_counter()
    _invoke("scapecap.fit.cli", [take, "-o", out, "--views", 4, "--jobs", jobs, "--evaluations", ev, "--force", *extra])
    wall = time.perf_counter() - t0
    _invoke("scapecap.measure.cli", [out])
    e = evaluate_take(take, out)
    n = max(len(e["frames"]), 1)
    rows = []
    for key, label in (("height", "height"), ("arm_span", "arm span")):
        if key in e:
            rows.append({"name": f"fit{tag}: {label} |mean error| (signed {e[key]['error_mm']:+.1f} mm)",
                         "value": round(abs(e[key]["error_mm"]), 1), "unit": "mm", "target": "<= 5"})
            rows.append({"name": f"fit{tag}: {label} std over frames", "value": round(e[key]["std_mm"], 1),
                         "unit": "mm", "target": "<= 10"})
    m = e["mean"]
    rows += [
        {"name": f"fit{tag}: silhouette precision", "value": round(100 * m["precision"], 2), "unit": "%",
         "target": ">= 95"},
        {"name": f"fit{tag}: silhouette recall", "value": round(100 * m["recall"], 2), "unit": "%", "target": ">= 95"},
        {"name": f"fit{tag}: mean surface distance to the true mesh", "value": round(m["surface_mm"] or float("nan"), 1),
         "unit": "mm", "target": "<= 10"},
        {"name": f"fit{tag}: mean joint error", "value": round(m["joint_mm"] or float("nan"), 1), "unit": "mm",
         "target": ""},
        {"name": f"fit{tag}: seconds per frame ({ev} evaluations x {FitConfig.rounds} rounds, polish "
                 f"{FULL_FINISH_POLISH if '--full-finish' in extra else FitConfig.polish:g}, --jobs {jobs}, "
                 f"wall / frames)",
         "value": round(wall / n, 2), "unit": "s", "target": "<= 10" if not extra else ""},
    ]
    return rows


def floor_rows(take: Path, out: Path) -> list[dict]:
    """Rows of :func:`scapecap.fit.evaluate.model_floor` on the bench take: the true T-pose
    projected on the shape space (from the fits' mean beta), SCAPE at that shape and the true poses
    against the true meshes, the cost of that state over the fit's
    (:func:`scapecap.fit.evaluate.truth_cost_ratio`), and the height and arm span errors where the
    full-resolution likelihood is lowest along the height and arm-length directions at the true
    poses."""
    from scapecap.fit.evaluate import model_floor, project_tpose, read_ply, surface_distance, truth_cost_ratio
    from scapecap.fit.frame import FitConfig, batch_cost, body_space
    from scapecap.fit.run import FrameFitter
    from scapecap.io.files import read_json

    subject = read_json(take / "truth" / "subject.json")
    fitter = FrameFitter(take, 4, None, None)
    model, config = fitter.model, FitConfig()
    space = body_space(model)
    fits = {p.stem: read_json(p) for p in sorted((out / "fit").glob("*.json"))}
    start = np.mean([r["betas"] for r in fits.values()], axis=0)
    beta = project_tpose(model, read_ply(take / "truth" / "tpose.ply")[0], start)
    frames = subject["frames"]

    def cost_for(frame):
        return batch_cost(model, fitter.likelihoods(fitter.take.read_masks(frame), config)[-1], space)

    floor = model_floor(model, beta, frames, cost_for)
    ratio = truth_cost_ratio(space, beta, frames, fits, cost_for)
    dist = []
    for f in frames:
        vt, ft = read_ply(take / "truth" / "meshes" / f"{f['frame']}.ply")
        v = np.asarray(model.mesh(beta, np.asarray(f["pose"]), np.asarray(f["translation"])), dtype=np.float64)
        dist.append(surface_distance(v, model.faces, vt, ft, 8000)["mean"])
    rows = [{"name": "floor: true T-pose projected on the shape space, height / arm span error (mm)",
             "value": f"{1000 * (floor['beta_height_m'] - subject['height_m']):+.1f} / "
                      f"{1000 * (floor['beta_arm_span_m'] - subject['arm_span_m']):+.1f}", "unit": "mm", "target": ""},
            {"name": "floor: SCAPE at that shape and the true poses, mean surface distance to the true meshes",
             "value": round(1000 * float(np.mean(dist)), 1), "unit": "mm", "target": ""}]
    if ratio.size:
        rows.append({"name": f"floor: cost of that shape at the true poses over the fit's cost, mean over frames "
                             f"(range {ratio.min():.2f}-{ratio.max():.2f}; under 1: the search missed it)",
                     "value": round(float(ratio.mean()), 3), "unit": "", "target": ""})
    for key, label, truth in (("height_m", "height", subject["height_m"]), ("arm_span_m", "arm span", subject["arm_span_m"])):
        err = 1000 * (floor[key] - truth)
        rows.append({"name": f"floor: {label} where the likelihood is lowest at the true poses, error (std over frames "
                             f"{err.std():.1f})", "value": round(float(err.mean()), 1), "unit": "mm", "target": ""})
    return rows


def bench(frames: int = 4, evaluations: int | None = None, jobs: int = 2, root: Path = BENCH_DIR,
          shared: bool = True, full_finish: bool = True) -> list[dict]:
    """Run the fit benchmark; rows (name, value, unit, target). ``shared`` adds a
    ``--shared-shape`` run on the same take, ``full_finish`` a ``--full-finish`` run and the
    ratio of its wall time to the default run's (the two back to back)."""
    from scapecap.fit.frame import FitConfig

    os.environ.setdefault("OMP_NUM_THREADS", "1")
    root = Path(root)
    take, track = prepare_take(root, frames)
    ev = FitConfig.evaluations if evaluations is None else int(evaluations)
    tag = "" if track == "cylinders" else f" (init {track})"
    base = _fit_rows(take, root / "out", ev, jobs, tag, [])
    rows = base + floor_rows(take, root / "out")
    if full_finish:
        full = _fit_rows(take, root / "out-full-finish", ev, jobs, f"{tag} --full-finish", ["--full-finish"])
        per = [r["value"] for r in (base[-1], full[-1])]  # the seconds-per-frame rows
        rows += full + [{"name": f"fit{tag}: --full-finish time over the default's (the runs above, back to back)",
                         "value": round(per[1] / per[0], 2) if per[0] > 0 else float("nan"), "unit": "x",
                         "target": ""}]
    if shared:
        rows += _fit_rows(take, root / "out-shared", ev, jobs, f"{tag} --shared-shape", ["--shared-shape"])
    return rows
