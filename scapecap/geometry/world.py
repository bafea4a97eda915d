"""The world frame of a calibration: which way is up, and re-expressing cameras in a z-up frame.

scapecap works in a world with +Z up and the floor at z = 0 (DESIGN.md). Calibrations from other
tools often use another frame: +Y up (Blender exports, many mocap tools), or the first camera's
own frame (Anipose without a board on the floor, y down). This module finds the up direction
from the cameras alone and moves cameras to a z-up frame; the floor height comes from the
subject's visual hull (:func:`scapecap.track.visual_hull.floor_height`).

Up from the cameras: studio cameras stand upright (no roll), so each camera's x axis (its image
rows) is horizontal and the up direction is the one orthogonal to all of them: the right
singular vector of the stacked x axes with the smallest singular value. That holds whatever the
cameras' pitch. When the x axes do not span the horizontal plane (all cameras parallel, or one
camera) the mean of the cameras' image-up directions, made orthogonal to the x axes, is used
instead (then a camera's pitch reads as a tilt of the world). The sign is the one that points
image-up in the cameras on the whole. :func:`upright_up` gives that direction only where the
rig is clearly one of upright cameras (:func:`scapecap.io.take.world_turn`, which turns other
worlds to +Z up for tracking and fitting, and ``--up auto`` use it).
"""

from __future__ import annotations

import numpy as np

from scapecap.geometry.rotations import cross_matrices

#: Smallest ratio of a singular value of the stacked camera x axes to the largest for its
#: direction to count as spread over (two such: up is orthogonal to all axes; one: the axes are
#: nearly parallel, and up is their mean image-up made orthogonal to them). A fan of cameras
#: 40 degrees wide gives about 0.25; a degree of roll in parallel cameras about 0.02.
SPREAD_MIN = 0.1
#: Largest ratio of the smallest to the middle singular value of the stacked x axes for a rig
#: to count as upright cameras (:func:`upright_up`). A ring of 4 with random rolls of 3 degrees
#: rms gave 0.048 (median of 20 draws, at most 0.108), 5 degrees 0.081 (at most 0.181); a ring
#: of cameras on their side 1.
UPRIGHT_RESIDUAL_MAX = 0.15
#: Largest angle (degrees) between the cameras' up and +Z for a calibration to count as z-up.
Z_UP_MAX_DEG = 30.0

AXES = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0), "+z": (0, 0, 1), "-z": (0, 0, -1)}


def cameras_up(cameras) -> np.ndarray:
    """The world up direction seen by a rig of upright cameras (module docstring).

    cameras : sequence of Camera (``R`` world -> camera). Returns (3,) float64, unit, world frame.
    """
    rot = np.array([np.asarray(c.R, dtype=np.float64) for c in cameras])
    if rot.size == 0:
        raise ValueError("need at least one camera")
    image_up = -rot[:, 1]  # (C, 3): each camera's image-up direction (-y_cam) in the world
    x_axes = rot[:, 0]  # (C, 3): each camera's image-row direction in the world
    _, s, vt = np.linalg.svd(x_axes)
    spanned = vt[: len(s)][s >= SPREAD_MIN * s[0]]  # directions the x axes spread over
    if len(spanned) >= 2:
        up = vt[-1]  # orthogonal to every x axis (least squares)
    else:  # parallel x axes: their mean image-up, made orthogonal to them
        up = image_up.sum(axis=0)
        up = up - spanned.T @ (spanned @ up)
    n = float(np.linalg.norm(up))
    if n < 1e-9:
        raise ValueError("the cameras' orientations give no up direction")
    up = up / n
    if float(np.sum(image_up @ up)) < 0:
        up = -up
    return up


def upright_up(cameras) -> np.ndarray | None:
    """The up direction where the rig is confidently one of upright cameras, else None.

    Confident: the cameras' x axes spread over two directions (:data:`SPREAD_MIN`) and a third
    direction is clearly orthogonal to all of them (smallest singular value at most
    :data:`UPRIGHT_RESIDUAL_MAX` of the middle one; rolls of a few degrees). A rig of cameras on
    their side (portrait), a mix of both, or a single camera gives None: their rotations alone do
    not say which way is up. Returns (3,) unit, world frame, signed as :func:`cameras_up`.
    """
    rot = np.array([np.asarray(c.R, dtype=np.float64) for c in cameras])
    if len(rot) < 2:
        return None
    s = np.linalg.svd(rot[:, 0], compute_uv=False)
    if s[1] < SPREAD_MIN * s[0] or s[2] > UPRIGHT_RESIDUAL_MAX * s[1]:
        return None
    return cameras_up(cameras)


def angle_deg(a, b) -> float:
    """Angle between two (3,) vectors, degrees."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    c = float(a @ b) / max(float(np.linalg.norm(a) * np.linalg.norm(b)), 1e-300)
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def nearest_axis(v) -> str:
    """The signed world axis nearest a (3,) direction: '+x', '-x', ..., '-z'."""
    v = np.asarray(v, float)
    return max(AXES, key=lambda k: float(np.dot(AXES[k], v)))


def rotation_between(a, b) -> np.ndarray:
    """The smallest rotation taking direction ``a`` to ``b`` ((3,) each, any length) -> (3, 3).

    Antiparallel directions turn by 180 degrees about an axis orthogonal to ``a``.
    """
    a = np.asarray(a, float) / np.linalg.norm(a)
    b = np.asarray(b, float) / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(a @ b)
    if c < -1.0 + 1e-12:
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    k = cross_matrices(v)
    return np.eye(3) + k + k @ k / (1.0 + c)  # Rodrigues with sin = |v|, cos = c


def transform_cameras(cameras, rotation, translation) -> list:
    """The cameras re-expressed in a new world frame ``x_new = rotation @ x_old + translation``.

    rotation : (3, 3) proper rotation; translation : (3,) meters. A camera ``x_cam = R x + t``
    becomes ``R' = R rotation^T``, ``t' = t - R' translation`` (same images, same pixels).
    """
    rw = np.asarray(rotation, dtype=np.float64)
    tw = np.asarray(translation, dtype=np.float64).reshape(3)
    if rw.shape != (3, 3) or abs(np.linalg.det(rw) - 1.0) > 1e-6:
        raise ValueError(f"rotation must be a (3, 3) proper rotation; got shape {rw.shape}")
    out = []
    for c in cameras:
        r = np.asarray(c.R) @ rw.T
        out.append(c.replace(R=r, t=np.asarray(c.t) - r @ tw))
    return out


def convergence_point(cameras) -> np.ndarray:
    """(3,) the point nearest all optical axes (least squares), world frame, meters.

    Where the rig looks: the subject's usual place. Parallel axes (no unique point) give the
    point nearest the cameras' mean centre among the least-squares solutions.
    """
    a = np.zeros((3, 3))
    rhs = np.zeros(3)
    for c in cameras:
        d = np.asarray(c.R[2], float)  # optical axis in the world
        p = np.eye(3) - np.outer(d, d)  # projector orthogonal to the axis
        a += p
        rhs += p @ c.center
    centre = np.mean([c.center for c in cameras], axis=0)
    sol, *_ = np.linalg.lstsq(a, rhs - a @ centre, rcond=1e-6)
    return centre + sol
