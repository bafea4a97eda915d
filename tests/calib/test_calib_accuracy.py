"""Calibration accuracy on a synthetic 4-camera ring (issue 2, section 5), and the rig-level errors."""

import numpy as np
import pytest
from click.testing import CliRunner

from scapecap.calib import synthetic as S
from scapecap.calib.board import read_board
from scapecap.calib.calibrate import calibrate_rig, camera_errors, detect_all
from scapecap.calib.cli import command, convert_command
from scapecap.errors import InputError
from scapecap.io.calibration import read_calibration, read_calibration_with_metadata, write_calibration

BOARD = "calib/charuco_7x5.yaml"


def make_rig(seed, n_images, radius_m=2.5, board_path=BOARD):
    board = read_board(board_path)
    rng = np.random.default_rng(seed)
    cams = S.ring_cameras(4, radius_m=radius_m, rng=rng)
    poses = S.random_board_poses(rng, n_images, board=board, cameras=cams)
    images = S.render_board_images(board, cams, poses, rng)
    return board, cams, poses, images


@pytest.fixture(scope="module")
def rig():
    board, cams, poses, images = make_rig(0, 24)
    files = {c: {f"{k:03d}": im for k, im in enumerate(v)} for c, v in images.items()}
    det, rej, sizes = detect_all(board, files)
    return board, cams, poses, images, det, rej, sizes


@pytest.fixture(scope="module")
def result(rig):
    board, cams, poses, images, det, rej, sizes = rig
    return calibrate_rig(board, det, sizes, [c.name for c in cams], None, rej)


def check_accuracy(cameras, truth, reports):
    for e in camera_errors(cameras, truth):
        assert e["focal_pct"] < 0.5, e
        assert e["principal_px"] < 2.0, e
        assert e["centre_mm"] < 5.0, e
        assert e["rotation_deg"] < 0.2, e
    for r in reports:
        assert r.rms_after_px < 0.5, (r.name, r.rms_after_px)


def test_accuracy_ring_of_four(rig, result):
    board, cams, *_ = rig
    assert [c.name for c in result.cameras] == [c.name for c in cams]
    check_accuracy(result.cameras, cams, result.reports)
    for c in result.cameras:
        assert c.center[2] > 0


def test_report_and_metadata(rig, result):
    board = rig[0]
    assert result.floor_image == "000"
    md = result.metadata(board)
    assert set(md["cameras"]) == {"cam0", "cam1", "cam2", "cam3"}
    # the adjustment lowers the total error (chained cameras start far off); one camera may rise a little
    assert max(r.rms_after_px for r in result.reports) < max(r.rms_before_px for r in result.reports)
    for r in result.reports:
        assert len(r.images_used) >= 4
        assert md["cameras"][r.name]["images_used"] == len(r.images_used)
    assert md["board"]["type"] == "charuco"
    # images without a board are listed in a warning for that camera
    for r in result.reports:
        if r.images_without_board:
            assert any(r.name in w and r.images_without_board[0] in w for w in result.warnings)


def test_floor_pose_is_world(result):
    np.testing.assert_allclose(result.board_poses["000"], S.floor_pose())


def test_too_few_images_names_camera(rig):
    board, cams, poses, images, det, rej, sizes = rig
    det2 = dict(det)
    det2["cam2"] = dict(list(sorted(det["cam2"].items()))[:3])
    with pytest.raises(InputError, match="camera 'cam2'.*need at least 4"):
        calibrate_rig(board, det2, sizes, None, None, rej)


def test_unlinked_camera_is_named(rig):
    board, cams, poses, images, det, rej, sizes = rig
    # cam3 loses the floor image, and the other cameras lose every image cam3 saw
    det2 = {c: dict(v) for c, v in det.items()}
    det2["cam3"] = {i: d for i, d in det["cam3"].items() if i != "000"}
    for c in ("cam0", "cam1", "cam2"):
        det2[c] = {i: d for i, d in det[c].items() if i not in det2["cam3"]}
    with pytest.raises(InputError, match=r"not linked to the world through shared board views: cam3 \(sees"):
        calibrate_rig(board, det2, sizes, None, None, rej)


def test_wrong_floor_image_puts_cameras_below_floor(rig):
    board, cams, poses, images, det, rej, sizes = rig
    # a held board facing one camera: cameras on the far side end up "below the floor"
    upright = [i for i in sorted(det["cam0"]) if i != "000" and abs(poses[int(i)][2, 2]) < 0.5]
    assert upright
    with pytest.raises(InputError, match="below the floor|not linked"):
        calibrate_rig(board, det, sizes, None, upright[0], rej)


