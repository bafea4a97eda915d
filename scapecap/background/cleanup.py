"""Binary mask clean-up: median filter, opening, closing, hole filling, largest components."""

from __future__ import annotations

import cv2
import numpy as np


def _disk(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def fill_small_holes(mask: np.ndarray, max_fraction: float) -> np.ndarray:
    """Fill enclosed background regions smaller than ``max_fraction`` of the foreground area.

    Parameters
    ----------
    mask : (H, W) uint8, 0 or 255
    max_fraction : float
        Holes up to ``max_fraction * foreground area`` pixels are filled.

    Returns
    -------
    (H, W) uint8, 0 or 255
    """
    if max_fraction <= 0:
        return mask
    box = _bbox(mask, 1)
    if box is None:
        return mask
    y0, y1, x0, x1 = box
    crop = mask[y0:y1, x0:x1]
    # pad by one background pixel so that everything outside the silhouette is one component
    inv = cv2.copyMakeBorder(cv2.compare(crop, 0, cv2.CMP_EQ), 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=255)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(inv, connectivity=4)
    if n <= 2:
        return mask
    area = int(np.count_nonzero(crop))
    outside = labels[0, 0]
    fill = stats[:, cv2.CC_STAT_AREA] <= max_fraction * area
    fill[0] = False  # label 0: the foreground itself
    fill[outside] = False
    if not fill.any():
        return mask
    out = mask.copy()
    lut = np.where(fill, 255, 0).astype(np.uint8)
    out[y0:y1, x0:x1] |= lut.take(labels[1:-1, 1:-1])
    return out


def _bbox(mask: np.ndarray, margin: int):
    """(y0, y1, x0, x1) of the non-zero pixels grown by ``margin`` and clipped; None if empty."""
    x, y, bw, bh = cv2.boundingRect(mask)
    if bw == 0 or bh == 0:
        return None
    h, w = mask.shape
    return (max(0, y - margin), min(h, y + bh + margin), max(0, x - margin), min(w, x + bw + margin))


def keep_largest(mask: np.ndarray, keep_fraction: float, min_area: int) -> np.ndarray:
    """Keep the connected components (8-connected) of at least ``keep_fraction`` of the largest.

    Parameters
    ----------
    mask : (H, W) uint8, 0 or 255
    keep_fraction : float in [0, 1]
    min_area : int, pixels

    Returns
    -------
    (H, W) uint8, 0 or 255
    """
    out = np.zeros_like(mask)
    box = _bbox(mask, 0)
    if box is None:
        return out
    y0, y1, x0, x1 = box
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask[y0:y1, x0:x1], connectivity=8)  # non-zero = set
    if n <= 1:
        return out
    areas = stats[1:, cv2.CC_STAT_AREA]
    limit = max(float(min_area), keep_fraction * float(areas.max()))
    keep = np.zeros(n, bool)
    keep[1:] = areas >= limit
    out[y0:y1, x0:x1] = np.where(keep, 255, 0).astype(np.uint8).take(labels)
    return out


def clean_mask(raw: np.ndarray, median: int = 1, open_px: int = 0, close_px: int = 0,
               max_hole: float = 0.01, keep_fraction: float = 0.05, min_area: int = 50) -> np.ndarray:
    """Turn a raw per-pixel foreground into a silhouette.

    Order: median filter (edge-preserving speck removal), opening, closing, the largest
    component(s), hole filling.

    Parameters
    ----------
    raw : (H, W) bool or uint8 (non-zero = foreground)
    median, open_px, close_px, max_hole, keep_fraction, min_area :
        See :class:`scapecap.background.model.Thresholds`.

    Returns
    -------
    (H, W) uint8, 0 or 255
    """
    raw = np.asarray(raw)
    if raw.ndim != 2:
        raise ValueError(f"raw must be (H, W); got {raw.shape}")
    m = raw.view(np.uint8) * np.uint8(255) if raw.dtype == bool else np.where(raw > 0, 255, 0).astype(np.uint8)
    if median > 1:
        m = cv2.medianBlur(m, median)
    if open_px > 0:
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, _disk(open_px))
    if close_px > 0:
        # pad so that the closing does not glue the mask to the image border
        p = close_px + 1
        big = cv2.copyMakeBorder(m, p, p, p, p, cv2.BORDER_CONSTANT, value=0)
        m = cv2.morphologyEx(big, cv2.MORPH_CLOSE, _disk(close_px))[p:-p, p:-p]
    m = keep_largest(m, keep_fraction, min_area)
    m = fill_small_holes(m, max_hole)
    return m
