"""Pictures of the fit, drawn with OpenCV: the Fig. 5 overlays and the Fig. 8 convergence plot.

Pure functions returning (H, W, 3) uint8 BGR images; files are written by the caller.
"""

from __future__ import annotations

import cv2
import numpy as np

from scapecap.render.overlay import outline_over_frame, overlap_image, tile

#: BGR colours of the convergence curves, cycled.
CURVE_COLOURS = ((200, 80, 0), (0, 140, 255), (40, 170, 40), (0, 0, 220), (180, 0, 180), (160, 160, 0),
                 (90, 90, 90), (0, 90, 160))


def fit_overlay(frames, observed, models, cameras, names=None, max_width: int = 1600) -> np.ndarray:
    """Fig. 5 for one frame: per view the model outline over the RGB frame (top row, where a
    frame exists) and the overlap of observed (red) and model (blue) silhouettes, yellow where
    both (bottom row).

    Parameters
    ----------
    frames : list of (H, W, 3) uint8 BGR or None, per view (as recorded, distorted).
    observed, models : list of (h, w) bool, per view, ideal (undistorted) images of the same scale.
    cameras : list of Camera (full resolution), per view, to distort the outline.
    names : list of str or None, labels.
    max_width : int, the result is scaled down to at most this width.
    """
    top, bottom = [], []
    for k, (o, m) in enumerate(zip(observed, models)):
        img = overlap_image(o, m)
        bottom.append(img)
        f = frames[k] if frames is not None else None
        if f is not None:
            top.append(cv2.resize(outline_over_frame(f, m, cameras[k]), (img.shape[1], img.shape[0]),
                                  interpolation=cv2.INTER_AREA))
    cells = top + bottom if len(top) == len(bottom) else bottom
    labels = (list(names) * 2 if names is not None and cells is not bottom else names)
    out = tile(cells, cols=len(bottom), labels=labels)
    if out.shape[1] > max_width:
        s = max_width / out.shape[1]
        out = cv2.resize(out, (max_width, int(round(out.shape[0] * s))), interpolation=cv2.INTER_AREA)
    return out


def _nice_ticks(lo: float, hi: float, n: int = 5) -> np.ndarray:
    span = max(hi - lo, 1e-12)
    step = 10 ** np.floor(np.log10(span / n))
    for m in (1, 2, 5, 10):
        if span / (m * step) <= n:
            step *= m
            break
    return np.arange(np.ceil(lo / step) * step, hi + 0.5 * step, step)


def convergence_plot(curves: dict, size_wh=(900, 560), title: str = "cost against likelihood evaluations",
                     log: bool | None = None) -> np.ndarray:
    """Fig. 8-style plot: best cost so far against evaluations, one polyline per frame.

    Parameters
    ----------
    curves : {label: (K, 2) array-like of (evaluations, cost)}.
    size_wh : (width, height) pixels.
    log : bool or None, logarithmic cost axis (None: when the costs span more than a decade).
    """
    w, h = int(size_wh[0]), int(size_wh[1])
    img = np.full((h, w, 3), 255, np.uint8)
    left, right, top, bottom = 80, 150, 40, 50
    pts = [np.asarray(c, float).reshape(-1, 2) for c in curves.values() if len(c)]
    pts = [p[np.isfinite(p).all(axis=1)] for p in pts]
    if log is None:
        allc = np.concatenate([p[:, 1] for p in pts]) if pts else np.ones(1)
        pos = allc[allc > 0]
        log = bool(pos.size and pos.max() / pos.min() > 10)
    if log:
        pts = [np.stack([p[:, 0], np.log10(np.maximum(p[:, 1], 1e-300))], axis=1) for p in pts]
        title = title + " (log scale)"
    cv2.putText(img, title, (left, 25), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    if not pts:
        return img
    allp = np.concatenate(pts)
    x0, x1 = 0.0, max(allp[:, 0].max(), 1.0)
    if log:
        y0, y1 = np.floor(allp[:, 1].min() * 4) / 4, np.ceil(allp[:, 1].max() * 4) / 4 + 1e-9
    else:
        y0, y1 = min(allp[:, 1].min(), 0.0), allp[:, 1].max() * 1.05 + 1e-12
    pw, ph = w - left - right, h - top - bottom

    def to_px(p):
        return np.stack([left + (p[:, 0] - x0) / (x1 - x0) * pw, top + ph - (p[:, 1] - y0) / (y1 - y0) * ph], axis=1)

    cv2.rectangle(img, (left, top), (left + pw, top + ph), (0, 0, 0), 1)
    for xv in _nice_ticks(x0, x1):
        px = int(round(left + (xv - x0) / (x1 - x0) * pw))
        cv2.line(img, (px, top + ph), (px, top + ph + 5), (0, 0, 0), 1)
        cv2.putText(img, f"{xv:g}", (px - 15, top + ph + 20), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    for yv in _nice_ticks(y0, y1):
        py = int(round(top + ph - (yv - y0) / (y1 - y0) * ph))
        cv2.line(img, (left - 5, py), (left, py), (0, 0, 0), 1)
        label = f"{10 ** yv:.2g}" if log else f"{yv:.3g}"
        cv2.putText(img, label, (5, py + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "evaluations", (left + pw // 2 - 40, h - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1,
                cv2.LINE_AA)
    for k, (label, p) in enumerate(zip(curves.keys(), pts)):
        col = CURVE_COLOURS[k % len(CURVE_COLOURS)]
        q = np.round(to_px(p)).astype(np.int32)
        cv2.polylines(img, [q.reshape(-1, 1, 2)], False, col, 2, cv2.LINE_AA)
        if k < 20:
            ly = top + 15 + 18 * k
            cv2.line(img, (left + pw + 10, ly), (left + pw + 30, ly), col, 2)
            cv2.putText(img, str(label)[:14], (left + pw + 35, ly + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1,
                        cv2.LINE_AA)
    return img
