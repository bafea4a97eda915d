"""Silhouette rendering and the image likelihood (paper section 5, eq. 5).

Typical use in a fit (one object per frame and image scale; reuse it for every hypothesis)::

    from scapecap.render import Likelihood
    lik = Likelihood(cameras, take.read_masks(frame), faces, scale=0.5)   # None masks are skipped
    c = lik.cost(vertices)                  # (V, 3) meters, world -> float (0 = perfect)
    cs = lik.costs(batch)                   # (B, V, 3) -> (B,)
    pr = lik.precision_recall(vertices)     # {'precision', 'recall', 'views': [...]}
    lik.set_masks(next_masks)               # next frame, same renderer
    lik.release()

Modules: :mod:`.context` (EGL context), :mod:`.silhouette` (GL renderer), :mod:`.raster` (CPU
reference / fallback), :mod:`.cost` (Chamfer cost, precision, recall), :mod:`.overlay`
(Fig. 5 pictures), :mod:`.bench`, :mod:`.standin` (test scene).
"""

from scapecap.render.cost import DEFAULT_A, Likelihood, ObservedSilhouettes
from scapecap.render.silhouette import SilhouetteRenderer

__all__ = ["DEFAULT_A", "Likelihood", "ObservedSilhouettes", "SilhouetteRenderer"]
