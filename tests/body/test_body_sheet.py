"""The CPU contact-sheet renderer used to check poses by eye."""

import numpy as np

from scapecap.body import sheet


def _cube():
    v = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return v, f


def test_render_view_draws_the_front_faces():
    v, f = _cube()
    img = sheet.render_view(v, f, size_hw=(60, 40))
    assert img.shape == (60, 40, 3) and img.dtype == np.uint8
    covered = (img < 250).any(axis=2)
    assert 0.3 < covered.mean() < 0.95  # the cube fills most of the tile, not all of it
    tiles = sheet.contact_sheet(np.stack([v, v + [0, 0, 1]]), f, columns=2, size_hw=(60, 40))
    assert tiles.shape == (60, 80, 3)
