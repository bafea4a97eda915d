"""Evaluation of a fit against a synthesized take's truth (``<take>/truth/``), for bench and demo.

Only this module (and the bench/demo that call it) reads ``truth/``; the fit never does.

- surface distance: points sampled uniformly on each surface (fixed seed), their exact
  distance to the other surface (candidate triangles around the nearest vertices found by
  ``scipy.spatial.cKDTree``), both ways; reported as the mean of the two directed means (and
  each direction, and the 95th percentile);
- joint error: mean Euclidean distance over the DESIGN.md named joints present in both;
- measurement errors: estimated minus true height and arm span (mean over frames, its std).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from scapecap.geometry.mesh import closest_points_on_triangles
from scapecap.io.files import natural_key, read_json


def sample_surface(vertices, faces, n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) points uniformly on a triangle mesh (area-weighted), deterministic for a seed."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    rng = np.random.default_rng(seed)
    tri = rng.choice(len(f), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    w = np.stack([1 - s, s * (1 - r2), s * r2], axis=1)
    return w[:, :1] * a[tri] + w[:, 1:2] * b[tri] + w[:, 2:] * c[tri]


def point_triangle_distance(p, a, b, c) -> np.ndarray:
    """Distances (N,) from points p (N, 3) to triangles (a, b, c) (N, 3 each), through
    :func:`scapecap.geometry.mesh.closest_points_on_triangles`."""
    w = closest_points_on_triangles(p, a, b, c)
    q = w[:, :1] * a + w[:, 1:2] * b + w[:, 2:] * c
    return np.linalg.norm(p - q, axis=1)


def point_mesh_distance(points, vertices, faces, k: int = 8) -> np.ndarray:
    """Distances (N,) from points (N, 3) to a triangle mesh: exact point-triangle distances to the
    triangles around the ``k`` nearest vertices (``scipy.spatial.cKDTree``)."""
    from scipy.spatial import cKDTree

    p = np.asarray(points, dtype=np.float64)
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    k = min(k, len(v))
    _, nn = cKDTree(v).query(p, k=k)
    nn = nn.reshape(len(p), k)
    # vertex -> incident faces, padded with -1
    order = np.argsort(f.ravel(), kind="stable")
    vert_sorted = f.ravel()[order]
    starts = np.searchsorted(vert_sorted, np.arange(len(v)))
    counts = np.bincount(f.ravel(), minlength=len(v))
    width = int(counts.max())
    inc = np.full((len(v), width), -1, dtype=np.int64)
    col = np.arange(len(order)) - np.repeat(starts, counts)
    inc[vert_sorted, col] = order // 3
    best = np.full(len(p), np.inf)
    for j in range(k):
        cand = inc[nn[:, j]]  # (N, width)
        for w in range(width):
            t = cand[:, w]
            ok = t >= 0
            if not ok.any():
                continue
            tri = f[t[ok]]
            d = point_triangle_distance(p[ok], v[tri[:, 0]], v[tri[:, 1]], v[tri[:, 2]])
            best[ok] = np.minimum(best[ok], d)
    return best


def surface_distance(va, fa, vb, fb, n: int = 20000, seed: int = 0) -> dict:
    """Symmetric surface distance between two meshes, meters.

    Points sampled on each surface, their exact distance to the other surface
    (:func:`point_mesh_distance`). Returns {'mean': (mean a->b + mean b->a) / 2, 'a_to_b',
    'b_to_a', 'p95': 95th percentile of both directions pooled}.
    """
    pa = sample_surface(va, fa, n, seed)
    pb = sample_surface(vb, fb, n, seed + 1)
    dab = point_mesh_distance(pa, vb, fb)
    dba = point_mesh_distance(pb, va, fa)
    return {"mean": float(0.5 * (dab.mean() + dba.mean())), "a_to_b": float(dab.mean()),
            "b_to_a": float(dba.mean()), "p95": float(np.percentile(np.concatenate([dab, dba]), 95))}


def joint_error(joints_a: dict, joints_b: dict) -> float:
    """Mean distance (m) over the joint names present in both dicts {name: (3,)}; NaN if none."""
    common = [k for k in joints_a if k in joints_b]
    if not common:
        return float("nan")
    return float(np.mean([np.linalg.norm(np.asarray(joints_a[k], float) - np.asarray(joints_b[k], float))
                          for k in common]))


def read_ply(path):
    """(vertices (V, 3) float64, faces (F, 3) int) of a PLY file."""
    import trimesh

    m = trimesh.load(str(path), process=False, force="mesh")
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces)


def evaluate_take(take_dir, out_dir=None, surface_samples: int = 20000) -> dict:
    """Compare ``out/fit`` (and ``out/measurements.json`` if present) with ``take/truth``.

    Returns {'frames': [{frame, surface_mm, joint_mm, precision, recall}], 'mean': {...},
    'height': {'actual_mm', 'mean_mm', 'std_mm', 'error_mm'}, 'arm_span': {...}} where present.
    """
    take_dir = Path(take_dir)
    out_dir = Path(out_dir) if out_dir is not None else take_dir / "out"
    truth = take_dir / "truth"
    subject = read_json(truth / "subject.json")
    tjoints = {f["frame"]: f.get("joints", {}) for f in subject.get("frames", [])}
    rows = []
    for p in sorted((out_dir / "fit").glob("*.json"), key=lambda q: natural_key(q.stem)):
        rec = read_json(p)
        row = {"frame": p.stem, "precision": rec.get("precision"), "recall": rec.get("recall"),
               "seconds": rec.get("seconds"), "evaluations": rec.get("evaluations")}
        tm, fm = truth / "meshes" / f"{p.stem}.ply", out_dir / "fit" / f"{p.stem}.ply"
        if tm.is_file() and fm.is_file():
            vt, ft = read_ply(tm)
            vf, ff = read_ply(fm)
            sd = surface_distance(vf, ff, vt, ft, surface_samples)
            row["surface_mm"] = 1000 * sd["mean"]
            row["surface_p95_mm"] = 1000 * sd["p95"]
        if p.stem in tjoints and rec.get("joints"):
            row["joint_mm"] = 1000 * joint_error(rec["joints"], tjoints[p.stem])
        rows.append(row)

    def mean(key):
        v = [r[key] for r in rows if r.get(key) is not None and np.isfinite(r[key])]
        return float(np.mean(v)) if v else None

    out = {"frames": rows, "mean": {k: mean(k) for k in ("surface_mm", "surface_p95_mm", "joint_mm", "precision",
                                                          "recall", "seconds", "evaluations")}}
    mpath = out_dir / "measurements.json"
    if mpath.is_file():
        doc = read_json(mpath)
        for key, name in (("height_m", "height"), ("arm_span_m", "arm_span")):
            if key in subject and key in doc.get("summary", {}):
                est = np.array([f[key] for f in doc["frames"]], dtype=np.float64)
                out[name] = {"actual_mm": 1000 * subject[key], "mean_mm": 1000 * float(est.mean()),
                             "std_mm": 1000 * float(est.std()),
                             "error_mm": 1000 * float(est.mean() - subject[key]),
                             "mean_abs_error_mm": 1000 * float(np.abs(est - subject[key]).mean())}
    return out


def evaluation_table(ev: dict) -> str:
    """Text table of an :func:`evaluate_take` result (the paper's 6.3 table plus distances)."""
    lines = []
    m = ev["mean"]
    if m.get("surface_mm") is not None:
        lines.append(f"mean surface distance to the true mesh: {m['surface_mm']:.1f} mm "
                     f"(95th percentile {m['surface_p95_mm']:.1f} mm)")
    if m.get("joint_mm") is not None:
        lines.append(f"mean joint error: {m['joint_mm']:.1f} mm")
    if "height" in ev or "arm_span" in ev:
        lines.append(f"{len(ev['frames'])} frames          Actual    Mean   StDev")
        for name, label in (("height", "Height (mm)"), ("arm_span", "Arm Span (mm)")):
            if name in ev:
                e = ev[name]
                lines.append(f"{label:16s}{e['actual_mm']:9.0f}{e['mean_mm']:8.0f}{e['std_mm']:8.1f}")
    return "\n".join(lines)
