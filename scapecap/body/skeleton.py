"""The 15-part skeleton: parts, joints, joint-angle degrees of freedom and forward kinematics.

Frames (DESIGN.md "Conventions"): meters, world frame, +Z up; in the rest pose the subject faces
-Y and world +X is the subject's LEFT, +Y points to the subject's back.

Parts (``PART_NAMES``, index = part id) and their kinematic tree (``PART_PARENTS``, pelvis root)::

    0 pelvis        -1      5 l_hand      4     10 l_lower_leg  9
    1 torso          0      6 r_upper_arm 1     11 l_foot      10
    2 head           1      7 r_lower_arm 6     12 r_upper_leg  0
    3 l_upper_arm    1      8 r_hand      7     13 r_lower_leg 12
    4 l_lower_arm    3      9 l_upper_leg 0     14 r_foot      13

Each part turns about its *pivot* (the joint where it hangs from its parent; the pelvis about
the pelvis joint), taken from the MakeHuman rig's bone heads: pelvis = spine05 head (the
``joint-pelvis`` cube), torso = spine04 head, head = neck02 head, upper arm = upperarm01 head
(shoulder), lower arm = lowerarm01 head (elbow), hand = wrist head, upper leg = upperleg01 head
(hip), lower leg = lowerleg01 head (knee), foot = foot head (ankle). ``joints_rest`` arrays
(15, 3) hold these pivots in part order.

The 15 *named joints* of the file formats (``JOINT_NAMES``; DESIGN.md) are: pelvis (spine05
head), neck (neck01 head), head (head bone head), shoulders, elbows, wrists, hips, knees, ankles
(the limb ones coincide with the limb pivots). Each named joint moves rigidly with the part
``NAMED_JOINT_PART`` gives.

Pose vector (``POSE_NAMES``, P = 35 angles, radians) and global translation T (3, meters)::

    idx  name                 axis (rest frame)            positive =              limits
     0   root_flex            +x                           pitch forward           [-0.8, 0.8]
     1   root_lat             +y                           lean to the left        [-0.6, 0.6]
     2   root_twist           +z                           turn to the left        [-pi, pi]
     3-5   torso_flex/lat/twist   +x/+y/+z  (at spine04)   bend fwd/left/turn left
     6-8   head_flex/lat/twist    +x/+y/+z  (at neck02)    nod fwd/left/turn left
     9   l_shoulder_flex      f (x, orthog. to the bone)   arm forward / up        [-0.9, 2.6]
    10   l_shoulder_abd       a = bone x f                 arm away from the body  [-0.7, 2.3]
    11   l_shoulder_twist     t (along the bone)           internal rotation       [-1.2, 1.2]
    12   l_elbow_flex         hinge                        forearm forward / up    [-0.8, 1.9]
    13   l_elbow_twist        t                            pronation               [-1.0, 1.0]
    14   l_wrist_flex         f                            hand forward            [-1.0, 1.0]
    15   l_wrist_dev          a                            hand away from the body [-0.5, 0.5]
    16-22  r_shoulder_*, r_elbow_*, r_wrist_*  (mirror of 9-15)
    23   l_hip_flex           f                            thigh forward           [-0.5, 2.0]
    24   l_hip_abd            a                            leg away from the body  [-0.4, 0.9]
    25   l_hip_twist          t                            internal rotation       [-0.7, 0.7]
    26   l_knee_flex          f                            lower leg backward      [-0.15, 2.3]
    27   l_ankle_flex         f                            toes up (dorsiflexion)  [-0.8, 0.4]
    28   l_ankle_inv          t                            sole turns inward       [-0.4, 0.5]
    29-34  r_hip_*, r_knee_flex, r_ankle_*  (mirror of 23-28)

The rest pose has the elbows bent by ~0.75 rad (elbow_flex = -0.75 straightens the arm) and the
shoulders ~0.84 rad below horizontal: :func:`tpose_angles` gives the T-pose.

A part's local rotation is the product of its DOF rotations in the listed order (intrinsic:
flex, then abd/lat, then twist), each about a fixed axis given in the *rest* frame of the parent
(``DOF_AXES``, unit vectors computed once from MakeHuman's default body and stored here, so
no assets are needed at run time). Limb axes: t = pivot -> next joint (the finger/toe base for
hand/foot), f = world x made orthogonal to t (for the elbow: the hinge, normal to the plane of
upper arm and forearm), a = t x f, each signed so that "positive" is the
motion named above; right-side axes are the mirror images (same angles on both sides give a
mirror-symmetric pose). ``pose = zeros`` is the MakeHuman A-pose rest.

Forward kinematics: ``G_0 = L_0``, ``c'_0 = c_0 + T``; ``G_k = G_parent L_k``,
``c'_k = c'_parent + G_parent (c_k - c_parent)``. A rest point x on part k goes to
``G_k (x - c_k) + c'_k``. So T is the displacement of the pelvis pivot from its rest position
(T = 0: the body stands where its rest pose stands, on z = 0).
"""

