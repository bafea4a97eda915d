"""Tracking quality against a synthetic take's ground truth (``truth/subject.json`` of ``scapecap synth``).

``python -m scapecap.track.quality TAKE [TRACK_DIR]`` prints the summary as JSON.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from scapecap.errors import InputError
from scapecap.io.files import read_json


def joint_errors(track_doc: dict, truth_doc: dict) -> dict:
    """Per-frame joint position errors of a cylinders.json document against truth joints.

    Returns
    -------
    dict: ``frames`` [{frame, mean_mm, max_mm, worst_joint}], ``mean_mm`` (over frames and joints),
    ``per_joint_mm`` {name: mean}, ``worst_frame_mm``, ``precision``, ``recall`` (means),
    ``lost``, ``skipped`` (frame counts), ``evaluated`` (frames with both).
    """
    truth = {f["frame"]: f.get("joints") for f in truth_doc.get("frames", [])}
    names = track_doc["joint_names"]
    rows, errs = [], []
    for fr in track_doc["frames"]:
        t = truth.get(fr["frame"])
        if fr.get("joints") is None or t is None:
            continue
        e = np.array([np.linalg.norm(np.subtract(fr["joints"][n], t[n])) for n in names])
        errs.append(e)
        rows.append({"frame": fr["frame"], "mean_mm": 1000 * float(e.mean()), "max_mm": 1000 * float(e.max()),
                     "worst_joint": names[int(e.argmax())]})
    if not errs:
        raise InputError("no frame has both tracked and true joints")
    errs = np.array(errs)
    tracked = [f for f in track_doc["frames"] if f.get("precision") is not None]
    return {
        "frames": rows,
        "evaluated": len(rows),
        "mean_mm": 1000 * float(errs.mean()),
        "worst_frame_mm": max(r["mean_mm"] for r in rows),
        "per_joint_mm": {n: 1000 * float(v) for n, v in zip(names, errs.mean(axis=0))},
        "precision": float(np.mean([f["precision"] for f in tracked])) if tracked else None,
        "recall": float(np.mean([f["recall"] for f in tracked])) if tracked else None,
        "lost": sum(1 for f in track_doc["frames"] if f.get("lost")),
        "skipped": sum(1 for f in track_doc["frames"] if f.get("skipped")),
    }


def evaluate_take(take_dir, track_dir=None) -> dict:
    """:func:`joint_errors` of ``TRACK_DIR/cylinders.json`` (default ``TAKE/track``) vs ``TAKE/truth/subject.json``."""
    take = Path(take_dir)
    track = Path(track_dir) if track_dir else take / "track"
    return joint_errors(read_json(track / "cylinders.json"), read_json(take / "truth" / "subject.json"))


if __name__ == "__main__":  # pragma: no cover
    res = evaluate_take(*sys.argv[1:3])
    res.pop("frames")
    print(json.dumps(res, indent=2))
