"""World frame helpers: the up direction from the cameras, rotations, re-expressed cameras."""

import numpy as np
import pytest

from scapecap.geometry.camera import intrinsics, look_at
from scapecap.geometry.world import (angle_deg, cameras_up, convergence_point, nearest_axis, rotation_between,
                                     transform_cameras)
from scapecap.render.standin import ring_cameras

#: a y-up world: x' = x, y' = z, z' = -y (Blender's and many mocap tools' convention), shifted
Y_UP = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])
SHIFT = np.array([0.3, 1.2, -0.5])


def pitched_rig(pitch_deg, n=4, spread=2 * np.pi):
    """n cameras on a ring of 4 m at heights that make them look ``pitch_deg`` down at the centre."""
    K = intrinsics(500, 500, 319.5, 239.5)
    h = 1.0 + 4.0 * np.tan(np.radians(pitch_deg))
    return [look_at(f"cam{i}", (640, 480), K, (4 * np.cos(a), 4 * np.sin(a), h), (0, 0, 1.0))
            for i, a in enumerate(np.linspace(0, spread, n, endpoint=False))]


@pytest.mark.parametrize("pitch", [-10, 0, 20, 60, 85])
def test_up_of_an_upright_rig_is_z_whatever_the_pitch(pitch):
    assert angle_deg(cameras_up(pitched_rig(pitch)), (0, 0, 1)) < 1e-6


def test_up_of_cameras_on_one_side_and_of_one_camera():
    # x axes spanning only ~60 degrees, pitched 50 deg down: still z (the mean image-up would tilt)
    assert angle_deg(cameras_up(pitched_rig(50, n=3, spread=np.radians(60))), (0, 0, 1)) < 1e-6
    one = pitched_rig(20, n=1)
    assert angle_deg(cameras_up(one), (0, 0, 1)) == pytest.approx(20, abs=1e-6)  # its image-up only


def test_up_in_a_y_up_world_and_back():
    cams = transform_cameras(ring_cameras(4), Y_UP, SHIFT)
    up = cameras_up(cams)
    assert nearest_axis(up) == "+y" and angle_deg(up, (0, 1, 0)) < 1e-6
    rot = rotation_between(up, (0, 0, 1))
    back = transform_cameras(cams, rot, np.zeros(3))
    assert angle_deg(cameras_up(back), (0, 0, 1)) < 1e-6
    for a, b in zip(back, ring_cameras(4)):  # the original rig, up to the shift
        np.testing.assert_allclose(a.R, b.R, atol=1e-12)
        np.testing.assert_allclose(a.center, b.center + rot @ SHIFT, atol=1e-12)


def test_transform_cameras_keeps_every_pixel():
    rng = np.random.default_rng(0)
    cams = ring_cameras(3, dist=np.array([-0.1, 0.02, 0.001, -0.001, 0.0]))
    pts = rng.uniform([-0.5, -0.5, 0.0], [0.5, 0.5, 1.8], (50, 3))
    rot = rotation_between(rng.normal(size=3), rng.normal(size=3))
    shift = rng.normal(size=3)
    moved = transform_cameras(cams, rot, shift)
    for a, b in zip(cams, moved):
        np.testing.assert_allclose(b.project(pts @ rot.T + shift), a.project(pts), atol=1e-9)
    with pytest.raises(ValueError, match="proper rotation"):
        transform_cameras(cams, -np.eye(3), shift)


def test_rotation_between_any_pair():
    rng = np.random.default_rng(1)
    pairs = [(rng.normal(size=3), rng.normal(size=3)) for _ in range(20)]
    pairs += [((0, 0, 1), (0, 0, 1)), ((0, 0, 1), (0, 0, -1)), ((1, 0, 0), (-2, 0, 0)), ((0, 1, 0), (0, 0, 1))]
    for a, b in pairs:
        r = rotation_between(a, b)
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0)
        np.testing.assert_allclose(r @ (np.asarray(a) / np.linalg.norm(a)), np.asarray(b) / np.linalg.norm(b),
                                   atol=1e-12)


def test_convergence_point_is_where_the_rig_looks():
    np.testing.assert_allclose(convergence_point(ring_cameras(4, target=(0.2, -0.1, 0.9))), [0.2, -0.1, 0.9],
                               atol=1e-9)


def test_upright_up_only_where_the_rig_says_so():
    from scapecap.geometry.world import upright_up

    ring = pitched_rig(20)
    assert angle_deg(upright_up(ring), (0, 0, 1)) < 1e-6
    assert nearest_axis(upright_up(transform_cameras(ring, Y_UP, SHIFT))) == "+y"
    roll = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])  # 90 degrees about the optical axis
    for pitch in (0, 10, 20, 60):  # on their side, whatever the pitch: up is not judged
        portrait = [c.replace(R=roll @ c.R, size_wh=(480, 640)) for c in pitched_rig(pitch)]
        assert upright_up(portrait) is None, pitch
    assert upright_up(portrait[:2] + ring[2:]) is None  # a mix
    assert upright_up(ring[:1]) is None
    rng = np.random.default_rng(2)  # a few degrees of roll still count as upright
    rolls = rng.normal(0.0, np.radians(3.0), len(ring))  # about each optical axis
    rolled = [c.replace(R=rotation_between((1, 0, 0), (np.cos(a), np.sin(a), 0)) @ c.R) for c, a in zip(ring, rolls)]
    assert angle_deg(upright_up(rolled), (0, 0, 1)) < 5
