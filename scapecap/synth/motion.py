"""Pose sequences for the synthesizer: a walking cycle, diverse poses, near-static standing.

Pose vectors follow :mod:`scapecap.body.skeleton` (``POSE_NAMES``, radians; ``zeros`` = the
MakeHuman A-pose rest; the subject faces -Y at ``root_twist = 0`` and turns left with positive
``root_twist``). Every motion is deterministic given its ``np.random.Generator`` and is kept
inside :func:`scapecap.body.skeleton.pose_limits`. The vertical placement is left to the caller
(the take puts the lowest body vertex on the floor, z = 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scapecap.body import skeleton
from scapecap.geometry.rotations import wrap_angle

MOTIONS = ("walk", "poses", "stand")
#: Default frame rate of a synthesized take, frames per second.
FPS = 25.0
#: Radius of the circle a long walk follows around the studio centre, meters.
WALK_RADIUS_M = 0.7
#: A walk no longer than this goes along a straight line through the centre, meters.
STRAIGHT_WALK_M = 1.4


@dataclass(frozen=True)
class Motion:
    """A pose sequence.

    Attributes
    ----------
    poses : (N, P) float64, radians, ``skeleton.POSE_NAMES`` order.
    root_xy : (N, 2) float64, meters, world frame: where the pelvis pivot stands over the floor.
    times : (N,) float64, seconds.
    """

    poses: np.ndarray
    root_xy: np.ndarray
    times: np.ndarray





def _bump(phase, centre, width):
    return np.exp(-((wrap_angle(phase - centre) / width) ** 2))


def heading_to_twist(heading):
    """``root_twist`` (radians) that makes the subject face world direction ``(cos h, sin h)``."""
    return wrap_angle(np.asarray(heading) + math.pi / 2)


def arms_down_abd(tpose: np.ndarray | None = None) -> float:
    """Shoulder abduction (radians) that lets the arms hang slightly away from the body.

    tpose : (P,) the body's T-pose angles (``skeleton.tpose_angles``); default: the default body's.
    """
    idx = skeleton.pose_index("l_shoulder_abd")
    tpose = skeleton.tpose_angles() if tpose is None else np.asarray(tpose)
    t_abd = float(tpose[idx])  # A-pose -> horizontal arms
    lo = skeleton.pose_limits()[idx, 0]
    return float(max(t_abd - math.pi / 2 + 0.22, lo + 0.02))


class _Pose:
    """A batch of pose vectors filled by name."""

    def __init__(self, n):
        self.a = np.zeros((n, skeleton.N_POSE))

    def __setitem__(self, name, value):
        self.a[:, skeleton.pose_index(name)] = value

    def both(self, joint_dof, left, right):
        self[f"l_{joint_dof}"] = left
        self[f"r_{joint_dof}"] = right


def _clip(poses):
    lim = skeleton.pose_limits()
    return np.clip(poses, lim[:, 0] + 1e-6, lim[:, 1] - 1e-6)


def walk(n_frames: int, rng: np.random.Generator, fps: float = FPS, tpose=None) -> Motion:
    """A walking cycle with arm swing, along a straight line (short takes) or a circle.

    Stride period 1.0-1.2 s, speed 1.0-1.3 m/s; hip, knee and ankle flexion follow the usual
    gait curves (knee flexion peaks at mid-swing, push-off plantarflexion), the arms swing
    against the legs, the pelvis and torso counter-rotate slightly.
    """
    t = np.arange(n_frames) / fps
    period = rng.uniform(1.0, 1.2)
    speed = rng.uniform(1.0, 1.3)
    phi0 = rng.uniform(0, 2 * math.pi)
    heading0 = rng.uniform(-math.pi, math.pi)
    length = speed * (t[-1] if n_frames > 1 else 0.0)
    s = speed * t - length / 2  # arc length, centred on the middle frame
    if length <= STRAIGHT_WALK_M:
        d = np.array([math.cos(heading0), math.sin(heading0)])
        xy = s[:, None] * d[None, :]
        heading = np.full(n_frames, heading0)
    else:  # counter-clockwise around the centre
        ang = heading0 + s / WALK_RADIUS_M
        xy = WALK_RADIUS_M * np.stack([np.cos(ang), np.sin(ang)], axis=1)
        heading = ang + math.pi / 2
    phl = 2 * math.pi * t / period + phi0  # left-leg phase; hip flexion ~ sin(phase)
    phr = phl + math.pi
    p = _Pose(n_frames)
    amp_hip = rng.uniform(0.3, 0.4)
    p["root_twist"] = heading_to_twist(heading)
    p["root_flex"] = 0.05 + 0.02 * np.sin(2 * phl)
    p["root_lat"] = 0.04 * np.sin(phl)
    p["torso_twist"] = -0.08 * np.sin(phl)
    p["torso_flex"] = 0.03
    p["head_twist"] = 0.05 * np.sin(phl)
    p["head_flex"] = rng.uniform(0.0, 0.15)
    for side, ph in (("l", phl), ("r", phr)):
        p[f"{side}_hip_flex"] = 0.05 + amp_hip * np.sin(ph)
        p[f"{side}_hip_abd"] = 0.03
        p[f"{side}_knee_flex"] = 0.08 + 0.95 * _bump(ph, -0.35, 0.65) + 0.18 * _bump(ph, math.pi / 2 + 0.5, 0.4)
        p[f"{side}_ankle_flex"] = 0.05 - 0.3 * _bump(ph, -0.9, 0.4) + 0.1 * _bump(ph, 0.3, 0.5)
        # the arm swings against the leg of its own side
        p[f"{side}_shoulder_flex"] = -rng.uniform(0.3, 0.4) * np.sin(ph)
        p[f"{side}_shoulder_abd"] = arms_down_abd(tpose)
        p[f"{side}_elbow_flex"] = 0.3 + 0.35 * np.maximum(0.0, -np.sin(ph))
    return Motion(_clip(p.a), xy, t)


def poses(n_frames: int, rng: np.random.Generator, fps: float = FPS, tpose=None) -> Motion:
    """Diverse static poses within the joint limits, one per frame, at random spots and headings.

    Each angle is drawn around a standing neutral (arms hanging) with a spread of 35 % of its
    half range (limbs) or 0.1 rad (the root's pitch and lean), then clipped to the limits.
    """
    lim = skeleton.pose_limits()
    neutral = np.zeros(skeleton.N_POSE)
    for side in "lr":
        neutral[skeleton.pose_index(f"{side}_shoulder_abd")] = arms_down_abd(tpose)
        neutral[skeleton.pose_index(f"{side}_elbow_flex")] = 0.4
        neutral[skeleton.pose_index(f"{side}_knee_flex")] = 0.2
        neutral[skeleton.pose_index(f"{side}_hip_flex")] = 0.1
    spread = 0.35 * (lim[:, 1] - lim[:, 0]) / 2
    for name in ("root_flex", "root_lat"):
        spread[skeleton.pose_index(name)] = 0.1
    out = neutral[None] + spread[None] * rng.standard_normal((n_frames, skeleton.N_POSE))
    out[:, skeleton.pose_index("root_twist")] = rng.uniform(-math.pi, math.pi, n_frames)
    r = 0.5 * np.sqrt(rng.uniform(0, 1, n_frames))
    a = rng.uniform(0, 2 * math.pi, n_frames)
    xy = np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
    return Motion(_clip(out), xy, np.arange(n_frames) / fps)


def stand(n_frames: int, rng: np.random.Generator, fps: float = FPS, tpose=None) -> Motion:
    """Near-static standing: a relaxed stance with slow sway (about 1 cm, 1-2 degrees)."""
    t = np.arange(n_frames) / fps
    p = _Pose(n_frames)
    w1, w2 = 2 * math.pi / rng.uniform(3, 5), 2 * math.pi / rng.uniform(2, 4)
    ph1, ph2 = rng.uniform(0, 2 * math.pi, 2)
    p["root_twist"] = rng.uniform(-math.pi, math.pi)
    p["root_flex"] = 0.02 * np.sin(w1 * t + ph1)
    p["root_lat"] = 0.025 * np.sin(w2 * t + ph2)
    p["head_flex"] = 0.05 + 0.03 * np.sin(w2 * t + ph1)
    p["head_twist"] = 0.05 * np.sin(w1 * t + ph2)
    for side in "lr":
        p[f"{side}_shoulder_abd"] = arms_down_abd(tpose) + 0.03 * np.sin(w1 * t)
        p[f"{side}_shoulder_flex"] = 0.05
        p[f"{side}_elbow_flex"] = 0.15
        p[f"{side}_hip_abd"] = 0.05
        p[f"{side}_knee_flex"] = 0.05
    centre = rng.uniform(-0.3, 0.3, 2)
    xy = centre[None] + 0.01 * np.stack([np.sin(w2 * t + ph2), np.sin(w1 * t + ph1)], axis=1)
    return Motion(_clip(p.a), xy, t)


def make_motion(kind: str, n_frames: int, rng: np.random.Generator, fps: float = FPS, tpose=None) -> Motion:
    """The motion named ``kind`` (one of ``MOTIONS``) with ``n_frames`` >= 1 frames.

    ``tpose`` : (P,) the subject's T-pose angles (sets how far the arms hang); default: the default body's.
    """
    if kind not in MOTIONS:
        raise ValueError(f"motion must be one of {', '.join(MOTIONS)}; got {kind!r}")
    if int(n_frames) < 1:
        raise ValueError(f"n_frames must be >= 1; got {n_frames}")
    return {"walk": walk, "poses": poses, "stand": stand}[kind](int(n_frames), rng, fps, tpose)
