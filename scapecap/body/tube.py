"""A synthetic articulated tube: a small, exact training set for the SCAPE maths and its tests.

A closed cylinder along +Z made of ``n_parts`` segments in a chain, posed by linear blend
skinning with smooth weights around the joints (so the pose deformations are non-rigid, as in
the skinned MakeHuman pose set) and reshaped by smooth radius and length changes.
"""

from __future__ import annotations

import numpy as np

from scapecap.body.model import AxisAngleKinematics

__all__ = ["tube_template", "tube_pose", "tube_shape", "tube_dataset"]


def tube_template(n_parts=3, length=0.9, radius=0.05, n_rings=46, n_around=20):
    """Template tube.

    Returns
    -------
    vertices : (V, 3) float64, meters; faces : (F, 3) int64 (outward, closed);
    vertex_parts : (V,) int64; parents : (P,) int64 (a chain); joints : (P, 3) float64,
    joint p at the start of segment p (the root joint at the base).
    """
    z = np.linspace(0.0, length, n_rings)
    th = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    ring = np.stack([np.cos(th), np.sin(th)], 1) * radius
    v = np.concatenate(
        [np.column_stack([np.tile(ring, (n_rings, 1)), np.repeat(z, n_around)]),
         [[0, 0, 0], [0, 0, length]]]
    )
    faces = []
    for i in range(n_rings - 1):
        for j in range(n_around):
            a, b = i * n_around + j, i * n_around + (j + 1) % n_around
            c, d = a + n_around, b + n_around
            faces += [[a, b, d], [a, d, c]]
    bot, top = len(v) - 2, len(v) - 1
    last = (n_rings - 1) * n_around
    for j in range(n_around):
        faces.append([bot, (j + 1) % n_around, j])
        faces.append([top, last + j, last + (j + 1) % n_around])
    seg = length / n_parts
    parts = np.minimum((v[:, 2] / seg).astype(np.int64), n_parts - 1)
    joints = np.column_stack([np.zeros(n_parts), np.zeros(n_parts), np.arange(n_parts) * seg])
    parents = np.arange(n_parts) - 1
    return v, np.asarray(faces, dtype=np.int64), parts, parents, joints


def _weights(z, joints_z, width):
    """Smooth LBS weights of the chain segments, (V, P)."""
    p = len(joints_z)
    s = [1.0 / (1.0 + np.exp(-(z - joints_z[i]) / width)) for i in range(1, p)]
    w = np.empty((len(z), p))
    prev = np.ones_like(z)
    for i in range(p - 1):
        w[:, i] = prev - s[i]
        prev = s[i]
    w[:, p - 1] = prev
    return np.clip(w, 0, None)


def tube_pose(vertices, joints, pose, parents, width=0.015):
    """Skin a tube (any shape, rest pose) into a pose.

    Parameters
    ----------
    vertices : (V, 3); joints : (P, 3) its rest joints; pose : (3P,) axis-angles (radians).

    Returns
    -------
    vertices : (V, 3), joints : (P, 3) posed; rotations : (P, 3, 3).
    """
    kin = AxisAngleKinematics(parents)
    rot, jt = kin.forward_kinematics(pose, joints)
    w = _weights(vertices[:, 2], joints[:, 2], width)
    out = np.zeros_like(vertices)
    for p in range(len(parents)):
        out += w[:, p : p + 1] * ((vertices - joints[p]) @ rot[p].T + jt[p])
    return out, jt, rot


def tube_shape(vertices, joints, params):
    """Reshape a rest tube: ``params = (length_scale, r0, r1, r2)`` (radius scale per segment,
    interpolated smoothly along the tube). Returns vertices (V, 3), joints (P, 3)."""
    ls, *rs = params
    zmax = vertices[:, 2].max()
    t = vertices[:, 2] / zmax
    prof = np.interp(t, np.linspace(0, 1, len(rs)), rs)
    out = vertices.copy()
    out[:, :2] *= prof[:, None]
    out[:, 2] *= ls
    return out, joints * np.array([1, 1, ls])


def tube_dataset(rng, n_poses=30, n_shapes=20, n_parts=3, max_angle=0.9):
    """Template, pose set and shape set of the tube (deterministic for a given generator).

    Returns
    -------
    dict with template, faces, vertex_parts, parents, joints, pose_meshes (K,V,3), poses (K,3P),
    pose_rotations (K,P,3,3), pose_joints (K,P,3), shape_meshes (N,V,3), shape_joints (N,P,3),
    shape_params (N,4).
    """
    v, f, parts, parents, joints = tube_template(n_parts=n_parts)
    poses = rng.uniform(-max_angle, max_angle, (n_poses, 3 * n_parts))
    poses[0] = 0.0
    pm, pj, pr = zip(*[tube_pose(v, joints, q, parents) for q in poses])
    params = np.column_stack([rng.uniform(0.85, 1.15, n_shapes), rng.uniform(0.7, 1.4, (n_shapes, 3))])
    sm, sj = zip(*[tube_shape(v, joints, p) for p in params])
    return dict(
        template=v, faces=f, vertex_parts=parts, parents=parents, joints=joints,
        pose_meshes=np.array(pm), poses=poses, pose_rotations=np.array(pr), pose_joints=np.array(pj),
        shape_meshes=np.array(sm), shape_joints=np.array(sj), shape_params=params,
    )
