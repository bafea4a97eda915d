"""Training and held-out mesh sets for learning SCAPE, generated from the MakeHuman assets.

- :func:`pose_set`: one body (the template body) in many poses, posed by linear blend skinning.
- :func:`shape_set`: many adult bodies in the template (A-pose rest) pose, on the floor.
- :func:`heldout_pose_set`, :func:`heldout_shape_set`: poses and bodies never used for learning
  (other seed domains, other pose recipes).

All meshes are the body group only, (N, 13380, 3) float32, meters, world frame, in full
correspondence with :func:`bodies.template` (faces from there). Everything is deterministic
given the seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import assets, bodies, lbs, skeleton as S

_SEED_POSE_TRAIN, _SEED_POSE_HELDOUT = 101, 202
_SEED_SHAPE_TRAIN, _SEED_SHAPE_HELDOUT = 303, 404


@dataclass(frozen=True)
class MeshSet:
    """Meshes in correspondence with the template, with what made them.

    Attributes
    ----------
    vertices : (N, 13380, 3) float32, meters, world frame
    poses : (N, P) float64, radians (``skeleton.POSE_NAMES``)
    translations : (N, 3) float64, meters (pelvis displacement)
    joints_rest : (N, 15, 3) float64, each mesh's rest part pivots (before posing)
    named_rest : (N, 15, 3) float64, each mesh's rest named joints
    joints : (N, 15, 3) float64, posed named joints (``skeleton.JOINT_NAMES``), meters
    params : tuple of bodies.BodyParams, one per mesh
    """

    vertices: np.ndarray
    poses: np.ndarray
    translations: np.ndarray
    joints_rest: np.ndarray
    named_rest: np.ndarray
    joints: np.ndarray
    params: tuple

    def __len__(self) -> int:
        return len(self.vertices)


def pose_vector(**angles) -> np.ndarray:
    """A pose vector from named angles (radians), e.g. ``pose_vector(l_knee_flex=1.0)``.

    ``both_<joint>_<dof>=v`` sets the left and right angle together.
    """
    p = np.zeros(S.N_POSE)
    for name, v in angles.items():
        if name.startswith("both_"):
            p[S.pose_index("l_" + name[5:])] = v
            p[S.pose_index("r_" + name[5:])] = v
        else:
            p[S.pose_index(name)] = v
    return p


def clip_pose(pose: np.ndarray) -> np.ndarray:
    """Clip pose angles to :func:`skeleton.pose_limits` (works on (..., P))."""
    lim = S.pose_limits()
    return np.clip(pose, lim[:, 0], lim[:, 1])


def walk_poses(n: int = 12, phase0: float = 0.0, amplitude: float = 1.0,
               run: bool = False) -> np.ndarray:
    """Poses along a walking (or running) cycle.

    Parameters
    ----------
    n : number of phases, evenly spaced over one cycle starting at ``phase0`` (radians)
    amplitude : scales the swing
    run : bigger knee and elbow bends and a forward lean

    Returns
    -------
    (n, P) float64 radians
    """
    out = []
    for ph in phase0 + 2 * np.pi * np.arange(n) / n:
        a = amplitude
        p = np.zeros(S.N_POSE)
        for side, sh in (("l", 0.0), ("r", np.pi)):
            s = np.sin(ph + sh)
            # thigh swings +-0.45 rad; knee bends most in the swing phase
            p[S.pose_index(f"{side}_hip_flex")] = a * (0.45 if not run else 0.7) * s + 0.05
            knee = 0.15 + a * (0.6 if not run else 1.3) * max(0.0, np.sin(ph + sh + 1.2))
            p[S.pose_index(f"{side}_knee_flex")] = knee
            p[S.pose_index(f"{side}_ankle_flex")] = a * 0.2 * np.sin(ph + sh + 0.6)
            p[S.pose_index(f"{side}_hip_abd")] = 0.03
            # arms swing against the legs of the same side
            p[S.pose_index(f"{side}_shoulder_flex")] = -a * (0.35 if not run else 0.6) * s
            p[S.pose_index(f"{side}_shoulder_abd")] = -0.35
            p[S.pose_index(f"{side}_elbow_flex")] = (0.1 if not run else 0.9) + 0.2 * a * max(0, -s)
        p[S.pose_index("torso_twist")] = -0.12 * a * np.sin(ph)
        p[S.pose_index("root_twist")] = 0.06 * a * np.sin(ph)
        p[S.pose_index("torso_flex")] = 0.05 if not run else 0.25
        out.append(p)
    return clip_pose(np.array(out))


def _scripted_poses() -> list:
    """Hand-made poses: arms raised, squats, twists, bends, kicks, sitting, reaching."""
    P = pose_vector
    tp = S.tpose_angles(_default_joints())
    sh_abd_t = tp[S.pose_index("l_shoulder_abd")]
    straight = tp[S.pose_index("l_elbow_flex")]
    poses = [
        tp,  # T-pose
        P(both_shoulder_abd=sh_abd_t + 0.8, both_elbow_flex=straight),  # arms up in a V
        P(both_shoulder_abd=2.2, both_elbow_flex=straight),  # arms overhead
        P(l_shoulder_abd=2.1, l_elbow_flex=straight + 0.2, r_shoulder_abd=-0.4),  # one arm up
        P(r_shoulder_flex=2.4, r_elbow_flex=straight, l_shoulder_flex=-0.4),  # reach up forward
        P(both_shoulder_flex=1.5, both_shoulder_abd=-0.6, both_elbow_flex=straight),  # arms fwd
        P(both_shoulder_flex=0.9, both_shoulder_abd=-0.4, both_elbow_flex=1.8,
          both_shoulder_twist=0.3),  # guard
        P(both_shoulder_abd=0.1, both_elbow_flex=1.6, both_shoulder_twist=-0.5),  # hands on hips
        P(both_shoulder_flex=-0.7, both_elbow_flex=0.2),  # arms back
        P(both_shoulder_abd=sh_abd_t, both_elbow_flex=1.7, both_shoulder_twist=0.9),  # flex
    ]
    for depth in (0.35, 0.6, 0.85, 1.0):  # squats, arms forward for balance
        poses.append(P(both_hip_flex=1.7 * depth, both_knee_flex=2.1 * depth,
                       both_ankle_flex=0.35 * depth, torso_flex=0.5 * depth,
                       both_shoulder_flex=1.4 * depth, both_shoulder_abd=-0.5,
                       both_elbow_flex=straight + 0.3, both_hip_abd=0.15 * depth))
    for tw in (-0.6, -0.3, 0.3, 0.6):  # twists
        poses.append(P(torso_twist=tw, head_twist=0.8 * tw, root_twist=0.3 * tw,
                       both_shoulder_abd=0.3, both_elbow_flex=0.6))
    for fl, lat in ((0.5, 0.0), (1.0, 0.0), (1.2, 0.0), (0.0, 0.45), (0.0, -0.45), (-0.35, 0.0),
                    (0.6, 0.3)):  # bends
        poses.append(P(torso_flex=fl, torso_lat=lat, head_flex=0.3 * fl, head_lat=0.4 * lat,
                       both_shoulder_flex=0.8 * max(fl, 0), both_hip_flex=0.3 * max(fl, 0)))
    poses += [
        P(l_hip_flex=1.3, l_knee_flex=0.3, r_shoulder_flex=0.8, torso_flex=0.1),  # kick
        P(r_hip_flex=1.0, r_knee_flex=1.9, r_ankle_flex=-0.5),  # knee up, standing on one leg
        P(l_hip_flex=0.9, l_knee_flex=1.2, r_hip_flex=-0.35, r_knee_flex=0.4, torso_flex=0.15),
        P(both_hip_flex=1.55, both_knee_flex=1.6, both_shoulder_flex=0.4, both_elbow_flex=0.8),
        P(l_hip_abd=0.8, r_hip_abd=0.6, both_shoulder_abd=sh_abd_t),  # star jump
        P(l_hip_abd=0.5, l_knee_flex=0.4, torso_lat=-0.3, r_shoulder_abd=1.8),  # side lunge
        P(head_flex=0.8), P(head_flex=-0.6, head_twist=0.6), P(head_lat=0.5, head_twist=-1.0),
        P(l_hip_twist=0.6, r_hip_twist=-0.5, l_ankle_inv=0.4, r_ankle_flex=0.35),
        P(both_wrist_flex=0.9, both_wrist_dev=0.4, both_elbow_twist=0.9, both_elbow_flex=0.8),
        P(both_wrist_flex=-0.9, both_elbow_twist=-0.9, both_shoulder_twist=-1.0),
        P(root_flex=0.5, root_lat=0.3, l_shoulder_flex=1.2), P(root_lat=-0.4, root_twist=2.0),
    ]
    return [clip_pose(p) for p in poses]


def random_poses(rng: np.random.Generator, n: int, spread: float = 0.45) -> np.ndarray:
    """Random poses within the joint limits, biased towards the rest pose.

    Each angle is a standard normal z times ``spread`` times the limit on z's side
    (``z * hi`` for z >= 0, ``-z * lo`` otherwise), clipped to the limits; root pitch and roll
    are halved (subjects mostly upright).

    Returns
    -------
    (n, P) float64 radians
    """
    lim = S.pose_limits()
    z = rng.normal(size=(n, S.N_POSE)) * spread
    p = np.where(z >= 0, z * lim[:, 1], -z * lim[:, 0])
    root = [S.pose_index("root_flex"), S.pose_index("root_lat")]
    p[:, root] *= 0.5  # subjects mostly upright
    return clip_pose(p)


def _default_joints():
    return S.rest_joints(bodies.default_body())[0]


def train_poses(seed: int = 0, n_random: int = 24) -> np.ndarray:
    """The training pose vectors: walk and run cycles, scripted poses and random poses.

    Returns
    -------
    (N, P) float64 radians, N = 12 + 6 + 41 + n_random (83 by default)
    """
    rng = np.random.default_rng([_SEED_POSE_TRAIN, seed])
    parts = [walk_poses(12), walk_poses(6, phase0=0.3, run=True), np.array(_scripted_poses()),
             random_poses(rng, n_random)]
    return np.concatenate(parts, axis=0)


def heldout_poses(seed: int = 0, n_random: int = 12) -> np.ndarray:
    """Held-out pose vectors: walking at other phases and amplitudes, and other random poses.

    Returns
    -------
    (N, P) float64 radians, N = 8 + n_random
    """
    rng = np.random.default_rng([_SEED_POSE_HELDOUT, seed])
    walk = walk_poses(8, phase0=np.pi / 8, amplitude=0.8)
    return np.concatenate([walk, random_poses(rng, n_random, spread=0.35)], axis=0)


def _posed_set(params_list, poses, translations, progress=None) -> MeshSet:
    poses = np.asarray(poses, dtype=np.float64)
    translations = np.asarray(translations, dtype=np.float64)
    n = len(poses)
    uniq = {}
    for p in params_list:
        uniq.setdefault(p, None)
    keys = list(uniq)
    full = bodies.body_vertices(keys)
    for k, v in zip(keys, full):
        uniq[k] = v
    verts = np.empty((n, assets.N_BODY_VERTICES, 3), np.float32)
    J = np.empty((n, S.N_PARTS, 3))
    N = np.empty((n, S.N_PARTS, 3))
    joints = np.empty((n, S.N_PARTS, 3))
    for i, (p, pose, t) in enumerate(zip(params_list, poses, translations)):
        v = uniq[p]
        J[i], N[i] = S.rest_joints(v)
        body = v[: assets.N_BODY_VERTICES]
        if np.any(pose) or np.any(t):
            body = lbs.pose_body(body, pose, t, joints_rest=J[i])
        verts[i] = body
        joints[i] = S.named_joints(pose, J[i], N[i], t)
        if progress is not None:
            progress(i + 1, n)
    return MeshSet(verts, poses, translations, J, N, joints, tuple(params_list))


def pose_set(seed: int = 0, n_random: int = 24, progress=None) -> MeshSet:
    """The template body in the training poses (:func:`train_poses`), translation 0.

    Parameters
    ----------
    seed : int
    n_random : int, number of random poses added to the scripted ones
    progress : callable(done, total), optional

    Returns
    -------
    MeshSet with N >= 70 meshes
    """
    poses = train_poses(seed, n_random)
    return _posed_set([bodies.BodyParams()] * len(poses), poses, np.zeros((len(poses), 3)),
                      progress)


def heldout_pose_set(seed: int = 0, n_random: int = 12, progress=None) -> MeshSet:
    """The template body in held-out poses (:func:`heldout_poses`)."""
    poses = heldout_poses(seed, n_random)
    return _posed_set([bodies.BodyParams()] * len(poses), poses, np.zeros((len(poses), 3)),
                      progress)


def shape_params(n: int, seed: int = 0, kind: str = "train") -> list:
    """``n`` random adult bodies (:func:`bodies.sample_adult`) drawn in the seed domain ``kind``
    ('train' or 'heldout'); deterministic given ``seed``."""
    base = _SEED_SHAPE_TRAIN if kind == "train" else _SEED_SHAPE_HELDOUT
    rng = np.random.default_rng([base, seed])
    return [bodies.sample_adult(rng, kind) for _ in range(n)]


def shape_set(n: int = 300, seed: int = 0, progress=None) -> MeshSet:
    """``n`` adult bodies (both sexes) in the rest pose, on the floor.

    Parameters
    ----------
    n : int, number of bodies (default 300)
    seed : int
    progress : callable(done, total), optional

    Returns
    -------
    MeshSet (poses all zero)
    """
    params = shape_params(n, seed, "train")
    return _posed_set(params, np.zeros((n, S.N_POSE)), np.zeros((n, 3)), progress)


def heldout_shape_set(n: int = 30, seed: int = 0, progress=None) -> MeshSet:
    """``n`` held-out adult bodies in the rest pose (another seed domain than :func:`shape_set`)."""
    params = shape_params(n, seed, "heldout")
    return _posed_set(params, np.zeros((n, S.N_POSE)), np.zeros((n, 3)), progress)


def heldout_posed_bodies(n: int = 10, seed: int = 0, progress=None) -> MeshSet:
    """Held-out bodies in held-out poses (both unseen), for end-to-end validation."""
    params = shape_params(n, seed + 1000, "heldout")
    poses = heldout_poses(seed + 1000, n_random=n)[-n:]
    rng = np.random.default_rng([_SEED_POSE_HELDOUT, seed, 7])
    t = rng.uniform(-0.3, 0.3, size=(n, 3)) * [1, 1, 0]
    return _posed_set(params, poses, t, progress)