from __future__ import annotations

import functools

import numpy as np

from scapecap.geometry.rotations import rodrigues  # noqa: F401  (part of this module's API)

PART_NAMES = ("pelvis", "torso", "head",
              "l_upper_arm", "l_lower_arm", "l_hand",
              "r_upper_arm", "r_lower_arm", "r_hand",
              "l_upper_leg", "l_lower_leg", "l_foot",
              "r_upper_leg", "r_lower_leg", "r_foot")
PART_PARENTS = np.array([-1, 0, 1, 1, 3, 4, 1, 6, 7, 0, 9, 10, 0, 12, 13])
N_PARTS = 15

JOINT_NAMES = ("pelvis", "neck", "head", "l_shoulder", "r_shoulder", "l_elbow", "r_elbow",
               "l_wrist", "r_wrist", "l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle")
#: part index each named joint moves with
NAMED_JOINT_PART = np.array([0, 1, 2, 3, 6, 4, 7, 5, 8, 9, 12, 10, 13, 11, 14])

#: rig bone whose head is each part's pivot (".L"/".R" sides)
PART_PIVOT_BONES = ("spine05", "spine04", "neck02",
                    "upperarm01.L", "lowerarm01.L", "wrist.L",
                    "upperarm01.R", "lowerarm01.R", "wrist.R",
                    "upperleg01.L", "lowerleg01.L", "foot.L",
                    "upperleg01.R", "lowerleg01.R", "foot.R")
#: rig bone whose head is each named joint
NAMED_JOINT_BONES = ("spine05", "neck01", "head", "upperarm01.L", "upperarm01.R",
                     "lowerarm01.L", "lowerarm01.R", "wrist.L", "wrist.R",
                     "upperleg01.L", "upperleg01.R", "lowerleg01.L", "lowerleg01.R",
                     "foot.L", "foot.R")
#: bone whose head ends each limb part (its long axis t = pivot -> end); None: a central part
PART_END_BONES = (None, None, None,
                  "lowerarm01.L", "wrist.L", "finger3-1.L",
                  "lowerarm01.R", "wrist.R", "finger3-1.R",
                  "lowerleg01.L", "foot.L", "toe3-1.L",
                  "lowerleg01.R", "foot.R", "toe3-1.R")

# DOF table: (name, part, axis kind, limits). Axis kinds: 'x','y','z' world axes; 'f','a','t'
# limb axes (see the module docstring). Order inside a part is the composition order.
_PI = float(np.pi)
_SIDE_DOFS = {
    "shoulder": (3, [("flex", "f", (-0.9, 2.6)), ("abd", "a", (-0.7, 2.3)),
                     ("twist", "t", (-1.2, 1.2))]),
    "elbow": (4, [("flex", "f", (-0.8, 1.9)), ("twist", "t", (-1.0, 1.0))]),
    "wrist": (5, [("flex", "f", (-1.0, 1.0)), ("dev", "a", (-0.5, 0.5))]),
    "hip": (9, [("flex", "f", (-0.5, 2.0)), ("abd", "a", (-0.4, 0.9)),
                ("twist", "t", (-0.7, 0.7))]),
    "knee": (10, [("flex", "f", (-0.15, 2.3))]),
    "ankle": (11, [("flex", "f", (-0.8, 0.4)), ("inv", "t", (-0.4, 0.5))]),
}


