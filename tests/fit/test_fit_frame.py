import numpy as np
import pytest

from fit_toy_take import TRUE_BETA, TRUE_POSE, TRUE_T
from scapecap.fit.frame import FitConfig, body_space, default_stages, dof_group, fit_frame
from scapecap.fit.toy import ToyModel
from scapecap.render.cost import Likelihood
from scapecap.render.silhouette import SilhouetteRenderer
from scapecap.render.standin import ring_cameras


@pytest.fixture(scope="module")
def setup():
    model = ToyModel()
    cams = ring_cameras(3, (128, 96))
    r = SilhouetteRenderer(cams, model.faces)
    masks = r.render(model.mesh(TRUE_BETA, TRUE_POSE, TRUE_T))
    r.release()
    liks = (Likelihood(cams, masks, model.lowres.faces, 0.5), Likelihood(cams, masks, model.faces, 1.0))
    yield model, liks
    for lk in liks:
        lk.release()


def test_body_space_layout_and_groups():
    m = ToyModel()
    s = body_space(m)
    assert s.dim == 2 + 7 + 3
    b, p, t = s.split(np.arange(s.dim, dtype=float))
    assert b.tolist() == [0, 1] and p.shape == (7,) and t.tolist() == [9, 10, 11]
    np.testing.assert_array_equal(s.join(b, p, t), np.arange(s.dim))
    assert s.groups[2] == "root" and s.groups[4] == "arms" and s.groups[6] == "legs" and s.groups[3] == "torso"
    assert dof_group("l_knee_flex") == "legs" and dof_group("head_lat") == "torso"
    stages, refine = default_stages(s, FitConfig(evaluations=1500, particles=40))
    total = sum(st.evaluations for st in stages) + refine
    assert abs(total - 1500) <= 80
    assert stages[0].level == 0 and stages[-1].level == 1
    assert not stages[1].active[:2].any()  # limbs stage leaves the shape alone


def test_fit_improves_cost_from_perturbed_start_and_is_deterministic(setup):
    model, liks = setup
    cfg = FitConfig(evaluations=300, particles=20)
    start = TRUE_POSE + np.array([0.15, 0.1, -0.2, 0.2, 0.15, -0.15, 0.2])
    a = fit_frame(model, liks, start, TRUE_T + 0.03, np.random.default_rng(5), cfg, frame="f")
    rec = a.record
    assert rec["cost"] < 0.5 * rec["init_cost"]
    assert rec["precision"] > 0.9 and rec["recall"] > 0.9
    assert rec["evaluations"] <= 300 + 5
    assert set(["betas", "pose", "translation", "joints", "cost", "precision", "recall", "evaluations",
                "seconds", "format_version", "frame"]) <= set(rec)
    assert len(rec["joints"]) == 15 and "l_knee" in rec["joints"]
    costs = [h[1] for h in rec["history"] if h[2] == 2]
    assert costs[-1] == pytest.approx(rec["cost"])
    b = fit_frame(model, liks, start, TRUE_T + 0.03, np.random.default_rng(5), cfg, frame="f")
    np.testing.assert_array_equal(a.x, b.x)
    assert a.record["cost"] == b.record["cost"]


def test_fixed_shape_is_kept_and_no_refine(setup):
    model, liks = setup
    beta = np.array([0.5, -0.5])
    cfg = FitConfig(evaluations=120, particles=20, refine=False)
    r = fit_frame(model, liks, TRUE_POSE, TRUE_T, np.random.default_rng(0), cfg, beta=beta)
    np.testing.assert_array_equal(r.record["betas"], beta)
    assert r.record["refine"]["evaluations"] == 0 and r.record["shared_shape"]
