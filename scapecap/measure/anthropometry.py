"""Anthropometric measurements of a body mesh in a T-pose (paper section 6.3), as pure functions.

Frames and units (DESIGN.md): meters, world frame, +Z up, the body standing on z = 0 and, in
the T-pose, facing -Y with its arms along +-X (+X is the subject's left).

- height: floor to the top of the head, ``max z - min z``;
- arm span: fingertip to fingertip, the extent along X (arms horizontal in the T-pose);
- leg length: the crotch height, the lowest mesh point on the mid-sagittal plane above the knees;
- shoulder breadth: distance between the shoulder joint centres;
- chest, waist, hip circumferences: horizontal planar cross-sections (``trimesh.intersections``);
  the loop of the torso (the one around the body's vertical axis) is measured as a tape measure
  would: the perimeter of its convex hull;
- volume of the closed mesh (divergence theorem), and mass = density x volume.
"""

from __future__ import annotations

import numpy as np

from scapecap.geometry.mesh import check_mesh

#: Default body density, kg/m^3 (about that of water; lean tissue ~1060, fat ~900).
DEFAULT_DENSITY = 1010.0


def height(vertices) -> float:
    """Floor to the top of the head, meters: ``max z - min z`` of (V, 3) vertices."""
    z = np.asarray(vertices, dtype=np.float64)[:, 2]
    return float(z.max() - z.min())


def arm_span(vertices) -> float:
    """Fingertip to fingertip in a T-pose, meters: the extent along world X of (V, 3) vertices."""
    x = np.asarray(vertices, dtype=np.float64)[:, 0]
    return float(x.max() - x.min())


def crotch_height(vertices, center_x: float | None = None, band: float = 0.015, min_height_fraction: float = 0.3) -> float:
    """Leg length as the crotch height, meters above the floor.

    The lowest vertex within ``band`` of the mid-sagittal plane ``x = center_x`` (default: the
    middle of the X extent of the vertices below half the height) and above
    ``min_height_fraction`` of the height (so that feet or knees touching do not count).
    """
    v = np.asarray(vertices, dtype=np.float64)
    z0 = v[:, 2].min()
    h = v[:, 2].max() - z0
    if center_x is None:
        low = v[v[:, 2] < z0 + 0.5 * h]
        center_x = 0.5 * (low[:, 0].min() + low[:, 0].max())
    sel = (np.abs(v[:, 0] - center_x) < band) & (v[:, 2] > z0 + min_height_fraction * h)
    if not sel.any():
        return float("nan")
    return float(v[sel, 2].min() - z0)


def volume(vertices, faces) -> float:
    """Enclosed volume, m^3, of a closed mesh by the divergence theorem (orientation-free: abs)."""
    v, f = check_mesh(vertices, faces)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(abs(np.einsum("ij,ij->i", a, np.cross(b, c)).sum()) / 6.0)


def is_watertight(faces) -> bool:
    """Every edge shared by exactly two triangles."""
    f = np.asarray(faces)
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    return bool(np.all(counts == 2))


