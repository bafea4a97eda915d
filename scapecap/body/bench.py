"""Timings of the MakeHuman body stage (``make bench``): asset parsing, bodies, FK, skinning."""

from __future__ import annotations

import time

import numpy as np

from . import assets, bodies, lbs, skeleton


def _timeit(fn, repeat=1):
    t = time.perf_counter()
    for _ in range(repeat):
        out = fn()
    return (time.perf_counter() - t) / repeat, out


def bench() -> list:
    """Rows ``{name, value, unit, target}``; needs the anny wheel (else one row saying so)."""
    if not assets.assets_available():
        return [{"name": "body assets", "value": "missing (make assets)", "unit": "", "target": ""}]
    rows = []
    for f in (assets.base_mesh, assets.skin_weights, assets.rig, skeleton.part_weights,
              bodies._default_body):
        f.cache_clear()
    assets.target.cache_clear()
    dt, _ = _timeit(assets.base_mesh)
    rows.append({"name": "parse base.obj", "value": dt * 1e3, "unit": "ms", "target": ""})
    dt, _ = _timeit(skeleton.part_weights)
    rows.append({"name": "parse rig weights", "value": dt * 1e3, "unit": "ms", "target": ""})
    dt, v = _timeit(bodies.default_body)
    rows.append({"name": "default body, cold targets", "value": dt * 1e3, "unit": "ms",
                 "target": ""})
    rng = np.random.default_rng(0)
    params = [bodies.sample_adult(rng) for _ in range(20)]
    dt, _ = _timeit(lambda: bodies.body_vertices(params))
    rows.append({"name": "20 adult bodies, cold targets", "value": dt, "unit": "s", "target": ""})
    dt, _ = _timeit(lambda: bodies.body_vertices(params))
    rows.append({"name": "adult body, warm (batch of 20)", "value": dt / 20 * 1e3, "unit": "ms",
                 "target": "<= 60"})
    J, _ = skeleton.rest_joints(v)
    poses = np.random.default_rng(1).uniform(-0.5, 0.5, size=(1000, skeleton.N_POSE))
    dt, _ = _timeit(lambda: skeleton.forward_kinematics(poses, J), repeat=3)
    rows.append({"name": "forward kinematics (batch 1000)", "value": dt / 1000 * 1e6,
                 "unit": "us/pose", "target": ""})
    dt, _ = _timeit(lambda: lbs.pose_body(v, poses[0]), repeat=10)
    rows.append({"name": "LBS one pose, 19158 vertices", "value": dt * 1e3, "unit": "ms",
                 "target": "<= 40"})
    body = v[: assets.N_BODY_VERTICES]
    dt, _ = _timeit(lambda: lbs.pose_body(body, poses[:20], joints_rest=J), repeat=2)
    rows.append({"name": "LBS 13380 vertices (batch 20)", "value": dt / 20 * 1e3,
                 "unit": "ms/pose", "target": "<= 40"})
    from .scape_bench import bench as scape_bench  # the SCAPE model's rows (scape branch)

    rows += scape_bench()
    return rows
