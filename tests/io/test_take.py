"""The take layout: cameras and frames checked against the calibration; --frames grammar."""

import numpy as np
import pytest

from scapecap.errors import InputError
from scapecap.geometry.camera import intrinsics, look_at
from scapecap.io.calibration import write_calibration
from scapecap.io.files import write_image
from scapecap.io.take import Take, image_header_wh, parse_camera_selection, select_frames

NAMES = ["cam2", "cam10", "cam1"]  # calibration order, deliberately not sorted
W, H = 64, 48


def cameras():
    return [look_at(n, (W, H), intrinsics(50, 50, 31.5, 23.5), (3 * np.cos(i), 3 * np.sin(i), 2), (0, 0, 1))
            for i, n in enumerate(NAMES)]


def make_take(root, frames=("000000", "000001", "000002", "000010"), calib_dir=None, names=NAMES):
    root.mkdir(parents=True, exist_ok=True)
    write_calibration((calib_dir or root) / "calibration.yaml", cameras())
    for c in names:
        for k, f in enumerate(frames):
            write_image(root / "frames" / c / f"{f}.png", np.full((H, W, 3), k, np.uint8))
    return root


def test_open_take(tmp_path):
    take = Take.open(make_take(tmp_path / "t"))
    assert take.camera_names == NAMES
    assert take.frame_names == ["000000", "000001", "000002", "000010"]
    img = take.read_frame("cam10", "000002")
    assert img.shape == (H, W, 3) and img.dtype == np.uint8 and img[0, 0, 0] == 2
    assert take.read_mask("cam1", "000000") is None
    assert take.read_masks("000000") == [None, None, None]


def test_calibration_from_parent_folder(tmp_path):
    root = make_take(tmp_path / "studio" / "take01", calib_dir=tmp_path / "studio")
    take = Take.open(root)
    assert take.calibration_path == (tmp_path / "studio" / "calibration.yaml").resolve()


def test_unknown_camera_folder(tmp_path):
    root = make_take(tmp_path / "t")
    write_image(root / "frames" / "cam7" / "000000.png", np.zeros((H, W, 3), np.uint8))
    with pytest.raises(InputError, match=r"frames: folder\(s\) cam7 name no camera in calibration.yaml"):
        Take.open(root)


def test_missing_camera_folder(tmp_path):
    root = make_take(tmp_path / "t", names=NAMES[:2])
    with pytest.raises(InputError, match="camera 'cam1': no frames/cam1/"):
        Take.open(root)


def test_inconsistent_frames(tmp_path):
    """A frame one camera dropped: the frames all cameras have, with one warning naming it."""
    from scapecap.errors import InputWarning

    root = make_take(tmp_path / "t")
    (root / "frames" / "cam10" / "000001.png").unlink()
    with pytest.warns(InputWarning) as said:
        take = Take.open(root)
    assert take.frame_names == ["000000", "000002", "000010"]
    assert [str(w.message) for w in said] == [
        f"{root}: the cameras have different frames: camera 'cam2' has 1 the others lack (e.g. '000001'); "
        f"camera 'cam1' has 1 the others lack (e.g. '000001'); using the 3 frames all cameras have"]
    for f in ("000000", "000002", "000010"):
        (root / "frames" / "cam10" / f"{f}.png").rename(root / "frames" / "cam10" / f"1{f}.png")
    with pytest.raises(InputError, match=r"camera 'cam10' and camera 'cam2' have no frame in common"):
        Take.open(root)


def test_frame_size_mismatch(tmp_path):
    root = make_take(tmp_path / "t")
    write_image(root / "frames" / "cam1" / "000002.png", np.zeros((H + 2, W, 3), np.uint8))
    take = Take.open(root)
    with pytest.raises(InputError, match=r"000002.png: image is 64x50 but the calibration says 64x48"):
        take.read_frame("cam1", "000002")


def test_empty_and_missing(tmp_path):
    with pytest.raises(InputError, match="take folder not found"):
        Take.open(tmp_path / "nope")
    root = make_take(tmp_path / "t", frames=())
    with pytest.raises(InputError):
        Take.open(root)


def test_views_and_cameras_selection(tmp_path):
    root = make_take(tmp_path / "t")
    assert Take.open(root, views=2).camera_names == ["cam2", "cam10"]
    assert Take.open(root, cameras="cam1,cam2").camera_names == ["cam1", "cam2"]
    with pytest.raises(InputError, match="--cameras: unknown camera"):
        parse_camera_selection(NAMES, cameras="cam3")
    with pytest.raises(InputError, match="--views: expected 1..3"):
        parse_camera_selection(NAMES, views=4)


