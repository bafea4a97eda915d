"""A small synthesized take: layout, calibration, truth consistent with the frames, determinism."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh
from click.testing import CliRunner

from scapecap.body import assets
from scapecap.errors import InputError
from scapecap.io.calibration import read_calibration
from scapecap.io.files import read_image, read_mask

needs_assets = pytest.mark.skipif(not assets.assets_available(), reason="anny 0.6.2 wheel missing (run `make assets`)")


def _has_gl():
    from scapecap.render.context import shared_context

    return shared_context() is not None


needs_gl = pytest.mark.skipif(not _has_gl(), reason="no OpenGL (EGL) context")

ARGS = dict(n_cameras=2, n_frames=2, motion="walk", seed=11, boards=2, size_wh=(160, 120))
CLI_ARGS = ["--cameras", "2", "--frames", "2", "--motion", "walk", "--seed", "11", "--boards", "2", "--size", "160x120"]


def _boards_available():
    try:
        import scapecap.calib.synthetic  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    from scapecap.synth.take import synthesize_take

    if not (assets.assets_available() and _has_gl()):
        pytest.skip("needs the MakeHuman assets and an EGL context")
    out = tmp_path_factory.mktemp("synth") / "take"
    args = dict(ARGS, boards=ARGS["boards"] if _boards_available() else 0)
    calls = []
    synthesize_take(out, progress=lambda stage, n: calls.append((stage, n)), **args)
    return out, args, calls


def _files(root: Path):
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file())


@needs_assets
@needs_gl
def test_layout(take):
    root, args, calls = take
    files = _files(root)
    expect = {"calibration.yaml", "background/cam0.png", "background/cam1.png", "truth/tpose.ply", "truth/subject.json"}
    for cam in ("cam0", "cam1"):
        for f in ("000000", "000001"):
            expect |= {f"frames/{cam}/{f}.png", f"truth/masks/{cam}/{f}.png"}
    expect |= {"truth/meshes/000000.ply", "truth/meshes/000001.ply"}
    if args["boards"]:
        expect |= {"boards/board.yaml", "boards/cam0/000.png", "boards/cam0/001.png", "boards/cam1/001.png"}
    assert expect <= set(files), sorted(expect - set(files))
    assert not [f for f in files if Path(f).name.startswith(".")]  # no temporary files left
    assert not [p for p in root.parent.iterdir() if p.name.startswith(".take")]
    frame = read_image(root / "frames/cam0/000000.png")
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    assert sum(n for s, n in calls if s == "frames") == 4


@needs_assets
@needs_gl
def test_calibration_and_take_readable(take):
    from scapecap.io.take import Take

    root, _, _ = take
    cams = read_calibration(root / "calibration.yaml")
    assert [c.name for c in cams] == ["cam0", "cam1"]
    assert all(c.size_wh == (160, 120) and c.dist[0] < 0 for c in cams)
    t = Take.open(root)
    assert t.camera_names == ["cam0", "cam1"] and t.frame_names == ["000000", "000001"]
    assert t.read_frame("cam1", "000001").shape == (120, 160, 3)


@needs_assets
@needs_gl
def test_truth_masks_match_frames_and_meshes(take):
    root, _, _ = take
    cams = read_calibration(root / "calibration.yaml")
    truth = json.loads((root / "truth/subject.json").read_text())
    assert truth["format_version"] == 1 and 1.45 < truth["height_m"] < 2.0
    assert 0.9 < truth["arm_span_m"] / truth["height_m"] < 1.15
    assert set(truth["macro"]) >= {"gender", "age", "muscle", "weight", "height", "proportions"}
    assert len(truth["frames"]) == 2
    for ci, cam in enumerate(cams):
        plate = read_image(root / f"background/{cam.name}.png").astype(float)
        for fi, fr in enumerate(truth["frames"]):
            frame = read_image(root / f"frames/{cam.name}/{fr['frame']}.png").astype(float)
            mask = read_mask(root / f"truth/masks/{cam.name}/{fr['frame']}.png")
            assert mask.sum() > 100
            diff = np.abs(frame - plate).max(axis=2) > 25  # person (and shadow) vs the plate
            inter = (diff & mask).sum()
            assert inter / mask.sum() > 0.9  # the silhouette differs from the plate
            # outside the silhouette the frame is the plate up to a brightness factor (flicker,
            # the cast shadow): no colour change
            out = ~cv2.dilate(mask.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
            f, p = frame[out], plate[out]
            alpha = (f * p).sum(axis=1) / np.maximum((p * p).sum(axis=1), 1)
            chroma = np.linalg.norm(f - alpha[:, None] * p, axis=1)
            bright = p.mean(axis=1) > 60
            assert np.mean(chroma < 12) > 0.99
            assert np.mean((alpha[bright] > 0.45) & (alpha[bright] < 1.12)) > 0.99
            assert np.mean(alpha < 0.9) > 0.002  # a shadow darkens part of the floor
            # the posed mesh projects onto the mask (distortion included)
            mesh = trimesh.load(root / f"truth/meshes/{fr['frame']}.ply", process=False)
            uv = np.round(cam.project(mesh.vertices[::7])).astype(int)
            ok = (uv[:, 0] >= 0) & (uv[:, 0] < 160) & (uv[:, 1] >= 0) & (uv[:, 1] < 120)
            off = cv2.distanceTransform((~mask).astype(np.uint8), cv2.DIST_L2, 5)[uv[ok, 1], uv[ok, 0]]
            assert off.max() <= 1.5 and np.mean(off == 0) > 0.8  # px from the silhouette
            # named joints are inside the silhouette and the feet are on the floor
            j = np.array([fr["joints"][n] for n in ("pelvis", "head", "l_knee")])
            juv = np.round(cam.project(j)).astype(int)
            assert mask[juv[:, 1], juv[:, 0]].all()
            assert abs(mesh.vertices[:, 2].min()) < 1e-4


@needs_assets
@needs_gl
def test_same_seed_same_bytes_and_force(take, tmp_path):
    from scapecap.synth.cli import command

    root, args, _ = take
    other = tmp_path / "again"
    other.mkdir()
    (other / "stale.txt").write_text("old")
    cli = CLI_ARGS[:-4] + ["--boards", str(args["boards"]), "--size", "160x120"]
    r = CliRunner().invoke(command, [str(other), *cli, "--force"])  # not a take: never deleted
    assert isinstance(r.exception, InputError) and "does not look like a take" in str(r.exception)
    (other / "calibration.yaml").write_text("old")
    r = CliRunner().invoke(command, [str(other), *cli])
    assert isinstance(r.exception, InputError) and "--force" in str(r.exception)
    assert (other / "stale.txt").exists()
    r = CliRunner().invoke(command, [str(other), *cli, "--force"])
    assert r.exit_code == 0, r.output
    assert not (other / "stale.txt").exists()
    assert _files(other) == _files(root)
    for f in _files(root):
        assert (other / f).read_bytes() == (root / f).read_bytes(), f


def test_bad_arguments(tmp_path):
    from scapecap.synth.take import synthesize_take

    with pytest.raises(ValueError, match="motion must be one of"):
        synthesize_take(tmp_path / "x", motion="jump")
    with pytest.raises(ValueError, match="n_cameras"):
        synthesize_take(tmp_path / "x", n_cameras=0)
    (tmp_path / "file").write_text("")
    with pytest.raises(InputError, match="not a folder"):
        synthesize_take(tmp_path / "file")
    assert not (tmp_path / "x").exists()


def test_ply_bytes_round_trip():
    from scapecap.synth.take import ply_bytes

    m = trimesh.creation.icosphere(2)
    loaded = trimesh.load(trimesh.util.wrap_as_stream(ply_bytes(m.vertices, m.faces)), file_type="ply", process=False)
    np.testing.assert_allclose(loaded.vertices, m.vertices, atol=1e-6)
    np.testing.assert_array_equal(loaded.faces, m.faces)
    with pytest.raises(ValueError, match=r"\(V, 3\)"):
        ply_bytes(m.vertices[:, :2], m.faces)
