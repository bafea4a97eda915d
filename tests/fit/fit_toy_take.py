"""Helpers of the fit tests: a toy take (calibration, masks, track) rendered from the toy model."""

import numpy as np

from scapecap.fit.toy import ToyModel
from scapecap.io.calibration import write_calibration
from scapecap.io.files import write_image, write_json
from scapecap.render.silhouette import SilhouetteRenderer
from scapecap.render.standin import ring_cameras

TRUE_BETA = np.array([1.0, -1.0])
TRUE_POSE = np.array([0.3, 0.1, 0.5, 0.2, 0.3, -0.1, 0.5])
TRUE_T = np.array([0.05, -0.03, 0.0])


def make_toy_take(root, n_frames=2, size_wh=(120, 90), empty=()):
    model = ToyModel()
    cams = ring_cameras(3, size_wh)
    write_calibration(root / "calibration.yaml", cams)
    r = SilhouetteRenderer(cams, model.faces)
    frames = {}
    for k in range(n_frames):
        name = f"{k:06d}"
        pose = TRUE_POSE + 0.05 * k
        masks = r.render(model.mesh(TRUE_BETA, pose, TRUE_T))
        for c, m in zip(cams, masks):
            write_image(root / "masks" / c.name / f"{name}.png", (0 if name in empty else 255) * m.astype(np.uint8))
        frames[name] = {"frame": name, "pose": (pose + 0.12).tolist(), "translation": (TRUE_T + 0.03).tolist(),
                        "precision": 0.9, "recall": 0.7}
    write_json(root / "track" / "cylinders.json", {"format_version": 1, "frames": list(frames.values())})
    r.release()
    return root


def toy_likelihoods(medium: bool = False):
    """The toy model at TRUE_BETA / TRUE_POSE / TRUE_T rendered into 3 small views, and its two
    likelihood levels (low-resolution mesh at half scale, full mesh): (model, (coarse, fine));
    ``medium``: three, with the low-resolution mesh at full scale between them."""
    from scapecap.render.cost import Likelihood

    model = ToyModel()
    cams = ring_cameras(3, (128, 96))
    r = SilhouetteRenderer(cams, model.faces)
    masks = r.render(model.mesh(TRUE_BETA, TRUE_POSE, TRUE_T))
    r.release()
    mid = (Likelihood(cams, masks, model.lowres.faces, 1.0),) if medium else ()
    return model, (Likelihood(cams, masks, model.lowres.faces, 0.5), *mid, Likelihood(cams, masks, model.faces, 1.0))