def _dof_table() -> list:
    rows = [("root_flex", 0, "x", (-0.8, 0.8)), ("root_lat", 0, "y", (-0.6, 0.6)),
            ("root_twist", 0, "z", (-_PI, _PI)),
            ("torso_flex", 1, "x", (-0.4, 1.2)), ("torso_lat", 1, "y", (-0.5, 0.5)),
            ("torso_twist", 1, "z", (-0.7, 0.7)),
            ("head_flex", 2, "x", (-0.7, 0.9)), ("head_lat", 2, "y", (-0.6, 0.6)),
            ("head_twist", 2, "z", (-1.2, 1.2))]
    for limb in (("shoulder", "elbow", "wrist"), ("hip", "knee", "ankle")):
        for side, shift in (("l", 0), ("r", 3)):
            for joint in limb:
                part, dofs = _SIDE_DOFS[joint]
                for dof, kind, lim in dofs:
                    rows.append((f"{side}_{joint}_{dof}", part + shift, kind, lim))
    return rows


_DOFS = _dof_table()
POSE_NAMES = tuple(r[0] for r in _DOFS)
N_POSE = len(POSE_NAMES)  #: 35
DOF_PART = np.array([r[1] for r in _DOFS])
DOF_KIND = tuple(r[2] for r in _DOFS)
_LIMITS = np.array([r[3] for r in _DOFS], dtype=np.float64)

# Unit DOF axes (rest frame), computed by compute_dof_axes() from
# MakeHuman's default body and stored so that no assets are needed at run time (a test checks
# this table against the assets).
DOF_AXES = np.array([
    [1.000000, 0.000000, 0.000000],
    [0.000000, 1.000000, 0.000000],
    [0.000000, 0.000000, 1.000000],
    [1.000000, 0.000000, 0.000000],
    [0.000000, 1.000000, 0.000000],
    [0.000000, 0.000000, 1.000000],
    [1.000000, 0.000000, 0.000000],
    [0.000000, 1.000000, 0.000000],
    [0.000000, 0.000000, 1.000000],
    [-0.745805, -0.003006, -0.666157],
    [0.000000, -0.999990, 0.004513],
    [0.666164, -0.003366, -0.745798],
    [-0.744967, -0.050397, -0.665195],
    [0.511145, -0.683866, -0.520632],
    [-0.902440, -0.357488, -0.240426],
    [0.000000, -0.558071, 0.829793],
    [-0.745805, 0.003006, 0.666157],
    [0.000000, 0.999990, -0.004513],
    [0.666164, 0.003366, 0.745798],
    [-0.744967, 0.050397, 0.665195],
    [0.511145, 0.683866, 0.520632],
    [-0.902440, 0.357488, 0.240426],
    [0.000000, 0.558071, -0.829793],
    [-0.994556, -0.008619, -0.103846],
    [-0.000000, -0.996573, 0.082715],
    [0.104203, -0.082265, -0.991148],
    [0.995622, -0.003386, 0.093409],
    [-0.994937, -0.095119, -0.032447],
    [0.100501, -0.941656, -0.321222],
    [-0.994556, 0.008619, 0.103846],
    [-0.000000, 0.996573, -0.082715],
    [0.104203, 0.082265, 0.991148],
    [0.995622, 0.003386, -0.093409],
    [-0.994937, 0.095119, 0.032447],
    [0.100501, 0.941656, 0.321222],
])
DOF_AXES /= np.linalg.norm(DOF_AXES, axis=1, keepdims=True)
DOF_AXES.setflags(write=False)


def pose_names() -> tuple:
    """Names of the P = 35 pose angles (see the module docstring for the table)."""
    return POSE_NAMES


def pose_limits() -> np.ndarray:
    """Anatomical joint limits, (P, 2) float64 radians: column 0 lower, column 1 upper."""
    return _LIMITS.copy()


def zero_pose() -> np.ndarray:
    """The rest (A-pose) pose vector, (P,) zeros."""
    return np.zeros(N_POSE)


def pose_index(name: str) -> int:
    """Index of a pose angle by name, e.g. ``pose_index('l_knee_flex')``."""
    try:
        return POSE_NAMES.index(name)
    except ValueError:
        raise ValueError(f"unknown pose angle {name!r}; known: {', '.join(POSE_NAMES)}") from None