def _loops(segments: np.ndarray, tol: float = 1e-7) -> list[np.ndarray]:
    """Group section segments (S, 2, 2) into connected components; each as its (K, 2) points."""
    pts = segments.reshape(-1, 2)
    keys = np.round(pts / tol).astype(np.int64)
    _, inv = np.unique(keys, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    n = inv.max() + 1 if inv.size else 0
    parent = np.arange(n)

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for a, b in inv.reshape(-1, 2):
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[ra] = rb
    roots = np.array([find(i) for i in inv])
    return [pts[roots == r] for r in np.unique(roots)]


def convex_perimeter(points_2d) -> float:
    """Perimeter of the convex hull of (K, 2) points (a tape measure around the loop)."""
    import cv2

    p = np.asarray(points_2d, dtype=np.float64)
    if len(p) < 3:
        return 0.0
    hull = cv2.convexHull(p.astype(np.float32)).reshape(-1, 2).astype(np.float64)
    return float(np.linalg.norm(hull - np.roll(hull, 1, axis=0), axis=1).sum())


def section_loops(vertices, faces, z: float) -> list[np.ndarray]:
    """Loops of the horizontal cross-section at height ``z``: list of (K, 2) XY points."""
    from trimesh.intersections import mesh_plane
    import trimesh

    v, f = check_mesh(vertices, faces)
    mesh = trimesh.Trimesh(v, f, process=False)
    seg = mesh_plane(mesh, plane_normal=[0.0, 0.0, 1.0], plane_origin=[0.0, 0.0, float(z)])
    if len(seg) == 0:
        return []
    return _loops(np.asarray(seg)[:, :, :2])


def torso_circumference(vertices, faces, z: float, center_xy=None) -> float:
    """Circumference at height ``z`` of the loop around ``center_xy`` (default the centroid of
    the section), as the perimeter of that loop's convex hull. NaN when the plane misses the mesh.

    The torso loop is the loop whose points' centroid is nearest the centre (arms and legs,
    cut by the same plane, are separate loops off the centre).
    """
    loops = section_loops(vertices, faces, z)
    if not loops:
        return float("nan")
    c = np.mean(np.concatenate(loops), axis=0) if center_xy is None else np.asarray(center_xy, float)
    d = [np.linalg.norm(lp.mean(axis=0) - c) for lp in loops]
    return convex_perimeter(loops[int(np.argmin(d))])


def _scan(vertices, faces, z_lo, z_hi, center_xy, n, pick):
    zs = np.linspace(z_lo, z_hi, n)
    vals = np.array([torso_circumference(vertices, faces, z, center_xy) for z in zs])
    if not np.isfinite(vals).any():
        return float("nan"), float("nan")
    i = int(pick(np.where(np.isfinite(vals), vals, np.nan)))
    return float(vals[i]), float(zs[i])


def measure_tpose(vertices, faces, joints: dict, density: float = DEFAULT_DENSITY) -> dict:
    """All measurements of a T-pose mesh (on the floor, facing -Y, arms along X).

    Parameters
    ----------
    vertices : (V, 3) meters. faces : (F, 3).
    joints : {name: (3,)} joint centres in the same frame (DESIGN.md names; needs pelvis, l_hip,
        r_hip, l_shoulder, r_shoulder).
    density : kg/m^3.

    Returns
    -------
    dict of height_m, arm_span_m, leg_length_m (crotch height), shoulder_breadth_m,
    chest_circumference_m (at 65 % of the way from the hip joints to the shoulder joints),
    waist_circumference_m (the smallest between 20 % and 50 %), hip_circumference_m (the
    largest between the crotch + 3 cm and the hip joints + 15 %), volume_m3, mass_kg,
    watertight, and the heights used (``*_z_m``).
    """
    v, f = check_mesh(vertices, faces)
    j = {k: np.asarray(p, dtype=np.float64) for k, p in joints.items()}
    z0 = v[:, 2].min()
    hip_z = 0.5 * (j["l_hip"][2] + j["r_hip"][2])
    sh_z = 0.5 * (j["l_shoulder"][2] + j["r_shoulder"][2])
    d = sh_z - hip_z
    center = 0.5 * (j["l_hip"][:2] + j["r_hip"][:2])
    crotch = crotch_height(v, center_x=float(center[0]))
    chest_z = hip_z + 0.65 * d
    chest = torso_circumference(v, f, chest_z, center)
    waist, waist_z = _scan(v, f, hip_z + 0.2 * d, hip_z + 0.5 * d, center, 13, np.nanargmin)
    hip_lo = z0 + crotch + 0.03 if np.isfinite(crotch) else hip_z - 0.1 * d
    hip, hip_zz = _scan(v, f, hip_lo, hip_z + 0.15 * d, center, 13, np.nanargmax)
    vol = volume(v, f)
    return {
        "height_m": height(v),
        "arm_span_m": arm_span(v),
        "leg_length_m": crotch,
        "shoulder_breadth_m": float(np.linalg.norm(j["l_shoulder"] - j["r_shoulder"])),
        "chest_circumference_m": chest,
        "waist_circumference_m": waist,
        "hip_circumference_m": hip,
        "volume_m3": vol,
        "mass_kg": float(density * vol),
        "watertight": is_watertight(f),
        "chest_z_m": float(chest_z - z0),
        "waist_z_m": float(waist_z - z0),
        "hip_z_m": float(hip_zz - z0),
    }


def vertex_deviation(meshes) -> tuple[np.ndarray, float, float]:
    """Per-vertex shape deviation across frames (Fig. 6): the mean distance of each vertex from
    its average location.

    meshes : (K, V, 3) T-pose meshes of K frames, meters.
    Returns (V,) deviation in meters, and its mean and std over the vertices.
    """
    m = np.asarray(meshes, dtype=np.float64)
    if m.ndim != 3 or m.shape[2] != 3:
        raise ValueError(f"meshes must be (K, V, 3); got {m.shape}")
    dev = np.linalg.norm(m - m.mean(axis=0), axis=2).mean(axis=0)
    return dev, float(dev.mean()), float(dev.std())


def deviation_colours(dev, vmax: float | None = None) -> np.ndarray:
    """(V,) deviations -> (V, 3) uint8 RGB (blue low, red high; OpenCV's JET), scaled to ``vmax``."""
    import cv2

    d = np.asarray(dev, dtype=np.float64)
    vmax = float(np.max(d)) if vmax is None else float(vmax)
    g = np.clip(d / max(vmax, 1e-12) * 255, 0, 255).astype(np.uint8)
    bgr = cv2.applyColorMap(g.reshape(-1, 1), cv2.COLORMAP_JET).reshape(-1, 3)
    return bgr[:, ::-1].copy()


def summarize(per_frame: list[dict]) -> dict:
    """Mean and std over frames of every numeric field: {key: {'mean', 'std', 'n'}}."""
    out = {}
    keys = [k for k in (per_frame[0] if per_frame else {}) if isinstance(per_frame[0][k], (int, float))
            and not isinstance(per_frame[0][k], bool)]
    for k in keys:
        vals = np.array([r[k] for r in per_frame if r.get(k) is not None], dtype=np.float64)
        vals = vals[np.isfinite(vals)]
        out[k] = {"mean": float(vals.mean()) if vals.size else None,
                  "std": float(vals.std()) if vals.size else None, "n": int(vals.size)}
    return out


#: Defaults of :func:`select_frames`.
QUALITY_MARGIN = 0.03
OUTLIER_MADS = 3.5
OUTLIER_FLOOR_M = 0.03


def fit_quality(record: dict) -> float:
    """A fitted frame's silhouette agreement: ``min(precision, recall)`` of its fit record
    (the fitted model's silhouettes against the observed masks, 0-1); NaN where absent."""
    p, r = record.get("precision"), record.get("recall")
    if p is None or r is None:
        return float("nan")
    return float(min(p, r))


def select_frames(quality, values: dict, margin: float = QUALITY_MARGIN, mads: float = OUTLIER_MADS,
                  floor: float = OUTLIER_FLOOR_M) -> tuple[np.ndarray, list]:
    """Which frames the summary over frames should use, and why the others are left out.

    A frame whose fit agrees poorly with its silhouettes measures a shape the images do not
    support, so the summary keeps:

    1. the frames whose ``quality`` (:func:`fit_quality`) is at least the best frame's minus
       ``margin`` (frames without a quality, NaN, are kept; none is left out when all lack one);
    2. of those, when 3 or more, the frames whose every measurement in ``values`` lies within
       ``max(mads x 1.4826 x MAD, floor)`` of the kept frames' median (MAD: the median absolute
       deviation; 1.4826 MAD estimates a normal std). At least half of them stay for each name.

    quality : (F,) float. values : {name: (F,) float, meters}, e.g. height and arm span (NaN: not
    tested). Returns ``keep`` (F,) bool and ``reasons``: a list of (frame index, text) for the
    frames left out, in frame order.
    """
    q = np.asarray(quality, dtype=np.float64)
    n = q.size
    keep = np.ones(n, dtype=bool)
    why = {}
    if np.isfinite(q).any():
        best = float(np.nanmax(q))
        for i in np.nonzero(np.isfinite(q) & (q < best - margin))[0]:
            keep[i] = False
            why[int(i)] = f"fit quality {q[i]:.3f} below the best frame's {best:.3f} - {margin:g}"
    if keep.sum() >= 3:
        for name, vals in values.items():
            v = np.asarray(vals, dtype=np.float64)
            if v.shape != (n,):
                raise ValueError(f"{name}: {v.shape} values for {n} frames")
            ok = keep & np.isfinite(v)
            if ok.sum() < 3:
                continue
            med = float(np.median(v[ok]))
            limit = max(mads * 1.4826 * float(np.median(np.abs(v[ok] - med))), floor)
            for i in np.nonzero(ok & (np.abs(v - med) > limit))[0]:
                keep[i] = False
                why.setdefault(int(i), f"{name} {v[i]:.3f} m is {abs(v[i] - med):.3f} m from the median "
                                       f"{med:.3f} (limit {limit:.3f})")
    return keep, sorted(why.items())
