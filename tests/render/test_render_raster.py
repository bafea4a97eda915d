import numpy as np
import pytest

from scapecap.render.raster import cull_back_faces, rasterize_triangles, render_silhouette_cpu
from scapecap.render.standin import ring_cameras, standin_body


def _brute(tri, hw):
    """Per pixel centre, point-in-triangle by barycentric sign (strict interior only)."""
    h, w = hw
    ys, xs = np.mgrid[0:h, 0:w].astype(float)
    a, b, c = tri
    def e(p, q):
        return (q[0] - p[0]) * (ys - p[1]) - (q[1] - p[1]) * (xs - p[0])
    e0, e1, e2 = e(a, b), e(b, c), e(c, a)
    return ((e0 > 0) & (e1 > 0) & (e2 > 0)) | ((e0 < 0) & (e1 < 0) & (e2 < 0))


def test_single_triangle_matches_brute_force_both_orientations():
    rng = np.random.default_rng(0)
    for _ in range(20):
        tri = rng.uniform(-5, 45, size=(3, 2)) + 0.137  # avoid exact pixel-centre ties
        want = _brute(tri, (40, 40))
        for t in (tri, tri[::-1]):
            got = rasterize_triangles(t[None], (40, 40))
            np.testing.assert_array_equal(got, want)


def test_shared_edge_pixels_claimed_exactly_once_top_left_rule():
    # a 6x6 square through pixel centres split along its diagonal: centres on the diagonal and
    # on the square's edges are exact ties; the union must be claimed once per pixel
    sq = np.array([[1.0, 1.0], [7.0, 1.0], [7.0, 7.0], [1.0, 7.0]])
    t1, t2 = sq[[0, 1, 2]], sq[[0, 2, 3]]
    m1 = rasterize_triangles(t1[None], (10, 10))
    m2 = rasterize_triangles(t2[None], (10, 10))
    assert not (m1 & m2).any()  # no double coverage on the shared diagonal
    union = m1 | m2
    # top-left rule: top edge y=1 and left edge x=1 in, bottom y=7 and right x=7 out
    want = np.zeros((10, 10), bool)
    want[1:7, 1:7] = True
    np.testing.assert_array_equal(union, want)
    np.testing.assert_array_equal(rasterize_triangles(np.stack([t1, t2]), (10, 10)), want)


def test_overlapping_triangles_union_not_even_odd():
    t = np.array([[[2.1, 2.1], [18.3, 2.2], [2.2, 18.4]], [[4.1, 4.2], [16.3, 3.9], [3.7, 16.1]]])
    got = rasterize_triangles(t, (20, 20))
    np.testing.assert_array_equal(got, _brute(t[0], (20, 20)) | _brute(t[1], (20, 20)))


def test_big_and_clipped_and_degenerate_triangles():
    t = np.array([[[-100.3, -50.2], [300.1, 10.7], [10.9, 500.2]], [[1, 1], [2, 2], [3, 3]]], float)
    got = rasterize_triangles(t, (60, 80))
    np.testing.assert_array_equal(got, _brute(t[0], (60, 80)))
    assert not rasterize_triangles(np.full((1, 3, 2), np.nan), (5, 5)).any()


def test_bad_shape():
    with pytest.raises(ValueError, match=r"\(F, 3, 2\)"):
        rasterize_triangles(np.zeros((3, 2)), (5, 5))


def test_culling_keeps_silhouette_of_closed_mesh():
    v, f = standin_body("low")
    cam = ring_cameras(1, (160, 120))[0]
    a = render_silhouette_cpu(cam, v, f, cull=True)
    b = render_silhouette_cpu(cam, v, f, cull=False)
    assert a.sum() > 500
    assert (a ^ b).sum() <= 2  # ties on silhouette edges only
    tri = cam.project(v, distort=False)[f]
    assert 0.3 < len(cull_back_faces(tri)) / len(f) < 0.7
