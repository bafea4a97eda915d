"""Evaluation of a fit against a synthesized take's truth (``<take>/truth/``), for bench and demo.

Only this module (and the bench/demo that call it) reads ``truth/``; the fit never does.

- surface distance: points sampled uniformly on each surface (fixed seed), their exact
  distance to the other surface (candidate triangles around the nearest vertices found by
  ``scipy.spatial.cKDTree``), both ways; reported as the mean of the two directed means (and
  each direction, and the 95th percentile);
- joint error: mean Euclidean distance over the DESIGN.md named joints present in both;
- measurement errors: estimated minus true height and arm span (mean over the frames of the
  measurements' summary, its std);
- the body model's floor (:func:`model_floor`): the true T-pose projected on the shape space,
  posed at the true poses, and the height and arm span where the likelihood is lowest along the
  height and arm-length directions there. What a perfect search would find; its distance from
  the truth is the model's own error, not the search's.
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

    Height and arm span are those of the measurements' summary (the frames ``in_summary``), as
    ``measure`` reports them; ``all_frames_error_mm`` is the error of the mean over every frame.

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
                est = np.array([f[key] for f in doc["frames"] if f.get("in_summary", True)], dtype=np.float64)
                every = np.array([f[key] for f in doc["frames"]], dtype=np.float64)
                out[name] = {"actual_mm": 1000 * subject[key], "mean_mm": 1000 * float(est.mean()),
                             "std_mm": 1000 * float(est.std()), "frames": int(est.size),
                             "error_mm": 1000 * float(est.mean() - subject[key]),
                             "mean_abs_error_mm": 1000 * float(np.abs(est - subject[key]).mean()),
                             "all_frames_error_mm": 1000 * float(every.mean() - subject[key])}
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
        n = next(ev[k].get("frames", len(ev["frames"])) for k in ("height", "arm_span") if k in ev)
        head = f"{n} frames" if n == len(ev["frames"]) else f"{n} of {len(ev['frames'])} frames"
        lines.append(f"{head:16s}   Actual    Mean   StDev")
        for name, label in (("height", "Height (mm)"), ("arm_span", "Arm Span (mm)")):
            if name in ev:
                e = ev[name]
                lines.append(f"{label:16s}{e['actual_mm']:9.0f}{e['mean_mm']:8.0f}{e['std_mm']:8.1f}")
    return "\n".join(lines)


def project_tpose(model, tpose_vertices, start_beta=None, max_nfev: int = 60) -> np.ndarray:
    """(B,) shape coefficients whose T-pose mesh (:func:`scapecap.measure.tpose.tpose_mesh`) is
    closest to ``tpose_vertices`` (V, 3) meters, in the model's topology: nonlinear least squares
    over the vertices, both meshes centred, in prior-std units from ``start_beta`` (default the
    mean shape; a fit's beta is a safer start: from the mean the solver can stall)."""
    from scipy.optimize import least_squares

    from scapecap.measure.tpose import tpose_mesh

    tv = np.asarray(tpose_vertices, dtype=np.float64)
    tv = tv - tv.mean(axis=0)
    std = np.asarray(model.beta_std, dtype=np.float64)
    z0 = np.zeros(len(std)) if start_beta is None else np.asarray(start_beta, dtype=np.float64) / std

    def residual(z):
        v, _ = tpose_mesh(model, z * std)
        return (v - v.mean(axis=0) - tv).ravel()

    return least_squares(residual, z0, diff_step=1e-2, max_nfev=max_nfev, method="lm").x * std


def line_minimum(cost_fn, x, direction, steps) -> int:
    """Index into ``steps`` (S,) of the lowest ``cost_fn`` (batch, ``(N, D) -> (N,)``) along
    ``x + s * direction`` (both (D,))."""
    xs = np.asarray(x, dtype=np.float64)[None] + np.outer(np.asarray(steps, dtype=np.float64), direction)
    return int(np.argmin(np.asarray(cost_fn(xs), dtype=np.float64)))


def model_floor(model, beta, truth_frames, cost_for, steps=np.linspace(-1.0, 1.0, 33)) -> dict:
    """The height and arm span a perfect search would find at the true poses.

    For each true frame (dicts with 'frame', 'pose', 'translation'; ``cost_for(frame)`` gives its
    full-resolution batch cost over states ``(beta, pose, T)``), the state (``beta``, true pose)
    is moved along the height direction (``steps`` x 0.2 prior std) and the arm-length direction
    (``steps`` prior std) of the shape space (:func:`scapecap.fit.frame.shape_directions`,
    :func:`scapecap.fit.frame.limb_length_directions`), and the T-pose height and arm span of the
    lowest-cost shape are measured (:mod:`scapecap.measure.anthropometry`).

    Returns {'height_m': (F,), 'arm_span_m': (F,), 'beta_height_m', 'beta_arm_span_m'} (the last
    two of ``beta`` itself).
    """
    from scapecap.fit.frame import body_space, limb_length_directions, shape_directions
    from scapecap.measure.anthropometry import arm_span, height
    from scapecap.measure.tpose import tpose_mesh

    space = body_space(model)
    beta = np.asarray(beta, dtype=np.float64)
    std = space.beta_std
    dirs = {"height_m": (0.2 * shape_directions(model)[0] * std, height),
            "arm_span_m": (limb_length_directions(model)["arms"] * std, arm_span)}
    v0 = tpose_mesh(model, beta)[0]
    out = {"beta_height_m": height(v0), "beta_arm_span_m": arm_span(v0)}
    pad = np.zeros(space.dim - space.n_betas)
    full = {key: np.concatenate([d, pad]) for key, (d, _) in dirs.items()}  # (D,) state directions
    found = {key: [] for key in dirs}
    for f in truth_frames:
        cost = cost_for(f["frame"])
        x = space.join(beta, f["pose"], f["translation"])
        for key in dirs:
            found[key].append(line_minimum(cost, x, full[key], steps))
    for key, (d, measure) in dirs.items():
        vals = np.array([measure(tpose_mesh(model, beta + s * d)[0]) for s in steps])
        out[key] = vals[np.asarray(found[key], dtype=int)]
    return out


def truth_cost_ratio(space, beta, truth_frames, fit_records: dict, cost_for) -> np.ndarray:
    """Per frame, the cost of the true state over the cost of the fitted one (both at full
    resolution): below 1, the search missed a better state; about 1 or above, the silhouettes do
    not favour the truth and a longer search would not find it.

    space : :class:`scapecap.fit.frame.BodySpace`. beta : (B,) the truth's shape coefficients
    (e.g. :func:`project_tpose` of the true T-pose). truth_frames : dicts with 'frame', 'pose',
    'translation'. fit_records : {frame: fit record with 'betas', 'pose', 'translation'}.
    cost_for(frame) -> batch cost ``(N, D) -> (N,)`` over states.

    Returns (F,) float64, in ``truth_frames`` order (frames without a fit are skipped).
    """
    out = []
    for f in truth_frames:
        rec = fit_records.get(f["frame"])
        if rec is None:
            continue
        xs = np.stack([space.join(beta, f["pose"], f["translation"]),
                       space.join(rec["betas"], rec["pose"], rec["translation"])])
        c = np.asarray(cost_for(f["frame"])(xs), dtype=np.float64)
        out.append(c[0] / c[1] if c[1] > 0 else np.inf)
    return np.array(out)
