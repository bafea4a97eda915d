"""Benchmark of the likelihood's inner loop (``make bench``): render + distance transform + cost.

4 views, the capsule stand-in body (:mod:`scapecap.render.standin`; 26,880 triangles 'full',
3,456 'low'), 640x480 cameras used at scale 1 (640x480) and 0.5 (320x240). Hypotheses are the
body moved by a few centimetres, observed masks the body rendered elsewhere, so silhouettes
overlap partly as in a fit. Wall-clock times on this machine (shared cores: expect noise).
"""

from __future__ import annotations

import time

import numpy as np

from scapecap.render.cost import Likelihood, bbox, cropped_distance_map, union_box
from scapecap.render.lowres import low_resolution
from scapecap.render.silhouette import SilhouetteRenderer
from scapecap.render.standin import ring_cameras, standin_body

#: (label, mesh resolution, image scale of 640x480 cameras, target hypotheses/s or None)
CONFIGS = (
    ("640x480 full mesh", "full", 1.0, 60),
    ("320x240 low mesh", "low", 0.5, 200),
    ("320x240 full mesh", "full", 0.5, None),
    ("640x480 low mesh", "low", 1.0, None),
    ("320x240 clustered 3k mesh, no culling", "cluster", 0.5, 200),
)


def _per_call(fn, n, repeats=3):
    """Seconds per call: the best of ``repeats`` means over ``n`` calls (robust to other load)."""
    fn()
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t) / n)
    return best


def bench_config(resolution: str, scale: float, n_hyp: int = 24, n_views: int = 4, seed: int = 0,
                 backend: str = "auto") -> dict:
    """Milliseconds per hypothesis of each part and hypotheses per second for one set-up.

    resolution : 'full', 'low' (stand-in meshes) or 'cluster' (full mesh, rendered through a
    ~3k-triangle vertex-subset mesh without culling, as a fit's early iterations would).
    """
    rng = np.random.default_rng(seed)
    v, f = standin_body("full" if resolution == "cluster" else resolution)
    cams = ring_cameras(n_views, (640, 480))
    with SilhouetteRenderer(cams, f, backend=backend) as truth:
        observed = list(truth.render(v + np.array([0.02, -0.01, 0.0])))
    if resolution == "cluster":  # the fit's coarse path: a vertex subset of the full mesh
        index, f, _ = low_resolution(v, f, 3000)
        lik = Likelihood(cams, observed, f, scale=scale, undistort=False, backend=backend, winding=None,
                         vertex_index=index)
    else:
        lik = Likelihood(cams, observed, f, scale=scale, undistort=False, backend=backend)
    hyps = v[None] + rng.normal(0.0, 0.03, size=(n_hyp, 1, 3))
    k = iter(range(10**9))

    def one():
        return hyps[next(k) % n_hyp]

    render = _per_call(lambda: lik.render(one()), n_hyp)
    masks = [lik.render(h) for h in hyps]
    obs = lik.observed

    def dts(ms):
        for m, i in zip(ms, obs.views):
            cropped_distance_map(m, union_box(bbox(m), obs.boxes[i]))

    dt = _per_call(lambda: dts(masks[next(k) % n_hyp]), n_hyp)
    cost_only = _per_call(lambda: obs.cost(masks[next(k) % n_hyp], lik.a), n_hyp)
    total = _per_call(lambda: lik.cost(one()), n_hyp)
    batch = _per_call(lambda: lik.costs(hyps), 1) / n_hyp
    backend = lik.renderer.backend
    lik.release()
    return {
        "render_ms": 1e3 * render,
        "dt_ms": 1e3 * dt,
        "cost_ms": 1e3 * cost_only,  # eq. 5 from rendered masks, distance transforms included
        "total_ms": 1e3 * total,
        "batch_ms": 1e3 * batch,
        "hyp_per_s": 1.0 / min(total, batch),
        "backend": backend,
        "triangles": int(len(f)),
    }


def bench() -> list[dict]:
    """Rows ``{name, value, unit, target}`` for ``make bench``."""
    rows = []
    for label, res, scale, target in CONFIGS:
        r = bench_config(res, scale)
        pre = f"likelihood 4 views {label} ({r['triangles']} tris, {r['backend']})"
        rows += [
            {"name": f"{pre}: render", "value": r["render_ms"], "unit": "ms/hyp", "target": ""},
            {"name": f"{pre}: distance transform", "value": r["dt_ms"], "unit": "ms/hyp", "target": ""},
            {"name": f"{pre}: cost from masks (incl. DT)", "value": r["cost_ms"], "unit": "ms/hyp", "target": ""},
            {"name": f"{pre}: total, one by one", "value": r["total_ms"], "unit": "ms/hyp", "target": ""},
            {"name": f"{pre}: total, batched", "value": r["batch_ms"], "unit": "ms/hyp", "target": ""},
            {"name": f"{pre}: throughput", "value": r["hyp_per_s"], "unit": "hyp/s",
             "target": f">= {target}" if target else ""},
        ]
    return rows


if __name__ == "__main__":  # pragma: no cover
    for row in bench():
        print(f"{row['name']:<80} {row['value']:9.3f} {row['unit']:<7} {row['target']}")
