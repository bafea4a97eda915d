"""Pose sequences: deterministic, inside the joint limits, and doing what their names say."""

import math

import numpy as np
import pytest

from scapecap.body import skeleton as S
from scapecap.synth import motion as M

# T-pose shoulder abduction of MakeHuman's default body, so the tests need no assets
TPOSE = np.zeros(S.N_POSE)
TPOSE[[S.pose_index("l_shoulder_abd"), S.pose_index("r_shoulder_abd")]] = 0.85


@pytest.mark.parametrize("kind", M.MOTIONS)
def test_motion_shapes_limits_and_determinism(kind):
    a = M.make_motion(kind, 30, np.random.default_rng(5), tpose=TPOSE)
    b = M.make_motion(kind, 30, np.random.default_rng(5), tpose=TPOSE)
    c = M.make_motion(kind, 30, np.random.default_rng(6), tpose=TPOSE)
    assert a.poses.shape == (30, S.N_POSE) and a.root_xy.shape == (30, 2) and a.times.shape == (30,)
    np.testing.assert_array_equal(a.poses, b.poses)
    np.testing.assert_array_equal(a.root_xy, b.root_xy)
    assert not np.array_equal(a.poses, c.poses)
    lim = S.pose_limits()
    assert np.all(a.poses >= lim[:, 0]) and np.all(a.poses <= lim[:, 1])
    assert np.all(np.hypot(*a.root_xy.T) < 1.2)  # stays in the middle of the studio


def test_walk_moves_forward_and_swings_arms_against_legs():
    m = M.walk(50, np.random.default_rng(1), tpose=TPOSE)  # 2 s: a circle
    step = np.diff(m.root_xy, axis=0)
    speed = np.linalg.norm(step, axis=1) * M.FPS
    assert np.all((speed > 0.9) & (speed < 1.4))
    # the subject faces where it walks: rest faces -Y, root_twist turns left
    tw = m.poses[:-1, S.pose_index("root_twist")]
    facing = np.stack([np.sin(tw), -np.cos(tw)], axis=1)
    cos = np.sum(facing * step, axis=1) / np.linalg.norm(step, axis=1)
    assert cos.min() > 0.95
    hip = m.poses[:, S.pose_index("l_hip_flex")]
    arm = m.poses[:, S.pose_index("l_shoulder_flex")]
    assert np.corrcoef(hip, arm)[0, 1] < -0.9
    assert np.ptp(hip) > 0.5 and np.ptp(m.poses[:, S.pose_index("l_knee_flex")]) > 0.7
    right = m.poses[:, S.pose_index("r_hip_flex")]
    assert np.corrcoef(hip, right)[0, 1] < -0.9  # legs in anti-phase


def test_short_walk_is_straight_and_centred():
    m = M.walk(5, np.random.default_rng(2), tpose=TPOSE)
    d = m.root_xy - m.root_xy[0]
    cross = d[:, 0] * d[-1, 1] - d[:, 1] * d[-1, 0]
    np.testing.assert_allclose(cross, 0, atol=1e-12)
    np.testing.assert_allclose(m.root_xy.mean(axis=0), 0, atol=1e-12)


def test_stand_is_nearly_static_and_poses_are_diverse():
    s = M.stand(40, np.random.default_rng(3), tpose=TPOSE)
    assert np.ptp(s.poses, axis=0).max() < 0.15 and np.ptp(s.root_xy, axis=0).max() < 0.03
    p = M.poses(40, np.random.default_rng(3), tpose=TPOSE)
    assert np.std(p.poses, axis=0)[S.pose_index("l_hip_flex")] > 0.2
    assert np.ptp(p.poses[:, S.pose_index("root_twist")]) > math.pi


def test_bad_motion_arguments():
    with pytest.raises(ValueError, match="motion must be one of"):
        M.make_motion("dance", 3, np.random.default_rng(0), tpose=TPOSE)
    with pytest.raises(ValueError, match="n_frames"):
        M.make_motion("walk", 0, np.random.default_rng(0), tpose=TPOSE)