def limb_dofs(side: str, kind: str) -> list:
    """Pose indices of one limb: ``side`` 'l' or 'r', ``kind`` 'arm' (shoulder, elbow, wrist) or
    'leg' (hip, knee, ankle)."""
    joints = ("shoulder", "elbow", "wrist") if kind == "arm" else ("hip", "knee", "ankle")
    return [i for i, n in enumerate(POSE_NAMES) if n.startswith(side + "_") and n.split("_")[1] in joints]


def front_back_twin(pose) -> np.ndarray:
    """The front/back twin of poses (..., P): turned by pi about the vertical axis (root twist),
    left and right limbs swapped, the torso's and head's sideways lean and twist negated.

    The angles-only candidate for the front/back confusion of silhouettes: limb flexions are
    kept, so the limbs point the other way in the world and a detailed body's silhouettes differ
    (``scapecap.fit.frame.twin_state`` solves for joints where the other side's were, starting
    here). Radians; the root twist is wrapped to [-pi, pi).
    """
    from scapecap.geometry.rotations import wrap_angle

    q = np.asarray(pose, dtype=np.float64)
    v = q.copy()
    k = pose_index("root_twist")
    v[..., k] = wrap_angle(q[..., k] + np.pi)
    for kind in ("arm", "leg"):
        left, right = limb_dofs("l", kind), limb_dofs("r", kind)
        v[..., left], v[..., right] = q[..., right], q[..., left]
    for n in ("torso_lat", "torso_twist", "head_lat", "head_twist"):
        v[..., pose_index(n)] = -q[..., pose_index(n)]
    return v


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def compute_dof_axes(joints_rest: np.ndarray, ends_rest: np.ndarray) -> np.ndarray:
    """DOF axes from a rest skeleton (how ``DOF_AXES`` was made).

    Parameters
    ----------
    joints_rest : (15, 3) float, part pivots, meters, world frame
    ends_rest : (15, 3) float, end point of each part (ignored for central parts)

    Returns
    -------
    (P, 3) float64 unit axes in the rest frame.
    """
    X, Y, Z = np.eye(3)
    out = np.zeros((N_POSE, 3))
    for i, (name, part, kind, _) in enumerate(_DOFS):
        if kind in "xyz":
            out[i] = {"x": X, "y": Y, "z": Z}[kind]
            continue
        left = name.startswith("l_")
        lat = X if left else -X
        t = _unit(ends_rest[part] - joints_rest[part])
        f = _unit(X - (X @ t) * t)
        joint = name.split("_")[1]
        if kind == "t":
            out[i] = t if left else -t
            continue
        if kind == "f":
            a = f
            if joint == "elbow":  # the hinge: normal of the plane of upper arm and forearm
                up = PART_PARENTS[part]
                a = _unit(np.cross(_unit(ends_rest[up] - joints_rest[up]), t))
            want = {"shoulder": -Y, "elbow": -Y, "wrist": -Y, "hip": -Y, "knee": Y,
                    "ankle": Z}[joint]
        else:  # 'a'
            a = _unit(np.cross(t, f))
            want = lat
        out[i] = a if np.cross(a, t) @ want > 0 else -a
    return out


def dof_axes() -> np.ndarray:
    """Unit rotation axis of every pose angle, (P, 3) float64, rest frame of the parent."""
    return DOF_AXES.copy()


def _check_pose(pose, joints_rest, translation):
    pose = np.asarray(pose, dtype=np.float64)
    if pose.ndim < 1 or pose.shape[-1] != N_POSE:
        raise ValueError(f"pose must be (..., {N_POSE}); got {pose.shape}")
    if not np.all(np.isfinite(pose)):
        raise ValueError("pose contains NaN or inf")
    J = np.asarray(joints_rest, dtype=np.float64)
    if J.shape[-2:] != (N_PARTS, 3):
        raise ValueError(f"joints_rest must be (..., {N_PARTS}, 3); got {J.shape}")
    if translation is None:
        T = np.zeros(3)
    else:
        T = np.asarray(translation, dtype=np.float64)
        if T.shape[-1:] != (3,):
            raise ValueError(f"translation must be (..., 3); got {T.shape}")
    return pose, J, T


