"""subtract-background on toy takes: quality, shadows, resume, videos, MOG2, bad input, CLI."""

import json
import os
import shutil
import subprocess
import sys

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from scapecap.background.cli import command
from scapecap.background.model import Thresholds
from scapecap.background.subtract import Options, failure_message, iou, subtract_take
from scapecap.background.toy import make_toy_take
from scapecap.cli import Group
from scapecap.errors import InputError
from scapecap.io.files import read_mask
from scapecap.io.take import Take


def _cli():
    group = Group(name="scapecap")
    group.add_command(command)
    return group


def run_cli(*args):
    return CliRunner().invoke(_cli(), ["subtract-background", *map(str, args)])


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    return make_toy_take(tmp_path_factory.mktemp("toy") / "take", n_cameras=2, n_frames=3, size_wh=(320, 240), seed=3)


def _copy(toy, tmp_path):
    dst = tmp_path / "take"
    shutil.copytree(toy, dst)
    return dst


def _mean_iou(root, cam, frames):
    return np.mean([iou(read_mask(root / "masks" / cam / f"{f}.png"), read_mask(root / "truth" / "masks" / cam / f"{f}.png")) for f in frames])


def test_quality_and_shadows_on_toy_take(tmp_path):
    root = make_toy_take(tmp_path / "take", n_cameras=3, n_frames=3, size_wh=(640, 480), seed=11)
    take = Take.open(root)
    results = subtract_take(take, jobs=1)
    assert [r.status for r in results] == ["written"] * 9
    for cam in take.camera_names:
        assert _mean_iou(root, cam, take.frame_names) >= 0.97
        for f in take.frame_names:
            shadow = read_mask(root / "truth" / "shadow" / cam / f"{f}.png")
            mask = read_mask(root / "masks" / cam / f"{f}.png")
            assert shadow.sum() > 500
            assert (mask & shadow).sum() / shadow.sum() < 0.01  # floor shadow is not foreground
    # without shadow suppression (any darkening is foreground) the shadow would be taken
    r2 = subtract_take(take, options=Options(thresholds=Thresholds(shadow_low=0.99)), masks_dir=tmp_path / "m2", jobs=1)
    assert all(r.status == "written" for r in r2)
    mask = read_mask(tmp_path / "m2" / "cam0" / "000000.png")
    shadow = read_mask(root / "truth" / "shadow" / "cam0" / "000000.png")
    assert (mask & shadow).sum() / shadow.sum() > 0.5


def test_cli_summary_resume_force(toy, tmp_path):
    root = _copy(toy, tmp_path)
    r = run_cli(root, "--jobs", "2")
    assert r.exit_code == 0, r.output
    assert "cam0: IoU vs truth mean" in r.output and "cam1: IoU" in r.output
    summary = json.loads((root / "masks" / "summary.json").read_text())
    assert summary["format_version"] == 1 and summary["method"] == "horprasert"
    assert summary["thresholds"]["cd"] == 3.0
    for cam in ("cam0", "cam1"):
        assert summary["cameras"][cam]["iou_mean"] >= 0.95
        assert summary["cameras"][cam]["written"] == 3
    m = cv2.imread(str(root / "masks" / "cam0" / "000001.png"), cv2.IMREAD_UNCHANGED)
    assert m.dtype == np.uint8 and m.shape == (240, 320) and set(np.unique(m)) <= {0, 255}
    # resume: an existing mask is kept (even a wrong one), a missing one is recomputed
    (root / "masks" / "cam1" / "000002.png").unlink()
    cv2.imwrite(str(root / "masks" / "cam0" / "000000.png"), np.zeros((240, 320), np.uint8))
    r = run_cli(root, "--jobs", "1")
    assert r.exit_code == 0, r.output
    assert "1 mask(s) written, 5 kept" in r.output
    assert read_mask(root / "masks" / "cam0" / "000000.png").sum() == 0
    assert (root / "masks" / "cam1" / "000002.png").is_file()
    r = run_cli(root, "--force", "--cameras", "cam0", "--frames", "0")
    assert r.exit_code == 0 and "1 mask(s) written, 0 kept" in r.output
    assert read_mask(root / "masks" / "cam0" / "000000.png").sum() > 1000
    assert not list((root / "masks").rglob("*.tmp"))
    umask = os.umask(0)
    os.umask(umask)
    assert (root / "masks" / "cam0" / "000001.png").stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's 0600


