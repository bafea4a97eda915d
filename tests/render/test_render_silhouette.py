import cv2
import numpy as np
import pytest

from scapecap.geometry.camera import intrinsics, look_at
from scapecap.render import context
from scapecap.render.raster import render_silhouette_cpu
from scapecap.render.silhouette import SilhouetteRenderer, signed_volume
from scapecap.render.standin import ring_cameras, standin_body

gl = pytest.mark.skipif(context.shared_context() is None, reason="no EGL context")


@pytest.fixture(scope="module")
def scene():
    v, f = standin_body("low")
    return v, f, ring_cameras(3, (320, 240))


def iou(a, b):
    return (a & b).sum() / (a | b).sum()


@gl
def test_gl_matches_cpu_reference(scene):
    v, f, cams = scene
    r = SilhouetteRenderer(cams, f, backend="gl")
    masks = r.render(v)
    assert masks.shape == (3, 240, 320) and masks.dtype == bool
    for cam, m in zip(cams, masks):
        ref = render_silhouette_cpu(cam, v, f)
        assert ref.sum() > 1000
        assert iou(m, ref) >= 0.999
    r.release()


@gl
def test_full_mesh_640_matches_cpu():
    v, f = standin_body("full")
    cam = ring_cameras(1, (640, 480))[0]
    m = SilhouetteRenderer([cam], f, backend="gl").render(v)[0]
    assert iou(m, render_silhouette_cpu(cam, v, f)) >= 0.999


@gl
def test_vertex_projections_land_on_rendered_pixels():
    # a small closed blob around each of a few points: its rendered pixels must cover the
    # pixel that cv2.projectPoints gives for the point
    import trimesh

    K = intrinsics(400, 410, 151.3, 118.7)
    cam = look_at("c", (300, 240), K, [2.5, -1.0, 1.4], [0, 0, 1.0])
    rng = np.random.default_rng(3)
    pts = rng.uniform([-0.4, -0.4, 0.6], [0.4, 0.4, 1.4], size=(6, 3))
    sphere = trimesh.creation.icosphere(subdivisions=1, radius=0.006)
    rvec, _ = cv2.Rodrigues(cam.R)
    uv = cv2.projectPoints(pts, rvec, cam.t, cam.K, np.zeros(5))[0][:, 0]
    r = SilhouetteRenderer([cam], sphere.faces, backend="gl")
    for p, (u, vv) in zip(pts, uv):
        m = r.render(sphere.vertices + p)[0]
        ys, xs = np.nonzero(m)
        assert len(xs) > 0
        assert m[int(round(vv)), int(round(u))]
        assert abs(xs.mean() - u) < 0.6 and abs(ys.mean() - vv) < 0.6


@gl
def test_culling_winding_and_batch(scene):
    v, f, cams = scene
    assert signed_volume(v, f) > 0
    a = SilhouetteRenderer(cams, f).render(v)
    b = SilhouetteRenderer(cams, f, winding=None).render(v)
    c = SilhouetteRenderer(cams, f[:, ::-1]).render(v)  # clockwise mesh, detected
    assert (a ^ b).sum() <= 6 and (a ^ c).sum() <= 6
    r = SilhouetteRenderer(cams, f, max_batch=2)
    shifts = np.array([[0, 0, 0], [0.05, 0, 0], [0, 0.1, 0], [0, 0, -0.1], [0.1, 0.1, 0]])
    batch = v[None] + shifts[:, None, :]
    got = r.render_batch(batch)
    assert got.shape == (5, 3, 240, 320)
    for k in range(5):
        np.testing.assert_array_equal(got[k], r.render(batch[k]))
    assert (got[0] != got[1]).any()
    sub = r.render(v, views=[2, 0])
    np.testing.assert_array_equal(sub, a[[2, 0]])


@gl
def test_render_parts_are_the_batch_one_readback_at_a_time(scene):
    v, f, cams = scene
    r = SilhouetteRenderer(cams, f, max_batch=2)
    batch = v[None] + np.array([[0, 0, 0], [0.05, 0, 0], [0, 0.1, 0], [0, 0, -0.1], [0.1, 0.1, 0]])[:, None, :]
    parts = list(r.render_parts(batch, views=[2, 0]))
    assert [len(p) for p in parts] == [2, 2, 1]
    np.testing.assert_array_equal(np.concatenate(parts), r.render_batch(batch, views=[2, 0]))
    assert r.render_batch(batch[:0]).shape == (0, 3, 240, 320)
    r.release()


@gl
def test_determinism_across_instances_and_contexts(scene):
    v, f, cams = scene
    r1 = SilhouetteRenderer(cams, f)
    own = context.create_context()
    r2 = SilhouetteRenderer(cams, f, ctx=own)
    m1 = r1.render(v)
    m2 = r2.render(v)
    m1b = r1.render(v)  # r2 made its context current meanwhile
    np.testing.assert_array_equal(m1, m2)
    np.testing.assert_array_equal(m1, m1b)
    r2.release()
    own.release()
    np.testing.assert_array_equal(r1.render(v), m1)


@gl
def test_scale_and_mixed_sizes(scene):
    v, f, cams = scene
    half = SilhouetteRenderer(cams, f, scale=0.5)
    assert half.render(v).shape == (3, 120, 160)
    ref = render_silhouette_cpu(cams[0].scaled(0.5), v, f)
    assert iou(half.render(v)[0], ref) >= 0.995
    mixed = [cams[0], cams[1].scaled(0.5)]
    out = SilhouetteRenderer(mixed, f).render(v)
    assert isinstance(out, list) and out[0].shape == (240, 320) and out[1].shape == (120, 160)
    assert iou(out[1], render_silhouette_cpu(mixed[1], v, f)) >= 0.995


def test_cpu_backend_and_bad_input(scene):
    v, f, cams = scene
    r = SilhouetteRenderer(cams[:1], f, scale=0.5, backend="cpu")
    m = r.render(v)
    assert m.shape == (1, 120, 160) and m.sum() > 100
    with pytest.raises(ValueError, match=r"\(V, 3\)"):
        r.render(v[:, :2])
    with pytest.raises(ValueError, match="faces"):
        SilhouetteRenderer(cams, np.zeros((4, 2), int))
    with pytest.raises(ValueError, match="backend"):
        SilhouetteRenderer(cams, f, backend="vulkan")
    with pytest.raises(ValueError, match="out of range"):
        r.render(v, views=[5])


def test_egl_failure_falls_back_to_cpu_with_one_warning(monkeypatch, scene):
    import moderngl

    v, f, cams = scene

    def broken(*a, **k):
        raise RuntimeError("no EGL here")

    monkeypatch.setattr(moderngl, "create_context", broken)
    monkeypatch.setattr(context, "_SHARED", None)
    monkeypatch.setattr(context, "_FAILED", False)
    monkeypatch.setattr(context, "_WARNED", False)
    with pytest.warns(RuntimeWarning, match="CPU rasterizer"):
        r = SilhouetteRenderer(cams[:1], f, scale=0.25)
    assert r.backend == "cpu"
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r2 = SilhouetteRenderer(cams[:1], f, scale=0.25)  # no second warning
    np.testing.assert_array_equal(r.render(v), r2.render(v))
    with pytest.raises(RuntimeError, match="no EGL"):
        SilhouetteRenderer(cams[:1], f, backend="gl")