def local_rotations(pose: np.ndarray) -> np.ndarray:
    """Each part's rotation relative to its parent.

    Parameters
    ----------
    pose : (..., P) float, radians

    Returns
    -------
    (..., 15, 3, 3) float64
    """
    pose = np.asarray(pose, dtype=np.float64)
    if pose.shape[-1:] != (N_POSE,):
        raise ValueError(f"pose must be (..., {N_POSE}); got {pose.shape}")
    return _local_rotations(pose)


def _dof_slots():
    """Index tables of the vectorized kinematics.

    Returns ``slots`` (N_PARTS, S): the DOFs composing each part's local rotation in table order
    (``N_POSE`` pads with the identity); ``paths`` (N_PARTS, D): the parts from the root down to
    each part (``N_PARTS`` pads, at the end, with the identity); ``nonroot`` and their parents.
    """
    per = [[i for i in range(N_POSE) if DOF_PART[i] == k] for k in range(N_PARTS)]
    n = max(len(x) for x in per)
    slots = np.array([x + [N_POSE] * (n - len(x)) for x in per], dtype=np.int64)
    chains = []
    for k in range(N_PARTS):
        c = [k]
        while PART_PARENTS[c[0]] >= 0:
            c.insert(0, int(PART_PARENTS[c[0]]))
        chains.append(c)
    d = max(len(c) for c in chains)
    paths = np.array([c + [N_PARTS] * (d - len(c)) for c in chains], dtype=np.int64)
    nonroot = np.nonzero(PART_PARENTS >= 0)[0]
    return slots, paths, nonroot, PART_PARENTS[nonroot]


_SLOTS, _PATHS, _NONROOT, _NONROOT_PARENT = _dof_slots()
_ROOT = int(np.nonzero(PART_PARENTS < 0)[0][0])
# the offsets summed into each posed pivot: those of the non-root parts on its path (last = 0)
_OFFSET_PATHS = np.array([[int(np.nonzero(_NONROOT == q)[0][0]) if q < N_PARTS and q != _ROOT
                           else len(_NONROOT) for q in row] for row in _PATHS], dtype=np.int64)


def _axis_matrices():
    """Cross-product matrix ``K`` of every DOF axis and its square, (P, 3, 3) each (as `rodrigues`
    builds them)."""
    k = np.zeros((N_POSE, 3, 3))
    a = DOF_AXES
    k[:, 0, 1], k[:, 0, 2] = -a[:, 2], a[:, 1]
    k[:, 1, 0], k[:, 1, 2] = a[:, 2], -a[:, 0]
    k[:, 2, 0], k[:, 2, 1] = -a[:, 1], a[:, 0]
    return k, k @ k


_K, _K2 = _axis_matrices()
_EYE = np.eye(3)


def _local_rotations(pose):
    """`local_rotations` without input checks: ``L_k = R_1 R_2 ...`` of part k's DOFs in table
    order, all parts at once (the missing factors are identities, which leave products exact)."""
    th = pose[..., None, None]
    r = _EYE + np.sin(th) * _K + (1 - np.cos(th)) * _K2  # rodrigues(DOF_AXES, pose)
    r = np.concatenate([r, np.broadcast_to(np.eye(3), r.shape[:-3] + (1, 3, 3))], axis=-3)
    out = r[..., _SLOTS[:, 0], :, :]
    for s in range(1, _SLOTS.shape[1]):
        out = out @ r[..., _SLOTS[:, s], :, :]
    return out


def _forward_kinematics(pose, J, T):
    """`forward_kinematics` without input checks; ``pose`` (..., P), ``J`` (..., 15, 3), ``T``
    (..., 3) float64.

    ``G_k`` is the product of the local rotations on the path from the root to k, multiplied
    left to right as the recursion ``G_k = G_parent L_k`` does (identity pads at the end keep it
    exact); ``c'_k`` the root pivot plus the sum over the path of ``G_parent (c_q - c_parent)``.
    """
    L = _local_rotations(pose)
    L = np.concatenate([L, np.broadcast_to(_EYE, L.shape[:-3] + (1, 3, 3))], axis=-3)
    G = L[..., _PATHS[:, 0], :, :]
    for s in range(1, _PATHS.shape[1]):
        G = G @ L[..., _PATHS[:, s], :, :]
    d = J[..., _NONROOT, :] - J[..., _NONROOT_PARENT, :]
    off = (G[..., _NONROOT_PARENT, :, :] @ d[..., None])[..., 0]  # (..., 14, 3)
    off = np.concatenate([off, np.zeros(off.shape[:-2] + (1, 3))], axis=-2)
    C = (J[..., _ROOT, :] + T)[..., None, :] + off[..., _OFFSET_PATHS, :].sum(axis=-2)
    if G.shape[:-3] != C.shape[:-2]:  # batch dimensions from the joints or translation only
        G = np.broadcast_to(G, C.shape[:-2] + (N_PARTS, 3, 3)).copy()
    return G, C


