"""The cylinder-body tracker: annealed particle filter over frames, automatic initialization.

Per frame (after :func:`usable_views` has dropped missing or empty masks):

1. carve the visual hull of the masks (:mod:`scapecap.track.visual_hull`);
2. without a previous state (first frame, after a skipped frame, or on a lost track):
   *initialize* -- scale the cylinder body to the hull's height (first time only; after the
   search below, scale and radius factor are refined on a small grid by the cost), put the pelvis
   above the hull centroid, search the heading over ``headings`` orientations (plus the hull's
   thin-axis pair) in the neutral pose (arms hanging), then a broad annealed search of the root and torso
   (limbs at rest) from the best heading and the three at right angles to it, then of all angles
   from the best two of those, then a search from the winner's front/back twin
   (:func:`mirror_state`) and from the winner turned by each of ``heading_probes`` (on 3
   synthesized walks -- 1280x720, the bench's, the example's -- the probes lowered the first
   frame's cost from 0.317 / 0.403 / 0.340 to 0.294 / 0.301 / 0.294 and cut the first one's
   heading error from 0.33 rad to 0.13, for 4-8 s more per initialization; the fit from those
   tracks: 7.6 / 8.0 / 6.7 mm surface distance against 8.9 / 8.8 / 6.7 mm, 2 seeds). Then, on a
   random stream of its own (``init_limb_swaps``), :meth:`Tracker.swap_limbs` from the better
   broad search, and where that beats the winner, its twin and probes too; the lowest cost wins
   (on a synthesized walk, ``synth --seed 41``, tracker seed 0, the broad search near the right
   heading ended at cost 0.40 with the stride reversed, the twin search from there drifted 1.4
   rad to a body turned sideways at 0.36, and the track kept it: 1.51 rad off, fit 45.1 mm
   surface distance; with the swaps the track is 0.08 rad off, fit 10.9 mm. The branch leaves
   the other draws alone, so where the old search was right nothing changes: the bench's and
   the example's walks track and fit to the same numbers. It costs a local search a restart,
   and the twin and probes more where it wins: 63,347 evaluations an initialization on the
   bench's walk, 79,577 on that one, against 55,232 without). Also, on a stream of its own
   (``init_extremities``), :meth:`Tracker.reach_extremities`: the neutral pose
   with each limb bent towards the hull's extremities (:mod:`scapecap.track.extremities`), and a
   search from the best of those; the lower cost wins (on the first frame of a take of distinct
   poses, a running stride with the arms out, the joints came 0.08 m from the truth's against
   0.37 m, at the cost weights then, :data:`scapecap.track.cost.PRIOR_WEIGHT`). The restarts
   and the branch are independent: with ``track-cylinders --jobs`` they run side by side in
   worker processes (:mod:`scapecap.track.parallel`), to the same result;
3. otherwise *track* -- predict the state from the previous one (translation moved by the hull
   centroid's motion) and run one annealed search (``layers`` layers of ``particles``, partitioned
   into root/torso, each leg, arms and head, then all; the first particle set also holds
   :func:`limb_hypotheses`: each limb reset or mirrored, arms or legs swapped). Where the track
   is not lost (step 4), ``track_extremities``: the tracked state and the neutral pose bent
   towards this frame's extremities are scored, and a search runs from the best of them where it
   costs less than the tracked state, or where that costs more than ``extremity_floor`` (a pose
   the frame before cannot lead to); the lower cost wins;
4. *lost track*: when the cost jumps above ``jump_factor`` times the median of the last costs
   (from the second frame on: the first frame's cost is the first reference) and above
   ``lost_floor`` (about a third of a pixel of misfit, what a well-tracked walk costs: fits that
   good are never lost), or the pelvis strays more than ``hull_distance_m`` from the hull
   centroid, re-initialize from the hull and keep whichever of the two estimates costs less.
   On a take of distinct poses (``synth --motion poses``) the tracked frames cost 1.7-2.3 times
   the first and were not caught by the older test (3 times the median, from the third frame).
   With this test and the heading probes, its 4 frames cost 0.36 / 0.33 / 0.44 / 0.39 (3
   re-initialized) against 0.42 / 0.97 / 0.89 / 0.71, the heading was right in 3 of them (0
   before), and the fit's surface distance fell from 19.0 to 10.7 mm (2 seeds). Walking takes
   change by less than 1.15 times from frame to frame.

State: pose (35 angles, :mod:`scapecap.body.skeleton`) + T (3); the root's heading
(``root_twist``) is searched without bounds and wrapped to [-pi, pi) in the result. A few angles
that do not change a cylinder silhouette (``model.FROZEN_DOFS``) keep their starting values.
Randomness: frame ``k`` uses ``np.random.default_rng([seed, k])``, so a run resumed at frame k
gives the same numbers as an uninterrupted one.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np

from scapecap.body import skeleton as sk
from scapecap.fit.anneal import AnnealedSearch
from scapecap.geometry.camera import camera_scales, width_scales
from scapecap.geometry.rotations import wrap_angle  # noqa: F401  (re-exported for callers)
from scapecap.track.cost import PENETRATION_WEIGHT, PRIOR_WEIGHT, TrackCost, neutral_pose
from scapecap.track.extremities import extremity_hypotheses, hull_extremities
from scapecap.track.model import FROZEN_DOFS, N_POSE, STATE_DIM, CylinderBody
from scapecap.track.visual_hull import carve, heading_candidates

ROOT_TWIST = sk.pose_index("root_twist")
ROOT_DOFS = [sk.pose_index(n) for n in ("root_flex", "root_lat", "root_twist")]
TORSO_DOFS = [sk.pose_index(n) for n in ("torso_flex", "torso_lat", "torso_twist")]
TRANSLATION_DOFS = [N_POSE, N_POSE + 1, N_POSE + 2]
LEG_DOFS = [i for i, n in enumerate(sk.POSE_NAMES) if n.split("_")[1] in ("hip", "knee", "ankle")]
ARM_HEAD_DOFS = [i for i, n in enumerate(sk.POSE_NAMES) if n.split("_")[1] in ("shoulder", "elbow", "wrist")
                 or n.startswith("head_")]
#: DOFs of each limb, for the limb-reset hypotheses of a tracked frame.
LIMBS = {f"{side}_{kind}": sk.limb_dofs(side, kind) for side in ("l", "r") for kind in ("arm", "leg")}
#: Pose of a limb in the limb-reset hypotheses: the prior's neutral pose (arms hanging).
LIMB_NEUTRAL = neutral_pose()
#: The kinds of an initialization's independent searches (:meth:`Tracker.initial_search`).
INIT_RESTART = "restart"
INIT_EXTREMITIES = "extremities"


def limb_hypotheses(state: np.ndarray) -> np.ndarray:
    """(K, D) variants of a state that may get a stuck limb out of a wrong minimum.

    Each limb set to neutral; each limb copied from its mirror limb (same angles = mirror pose);
    the two arms swapped; the two legs swapped.
    """
    out = []
    for name, dofs in LIMBS.items():
        v = state.copy()
        v[dofs] = LIMB_NEUTRAL[dofs]
        out.append(v)
        other = LIMBS[("r" if name[0] == "l" else "l") + name[1:]]
        v = state.copy()
        v[dofs] = state[other]
        out.append(v)
    for kind in ("arm", "leg"):
        v = state.copy()
        v[LIMBS[f"l_{kind}"]], v[LIMBS[f"r_{kind}"]] = state[LIMBS[f"r_{kind}"]], state[LIMBS[f"l_{kind}"]]
        out.append(v)
    return np.array(out)


def mirror_state(state: np.ndarray) -> np.ndarray:
    """The front/back twin of a state (:func:`scapecap.body.skeleton.front_back_twin` of its pose;
    T kept): the tracker's candidate for a body facing the other way."""
    v = np.array(state, dtype=np.float64)
    v[..., :N_POSE] = sk.front_back_twin(v[..., :N_POSE])
    return v


