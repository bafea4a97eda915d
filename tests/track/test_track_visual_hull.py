import cv2
import numpy as np
import pytest

from scapecap.track.synthetic import ring_cameras
from scapecap.track.visual_hull import carve, default_volume, front_direction, heading_candidates


def elliptic_column_masks(cams, a=0.25, b=0.12, h=1.7, cx=0.3, cy=-0.2, yaw=0.4):
    """Masks of a vertical elliptic column (convex: its image is the hull of projected rim points)."""
    t = np.linspace(0, 2 * np.pi, 96, endpoint=False)
    c, s = np.cos(yaw), np.sin(yaw)
    ring = np.stack([a * np.cos(t), b * np.sin(t)], 1) @ np.array([[c, -s], [s, c]]).T + [cx, cy]
    pts = np.concatenate([np.column_stack([ring, np.zeros(len(t))]), np.column_stack([ring, np.full(len(t), h)])])
    masks = []
    for cam in cams:
        uv = cam.project(pts).astype(np.float32)
        m = np.zeros((cam.height, cam.width), np.uint8)
        hull = np.round(cv2.convexHull(uv)[:, 0] * 16).astype(np.int32)
        cv2.fillConvexPoly(m, hull, 1, cv2.LINE_8, 4)
        masks.append(m.astype(bool))
    return masks


def test_centroid_height_heading_of_known_shape():
    cams = ring_cameras(4, (200, 150))
    hull = carve(cams, elliptic_column_masks(cams))
    np.testing.assert_allclose(hull.centroid[:2], [0.3, -0.2], atol=0.02)
    assert abs(hull.centroid[2] - 0.85) < 0.04
    assert abs(hull.height - 1.7) < 0.04
    assert hull.bottom < 0.05
    h = heading_candidates(hull)
    # the thin axis of the column is its local y: heading = yaw (front = (sin, -cos)) mod pi
    err = abs((h[0] - 0.4 + np.pi / 2) % np.pi - np.pi / 2)
    assert err < np.radians(6)
    assert abs(h[1] - h[0] - np.pi) < 1e-12
    sd, axes = hull.principal_axes()
    assert sd[0] > sd[1] > sd[2] and abs(axes[2, 0]) > 0.95  # tallest axis vertical
    assert 0.7 * np.pi * 0.25 * 0.12 * 1.7 < hull.volume_m3 < 2.0 * np.pi * 0.25 * 0.12 * 1.7


def test_missing_and_empty_views():
    cams = ring_cameras(4, (160, 120))
    masks = elliptic_column_masks(cams)
    masks[1] = None
    hull = carve(cams, masks)
    assert hull.views == 3 and abs(hull.height - 1.7) < 0.06
    empty = carve(cams, [np.zeros((120, 160), bool)] * 4)
    assert empty.empty and empty.views == 0
    with pytest.raises(ValueError, match="empty"):
        heading_candidates(empty)


def test_bad_inputs_and_helpers():
    cams = ring_cameras(2, (160, 120))
    with pytest.raises(ValueError, match="one mask"):
        carve(cams, [None])
    with pytest.raises(ValueError, match=r"\(120, 160\)"):
        carve(cams, [np.zeros((10, 10), bool), None])
    lo, hi = default_volume(cams)
    assert lo[2] == 0 and hi[2] > 2 and np.all(lo[:2] < 0) and np.all(hi[:2] > 0)
    np.testing.assert_allclose(front_direction(0.0), [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(front_direction(np.pi / 2), [1, 0, 0], atol=1e-12)
