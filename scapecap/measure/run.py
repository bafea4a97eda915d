"""``measure`` as a library call: measurements of every fitted frame's shape in a T-pose.

Reads ``out/fit/<frame>.json``; writes ``out/measurements.json`` and ``.csv``, ``out/tpose.ply``
(the mean shape in the T-pose) and ``out/shape_deviation.ply`` (the mean T-pose mesh coloured
by the per-vertex deviation across frames, Fig. 6).

The summary (mean, std), the mean shape and the deviation use the frames that
:func:`scapecap.measure.anthropometry.select_frames` keeps: frames whose fit agrees with the
silhouettes clearly worse than the take's best frame, and frames whose height or arm span is
far from the others', are left out (listed under ``excluded`` with the reason; each frame's
``in_summary`` says which). ``all_frames=True`` keeps every frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from scapecap.errors import InputError
from scapecap.io.files import atomic_write_bytes, atomic_write_text, natural_key, read_json, write_json
from scapecap.measure.anthropometry import (DEFAULT_DENSITY, QUALITY_MARGIN, deviation_colours, fit_quality,
                                            measure_tpose, select_frames, summarize, vertex_deviation)
from scapecap.measure.tpose import tpose_mesh

FORMAT_VERSION = 1
CSV_FIELDS = ("frame", "height_m", "arm_span_m", "leg_length_m", "shoulder_breadth_m", "chest_circumference_m",
              "waist_circumference_m", "hip_circumference_m", "volume_m3", "mass_kg", "fit_quality", "in_summary")
#: The measurements whose outliers leave a frame out of the summary (:func:`select_frames`).
OUTLIER_KEYS = ("height_m", "arm_span_m")


def read_fits(out_dir) -> dict:
    """{frame: record} of ``out_dir/fit/*.json`` in natural frame order."""
    folder = Path(out_dir) / "fit"
    files = sorted(folder.glob("*.json"), key=lambda p: natural_key(p.stem)) if folder.is_dir() else []
    if not files:
        raise InputError(f"{folder}: no fitted frames (run `scapecap fit` first)")
    return {p.stem: read_json(p) for p in files}


def csv_text(rows: list[dict], fields=CSV_FIELDS) -> str:
    """Rows as CSV text with the columns ``fields`` in that order (:func:`scapecap.io.exporters.csv_text`)."""
    from scapecap.io.exporters import csv_text as _csv

    return _csv([{k: r.get(k) for k in fields} for r in rows])


def measure_out(out_dir, model, density: float = DEFAULT_DENSITY, all_frames: bool = False,
                quality_margin: float = QUALITY_MARGIN) -> dict:
    """Measure every fitted frame in ``out_dir`` (see the module docstring); returns the JSON doc.

    all_frames : summarize every frame (no selection). quality_margin : ``margin`` of
    :func:`select_frames`, in silhouette precision/recall (0-1).
    """
    from scapecap.io.exporters import ply_bytes

    out_dir = Path(out_dir)
    fits = read_fits(out_dir)
    per_frame, meshes, betas = [], [], []
    for name, rec in fits.items():
        beta = np.asarray(rec["betas"], dtype=np.float64)
        if beta.shape != (int(model.n_betas),):
            raise InputError(f"{out_dir / 'fit' / (name + '.json')}: {beta.size} shape coefficients; "
                             f"the model has {model.n_betas}")
        v, joints = tpose_mesh(model, beta)
        m = measure_tpose(v, model.faces, joints, density)
        per_frame.append({"frame": name, **m})
        meshes.append(v)
        betas.append(beta)
    quality = np.array([fit_quality(rec) for rec in fits.values()])
    if all_frames:
        keep, excluded = np.ones(len(per_frame), dtype=bool), []
    else:
        keep, excluded = select_frames(quality, {k: [f[k] for f in per_frame] for k in OUTLIER_KEYS},
                                       margin=quality_margin)
    kept = np.nonzero(keep)[0]
    summ = summarize([per_frame[i] for i in kept])
    for f, q, k in zip(per_frame, quality, keep):
        f.update(fit_quality=float(q) if np.isfinite(q) else None, in_summary=bool(k))
    mean_beta = np.mean(np.asarray(betas)[kept], axis=0)
    v_mean, _ = tpose_mesh(model, mean_beta)
    kept_meshes = np.stack(meshes)[kept]
    dev, dmean, dstd = vertex_deviation(kept_meshes)
    doc = {"format_version": FORMAT_VERSION, "density_kg_m3": float(density), "pose": "T-pose",
           "frames": per_frame, "summary": summ, "summary_frames": len(kept),
           "excluded": [{"frame": per_frame[i]["frame"], "reason": why} for i, why in excluded],
           "mean_beta": mean_beta.tolist(),
           "shape_deviation_mm": {"mean": 1000 * dmean, "std": 1000 * dstd, "max": 1000 * float(dev.max())}}
    atomic_write_bytes(out_dir / "tpose.ply", ply_bytes(v_mean, model.faces))
    atomic_write_bytes(out_dir / "shape_deviation.ply",
                       ply_bytes(kept_meshes.mean(axis=0), model.faces,
                                 colors=deviation_colours(dev, vmax=0.03)))
    write_json(out_dir / "measurements.json", doc)
    rows = list(per_frame)
    rows.append({"frame": "mean", **{k: summ[k]["mean"] for k in CSV_FIELDS[1:] if k in summ}})
    rows.append({"frame": "std", **{k: summ[k]["std"] for k in CSV_FIELDS[1:] if k in summ}})
    atomic_write_text(out_dir / "measurements.csv", csv_text(rows))
    return doc


def measurements_table(doc: dict, truth: dict | None = None) -> str:
    """The section 6.3 table as text (mm): actual (when ``truth`` has height_m/arm_span_m), mean, std."""
    s = doc["summary"]
    n, total = doc.get("summary_frames", len(doc["frames"])), len(doc["frames"])
    head = f"{n} frames" if n == total else f"{n} of {total} frames"
    lines = [f"{head:20s}{'Actual':>8s}{'Mean':>8s}{'StDev':>8s}"]
    for key, label in (("height_m", "Height (mm)"), ("arm_span_m", "Arm Span (mm)"), ("leg_length_m", "Leg (mm)"),
                       ("shoulder_breadth_m", "Shoulders (mm)"), ("chest_circumference_m", "Chest (mm)"),
                       ("waist_circumference_m", "Waist (mm)"), ("hip_circumference_m", "Hips (mm)")):
        if key not in s or s[key]["mean"] is None:
            continue
        act = f"{1000 * truth[key]:8.0f}" if truth and key in truth else f"{'-':>8s}"
        lines.append(f"{label:20s}{act}{1000 * s[key]['mean']:8.0f}{1000 * s[key]['std']:8.0f}")
    if "mass_kg" in s and s["mass_kg"]["mean"] is not None:
        lines.append(f"{'Mass (kg)':20s}{'-':>8s}{s['mass_kg']['mean']:8.1f}{s['mass_kg']['std']:8.1f}")
    d = doc["shape_deviation_mm"]
    lines.append(f"shape deviation per vertex: {d['mean']:.1f} +/- {d['std']:.1f} mm")
    for e in doc.get("excluded", []):
        lines.append(f"left out of the summary: frame {e['frame']}: {e['reason']}")
    return "\n".join(lines)
