"""Camera model: projection == cv2.projectPoints, project/unproject round trips, OpenGL matrix, scaling."""

import cv2
import numpy as np
import pytest

from scapecap.geometry.camera import Camera, intrinsics, look_at

DISTS = {
    0: [],
    1: [-0.2],  # radial only: k1, or k1 k2
    2: [-0.2, 0.05],
    4: [-0.2, 0.05, 0.001, -0.002],
    5: [-0.2, 0.05, 0.001, -0.002, 0.01],
    8: [0.1, -0.05, 0.001, -0.002, 0.01, 0.3, -0.02, 0.01],
    12: [0.1, -0.05, 0.001, -0.002, 0.01, 0.3, -0.02, 0.01, 0.001, -0.002, 0.0015, 0.0005],
    14: [0.1, -0.05, 0.001, -0.002, 0.01, 0.3, -0.02, 0.01, 0.001, -0.002, 0.0015, 0.0005, 0.0, 0.0],
}


def make_camera(dist=(), size=(640, 480)):
    return look_at("cam", size, intrinsics(500.0, 505.0, 318.0, 242.0), (3.0, -2.0, 2.0), (0.0, 0.0, 1.0),
                   dist=np.asarray(dist, float))


def points_in_view(cam, n=200, seed=0):
    """World points that project inside the image (ideal projection), 1.5-6 m away."""
    rng = np.random.default_rng(seed)
    px = rng.uniform([20, 20], [cam.width - 20, cam.height - 20], size=(n, 2))
    d = np.c_[px, np.ones(n)] @ np.linalg.inv(cam.K).T
    depth = rng.uniform(1.5, 6.0, n)
    pc = d * depth[:, None]
    return (pc - cam.t) @ cam.R  # R.T @ (pc - t)


@pytest.mark.parametrize("n", sorted(DISTS))
def test_project_equals_opencv(n):
    cam = make_camera(DISTS[n])
    X = points_in_view(cam)
    rvec = cv2.Rodrigues(cam.R)[0]
    d = np.pad(np.asarray(DISTS[n], float), (0, max(0, 4 - n))) if n else None  # OpenCV takes 4 or more
    ref = cv2.projectPoints(X, rvec, cam.t, cam.K, d)[0].reshape(-1, 2)
    np.testing.assert_allclose(cam.project(X), ref, atol=1e-6)
    ideal = cv2.projectPoints(X, rvec, cam.t, cam.K, None)[0].reshape(-1, 2)
    np.testing.assert_allclose(cam.project(X, distort=False), ideal, atol=1e-6)


def test_project_batch_shape_and_behind():
    cam = make_camera(DISTS[5])
    X = points_in_view(cam, 12).reshape(3, 4, 3)
    uv = cam.project(X)
    assert uv.shape == (3, 4, 2)
    np.testing.assert_allclose(uv.reshape(-1, 2), cam.project(X.reshape(-1, 3)))
    behind = 2 * cam.center - X[0, 0]  # mirrored through the centre: behind the camera
    assert np.all(np.isnan(cam.project(behind)))


@pytest.mark.parametrize("n", sorted(DISTS))
def test_undistort_points_round_trip(n):
    cam = make_camera(DISTS[n])
    X = points_in_view(cam)
    ideal = cam.undistort_points(cam.project(X))
    np.testing.assert_allclose(ideal, cam.project(X, distort=False), atol=1e-6)


def test_rays_round_trip():
    cam = make_camera(DISTS[5])
    X = points_in_view(cam)
    o, d = cam.rays(cam.project(X))
    np.testing.assert_allclose(o, np.broadcast_to(cam.center, X.shape))
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    v = X - cam.center
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    np.testing.assert_allclose(d, v, atol=1e-9)


