"""Quality and speed of the SCAPE body model (``make bench`` prints these rows).

`bench()` measures on the embedded default model (skipped rows if it is missing):
rest mesh vs template, held-out poses, held-out bodies projected on the PCA, synthesis time
per mesh (full and low resolution, single and batched), load time and file sizes.
Timings are wall-clock on whatever machine runs them (one BLAS thread is recommended).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from scapecap.body.model import DEFAULT_PATH, ScapeModel

__all__ = ["bench", "rest_error", "heldout_pose_error", "heldout_shape_error", "posed_body_error",
           "synthesis_time"]


def _mean_dist(a, b):
    return float(np.linalg.norm(np.asarray(a, float) - np.asarray(b, float), axis=-1).mean())


def rest_error(model, template):
    """Max vertex distance (m) between the rest mesh (beta = 0, zero pose) and the template."""
    m = model.mesh(np.zeros(model.n_betas), np.zeros(model.n_dof), np.zeros(3))
    return float(np.linalg.norm(m - template, axis=1).max())


def heldout_pose_error(model, poses, meshes, align=False):
    """Mean vertex error (m) of the template body (beta = 0) in held-out poses.

    ``align=True`` first removes the best translation per mesh (placement error excluded).
    """
    z = np.zeros((len(poses), model.n_betas))
    syn = model.meshes(z, poses, np.zeros((len(poses), 3))).astype(np.float64)
    if align:
        syn = syn + (meshes - syn).mean(axis=1, keepdims=True)
    return _mean_dist(syn, meshes)


def heldout_shape_error(model, meshes, align=False, method="vertices"):
    """Mean vertex error (m) of held-out rest bodies after projection on the shape space
    (`scapecap.body.learn.project_shapes`)."""
    from scapecap.body.learn import project_shapes

    betas = project_shapes(model, meshes, method=method)
    syn = np.array([model.tpose(b) for b in betas], dtype=np.float64)
    if align:
        syn = syn + (meshes - syn).mean(axis=1, keepdims=True)
    return _mean_dist(syn, meshes), betas


def posed_body_error(model, rest_meshes, poses, translations, posed_meshes):
    """Mean vertex error (m) of unseen bodies in unseen poses: shape projected from the rest
    mesh (`project_shapes`), then synthesized with the known pose and translation."""
    from scapecap.body.learn import project_shapes

    betas = project_shapes(model, rest_meshes)
    return _mean_dist(model.meshes(betas, poses, translations), posed_meshes)


def synthesis_time(model, n=30, batch=None, seed=0):
    """Seconds per mesh: median over ``n`` single calls, or the best of 3 batched calls of ``batch``
    (after a warm-up call each way, so one-time allocations are not counted)."""
    rng = np.random.default_rng(seed)
    lim = model.pose_limits
    k = batch or n
    b = rng.normal(size=(k, model.n_betas)) * model.beta_std
    q = rng.uniform(lim[:, 0] * 0.5, lim[:, 1] * 0.5, (k, model.n_dof))
    t = np.zeros((k, 3))
    model.mesh(b[0], q[0], t[0])  # warm up
    if batch:
        model.meshes(b, q, t)  # warm up the batched path
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            model.meshes(b, q, t)
            best = min(best, time.perf_counter() - t0)
        return best / k
    times = []
    for i in range(n):
        t0 = time.perf_counter()
        model.mesh(b[i], q[i], t[i])
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def bench(path=None):
    """Rows ``{name, value, unit, target}`` for the default (or given) model."""
    p = Path(path) if path is not None else DEFAULT_PATH
    if not p.is_file():
        return [dict(name="scape model", value="missing (run `make model`)", unit="", target="")]
    rows = []
    t0 = time.perf_counter()
    model = ScapeModel.load(p)
    rows.append(dict(name="scape load time", value=round(time.perf_counter() - t0, 3), unit="s", target=""))
    rows.append(dict(name="scape model file", value=round(p.stat().st_size / 1e6, 2), unit="MB", target="<= 40"))
    rows.append(dict(name="scape betas kept", value=model.n_betas, unit="",
                     target=f"{model.metadata.get('variance_kept', float('nan')):.3f} variance"))
    for m, tag, tgt, tgtb in ((model, "full", 3.0, None), (model.lowres, "low-res", 0.5, None)):
        if m is None:
            continue
        rows.append(dict(name=f"scape mesh {tag} ({m.n_faces} tri)", value=round(synthesis_time(m) * 1e3, 2),
                         unit="ms", target=f"<= {tgt}"))
        rows.append(dict(name=f"scape meshes {tag} batch 64", value=round(synthesis_time(m, batch=64) * 1e3, 2),
                         unit="ms/mesh", target=f"<= {tgt}"))
    try:
        from scapecap.body import scape_data
        from scapecap.body.bodies import template as mh_template
    except Exception:  # noqa: BLE001 - assets missing: timing rows only
        return rows
    tv, _ = mh_template()
    rows.append(dict(name="scape rest mesh vs template (max)", value=round(rest_error(model, tv) * 1e3, 3),
                     unit="mm", target="<= 1"))
    poses, pm, _ = scape_data.heldout_poses(n=12)
    rows.append(dict(name="scape held-out poses (mean)", value=round(heldout_pose_error(model, poses, pm) * 1e3, 2),
                     unit="mm", target="<= 5"))
    rows.append(dict(name="scape held-out poses, translation aligned",
                     value=round(heldout_pose_error(model, poses, pm, align=True) * 1e3, 2), unit="mm", target=""))
    sm, _ = scape_data.heldout_shapes(n=20)
    err, _ = heldout_shape_error(model, sm)
    rows.append(dict(name="scape held-out bodies on PCA (mean)", value=round(err * 1e3, 2), unit="mm", target="<= 5"))
    err, _ = heldout_shape_error(model, sm, method="deformations")
    rows.append(dict(name="scape held-out bodies, paper's D projection", value=round(err * 1e3, 2), unit="mm", target=""))
    from scapecap.body import trainset

    ms = trainset.heldout_pose_set(0, 12)
    jb = model.joints_batch(np.zeros((len(ms), model.n_betas)), ms.poses, ms.translations)
    rows.append(dict(name="scape joints, held-out poses (mean)",
                     value=round(float(np.linalg.norm(jb - ms.joints, axis=2).mean()) * 1e3, 3), unit="mm", target=""))
    _, hj = scape_data.heldout_shapes(n=20)
    jt = np.einsum("jv,nvc->njc", model.joint_regressor.toarray(), sm)
    rows.append(dict(name="scape joint regressor on held-out bodies (mean)",
                     value=round(float(np.linalg.norm(jt - hj, axis=2).mean()) * 1e3, 2), unit="mm", target=""))
    rest, q, t, posed = scape_data.heldout_posed_bodies(n=6)
    rows.append(dict(name="scape held-out bodies in held-out poses (mean)",
                     value=round(posed_body_error(model, rest, q, t, posed) * 1e3, 2), unit="mm", target=""))
    if model.lowres is not None:
        lo = model.lowres
        rows.append(dict(name="scape low-res held-out poses (mean, at its vertices)",
                         value=round(heldout_pose_error(lo, poses, pm[:, lo.vertex_map]) * 1e3, 2), unit="mm", target=""))
    return rows


if __name__ == "__main__":  # pragma: no cover - `python -m scapecap.body.scape_bench [MODEL]`
    import sys

    for r in bench(sys.argv[1] if len(sys.argv) > 1 else None):
        print(f"{r['name']:<55} {r['value']!s:>10} {r['unit']:<8} {r['target']}")
