"""``convert-calibration --up --floor-from``: a calibration in another world frame re-expressed in
scapecap's (+Z up, floor at z = 0); track-cylinders and fit also work in a world that is not +Z up
(turned to it) or whose floor is elsewhere (found)."""

import re

import numpy as np
import pytest
from click.testing import CliRunner

from scapecap.cli import main
from scapecap.geometry.world import transform_cameras
from scapecap.io.calibration import read_calibration, read_calibration_with_metadata, write_calibration
from scapecap.io.files import write_image
from scapecap.render.silhouette import SilhouetteRenderer
from scapecap.render.standin import ring_cameras, standin_body
from scapecap.track.visual_hull import floor_height

Y_UP = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])  # x' = x, y' = z, z' = -y
SHIFT = np.array([0.3, 1.2, -0.5])


def _run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def masks_of(cams, shifts):
    """Per frame, the stand-in body's silhouettes moved by each (3,) shift (z-up world)."""
    v, f = standin_body("low")
    with SilhouetteRenderer(cams, f) as r:
        return [list(r.render(v + np.asarray(s))) for s in shifts], float(v[:, 2].min())


@pytest.fixture(scope="module")
def scene():
    cams = ring_cameras(4, (320, 240))
    masks, bottom = masks_of(cams, [(0, 0, 0), (0.2, -0.1, 0.0), (-0.1, 0.15, 0.0)])
    return cams, masks, bottom


def test_floor_height_is_the_lowest_point_of_the_subject(scene):
    cams, masks, bottom = scene
    floor, soles = floor_height(cams, masks)
    assert len(soles) == 3
    assert abs(floor - bottom) < 0.025
    # the same in a world whose floor is 1.2 m lower (z up, origin higher)
    raised = transform_cameras(cams, np.eye(3), (0, 0, -1.2))
    assert abs(floor_height(raised, masks)[0] - (bottom - 1.2)) < 0.025


def test_floor_height_without_a_person(scene):
    cams, masks, _ = scene
    empty = [[np.zeros_like(m) for m in masks[0]]]
    with pytest.raises(ValueError, match="person-sized"):
        floor_height(cams, empty)


def make_take(root, cams, masks, calib_name):
    for k, frame in enumerate(masks):
        for cam, m in zip(cams, frame):
            write_image(root / "masks" / cam.name / f"{k:06d}.png", m.astype(np.uint8) * 255)
    write_calibration(root / calib_name, cams)
    return root