def test_center_depth_to_camera():
    cam = make_camera()
    np.testing.assert_allclose(cam.center, [3.0, -2.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(cam.to_camera(cam.center), 0, atol=1e-12)
    target_depth = np.linalg.norm(np.array([3.0, -2.0, 1.0]))
    np.testing.assert_allclose(cam.depth(np.array([0.0, 0.0, 1.0])), target_depth)
    np.testing.assert_allclose(cam.project(np.array([0.0, 0.0, 1.0])), cam.K[:2, 2], atol=1e-9)


def test_opengl_projection_lands_on_projected_pixel():
    cam = make_camera(size=(640, 480)).replace(K=np.array([[500.0, 3.0, 318.0], [0, 505.0, 242.0], [0, 0, 1]]))
    X = points_in_view(cam, 50)
    near, far = 0.1, 20.0
    P = cam.opengl_projection(near, far)
    clip = np.c_[X, np.ones(len(X))] @ P.T
    ndc = clip[:, :3] / clip[:, 3:]
    w, h = cam.size_wh
    x_win = (ndc[:, 0] + 1) / 2 * w  # window coordinates, origin bottom-left, pixel edges at integers
    y_win = (ndc[:, 1] + 1) / 2 * h
    u, v = x_win - 0.5, (h - y_win) - 0.5  # back to pixel centres, rows top-down (flip after readback)
    np.testing.assert_allclose(np.c_[u, v], cam.project(X, distort=False), atol=1e-9)
    assert np.all(np.abs(ndc[:, 2]) < 1)
    z = cam.depth(X)
    expected = (far + near) / (far - near) - 2 * far * near / ((far - near) * z)  # GL depth of eye z = -depth
    np.testing.assert_allclose(ndc[:, 2], expected, atol=1e-12)


@pytest.mark.parametrize("factor", [0.5, 0.25, 2.0])
def test_scaled(factor):
    cam = make_camera(DISTS[5])
    s = cam.scaled(factor)
    assert s.size_wh == (int(640 * factor), int(480 * factor))
    X = points_in_view(cam)
    np.testing.assert_allclose(s.project(X), factor * (cam.project(X) + 0.5) - 0.5, atol=1e-9)
    np.testing.assert_allclose(s.dist, cam.dist)


def test_undistort_maps_invert_distortion():
    cam = make_camera(DISTS[5])
    mx, my = cam.undistort_maps()
    assert mx.shape == (480, 640) and mx.dtype == np.float32
    vs, us = np.mgrid[40:440:50, 40:600:50]
    ideal = np.stack([us.ravel(), vs.ravel()], axis=1).astype(float)
    X = np.c_[ideal, np.ones(len(ideal))] @ np.linalg.inv(cam.K).T  # camera-frame rays, depth 1
    Xw = (X - cam.t) @ cam.R
    dist_px = cam.project(Xw)
    np.testing.assert_allclose(np.c_[mx[vs, us].ravel(), my[vs, us].ravel()], dist_px, atol=2e-3)
    mask = np.zeros((480, 640), bool)
    mask[200:260, 300:380] = True
    out = cam.undistort_mask(mask, (mx, my))
    assert out.dtype == bool and out.shape == mask.shape and 0.8 < out.sum() / mask.sum() < 1.25
    img = np.dstack([mask.astype(np.uint8) * 255] * 3)
    assert cam.undistort_image(img).shape == img.shape


def test_immutable_and_replace():
    cam = make_camera()
    with pytest.raises(Exception):
        cam.K[0, 0] = 1.0
    with pytest.raises(Exception):
        cam.name = "x"
    other = cam.replace(name="b")
    assert other.name == "b" and np.array_equal(other.K, cam.K)


@pytest.mark.parametrize("kwargs, message", [
    (dict(K=np.eye(3)[:, :2]), r"K must be \(3, 3\)"),
    (dict(K=[[0, 0, 1], [0, 1, 1], [0, 0, 1]]), "fx, fy > 0"),
    (dict(dist=[0.1] * 6), "dist must have one of"),
    (dict(dist=[0.1] * 3), "dist must have one of"),
    (dict(dist=[0.0] * 12 + [0.01, 0.0]), "tilted-sensor model"),
    (dict(dist=[np.nan] * 5), "dist contains NaN"),
    (dict(R=np.diag([1.0, 1.0, 1.1])), "R is not a rotation"),
    (dict(R=np.diag([1.0, 1.0, -1.0])), "R is not a rotation"),
    (dict(R=np.full((3, 3), np.nan)), "R contains NaN"),
    (dict(t=[0, 0]), "t must be 3"),
    (dict(t=[0, np.inf, 0]), "t must be 3 finite"),
    (dict(size_wh=(640,)), "image size"),
    (dict(size_wh=(0, 480)), "image size"),
    (dict(name=""), "camera name"),
])
def test_validation(kwargs, message):
    base = dict(name="c", size_wh=(640, 480), K=intrinsics(500, 500, 320, 240))
    base.update(kwargs)
    with pytest.raises(ValueError, match=message):
        Camera(**base)


def test_look_at_parallel_up():
    with pytest.raises(ValueError, match="parallel"):
        look_at("c", (640, 480), intrinsics(500, 500, 320, 240), (0, 0, 3), (0, 0, 0))