def forward_kinematics(pose, joints_rest, translation=None):
    """Pose the 15-part skeleton.

    Parameters
    ----------
    pose : (..., P) float, radians (P = 35, ``POSE_NAMES``)
    joints_rest : (15, 3) or (..., 15, 3) float, rest part pivots, meters, world frame
    translation : (3,) or (..., 3) float, optional
        Displacement of the pelvis pivot from its rest position, meters (default 0).

    Returns
    -------
    part_rotations : (..., 15, 3, 3) float64, world rotation G_k of every part
    joint_positions : (..., 15, 3) float64, posed part pivots c'_k, meters, world frame
    """
    pose, J, T = _check_pose(pose, joints_rest, translation)
    return _forward_kinematics(pose, J, T)


def part_transforms(pose, joints_rest, translation=None):
    """Rigid transform of every part: a rest point x on part k goes to ``R_k x + t_k``.

    Returns
    -------
    R : (..., 15, 3, 3) float64
    t : (..., 15, 3) float64, meters (``t_k = c'_k - R_k c_k``)
    """
    G, C = forward_kinematics(pose, joints_rest, translation)
    J = np.asarray(joints_rest, dtype=np.float64)
    return G, C - np.einsum("...kij,...kj->...ki", G, np.broadcast_to(J, C.shape))


def transform_points(points_rest, point_parts, R, t):
    """Move rest points rigidly with their parts.

    Parameters
    ----------
    points_rest : (N, 3) or (..., N, 3) float, meters, world frame
    point_parts : (N,) int, part index of every point
    R, t : from :func:`part_transforms`, (..., 15, 3, 3) and (..., 15, 3)

    Returns
    -------
    (..., N, 3) float64
    """
    point_parts = np.asarray(point_parts)
    Rp = R[..., point_parts, :, :]
    return np.einsum("...nij,...nj->...ni", Rp, points_rest) + t[..., point_parts, :]


def named_joints(pose, joints_rest, named_rest, translation=None):
    """Posed positions of the 15 named joints (``JOINT_NAMES`` order).

    Parameters
    ----------
    pose : (..., P) float, radians
    joints_rest : (..., 15, 3) float, rest part pivots (``PART_NAMES`` order)
    named_rest : (..., 15, 3) float, rest named joints (``JOINT_NAMES`` order)
    translation : (..., 3) float, optional

    Returns
    -------
    (..., 15, 3) float64, meters, world frame
    """
    R, t = part_transforms(pose, joints_rest, translation)
    return transform_points(np.asarray(named_rest, dtype=np.float64), NAMED_JOINT_PART, R, t)


# ---------------------------------------------------------------------------------------------
# Things computed from the MakeHuman assets (need the wheel; not needed at run time).


def bone_part_names() -> dict:
    """Part name of every rig bone (the DESIGN.md grouping), bone name -> part name."""
    from . import assets

    bones = assets.rig()
    central = {"root": "pelvis", "pelvis": "pelvis", "spine05": "pelvis",
               "spine04": "torso", "spine03": "torso", "spine02": "torso", "spine01": "torso",
               "breast": "torso", "clavicle": "torso", "shoulder01": "torso", "neck01": "torso",
               "neck02": "head", "neck03": "head", "head": "head"}
    limb = {"upperarm01": "upper_arm", "upperarm02": "upper_arm", "lowerarm01": "lower_arm",
            "lowerarm02": "lower_arm", "wrist": "hand", "upperleg01": "upper_leg",
            "upperleg02": "upper_leg", "lowerleg01": "lower_leg", "lowerleg02": "lower_leg",
            "foot": "foot"}

    def part_of(b):
        base, _, side = b.partition(".")
        if base in central:
            return central[base]
        if base in limb:
            return f"{side.lower()}_{limb[base]}"
        parent = bones[b].get("parent")
        if not parent:
            raise ValueError(f"bone {b} has no part")
        return part_of(parent)

    return {b: part_of(b) for b in bones}


