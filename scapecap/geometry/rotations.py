"""Rotation helpers shared by the stages (Rodrigues' formula, angle wrapping)."""

from __future__ import annotations

import numpy as np


def cross_matrices(v: np.ndarray) -> np.ndarray:
    """(..., 3) vectors -> (..., 3, 3) cross-product matrices ``[v]x``."""
    k = np.zeros(v.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2] = -v[..., 2], v[..., 1]
    k[..., 1, 0], k[..., 1, 2] = v[..., 2], -v[..., 0]
    k[..., 2, 0], k[..., 2, 1] = -v[..., 1], v[..., 0]
    return k


def rodrigues(axes: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Rotation matrices about unit axes.

    Parameters
    ----------
    axes : (..., 3) float, unit vectors
    angles : (...) float, radians (broadcast with ``axes[..., 0]``)

    Returns
    -------
    (..., 3, 3) float64
    """
    k = cross_matrices(np.asarray(axes, dtype=np.float64))
    th = np.asarray(angles, dtype=np.float64)[..., None, None]
    # R = I + sin(th) K + (1 - cos(th)) K^2
    return np.eye(3) + np.sin(th) * k + (1 - np.cos(th)) * (k @ k)


def rotvec_matrices(rotvecs: np.ndarray) -> np.ndarray:
    """Rotation vectors (axis times angle, radians) ``(..., 3)`` -> matrices ``(..., 3, 3)``.

    ``R = I + (sin t / t) [r]x + ((1 - cos t) / t^2) [r]x^2`` with t = |r|, and its limit
    ``I + [r]x + [r]x^2 / 2`` for t < 1e-12.
    """
    r = np.asarray(rotvecs, dtype=np.float64)
    th = np.linalg.norm(r, axis=-1)[..., None, None]
    k = cross_matrices(r)
    small = th < 1e-12
    safe = np.where(small, 1.0, th)
    s = np.where(small, 1.0, np.sin(safe) / safe)
    c = np.where(small, 0.5, (1 - np.cos(safe)) / safe**2)
    return np.eye(3) + s * k + c * (k @ k)


def wrap_angle(a):
    """Angles (any shape, radians) wrapped into [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi
