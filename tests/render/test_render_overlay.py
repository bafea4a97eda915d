import numpy as np
import pytest

from scapecap.geometry.camera import intrinsics, look_at
from scapecap.render.overlay import BLUE, RED, YELLOW, outline_over_frame, overlap_image, overlap_tiles, tile


def test_overlap_colours():
    obs = np.zeros((4, 5), bool)
    mod = np.zeros((4, 5), bool)
    obs[0, :3] = True
    mod[0, 2:4] = True
    img = overlap_image(obs, mod)
    assert img.shape == (4, 5, 3) and img.dtype == np.uint8
    assert tuple(img[0, 0]) == RED and tuple(img[0, 2]) == YELLOW and tuple(img[0, 3]) == BLUE
    assert tuple(img[0, 4]) == (0, 0, 0)
    assert tuple(overlap_image(None, mod)[0, 3]) == BLUE
    with pytest.raises(ValueError, match="same"):
        overlap_image(obs, mod[:2])


def test_tile_layout_and_skip_missing():
    a = np.zeros((10, 20, 3), np.uint8)
    out = tile([a, a, a], cols=2, pad=2)
    assert out.shape == (2 * 10 + 3 * 2, 2 * 20 + 3 * 2, 3)
    m = np.ones((10, 20), bool)
    t = overlap_tiles([m, None, m], [m, None, ~m], names=["a", "b", "c"], cols=3)
    assert t.shape == (10 + 2 * 4, 2 * 20 + 3 * 4, 3)  # the missing view is left out
    assert tuple(t[4 + 5, 4 + 15]) == YELLOW


def test_outline_over_frame_follows_the_silhouette_and_the_lens():
    frame = np.full((60, 80, 3), 50, np.uint8)
    model = np.zeros((60, 80), bool)
    model[20:40, 30:50] = True
    out = outline_over_frame(frame, model, thickness=1)
    assert out.shape == frame.shape and out is not frame and (frame == 50).all()
    changed = np.any(out != 50, axis=2)
    assert changed[20, 30:50].all() and not changed[30, 40] and not changed[5, 5]
    half = outline_over_frame(frame, model[::2, ::2], thickness=1)  # a coarse mask is scaled up
    assert np.any(half != 50, axis=2)[19:22, 35].any()
    cam = look_at("c", (80, 60), intrinsics(60, 60, 39.5, 29.5), [0, -3, 1], [0, 0, 1], dist=[0.4, 0, 0, 0, 0])
    big = np.zeros((60, 80), bool)
    big[5:55, 5:75] = True
    plain = np.any(outline_over_frame(frame, big, thickness=1) != 50, axis=2)
    bent = np.any(outline_over_frame(frame, big, cam, thickness=1) != 50, axis=2)
    assert plain[5, 5] and not bent[5, 5]  # pincushion (k1 > 0) pushes the corner outwards
    assert bent.sum() > 100
