"""Synthetic board images: poses, determinism, shapes."""

import numpy as np

from scapecap.calib import synthetic as S
from scapecap.calib.board import board_from_dict

CHARUCO = dict(type="charuco", squares=[7, 5], square_m=0.2, marker_m=0.15, dictionary="DICT_4X4_250")


def test_random_board_poses():
    board = board_from_dict(CHARUCO)
    cams = S.ring_cameras(4)
    for kwargs in ({}, {"board": board}, {"board": board, "cameras": cams}):
        poses = S.random_board_poses(np.random.default_rng(1), 9, **kwargs)
        assert len(poses) == 9
        np.testing.assert_allclose(poses[0], S.floor_pose())
        for T in poses:
            R = T[:3, :3]
            np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
            assert np.isclose(np.linalg.det(R), 1.0)
            assert T[2, 3] > -0.5
        again = S.random_board_poses(np.random.default_rng(1), 9, **kwargs)
        np.testing.assert_array_equal(np.array(poses), np.array(again))
    assert len(S.random_board_poses(np.random.default_rng(0), 3, floor_first=False)) == 3
    no_floor = S.random_board_poses(np.random.default_rng(0), 3, floor_first=False)
    assert not np.allclose(no_floor[0], S.floor_pose())


def test_aimed_poses_face_their_camera():
    board = board_from_dict(CHARUCO)
    cams = S.ring_cameras(4)
    poses = S.random_board_poses(np.random.default_rng(2), 9, board=board, cameras=cams)
    for k, T in enumerate(poses[1:]):
        cam = cams[k % 4]
        face = -T[:3, 2]  # printed face looks along -board z
        centre = T[:3, :3] @ board.centre + T[:3, 3]
        to_cam = cam.center - centre
        assert face @ to_cam > 0  # the aimed camera sees the printed side


def test_render_board_images_shapes_and_seed():
    board = board_from_dict(CHARUCO)
    cams = S.ring_cameras(2, size_wh=(160, 120))
    poses = S.random_board_poses(np.random.default_rng(0), 2, board=board)
    a = S.render_board_images(board, cams, poses, np.random.default_rng(5))
    b = S.render_board_images(board, cams, poses, np.random.default_rng(5))
    assert list(a) == ["cam0", "cam1"]
    for name in a:
        assert len(a[name]) == 2
        for im, im2 in zip(a[name], b[name]):
            assert im.shape == (120, 160) and im.dtype == np.uint8
            np.testing.assert_array_equal(im, im2)


def test_floor_board_appears_where_projected():
    board = board_from_dict(CHARUCO)
    cam = S.ring_cameras(1)[0]
    img = S.render_board_view(board, cam, S.floor_pose())
    # the centre of the black square diagonally outside corner 0 (board (-sq/2, -sq/2)) renders black,
    # a point of the white margin renders white
    sq = board.square_m
    black = cam.project(S.floor_pose()[:3, :3] @ np.array([-sq / 2, -sq / 2, 0]))
    white = cam.project(S.floor_pose()[:3, :3] @ np.array([-sq * 1.25, board.centre[1], 0]))
    assert img[int(round(black[1])), int(round(black[0]))] < 30
    assert img[int(round(white[1])), int(round(white[0]))] > 225


def test_write_board_images(tmp_path):
    imgs = {"a": [np.zeros((4, 5), np.uint8)] * 3, "b": [np.zeros((4, 5), np.uint8)] * 3}
    paths = S.write_board_images(tmp_path, imgs)
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["000.png", "001.png", "002.png"]
    assert len(paths) == 6
