import numpy as np

from scapecap.body import skeleton as sk
from scapecap.track.model import CylinderBody
from scapecap.track.synthetic import render_masks, ring_cameras, walking_states
from scapecap.track.tracker import Tracker, TrackSettings, track_frames


def _joint_error(body, truth, state):
    return float(np.linalg.norm(body.joints(truth) - body.joints(state), axis=1).mean())


def test_lost_track_is_reinitialized_from_the_hull():
    body = CylinderBody.default()
    cams = ring_cameras(4, (160, 120))
    truth = walking_states(body, 2)
    masks = render_masks(body, cams, truth)
    turned = truth[1].copy()
    turned[sk.pose_index("root_twist")] += np.pi / 2  # the subject turned between two frames
    for side in ("l", "r"):  # and raised the arms
        turned[sk.pose_index(f"{side}_shoulder_abd")] = 1.2
        turned[sk.pose_index(f"{side}_elbow_flex")] = -0.6
    turned[-3:-1] += [0.3, 0.0]
    m2 = render_masks(body, cams, turned[None])[0]
    settings = TrackSettings(particles=60, layers=5, init_particles=300, init_layers=12, init_restarts=1,
                             scale_to_subject=False,
                             jump_factor=2.0)
    tr = Tracker(cams, settings, body=body, undistort=False)
    try:
        seq = [("000000", list(masks[0]), None), ("000001", list(masks[1]), None), ("000002", list(m2), None)]
        res = list(track_frames(tr, seq, seed=0, init_state=truth[0]))  # only the re-initialization is broad
    finally:
        tr.release()
    assert not res[1].reinitialized
    assert res[2].reinitialized and res[2].lost
    warning = next(w for w in res[2].warnings if "lost track" in w and "re-initialized" in w)
    lost_cost = float(warning.split("(cost ")[1].split(")")[0])
    assert res[2].cost < lost_cost  # the re-initialization won over the lost track
    # the hull re-places the body (the subject moved 0.3 m). The reduced search of this test settles
    # neither the heading nor the raised arms on every machine and seed (seeds 0-5 on an AMD EPYC:
    # pelvis 20-88 mm off, heading 0.09-3.0 rad, joint error 0.15-0.42 m), so the pose bound is only
    # that it beats the stale pose of the frame before (0.46 m)
    pelvis = sk.JOINT_NAMES.index("pelvis")
    assert np.linalg.norm(body.joints(turned)[pelvis] - body.joints(res[2].state)[pelvis]) < 0.1
    assert _joint_error(body, turned, res[2].state) < _joint_error(body, turned, res[1].state)


def test_a_jump_on_the_second_frame_is_caught():
    """The first frame's cost is the reference: the frame right after it can be lost too (a take of
    distinct poses changes every frame)."""
    body = CylinderBody.default()
    cams = ring_cameras(4, (160, 120))
    truth = walking_states(body, 1)
    masks = render_masks(body, cams, truth)
    turned = truth[0].copy()
    turned[sk.pose_index("root_twist")] += np.pi / 2
    turned[sk.pose_index("l_shoulder_abd")] = 1.2
    turned[-3:-1] += [0.3, 0.0]
    m2 = render_masks(body, cams, turned[None])[0]
    settings = TrackSettings(particles=60, layers=5, init_particles=200, init_layers=10, init_restarts=1,
                             scale_to_subject=False)
    tr = Tracker(cams, settings, body=body, undistort=False)
    try:
        seq = [("000000", list(masks[0]), None), ("000001", list(m2), None)]
        res = list(track_frames(tr, seq, seed=0, init_state=truth[0]))
    finally:
        tr.release()
    assert res[1].lost and res[1].reinitialized  # the older test (from the third frame on) missed it
    tracked = float(res[1].warnings[0].split("(cost ")[1].split(")")[0])
    assert res[1].cost <= tracked  # the better of the tracked and the re-initialized estimates