def test_a_y_up_calibration_is_tracked_turned_or_converted(tmp_path, scene):
    """A +Y-up calibration: track-cylinders and fit work in it turned to +Z up (one warning line
    each); the track's translation is in that turned world, its joints in the calibration's;
    convert-calibration writes the turned calibration."""
    import json

    from scapecap.geometry.world import rotation_between

    cams, masks, bottom = scene
    yup = transform_cameras(cams, Y_UP, SHIFT)
    take = make_take(tmp_path / "take", yup, masks, "calibration.yaml")
    r = _run("track-cylinders", take, "--frames", "0", "--particles", "10", "--layers", "1", "--no-overlays")
    assert r.exit_code == 0, r.output
    said = [ln for ln in r.output.splitlines() if "not +Z up" in ln]
    assert len(said) == 1 and "calibration.yaml" in said[0] and "nearest +y" in said[0] and "turned" in said[0]
    doc = json.loads((take / "track" / "cylinders.json").read_text())
    turn = rotation_between((0, 1, 0), (0, 0, 1))
    np.testing.assert_allclose(doc["world_turn"], turn, atol=1e-9)
    # the turned world is the scene's z-up world moved by turn @ SHIFT: its floor is 1.2 m up
    lift = (turn @ SHIFT)[2]
    assert abs(doc["floor_z"] - (bottom + lift)) < 0.03
    # joints are written in the calibration's world: +Y up there, the floor at y = bottom + 1.2 m
    feet = min(doc["frames"][0]["joints"][n][1] for n in ("l_ankle", "r_ankle"))
    head = doc["frames"][0]["joints"]["head"][1]
    assert lift + 0.0 < feet < lift + 0.3 and lift + 1.4 < head < lift + 2.0  # upright on that floor
    # the translation (the body model's parameter, 0 for a body standing at the origin on z = 0)
    # is in the turned world: there the floor is at floor_z
    assert abs(doc["frames"][0]["translation"][2] - doc["floor_z"]) < 0.15
    r = _run("fit", take, "--frames", "1")  # turned alike, then frame 1 fails: it has no track
    assert r.exit_code == 1 and r.output.count("not +Z up") == 1 and "000001" in r.output, r.output

    (take / "calibration.yaml").rename(take / "calibration.source.yaml")
    src = take / "calibration.source.yaml"
    r = _run("convert-calibration", src, src, "--up", "auto")
    assert r.exit_code == 2 and "is the source" in r.output
    r = _run("convert-calibration", src, take / "calibration.yaml", "--up", "auto", "--floor-from", take)
    assert r.exit_code == 0, r.output
    assert "turned to +Z (90.0 deg)" in r.output
    got, meta = read_calibration_with_metadata(take / "calibration.yaml")
    info = meta["world_alignment"]
    np.testing.assert_allclose(info["up_in_source"], [0, 1, 0], atol=1e-9)
    for a, b in zip(got, cams):  # the z-up rig again: same rotations, the floor under the body's feet
        np.testing.assert_allclose(a.R, b.R, atol=1e-9)
        np.testing.assert_allclose(a.center[:2], b.center[:2] + [SHIFT[0], -SHIFT[2]], atol=1e-9)
        assert abs(a.center[2] - (b.center[2] - bottom)) < 0.025
    from scapecap.io.take import Take

    assert Take.open(take, require_frames=False).world_turn is None  # the converted take needs no turn


def test_floor_from_a_take_without_masks(tmp_path, scene):
    cams, _, _ = scene
    take = tmp_path / "take"
    (take / "frames").mkdir(parents=True)
    write_calibration(take / "calibration.source.yaml", cams)
    r = _run("convert-calibration", take / "calibration.source.yaml", tmp_path / "out.yaml", "--floor-from", take)
    assert r.exit_code == 2 and "no masks" in r.output
    assert not (tmp_path / "out.yaml").exists()


def test_up_named_without_a_take_only_turns(tmp_path, scene):
    cams, _, _ = scene
    write_calibration(tmp_path / "yup.yaml", transform_cameras(cams, Y_UP, SHIFT))
    r = _run("convert-calibration", tmp_path / "yup.yaml", tmp_path / "z.toml", "--up", "+y")
    assert r.exit_code == 0, r.output
    for a, b in zip(read_calibration(tmp_path / "z.toml"), cams):
        np.testing.assert_allclose(a.R, b.R, atol=1e-9)
        np.testing.assert_allclose(a.center, b.center + Y_UP.T @ SHIFT, atol=1e-9)


def test_a_z_up_world_with_the_floor_elsewhere_is_tracked_or_converted(tmp_path, scene):
    cams, masks, bottom = scene
    high = transform_cameras(cams, np.eye(3), (0, 0, -1.5))  # origin 1.5 m above the floor: cameras below z = 0
    take = make_take(tmp_path / "take", high, masks, "calibration.yaml")
    r = _run("track-cylinders", take, "--frames", "0", "--particles", "10", "--layers", "1", "--no-overlays")
    assert r.exit_code == 0, r.output  # tracked where its floor is, with a warning
    said = re.search(r"the floor is at z = ([-+.0-9]+) m", r.output)
    assert said and abs(float(said.group(1)) - (bottom - 1.5)) < 0.03 and "--floor-from" in r.output
    (take / "calibration.yaml").rename(take / "calibration.source.yaml")
    r = _run("convert-calibration", take / "calibration.source.yaml", take / "calibration.yaml",
             "--floor-from", take)
    assert r.exit_code == 0, r.output
    for a, b in zip(read_calibration(take / "calibration.yaml"), cams):
        np.testing.assert_allclose(a.R, b.R, atol=1e-9)
        assert abs(a.center[2] - (b.center[2] - bottom)) < 0.025


