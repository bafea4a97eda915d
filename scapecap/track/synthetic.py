"""Small synthetic set-ups for tests and benchmarks: a camera ring and a walking cylinder body.

The cylinder body rendered by itself gives masks whose true pose is known exactly.
"""

from __future__ import annotations

import numpy as np

from scapecap.body import skeleton as sk
from scapecap.geometry.camera import intrinsics, look_at
from scapecap.render.silhouette import SilhouetteRenderer
from scapecap.track.model import N_POSE, CylinderBody


def ring_cameras(n: int = 4, size_wh=(160, 120), radius: float = 4.5, height: float = 1.7,
                 target=(0.0, 0.0, 0.9), fov_deg: float = 50.0, phase: float = 0.4):
    """``n`` cameras on a circle of ``radius`` (meters) around ``target``, looking at it.

    Horizontal field of view ``fov_deg``; names cam0..cam{n-1}.
    """
    w, h = size_wh
    f = 0.5 * w / np.tan(np.radians(fov_deg) / 2)
    K = intrinsics(f, f, 0.5 * w - 0.5, 0.5 * h - 0.5)
    cams = []
    for i in range(n):
        a = phase + 2 * np.pi * i / n
        eye = (target[0] + radius * np.cos(a), target[1] + radius * np.sin(a), height)
        cams.append(look_at(f"cam{i}", (w, h), K, eye=eye, target=target))
    return cams


def walking_states(body: CylinderBody, frames: int, fps: float = 25.0, speed_mps: float = 1.2,
                   heading: float = np.pi / 2, start_xy=(-0.4, 0.0), cadence_hz: float = 0.9) -> np.ndarray:
    """(frames, P + 3) states of a simple walk along ``front_direction(heading)``.

    Hips and knees swing in opposite phase, shoulders counter-swing, the elbows stay a little bent.
    """
    idx = sk.pose_index
    out = np.zeros((frames, N_POSE + 3))
    front = np.array([np.sin(heading), -np.cos(heading)])
    for k in range(frames):
        t = k / fps
        ph = 2 * np.pi * cadence_hz * t
        p = np.zeros(N_POSE)
        p[idx("root_twist")] = heading
        for side, sgn in (("l", 1.0), ("r", -1.0)):
            p[idx(f"{side}_hip_flex")] = 0.35 * sgn * np.sin(ph)
            p[idx(f"{side}_knee_flex")] = 0.25 + 0.35 * max(0.0, -sgn * np.sin(ph + 0.6))
            p[idx(f"{side}_ankle_flex")] = 0.1 * sgn * np.sin(ph)
            p[idx(f"{side}_shoulder_flex")] = -0.3 * sgn * np.sin(ph)
            p[idx(f"{side}_shoulder_abd")] = -0.3
            p[idx(f"{side}_elbow_flex")] = -0.4
        xy = np.asarray(start_xy) + front * speed_mps * t
        out[k] = body.join(p, body.translation_for(xy, body.joints_rest[0, 2] - 0.02))
    return out


def render_masks(body: CylinderBody, cameras, states) -> np.ndarray:
    """(N, C, H, W) bool silhouettes of states (N, P + 3) (cameras of one size)."""
    r = SilhouetteRenderer(cameras, body.faces)
    try:
        return np.asarray(r.render_batch(body.vertices(np.atleast_2d(states))), dtype=bool)
    finally:
        r.release()
