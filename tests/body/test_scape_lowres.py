"""Decimation and barycentric correspondence."""

import numpy as np
import trimesh

from scapecap.body import lowres, tube


def test_decimate_tube_stays_closed():
    v, f, parts, _, _ = tube.tube_template()
    keep, fl = lowres.decimate(v, f, 500, parts)
    assert len(fl) <= 500 and len(fl) >= 400
    m = trimesh.Trimesh(v[keep], fl, process=False)
    assert m.is_watertight and m.is_winding_consistent
    assert np.all(np.diff(keep) > 0)


def test_closest_points_against_brute_force():
    rng = np.random.default_rng(0)
    a, b, c = rng.normal(size=(3, 200, 3))
    p = rng.normal(size=(200, 3)) * 2
    w = lowres.closest_points_on_triangles(p, a, b, c)
    q = w[:, :1] * a + w[:, 1:2] * b + w[:, 2:] * c
    d = np.linalg.norm(q - p, axis=1)
    # brute force over a dense barycentric grid
    s = np.linspace(0, 1, 61)
    u, vv = np.meshgrid(s, s)
    m = (u + vv) <= 1
    u, vv = u[m], vv[m]
    grid = (1 - u - vv)[None, :, None] * a[:, None] + u[None, :, None] * b[:, None] + vv[None, :, None] * c[:, None]
    dbf = np.linalg.norm(grid - p[:, None], axis=2).min(1)
    assert np.all(d <= dbf + 1e-9)
    assert np.all(w >= -1e-9) and np.allclose(w.sum(1), 1)


def test_barycentric_map_of_kept_vertices_is_exact():
    v, f, parts, _, _ = tube.tube_template()
    keep, fl = lowres.decimate(v, f, 600, parts)
    fi, w, dist = lowres.barycentric_map(v[keep], v[keep], fl)
    assert dist.max() < 1e-9
    fi, w, dist = lowres.barycentric_map(v, v[keep], fl)
    assert dist.mean() < 3e-3
