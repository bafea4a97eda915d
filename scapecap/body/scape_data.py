"""SCAPE training and validation data from the body stage's mesh sets (`scapecap.body.trainset`).

Adapts `trainset.pose_set` (the template body in >= 70 poses, linear blend skinning) and
`trainset.shape_set` (adult bodies in the rest pose) to a `learn.TrainingSet`, adding what the
learning uses besides the meshes: the skeleton's part rotations of every pose (forward
kinematics of the known joint angles), joint centres (15 part pivots, then the 15 named
joints) and the parts whose skinning weights reach each part. Held-out sets come from
`trainset` too (other seed domains and pose recipes). Meters, world frame (+Z up).
"""

from __future__ import annotations

import numpy as np

from scapecap.body import assets, skeleton, trainset
from scapecap.body.learn import TrainingSet, influence_neighbors

__all__ = ["training_set", "heldout_poses", "heldout_shapes", "heldout_posed_bodies"]


def _joints(ms):
    """Pivots then named joints of a MeshSet, posed: (N, 30, 3)."""
    _, piv = skeleton.forward_kinematics(ms.poses, ms.joints_rest, ms.translations)
    return np.concatenate([piv, ms.joints], axis=1)


def _stage(progress, name, lo, hi):
    if progress is None:
        return None
    return lambda done, total: progress(name, lo + (hi - lo) * done / max(total, 1))


def training_set(seed=0, n_poses=24, n_shapes=300, progress=None, pose_bodies=0, pose_body_poses=None):
    """The default training set.

    Parameters
    ----------
    seed : int
    n_poses : int, random poses added to the scripted ones of `trainset.train_poses`.
    n_shapes : int, adult bodies of the shape set.
    pose_bodies : int, the first bodies of the shape set also posed in the training poses (what
        the learning does with them: `learn.learn_arrays`).
    pose_body_poses : int or None, about how many of the K training poses each of them is shown
        in (at least that many; None: all). Body i gets the poses j with ``j % s == i % s``, ``s = K // pose_body_poses``,
        so that together they cover every pose while memory grows with their total only.
    progress : callable(stage, fraction) or None

    Returns
    -------
    TrainingSet
    """
    ps = trainset.pose_set(seed, n_poses, progress=_stage(progress, "pose set", 0.0, 0.3))
    ss = trainset.shape_set(n_shapes, seed, progress=_stage(progress, "shape set", 0.3, 1.0))
    k = len(ps)
    stride = 1 if pose_body_poses is None else max(1, k // max(1, int(pose_body_poses)))
    chosen = [np.flatnonzero(np.arange(k) % stride == i % stride) for i in range(pose_bodies)]
    sets = [ps] + [trainset._posed_set([b] * len(c), ps.poses[c], ps.translations[c])
                   for b, c in zip(ss.params[:pose_bodies], chosen)]
    pm = np.concatenate([m.vertices for m in sets])
    pj = np.concatenate([_joints(m) for m in sets])
    rot = np.concatenate([skeleton.forward_kinematics(m.poses, m.joints_rest, m.translations)[0] for m in sets])
    rest = np.asarray(ss.vertices[:pose_bodies], dtype=np.float64) if pose_bodies else None
    index = (np.repeat(np.arange(len(sets)) - 1, [len(m.poses) for m in sets])  # -1: the template
             if pose_bodies else None)
    faces = assets.base_mesh().body_faces
    vparts = skeleton.vertex_parts()
    neighbors = influence_neighbors(skeleton.PART_PARENTS, faces, vparts,
                                    skeleton.part_weights()[: assets.N_BODY_VERTICES])
    return TrainingSet(
        template=_template(),
        faces=faces, vertex_parts=vparts,
        parents=np.asarray(skeleton.PART_PARENTS), part_names=list(skeleton.PART_NAMES),
        pose_meshes=pm, shape_meshes=ss.vertices, shape_joints=_joints(ss),
        pose_rotations=rot, pose_joints=pj, pose_bodies=rest, pose_body_index=index,
        neighbors=neighbors, kinematics="makehuman15",
        source=(f"MakeHuman assets (anny 0.6.2 wheel, CC0) via scapecap.body.trainset: "
                f"{len(ps)} poses, {len(ss)} bodies, seed {seed}"),
    )


def _template():
    from scapecap.body import bodies

    return bodies.template()[0]


def heldout_poses(seed=0, n=12):
    """Held-out poses of the template body: ``poses (N, 35), meshes (N, 13380, 3), joints
    (N, 30, 3)`` (`trainset.heldout_pose_set`, N = 8 walking + n random)."""
    ms = trainset.heldout_pose_set(seed, n)
    return ms.poses, ms.vertices.astype(np.float64), _joints(ms)


def heldout_shapes(seed=0, n=20):
    """Held-out adult bodies in the rest pose: ``meshes (n, 13380, 3), joints (n, 30, 3)``."""
    ms = trainset.heldout_shape_set(n, seed)
    return ms.vertices.astype(np.float64), _joints(ms)


def heldout_posed_bodies(seed=0, n=6):
    """Held-out bodies in held-out poses with translations: ``rest meshes (n, V, 3), poses
    (n, 35), translations (n, 3), posed meshes (n, V, 3)``."""
    from scapecap.body import bodies

    ms = trainset.heldout_posed_bodies(n, seed)
    rest = bodies.body_vertices(list(ms.params))[:, : assets.N_BODY_VERTICES]
    return rest, ms.poses, ms.translations, ms.vertices.astype(np.float64)
