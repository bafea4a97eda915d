"""The recovered shape placed in a T-pose (paper Fig. 9), standing on the floor."""

from __future__ import annotations

import numpy as np

from scapecap.fit.frame import named_joints


def tpose_pose(model) -> np.ndarray:
    """(P,) radians: the model's T-pose angles.

    ``model.tpose_pose`` if the model has one, else the skeleton's ``tpose_angles()`` (arms
    horizontal, straight, sideways) when the model uses the 15-part skeleton, else zeros.
    """
    own = getattr(model, "tpose_pose", None)
    if own is not None:
        return np.asarray(own() if callable(own) else own, dtype=np.float64)
    try:
        from scapecap.body import skeleton

        if int(model.n_dof) == skeleton.N_POSE:
            return np.asarray(skeleton.tpose_angles(), dtype=np.float64)
    except Exception:  # noqa: BLE001 - no assets or another skeleton: fall back to the rest pose
        pass
    return np.zeros(int(model.n_dof))


def tpose_mesh(model, beta, pose=None):
    """T-pose mesh of a shape and its joints, shifted so that the lowest vertex is on z = 0.

    Returns
    -------
    vertices : (V, 3) float64, meters, world frame; joints : {name: (3,)} in the same frame.
    """
    pose = tpose_pose(model) if pose is None else np.asarray(pose, dtype=np.float64)
    beta = np.asarray(beta, dtype=np.float64)
    t = np.zeros(3)
    v = np.asarray(model.mesh(beta, pose, t), dtype=np.float64)
    shift = np.array([0.0, 0.0, -v[:, 2].min()])
    joints = {k: (np.asarray(p) + shift).tolist() for k, p in named_joints(model, beta, pose, t).items()}
    return v + shift, joints
