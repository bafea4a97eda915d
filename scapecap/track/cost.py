"""The tracker's cost: silhouettes (the fit's eq. 5 code), image edges, interpenetration.

For a batch of states (pose, T) of the :class:`~scapecap.track.model.CylinderBody`::

    cost = sil / ref  +  edge_weight * edge  +  penetration_weight * pen  +  prior_weight * prior

- ``sil``: eq. 5 of the paper averaged over the views with a mask, computed by
  :class:`scapecap.render.cost.ObservedSilhouettes` (with the exact distance transform,
  :data:`HYPOTHESIS_MASK`) on silhouettes rendered by
  :class:`scapecap.render.silhouette.SilhouetteRenderer` (the same code as the SCAPE fit).
  ``ref`` is the cost of displacing the whole observed silhouette by one pixel (the mean over
  views of ``|F^I| / |p| / diagonal``), so ``sil / ref`` is about "pixels of misfit" and the
  weights below do not depend on image size.
- ``edge``: where RGB frames exist, the mean distance (pixels of the working image, clipped at
  ``EDGE_CLIP_PX``) from each pixel of the model silhouette's outline to the nearest Canny
  edge of the frame within a band around the observed silhouette; averaged over those views.
- ``pen``: limbs may not interpenetrate. For every pair of parts that are not parent and child,
  ``max(0, 1 - d / d0)^2`` summed, with ``d`` the distance between the two cone axes and
  ``d0 = min(r_i + r_j, d_rest)`` (mean radii; ``d_rest`` the pair's distance in the rest pose,
  so the rest pose has no penalty).
- ``prior``: the joint limits are the box the annealed search stays in; inside it a weak
  quadratic pull towards a neutral standing pose (arms hanging), ``sum_i ((q_i - q0_i) / range_i)^2`` over the
  limb and head angles (weight ``prior_weight``), decides between poses the silhouettes cannot
  tell apart (e.g. a forearm in front of the torso or hanging beside it).
"""

from __future__ import annotations

import cv2
import numpy as np

from scapecap.body import skeleton as sk
from scapecap.geometry.camera import camera_scales
from scapecap.render.cost import DEFAULT_A, ObservedSilhouettes, distance_transform
from scapecap.render.silhouette import SilhouetteRenderer
from scapecap.track.model import STATE_DIM, CylinderBody

#: Distances to image edges are clipped here, pixels of the working image.
EDGE_CLIP_PX = 8.0
#: Band around the observed silhouette where image edges count, pixels of the working image.
EDGE_BAND_PX = 4
#: Default weights of the edge, interpenetration and prior terms. The prior and the
#: interpenetration penalty were 0.5 and 3.0: on 3 synthesized takes of distinct poses (``synth
#: --motion poses``) the true poses' silhouette term was lower than the tracked wrong poses' (0.09
#: against 0.40 in one frame) but the two penalties added 0.83 (a lifted knee brings thigh and
#: torso together; a raised arm is far from the neutral pose) and the wrong pose won. At 0.1 and
#: 1.0 (with the extremity hypotheses, :mod:`scapecap.track.extremities`) the tracked joints of
#: those takes are 0.124 / 0.070 / 0.076 m from the truth's against 0.220 / 0.107 / 0.349; on 4
#: walks 0.034-0.040 against 0.041-0.055. (0.1 and 0.5 tracked about as well, 0.075 / 0.085 /
#: 0.070 and 0.037-0.045, but the fits from those tracks were worse on A, C and G.)
EDGE_WEIGHT = 0.2
PENETRATION_WEIGHT = 1.0
PRIOR_WEIGHT = 0.1
#: Distance transform of the cylinder silhouettes in eq. 5: exact (the fit uses the faster chamfer,
#: :data:`scapecap.render.cost.HYPOTHESIS_MASK`): the distance transforms are cheap at the
#: tracker's 160-pixel working width, and on 3 synthesized walks the tracker's mean angle error
#: was 0.082 / 0.133 / 0.155 rad with the chamfer against 0.077 / 0.089 / 0.101 with exact (on the
#: second, the heading came out 0.37 rad off against 0.03).
HYPOTHESIS_MASK = cv2.DIST_MASK_PRECISE
#: Decimals the total cost is rounded to (reproducibility, see TrackCost.costs).
COST_DECIMALS = 7


def penetration_pairs(body: CylinderBody):
    """Part pairs checked for interpenetration and their distance thresholds d0.

    Returns
    -------
    pairs : (K, 2) int
    d0 : (K,) float64, meters
    """
    P = sk.N_PARTS
    parents = sk.PART_PARENTS
    r = body.geometry.mean_radius
    seg = body.segments(np.zeros(STATE_DIM))
    pairs, d0 = [], []
    for i in range(P):
        for j in range(i + 1, P):
            if parents[i] == j or parents[j] == i:
                continue
            d_rest = float(axis_distances(seg[None, None, i], seg[None, None, j])[0, 0])
            thr = min(r[i] + r[j], d_rest)
            if thr > 1e-3:
                pairs.append((i, j))
                d0.append(thr)
    return np.array(pairs, dtype=int), np.array(d0)