def test_background_and_masks(tmp_path):
    root = make_take(tmp_path / "t")
    write_image(root / "background" / "cam2.png", np.zeros((H, W, 3), np.uint8))
    for k in range(2):
        write_image(root / "background" / "cam10" / f"{k}.png", np.zeros((H, W, 3), np.uint8))
    m = np.zeros((H, W), np.uint8)
    m[10:20, 10:30] = 255
    write_image(root / "masks" / "cam1" / "000001.png", m)
    take = Take.open(root)
    assert len(take.background_plates("cam2")) == 1
    assert len(take.background_plates("cam10")) == 2
    with pytest.raises(InputError, match="no clean plate for camera 'cam1'"):
        take.background_plates("cam1")
    mask = take.read_mask("cam1", "000001")
    assert mask.dtype == bool and mask.sum() == 200
    write_image(root / "masks" / "cam1" / "000002.png", np.zeros((5, 5), np.uint8))
    with pytest.raises(InputError, match="mask is 5x5"):
        take.read_mask("cam1", "000002")


def test_image_header_wh(tmp_path):
    p = write_image(tmp_path / "a.png", np.zeros((7, 9, 3), np.uint8))
    assert tuple(image_header_wh(p)) == (9, 7)
    q = write_image(tmp_path / "a.jpg", np.zeros((7, 9, 3), np.uint8))
    assert tuple(image_header_wh(q)) == (9, 7)


FRAMES = ["f0", "f1", "f2", "f3", "f4", "f5"]


@pytest.mark.parametrize("spec, expected", [
    (None, FRAMES),
    ("all", FRAMES),
    ("", FRAMES),
    ("f2", ["f2"]),
    ("f3,f1", ["f3", "f1"]),
    ("0", ["f0"]),
    ("-1", ["f5"]),
    ("1:3", ["f1", "f2"]),
    ("::2", ["f0", "f2", "f4"]),
    ("4:", ["f4", "f5"]),
    ("0:2,f1,5", ["f0", "f1", "f5"]),  # duplicates dropped, order kept
])
def test_select_frames(spec, expected):
    assert select_frames(FRAMES, spec) == expected


@pytest.mark.parametrize("spec, fragment", [
    ("9", "index 9 out of range"),
    ("-7", "out of range"),
    ("x", "no frame 'x'"),
    ("1:a", "cannot read range '1:a'"),
    ("1:2:0", "cannot read range"),
])
def test_select_frames_errors(spec, fragment):
    with pytest.raises(InputError, match=fragment):
        select_frames(FRAMES, spec)


def test_frames_of_the_calibrated_images_resized(tmp_path):
    """A calibration at 2x the frames' size (same aspect ratio): the cameras are scaled to the
    frames, with a warning naming the file, and project as the cameras of the frames' size."""
    from scapecap.errors import InputWarning

    root = make_take(tmp_path / "t")
    write_calibration(root / "calibration.yaml", [c.scaled(2.0) for c in cameras()])
    with pytest.warns(InputWarning) as said:
        take = Take.open(root)
    assert [str(w.message) for w in said] == [
        f"{root / 'calibration.yaml'}: cameras cam2, cam10, cam1: calibrated at 128x96, the take's images are 64x48: "
        f"using the calibration scaled by 0.5"]
    x = np.array([[0.1, -0.2, 1.1], [0.3, 0.2, 0.4]])
    for got, want in zip(take.cameras, cameras()):
        assert got.size_wh == (W, H)
        np.testing.assert_allclose(got.K, want.K, atol=1e-12)
        np.testing.assert_allclose(got.project(x), want.project(x), atol=1e-9)
    assert take.read_frame("cam1", "000001").shape == (H, W, 3)


def test_frames_of_another_aspect_ratio_than_the_calibration(tmp_path):
    root = make_take(tmp_path / "t")
    write_calibration(root / "calibration.yaml", [c.resized((2 * W, 2 * H + 6)) for c in cameras()])
    with pytest.raises(InputError, match=r"calibration.yaml: camera 'cam2': calibrated at 128x102 but the take's images are "
                                         r"64x48 \(another aspect ratio"):
        Take.open(root)


