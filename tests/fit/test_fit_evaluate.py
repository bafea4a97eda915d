import numpy as np
import pytest
import trimesh

from scapecap.fit.evaluate import joint_error, sample_surface, surface_distance


def test_surface_distance_of_concentric_spheres():
    a = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    b = trimesh.creation.icosphere(subdivisions=4, radius=1.01)
    d = surface_distance(a.vertices, a.faces, b.vertices, b.faces, n=5000)
    assert d["mean"] == pytest.approx(0.01, abs=2e-3)
    z = surface_distance(a.vertices, a.faces, a.vertices, a.faces, n=5000)
    assert z["mean"] < 0.01
    p = sample_surface(a.vertices, a.faces, 100, seed=1)
    np.testing.assert_array_equal(p, sample_surface(a.vertices, a.faces, 100, seed=1))
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), 1.0, atol=2e-3)


def test_joint_error():
    assert joint_error({"a": [0, 0, 0], "b": [1, 0, 0]}, {"a": [0, 0, 0.1], "b": [1, 0, 0.3], "c": [0, 0, 0]}) \
        == pytest.approx(0.2)
    assert np.isnan(joint_error({"a": [0, 0, 0]}, {}))


def test_point_triangle_distance_regions():
    from scapecap.fit.evaluate import point_triangle_distance

    a, b, c = np.array([[0.0, 0, 0]]), np.array([[1.0, 0, 0]]), np.array([[0.0, 1, 0]])
    pts = np.array([[0.2, 0.2, 0.5], [-1, -1, 0], [2, 0, 0], [0.5, -1, 0], [1, 1, 0], [-1, 0.5, 0]])
    want = [0.5, np.sqrt(2), 1.0, 1.0, np.sqrt(2) / 2, 1.0]
    got = point_triangle_distance(pts, np.repeat(a, 6, 0), np.repeat(b, 6, 0), np.repeat(c, 6, 0))
    np.testing.assert_allclose(got, want, atol=1e-12)