def test_floor_image_not_found(rig):
    board, cams, poses, images, det, rej, sizes = rig
    with pytest.raises(InputError, match="--floor-image: no image 'nope'"):
        calibrate_rig(board, det, sizes, None, "nope", rej)
    det2 = {c: {i: d for i, d in v.items() if i != "000"} for c, v in det.items()}
    rej2 = {c: dict(v, **{"000": "no board"}) for c, v in rej.items()}
    with pytest.raises(InputError, match="floor image '000': the board was not found"):
        calibrate_rig(board, det2, sizes, None, None, rej2)


def test_cli_calibrate_with_truth(rig, tmp_path):
    board, cams, poses, images, *_ = rig
    sub = {c: v[:14] for c, v in images.items()}
    S.write_board_images(tmp_path / "boards", sub)
    write_calibration(tmp_path / "truth.yaml", cams)
    out = tmp_path / "calibration.yaml"
    r = CliRunner().invoke(command, [str(tmp_path / "boards"), "--board", BOARD, "-o", str(out),
                                     "--truth", str(tmp_path / "truth.yaml")])
    assert r.exit_code == 0, r.output + repr(r.exception)
    assert "rms after px" in r.output and "centre mm" in r.output
    for name in ("cam0", "cam1", "cam2", "cam3"):
        assert name in r.output
    got, md = read_calibration_with_metadata(out)
    assert [c.name for c in got] == ["cam0", "cam1", "cam2", "cam3"]
    assert md["floor_image"] == "000" and "rms_after_px" in md["cameras"]["cam0"]
    # convert to Anipose TOML and back
    toml = tmp_path / "calibration.toml"
    r = CliRunner().invoke(convert_command, [str(out), str(toml)])
    assert r.exit_code == 0, r.output
    back = read_calibration(toml)
    for a, b in zip(got, back):
        np.testing.assert_allclose(a.K, b.K)
        np.testing.assert_allclose(a.R, b.R, atol=1e-12)
        np.testing.assert_allclose(a.t, b.t, atol=1e-12)


def test_cli_errors(tmp_path):
    r = CliRunner().invoke(command, [str(tmp_path / "missing"), "--board", BOARD])
    assert isinstance(r.exception, InputError) and "board image folder not found" in str(r.exception)
    r = CliRunner().invoke(command, ["--board", BOARD])
    assert isinstance(r.exception, InputError)
    # a --truth that cannot be read stops the command before the calibration, and nothing is written
    (tmp_path / "boards" / "cam0").mkdir(parents=True)
    out = tmp_path / "calibration.yaml"
    r = CliRunner().invoke(command, [str(tmp_path / "boards"), "--board", BOARD, "-o", str(out),
                                     "--truth", str(tmp_path / "nope.yaml")])
    assert isinstance(r.exception, InputError) and "nope.yaml" in str(r.exception) and not out.exists()


def test_cli_print_board(tmp_path):
    for name in ("charuco_7x5", "checkerboard_9x6"):
        out = tmp_path / f"{name}.png"
        r = CliRunner().invoke(command, ["--board", f"calib/{name}.yaml", "--print-board", "-o", str(out)])
        assert r.exit_code == 0, r.output
        assert 0 < out.stat().st_size < 200_000


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_accuracy_far_ring_more_images(seed):
    # 3 m away the squares span ~25 px; more images are needed for the same accuracy
    board, cams, poses, images = make_rig(seed, 36, radius_m=3.0)
    files = {c: {f"{k:03d}": im for k, im in enumerate(v)} for c, v in images.items()}
    det, rej, sizes = detect_all(board, files)
    res = calibrate_rig(board, det, sizes, None, None, rej)
    check_accuracy(res.cameras, cams, res.reports)


def test_mirrored_camera_does_not_pass_silently(rig):
    board, cams, poses, images, det, rej, sizes = rig
    files = {c: {f"{k:03d}": (im[:, ::-1].copy() if c == "cam1" else im) for k, im in enumerate(v)}
             for c, v in images.items()}
    det2, rej2, sizes2 = detect_all(board, {c: files[c] for c in ("cam1",)})
    det2 = dict(det, **det2)
    rej2 = dict(rej, **rej2)
    with pytest.raises(InputError, match="cam1"):
        calibrate_rig(board, det2, sizes, None, None, rej2)


@pytest.mark.slow
def test_checkerboard_rig():
    board, cams, poses, images = make_rig(4, 30, radius_m=2.5, board_path="calib/checkerboard_9x6.yaml")
    files = {c: {f"{k:03d}": im for k, im in enumerate(v)} for c, v in images.items()}
    det, rej, sizes = detect_all(board, files)
    res = calibrate_rig(board, det, sizes, None, None, rej)
    for e in camera_errors(res.cameras, cams):
        assert e["centre_mm"] < 10 and e["rotation_deg"] < 0.5, e
