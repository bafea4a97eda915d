"""A picture sheet of a SCAPE model: part segmentation, shape components, a few poses.

A small orthographic rasterizer (painter's algorithm, flat shading, one ``cv2.fillConvexPoly``
per triangle, so no even-odd holes) is enough for a documentation picture.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

__all__ = ["render_orthographic", "part_colors", "model_sheet", "write_sheet"]


def part_colors(n):
    """``n`` distinct RGB colours ``(n, 3)`` uint8 (HSV wheel, alternating value)."""
    h = (np.arange(n) * 0.61803398875) % 1.0
    hsv = np.stack([h * 180, np.full(n, 170), np.where(np.arange(n) % 2, 255, 200)], 1)
    return cv2.cvtColor(hsv.astype(np.uint8)[None], cv2.COLOR_HSV2RGB)[0]


def render_orthographic(vertices, faces, face_colors=None, size_wh=(200, 320), view="front",
                        bounds=None, background=255):
    """Render a mesh orthographically with flat shading.

    Parameters
    ----------
    vertices : (V, 3) float, meters, world frame (+Z up).
    faces : (F, 3) int
    face_colors : (F, 3) uint8 RGB or None (light grey).
    size_wh : (width, height) pixels.
    view : "front" (looking along +Y, the body faces -Y), "side" (looking along -X) or "back".
    bounds : ((xmin, zmin), (xmax, zmax)) in view coordinates or None (fit the mesh).

    Returns
    -------
    image : (H, W, 3) uint8 RGB
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if view == "front":
        u, depth = v[:, 0], v[:, 1]
    elif view == "back":
        u, depth = -v[:, 0], -v[:, 1]
    elif view == "side":
        u, depth = -v[:, 1], -v[:, 0]
    else:
        raise ValueError(f"view must be 'front', 'side' or 'back'; got {view!r}")
    up = v[:, 2]
    w, h = size_wh
    if bounds is None:
        lo = np.array([u.min(), up.min()])
        hi = np.array([u.max(), up.max()])
    else:  # shared scale and vertical range; horizontally centred on this mesh
        lo, hi = np.asarray(bounds[0], float), np.asarray(bounds[1], float)
        u = u - (u.min() + u.max()) / 2
    s = 0.92 * min(w / max(hi[0] - lo[0], 1e-9), h / max(hi[1] - lo[1], 1e-9))
    c = (lo + hi) / 2
    px = np.column_stack([(u - c[0]) * s + w / 2, h / 2 - (up - c[1]) * s])
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n /= np.maximum(np.linalg.norm(n, axis=1), 1e-30)[:, None]
    light = np.array([0.3, -0.8, 0.5]) if view != "side" else np.array([-0.8, -0.3, 0.5])
    if view == "back":
        light = np.array([-0.3, 0.8, 0.5])
    shade = 0.35 + 0.65 * np.abs(n @ (light / np.linalg.norm(light)))
    col = np.full((len(f), 3), 200.0) if face_colors is None else np.asarray(face_colors, float)
    col = np.clip(col * shade[:, None], 0, 255).astype(np.uint8)
    img = np.full((h, w, 3), background, np.uint8)
    order = np.argsort(-depth[f].mean(1))  # far first; nearer triangles paint over
    pts = np.round(px[f] * 4).astype(np.int32)  # 2 fractional bits
    for i in order:
        cv2.fillConvexPoly(img, pts[i], col[i].tolist(), lineType=cv2.LINE_AA, shift=2)
    return img


def _bounds(meshes):
    """Common front-view bounds ((umin, zmin), (umax, zmax)) of several meshes, centred per mesh
    horizontally so each panel shows its own body at the shared scale."""
    w = max(float(np.ptp(m[:, 0])) for m in meshes)
    zlo = min(float(m[:, 2].min()) for m in meshes)
    zhi = max(float(m[:, 2].max()) for m in meshes)
    return None if w == 0 else ((-w / 2, zlo), (w / 2, zhi))


def _label(img, text):
    cv2.putText(img, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def model_sheet(model, poses=None, n_components=3, panel_wh=(160, 260)):
    """The sheet image: segmentation (front, side, back), components at -/+3 sigma, poses.

    Parameters
    ----------
    model : ScapeModel
    poses : (K, n_dof) float or None (a few poses from the skeleton's limits).

    Returns
    -------
    image : (H, W, 3) uint8 RGB
    """
    z = np.zeros(model.n_betas)
    cols = part_colors(model.n_parts)[model.face_parts]
    rest = model.tpose(z)
    rows = []
    row = [_label(render_orthographic(rest, model.faces, cols, panel_wh, vw), f"parts ({vw})")
           for vw in ("front", "side", "back")]
    if model.lowres is not None:
        lo = model.lowres
        lc = part_colors(model.n_parts)[lo.face_parts]
        row.append(_label(render_orthographic(lo.tpose(np.zeros(lo.n_betas)), lo.faces, lc, panel_wh),
                          f"low-res {lo.n_faces} tri"))
    rows.append(row)
    shapes, names = [], []
    for k in range(min(n_components, model.n_betas)):
        for sgn in (-3, 3):
            b = z.copy()
            b[k] = sgn * model.beta_std[k]
            shapes.append(model.tpose(b))
            names.append(f"beta{k} {sgn:+d} sd")
    bounds = _bounds(shapes)  # one scale for the row: sizes stay comparable
    rows.append([_label(render_orthographic(m, model.faces, None, panel_wh, bounds=bounds), n)
                 for m, n in zip(shapes, names)])
    if poses is None:
        rng = np.random.default_rng(0)
        lo_, hi_ = model.pose_limits[:, 0], model.pose_limits[:, 1]
        poses = rng.uniform(0.5 * lo_, 0.5 * hi_, (4, model.n_dof))
        poses[:, :3] = 0.0
    meshes = model.meshes(np.zeros((len(poses), model.n_betas)), np.asarray(poses), np.zeros((len(poses), 3)))
    bounds = _bounds(meshes)
    rows.append([_label(render_orthographic(m, model.faces, None, panel_wh, bounds=bounds), f"pose {i}")
                 for i, m in enumerate(meshes)])
    width = max(len(r) for r in rows) * panel_wh[0]
    out = []
    for r in rows:
        img = np.concatenate(r, axis=1)
        pad = np.full((panel_wh[1], width - img.shape[1], 3), 255, np.uint8)
        out.append(np.concatenate([img, pad], axis=1))
    return np.concatenate(out, axis=0)


def write_sheet(model, path, poses=None):
    """Write the sheet as PNG (atomically); returns the path."""
    from scapecap.io.files import write_image

    img = model_sheet(model, poses=poses)
    return write_image(Path(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))


if __name__ == "__main__":  # pragma: no cover - `python -m scapecap.body.scape_sheet OUT.png [MODEL]`
    import sys

    from scapecap.body.model import ScapeModel

    out = sys.argv[1] if len(sys.argv) > 1 else "demo/scape_sheet.png"
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    write_sheet(ScapeModel.load(sys.argv[2] if len(sys.argv) > 2 else None), out)