def test_cli_output_dir_and_threshold_options(toy, tmp_path):
    root = _copy(toy, tmp_path)
    r = run_cli(root, "--views", "1", "-o", tmp_path / "out", "--cd", "4", "--median", "5", "--shadow-low", "0.3")
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["cam0", "summary.json"]
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["thresholds"]["cd"] == 4.0 and s["thresholds"]["median"] == 5 and s["thresholds"]["shadow_low"] == 0.3
    r = run_cli(root, "--median", "4")
    assert r.exit_code == 2 and "median" in r.output


def test_mog2_with_and_without_plate(toy, tmp_path):
    root = _copy(toy, tmp_path)
    r = run_cli(root, "--method", "mog2", "-o", tmp_path / "mog")
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "mog" / "summary.json").read_text())
    assert s["method"] == "mog2"
    assert s["cameras"]["cam0"]["iou_mean"] > 0.5
    shutil.rmtree(root / "background")
    r = run_cli(root, "--method", "mog2", "-o", tmp_path / "mog_noplate")
    assert r.exit_code == 0, r.output
    assert len(list((tmp_path / "mog_noplate" / "cam1").glob("*.png"))) == 3
    r = run_cli(root)  # the default method needs the plate
    assert r.exit_code == 2 and "cam0" in r.output and "clean plate" in r.output


def test_video_input(tmp_path):
    if not cv2.VideoWriter_fourcc(*"FFV1"):
        pytest.skip("no FFV1")
    root = make_toy_take(tmp_path / "take", n_cameras=2, n_frames=3, size_wh=(320, 240), seed=3, video=True)
    if not (root / "videos" / "cam0.avi").is_file() or (root / "videos" / "cam0.avi").stat().st_size == 0:
        pytest.skip("this OpenCV build cannot write FFV1 videos")
    r = run_cli(root, "--jobs", "2")
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in (root / "masks" / "cam1").glob("*.png")) == ["000000.png", "000001.png", "000002.png"]
    assert json.loads((root / "masks" / "summary.json").read_text())["thresholds"]["halo_px"] == 0  # FFV1 is lossless
    for cam in ("cam0", "cam1"):
        assert _mean_iou(root, cam, ["000000", "000001", "000002"]) >= 0.95
    # a video of another size is refused before anything is written: of another aspect ratio
    # by the calibration; of the same, taken as the calibrated images resized, by its plate
    shutil.rmtree(root / "masks")
    for wh, said in (((160, 100), "camera 'cam1': calibrated at 320x240 but the take's images are 160x100"),
                     ((160, 120), "cam1.png: background is 320x240 but camera 'cam1' is 160x120")):
        small = cv2.VideoWriter(str(root / "videos" / "cam1.avi"), cv2.VideoWriter_fourcc(*"FFV1"), 25, wh)
        for _ in range(3):
            small.write(np.zeros((wh[1], wh[0], 3), np.uint8))
        small.release()
        r = run_cli(root)
        assert r.exit_code == 2 and said in r.output, r.output
        assert not (root / "masks").exists()
    assert "warning: " in r.output and "camera 'cam1': calibrated at 320x240, the take's images are 160x120" in r.output


# ----------------------------------------------------------------------------- bad input
def test_missing_background_names_camera(toy, tmp_path):
    root = _copy(toy, tmp_path)
    (root / "background" / "cam1.png").unlink()
    r = run_cli(root)
    assert r.exit_code == 2
    assert "cam1" in r.output and "background" in r.output
    assert not (root / "masks").exists()  # checked before anything is written