@functools.lru_cache(maxsize=1)
def part_weights() -> np.ndarray:
    """Skinning weights summed per part: (19158, 15) float64, rows sum to 1."""
    from . import assets

    names = assets.bone_names()
    bp = bone_part_names()
    M = np.zeros((len(names), N_PARTS))
    for i, b in enumerate(names):
        M[i, PART_NAMES.index(bp[b])] = 1.0
    w = assets.skin_weights().astype(np.float64) @ M
    w /= w.sum(axis=1, keepdims=True)
    w.setflags(write=False)
    return w


@functools.lru_cache(maxsize=1)
def _vertex_parts() -> np.ndarray:
    from . import assets

    lab = part_weights()[: assets.N_BODY_VERTICES].argmax(axis=1).astype(np.int64)
    lab.setflags(write=False)
    return lab


def vertex_parts() -> np.ndarray:
    """Part label of every body vertex: (13380,) int64 (largest per-part summed weight)."""
    return _vertex_parts().copy()


def face_parts() -> np.ndarray:
    """Part label of every body triangle: (26756,) int64.

    The part with the largest weight summed over the triangle's three corners.
    """
    from . import assets

    faces = assets.base_mesh().body_faces
    w = part_weights()[: assets.N_BODY_VERTICES]
    return w[faces].sum(axis=1).argmax(axis=1).astype(np.int64)


def _bone_point(bone: str, which: str, vertices: np.ndarray) -> np.ndarray:
    from . import assets

    return assets.rig_point(assets.rig()[bone][which], vertices)


def rest_joints(vertices: np.ndarray):
    """Rest skeleton of a MakeHuman body from its own helper vertices (joint cubes etc.).

    Parameters
    ----------
    vertices : (..., 19158, 3) float, a body from :func:`bodies.body_vertices`, meters

    Returns
    -------
    joints_rest : (..., 15, 3) float64, part pivots (``PART_NAMES`` order)
    named_rest : (..., 15, 3) float64, named joints (``JOINT_NAMES`` order)
    """
    v = np.asarray(vertices, dtype=np.float64)
    from . import assets

    if v.shape[-2:] != (assets.N_VERTICES, 3):
        raise ValueError(f"vertices must be (..., {assets.N_VERTICES}, 3); got {v.shape}")
    piv = np.stack([_bone_point(b, "head", v) for b in PART_PIVOT_BONES], axis=-2)
    named = np.stack([_bone_point(b, "head", v) for b in NAMED_JOINT_BONES], axis=-2)
    return piv, named


def rest_ends(vertices: np.ndarray) -> np.ndarray:
    """End point of each part (the next joint; finger/toe base for hand/foot), (..., 15, 3).

    Central parts (no end bone) get their pivot.
    """
    v = np.asarray(vertices, dtype=np.float64)
    out = []
    for k, b in enumerate(PART_END_BONES):
        out.append(_bone_point(b if b else PART_PIVOT_BONES[k], "head", v))
    return np.stack(out, axis=-2)


def tpose_angles(joints_rest=None, arm_abd_extra: float = 0.0) -> np.ndarray:
    """A pose vector that puts the arms horizontal and straight, sideways (a T-pose).

    Solves, per side, the shoulder flex/abd and elbow flex that align the upper arm and the
    forearm with the subject's lateral direction (+x left, -x right); twists and all other
    angles stay 0 (legs as in the rest pose).

    Parameters
    ----------
    joints_rest : (15, 3) float, optional
        Rest pivots of the body; default: MakeHuman's default body (needs the assets), which
        is accurate to about a degree for other adult bodies.
    arm_abd_extra : float
        Radians added to both shoulder abductions (e.g. to keep arms a bit up).

    Returns
    -------
    (P,) float64
    """
    from scipy.optimize import least_squares

    if joints_rest is None:
        joints_rest = _default_rest()[0]
    J = np.asarray(joints_rest, dtype=np.float64)
    pose = np.zeros(N_POSE)
    for side, lat, (sh, el, ha) in (("l", np.array([1.0, 0, 0]), (3, 4, 5)),
                                    ("r", np.array([-1.0, 0, 0]), (6, 7, 8))):
        idx = [pose_index(f"{side}_shoulder_flex"), pose_index(f"{side}_shoulder_abd"),
               pose_index(f"{side}_elbow_flex")]

        def resid(x):
            p = pose.copy()
            p[idx] = x
            _, C = forward_kinematics(p, J)
            u = _unit(C[el] - C[sh])
            f = _unit(C[ha] - C[el])
            return np.concatenate([u - lat, f - lat])

        sol = least_squares(resid, np.array([0.0, 0.8, 0.0]), xtol=1e-12, ftol=1e-12)
        pose[idx] = sol.x
        pose[idx[1]] += arm_abd_extra
    return pose


