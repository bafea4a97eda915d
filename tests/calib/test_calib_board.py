"""Board definitions (calib/*.yaml): reading, validation messages, geometry, printable images."""

import cv2
import numpy as np
import pytest
import yaml

from scapecap.calib.board import Board, board_document, board_from_dict, read_board, write_board_image
from scapecap.calib.detect import detect_board
from scapecap.errors import InputError

CHARUCO = dict(format_version=1, type="charuco", squares=[7, 5], square_m=0.2, marker_m=0.15, dictionary="DICT_4X4_250")
CHECKER = dict(format_version=1, type="checkerboard", inner_corners=[9, 6], square_m=0.1)


def test_shipped_boards():
    b = read_board("calib/charuco_7x5.yaml")
    assert (b.type, b.squares, b.inner_corners, b.n_corners) == ("charuco", (7, 5), (6, 4), 24)
    assert b.dictionary == "DICT_4X4_250" and 0 < b.marker_m < b.square_m
    c = read_board("calib/checkerboard_9x6.yaml")
    assert (c.type, c.squares, c.inner_corners, c.n_corners) == ("checkerboard", (10, 7), (9, 6), 54)


def test_default_board_is_the_shipped_one():
    from scapecap.calib.board import DEFAULT_BOARD, default_board

    assert board_document(default_board()) == DEFAULT_BOARD == yaml.safe_load(open("calib/charuco_7x5.yaml"))


def test_document_round_trip():
    for doc in (CHARUCO, CHECKER):
        assert board_document(board_from_dict(doc)) == doc


def test_object_points_match_opencv_charuco():
    b = board_from_dict(CHARUCO)
    ref = b.cv_board().getChessboardCorners().astype(np.float64) - [b.square_m, b.square_m, 0]
    np.testing.assert_allclose(b.object_points(), ref, atol=1e-6)
    assert np.allclose(b.object_points()[0], 0)


def _assert_bad_board_names_file_and_field(tmp_path, base, change, field):
    """``base`` with ``change`` applied (None removes a key) must fail naming the file and ``field``."""
    doc = dict(base)
    for k, v in change.items():
        if v is None:
            doc.pop(k)
        else:
            doc[k] = v
    p = tmp_path / "board.yaml"
    p.write_text(yaml.safe_dump(doc))
    with pytest.raises(InputError) as e:
        read_board(p)
    assert str(p) in str(e.value) and field in str(e.value)


@pytest.mark.parametrize("change, field", [
    ({"type": None}, "type"),
    ({"type": "circles"}, "type"),
    ({"squares": [7]}, "squares"),
    ({"squares": [7.5, 5]}, "squares"),
    ({"squares": [2, 5]}, "squares"),
    ({"square_m": None}, "square_m"),
    ({"square_m": -0.1}, "square_m"),
    ({"square_m": float("nan")}, "square_m"),
    ({"square_m": 200}, "square_m"),
    ({"marker_m": 0.25}, "marker_m"),
    ({"marker_m": None}, "marker_m"),
    ({"dictionary": "DICT_FOO"}, "dictionary"),
    ({"dictionary": "DICT_4X4_50", "squares": [11, 11]}, "dictionary"),
    ({"format_version": 7}, "format_version"),
])
def test_bad_charuco_names_file_and_field(tmp_path, change, field):
    _assert_bad_board_names_file_and_field(tmp_path, CHARUCO, change, field)


@pytest.mark.parametrize("change, field", [
    ({"inner_corners": None}, "inner_corners"),
    ({"inner_corners": [9, 7]}, "inner_corners"),  # same parity: ambiguous under a half turn
    ({"inner_corners": [2, 5]}, "inner_corners"),
    ({"square_m": "ten"}, "square_m"),
])
def test_bad_checkerboard_names_file_and_field(tmp_path, change, field):
    _assert_bad_board_names_file_and_field(tmp_path, CHECKER, change, field)


def test_not_a_mapping(tmp_path):
    p = tmp_path / "b.yaml"
    p.write_text("- 1\n- 2\n")
    with pytest.raises(InputError, match="b.yaml"):
        read_board(p)


@pytest.mark.parametrize("doc", [CHARUCO, CHECKER])
def test_printed_image_mapping_matches_detection(doc):
    b = board_from_dict(doc)
    image, A = b.printed_image(px_per_square=24, margin_squares=0.5)
    assert image.dtype == np.uint8
    det, reason = detect_board(b, cv2.GaussianBlur(image, (0, 0), 0.7))
    assert det is not None, reason
    expected = b.object_points()[det.ids, :2] @ A[:, :2].T + A[:, 2]
    np.testing.assert_allclose(det.corners, expected, atol=0.15)


def test_write_board_image(tmp_path):
    b = board_from_dict(CHECKER)
    p = write_board_image(tmp_path / "b.png", b, px_per_square=50)
    img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
    assert img.shape == (8 * 50, 11 * 50)
    # the square diagonally outside corner 0 is black, the opposite one white
    assert img[25 + 25, 25 + 25] == 0 and img[-50, -50] == 255


def test_board_is_frozen():
    b = board_from_dict(CHARUCO)
    assert isinstance(b, Board)
    with pytest.raises(Exception):
        b.square_m = 1.0
