"""Pictures of a fit, as in the paper's Fig. 5 (pure functions returning uint8 BGR arrays).

- :func:`overlap_image`: observed silhouette red, model blue, overlap yellow, background black.
- :func:`tile`: several views side by side in one image.
- :func:`outline_over_frame`: the model's outline drawn over the camera's RGB (BGR) frame,
  moved from the renderer's ideal image into the distorted frame with the lens model.
"""

from __future__ import annotations

import cv2
import numpy as np

#: BGR colours.
RED = (0, 0, 255)
BLUE = (255, 0, 0)
YELLOW = (0, 255, 255)
BACKGROUND = (0, 0, 0)


def overlap_image(observed: np.ndarray, model: np.ndarray) -> np.ndarray:
    """Fig. 5 (middle row) for one view.

    observed, model : (H, W) bool (the same ideal image; either may be None = empty).
    Returns (H, W, 3) uint8 BGR: observed only red, model only blue, both yellow, else black.
    """
    ref = observed if observed is not None else model
    if ref is None:
        raise ValueError("need at least one of observed, model")
    shape = np.asarray(ref).shape
    obs = np.zeros(shape, bool) if observed is None else np.asarray(observed, bool)
    mod = np.zeros(shape, bool) if model is None else np.asarray(model, bool)
    if obs.shape != mod.shape or obs.ndim != 2:
        raise ValueError(f"observed and model must be the same (H, W); got {obs.shape} and {mod.shape}")
    img = np.empty(shape + (3,), np.uint8)
    img[:] = BACKGROUND
    img[obs & ~mod] = RED
    img[mod & ~obs] = BLUE
    img[obs & mod] = YELLOW
    return img


def tile(images, cols: int | None = None, pad: int = 4, labels=None) -> np.ndarray:
    """Tile BGR images (H_i, W_i, 3) uint8 into one grid image, row-major, padded with grey.

    cols defaults to ceil(sqrt(n)) (at most n); cells are the largest image size; ``labels`` (optional
    strings) are written at each cell's top-left corner.
    """
    imgs = [np.asarray(i) for i in images]
    if not imgs:
        raise ValueError("need at least one image")
    imgs = [cv2.cvtColor(i, cv2.COLOR_GRAY2BGR) if i.ndim == 2 else i for i in imgs]
    n = len(imgs)
    cols = int(np.ceil(np.sqrt(n))) if cols is None else max(1, min(int(cols), n))
    rows = int(np.ceil(n / cols))
    ch = max(i.shape[0] for i in imgs)
    cw = max(i.shape[1] for i in imgs)
    out = np.full((rows * ch + (rows + 1) * pad, cols * cw + (cols + 1) * pad, 3), 96, np.uint8)
    for k, im in enumerate(imgs):
        r, c = divmod(k, cols)
        y, x = pad + r * (ch + pad), pad + c * (cw + pad)
        out[y : y + im.shape[0], x : x + im.shape[1]] = im
        if labels is not None and k < len(labels) and labels[k]:
            cv2.putText(out, str(labels[k]), (x + 6, y + 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1,
                        cv2.LINE_AA)
    return out


def overlap_tiles(observed, models, names=None, cols: int | None = None) -> np.ndarray:
    """Fig. 5 for all views: :func:`overlap_image` per view (None views skipped), tiled."""
    cells, labels = [], []
    for k, (o, m) in enumerate(zip(observed, models)):
        if o is None and m is None:
            continue
        cells.append(overlap_image(o, m))
        labels.append(names[k] if names is not None else None)
    return tile(cells, cols=cols, labels=labels)


def _distort_pixels(camera, ideal_px: np.ndarray) -> np.ndarray:
    """Ideal (undistorted) pixels -> distorted pixels of the same camera: (N, 2) -> (N, 2)."""
    K = camera.K
    y = (ideal_px[:, 1] - K[1, 2]) / K[1, 1]
    x = (ideal_px[:, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
    d = camera.distort_normalized(np.stack([x, y], axis=-1))
    return np.stack([K[0, 0] * d[:, 0] + K[0, 1] * d[:, 1] + K[0, 2], K[1, 1] * d[:, 1] + K[1, 2]], axis=-1)


def outline_over_frame(frame: np.ndarray, model: np.ndarray, camera=None, color=BLUE, thickness: int = 2) -> np.ndarray:
    """The model silhouette's outline drawn over a camera frame (Fig. 5, top row).

    Parameters
    ----------
    frame : (H, W, 3) uint8 BGR (or (H, W) grey), the frame as recorded (distorted).
    model : (h, w) bool, the rendered silhouette (ideal image of ``camera``, possibly at a
        coarser scale: the outline is scaled to the frame).
    camera : Camera, optional
        The frame's full-resolution camera; when it has lens distortion the outline is distorted
        to match the frame. None: drawn as is.
    color : BGR tuple. thickness : int, pixels.

    Returns
    -------
    (H, W, 3) uint8 BGR, a new image.
    """
    img = np.asarray(frame)
    img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img.copy()
    m = np.asarray(model, bool).astype(np.uint8)
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    sx, sy = img.shape[1] / m.shape[1], img.shape[0] / m.shape[0]
    polys = []
    for c in contours:
        p = c[:, 0, :].astype(np.float64)
        p = np.stack([sx * (p[:, 0] + 0.5) - 0.5, sy * (p[:, 1] + 0.5) - 0.5], axis=-1)  # Camera.scaled inverse
        if camera is not None and camera.has_distortion:
            p = _distort_pixels(camera, p)
        polys.append(np.round(p).astype(np.int32).reshape(-1, 1, 2))
    cv2.polylines(img, polys, True, color, thickness, cv2.LINE_AA)
    return img
