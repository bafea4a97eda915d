"""Training and validation meshes for the SCAPE model, generated from the MakeHuman assets.

- Pose set: MakeHuman's default body (the template) in random poses drawn inside the skeleton's
  joint limits, posed by linear blend skinning (`scapecap.body.lbs`), plus a few structured
  poses (walking, arms raised, squat, twists and bends).
- Shape set: random adults (`scapecap.body.bodies.sample_adult`, domain 'train') in the rest
  pose, standing on the floor.
- Held-out sets: other random poses and bodies (domain 'heldout'), never used in learning.

Everything is deterministic for a given seed. Meters, world frame (+Z up).
"""

from __future__ import annotations

import numpy as np

from scapecap.body import assets, bodies, lbs, skeleton
from scapecap.body.learn import TrainingSet, influence_neighbors

__all__ = ["random_poses", "structured_poses", "training_set", "heldout_poses", "heldout_shapes"]

_NB = assets.N_BODY_VERTICES


def random_poses(rng, n, spread=0.8):
    """Random pose vectors ``(n, 35)``, uniform in the central ``spread`` of each joint range
    (root orientation uniform in its full range)."""
    lim = skeleton.pose_limits()
    lo, hi = lim[:, 0], lim[:, 1]
    mid, half = (lo + hi) / 2, (hi - lo) / 2 * spread
    q = rng.uniform(mid - half, mid + half, (n, len(lo)))
    q[:, :3] = rng.uniform(lo[:3], hi[:3], (n, 3)) * 0.5
    return q


def structured_poses():
    """A few named poses ``(K, 35)``: walk phases, arms raised, squat, twists, bends, T-pose."""
    ix = skeleton.pose_index
    out = []

    def pose(**kw):
        q = np.zeros(skeleton.N_POSE)
        for k, v in kw.items():
            q[ix(k)] = v
        out.append(q)

    for ph in np.linspace(0, 2 * np.pi, 6, endpoint=False):
        s = np.sin(ph)
        pose(l_hip_flex=0.45 * s, r_hip_flex=-0.45 * s, l_knee_flex=0.6 * max(0, -s) + 0.1,
             r_knee_flex=0.6 * max(0, s) + 0.1, l_shoulder_flex=-0.4 * s, r_shoulder_flex=0.4 * s,
             l_elbow_flex=0.3, r_elbow_flex=0.3, torso_twist=0.1 * s)
    pose(l_shoulder_abd=2.0, r_shoulder_abd=2.0, l_elbow_flex=-0.6, r_elbow_flex=-0.6)
    pose(l_shoulder_flex=2.4, r_shoulder_flex=2.4)
    pose(l_hip_flex=1.6, r_hip_flex=1.6, l_knee_flex=2.1, r_knee_flex=2.1, l_ankle_flex=0.35,
         r_ankle_flex=0.35, torso_flex=0.5, l_shoulder_flex=1.4, r_shoulder_flex=1.4)
    pose(torso_twist=0.6, head_twist=0.8)
    pose(torso_twist=-0.6, head_twist=-0.8)
    pose(torso_flex=1.0, head_flex=0.5)
    pose(torso_lat=0.45, head_lat=0.4, l_shoulder_abd=1.2)
    pose(torso_lat=-0.45, head_lat=-0.4, r_shoulder_abd=1.2)
    out.append(skeleton.tpose_angles())
    return np.array(out)


def _template_body():
    v = bodies.default_body()
    piv, named = skeleton.rest_joints(v)
    return v[:_NB], piv, named


def _posed(template, piv, named, poses):
    meshes = lbs.pose_body(template, poses, joints_rest=piv)
    rot, c = skeleton.forward_kinematics(poses, piv)
    nj = skeleton.named_joints(poses, piv, named)
    return np.atleast_3d(meshes).reshape(len(poses), _NB, 3), rot, np.concatenate([c, nj], axis=1)


def _shapes(rng, n, kind):
    params = [bodies.sample_adult(rng, kind) for _ in range(n)]
    v = bodies.body_vertices(params)
    piv, named = skeleton.rest_joints(v)
    return v[:, :_NB].copy(), np.concatenate([piv, named], axis=1)


def training_set(seed=0, n_poses=80, n_shapes=300, progress=None):
    """The default training set.

    Parameters
    ----------
    seed : int
    n_poses : int, random poses (plus `structured_poses` and the rest pose).
    n_shapes : int, random adult bodies.
    progress : callable(stage, fraction) or None

    Returns
    -------
    TrainingSet with skeleton part rotations and joints (15 pivots + 15 named joints).
    """
    progress = progress or (lambda s, f: None)
    rng = np.random.default_rng(seed)
    template, piv, named = _template_body()
    poses = np.concatenate([np.zeros((1, skeleton.N_POSE)), structured_poses(),
                            random_poses(rng, n_poses)])
    progress("pose set", 0.0)
    pm, rot, pj = _posed(template, piv, named, poses)
    progress("shape set", 0.3)
    sm, sj = _shapes(rng, n_shapes, "train")
    progress("training set", 1.0)
    faces = assets.base_mesh().body_faces
    vparts = skeleton.vertex_parts()
    neighbors = influence_neighbors(skeleton.PART_PARENTS, faces, vparts, skeleton.part_weights()[:_NB])
    return TrainingSet(neighbors=neighbors,
        template=template, faces=faces, vertex_parts=skeleton.vertex_parts(),
        parents=np.asarray(skeleton.PART_PARENTS), part_names=list(skeleton.PART_NAMES),
        pose_meshes=pm, shape_meshes=sm, shape_joints=sj, pose_rotations=rot, pose_joints=pj,
        kinematics="makehuman15",
        source=f"MakeHuman assets (anny 0.6.2 wheel, CC0): {len(poses)} poses, {n_shapes} bodies, seed {seed}",
    )


def heldout_poses(seed=1, n=20, spread=0.8):
    """Held-out poses of the template body: ``poses (n, 35), meshes (n, 13380, 3), joints
    (n, 30, 3)`` (pivots then named joints)."""
    rng = np.random.default_rng([0x4E1D0, seed])
    template, piv, named = _template_body()
    poses = random_poses(rng, n, spread)
    pm, _, pj = _posed(template, piv, named, poses)
    return poses, pm, pj


def heldout_shapes(seed=1, n=20):
    """Held-out adult bodies in the rest pose: ``meshes (n, 13380, 3), joints (n, 30, 3)``."""
    return _shapes(np.random.default_rng(seed), n, "heldout")