#: Partitioned search (Deutscher & Reid): DOF groups searched in turn, and their shares of the layers.
STAGES = ((ROOT_DOFS + TORSO_DOFS + TRANSLATION_DOFS, 0.25),
          ([i for i in LEG_DOFS if sk.POSE_NAMES[i].startswith("l_")], 0.15),
          ([i for i in LEG_DOFS if sk.POSE_NAMES[i].startswith("r_")], 0.15),
          (ARM_HEAD_DOFS, 0.2), (None, 0.25))
#: Relative body scales and radius factors tried after the first initialization.
SIZE_GRID = (0.94, 0.96, 0.98, 1.0, 1.02, 1.04)
WIDTH_GRID = (0.8, 0.85, 0.9, 0.95, 1.0, 1.05)
#: Working image width the automatic scale aims for, pixels.
WORK_WIDTH_PX = 160
#: A mask whose foreground covers more than this fraction of its image border is "partly outside".
BORDER_FRACTION = 0.02


@dataclass(frozen=True)
class TrackSettings:
    """Tracker settings (defaults tuned for 3-4 views of 640x480).

    particles, layers : the per-frame annealed search.
    init_particles, init_layers : the broad search of an initialization; init_restarts : how many
        independent initializations are run (the lowest cost wins). 3: on a synthesized walk
        (``synth --seed 41``) 2 restarts put the heading 1.49 rad off at seed 0 (first-frame
        cost 0.416, right at seeds 1 and 2: 0.33-0.36), and the fit from that track missed the
        body (39 mm surface distance); a third restart found it (0.338, 0.19 rad off). Each
        restart draws from a stream of its own (:meth:`Tracker.initialize`), so the first two
        are those of 2 restarts; they run side by side with ``track-cylinders --jobs``
        (:mod:`scapecap.track.parallel`).
    noise : diffusion sigma at layer 0 as a fraction of each angle's range (capped at ``max_sigma``).
    init_noise : the same for initializations.
    translation_sigma_m : diffusion sigma of T at layer 0 (frame to frame), meters.
    decay : factor on the sigmas from layer to layer. survival : target ESS / N per layer.
    scale : working image scale (None: each camera scaled to ``WORK_WIDTH_PX`` wide, or kept
        when narrower).
    headings : orientations tried by the heading search.
    heading_probes : heading offsets (radians) searched from the initialization's winner.
    init_limb_swaps : the initialization's limb-swap branch (module docstring, step 2).
    init_extremities, track_extremities : the extremity searches of an initialization (step 2)
        and of a tracked frame (step 3); extremity_floor : a tracked frame that costs more runs
        the search whatever its hypotheses cost (1.5 x ``lost_floor``: at ``lost_floor`` itself
        it ran in 3 of 4 frames of a 1280x720 walk, 12,000 evaluations each, and its states won,
        yet the joints came out no closer to the truth's: 0.044 m against 0.040 at 1.5 x).
    jump_factor, lost_floor, hull_distance_m, history : lost-track test (module docstring).
    scale_to_subject : scale the cylinder body to the hull height at the first initialization.
    edge_weight, penetration_weight, prior_weight : see :mod:`scapecap.track.cost`.
    """

    particles: int = 150
    layers: int = 8
    init_particles: int = 300
    init_layers: int = 12
    init_restarts: int = 3
    noise: float = 0.06
    init_noise: float = 0.2
    max_sigma: float = 0.3
    translation_sigma_m: float = 0.04
    decay: float = 0.75
    survival: float = 0.5
    scale: float | None = None
    headings: int = 12
    heading_probes: tuple = (-0.3, 0.3)
    init_limb_swaps: bool = True
    init_extremities: bool = True
    track_extremities: bool = True
    jump_factor: float = 1.5
    lost_floor: float = 0.3
    extremity_floor: float = 0.45
    hull_distance_m: float = 0.3
    history: int = 10
    scale_to_subject: bool = True
    edge_weight: float = 0.2
    penetration_weight: float = PENETRATION_WEIGHT
    prior_weight: float = PRIOR_WEIGHT

    @property
    def initial_searches(self) -> int:
        """The independent searches of an initialization: the restarts and the extremity branch
        (what :class:`scapecap.track.parallel.InitPool` can run side by side)."""
        return max(1, self.init_restarts) + (1 if self.init_extremities else 0)

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass
class FrameResult:
    """Tracking result of one frame (``state`` None when the frame was skipped)."""

    frame: str
    state: np.ndarray | None
    cost: float = float("nan")
    precision: float = float("nan")
    recall: float = float("nan")
    views: list = field(default_factory=list)
    initialized: bool = False
    reinitialized: bool = False
    lost: bool = False
    hull_centroid: list | None = None
    hull_height: float | None = None
    evaluations: int = 0
    seconds: float = 0.0
    warnings: list = field(default_factory=list)