def axis_distances(seg_a: np.ndarray, seg_b: np.ndarray) -> np.ndarray:
    """Distance between segments (..., 2, 3) and (..., 2, 3), meters (closest points, clamped).

    The closed form of Ericson, *Real-Time Collision Detection* (2005), section 5.1.9, batched.
    """
    p1, q1 = seg_a[..., 0, :], seg_a[..., 1, :]
    p2, q2 = seg_b[..., 0, :], seg_b[..., 1, :]
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.maximum(np.sum(d1 * d1, axis=-1), 1e-12)
    e = np.maximum(np.sum(d2 * d2, axis=-1), 1e-12)
    f = np.sum(d2 * r, axis=-1)
    c = np.sum(d1 * r, axis=-1)
    b = np.sum(d1 * d2, axis=-1)
    denom = a * e - b * b
    s = np.where(denom > 1e-12, np.clip((b * f - c * e) / np.where(denom > 1e-12, denom, 1.0), 0.0, 1.0), 0.0)
    t = (b * s + f) / e
    s = np.where(t < 0, np.clip(-c / a, 0.0, 1.0), np.where(t > 1, np.clip((b - c) / a, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    diff = (p1 + d1 * s[..., None]) - (p2 + d2 * t[..., None])
    return np.linalg.norm(diff, axis=-1)


def penetration(segments: np.ndarray, pairs: np.ndarray, d0: np.ndarray) -> np.ndarray:
    """(N,) interpenetration penalty of posed segments (N, 15, 2, 3) (module docstring)."""
    if len(pairs) == 0:
        return np.zeros(segments.shape[0])
    d = axis_distances(segments[:, pairs[:, 0]], segments[:, pairs[:, 1]])  # (N, K)
    return np.sum(np.maximum(0.0, 1.0 - d / d0) ** 2, axis=1)


#: Shoulder abduction of relaxed, hanging arms (the rest pose is an A-pose, arms ~0.8 rad out).
HANGING_ARM_ABD = -0.5


def neutral_pose() -> np.ndarray:
    """(P,) the prior's neutral pose: standing, arms hanging relaxed (elbows as in the rest pose)."""
    q = np.zeros(sk.N_POSE)
    for side in ("l", "r"):
        q[sk.pose_index(f"{side}_shoulder_abd")] = HANGING_ARM_ABD
    return q


def prior_mask() -> np.ndarray:
    """(P,) bool: angles under the prior (limbs and head; not the root and torso)."""
    return np.array([not (n.startswith("root_") or n.startswith("torso_")) for n in sk.POSE_NAMES])


def pose_prior(poses: np.ndarray) -> np.ndarray:
    """(N,) weak prior ``sum ((q - q0) / range)^2`` of poses (N, P) (module docstring)."""
    lim = sk.pose_limits()
    z = (np.asarray(poses)[:, : sk.N_POSE] - neutral_pose()) / (lim[:, 1] - lim[:, 0])
    return np.sum(np.where(prior_mask(), z * z, 0.0), axis=1)


def edge_distance_map(frame: np.ndarray, camera, scaled_camera, observed_mask: np.ndarray) -> np.ndarray:
    """(H, W) float32 distance (working-image pixels, clipped) to the frame's edges near the subject.

    frame : (H0, W0, 3) uint8 BGR full-resolution (distorted) frame; camera : its Camera;
    scaled_camera : the working-resolution camera; observed_mask : (H, W) bool working-image mask.
    """
    img = camera.undistort_image(frame) if camera.has_distortion else frame
    w, h = scaled_camera.size_wh
    if img.shape[:2] != (h, w):
        img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
    med = float(np.median(gray[observed_mask])) if observed_mask.any() else float(np.median(gray))
    edges = cv2.Canny(cv2.GaussianBlur(gray, (3, 3), 0), 0.5 * max(med, 20), 1.2 * max(med, 40)) > 0
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * EDGE_BAND_PX + 1,) * 2)
    band = cv2.dilate(observed_mask.astype(np.uint8), k) > 0
    band &= ~(cv2.erode(observed_mask.astype(np.uint8), k) > 0)
    edges &= band
    # the silhouette's own outline is an edge too (masks are the most reliable edges we have)
    edges |= observed_mask & ~(cv2.erode(observed_mask.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0)
    if not edges.any():
        return np.full((h, w), EDGE_CLIP_PX, np.float32)
    d = distance_transform(np.where(edges, 0, 255).astype(np.uint8), 3)
    return np.minimum(d, EDGE_CLIP_PX).astype(np.float32)


def outline(mask: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels of ``mask`` with a 4-neighbour outside it."""
    m = mask.astype(np.uint8)
    return mask & ~(cv2.erode(m, np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8)) > 0)


class TrackCost:
    """Batch cost of cylinder-body states against one frame (module docstring).

    Parameters
    ----------
    body : CylinderBody
    cameras : list of Camera, full resolution.
    scale : float, working image scale (e.g. 0.25 for 640x480 cameras -> 160x120); or one per camera.
    a : float, eq. 5 weight of the model-outside-silhouette term.
    edge_weight, penetration_weight, prior_weight : float
    backend : renderer backend ('auto', 'gl', 'cpu').
    undistort : bool, undistort observed masks and frames with the cameras' lens model.

    Call :meth:`set_frame` before :meth:`costs`; :meth:`release` at the end.
    """

    def __init__(self, body: CylinderBody, cameras, scale: float = 0.25, a: float = DEFAULT_A,
                 edge_weight: float = EDGE_WEIGHT, penetration_weight: float = PENETRATION_WEIGHT,
                 prior_weight: float = PRIOR_WEIGHT, backend: str = "auto", undistort: bool = True):
        self.body = body
        self.cameras = list(cameras)
        self.scales = camera_scales(scale, len(self.cameras))  # per camera
        self.a = float(a)
        self.edge_weight = float(edge_weight)
        self.penetration_weight = float(penetration_weight)
        self.prior_weight = float(prior_weight)
        self.undistort = undistort
        self.renderer = SilhouetteRenderer(self.cameras, body.faces, scale=self.scales, backend=backend)
        self.pairs, self.d0 = penetration_pairs(body)
        self.observed = None
        self.frame_inputs = None  # (masks, frames) of set_frame, for searches in other processes
        self.edges = None
        self.ref = 1.0
        self.evaluations = 0

    def set_body(self, body: CylinderBody) -> None:
        """Use another body of the same mesh topology (e.g. scaled to the subject)."""
        if body.faces.shape != self.body.faces.shape:
            raise ValueError("the new body must have the same mesh topology")
        self.body = body
        self.pairs, self.d0 = penetration_pairs(body)

    @property
    def views(self) -> list:
        return [] if self.observed is None else list(self.observed.views)

    def set_frame(self, masks, frames=None) -> None:
        """Masks (C entries, (H, W) bool or None) and optional BGR frames (C entries or None) of a frame."""
        self.frame_inputs = (masks, frames)
        self.observed = ObservedSilhouettes(masks, self.cameras, self.scales, self.undistort,
                                            hypothesis_mask=HYPOTHESIS_MASK)
        obs = self.observed
        fracs = [obs.counts[i] / (obs.cameras[i].width * obs.cameras[i].height) / obs.diagonals[i] for i in obs.views]
        self.ref = max(float(np.mean(fracs)), 1e-12)
        self.edges = None
        if frames is not None and self.edge_weight > 0:
            self.edges = {}
            for i in obs.views:
                if frames[i] is not None:
                    self.edges[i] = edge_distance_map(frames[i], self.cameras[i], obs.cameras[i], obs.masks[i])

    def render(self, states):
        """Silhouettes of states (N, D) in the active views: list of N lists of (H, W) bool."""
        v = self.body.vertices(np.atleast_2d(states))
        return self.renderer.render_batch(v, views=self.views)

    def terms(self, states):
        """(sil / ref, edge, pen, prior) arrays (N,) each."""
        if self.observed is None:
            raise RuntimeError("call set_frame() first")
        states = np.atleast_2d(states)
        masks = self.render(states)
        sil = np.array([self.observed.cost(m, self.a) for m in masks]) / self.ref
        edge = np.zeros(len(states))
        if self.edges:
            for n, m in enumerate(masks):
                vals = []
                for k, i in enumerate(self.views):
                    if i in self.edges:
                        o = outline(m[k])
                        vals.append(float(self.edges[i][o].mean()) if o.any() else EDGE_CLIP_PX)
                edge[n] = np.mean(vals)
        pen = penetration(self.body.segments(states), self.pairs, self.d0)
        self.evaluations += len(states)
        return sil, edge, pen, pose_prior(states)

    def costs(self, states) -> np.ndarray:
        """(N,) total cost of states (N, D)."""
        sil, edge, pen, prior = self.terms(states)
        # rounded: numpy's SIMD sums in the silhouette cost can differ in the last bits from run to
        # run (buffer alignment); rounding keeps the search reproducible for a seed
        total = sil + self.edge_weight * edge + self.penetration_weight * pen + self.prior_weight * prior
        return np.round(total, COST_DECIMALS)

    def precision_recall(self, state) -> dict:
        """Silhouette precision / recall of one state at the working scale (see ObservedSilhouettes)."""
        return self.observed.precision_recall(self.render(state)[0])

    def release(self) -> None:
        self.renderer.release()
