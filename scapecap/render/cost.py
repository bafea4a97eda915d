"""The silhouette likelihood of the paper (section 5, eq. 5), precision and recall (section 6.1).

For one view with observed foreground F^I and hypothesis silhouette F^H, and their Chamfer
distance maps C^I, C^H (distance of a pixel to the nearest foreground pixel of that
silhouette, 0 inside it; C^I exact Euclidean, C^H the 3x3 chamfer approximation,
:data:`HYPOTHESIS_MASK`):

    cost_view = (1 / |p|) * sum_p ( a * F^H_p * C^I_p  +  (1 - a) * F^I_p * C^H_p )       (eq. 5)

and the total cost is the mean of cost_view over the views that have an observed mask.

Normalization (so that costs at two image resolutions are comparable, for coarse-to-fine):
distances are divided by the image diagonal ``sqrt(W^2 + H^2)`` in pixels and the sum by the
number of pixels ``|p| = W * H``. Halving the resolution then leaves the cost of the same
geometric misfit about the same (area fractions and relative distances are scale-free). When a
silhouette is empty its distance map is taken as 1 (one diagonal) everywhere.

The first term ("model outside the observed silhouette", precision-like) is weighed by ``a``,
the second ("observed foreground the model does not explain", recall-like) by ``1 - a``; the
paper weighs the first more because clothing widens image silhouettes. Default ``a = 0.75``.

Speed: C^I is computed once per frame (:class:`ObservedSilhouettes`); C^H per hypothesis only
on the union bounding box of F^H and F^I. That crop gives the full-image values (exact
Euclidean: to float32 rounding; chamfer: a shortest path of 8-neighbour steps between two pixels
of the box stays in the box) wherever they are used: every foreground pixel of F^H lies inside
the crop, and the sum only reads C^H at pixels of F^I, which lie inside it too.

Lens distortion: observed masks are undistorted (``Camera.undistort_mask``, nearest neighbour)
once per frame to match the renderer's ideal pinhole image (:mod:`scapecap.render.silhouette`).
"""

from __future__ import annotations

import cv2
import numpy as np

from scapecap.geometry.camera import camera_scales, scaled_cameras

#: Default weight of the F^H C^I term (model outside the observed silhouette).
DEFAULT_A = 0.75
#: Distance transform of the hypothesis silhouettes (C^H): OpenCV's 3x3 chamfer mask
#: (weights 0.955 and 1.3693 for straight and diagonal steps; within a few % of the Euclidean
#: distance). The paper's "Chamfer distance"; about twice as fast as the exact transform on the
#: fit's crops. C^I (once per frame) stays exact.
HYPOTHESIS_MASK = cv2.DIST_MASK_3