def test_cli_says_a_resized_calibration_once_in_one_line(tmp_path):
    from click.testing import CliRunner

    from scapecap.cli import main

    root = make_take(tmp_path / "t")
    write_calibration(root / "calibration.yaml", [c.scaled(3.0) if c.name == "cam1" else c for c in cameras()])
    for c in NAMES:
        write_image(root / "background" / f"{c}.png", np.full((H, W, 3), 200, np.uint8))
    res = CliRunner().invoke(main, ["subtract-background", str(root)])
    assert res.exit_code == 0, res.output
    lines = [ln for ln in res.stderr.splitlines() if "calibrated at" in ln]
    assert lines == [f"warning: {root / 'calibration.yaml'}: camera 'cam1': calibrated at 192x144, the take's images are "
                     f"64x48: using the calibration scaled by 0.3333"]
    assert len(list((root / "masks" / "cam1").glob("*.png"))) == 4


def test_a_take_of_masks_only_at_half_the_calibrated_size(tmp_path):
    from scapecap.errors import InputWarning

    root = tmp_path / "t"
    write_calibration(root / "calibration.yaml", [c.scaled(2.0) for c in cameras()])
    for c in NAMES:
        write_image(root / "masks" / c / "000000.png", np.full((H, W), 255, np.uint8))
    with pytest.warns(InputWarning, match="calibrated at 128x96, the take's images are 64x48"):
        take = Take.open(root, require_frames=False)
    assert take.frame_names == ["000000"]
    assert [m.shape for m in take.read_masks("000000")] == [(H, W)] * 3


@pytest.mark.parametrize("folders", ["keys", "names"])
def test_toml_sections_name_the_cameras_when_the_take_uses_their_keys(tmp_path, folders):
    """Pose2Sim writes ``[cam_01]`` with ``name = "M11139"``: a take whose folders are the section
    keys opens with those names; one whose folders are the names, with the names."""
    from scapecap.io.calibration import toml_text

    root = tmp_path / "t"
    root.mkdir()
    text = toml_text(cameras())
    for i, n in enumerate(NAMES):  # sections [cam_i] keep name = "<n>"
        text = text.replace(f'name = "{n}"', f'name = "serial{i}"')
    (root / "calibration.toml").write_text(text)
    keys = [line.strip("[]") for line in text.splitlines() if line.startswith("[") and "metadata" not in line]
    use = keys if folders == "keys" else [f"serial{i}" for i in range(len(NAMES))]
    for c in use:
        write_image(root / "frames" / c / "000000.png", np.zeros((H, W, 3), np.uint8))
    take = Take.open(root)
    assert take.camera_names == use
    for got, want in zip(take.cameras, cameras()):
        np.testing.assert_allclose(got.R, want.R, atol=1e-9)


def test_cameras_that_name_their_files_differently_but_number_them_alike(tmp_path):
    from scapecap.errors import InputWarning

    root = make_take(tmp_path / "t", frames=())
    for c in NAMES:
        for k in (1, 2, 10):
            write_image(root / "frames" / c / f"{c}_{k:04d}.png", np.full((H, W, 3), k, np.uint8))
    take = Take.open(root)
    assert take.frame_names == ["0001", "0002", "0010"]
    assert take.read_frame("cam10", "0010")[0, 0, 0] == 10
    (root / "frames" / "cam1" / "cam1_0010.png").rename(root / "frames" / "cam1" / "cam1_0011.png")
    with pytest.warns(InputWarning, match="camera 'cam1' has 1 the others lack \\(e.g. '0011'\\)"):
        assert Take.open(root).frame_names == ["0001", "0002"]
    for k in (1, 2, 11):
        (root / "frames" / "cam1" / f"cam1_{k:04d}.png").rename(root / "frames" / "cam1" / f"cam1_{k + 20:04d}.png")
    with pytest.raises(InputError, match="have no frame in common"):  # the names differ, and the numbers too
        Take.open(root)


def test_read_mask_of_0_255_and_of_0_1(tmp_path):
    from scapecap.io.files import read_mask

    m = np.zeros((H, W), np.uint8)
    m[10:20, 5:30] = 1
    write_image(tmp_path / "01.png", m)
    write_image(tmp_path / "0255.png", 255 * m)
    write_image(tmp_path / "grey.png", 100 * m)  # 0/100: under half grey, background
    assert read_mask(tmp_path / "01.png").sum() == read_mask(tmp_path / "0255.png").sum() == 250
    assert read_mask(tmp_path / "grey.png").sum() == 0