@functools.lru_cache(maxsize=1)
def _default_rest():
    from .bodies import default_body

    v = default_body()
    j, n = rest_joints(v)
    return j, n, rest_ends(v)


def fit_joint_regressor(bodies_full, k: int = 256, ridge: float = 1e-5):
    """Learn joints as fixed linear combinations of body-surface vertices.

    The rig's joints are means of helper vertices (joint cubes) that a body-only mesh (the SCAPE
    template, 13380 vertices) does not have. For every joint this fits weights over its ``k``
    nearest body vertices (at the default body's rest), summing to 1 (so the regressor commutes
    with translations), by ridge-regularized least squares over the given bodies.

    Parameters
    ----------
    bodies_full : (N, 19158, 3) float, rest (A-pose) bodies, meters, world frame
    k : int, support size per joint
    ridge : float, Tikhonov weight on the weights (in m^2 units of the data term)

    Returns
    -------
    pivots : (15, 13380) scipy.sparse.csr_matrix, ``joints_rest = pivots @ body_vertices``
    named : (15, 13380) scipy.sparse.csr_matrix, ``named_rest = named @ body_vertices``
    """
    import scipy.sparse as sp

    from . import assets

    X = np.asarray(bodies_full, dtype=np.float64)
    if X.ndim != 3 or X.shape[1:] != (assets.N_VERTICES, 3):
        raise ValueError(f"bodies_full must be (N, {assets.N_VERTICES}, 3); got {X.shape}")
    J, N = rest_joints(X)
    targets = np.concatenate([J, N], axis=1)  # (N, 30, 3)
    ref = _default_rest()
    ref_pts = np.concatenate([ref[0], ref[1]], axis=0)
    from .bodies import default_body

    body_ref = default_body()
    body_ref = body_ref[: assets.N_BODY_VERTICES]
    nb = assets.N_BODY_VERTICES
    rows, cols, vals = [], [], []
    for j in range(targets.shape[1]):
        d = np.linalg.norm(body_ref - ref_pts[j], axis=1)
        idx = np.argsort(d)[:k]
        A = X[:, idx, :].transpose(0, 2, 1).reshape(-1, k)  # (N*3, k)
        b = targets[:, j, :].reshape(-1)
        # min |A w - b|^2 + ridge |w|^2  s.t. sum(w) = 1   (KKT system)
        H = A.T @ A + ridge * np.eye(k)
        kkt = np.block([[2 * H, np.ones((k, 1))], [np.ones((1, k)), np.zeros((1, 1))]])
        rhs = np.concatenate([2 * A.T @ b, [1.0]])
        w = np.linalg.solve(kkt, rhs)[:k]
        rows.append(np.full(k, j))
        cols.append(idx)
        vals.append(w)
    M = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(targets.shape[1], nb))
    return M[:N_PARTS], M[N_PARTS:]


@functools.lru_cache(maxsize=2)
def joint_regressor(n_bodies: int = 150, seed: int = 0):
    """:func:`fit_joint_regressor` fitted on ``n_bodies`` random training adults plus the default
    body (cached; ~15 s; on held-out adults ~1 mm mean and < 5 mm max error).

    Returns ``(pivots, named)``, two (15, 13380) csr matrices (see :func:`fit_joint_regressor`).
    """
    from . import bodies

    rng = np.random.default_rng([0x10147, seed])
    params = [bodies.BodyParams()] + [bodies.sample_adult(rng, "train") for _ in range(n_bodies)]
    return fit_joint_regressor(bodies.body_vertices(params))
