"""The visual hull's extremities and the pose hypotheses bent towards them."""

from dataclasses import replace

import numpy as np
import pytest

from scapecap.body import skeleton as sk
from scapecap.track.cost import neutral_pose
from scapecap.track.extremities import _assignments, extremity_hypotheses, hull_extremities, tip_points
from scapecap.track.model import CylinderBody
from scapecap.track.synthetic import render_masks, ring_cameras, walking_states
from scapecap.track.tracker import ROOT_TWIST, Tracker, TrackSettings, track_frames
from scapecap.track.visual_hull import carve

FAST = TrackSettings(particles=80, layers=6, init_particles=300, init_layers=12, init_restarts=1,
                     scale_to_subject=False)


def spread_state(body):
    """Far from the neutral pose: arms raised sideways (the left one forward too), the left leg
    lifted with the knee bent, the right leg out, the body turned 0.8 rad."""
    q = neutral_pose()
    i = sk.pose_index
    q[i("l_shoulder_abd")] = q[i("r_shoulder_abd")] = 1.1
    q[i("l_shoulder_flex")] = 0.5
    q[i("l_hip_flex")], q[i("l_knee_flex")] = 0.7, 0.9
    q[i("r_hip_abd")] = 0.4
    q[i("root_twist")] = 0.8
    return body.join(q, body.translation_for([0.1, -0.1]))


@pytest.fixture(scope="module")
def spread():
    body = CylinderBody.default()
    cams = ring_cameras(4, (160, 120))
    x = spread_state(body)
    masks = render_masks(body, cams, x[None])[0]
    return body, cams, x, masks


def _joint_error(body, a, b):
    return float(np.linalg.norm(body.joints(a) - body.joints(b), axis=-1).mean())


def _bounds(body):
    lo, hi = body.state_bounds()
    lo[ROOT_TWIST], hi[ROOT_TWIST] = -np.inf, np.inf
    return lo, hi


def test_assignments_are_the_injective_partial_maps():
    got = {tuple(a) for a in _assignments(2, 2)}
    assert got == {(-1, -1), (-1, 0), (-1, 1), (0, -1), (1, -1), (0, 1), (1, 0)}
    assert len(_assignments(4, 6)) == 1 + 4 * 6 + 6 * 30 + 4 * 120 + 360


def test_the_hull_extremities_are_the_hand_and_foot_tips(spread):
    body, cams, x, masks = spread
    hull = carve(cams, list(masks), fine=0.03)
    ext, geo = hull_extremities(hull.points, hull.voxel)
    assert 4 <= len(ext) <= 6
    assert np.all(np.diff(geo) <= 0) and geo[-1] >= 0.3
    tips = tip_points(body, x)                                           # (4, 3)
    nearest = np.linalg.norm(tips[:, None] - ext[None], axis=-1).min(axis=1)
    assert nearest.max() < 0.08, nearest                                 # measured 0.02-0.04 m
    assert hull_extremities(np.zeros((1, 3)), 0.03)[0].shape == (0, 3)


def test_the_hypotheses_bend_the_limbs_to_the_tips(spread):
    """From the neutral pose at 8 headings, with the true tips given in another order and one
    spurious point, some hypothesis puts every tip within 2 cm and the joints near the truth."""
    body, _, x, _ = spread
    tips = tip_points(body, x)
    ext = np.concatenate([tips[[2, 0, 3, 1]], [[0.6, 0.6, 1.2]]])
    lo, hi = _bounds(body)
    starts = np.tile(body.join(neutral_pose(), body.translation_for([0.0, 0.0])), (8, 1))
    starts[:, ROOT_TWIST] = np.arange(8) * np.pi / 4
    hyps = extremity_hypotheses(body, starts, ext, lo, hi)
    assert hyps.shape == (8 * 3, x.size)
    assert np.all(hyps >= lo) and np.all(hyps <= hi)
    residual = np.linalg.norm(tip_points(body, hyps) - tips, axis=-1).max(axis=1)
    assert residual.min() < 0.02
    errors = [_joint_error(body, h, x) for h in hyps]
    assert min(errors) < 0.12, min(errors)                               # the neutral start: 0.25
    assert _joint_error(body, starts[1], x) > 0.2


def _initialize(body, cams, masks, settings):
    tr = Tracker(cams, settings, body=body, undistort=False)
    try:
        tr.cost.set_frame(list(masks))
        return tr.initialize(carve(cams, list(masks), fine=0.03), np.random.default_rng(3))
    finally:
        tr.release()


def test_the_extremity_branch_only_lowers_the_initialization_cost(spread):
    """It draws from a spawned stream after the rest of the initialization, so the rest makes the
    same draws: the cost can only fall, for the branch's searches."""
    body, cams, x, masks = spread
    (s0, c0, e0), (s1, c1, e1) = [_initialize(body, cams, masks, replace(FAST, init_extremities=on))
                                  for on in (False, True)]
    assert c1 <= c0
    assert e1 - e0 >= FAST.init_particles * FAST.init_layers
    if c1 == c0:
        np.testing.assert_array_equal(s1, s0)
    assert c1 < c0  # measured 0.411 against 0.429 (joints 0.120 m off against 0.142)


def test_a_tracked_frame_finds_a_new_pose_from_the_extremities(spread):
    """A walking frame, then the spread pose: the search from the walking state alone stays far
    from it; with the extremity branch the frame's joints come near the truth."""
    body, cams, x, _ = spread
    walk = walking_states(body, 1)[0]
    masks = render_masks(body, cams, np.stack([walk, x]))
    errors = {}
    for on in (False, True):
        s = replace(FAST, track_extremities=on, init_extremities=False, lost_floor=10.0, hull_distance_m=10.0)
        tr = Tracker(cams, s, body=body, undistort=False)
        try:
            res = list(track_frames(tr, [(f"{k:06d}", list(masks[k]), None) for k in range(2)], seed=0,
                                    init_state=walk))
        finally:
            tr.release()
        assert not res[1].lost
        errors[on] = _joint_error(body, res[1].state, x)
    assert errors[True] < 0.12 and errors[True] < 0.7 * errors[False], errors
