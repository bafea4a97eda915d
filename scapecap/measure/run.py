"""``measure`` as a library call: measurements of every fitted frame's shape in a T-pose.

Reads ``out/fit/<frame>.json``; writes ``out/measurements.json`` and ``.csv``, ``out/tpose.ply``
(the mean shape in the T-pose) and ``out/shape_deviation.ply`` (the mean T-pose mesh coloured
by the per-vertex deviation across frames, Fig. 6).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from scapecap.errors import InputError
from scapecap.io.files import atomic_write_bytes, atomic_write_text, natural_key, read_json, write_json
from scapecap.measure.anthropometry import (DEFAULT_DENSITY, deviation_colours, measure_tpose, summarize,
                                            vertex_deviation)
from scapecap.measure.tpose import tpose_mesh

FORMAT_VERSION = 1
CSV_FIELDS = ("frame", "height_m", "arm_span_m", "leg_length_m", "shoulder_breadth_m", "chest_circumference_m",
              "waist_circumference_m", "hip_circumference_m", "volume_m3", "mass_kg")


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


def measure_out(out_dir, model, density: float = DEFAULT_DENSITY) -> dict:
    """Measure every fitted frame in ``out_dir`` (see the module docstring); returns the JSON doc."""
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
    mean_beta = np.mean(betas, axis=0)
    v_mean, _ = tpose_mesh(model, mean_beta)
    atomic_write_bytes(out_dir / "tpose.ply", ply_bytes(v_mean, model.faces))
    dev, dmean, dstd = vertex_deviation(np.stack(meshes))
    atomic_write_bytes(out_dir / "shape_deviation.ply",
                       ply_bytes(np.mean(meshes, axis=0), model.faces, colors=deviation_colours(dev, vmax=0.03)))
    summ = summarize(per_frame)
    doc = {"format_version": FORMAT_VERSION, "density_kg_m3": float(density), "pose": "T-pose",
           "frames": per_frame, "summary": summ, "mean_beta": mean_beta.tolist(),
           "shape_deviation_mm": {"mean": 1000 * dmean, "std": 1000 * dstd, "max": 1000 * float(dev.max())}}
    write_json(out_dir / "measurements.json", doc)
    rows = list(per_frame)
    rows.append({"frame": "mean", **{k: summ[k]["mean"] for k in CSV_FIELDS[1:] if k in summ}})
    rows.append({"frame": "std", **{k: summ[k]["std"] for k in CSV_FIELDS[1:] if k in summ}})
    atomic_write_text(out_dir / "measurements.csv", csv_text(rows))
    return doc


def measurements_table(doc: dict, truth: dict | None = None) -> str:
    """The section 6.3 table as text (mm): actual (when ``truth`` has height_m/arm_span_m), mean, std."""
    s = doc["summary"]
    n = len(doc["frames"])
    lines = [f"{n} frames{'':12s}{'Actual':>8s}{'Mean':>8s}{'StDev':>8s}"]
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
    return "\n".join(lines)
