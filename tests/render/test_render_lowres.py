import numpy as np
import pytest

from scapecap.render import context
from scapecap.render.lowres import cluster_vertices, low_resolution
from scapecap.render.silhouette import SilhouetteRenderer
from scapecap.render.standin import ring_cameras, standin_body


def test_cluster_vertices_is_a_vertex_subset_without_degenerate_faces():
    v, f = standin_body("full")
    index, fl = cluster_vertices(v, f, 0.05)
    assert index.ndim == 1 and np.all(np.diff(index) > 0) and index.max() < len(v)
    assert fl.min() == 0 and fl.max() == len(index) - 1
    assert np.all((fl[:, 0] != fl[:, 1]) & (fl[:, 1] != fl[:, 2]) & (fl[:, 0] != fl[:, 2]))
    assert len(np.unique(np.sort(fl, axis=1), axis=0)) == len(fl)
    assert 200 < len(fl) < len(f) / 4
    with pytest.raises(ValueError, match="cell_m"):
        cluster_vertices(v, f, 0.0)


def test_low_resolution_hits_target():
    v, f = standin_body("full")
    index, fl, cell = low_resolution(v, f, 3000)
    assert abs(len(fl) - 3000) <= 300 and cell > 0
    with pytest.raises(ValueError, match="below"):
        low_resolution(v, f, 10**6)


@pytest.mark.skipif(context.shared_context() is None, reason="no EGL context")
def test_low_resolution_silhouette_close_to_full_via_vertex_index():
    v, f = standin_body("full")
    index, fl, _ = low_resolution(v, f, 3000)
    cams = ring_cameras(2, (320, 240))
    full = SilhouetteRenderer(cams, f).render(v)
    r = SilhouetteRenderer(cams, fl, vertex_index=index, winding=None)
    low = r.render(v)  # the full mesh goes in, its subset is drawn
    np.testing.assert_array_equal(low, SilhouetteRenderer(cams, fl, winding=None).render(v[index]))
    for a, b in zip(full, low):
        assert (a & b).sum() / (a | b).sum() > 0.93
    with pytest.raises(ValueError, match="V >="):
        r.render(v[:10])