def test_cameras_on_their_side_pass_the_check_and_need_up_named(tmp_path, scene):
    cams, masks, _ = scene
    roll = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])  # each camera turned 90 deg about its axis
    side = [c.replace(R=roll @ c.R) for c in cams]  # (the sizes stay: only the check is exercised)
    take = make_take(tmp_path / "take", side, masks, "calibration.yaml")
    r = _run("fit", take)
    assert r.exit_code == 2 and "not +Z up" not in r.output and "track" in r.output  # past the check
    r = _run("convert-calibration", take / "calibration.yaml", tmp_path / "z.yaml", "--up", "auto")
    assert r.exit_code == 2 and "--up auto" in r.output and "name it" in r.output
    assert not (tmp_path / "z.yaml").exists()


def test_the_tracker_finds_the_floor_from_whole_views_only(scene):
    """:func:`find_floor` on the scene's frames; a view whose silhouette is cut at the image
    border (the feet out of frame) would put the floor at its cut, so it does not carve, and a
    frame with fewer than two whole views is left out."""
    from scapecap.track.run import find_floor, floor_shift
    from scapecap.track.visual_hull import whole_in_view

    cams, masks, bottom = scene
    names = [str(k) for k in range(len(masks))]
    assert abs(find_floor(cams, lambda n: masks[int(n)], names) - bottom) < 0.025

    def cut(m):  # the silhouette moved down until its lowest 10 rows are out of the image
        k = m.shape[0] - 1 - int(np.nonzero(m.any(axis=1))[0].max()) + 10
        out = np.zeros_like(m)
        out[k:] = m[:-k]
        return out

    assert not whole_in_view(cut(masks[0][0])) and whole_in_view(masks[0][0]) and not whole_in_view(None)
    three_cut = [[cut(m) if c else m for c, m in enumerate(frame)] for frame in masks]
    assert find_floor(cams, lambda n: three_cut[int(n)], names) is None
    two_cut = [[cut(m) if c >= 2 else m for c, m in enumerate(frame)] for frame in masks]
    assert find_floor(cams, lambda n: two_cut[int(n)], names) is not None
    assert floor_shift(None) == 0.0 and floor_shift(-0.15) == 0.0 and floor_shift(0.3) == 0.3


def test_a_z_down_world_is_turned_once_and_a_z_up_one_not(tmp_path, scene):
    """The board-on-the-floor world of OpenCV (+Z down): Take.to_z_up turns it half round, once,
    whatever --views selects; a +Z-up calibration is left as it is."""
    import warnings

    from scapecap.errors import InputWarning
    from scapecap.geometry.world import upright_up
    from scapecap.io.take import Take

    cams, masks, _ = scene
    flip = np.diag([1.0, -1.0, -1.0])
    take = make_take(tmp_path / "down", transform_cameras(cams, flip, (0, 0, 0)), masks[:1], "calibration.yaml")
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always", InputWarning)
        t = Take.open(take, views=2, require_frames=False)
        turn = t.to_z_up()
        assert t.to_z_up() is turn  # idempotent: the cameras are turned once
    assert len(said) == 1 and "nearest -z" in str(said[0].message)
    np.testing.assert_allclose(turn @ [0, 0, -1.0], [0, 0, 1.0], atol=1e-9)
    np.testing.assert_allclose(Take.open(take, require_frames=False).world_turn, turn, atol=1e-12)  # any views
    np.testing.assert_allclose(upright_up(Take.open(take, require_frames=False).cameras), [0, 0, -1], atol=1e-6)
    assert len(t.cameras) == 2
    for a, b in zip(t.cameras, cams):  # back to the scene's rig (about the same origin)
        np.testing.assert_allclose(a.center, turn @ flip @ b.center, atol=1e-9)
        assert abs(a.center[2] - b.center[2]) < 1e-9
    plain = make_take(tmp_path / "up", cams, masks[:1], "calibration.yaml")
    t = Take.open(plain, require_frames=False)
    assert t.world_turn is None and t.to_z_up() is None
