"""Linear blend skinning of MakeHuman bodies, driven by the 35-angle pose of the 15-part skeleton.

The MakeHuman rig's 163 bone weights (``weights.default.json``) are summed per part (the
DESIGN.md grouping, :func:`skeleton.part_weights`), and each part moves rigidly with the
skeleton's forward kinematics. So bones inside a part move rigidly with it, and the blend
between two parts is the rig's own blend between their bones (around knees, elbows, hips,
shoulders, neck). A vertex goes to ``sum_p w_vp (R_p x_v + t_p)`` (``R_p, t_p`` from
:func:`skeleton.part_transforms`). Units: meters, world frame.
"""

from __future__ import annotations

import numpy as np

from . import skeleton


def skin(vertices_rest, R, t, weights):
    """Blend per-part rigid transforms.

    Parameters
    ----------
    vertices_rest : (V, 3) or (..., V, 3) float, meters, world frame
    R : (..., 15, 3, 3) float, part rotations
    t : (..., 15, 3) float, part translations, meters
    weights : (V, 15) float, rows sum to 1

    Returns
    -------
    (..., V, 3) float64
    """
    x = np.asarray(vertices_rest, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    if x.shape[-1] != 3 or w.shape != (x.shape[-2], skeleton.N_PARTS):
        raise ValueError(f"vertices_rest (..., V, 3) and weights (V, {skeleton.N_PARTS}) "
                         f"must agree; got {x.shape} and {w.shape}")
    # A_v = sum_p w_vp R_p ;  b_v = sum_p w_vp t_p
    A = np.einsum("vp,...pij->...vij", w, R)
    b = np.einsum("vp,...pi->...vi", w, t)
    # x'_v = A_v x_v + b_v
    return np.einsum("...vij,...vj->...vi", A, x) + b


def pose_body(vertices_rest, pose, translation=None, joints_rest=None):
    """Pose a MakeHuman body by linear blend skinning.

    Parameters
    ----------
    vertices_rest : (V, 3) float, meters, world frame; V = 19158 (all vertices of a body from
        :func:`bodies.body_vertices`) or 13380 (its body group; then ``joints_rest`` is needed)
    pose : (P,) or (N, P) float, radians (``skeleton.POSE_NAMES``)
    translation : (3,) or (N, 3) float, optional, pelvis displacement, meters
    joints_rest : (15, 3) float, optional
        Rest part pivots; default: from the body's own helper vertices
        (:func:`skeleton.rest_joints`, needs V = 19158).

    Returns
    -------
    (V, 3) or (N, V, 3) float64, posed vertices, meters, world frame
    """
    x = np.asarray(vertices_rest, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"vertices_rest must be (V, 3); got {x.shape}")
    W = skeleton.part_weights()
    if x.shape[0] > W.shape[0]:
        raise ValueError(f"vertices_rest has {x.shape[0]} vertices; at most {W.shape[0]}")
    if joints_rest is None:
        if x.shape[0] != W.shape[0]:
            raise ValueError(f"joints_rest is needed for a body of {x.shape[0]} vertices "
                             f"(only {W.shape[0]} vertices carry the joint cubes)")
        joints_rest = skeleton.rest_joints(x)[0]
    R, t = skeleton.part_transforms(pose, joints_rest, translation)
    return skin(x, R, t, W[: x.shape[0]])