def usable_views(frame: str, camera_names, masks):
    """Drop missing and empty masks; flag subjects partly outside a view.

    Returns
    -------
    masks : list of (H, W) bool or None (None where a view cannot be used)
    warnings : list of str, one line each, naming frame and camera
    """
    out, warnings = [], []
    for name, m in zip(camera_names, masks):
        if m is None:
            warnings.append(f"frame {frame}: camera {name}: mask missing; going on without this view")
            out.append(None)
            continue
        m = np.asarray(m, dtype=bool)
        if not m.any():
            warnings.append(f"frame {frame}: camera {name}: empty mask (no subject in view); going on without this view")
            out.append(None)
            continue
        border = np.concatenate([m[0], m[-1], m[:, 0], m[:, -1]])
        if border.mean() > BORDER_FRACTION:
            warnings.append(f"frame {frame}: camera {name}: the subject is partly outside the view "
                            f"(mask touches the image border); using the visible part")
        out.append(m)
    return out, warnings





class Tracker:
    """Tracks the cylinder body through frames of one take.

    Parameters
    ----------
    cameras : list of Camera (full resolution).
    settings : TrackSettings
    body : CylinderBody, optional (default :meth:`CylinderBody.default`).
    backend : renderer backend.
    """

    def __init__(self, cameras, settings: TrackSettings = TrackSettings(), body: CylinderBody | None = None,
                 backend: str = "auto", undistort: bool = True):
        self.cameras = list(cameras)
        self.settings = settings
        self.base_body = body if body is not None else CylinderBody.default()
        self.body = self.base_body
        self.body_scale = 1.0
        self.body_width = 1.0
        self.backend, self.undistort = backend, undistort
        #: Where an initialization's searches run side by side (:class:`scapecap.track.parallel.InitPool`);
        #: None: one after the other in this process.
        self.init_pool = None
        #: Called with a line before a long step (an initialization), e.g. for a progress bar; or None.
        self.on_status = None
        scale = settings.scale
        if scale is None:  # each camera on its own: a mixed rig's small cameras are not scaled twice
            scale = width_scales(self.cameras, WORK_WIDTH_PX)
        self.work_scale = camera_scales(scale, len(self.cameras))
        self.cost = TrackCost(self.body, self.cameras, scale=self.work_scale, edge_weight=settings.edge_weight,
                              penetration_weight=settings.penetration_weight, prior_weight=settings.prior_weight,
                              backend=backend, undistort=undistort)
        lo, hi = self.body.state_bounds()
        lo[ROOT_TWIST], hi[ROOT_TWIST] = -np.inf, np.inf
        self.lower, self.upper = lo, hi
        rng_ = np.where(np.isfinite(hi - lo), hi - lo, 2 * np.pi)
        self.angle_range = rng_[:N_POSE]
        self.frozen = np.array([n in FROZEN_DOFS for n in sk.POSE_NAMES] + [False] * 3)
        # carried state
        self.sized = False
        self.state = None
        self.hull_centroid = None
        self.recent_costs: list = []

    # ------------------------------------------------------------------ sigmas and searches
    def sigmas(self, frac: float, translation_m: float, dofs=None, cap: float | None = None) -> np.ndarray:
        """(D,) layer-0 sigma per DOF (angles: ``frac`` of the range, at most ``cap``, default
        ``settings.max_sigma``); DOFs not in ``dofs`` (indices) and frozen DOFs get 0."""
        s = np.zeros(STATE_DIM)
        s[:N_POSE] = np.clip(frac * self.angle_range, 0.01, self.settings.max_sigma if cap is None else cap)
        s[N_POSE:] = translation_m
        s[N_POSE + 2] = 0.5 * translation_m
        s[self.frozen] = 0.0
        if dofs is not None:
            keep = np.zeros(STATE_DIM, bool)
            keep[dofs] = True
            s[~keep] = 0.0
        return s

    def _search(self, sigma, particles, layers):
        return AnnealedSearch(self.lower, self.upper, scale=np.ones(STATE_DIM), particles=particles, layers=layers,
                              noise=sigma, decay=self.settings.decay, survival=self.settings.survival)

    def _run(self, start, sigma, particles, layers, rng, staged: bool = True, extra=None):
        """Annealed search from a state (D,); partitioned into ``STAGES`` when ``staged``.

        ``extra`` (K, D): further start hypotheses put into the first particle set.

        Returns (best state, its cost, evaluations).
        """
        if not staged:
            plan = [(sigma, layers)]
        else:
            plan = []
            for dofs, share in STAGES:
                sg = sigma.copy()
                if dofs is not None:
                    keep = np.zeros(STATE_DIM, bool)
                    keep[dofs] = True
                    sg[~keep] = 0.0
                    sg[TRANSLATION_DOFS] *= 0.5 if dofs is not STAGES[0][0] else 1.0
                else:
                    sg = 0.35 * sigma
                plan.append((sg, max(1, int(round(share * layers)))))
        start = np.asarray(start, dtype=np.float64)
        if start.ndim == 1 and extra is not None and len(extra):
            start_set = self._search(sigma, particles, 1).initial_particles(start, rng)
            k = min(len(extra), particles - 1)
            start_set[1:1 + k] = np.clip(extra[:k], self.lower, self.upper)
            start = start_set
        particles_set, costs = start, None
        best, best_cost, evals = None, np.inf, 0
        for sg, m in plan:
            if not np.any(sg > 0):
                continue
            res = self._search(sg, particles, m).run(self.cost.costs, particles_set, rng, start_costs=costs)
            evals += res.evaluations
            if res.best_cost < best_cost:
                best, best_cost = res.best.copy(), res.best_cost
            particles_set, costs = res.particles, res.costs
        best[ROOT_TWIST] = wrap_angle(best[ROOT_TWIST])
        return best, best_cost, evals

    # ------------------------------------------------------------------ initialization
    def set_body_scale(self, factor: float, width: float | None = None) -> None:
        """Scale the cylinder body to the subject: ``factor`` on everything, ``width`` on the radii."""
        self.body_scale = float(factor)
        if width is not None:
            self.body_width = float(width)
        body = self.base_body.scaled(factor) if factor != 1.0 else self.base_body
        self.body = body.widened(self.body_width) if self.body_width != 1.0 else body
        self.cost.set_body(self.body)

    def fit_body_size(self, state) -> float:
        """Choose body scale and width on a grid around the current ones (best cost of ``state``)."""
        base_s, base_w = self.body_scale, self.body_width
        best = (np.inf, base_s, base_w)
        for f in SIZE_GRID:
            for w in WIDTH_GRID:
                self.set_body_scale(base_s * f, w)
                c = float(self.cost.costs(state[None])[0])
                if c < best[0]:
                    best = (c, base_s * f, w)
        self.set_body_scale(best[1], best[2])
        return best[0]

    def _heading_fan(self, pose, T, hull, n: int) -> np.ndarray:
        """(n + 2, D) states of ``pose`` (P,) at ``T`` (3,) turned to ``n`` evenly spaced headings
        and to the hull's thin-axis pair (:func:`heading_candidates`)."""
        heads = np.concatenate([np.arange(n) * 2 * np.pi / n, heading_candidates(hull)])
        fan = np.tile(self.body.join(pose, T), (len(heads), 1))
        fan[:, ROOT_TWIST] = wrap_angle(heads)
        return fan

    def initialize(self, hull, rng, start_pose=None):
        """Broad search from the visual hull (module docstring, step 2): ``init_restarts``
        independent initializations and the extremity branch, each on a stream of its own
        (``rng.spawn``: the branch's is the first, restart k's the (k+1)-th, so the first two
        restarts are those of ``init_restarts=2`` and the restarts are the same with the branch
        off), side by side in :attr:`init_pool`'s processes where there is one, else one after
        the other: the same seed gives the same result either way. The lowest cost wins (the
        earlier search on a tie). Returns (state, cost, evaluations)."""
        s = self.settings
        fit_size = s.scale_to_subject and not self.sized and not hull.empty
        if fit_size:
            self.set_body_scale(float(np.clip(hull.height / self.base_body.height, 0.8, 1.25)))
        n = max(1, s.init_restarts)
        streams = rng.spawn(n + 1)
        tasks = [(INIT_RESTART, streams[1 + k], start_pose) for k in range(n)]
        if s.init_extremities:
            tasks.append((INIT_EXTREMITIES, streams[0], None))
        pool = self.init_pool if len(tasks) > 1 else None
        results = pool.run(self, hull, tasks) if pool is not None else [
            self.initial_search(kind, hull, r, pose) for kind, r, pose in tasks]
        best, evals = None, 0
        for st, cst, ev in results:
            evals += ev
            if st is not None and (best is None or cst < best[1]):
                best = (st, cst)
        if fit_size:
            self.sized = True
            cst = self.fit_body_size(best[0])
            evals += len(SIZE_GRID) * len(WIDTH_GRID)
            best = (best[0], cst)
        return best[0], best[1], evals

    def initial_search(self, kind: str, hull, rng, start_pose=None):
        """One of an initialization's independent searches on this frame (``set_frame`` done):
        :data:`INIT_RESTART` (:meth:`_initialize_once`) or :data:`INIT_EXTREMITIES`
        (:meth:`reach_extremities`). Returns (state or None, cost, evaluations)."""
        if kind == INIT_RESTART:
            return self._initialize_once(hull, rng, start_pose)
        if kind == INIT_EXTREMITIES:
            return self.reach_extremities(hull, rng)
        raise ValueError(f"unknown initialization search {kind!r}")

    def _initialize_once(self, hull, rng, start_pose=None):
        s = self.settings
        pose = neutral_pose() if start_pose is None else np.array(start_pose, dtype=np.float64)
        T = self.body.translation_for(hull.centroid[:2])
        evals = 0
        # heading search over orientations, rest pose
        cand = self._heading_fan(pose, T, hull, s.headings)
        c = self.cost.costs(cand)
        evals += len(cand)
        h0 = float(cand[int(np.argmin(c)), ROOT_TWIST])
        # root + torso for the best heading and the three at right angles, then everything
        coarse = self.sigmas(s.init_noise, 0.1, dofs=ROOT_DOFS + TORSO_DOFS + [N_POSE, N_POSE + 1, N_POSE + 2])
        coarse[ROOT_TWIST] = 0.4
        found = []
        for h in wrap_angle(h0 + np.arange(4) * np.pi / 2):
            start = self.body.join(pose, T)
            start[ROOT_TWIST] = h
            st, cst, ev = self._run(start, coarse, max(s.init_particles // 3, 20), max(s.init_layers // 2, 2), rng)
            found.append((cst, st))
            evals += ev
        found.sort(key=lambda x: x[0])
        full = self.sigmas(s.init_noise, 0.05)
        full[ROOT_TWIST] = 0.2
        best = None
        for k, (cst0, st) in enumerate(found[:2]):
            st2, cst, ev = self._run(st, full, s.init_particles, s.init_layers, rng)
            evals += ev
            if best is None or cst < best[1]:
                best = (st2, cst)
        broad = best
        best, ev = self._twin_and_probes(best, rng)
        evals += ev
        if s.init_limb_swaps:
            # a branch on its own random stream (rng.spawn leaves rng's draws as they were), so the
            # initialization with it can only cost less than without
            branch = rng.spawn(1)[0]
            st3, cst3, ev = self.swap_limbs(broad[0], broad[1], branch)
            evals += ev
            if cst3 < best[1]:
                best, ev = self._twin_and_probes((st3, cst3), branch)
                evals += ev
        return best[0], best[1], evals

    def reach_extremities(self, hull, rng, start=None, beat: float = np.inf):
        """A broad search from the hull's extremities (:mod:`scapecap.track.extremities`).

        The neutral pose at 8 headings and the hull's thin-axis pair (and ``start`` (D,), a
        tracked state, where given) have each limb bent towards the extremities by inverse
        kinematics, and the bent states are scored by the cost. Where the best of them costs less
        than ``beat``, a search (``init_particles`` x ``init_layers``, at twice the tracking noise)
        starts from it, the others in its first particle set, then the winner's twin and heading
        probes (:meth:`_twin_and_probes`). Returns (state, cost,
        evaluations); (None, inf, evaluations) where the hull has no extremity or no bent state
        beats ``beat``."""
        s = self.settings
        ext, _ = hull_extremities(hull.points, hull.voxel)
        if not len(ext):
            return None, np.inf, 0
        starts = self._heading_fan(neutral_pose(), self.body.translation_for(hull.centroid[:2]), hull, 8)
        if start is not None:
            starts = np.concatenate([np.asarray(start, dtype=np.float64)[None], starts])
        hyps = np.clip(extremity_hypotheses(self.body, starts, ext, self.lower, self.upper), self.lower, self.upper)
        costs = self.cost.costs(hyps)
        evals = len(hyps)
        order = np.argsort(costs, kind="stable")
        if not costs[order[0]] < beat:
            return None, np.inf, evals
        sigma = self.sigmas(2 * s.noise, 2 * s.translation_sigma_m)
        st, cst, ev = self._run(hyps[order[0]], sigma, s.init_particles, s.init_layers, rng, extra=hyps[order[1:]])
        (st, cst), ev2 = self._twin_and_probes((st, cst), rng)
        return st, cst, evals + ev + ev2

    def _twin_and_probes(self, best, rng):
        """The front/back twin of the winner ``(state, cost)``, limbs already placed, then the winner
        turned a little either way (heading probes: the silhouettes of a walk pin the heading only
        weakly). Returns ((state, cost), evaluations)."""
        s = self.settings
        local = self.sigmas(s.noise, s.translation_sigma_m)
        st2, cst, evals = self._run(mirror_state(best[0]), local, s.init_particles, s.layers, rng)
        if cst < best[1]:
            best = (st2, cst)
        for d in s.heading_probes:
            start = best[0].copy()
            start[ROOT_TWIST] += d
            st2, cst, ev = self._run(start, local, s.init_particles, s.layers, rng)
            evals += ev
            if cst < best[1]:
                best = (st2, cst)
        return best, evals

    def swap_limbs(self, state, cost, rng):
        """A local search (``init_particles`` x ``layers``) whose first particle set also holds
        :func:`limb_hypotheses` of ``state`` (the legs or arms swapped, each limb reset or
        mirrored): the way out of a stride the broad search found the wrong way round, which
        otherwise sends the initialization to a body turned to explain it. Returns (state, cost,
        evaluations); the state given is kept unless the search found a lower cost."""
        s = self.settings
        local = self.sigmas(s.noise, s.translation_sigma_m)
        st, cst, ev = self._run(state, local, s.init_particles, s.layers, rng, extra=limb_hypotheses(state))
        return (st, cst, ev) if cst < cost else (np.array(state, dtype=np.float64), float(cost), ev)

    def _say(self, line: str) -> None:
        if self.on_status is not None:
            self.on_status(line)

    # ------------------------------------------------------------------ per frame
    def step(self, frame: str, masks, frames, rng: np.random.Generator, init_state=None) -> FrameResult:
        """Track one frame (module docstring). ``init_state`` (D,) replaces the hull initialization."""
        t0 = time.perf_counter()
        s = self.settings
        names = [c.name for c in self.cameras]
        masks, warnings = usable_views(frame, names, masks)
        views = [n for n, m in zip(names, masks) if m is not None]
        if not views:
            warnings.append(f"frame {frame}: no usable view; frame skipped")
            self.state = None
            return FrameResult(frame, None, lost=True, warnings=warnings, seconds=time.perf_counter() - t0)
        if len(views) < len(names):
            warnings.append(f"frame {frame}: tracking with {len(views)} of {len(names)} views ({', '.join(views)})")
        if frames is not None:
            frames = [f if m is not None else None for f, m in zip(frames, masks)]
        self.cost.set_frame(masks, frames)
        hull = carve(self.cameras, masks, fine=0.03 if self.state is None else 0.04)
        if hull.empty:
            warnings.append(f"frame {frame}: the views' silhouettes do not intersect (visual hull empty)")
        # one view carves a cone, not a hull: no translation prediction or hull test from it
        hull_ok = not hull.empty and hull.views >= 2
        res = FrameResult(frame, None, views=views, warnings=warnings)
        evals = 0
        if init_state is not None:
            start = np.array(init_state, dtype=np.float64)
            if not np.all(np.isfinite(start[N_POSE:])):
                if hull.empty:
                    res.lost = True
                    res.warnings.append(f"frame {frame}: the start pose has no translation and the visual hull is "
                                        f"empty; frame skipped")
                    res.seconds = time.perf_counter() - t0
                    return res
                start[N_POSE:] = self.body.translation_for(hull.centroid[:2])
            st, cst, ev = self._run(start, self.sigmas(2 * s.noise, 2 * s.translation_sigma_m),
                                    s.particles, 2 * s.layers, rng)
            res.initialized = True
            evals += ev
        elif self.state is None:
            if hull.empty:
                res.lost = True
                res.warnings.append(f"frame {frame}: cannot initialize without a visual hull; frame skipped")
                res.seconds = time.perf_counter() - t0
                return res
            self._say(f"frame {frame}: initializing from the visual hull")
            st, cst, ev = self.initialize(hull, rng)
            res.initialized = True
            evals += ev
            st2, cst2, ev = self._run(st, self.sigmas(s.noise, s.translation_sigma_m), s.particles, s.layers, rng)
            evals += ev
            if cst2 < cst:
                st, cst = st2, cst2
        else:
            start = self.state.copy()
            if hull_ok and self.hull_centroid is not None:
                start[N_POSE:N_POSE + 2] += (hull.centroid - self.hull_centroid)[:2]
            st, cst, ev = self._run(start, self.sigmas(s.noise, s.translation_sigma_m), s.particles, s.layers, rng,
                                    extra=limb_hypotheses(start))
            evals += ev
            if self._lost(st, cst, hull if hull_ok else None) and not hull.empty:
                res.lost = True
                self._say(f"frame {frame}: lost track, initializing from the visual hull")
                st2, cst2, ev = self.initialize(hull, rng, start_pose=None)
                evals += ev
                res.reinitialized = True
                res.warnings.append(f"frame {frame}: lost track (cost {cst:.3g}); re-initialized from the visual hull")
                if cst2 < cst:
                    st, cst = st2, cst2
            elif s.track_extremities and hull_ok:
                beat = np.inf if cst > s.extremity_floor else cst
                st2, cst2, ev = self.reach_extremities(hull, rng.spawn(1)[0], start=st, beat=beat)
                evals += ev
                if cst2 < cst:
                    st, cst = st2, cst2
        self.state = st
        self.hull_centroid = hull.centroid if hull_ok else None
        if hull_ok:
            res.hull_centroid = [float(x) for x in hull.centroid]
            res.hull_height = hull.height
        self.recent_costs = (self.recent_costs + [cst])[-s.history:]
        res.state, res.cost, res.evaluations = st, float(cst), evals
        res.seconds = time.perf_counter() - t0
        return res

    def _lost(self, state, cost, hull) -> bool:
        s = self.settings
        if (self.recent_costs and cost > s.lost_floor
                and cost > s.jump_factor * float(np.median(self.recent_costs))):
            return True
        if hull is not None and not hull.empty:
            pelvis = self.body.forward(state)[1][0]
            if np.linalg.norm(pelvis[:2] - hull.centroid[:2]) > s.hull_distance_m:
                return True
        return False

    def resume(self, state, hull_centroid, recent_costs, body_scale: float, body_width: float = 1.0) -> None:
        """Carry the state of an earlier run (for resuming after an interruption)."""
        self.set_body_scale(body_scale, body_width)
        self.sized = True
        self.state = None if state is None else np.asarray(state, dtype=np.float64)
        self.hull_centroid = None if hull_centroid is None else np.asarray(hull_centroid, dtype=np.float64)
        self.recent_costs = list(recent_costs)[-self.settings.history:]

    def release(self) -> None:
        """Free the renderer and stop :attr:`init_pool`'s workers."""
        if self.init_pool is not None:
            self.init_pool.close()
        self.cost.release()


def track_frames(tracker: Tracker, frames, seed: int = 0, init_state=None, start_index: int = 0,
                 progress: Callable[[FrameResult], None] | None = None):
    """Track an iterable of ``(frame_name, masks, rgb_frames_or_None)``; yields FrameResult.

    Frame ``k`` (counting from ``start_index``) uses ``np.random.default_rng([seed, k])``;
    ``init_state`` (D,) starts the first frame instead of the hull initialization.
    """
    for k, (name, masks, rgb) in enumerate(frames, start=start_index):
        rng = np.random.default_rng([seed, k])
        r = tracker.step(name, masks, rgb, rng, init_state=init_state if k == start_index else None)
        if progress is not None:
            progress(r)
        yield r