# ---------------------------------------------------------------------- pure helpers
def bbox(mask: np.ndarray):
    """Bounding box of the True pixels: ``(y0, y1, x0, x1)``, half-open, or None when empty.

    A C-contiguous bool mask whose width is a multiple of 8 is scanned as 64-bit words (an OR
    along each row, then an OR over the rows of the box only): the same box, 33 against 45 us
    for ``any`` over the bytes of a 640x480 view (AMD EPYC).
    """
    m = np.asarray(mask)
    if m.ndim == 2 and m.dtype == bool and m.shape[1] % 8 == 0 and m.flags.c_contiguous and m.size:
        words = m.view(np.uint64)  # (H, W / 8)
        rows = np.flatnonzero(np.bitwise_or.reduce(words, axis=1))
        if rows.size == 0:
            return None
        band = words[rows[0]:rows[-1] + 1]
        cols = np.flatnonzero(np.bitwise_or.reduce(band, axis=0).view(np.uint8))
        return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
    rows = np.flatnonzero(m.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(m.any(axis=0))
    return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1


def union_box(a, b):
    """Union of two ``(y0, y1, x0, x1)`` boxes (either may be None)."""
    if a is None:
        return b
    if b is None:
        return a
    return min(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), max(a[3], b[3])


def distance_transform(src: np.ndarray, mask_size: int = cv2.DIST_MASK_PRECISE) -> np.ndarray:
    """``cv2.distanceTransform(src, DIST_L2, mask_size)`` (src (H, W) uint8, 0 = feature) with
    OpenCV's IPP path switched off for the call.

    With IPP on, the eq. 5 costs of the same meshes differed by about 1e-10 between fresh
    interpreters (2 of 3 runs on the example take), and the fit's search grew that into
    different fits for the same seed; with IPP off for these calls they are the same in every
    run (``tests/render/test_cost_determinism.py``), and about as fast on the cropped maps.
    Returns (H, W) float32 pixels.
    """
    use = cv2.ipp.useIPP()
    cv2.ipp.setUseIPP(False)
    try:
        return cv2.distanceTransform(src, cv2.DIST_L2, mask_size)
    finally:
        cv2.ipp.setUseIPP(use)


def distance_map(mask: np.ndarray, mask_size: int = cv2.DIST_MASK_PRECISE) -> np.ndarray:
    """Distance map of a silhouette: exact Euclidean (default) or the 3x3 chamfer approximation
    (``mask_size=cv2.DIST_MASK_3``, see :data:`HYPOTHESIS_MASK`).

    mask : (H, W) bool -> (H, W) float32, pixels: distance of each pixel centre to the nearest
    True pixel centre, 0 on the silhouette. An empty mask gives ``inf`` everywhere.
    """
    m = np.asarray(mask, dtype=bool)
    if not m.any():
        return np.full(m.shape, np.inf, dtype=np.float32)
    return distance_transform((~m).view(np.uint8), mask_size)


def cropped_distance_map(mask: np.ndarray, box, mask_size: int = cv2.DIST_MASK_PRECISE) -> np.ndarray:
    """``distance_map(mask, mask_size)[y0:y1, x0:x1]`` computed on the crop only.

    Exact when ``box`` contains every True pixel of ``mask`` (see module docstring).
    """
    y0, y1, x0, x1 = box
    return distance_map(mask[y0:y1, x0:x1], mask_size)


def downscale_mask(mask: np.ndarray, size_wh) -> np.ndarray:
    """A binary mask resized to ``size_wh`` (area average, then >= 0.5) -> (h, w) bool.

    Pixel centres map as ``Camera.scaled`` does (``u' = f (u + 0.5) - 0.5``).
    """
    m = np.asarray(mask, dtype=np.float32)
    w, h = int(size_wh[0]), int(size_wh[1])
    if m.shape == (h, w):
        return m >= 0.5
    return cv2.resize(m, (w, h), interpolation=cv2.INTER_AREA) >= 0.5


#: Fixed-point scale of the sums of eq. 5: each distance is rounded to a multiple of 2^-32 (of the
#: diagonal, for C^I) or 2^-16 pixels (for C^H) and summed as int64, exactly. A float sum's result
#: depends on the summation order numpy picks (SIMD, memory alignment), which made two runs of
#: the same fit differ by ~1e-10 and then drift apart; integer sums are order-free.
_FIXED_CI = float(2**32)
_FIXED_CH = float(2**16)


def _exact_sum(values: np.ndarray, scale: float) -> float:
    """``sum(values)`` of non-negative finite float values, rounded to multiples of 1/scale
    per element and accumulated exactly (int64), so the result does not depend on the order."""
    fixed = np.rint(values.astype(np.float64) * scale).astype(np.int64)
    return int(fixed.sum()) / scale


def view_terms(model: np.ndarray, obs_dist: np.ndarray, obs_mask: np.ndarray, obs_box, diag: float,
               mask_size: int = HYPOTHESIS_MASK):
    """The two sums of eq. 5 for one view, normalized (distances / diagonal, sums / pixels).

    Parameters
    ----------
    model : (H, W) bool, F^H.
    obs_dist : (H, W) float32, C^I already divided by ``diag`` (1 everywhere if F^I is empty).
    obs_mask : (H, W) bool, F^I.
    obs_box : F^I's ``bbox`` or None.
    diag : float, image diagonal, pixels.
    mask_size : OpenCV distance-transform mask of C^H (:data:`HYPOTHESIS_MASK`).

    Returns
    -------
    (term_h, term_i) : floats, ``sum F^H C^I / |p|`` and ``sum F^I C^H / |p|``, summed exactly in
        fixed point (:func:`_exact_sum`), so the same silhouettes always give the same bits.
    """
    n = float(model.size)
    mbox = bbox(model)
    if mbox is None:
        n_obs = 0 if obs_box is None else int(np.count_nonzero(obs_mask[obs_box[0]:obs_box[1], obs_box[2]:obs_box[3]]))
        return 0.0, n_obs / n
    y0, y1, x0, x1 = mbox
    fh = model[y0:y1, x0:x1]
    term_h = _exact_sum(obs_dist[y0:y1, x0:x1][fh], _FIXED_CI) / n
    if obs_box is None:
        return term_h, 0.0
    ub = union_box(mbox, obs_box)
    y0, y1, x0, x1 = ub
    ch = cropped_distance_map(model, ub, mask_size)
    term_i = _exact_sum(ch[obs_mask[y0:y1, x0:x1]], _FIXED_CH) / (diag * n)
    return term_h, term_i


def overlap_counts(model: np.ndarray, obs_mask: np.ndarray):
    """(|F^H & F^I|, |F^H|, |F^I|) pixel counts of one view."""
    return (int(np.count_nonzero(model & obs_mask)), int(np.count_nonzero(model)),
            int(np.count_nonzero(obs_mask)))


def _ratio(num, den):
    return float(num) / float(den) if den > 0 else 0.0


# ---------------------------------------------------------------------- observed frame
class ObservedSilhouettes:
    """The observed silhouettes of one frame, prepared for many likelihood evaluations.

    Parameters
    ----------
    masks : sequence of (H, W) bool/uint8 or None
        One per camera, in camera order, at the cameras' full resolution, as segmented (i.e.
        *distorted*). None marks a missing view (skipped by the cost).
    cameras : sequence of Camera
        Full-resolution cameras.
    scale : float or sequence of float (one per camera)
        Work at ``camera.scaled(scale)`` resolution (coarse-to-fine): masks are undistorted at
        full resolution, then area-downscaled.
    undistort : bool
        Undistort the masks with the cameras' lens model (default). Pass False for masks that
        are already ideal-pinhole images (e.g. rendered by :class:`SilhouetteRenderer`).
    hypothesis_mask : distance-transform mask of C^H (default :data:`HYPOTHESIS_MASK`, the
        chamfer; the cylinder tracker passes ``cv2.DIST_MASK_PRECISE``, see
        :mod:`scapecap.track.cost`).

    Attributes
    ----------
    cameras : list of Camera, scaled. scales : tuple of the per-camera scales.
    views : list of int, indices of the cameras with a mask.
    masks, distance, boxes, counts : per *camera* lists (None for missing views): the ideal
        (undistorted, scaled) masks (H, W) bool, C^I / diagonal (H, W) float32, bounding boxes,
        pixel counts.
    diagonals : per camera image diagonal, pixels.
    """

    def __init__(self, masks, cameras, scale: float = 1.0, undistort: bool = True,
                 hypothesis_mask: int = HYPOTHESIS_MASK):
        cams = list(cameras)
        self.hypothesis_mask = int(hypothesis_mask)
        masks = list(masks)
        if len(masks) != len(cams):
            raise ValueError(f"need one mask (or None) per camera: {len(cams)} cameras, {len(masks)} masks")
        self.scales = camera_scales(scale, len(cams))
        self.cameras = scaled_cameras(cams, self.scales)
        self.views = []
        self.masks, self.distance, self.boxes, self.counts = [], [], [], []
        self.diagonals = [float(np.hypot(c.width, c.height)) for c in self.cameras]
        for i, (m, cam, scam) in enumerate(zip(masks, cams, self.cameras)):
            if m is None:
                for lst in (self.masks, self.distance, self.boxes, self.counts):
                    lst.append(None)
                continue
            m = np.asarray(m)
            if m.shape != (cam.height, cam.width):
                raise ValueError(f"mask {i} ({cam.name}) must be {(cam.height, cam.width)} (H, W); got {m.shape}")
            m = m > 0 if m.dtype != bool else m
            if undistort and cam.has_distortion:
                m = cam.undistort_mask(m)
            m = downscale_mask(m, scam.size_wh)
            d = distance_map(m)
            d = np.minimum(d / np.float32(self.diagonals[i]), np.float32(1.0))
            self.views.append(i)
            self.masks.append(m)
            self.distance.append(d.astype(np.float32))
            self.boxes.append(bbox(m))
            self.counts.append(int(np.count_nonzero(m)))
        if not self.views:
            raise ValueError("no observed silhouette: every mask is None")

    def terms(self, model_masks):
        """Per active view (term_h, term_i) for rendered masks given in ``self.views`` order."""
        out = []
        for k, i in enumerate(self.views):
            out.append(view_terms(model_masks[k], self.distance[i], self.masks[i], self.boxes[i], self.diagonals[i],
                                  self.hypothesis_mask))
        return out

    def cost(self, model_masks, a: float = DEFAULT_A) -> float:
        """Eq. 5 averaged over the active views; ``model_masks`` in ``self.views`` order."""
        t = self.terms(model_masks)
        return float(np.mean([a * th + (1.0 - a) * ti for th, ti in t]))

    def precision_recall(self, model_masks) -> dict:
        """Precision |F^H & F^I| / |F^H| and recall |F^H & F^I| / |F^I|, per view and overall.

        Returns ``{'precision': p, 'recall': r, 'views': [{'camera', 'precision', 'recall'}, ...]}``;
        overall values pool the pixel counts of all active views. An empty denominator gives 0.
        """
        views, tot = [], np.zeros(3, dtype=np.int64)
        for k, i in enumerate(self.views):
            inter, nh, ni = overlap_counts(model_masks[k], self.masks[i])
            tot += (inter, nh, ni)
            views.append({"camera": self.cameras[i].name, "precision": _ratio(inter, nh), "recall": _ratio(inter, ni)})
        return {"precision": _ratio(tot[0], tot[1]), "recall": _ratio(tot[0], tot[2]), "views": views}


# ---------------------------------------------------------------------- fast path
class Likelihood:
    """Render-and-compare likelihood of meshes against one frame's silhouettes (eq. 5).

    Parameters
    ----------
    cameras : sequence of Camera, full resolution.
    masks : sequence of (H, W) bool or None, observed (distorted) masks, None = missing view.
    faces : (F, 3) int, the mesh topology.
    scale : float, image scale (coarse-to-fine), e.g. 0.5; or one per camera.
    a : float in [0, 1], weight of the F^H C^I term.
    backend : 'auto' | 'gl' | 'cpu', see :class:`SilhouetteRenderer`.
    renderer : SilhouetteRenderer, optional, reuse one (same cameras, faces and scale).
    undistort : bool, see :class:`ObservedSilhouettes`.
    winding, vertex_index : passed to :class:`SilhouetteRenderer` (a low-resolution sub-mesh:
        ``faces`` over ``vertex_index``, with ``winding=None``; callers still pass full meshes).

    Use :meth:`set_masks` for the next frame (keeps the renderer), :meth:`release` at the end.
    """

    def __init__(self, cameras, masks, faces, scale: float = 1.0, a: float = DEFAULT_A, backend: str = "auto",
                 renderer=None, undistort: bool = True, winding="auto", vertex_index=None):
        from scapecap.render.silhouette import SilhouetteRenderer

        if not 0.0 <= a <= 1.0:
            raise ValueError(f"a must be in [0, 1]; got {a!r}")
        self.a = float(a)
        self._cameras = list(cameras)
        self.undistort = undistort
        self.observed = ObservedSilhouettes(masks, self._cameras, scale, undistort)
        self._own = renderer is None
        if renderer is None:
            renderer = SilhouetteRenderer(self._cameras, faces, scale=scale, backend=backend, winding=winding,
                                          vertex_index=vertex_index)
        self.renderer = renderer
        if np.abs(np.subtract(self.renderer.scales, self.observed.scales)).max() > 1e-12:
            raise ValueError(f"renderer scales {self.renderer.scales} != likelihood scales {self.observed.scales}")
        self.evaluations = 0

    @property
    def views(self):
        """Indices of the cameras that have an observed mask."""
        return self.observed.views

    def set_masks(self, masks) -> None:
        """Replace the observed silhouettes (next frame), keeping cameras, scale and renderer."""
        self.observed = ObservedSilhouettes(masks, self._cameras, self.observed.scales, self.undistort)

    def render(self, vertices):
        """Model silhouettes (ideal images at this scale) of the active views, in ``views`` order."""
        return self.renderer.render(vertices, views=self.views)

    def cost(self, vertices) -> float:
        """Eq. 5 averaged over active views for one mesh ``vertices (V, 3)``, meters, world frame.

        Non-finite vertices (a failed mesh rebuild) give ``inf`` without rendering.
        """
        self.evaluations += 1
        v = np.asarray(vertices)
        if not np.isfinite(v).all():
            return float("inf")
        return self.observed.cost(self.render(v), self.a)

    def costs(self, vertices) -> np.ndarray:
        """Costs of a batch ``(B, V, 3)`` -> (B,) float64 (one render call, batched readbacks).

        Meshes with non-finite vertices cost ``inf``.
        """
        v = np.asarray(vertices)
        if v.ndim != 3:
            raise ValueError(f"vertices must be (B, V, 3); got {v.shape}")
        self.evaluations += len(v)
        out = np.full(len(v), np.inf)
        ok = np.flatnonzero(np.isfinite(v).all(axis=(1, 2)))
        if ok.size:
            res = []
            for part in self.renderer.render_parts(v[ok], views=self.views):  # no joined copy of the chunks
                res.extend(self.observed.cost(m, self.a) for m in part)
            out[ok] = res
        return out

    def terms(self, vertices):
        """Per active view (term_h, term_i) of eq. 5, normalized (for diagnostics)."""
        return self.observed.terms(self.render(vertices))

    def precision_recall(self, vertices) -> dict:
        """Silhouette precision and recall of one mesh, see :meth:`ObservedSilhouettes.precision_recall`."""
        return self.observed.precision_recall(self.render(vertices))

    def overlap_picture(self, vertices, cols=None) -> np.ndarray:
        """Fig. 5 (middle row) of one mesh: per active view observed red, model blue, overlap
        yellow, tiled and labelled with the camera names -> (H', W', 3) uint8 BGR."""
        from scapecap.render.overlay import overlap_tiles

        models = self.render(vertices)
        obs = [self.observed.masks[i] for i in self.views]
        names = [self.observed.cameras[i].name for i in self.views]
        return overlap_tiles(obs, list(models), names=names, cols=cols)

    def release(self) -> None:
        """Release the renderer if this object created it."""
        if self._own:
            self.renderer.release()
