"""The studio ring and the lens distortion really applied to renders."""

import cv2
import numpy as np
import pytest

from scapecap.synth import rig


def test_ring_geometry():
    cams = rig.studio_ring(5, np.random.default_rng(1))
    assert [c.name for c in cams] == [f"cam{i}" for i in range(5)]
    for c in cams:
        assert c.size_wh == (640, 480)
        r = np.hypot(*c.center[:2])
        assert 3.0 <= r <= 4.0 and 1.5 <= c.center[2] <= 2.5
        assert 500 <= c.K[0, 0] <= 600 and -0.1 <= c.dist[0] <= -0.05
        u, v = c.project(np.array(rig.LOOK_AT_M))  # the body centre is near the image centre
        assert abs(u - 319.5) < 40 and abs(v - 239.5) < 40
    az = np.sort(np.arctan2([c.center[1] for c in cams], [c.center[0] for c in cams]))
    gaps = np.diff(np.r_[az, az[0] + 2 * np.pi])
    assert gaps.min() > 2 * np.pi / 5 - 0.25  # evenly spread


def test_ring_scales_focal_with_width_and_rejects_zero():
    a = rig.studio_ring(2, np.random.default_rng(3))
    b = rig.studio_ring(2, np.random.default_rng(3), size_wh=(160, 120))
    np.testing.assert_allclose(b[0].K[0, 0], a[0].K[0, 0] / 4)
    with pytest.raises(ValueError, match="n_cameras"):
        rig.studio_ring(0)


def test_warp_maps_distorted_pixels_to_their_ideal_render_location():
    cam = rig.studio_ring(1, np.random.default_rng(2))[0]
    warp = rig.distortion_warp(cam)
    rc = warp.render_camera
    assert not rc.has_distortion and rc.width > cam.width and rc.height > cam.height
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(-1, 1, (50, 2)), rng.uniform(0, 1.8, 50)]
    d = cam.project(pts)  # distorted pixels of the real camera
    ideal = rc.project(pts)  # where the ideal render draws them
    inside = (d[:, 0] > 1) & (d[:, 0] < cam.width - 2) & (d[:, 1] > 1) & (d[:, 1] < cam.height - 2)
    d = d[inside]
    mx = cv2.remap(warp.map_x, d[:, 0].astype(np.float32), d[:, 1].astype(np.float32), cv2.INTER_LINEAR)
    my = cv2.remap(warp.map_y, d[:, 0].astype(np.float32), d[:, 1].astype(np.float32), cv2.INTER_LINEAR)
    np.testing.assert_allclose(np.c_[mx.ravel(), my.ravel()], ideal[inside], atol=0.02)
    # every distorted pixel's ideal location lies on the padded canvas
    assert warp.map_x.min() >= 0 and warp.map_x.max() <= rc.width - 1
    assert warp.map_y.min() >= 0 and warp.map_y.max() <= rc.height - 1


def test_straight_edge_comes_out_curved_as_the_camera_projects_it():
    cam = rig.studio_ring(1, np.random.default_rng(4))[0]
    warp = rig.distortion_warp(cam)
    rc = warp.render_camera
    # a straight world line across the top of the view (camera frame: y = -0.38 z, z = 3 m)
    a_cam, b_cam = np.array([-2.2, -1.14, 3.0]), np.array([2.2, -1.14, 3.0])
    a, b = (a_cam - cam.t) @ cam.R, (b_cam - cam.t) @ cam.R  # R.T (x - t)
    s = np.linspace(0, 1, 400)[:, None]
    line = a + s * (b - a)
    ideal = rc.project(line)
    img = np.zeros((rc.height, rc.width), np.uint8)
    pts = np.round(ideal * 16).astype(np.int32).reshape(-1, 1, 2)
    poly = np.concatenate([pts, [[[pts[-1, 0, 0], 0]], [[pts[0, 0, 0], 0]]]])  # fill above the line
    cv2.fillPoly(img, [poly], 255, lineType=cv2.LINE_AA, shift=4)
    out = rig.distort_image(img.astype(np.float32), warp)
    expected = cam.project(line)
    cols, rows = [], []
    for u in range(40, cam.width - 40, 20):  # edge row per column: where the value crosses 127.5
        col = out[:, u]
        k = int(np.argmax(col < 127.5))
        if 0 < k < cam.height - 1:
            frac = (col[k - 1] - 127.5) / (col[k - 1] - col[k])
            cols.append(u)
            rows.append(k - 1 + frac - 0.5)  # crossing between pixel centres k-1 and k
    cols, rows = np.array(cols), np.array(rows)
    assert len(cols) > 10
    exp_rows = np.interp(cols, expected[:, 0], expected[:, 1])
    np.testing.assert_allclose(rows, exp_rows, atol=0.6)
    chord = np.interp(cols, [cols[0], cols[-1]], [rows[0], rows[-1]])
    assert np.abs(rows - chord).max() > 2.0  # it is curved, by pixels
