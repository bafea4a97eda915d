"""Helper of test_cost_determinism: eq. 5 costs of a few meshes against the example's true
silhouettes, printed with every digit (run in a fresh interpreter per call)."""

import sys
import numpy as np
from scapecap.body.model import ScapeModel
from scapecap.io.take import Take
from scapecap.render.cost import Likelihood
from scapecap.io.files import read_json
take = Take.open(sys.argv[1], views=4, require_frames=False)
masks = take.read_masks("000000", take.root / "truth" / "masks")
m = ScapeModel.load()
f = read_json(take.root / "truth" / "subject.json")["frames"][0]
rng = np.random.default_rng(0)
V = m.meshes(rng.normal(0, 1, (6, m.n_betas)) * m.beta_std, np.array(f["pose"]) + rng.normal(0, 0.05, (6, 35)), np.repeat([f["translation"]], 6, 0))
out = []
for scale in (0.5, 1.0):
    lk = Likelihood(take.cameras, masks, m.faces, scale)
    out += [repr(float(c)) for c in lk.costs(V)]
print(" ".join(out))
