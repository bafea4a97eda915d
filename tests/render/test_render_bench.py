import pytest

from scapecap.render import context
from scapecap.render.bench import bench_config


@pytest.mark.skipif(context.shared_context() is None, reason="no EGL context")
def test_bench_config_smoke():
    r = bench_config("low", 0.5, n_hyp=3)
    for key in ("render_ms", "dt_ms", "cost_ms", "total_ms", "batch_ms"):
        assert 0 < r[key] < 1000
    assert r["hyp_per_s"] > 1 and r["backend"] == "gl" and r["triangles"] > 3000