def test_worker_processes_start_after_parallel_opencv_work_in_the_caller(toy, tmp_path):
    """The caller ran multi-threaded OpenCV code just before the pool forked (as the tests' toy
    takes do): the workers used to hang in cv2.setNumThreads. In a subprocess, with a timeout."""
    root = _copy(toy, tmp_path)
    code = (
        "import numpy as np\n"
        "from scapecap.background.toy import background_image\n"
        "from scapecap.background.subtract import Options, subtract_take\n"
        "from scapecap.io.take import Take\n"
        "background_image((320, 240), np.random.default_rng(0))\n"
        f"take = Take.open({str(root)!r})\n"
        "res = subtract_take(take, None, Options(), take.root / 'masks', jobs=2)\n"
        "print(len(res), sum(r.status == 'written' for r in res))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.split() == ["6", "6"]


def test_clean_plates_from_a_parent_folder_serve_the_take(toy, tmp_path):
    """A session's plates in session/background/ serve session/take/; the take's own win."""
    own = _copy(toy, tmp_path / "own")
    assert run_cli(own).exit_code == 0
    session = tmp_path / "session"
    root = _copy(toy, session)
    shutil.move(str(root / "background"), str(session / "background"))
    r = run_cli(root)
    assert r.exit_code == 0, r.output
    assert f"clean plates from {session / 'background'}" in r.output
    for cam in ("cam0", "cam1"):
        for f in ("000000", "000001", "000002"):
            mine, theirs = (read_mask(t / "masks" / cam / f"{f}.png") for t in (root, own))
            assert np.array_equal(mine, theirs)
    summary = json.loads((root / "masks" / "summary.json").read_text())
    assert summary["cameras"]["cam1"]["plates"] == [str(session / "background" / "cam1.png")]
    # a plate in the take itself is preferred over the session's
    (root / "background").mkdir()
    shutil.copy(session / "background" / "cam0.png", root / "background" / "cam0.png")
    take = Take.open(root)
    assert take.plate_files("cam0") == (root / "background", [root / "background" / "cam0.png"])
    assert take.plate_files("cam1")[0] == session / "background"


def test_background_size_differs(toy, tmp_path):
    root = _copy(toy, tmp_path)
    cv2.imwrite(str(root / "background" / "cam0.png"), np.zeros((100, 100, 3), np.uint8))
    r = run_cli(root)
    assert r.exit_code == 2 and "cam0.png" in r.output and "100x100" in r.output


def test_frame_size_differs(toy, tmp_path):
    root = _copy(toy, tmp_path)
    cv2.imwrite(str(root / "frames" / "cam1" / "000001.png"), np.zeros((100, 120, 3), np.uint8))
    r = run_cli(root)
    assert r.exit_code == 2
    assert "cam1" in r.output and "000001.png" in r.output and "120x100" in r.output
    assert not (root / "masks").exists()


def test_different_frame_sets(toy, tmp_path):
    """A frame one camera lacks is left out with one warning line; the others get masks."""
    root = _copy(toy, tmp_path)
    (root / "frames" / "cam1" / "000002.png").unlink()
    r = run_cli(root)
    assert r.exit_code == 0, r.output
    assert "warning: " in r.output and "camera 'cam0' has 1 the others lack (e.g. '000002')" in r.output
    for cam in ("cam0", "cam1"):
        assert sorted(p.name for p in (root / "masks" / cam).glob("*.png")) == ["000000.png", "000001.png"]


def test_truncated_frame_nothing_written_for_it(toy, tmp_path):
    root = _copy(toy, tmp_path)
    p = root / "frames" / "cam0" / "000001.png"
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    r = run_cli(root, "--jobs", "2")
    assert r.exit_code == 2
    assert "000001.png" in r.output and "cam0" in r.output
    assert not (root / "masks" / "cam0" / "000001.png").exists()
    # the other camera-frames are done, none skipped silently
    assert len(list((root / "masks").rglob("*.png"))) == 5
    s = json.loads((root / "masks" / "summary.json").read_text())
    assert s["cameras"]["cam0"]["failed"] == 1


def test_empty_take_and_no_frames(tmp_path):
    root = make_toy_take(tmp_path / "take", n_cameras=1, n_frames=1, size_wh=(64, 48))
    (root / "frames" / "cam0" / "000000.png").unlink()
    r = run_cli(root)
    assert r.exit_code == 2 and "empty take" in r.output
    shutil.rmtree(root / "frames")
    r = run_cli(root)
    assert r.exit_code == 2 and "cam0" in r.output
    r = run_cli(tmp_path / "nope")
    assert r.exit_code == 2 and "not found" in r.output


def test_failure_message_and_method_check(toy):
    take = Take.open(toy)
    with pytest.raises(InputError, match="method"):
        subtract_take(take, options=Options(method="magic"))
    assert failure_message([]) is None


def test_several_plates_and_sigma_option(tmp_path):
    root = make_toy_take(tmp_path / "take", n_cameras=2, n_frames=2, size_wh=(320, 240), seed=8, n_plates=4)
    assert len(list((root / "background" / "cam0").glob("*.png"))) == 4
    r = run_cli(root)
    assert r.exit_code == 0, r.output
    s = json.loads((root / "masks" / "summary.json").read_text())
    assert all(s["cameras"][c]["iou_mean"] >= 0.95 for c in ("cam0", "cam1"))
    r = run_cli(root, "--sigma", "3", "--force", "-o", tmp_path / "m")
    assert r.exit_code == 0, r.output
    assert json.loads((tmp_path / "m" / "summary.json").read_text())["sigma"] == 3.0


def test_parallel_equals_serial(toy, tmp_path):
    take = Take.open(toy)
    subtract_take(take, masks_dir=tmp_path / "a", jobs=1)
    subtract_take(take, masks_dir=tmp_path / "b", jobs=2)
    for p in sorted((tmp_path / "a").rglob("*.png")):
        q = tmp_path / "b" / p.relative_to(tmp_path / "a")
        np.testing.assert_array_equal(read_mask(p), read_mask(q))


def test_truncated_plate_names_file(toy, tmp_path):
    root = _copy(toy, tmp_path)
    p = root / "background" / "cam1.png"
    p.write_bytes(p.read_bytes()[:100])
    r = run_cli(root)
    assert r.exit_code == 2 and "cam1.png" in r.output and "truncated" in r.output
    assert not (root / "masks").exists()


def test_jpeg_frames_get_the_halo_ring_and_the_lossy_noise_floor(toy, tmp_path):
    root = _copy(toy, tmp_path)
    r = run_cli(root, "-o", tmp_path / "png")
    s = json.loads((tmp_path / "png" / "summary.json").read_text())
    assert (s["thresholds"]["halo_px"], s["thresholds"]["sigma_floor"]) == (0, 1.5)
    for p in list((root / "frames").rglob("*.png")) + list((root / "background").glob("*.png")):
        cv2.imwrite(str(p.with_suffix(".jpg")), cv2.imread(str(p)), [cv2.IMWRITE_JPEG_QUALITY, 85])
        p.unlink()
    r = run_cli(root)
    assert r.exit_code == 0, r.output
    s = json.loads((root / "masks" / "summary.json").read_text())
    assert (s["thresholds"]["halo_px"], s["thresholds"]["halo_alpha"], s["thresholds"]["sigma_floor"]) == (2, 0.5, 2.5)
    with_ring = [s["cameras"][c]["iou_mean"] for c in ("cam0", "cam1")]
    assert min(with_ring) >= 0.93  # 320x240 toy, q85; without the ring about 0.79
    r = run_cli(root, "--halo-px", "0", "-o", tmp_path / "noring")
    s0 = json.loads((tmp_path / "noring" / "summary.json").read_text())
    assert (s0["thresholds"]["halo_px"], s0["thresholds"]["sigma_floor"]) == (0, 2.5)
    assert np.mean(with_ring) > np.mean([s0["cameras"][c]["iou_mean"] for c in ("cam0", "cam1")]) + 0.05


def test_a_clean_plate_video(toy, tmp_path):
    """background/<cam>.avi (a clean-plate recording) serves as the plates: the masks are as good
    as with the plate image."""
    root = _copy(toy, tmp_path)
    for cam in ("cam0", "cam1"):
        plate = cv2.imread(str(root / "background" / f"{cam}.png"))
        video = cv2.VideoWriter(str(root / "background" / f"{cam}.avi"), cv2.VideoWriter_fourcc(*"FFV1"), 25,
                                (plate.shape[1], plate.shape[0]))
        if not video.isOpened():
            pytest.skip("this OpenCV build cannot write FFV1 videos")
        rng = np.random.default_rng(5)
        for _ in range(20):
            video.write(np.clip(plate + rng.normal(0, 1.0, plate.shape), 0, 255).astype(np.uint8))
        video.release()
        (root / "background" / f"{cam}.png").unlink()
    take = Take.open(root)
    assert [p.name for p in take.plate_files("cam1")[1]] == ["cam1.avi"]
    assert len(take.background_plates("cam1")) == 16
    r = run_cli(root)
    assert r.exit_code == 0, r.output
    for cam in ("cam0", "cam1"):
        assert _mean_iou(root, cam, ["000000", "000001", "000002"]) >= 0.95
