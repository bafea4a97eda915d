"""Board detection on synthetic views: accuracy, orientation, rejection of blurred/partial/missing boards."""

import cv2
import numpy as np
import pytest

from scapecap.calib import synthetic as S
from scapecap.calib.board import board_from_dict
from scapecap.calib.detect import detect_board, estimate_blur_px
from scapecap.geometry.camera import intrinsics, look_at

CHARUCO = dict(type="charuco", squares=[7, 5], square_m=0.2, marker_m=0.15, dictionary="DICT_4X4_250")
CHECKER = dict(type="checkerboard", inner_corners=[9, 6], square_m=0.1)


def camera():
    return look_at("c", (640, 480), intrinsics(520, 520, 321.0, 238.5), (0.3, -2.2, 1.6), (0.1, 0.0, 1.0),
                   dist=[-0.06, 0.02, 0, 0, 0])


def held_pose(board, in_plane_deg=0.0):
    cam = camera()
    return S._pose_from_face(cam.center - np.array([0.1, 0.0, 1.0]), np.deg2rad(in_plane_deg), [0.1, 0.0, 1.0],
                             board.centre)


def view(board, pose, blur=0.5, noise=1.0, seed=0):
    cam = camera()
    rng = np.random.default_rng(seed)
    img = S.render_board_view(board, cam, pose)
    img = cv2.GaussianBlur(img, (0, 0), blur) if blur > 0 else img
    img = img + rng.normal(0, noise, img.shape)
    return cam, np.clip(np.round(img), 0, 255).astype(np.uint8)


def truth(board, cam, pose, ids):
    X = board.object_points()[ids]
    return cam.project(X @ pose[:3, :3].T + pose[:3, 3])


@pytest.mark.parametrize("doc", [CHARUCO, CHECKER])
@pytest.mark.parametrize("turn", [0.0, 25.0, 180.0])
def test_detected_corners_match_projection(doc, turn):
    board = board_from_dict(doc)
    pose = held_pose(board, turn)
    cam, img = view(board, pose)
    det, reason = detect_board(board, img)
    assert det is not None, reason
    assert len(det.ids) == board.n_corners
    err = np.linalg.norm(det.corners - truth(board, cam, pose, det.ids), axis=1)
    assert np.median(err) < 0.1 and err.max() < 0.5, (np.median(err), err.max())  # includes corner order


def test_bgr_input_accepted():
    board = board_from_dict(CHARUCO)
    _, img = view(board, held_pose(board))
    det, _ = detect_board(board, cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    assert det is not None


def test_no_board():
    board = board_from_dict(CHARUCO)
    det, reason = detect_board(board, np.full((480, 640), 128, np.uint8))
    assert det is None and reason == "no board"


def test_blurred_rejected_and_blur_estimate_grows():
    board = board_from_dict(CHARUCO)
    pose = held_pose(board)
    estimates = []
    for sigma in (0.0, 1.0, 2.0):
        _, img = view(board, pose, blur=sigma, noise=0.0)
        det, reason = detect_board(board, img, max_blur_px=100)
        assert det is not None, reason
        estimates.append(det.blur_px)
    assert estimates[0] < estimates[1] < estimates[2]
    assert abs(estimates[2] - np.hypot(2.0, estimates[0])) < 0.6
    _, img = view(board, pose, blur=2.0, noise=0.0)
    det, reason = detect_board(board, img, max_blur_px=1.5)
    assert det is None and reason.startswith("blurred")


def test_partial_rejected():
    board = board_from_dict(CHARUCO)
    pose = held_pose(board)
    cam, img = view(board, pose)
    det, _ = detect_board(board, img)
    xs = det.corners[:, 0]
    img[:, : int(np.median(xs)) + 5] = 128  # hide more than half of the board
    det2, reason = detect_board(board, img)
    assert det2 is None and reason.startswith("partial")
    det3, reason3 = detect_board(board, img, min_corner_fraction=0.1)
    assert det3 is not None and len(det3.ids) < board.n_corners, reason3


def test_board_seen_from_behind_is_not_detected():
    board = board_from_dict(CHARUCO)
    pose = held_pose(board)
    flip = np.diag([-1.0, 1.0, -1.0, 1.0])  # half turn about the board's y axis: back to the camera
    _, img = view(board, pose @ flip)
    det, reason = detect_board(board, img)
    assert det is None


def test_estimate_blur_degenerate():
    assert estimate_blur_px(np.zeros((50, 50), np.uint8), np.array([[10.0, 10.0], [11, 10], [10, 11]])) == float("inf")
