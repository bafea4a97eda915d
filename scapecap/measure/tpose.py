"""The recovered shape placed in a T-pose (paper Fig. 9), standing on the floor."""

from __future__ import annotations

import numpy as np

from scapecap.fit.frame import named_joints


def tpose_pose(model, beta=None) -> np.ndarray:
    """(P,) radians: the T-pose angles of a shape (arms horizontal, straight, sideways).

    ``model.tpose_pose`` if the model has one; else, for the 15-part skeleton, the skeleton's
    ``tpose_angles`` solved on this shape's own rest joints (``model.rest_joints(beta)``, no
    assets needed); else zeros (the rest pose).
    """
    own = getattr(model, "tpose_pose", None)
    if own is not None:
        return np.asarray(own() if callable(own) else own, dtype=np.float64)
    try:
        from scapecap.body import skeleton

        if int(model.n_dof) == skeleton.N_POSE and hasattr(model, "rest_joints"):
            b = np.zeros(int(model.n_betas)) if beta is None else np.asarray(beta, dtype=np.float64)
            joints = np.asarray(model.rest_joints(b[None])[0], dtype=np.float64)[: skeleton.N_PARTS]
            return np.asarray(skeleton.tpose_angles(joints), dtype=np.float64)
    except Exception:  # noqa: BLE001 - another skeleton: fall back to the rest pose
        pass
    return np.zeros(int(model.n_dof))


def tpose_mesh(model, beta, pose=None):
    """T-pose mesh of a shape and its joints, shifted so that the lowest vertex is on z = 0.

    Returns
    -------
    vertices : (V, 3) float64, meters, world frame; joints : {name: (3,)} in the same frame.
    """
    beta = np.asarray(beta, dtype=np.float64)
    pose = tpose_pose(model, beta) if pose is None else np.asarray(pose, dtype=np.float64)
    t = np.zeros(3)
    v = np.asarray(model.mesh(beta, pose, t), dtype=np.float64)
    shift = np.array([0.0, 0.0, -v[:, 2].min()])
    joints = {k: (np.asarray(p) + shift).tolist() for k, p in named_joints(model, beta, pose, t).items()}
    return v + shift, joints
