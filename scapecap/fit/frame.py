"""Fit the SCAPE model to one frame's silhouettes: s = (beta, joint angles, T) (paper section 4).

The state vector is ``s = concat(beta (B,), pose (P,), T (3,))`` (:class:`BodySpace`). The
search (:func:`scapecap.fit.search.importance_search`) starts from a Gaussian at the tracked
pose and the mean shape (beta = 0), and runs in partitions (:func:`default_stages`):

0. a grid over the shape space's height and volume directions (tracked pose), coarse level;
1. ``torso``: T, root and torso/head angles at the grid's shape, on the low-resolution mesh and
   image (level 0: the decimated mesh, images at ``coarse_scale``); its first third runs from
   the tracked pose and, apart, from its front/back twin (:func:`twin_state`), and the better
   start goes on;
2. ``limbs0``: the arm and leg angles, level 0;
3. ``shape+torso``: beta, T, root and torso/head angles, level 0;
4. ``limbs``: the limbs again, narrower (or each limb apart: ``limb_partitions``); then the
   limb-chain scans (:func:`chain_scans`: each elbow and knee bent over a wide range, the
   shoulder or hip following; then longer and shorter upper arms and thighs with the hands and
   feet kept in place);
5. ``all``: everything, level 0, narrower;
6. ``fine``: everything at level 1 (the decimated mesh, full-resolution images), narrow;
7. the deterministic pattern search (:mod:`scapecap.fit.refine`) at level 1 (coordinate moves
   plus "pelvis alone" moves, :func:`compensated_directions`), which goes on only while it
   lowers the cost faster per evaluation than the last stochastic stage did; then the
   full-resolution mesh (level 2) scores the result (optionally after a short pattern search
   there, ``full_refine``).

(``pose_first=False`` gives the older order: ``shape+torso``, ``limbs``, ``all``, ``fine``.)
That is one round (:func:`fit_round`); :func:`fit_frame` runs ``rounds`` of them, each from the
best pose so far, keeps the lowest full-resolution cost, moves that state by Levenberg-Marquardt
steps on the distances between the model's and the image's silhouette contours
(:func:`contour_refine_state`, :mod:`scapecap.fit.contour`: the step that finds the narrow valleys
of shape and pose together, which on the synthesized walks halved the cost), and last polishes
it with CMA-ES at level 1 (:func:`scapecap.fit.refine.cma_search`, ``FitConfig.polish``; the contour
steps and the polish at level 2 with ``FitConfig.finish_level``), kept if the full-resolution
cost goes down; its shape coordinates bring the pose along so that the joints
stay where they are (:func:`compensated_shape_basis`). The polish is there because the rounds
end in kinks, not in minima: on two synthesized walks (8 frames) the true state (true pose, the
truth's shape coefficients) cost 0.55-0.82 of the fitted one, and along the straight line from
the fit to the truth the cost falls from the first step on (1 % per 1 % of the way, in the frame
looked at), yet from the fit the pattern search stops after 2 % (474 evaluations): its
coordinate moves go uphill. In that frame CMA-ES, which learns the joint moves of shape and
pose, gained 7.5 % in 372 evaluations and 15 % in 744.
The low-resolution model's shape coefficients are mapped from the full model's
(:func:`lowres_beta_map`), since the two shape spaces are learned apart.
The full mesh costs about 8x the decimated one to render on a CPU (triangle-bound), so the
full budget at the full mesh would take several times the 10 s per frame target.

The prior p(s) is the box of the joint limits and a Gaussian N(0, beta_std^2) on beta.

The model object needs (``scapecap.body.model.ScapeModel``): ``n_betas``, ``beta_std``,
``n_dof``, ``dof_names``, ``pose_limits (P, 2)``, ``faces``, ``meshes(betas, poses, Ts)``,
``mesh``, ``joints``, ``joint_names`` and optionally ``lowres`` (the same for a decimated mesh).
The likelihood objects need ``costs(VB (N, V, 3)) -> (N,)`` and ``precision_recall(V) -> dict``
(``scapecap.render.cost.Likelihood``).
"""

from __future__ import annotations

import functools
import time
import weakref
from dataclasses import dataclass, field, replace
from typing import Callable, Sequence

import numpy as np

from scapecap.body.skeleton import JOINT_NAMES  # the named joints of the file formats (DESIGN.md)
from scapecap.fit.refine import cma_search, pattern_search
from scapecap.fit.search import Stage, importance_search
from scapecap.geometry.camera import width_scales

FORMAT_VERSION = 1

#: ``--full-finish``'s polish (a fraction of the evaluations, :class:`FitConfig` ``finish_level``):
#: an evaluation there costs about 3x one on the decimated mesh, and 0.3 at the full level measured
#: as good an arm span as 0.8 in less time.
FULL_FINISH_POLISH = 0.3


_GROUP_WORDS = (
    ("arms", ("shoulder", "elbow", "wrist", "arm", "hand", "clavicle")),
    ("legs", ("hip", "knee", "ankle", "leg", "foot")),
    ("root", ("root", "global")),
)


def dof_group(name: str) -> str:
    """Partition of a pose DOF by its name: 'root', 'torso' (spine, neck, head), 'arms', 'legs'."""
    n = name.lower()
    for group, words in _GROUP_WORDS:
        if any(w in n for w in words):
            return group
    return "torso"


@dataclass(frozen=True)
class BodySpace:
    """Layout of the state vector ``s = (beta, pose, T)`` of one model.

    n_betas, n_dof : int. beta_std : (B,) prior std. lower, upper : (D,) box of s (joint limits;
    beta within +-6 std; T unbounded). groups : (D,) str, the partition of each dimension
    ('shape', 'root', 'torso', 'arms', 'legs', 'T'). names : (D,) str.
    """

    n_betas: int
    n_dof: int
    beta_std: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    groups: tuple
    names: tuple

    @property
    def dim(self) -> int:
        return self.n_betas + self.n_dof + 3

    def split(self, x: np.ndarray):
        """(..., D) -> beta (..., B), pose (..., P), T (..., 3)."""
        x = np.asarray(x, dtype=np.float64)
        b, p = self.n_betas, self.n_dof
        return x[..., :b], x[..., b:b + p], x[..., b + p:]

    def join(self, beta, pose, translation) -> np.ndarray:
        return np.concatenate([np.asarray(beta, float).ravel(), np.asarray(pose, float).ravel(),
                               np.asarray(translation, float).ravel()])

    def mask(self, *groups) -> np.ndarray:
        """(D,) bool, the dimensions in any of ``groups``."""
        return np.isin(np.asarray(self.groups), groups)

    def free(self, fixed_shape: bool) -> np.ndarray:
        """(D,) bool, the dimensions a local search may move: all, or all but the shape when it is
        fixed (``--shared-shape``)."""
        return ~self.mask("shape") if fixed_shape else np.ones(self.dim, bool)


def body_space(model, beta_bound: float = 6.0) -> BodySpace:
    """The :class:`BodySpace` of a model (see the module docstring for what it needs)."""
    nb, nd = int(model.n_betas), int(model.n_dof)
    std = np.asarray(model.beta_std, dtype=np.float64).reshape(nb)
    lim = np.asarray(model.pose_limits, dtype=np.float64).reshape(nd, 2)
    names = list(getattr(model, "dof_names", None) or [f"dof{i}" for i in range(nd)])
    lower = np.concatenate([-beta_bound * std, lim[:, 0], np.full(3, -np.inf)])
    upper = np.concatenate([beta_bound * std, lim[:, 1], np.full(3, np.inf)])
    groups = ("shape",) * nb + tuple(dof_group(n) for n in names) + ("T",) * 3
    all_names = tuple(f"beta{i}" for i in range(nb)) + tuple(names) + ("tx", "ty", "tz")
    return BodySpace(nb, nd, std, lower, upper, groups, all_names)


@dataclass(frozen=True)
class FitConfig:
    """Settings of one frame's fit (every field has a command-line option or a sane default).

    The measurements quoted below were made with the embedded model of their time, which had
    15 shape components; the 25-component model that replaced it is measured in
    ``scapecap/body/README.md`` (the same settings: surface distance 3.15 -> 2.26 mm on 5 walks).

    evaluations : likelihood evaluations of one search round (the paper's single search: about
        1,500). A frame spends ``rounds`` x this plus the polish's ``polish`` x this.
    particles : N, samples per importance-sampling iteration (20: on a synthesized take, 20
        gave 1.5 mm lower surface distance and 1.5 % better precision and recall than 40 at
        1,500 evaluations: more iterations beat wider ones at this budget).
    refine : run the deterministic refinement after the search.
    refine_fraction : share of the budget for the refinement.
    fine_fraction : share of the budget for the full-resolution stochastic stage.
    coarse_scale : image scale of the coarse level relative to the medium one (the
        low-resolution mesh is used there too).
    max_width : widest image of the search levels (coarse and medium), pixels: each wider camera
        is scaled down to it (:func:`search_scale`); the fine level, which scores each round's
        result, stays at full resolution. 640x480 and 800x600 takes are searched at full
        resolution. On a synthesized 4-view 1280x720 take (3 frames, --jobs 2) the fit took 47 s
        at 800 px against 74 s at full resolution, with about the same surface distance (16.9
        and 17.9 mm).
    survival : effective-sample-size fraction for the annealing temperature.
    std_shape : first importance std of beta, in prior stds. std_root, std_torso, std_limbs :
        of the angles, radians. std_translation : meters.
    a : weight of the model-outside-silhouette term of eq. 5 (None: the likelihood's default,
        0.75 as the paper, for loose clothing). 0.5 by default: with tight silhouettes (mask IoU
        0.99 on the synthesized takes) it measured 2-3 % better recall and 1 mm lower surface
        distance than 0.75, which shrinks the body into the silhouette.
    shape_grid, shape_grid_extent : before the search, a shape_grid x shape_grid grid over the
        height and volume directions of the shape space (+- extent stds, tracked pose), at the
        coarse level (0 or 1: off).
    refine_min_rate : the refinement stops when a sweep gains less per evaluation than this
        fraction of the last stochastic stage's gain per evaluation.
    full_refine : evaluations of a last pattern search with the full-resolution mesh (0: off;
        the result is always scored at full resolution).
    compensated_moves : the refinement also tries turning the pelvis alone
        (:func:`compensated_directions`).
    pose_first : search the pose before the shape: ``torso`` (root, torso, T) and ``limbs0`` at
        the grid's shape, then ``shape+torso`` (default_stages). Otherwise the shape goes first
        and fits itself to the tracker's limb errors (short arms for too-straight elbows): on 3
        synthesized takes x 3 seeds, pose first cut the arm span error (mean over the takes) from
        -78 to -61 mm and the height error from -39 to -25 mm.
    twin : also try the front/back twin of the tracked pose (:func:`twin_state`): the first
        ``twin_stages`` stages run a third of their iterations from each start, the better start
        goes on (2 stages measured worse than 1 on the ``poses`` take: 23.2 vs 21.1 mm surface).
        ``twin_limbs``: in the first round (with ``scan_arms``), each probe's result gets the limb
        grid (:func:`arm_scan`, :func:`limb_grids`) before the two are compared, since a track
        turned round has its limbs on the wrong sides too and the twin only wins once they are
        put right. On three pose takes with poor tracks
        (cylinder precision / recall 65-87 %, seed 0) the mean surface distance went from 14.3 /
        10.1 / 53.5 to 12.6 / 9.9 / 25.4 mm (joint error 71 / 49 / 274 to 61 / 52 / 190 mm); on
        three walks 2.78 / 2.86 / 3.38 to 2.78 / 2.84 / 3.26 mm, for 1-2 s more a take of 4 frames.
    scans, scan_width, scan_points : sweeps of :func:`chain_scans` (0: off) before the stage
        named ``scan_before``: each elbow and knee bent to ``scan_points`` values over
        ``+- scan_width`` rad with the shoulder or hip following; their evaluations come out of
        that stage. ``scan_lengths`` adds the limb-length moves (:func:`length_candidates`:
        longer or shorter upper arms and thighs, the hands and feet kept in place).
        ``scan_arms`` first tries each arm in the poses of a coarse grid over the shoulder and the
        elbow (:func:`arm_scan`), in the first round only and on top of the budget (60 evaluations
        an arm; 36 before the grid reached overhead): the move for a forearm the tracker left hidden
        in the torso's silhouette while the observed one sticks out. On two synthesized takes where
        the tracker had a forearm wrong (a walk, the poses take; seed 0) the surface distance went
        from 14.1 to 11.5 and from 13.5 to 12.2 mm, the joint error from 46 to 35 and from 50 to 37
        mm; on two walks without it, 8.4 -> 8.4 and 7.1 -> 7.2 mm. Out of the next stage's budget,
        and in every round, it cost those walks 7-12 % in final cost. ``scan_legs`` does the same
        for each leg over :data:`LEG_GRID` (hip flexion and abduction, knee; 36 evaluations a leg):
        on the poses take with a poor track (seed 0) it found a leg lifted and bent that the track
        had hanging, and the mean surface distance went from 17.9 to 14.3 mm, the joint error from
        100 to 71 mm, precision / recall from 89.2 / 90.9 to 92.6 / 94.4 %; on three walks it
        changed nothing (no leg candidate won). The grids reach a high kick (hip flexion 1.5 rad)
        and arms overhead (abduction 1.5 and 2.1 rad from the A-pose); when a limb moved, a second
        pass scans them all again (each also back to its start). On a synthesized pose take (seed
        33) the kick's frame went from 26.7 to 2.9 mm surface distance (joint error 197 to 8 mm); on
        a take of raised arms, the frame with both arms overhead from 13.5 to 2.1 mm (64 to 7 mm),
        its other frames within 0.1 mm.
    rounds : searches per frame (:func:`fit_frame`), each from the best pose and translation so
        far with the shape afresh; ``evaluations`` is the budget of one round. On the 3
        takes x 2 seeds a second round of 1,500 lowered the cost in every frame (26 of 26) and
        cut the surface distance from 9.5 / 13.1 / 26.6 to 8.3 / 10.2 / 22.5 mm; two rounds of
        750 were worse than one of 1,500 on the surface distance. A third round (3 x 1,500, the
        default until the polish came) cut it again, from 7.7 / 10.0 / 22.3 to 6.7 / 8.8 / 19.0
        mm, and raised precision / recall from 92.0 / 92.7 to 93.1 / 93.7 %; at the same 4,500
        evaluations, 4
        rounds of 1,125 and 6 of 750 measured 10.7 and 11.6 mm mean surface distance against 11.2.
        With the polish, 2 rounds are the default (below).
    polish : evaluations of the CMA-ES polish after the rounds (:func:`fit_frame`), as a fraction
        of ``evaluations`` (0: off); ``cma_sigma`` is its first step in units of the pattern
        search's steps (:func:`refine_steps`), ``cma_popsize`` its samples per generation. On 4
        synthesized 4-frame takes (3 walks, one take of varied poses) x 2 seeds, the mean surface
        distance was 10.03 / 10.65 mm (seed 0 / 1) with 3 rounds and no polish; 9.01 / 9.70 with
        a polish of 0.5 after them; 10.18 / 10.44 when those same 5,250 evaluations went to 3
        rounds of 1,750; and 8.57 / 9.67 with 2 rounds and a polish of 1.0 (the 4,500 evaluations
        of 3 plain rounds). Precision / recall rose from 93.7 / 95.2 to 94.6 / 95.6 %
        (seed 0). On the bench walk the arm span got worse (-4 / -3 to -26 / -20 mm) and the
        height better (+25 / +28 to +21 / +20 mm). CMA-ES in place of each round's pattern search
        was worse (10.70 / 11.73 mm): that search's larger moves matter within the rounds.
        Moving budget from the rounds to the polish paid again: on the same 4 takes x 4 seeds
        (0-3), 2 rounds of 1,250 and a polish of 1.5 (4,375 evaluations, the default then) against 2 of
        1,500 and a polish of 1.0 measured 8.70 against 9.06 mm mean surface distance, 38 against
        52 mm mean absolute arm span error and 8.2 against 9.8 mm height error, precision /
        recall 94.7 / 95.6 against 94.6 / 95.5 %, for 1.07 x the time (the bench walk, 4 frames,
        ``--jobs 2``, the two alternated twice: 44.1 against 41.0 s; the polish runs at the
        medium level, most of a round at the coarse one); 2 rounds of 1,000
        and a polish of 2.0 measured 8.87 mm and 34 mm (seeds 0-2), a polish of 1.5 after rounds
        of 1,500 8.53 mm (seeds 0-1, against 9.12) in 1.25 x the time. After the contour steps
        (``contour_iterations``) the polish gains a few % of the cost; on 3 walks (seed 0) a
        polish of 1.2 measured 2.82 / 2.85 / 3.35 mm and arm span -4 / +20 / +19 mm against 2.78 /
        2.84 / 3.26 mm and -4 / +20 / +20 mm at 1.5, and 1.2 keeps the frame's evaluations near
        the 4,375 of the older default without contour steps and leg grids. With the 25-component
        model a first step of 0.08 found no lower cost in 7 of 16 frames of 4 walks (the first
        gain after 250-1,300 evaluations where there was one); at 0.03 every frame of 3 takes
        gained, from its first 25-205 evaluations, and the mean surface distance went from 1.99 /
        2.72 / 1.76 mm (bench walk, a walk, the demo's subject; seed 0) to 1.76 / 2.51 / 1.70, arm
        span -0 / +7 / +17 to -4 / +7 / +15 mm. A polish of 0.8 at 0.03 (the default) measured
        1.79 / 2.55 / 1.75 mm and -2 / +7 / +13 mm with a third fewer polish evaluations.
    cma_compensate, cma_shape_scale : the polish's coordinates (:func:`compensated_shape_basis`):
        a shape coordinate also moves the pose and T so that the joint centres stay where they
        are, and its unit is ``cma_shape_scale`` times the pattern search's shape step (the pose
        and T units stay those steps). The truths of the synthesized takes lie 2-4 prior stds out
        on several shape coefficients, the fits within about 1.6: from the fit, a shape move alone
        shifts the body in the images and goes uphill (at the true shape with the fitted pose
        the cost was 1.0-2.8 x the fit's), while the true state cost 0.16-0.93 of the fit on three
        of the four takes. On the same 4 takes (4 frames each: 3 walks, one take of varied poses)
        x seeds 0-2, the compensated coordinates at 3 x the shape step lowered the mean surface
        distance from 7.94 to 7.30 mm (lower in 11 of 12 runs; 8.17 against 8.14 in the other),
        the joint error from 21.4 to 20.8 mm, the mean absolute height and arm span errors from
        9.8 to 7.8 and 65 to 52 mm, and raised precision / recall from 95.5 / 95.6 to 95.6 / 96.3
        %, at the same evaluations. The arm span got better on two takes (+109 -> +63 and
        +64 -> +25 mm) and worse on the bench walk (-27 -> -58 mm), where the true state costs
        about as much as the fit (0.94-1.03): there the silhouettes do not tell the shapes apart.
        On seeds 0-1, the 3 x shape step alone measured 7.65 mm against 7.62 (arm span error 49 mm),
        the compensated coordinates alone 7.41 mm (seed 0, against 7.56), and the compensated
        coordinates at 2 x the shape step 7.21 mm (against 6.97 at 3 x).
    contour_iterations, contour_prior : Levenberg-Marquardt iterations on the silhouette contours
        after the rounds, before the CMA-ES polish (:func:`contour_refine_state`,
        :mod:`scapecap.fit.contour`; 0: off), and the weight of its shape prior (squared pixels
        per squared prior std). Each iteration costs one render, 3 cost evaluations and the
        meshes of a finite-difference Jacobian; it stops after 3 iterations without a gain. On 3
        synthesized walks (4 frames, 640x480, seed 0), after the rounds it lowered the cost to
        0.36-0.61 of theirs in 44-80 evaluations (below the cost of the projected true state,
        0.42-1.6 of theirs), and with the polish after it the mean surface distance went from
        5.27 / 5.44 / 5.30 to 2.78 / 2.86 / 3.38 mm, the height error from +13 / +17 / +1 to
        +4 / +2 / -1 mm, the arm span error from -42 / +49 / +53 to 0 / +19 / +22 mm and precision /
        recall from 96.4 / 96.8 to 98.0 / 98.7 % (means over the walks). A prior weight of 0
        measured 2.96 / 2.86 / 3.33 mm and arm span +3 / +21 / +17 mm, 10 and 100 moved the arm
        span to -6 / +35 / +37 and -27 / +58 / +56 mm; without the polish (twice as fast) 3.03 /
        3.17 / 3.35 mm and +6 / +34 / +24 mm. On a take whose track was far off (a pose take with
        cylinder precision / recall 75 / 72 %) it changed little (23.2 against 24.5 mm): a local
        method, it needs the rounds to find the pose first. ``contour_twin``: the front/back twin
        of the rounds' result (:func:`twin_state`) takes the same steps too, and the lower cost
        goes on; on that take it picked the twin in 2 of the 4 frames, and the mean surface
        distance fell from 23.2 to 17.9 mm, the joint error from 201 to 100 mm (on a walk it
        picked none, for 1 s more per take of 4 frames).
    finish_level : the level of the contour steps and the polish after the rounds: 1, the decimated
        mesh at the medium image scale, or 2, the full mesh at full resolution (``scapecap fit
        --full-finish``, with the polish at :data:`FULL_FINISH_POLISH`). The two meshes lie within
        0.5 mm of each other (posed), but they cover different boundary pixels, and at about 8 mm a
        pixel (a 640x480 take) the arm span follows those pixels: from the true state, the contour
        steps on the decimated mesh moved it by +11 and +19 mm, those on the full mesh by -2 mm (a
        walk, 2 frames). On 3 synthesized walks x seeds 0-1 and the demo's subject (4 frames each,
        the demo 5; seed 0 there), the full finish at a polish of 0.3 moved the arm span error from
        -11 / -18, +14 / +14, +30 / +33 and +30 mm to -18 / -22, -1 / +5, +6 / +8 and +16 mm (mean
        absolute 21 to 11 mm; signed mean +13 to -1 mm), the height errors stayed within 4 mm, and
        the mean surface distance went from 1.7-2.6 to 2.2-2.8 mm; each take took about 2x the time
        (wall 24-61 against 59-85 s, --jobs 2, runs not alternated; 1.58x in the fit bench, back to
        back; 1.26x there since ``lowres_jacobian``). With the polish of 0.8 at the full level the
        three walks measured -23, -1 and +8 mm in 1.2x the time of 0.3; with the contour steps at
        the full level and no polish -7, +13 and +25 mm. On 3 takes of distinct poses (seed 0) the
        surface distance went from 5.21 / 4.67 / 2.85 to 5.73 / 6.96 / 2.93 mm and the arm span
        error from +16 / +37 / -0 to +0 / -8 / -19 mm. Hence not the default: 1.3x the time (1.6-2x
        before ``lowres_jacobian``) for an arm span that is better on average, worse on one walk and
        one pose take, and a surface a little farther off.
    lowres_jacobian : at the full finish, the contour steps take their finite-difference Jacobian
        from the decimated model's meshes mapped onto the full vertices (``lowres.upsample``)
        instead of 60-70 full meshes an iteration; the rim, the residuals and the kept steps' costs
        stay on the full mesh. On a walk's frame the Jacobian's meshes took 61 against 448 ms
        (and a take's full-finish fit 48 against 56 s wall, 38 s at the default finish); on 3 walks
        (seed 0) the arm span error measured -16 / -4 / +11 mm against -18 / -1 / +6 with the
        full meshes' Jacobian, surface distance 2.26 / 2.66 / 2.77 against 2.20 / 2.66 / 2.65 mm.
    limb_partitions : search each limb (l/r arm, l/r leg) in its own partition instead of all
        limbs at once. Off by default: at 1,500 evaluations each limb then gets only 3-4
        iterations, and on a synthesized take all limbs at once was as good or slightly better
        (surface distance 9.4 vs 9.8 mm).
    """

    evaluations: int = 1250
    particles: int = 20
    refine: bool = True
    refine_fraction: float = 0.25
    fine_fraction: float = 0.1
    coarse_scale: float = 0.5
    max_width: int = 800
    survival: float = 0.5
    std_shape: float = 1.0
    std_root: float = 0.08
    std_torso: float = 0.1
    std_limbs: float = 0.2
    std_translation: float = 0.04
    a: float | None = 0.5
    shape_grid: int = 7
    refine_min_rate: float = 0.5
    full_refine: int = 0
    compensated_moves: bool = True
    limb_partitions: bool = False
    shape_grid_extent: float = 3.0
    pose_first: bool = True
    twin: bool = True
    twin_stages: int = 1
    scans: int = 1
    scan_width: float = 0.6
    scan_points: int = 9
    scan_before: str = "all"
    scan_lengths: bool = True
    scan_arms: bool = True
    scan_legs: bool = True
    twin_limbs: bool = True
    rounds: int = 2
    polish: float = 0.8
    cma_sigma: float = 0.03
    cma_popsize: int = 12
    cma_shape_scale: float = 3.0
    cma_compensate: bool = True
    contour_iterations: int = 20
    contour_prior: float = 1.0
    contour_twin: bool = True
    finish_level: int = 1
    lowres_jacobian: bool = True


def search_scale(cameras, max_width: int) -> tuple:
    """Per-camera image scales of the medium search level
    (:func:`scapecap.geometry.camera.width_scales`): 1 for a camera at most ``max_width`` pixels
    wide, else ``max_width / width``, so a rig that mixes 640- and 1280-pixel cameras searches
    the small ones at full resolution."""
    return width_scales(cameras, max_width)


def initial_std(space: BodySpace, config: FitConfig) -> np.ndarray:
    """(D,) standard deviations of the first importance function."""
    per = {"shape": None, "root": config.std_root, "torso": config.std_torso, "arms": config.std_limbs,
           "legs": config.std_limbs, "T": config.std_translation}
    out = np.empty(space.dim)
    for i, g in enumerate(space.groups):
        out[i] = per[g] if per[g] is not None else config.std_shape * space.beta_std[i]
    return out


def refine_steps(space: BodySpace) -> np.ndarray:
    """(D,) first steps of the pattern search: 0.25 prior std of beta, 0.03 rad for the root,
    0.05 rad for the other angles, 1 cm for T."""
    per = {"root": 0.03, "torso": 0.05, "arms": 0.06, "legs": 0.05, "T": 0.01}
    return np.array([0.25 * space.beta_std[i] if g == "shape" else per[g] for i, g in enumerate(space.groups)])


def default_stages(space: BodySpace, config: FitConfig, fixed_shape: bool = False) -> tuple[list[Stage], int]:
    """The partitioned, coarse-to-fine schedule for ``config.evaluations``; and the refinement budget.

    Stages get iterations = share of the budget / particles (at least one iteration each).
    """
    e = int(config.evaluations)
    n = max(4, int(config.particles))
    refine_budget = int(round(e * config.refine_fraction)) if config.refine else 0
    fine = int(round(e * config.fine_fraction))
    coarse = max(e - refine_budget - fine, 0)
    shape = () if fixed_shape else ("shape",)
    first = space.mask(*shape, "T", "root", "torso")
    limbs = space.mask("arms", "legs")
    every = space.mask(*shape, "T", "root", "torso", "arms", "legs")

    def iters(budget):
        return max(1, int(budget // n))

    stages = []
    if config.pose_first:
        stages.append(Stage("torso", space.mask("T", "root", "torso"), iters(0.15 * coarse), n, level=0, spread=1.0))
        stages.append(Stage("limbs0", limbs, iters(0.15 * coarse), n, level=0, spread=1.0))
        stages.append(Stage("shape+torso", first, iters(0.2 * coarse), n, level=0, spread=0.7))
    else:
        stages.append(Stage("shape+torso", first, iters(0.35 * coarse), n, level=0, spread=1.0))
    if config.limb_partitions:
        names = np.asarray(space.names)
        sides = [limbs & np.char.startswith(names.astype(str), f"{side}_") for side in ("l", "r")]
        parts = [sides[i] & space.mask(g) for g in ("arms", "legs") for i in range(2)]
        parts = [p for p in parts if p.any()]
        rest = limbs & ~np.any(parts, axis=0) if parts else limbs
        if rest.any():
            parts.append(rest)
        for k, p in enumerate(parts):
            stages.append(Stage(f"limb{k}", p, iters(0.30 * coarse / len(parts)), n, level=0, spread=1.0))
    else:
        stages.append(Stage("limbs", limbs, iters((0.15 if config.pose_first else 0.30) * coarse), n, level=0,
                            spread=0.6 if config.pose_first else 1.0))
    stages.append(Stage("all", every, iters(0.35 * coarse), n, level=0, spread=0.4))
    if fine > 0:
        stages.append(Stage("fine", every, iters(fine), n, level=1, spread=0.15))
    # rounding: whole iterations to the 'all' stage, the rest to the refinement
    slack = e - refine_budget - sum(st.evaluations for st in stages)
    k = [st.name for st in stages].index("all")
    if slack >= n:
        stages[k] = replace(stages[k], iterations=stages[k].iterations + slack // n)
        slack -= (slack // n) * n
    if config.refine and slack > 0:
        refine_budget += slack
    return stages, refine_budget


def shape_directions(model) -> np.ndarray:
    """(2, B) unit directions in whitened shape space (beta / beta_std) that change the rest
    body's height and its volume fastest (the second made orthogonal to the first); computed
    once per model object (cached on it).

    The rest mesh is affine in beta, so finite differences of 1 std are exact up to the
    max/min in the height. Used to start the search near the subject's size
    (:func:`shape_grid_search`).
    """
    nb = int(model.n_betas)
    std = np.asarray(model.beta_std, dtype=np.float64)
    tpose = getattr(model, "tpose", None)
    if tpose is None:
        return np.zeros((0, nb))
    cached = getattr(model, "_fit_shape_directions", None)
    if cached is not None:
        return cached.copy()
    faces = np.asarray(model.faces)

    def feats(beta):
        v = np.asarray(tpose(beta), dtype=np.float64)
        a, b, c = v[faces[:, 0]], v[faces[:, 1]], v[faces[:, 2]]
        vol = abs(np.einsum("ij,ij->i", a, np.cross(b, c)).sum()) / 6.0
        return np.array([v[:, 2].max() - v[:, 2].min(), vol])

    f0 = feats(np.zeros(nb))
    g = np.stack([feats(np.eye(nb)[k] * std[k]) - f0 for k in range(nb)], axis=1)  # (2, B) per std
    d1 = g[0] / max(np.linalg.norm(g[0]), 1e-12)
    d2 = g[1] - (g[1] @ d1) * d1
    d2 = d2 / max(np.linalg.norm(d2), 1e-12)
    out = np.stack([d1, d2])
    try:
        model._fit_shape_directions = out  # fixed per model: every round of every frame asks
    except AttributeError:  # pragma: no cover - frozen objects
        pass
    return out.copy()


def shape_grid_search(cost_fn, space: "BodySpace", x0: np.ndarray, directions: np.ndarray,
                      extent: float = 3.0, steps: int = 7) -> tuple[np.ndarray, float, int]:
    """Best state on a grid of shapes ``beta = beta(x0) + beta_std * sum_k s_k d_k``, s_k in [-extent, extent],
    the rest of the state as ``x0``. Returns (x, cost, evaluations)."""
    if len(directions) == 0:
        c = float(cost_fn(x0[None])[0])
        return x0, c, 1
    axes = [np.linspace(-extent, extent, steps)] * len(directions)
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(directions))
    xs = np.repeat(x0[None], len(grid), axis=0)
    xs[:, :space.n_betas] = x0[:space.n_betas] + (grid @ directions) * space.beta_std
    xs = np.clip(xs, space.lower, space.upper)
    c = np.asarray(cost_fn(xs), dtype=np.float64)
    i = int(np.argmin(c))
    return xs[i], float(c[i]), len(xs)


def lowres_beta_map(model) -> np.ndarray | None:
    """(B_low, B) matrix taking full-model shape coefficients to the low-resolution model's.

    The two models' shape spaces are learned separately, so their coefficients need not agree
    (order, sign, scale). Both rest meshes are affine in beta (``tpose``), so the map is the
    least-squares fit of the low model's rest-mesh basis to the full one's at the kept vertices
    (``lowres.vertex_map``). None when the model has no low-resolution model or no vertex map
    (then the coefficients are used as they are).
    """
    low = getattr(model, "lowres", None)
    keep = getattr(low, "vertex_map", None)
    if low is None or keep is None or not hasattr(model, "tpose") or not hasattr(low, "tpose"):
        return None
    cached = getattr(model, "_fit_lowres_beta_map", None)
    if cached is not None:
        return cached
    nb, nl = int(model.n_betas), int(low.n_betas)
    f0 = np.asarray(model.tpose(np.zeros(nb)), np.float64)[keep]
    l0 = np.asarray(low.tpose(np.zeros(nl)), np.float64)
    F = np.stack([(np.asarray(model.tpose(np.eye(nb)[k]), np.float64)[keep] - f0).ravel() for k in range(nb)], 1)
    L = np.stack([(np.asarray(low.tpose(np.eye(nl)[k]), np.float64) - l0).ravel() for k in range(nl)], 1)
    M, *_ = np.linalg.lstsq(L, F, rcond=None)
    try:
        model._fit_lowres_beta_map = M
    except AttributeError:  # pragma: no cover - frozen objects
        pass
    return M


def compensated_directions(model, space: BodySpace, x: np.ndarray, parts=(0,), arm: float = 0.1) -> np.ndarray:
    """Moves that turn one part alone: a DOF of ``parts`` plus the rotations of that part's
    children that keep every other part where it is (least squares).

    A cylinder track often gets the pelvis twist wrong with the torso and hips twisted back to
    match; no single angle can undo that without making things worse, but "pelvis twist with
    torso and hips counter-twisted" can. Needs the 15-part skeleton (``scapecap.body.skeleton``)
    and ``model.rest_joints``; otherwise no directions.

    Returns
    -------
    (K, D) float64, one direction per DOF of ``parts`` (state units: radians on the pose dims).
    """
    try:
        from scapecap.body import skeleton as sk
    except ImportError:  # pragma: no cover
        return np.zeros((0, space.dim))
    if space.n_dof != sk.N_POSE or not hasattr(model, "rest_joints"):
        return np.zeros((0, space.dim))
    beta, pose, _ = space.split(x)
    jr = np.asarray(model.rest_joints(beta[None])[0], dtype=np.float64)[: sk.N_PARTS]
    axes = arm * np.eye(3)

    def markers(q):  # (B, 15, 4, 3): each part's pivot and three points on its axes
        G, C = sk.forward_kinematics(q, jr)
        pts = C[..., None, :] + np.einsum("...kij,mj->...kmi", G, axes)
        return np.concatenate([C[..., None, :], pts], axis=-2)

    eps = 1e-4
    q = np.repeat(pose[None], sk.N_POSE + 1, axis=0)
    q[1:] += eps * np.eye(sk.N_POSE)
    m = markers(q)
    jac = (m[1:] - m[0]).reshape(sk.N_POSE, sk.N_PARTS, -1) / eps  # (P, parts, 12)
    dof_part = np.asarray(sk.DOF_PART)
    out = []
    for k in parts:
        children = [c for c in range(sk.N_PARTS) if sk.PART_PARENTS[c] == k]
        comp = np.flatnonzero(np.isin(dof_part, children))
        others = [p for p in range(sk.N_PARTS) if p != k]
        A = jac[comp][:, others].reshape(len(comp), -1).T  # (rows, comp)
        for r in np.flatnonzero(dof_part == k):
            b = -jac[r][others].ravel()
            c, *_ = np.linalg.lstsq(A, b, rcond=None)
            d = np.zeros(space.dim)
            d[space.n_betas + r] = 1.0
            d[space.n_betas + comp] = c
            out.append(d)
    return np.array(out).reshape(-1, space.dim)


def compensated_shape_basis(model, space: BodySpace, x: np.ndarray, scale: np.ndarray, active: np.ndarray,
                            ridge: float = 1e-5, h: float = 0.1) -> np.ndarray | None:
    """(n, n) basis of the polish's search coordinates (n = active dimensions, :func:`cma_search`):
    the identity, except that a shape coordinate also moves the pose and T so that the named
    joint centres (``model.joints_batch``) stay where they are, as far as they can (ridge least
    squares, ``ridge`` m^2 per coordinate unit squared).

    A shape change alone moves the body in the images (longer arms move the hands), so the
    silhouette cost rises along it even towards a better shape; with the pose following, the
    joint move is what the first covariance proposes. Coordinates are in ``scale`` units
    (``x = x0 + scale * u``); the Jacobians are finite differences of ``h`` units. None when the
    model has no ``joints_batch`` or no shape or pose dimension is active.
    """
    if not hasattr(model, "joints_batch"):
        return None
    idx = np.flatnonzero(active)
    shape = np.isin(idx, np.flatnonzero(space.mask("shape")))
    if not shape.any() or shape.all():
        return None
    xs = np.repeat(np.asarray(x, np.float64)[None], len(idx) + 1, axis=0)
    xs[1 + np.arange(len(idx)), idx] += h * np.asarray(scale, np.float64)[idx]
    b, p, t = space.split(xs)
    j = np.asarray(model.joints_batch(b, p, t), dtype=np.float64).reshape(len(xs), -1)
    jac = ((j[1:] - j[0]) / h).T  # (3J, n): joint metres per coordinate unit
    A, G = jac[:, ~shape], jac[:, shape]
    comp = -np.linalg.solve(A.T @ A + ridge * np.eye(A.shape[1]), A.T @ G)  # (n_rest, n_shape)
    out = np.eye(len(idx))
    out[np.ix_(~shape, shape)] = comp
    return out


def _swap_sides(names) -> np.ndarray:
    """Index map of names with their 'l_' / 'r_' prefixes exchanged (the others map to themselves)."""
    names = list(names)
    swap = {"l_": "r_", "r_": "l_"}
    return np.array([names.index(swap[n[:2]] + n[2:]) if n[:2] in swap and swap[n[:2]] + n[2:] in names else i
                     for i, n in enumerate(names)])


def twin_state(model, space: BodySpace, x: np.ndarray, prior: float = 0.02) -> np.ndarray | None:
    """The front/back twin of a state: the body turned by pi with each joint where its left/right
    counterpart was (so the silhouettes nearly agree), within the joint limits.

    Solved by least squares on the named joint centres (``model.joints_batch``) from
    :func:`scapecap.body.skeleton.front_back_twin` (turned by pi, limbs swapped), with a weak pull
    (``prior`` m per radian) to that start for the angles the joints do not fix (twists, hands).
    Knees and elbows cannot bend the other way, so the twin is a different, anatomically
    plausible body: the hypothesis a silhouette tracker confuses with the truth. Shape kept.
    None when the model is not on the 35-DOF skeleton or has no ``joints_batch``.
    """
    from scipy.optimize import least_squares

    from scapecap.body import skeleton as sk

    if space.n_dof != sk.N_POSE or not hasattr(model, "joints_batch"):
        return None
    b, p, t = space.split(x)
    names = list(getattr(model, "joint_names", []))
    target = np.asarray(model.joints_batch(b[None], p[None], t[None])[0], dtype=np.float64)[_swap_sides(names)]
    q0 = np.concatenate([sk.front_back_twin(p), t])
    lo = np.concatenate([space.lower[space.n_betas:space.n_betas + space.n_dof], np.full(3, -np.inf)])
    hi = np.concatenate([space.upper[space.n_betas:space.n_betas + space.n_dof], np.full(3, np.inf)])
    start = np.clip(q0, lo + 1e-9, hi - 1e-9)

    def residuals(qs):  # (N, P + 3) -> (N, R), one joints_batch call
        qs = np.atleast_2d(qs)
        j = np.asarray(model.joints_batch(np.repeat(b[None], len(qs), 0), qs[:, :-3], qs[:, -3:]), dtype=np.float64)
        return np.concatenate([(j - target).reshape(len(qs), -1), prior * (qs[:, :-3] - start[:-3])], axis=1)

    def residual(q):
        return residuals(q)[0]

    sol = least_squares(residual, start, bounds=(lo, hi), diff_step=1e-4, max_nfev=200,
                        jac=_batched_jacobian(residual, residuals, 1e-4, (lo, hi)))
    return space.join(b, sol.x[:-3], sol.x[-3:])


@functools.lru_cache(maxsize=1)
def _approx_derivative_with_workers():
    """scipy's ``approx_derivative`` when this scipy's takes a ``workers`` map, else None (checked once)."""
    import inspect

    try:
        from scipy.optimize._numdiff import approx_derivative
    except ImportError:  # pragma: no cover - a scipy that moved it
        return None
    return approx_derivative if "workers" in inspect.signature(approx_derivative).parameters else None


def _batched_jacobian(fun, batch_fun, rel_step: float, bounds):
    """A ``least_squares`` Jacobian: scipy's own 2-point differences (same steps, same bound
    handling, so the same numbers as ``jac='2-point'``) with the perturbed points evaluated in
    one ``batch_fun`` call ((N, n) -> (N, m)) instead of n calls. '2-point' where this scipy's
    ``approx_derivative`` has no ``workers`` argument."""
    approx_derivative = _approx_derivative_with_workers()
    if approx_derivative is None:
        return "2-point"

    def batch_map(_fun, points):
        return list(batch_fun(np.array(list(points))))

    def jac(x, *args):
        return approx_derivative(fun, x, method="2-point", rel_step=rel_step, f0=fun(x), bounds=bounds,
                                 workers=batch_map)

    return jac


#: Limb chains for :func:`chain_candidates`: (middle angle, upper joint's angles, end joint kept still).
LIMB_CHAINS = tuple((f"{s}_{mid}_flex", tuple(f"{s}_{up}_{a}" for a in axes), f"{s}_{end}")
                    for s in ("l", "r") for mid, up, axes, end in
                    (("elbow", "shoulder", ("flex", "abd", "twist"), "wrist"),
                     ("knee", "hip", ("flex", "abd", "twist"), "ankle")))


def keep_joints(model, space: BodySpace, xs: np.ndarray, dofs, joints, target: np.ndarray, iterations: int = 6,
                damping: float = 1e-3) -> np.ndarray:
    """Turn the angles ``dofs`` of states xs (K, D) so that the named joints ``joints`` (indices
    in ``model.joint_names``) come to ``target`` (len(joints), 3) meters: damped Gauss-Newton
    (``damping`` m^2; finite differences of ``model.joints_batch``), steps capped at 0.3 rad,
    within the joint limits. A target out of reach ends as near as it gets. Returns (K, D)."""
    xs = np.array(xs, dtype=np.float64)
    dofs, joints = list(dofs), list(joints)
    eps = 1e-4

    def ends(states):
        b, p, t = space.split(states)
        return np.asarray(model.joints_batch(b, p, t), dtype=np.float64)[:, joints].reshape(len(states), -1)

    goal = np.asarray(target, dtype=np.float64).reshape(-1)
    for _ in range(iterations):
        base = ends(xs)  # (K, 3J)
        pert = np.repeat(xs[:, None], len(dofs), axis=1)  # (K, A, D)
        for j, u in enumerate(dofs):
            pert[:, j, u] += eps
        jac = (ends(pert.reshape(-1, space.dim)).reshape(len(xs), len(dofs), -1) - base[:, None]) / eps
        jtj = np.einsum("kac,kbc->kab", jac, jac) + damping * np.eye(len(dofs))
        d = np.linalg.solve(jtj, np.einsum("kac,kc->ka", jac, goal - base)[..., None])[..., 0]
        xs[:, dofs] = np.clip(xs[:, dofs] + np.clip(d, -0.3, 0.3), space.lower[dofs], space.upper[dofs])
    return xs


def chain_candidates(model, space: BodySpace, x: np.ndarray, width: float = 0.6, points: int = 9) -> list:
    """For each limb (:data:`LIMB_CHAINS`): states with the elbow (knee) bent to ``points`` values
    over ``+- width`` rad and the shoulder (hip) turned so the wrist (ankle) stays where it is
    (:func:`keep_joints`).

    This is the move a silhouette fit cannot make one angle at a time: a straighter elbow with
    the shoulder compensating puts the hand in the same place (and the shape then shortens the
    arm).

    Returns a list of (K, D) arrays (one per chain found in the model's names; K <= points).
    """
    if not hasattr(model, "joints_batch"):
        return []
    names = list(space.names)
    jnames = list(getattr(model, "joint_names", []))
    b, p, t = space.split(x[None])
    joints = np.asarray(model.joints_batch(b, p, t), dtype=np.float64)[0]  # (J, 3), the ends' targets
    out = []
    for mid, ups, end in LIMB_CHAINS:
        if mid not in names or end not in jnames or not all(u in names for u in ups):
            continue
        m, us, e = names.index(mid), [names.index(u) for u in ups], jnames.index(end)
        vals = np.clip(x[m] + np.linspace(-width, width, points), space.lower[m], space.upper[m])
        vals = np.unique(vals)
        vals = vals[np.abs(vals - x[m]) > 1e-6]
        if len(vals) == 0:
            continue
        xs = np.repeat(x[None], len(vals), axis=0)
        xs[:, m] = vals
        out.append(keep_joints(model, space, xs, us, [e], joints[[e]]))
    return out


#: grid of :func:`arm_candidates`, radians (A-pose = 0: shoulder flex forward, abd sideways up)
ARM_GRID = {"shoulder_flex": (-0.6, 0.0, 0.6, 1.2), "shoulder_abd": (-0.4, 0.2, 0.8, 1.5, 2.1),
            "elbow_flex": (-0.2, 0.6, 1.4)}
#: The same for each leg (``scan_legs``): a leg kicked or lifted that the tracker left hanging.
LEG_GRID = {"hip_flex": (-0.3, 0.3, 0.9, 1.5), "hip_abd": (-0.1, 0.3, 0.7), "knee_flex": (0.0, 0.7, 1.4)}


def limb_grids(config: FitConfig) -> tuple:
    """The grids :func:`arm_scan` tries: ``ARM_GRID``, and ``LEG_GRID`` with ``config.scan_legs``."""
    return (ARM_GRID, LEG_GRID) if config.scan_legs else (ARM_GRID,)


def limb_grid_index(space: BodySpace, grid, side: str) -> list | None:
    """State indices of ``grid``'s angles (e.g. ``ARM_GRID``) on ``side`` ('l' or 'r'), in the
    grid's order, or None when the model lacks one of them."""
    names = list(space.names)
    keys = [f"{side}_{k}" for k in grid]
    return [names.index(k) for k in keys] if all(k in names for k in keys) else None


def arm_candidates(model, space: BodySpace, x: np.ndarray, grid=None, sides=("l", "r")) -> list:
    """For each arm, states with its shoulder flexion and abduction and its elbow flexion set to
    every point of a coarse grid (``ARM_GRID``, clipped to the joint limits), the other angles
    as in x: a global move of the whole arm, for a limb the local search cannot bring back.

    Returns a list of (K, D) arrays, one per side of ``sides`` found in the model's DOF names.
    """
    grid = ARM_GRID if grid is None else grid
    out = []
    for side in sides:
        idx = limb_grid_index(space, grid, side)
        if idx is None:
            continue
        mesh = np.meshgrid(*[np.asarray(v, dtype=np.float64) for v in grid.values()], indexing="ij")
        vals = np.stack([m.ravel() for m in mesh], axis=1)  # (K, 3)
        xs = np.repeat(np.asarray(x, dtype=np.float64)[None], len(vals), axis=0)
        xs[:, idx] = np.clip(vals, space.lower[idx], space.upper[idx])
        out.append(xs)
    return out


def limb_length_directions(model) -> dict:
    """{'arms': (B,), 'legs': (B,)} unit directions in whitened shape space that lengthen the
    upper arms (shoulder to elbow) and the thighs (hip to knee) fastest at a fixed body height
    (orthogonal to the height direction of :func:`shape_directions`). Empty when the model has
    no ``rest_joints`` / named joints for them."""
    names = list(getattr(model, "joint_names", []))
    need = ("l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_hip", "r_hip", "l_knee", "r_knee")
    if not hasattr(model, "rest_joints") or not all(n in names for n in need) or not hasattr(model, "n_parts"):
        return {}
    nb = int(model.n_betas)
    std = np.asarray(model.beta_std, dtype=np.float64)
    off = int(model.n_parts)
    ix = {n: off + names.index(n) for n in need}

    def lengths(beta):
        j = np.asarray(model.rest_joints(beta[None])[0], dtype=np.float64)
        if j.shape[0] <= max(ix.values()):
            return None
        ua = sum(np.linalg.norm(j[ix[f"{s}_shoulder"]] - j[ix[f"{s}_elbow"]]) for s in "lr")
        th = sum(np.linalg.norm(j[ix[f"{s}_hip"]] - j[ix[f"{s}_knee"]]) for s in "lr")
        return np.array([ua, th])

    f0 = lengths(np.zeros(nb))
    if f0 is None:
        return {}
    g = np.stack([lengths(np.eye(nb)[k] * std[k]) - f0 for k in range(nb)], axis=1)  # (2, B) per std
    dirs = shape_directions(model)
    h = dirs[0] if len(dirs) else np.zeros(nb)
    out = {}
    for key, row in zip(("arms", "legs"), g):
        d = row - (row @ h) * h
        n = np.linalg.norm(d)
        if n > 1e-12:
            out[key] = d / n
    return out


#: :func:`limb_length_directions` per model (computed on first use).
_LENGTH_DIRECTIONS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def length_candidates(model, space: BodySpace, x: np.ndarray, steps=(-1.0, -0.5, 0.5, 1.0)) -> list:
    """Longer or shorter upper arms (thighs), by ``steps`` prior stds along
    :func:`limb_length_directions`, with both shoulders and elbows (hips and knees) turned so
    the wrists (ankles) stay where they are (:func:`keep_joints`): the hand stays, the elbow
    bends more or less. Returns a list of (len(steps), D) arrays (arms, legs)."""
    if model not in _LENGTH_DIRECTIONS:  # 16 rest-joint solves: once per model
        _LENGTH_DIRECTIONS[model] = limb_length_directions(model)
    dirs = _LENGTH_DIRECTIONS[model]
    names = list(space.names)
    jnames = list(getattr(model, "joint_names", []))
    out, joints_now = [], None
    for key, joints, ends in (("arms", ("shoulder_flex", "shoulder_abd", "shoulder_twist", "elbow_flex"), "wrist"),
                              ("legs", ("hip_flex", "hip_abd", "hip_twist", "knee_flex"), "ankle")):
        dofs = [f"{s}_{j}" for s in "lr" for j in joints]
        end = [f"{s}_{ends}" for s in "lr"]
        if key not in dirs or not all(d in names for d in dofs) or not all(e in jnames for e in end):
            continue
        e = [jnames.index(n) for n in end]
        if joints_now is None:
            b, p, t = space.split(x[None])
            joints_now = np.asarray(model.joints_batch(b, p, t), dtype=np.float64)[0]  # (J, 3)
        target = joints_now[e]
        xs = np.repeat(x[None], len(steps), axis=0)
        xs[:, :space.n_betas] += np.outer(steps, dirs[key] * space.beta_std)
        xs[:, :space.n_betas] = np.clip(xs[:, :space.n_betas], space.lower[:space.n_betas],
                                        space.upper[:space.n_betas])
        out.append(keep_joints(model, space, xs, [names.index(d) for d in dofs], e, target))
    return out


def chain_scans(cost_fn, model, space: BodySpace, x: np.ndarray, cost: float, sweeps: int = 1, width: float = 0.6,
                points: int = 9, lengths: bool = True, progress=None) -> tuple[np.ndarray, float, int, list]:
    """Global line searches along the limbs: ``sweeps`` times, for each limb chain the best of
    :func:`chain_candidates`, then (``lengths``) for the arms and the legs the best of
    :func:`length_candidates`; each kept where it lowers ``cost`` (batch ``cost_fn``).

    Returns (x (D,), cost, evaluations, history [(evaluations, best cost)]).
    """
    x, cost = np.array(x, dtype=np.float64), float(cost)
    evals, hist = 0, []

    def consider(cand):
        nonlocal x, cost, evals
        c = np.asarray(cost_fn(cand), dtype=np.float64).reshape(len(cand))
        evals += len(cand)
        if progress is not None:
            progress(len(cand))
        i = int(np.argmin(c))
        if c[i] < cost:
            x, cost = cand[i].copy(), float(c[i])
        hist.append((evals, cost))

    for _ in range(max(0, int(sweeps))):
        for cand in chain_candidates(model, space, x, width, points):
            consider(cand)
        if lengths:
            for cand in length_candidates(model, space, x):
                consider(cand)
    return x, cost, evals, hist


def arm_scan(cost_fn, check_fn, model, space: BodySpace, x: np.ndarray, cost: float, progress=None,
             grids=None, passes: int = 2) -> tuple[np.ndarray, float, int, list]:
    """For each limb the best of :func:`arm_candidates` under the batch ``cost_fn``, kept where it
    lowers ``cost`` and ``check_fn`` (a finer level) agrees that it beats the current state (the
    coarse level alone takes an arm folded against the torso for a better one too often). Each
    limb's candidates start from the state the previous limb left. ``grids``: the grids to scan,
    one limb pair (left, right) each (default ``(ARM_GRID,)``; add ``LEG_GRID`` for the legs).
    ``passes``: when a limb moved, the limbs are scanned again (up to this many passes in all),
    so that a limb moved to cover another's silhouette (an arm swung over a kicked leg the
    tracker left hanging) goes back once that one is in place: a later pass also tries each
    limb's angles as they were at the start.

    Returns (x (D,), cost under cost_fn, evaluations of both functions, history [(evaluations,
    best cost)], one entry per limb and pass).
    """
    x, cost = np.array(x, dtype=np.float64), float(cost)
    x0 = x.copy()
    evals, hist = 0, []
    limbs = [(g, side) for g in (grids if grids is not None else (ARM_GRID,)) for side in ("l", "r")]
    for k in range(max(1, int(passes))):
        moved = False
        for grid, side in limbs:
            found = arm_candidates(model, space, x, grid, sides=(side,))
            if not found:
                continue
            cand = found[0]
            if k > 0:  # a later pass may also put the limb back where it started
                idx = limb_grid_index(space, grid, side)
                back = x.copy()
                back[idx] = x0[idx]
                if np.any(back != x):
                    cand = np.concatenate([cand, back[None]])
            e0 = evals
            c = np.asarray(cost_fn(cand), dtype=np.float64).reshape(len(cand))
            evals += len(cand)
            i = int(np.argmin(c))
            if c[i] < cost:
                pair = np.asarray(check_fn(np.stack([x, cand[i]])), dtype=np.float64).reshape(2)
                evals += 2
                if pair[1] < pair[0]:
                    x, cost, moved = cand[i].copy(), float(c[i]), True
            if progress is not None:
                progress(evals - e0)
            hist.append((evals, cost))
        if not moved:
            break
    return x, cost, evals, hist


def batch_cost(model, likelihood, space: BodySpace, chunk: int = 64, beta_map=None) -> Callable[[np.ndarray], np.ndarray]:
    """``(N, D) -> (N,)``: meshes of the states (in chunks), then their likelihood costs.

    beta_map : (B_model, B) or None, applied to the state's beta first (``lowres_beta_map``).
    """

    def costs(xs):
        xs = np.atleast_2d(np.asarray(xs, dtype=np.float64))
        out = np.empty(len(xs))
        for s in range(0, len(xs), chunk):
            b, p, t = space.split(xs[s:s + chunk])
            if beta_map is not None:
                b = b @ beta_map.T
            out[s:s + chunk] = likelihood.costs(model.meshes(b, p, t))
        return out

    return costs


def named_joints(model, beta, pose, translation) -> dict:
    """Joint centres under the DESIGN.md names, ``{name: [x, y, z]}`` meters, world frame."""
    j = np.asarray(model.joints(beta, pose, translation), dtype=np.float64)
    names = list(getattr(model, "joint_names", []))
    if isinstance(j, dict):  # pragma: no cover - alternative model API
        return {k: np.asarray(v, float).tolist() for k, v in j.items() if k in JOINT_NAMES}
    if all(n in names for n in JOINT_NAMES):
        return {n: j[names.index(n)].tolist() for n in JOINT_NAMES}
    return {str(n): j[i].tolist() for i, n in enumerate(names)}


@dataclass
class FrameFit:
    """The outcome of :func:`fit_frame`: ``x`` (D,), ``vertices`` (V, 3) float32 at full resolution,
    ``record`` (the JSON-ready dict, see :func:`fit_frame`)."""

    x: np.ndarray
    vertices: np.ndarray
    record: dict = field(default_factory=dict)


def fit_frame(model, likelihoods: Sequence, init_pose, init_translation, rng: np.random.Generator,
              config: FitConfig = FitConfig(), beta=None, frame: str = "", stages=None,
              progress: Callable[[int], None] | None = None) -> FrameFit:
    """Fit shape and pose to one frame: ``config.rounds`` searches (:func:`fit_round`), each
    from the best pose and translation so far (the shape starts afresh at the grid); the lowest
    full-resolution cost wins; then, at the medium level (or the full one, ``config.finish_level``),
    the contour steps from that state and from its front/back twin (:func:`contour_refine_state`,
    ``config.contour_iterations``; the lower goes on) and the CMA-ES polish (``config.polish``);
    the result is kept if the full-resolution cost goes down.

    Parameters and result as :func:`fit_round`; the record's evaluations, seconds and history
    cover every round, the contour steps and the polish (each round's curve after the previous
    one's, so the convergence plot shows the restart), ``rounds`` lists each round's
    {evaluations, cost, seconds}, ``contour`` (when on) holds {evaluations, iterations, gain,
    twin (whether the twin's steps won), kept} and ``polish`` {evaluations, gain, kept} (gains
    at the finish level).
    """
    t0 = time.perf_counter()
    best, rounds, history, spent, first_init = None, [], [], 0, None
    pose, trans = init_pose, init_translation
    space = body_space(model)
    for k in range(max(1, int(config.rounds))):
        cfg = config if k == 0 else replace(config, scan_arms=False)  # the arm grid in the first round
        res = fit_round(model, likelihoods, pose, trans, rng, cfg, beta=beta, frame=frame, stages=stages,
                        progress=progress)
        r = res.record
        if k == 0:
            first_init = float(r["init_cost"])  # the tracked start's cost
        history.extend([h[0] + spent, h[1], h[2]] for h in r["history"])
        spent += int(r["evaluations"])
        rounds.append({"evaluations": int(r["evaluations"]), "cost": float(r["cost"]), "seconds": float(r["seconds"])})
        if best is None or r["cost"] < best.record["cost"]:
            best = res
        _, pose, trans = space.split(best.x)
    rec = dict(best.record)
    x, verts = best.x, best.vertices
    n_polish = int(round(config.polish * config.evaluations))
    n_contour = int(config.contour_iterations)
    if n_polish > 0 or n_contour > 0:
        fns, liks = level_costs(model, likelihoods, space)
        lv = int(config.finish_level)
        own = lv != 2  # below the full level the finish has its own first cost; at it, the rounds' score
        c1 = float(fns[lv](x[None])[0]) if own else float(rec["cost"])
        if own:
            history.append([spent + 1, c1, lv])
            spent += 1
        active = space.free(beta is not None)
        scale = refine_steps(space) * np.where(space.mask("shape"), config.cma_shape_scale, 1.0)
        xc, cc = x, c1
        if n_contour > 0:
            views = contour_views(liks[lv]) if getattr(liks[lv], "observed", None) is not None else None
            cr = contour_refine_state(model, liks[lv], liks[2], space, fns[lv], xc, cc, scale, active, n_contour,
                                      config.contour_prior, progress=progress, views=views,
                                      lowres_jacobian=config.lowres_jacobian)
            if cr is not None:
                history.extend([spent + e, float(c), lv] for e, c in cr.history)
                spent += cr.evaluations
                rec["contour"] = {"evaluations": cr.evaluations, "iterations": cr.iterations,
                                  "gain": float(cc - cr.cost), "twin": False}
                xc, cc = cr.x, cr.cost
                tw = twin_state(model, space, x) if config.contour_twin else None
                if tw is not None:  # the front/back twin of the rounds' result, through the same steps
                    tw = np.clip(tw, space.lower, space.upper)
                    ct = float(fns[lv](tw[None])[0])
                    tr = contour_refine_state(model, liks[lv], liks[2], space, fns[lv], tw, ct, scale, active,
                                              n_contour, config.contour_prior, progress=progress, views=views,
                                              lowres_jacobian=config.lowres_jacobian)
                    spent += 1 + tr.evaluations
                    rec["contour"]["evaluations"] += 1 + tr.evaluations
                    if tr.cost < cc:
                        history.extend([spent - tr.evaluations + e, float(c), lv] for e, c in tr.history
                                       if c < cc)
                        rec["contour"].update(gain=float(c1 - tr.cost), twin=True)
                        xc, cc = tr.x, tr.cost
        if n_polish > 0:
            basis = compensated_shape_basis(model, space, xc, scale, active) if config.cma_compensate else None
            rr = cma_search(fns[lv], xc, cc, scale, space.lower, space.upper, n_polish, rng,
                            sigma=config.cma_sigma, popsize=config.cma_popsize, active=active, progress=progress,
                            basis=basis)
            history.extend([spent + e, float(c), lv] for e, c in rr.history)
            spent += rr.evaluations
            rec["polish"] = {"evaluations": rr.evaluations, "gain": float(cc - rr.cost)}
            xc, cc = rr.x, rr.cost
        kept, scored = False, cc < c1 and own  # at the full level cc is already the full cost
        if cc < c1:
            cf = cc
            if scored:
                cf = float(fns[2](xc[None])[0])
                spent += 1
                history.append([spent, cf, 2])
            if cf < rec["cost"]:
                verts, state = state_record(model, liks[2], space, xc, cf)
                rec.update(state)
                x, kept = xc, True
        # the block's scoring evaluations (the medium cost first, the full-resolution check; none
        # at the full level) go to the polish's count, or to the contour refinement's without one
        last = "polish" if "polish" in rec else "contour"
        if last in rec:
            rec[last]["evaluations"] += int(own) + int(scored)
        for key in ("contour", "polish"):
            if key in rec:
                rec[key]["kept"] = kept
    rec.update(init_cost=first_init, evaluations=spent, seconds=float(time.perf_counter() - t0), history=history,
               rounds=rounds)
    return FrameFit(x=x, vertices=verts, record=rec)


def level_costs(model, likelihoods: Sequence, space: BodySpace) -> tuple[list, list]:
    """The three cost levels of a frame's fit: ([coarse, medium, fine] batch costs (N, D) -> (N,),
    [coarse, medium, fine] likelihoods).

    Given three likelihoods (coarse, medium, fine), the low-resolution mesh (``model.lowres``, if
    any) is drawn at the coarse and medium levels and the full mesh at the fine one; given two,
    they are (coarse, fine) and fine serves as medium; given one, it serves all levels.
    """
    liks = list(likelihoods)
    if len(liks) == 1:
        liks = liks * 3
    elif len(liks) == 2:
        liks = [liks[0], liks[1], liks[1]]
    fns = []
    for k in range(3):  # level k: 0 coarse (low mesh), 1 medium (low mesh), 2 fine (full mesh)
        mesh_model, bmap = level_model(model, liks[k], liks[2])
        fns.append(batch_cost(mesh_model, liks[k], space, beta_map=bmap))
    return fns, liks


def level_model(model, likelihood, fine_likelihood) -> tuple:
    """The model a level draws and its shape map, ``(model.lowres, lowres_beta_map(model))`` unless
    ``likelihood`` is ``fine_likelihood`` or there is no low-resolution model (then ``(model, None)``)."""
    low = getattr(model, "lowres", None)
    if low is None or likelihood is fine_likelihood:
        return model, None
    return low, lowres_beta_map(model)


def contour_refine_state(model, likelihood, fine_likelihood, space: BodySpace, cost_fn, x: np.ndarray, cost: float,
                         scale: np.ndarray, active: np.ndarray, iterations: int, prior_weight: float = 1.0,
                         progress=None, views=None, lowres_jacobian: bool = False):
    """:func:`scapecap.fit.contour.contour_refine` of state ``x`` (D,) at ``likelihood``'s level
    (``cost_fn``, its batch cost, as :func:`level_costs` builds it: the low-resolution mesh unless
    ``likelihood`` is ``fine_likelihood``), in ``scale`` units over the ``active`` dims, with the
    shape prior N(0, beta_std^2) at ``prior_weight`` squared pixels per squared std.

    ``views``: :func:`contour_views` of ``likelihood``, when already made (else made here).
    ``lowres_jacobian``: at the full level, take the finite-difference Jacobian from the
    low-resolution model's meshes mapped onto the full vertices (``model.lowres.upsample``)
    instead of full meshes (ignored when the level draws the low mesh or there is none).

    Returns the :class:`scapecap.fit.contour.ContourResult`, or None when the likelihood offers no
    observed silhouettes and renderer to work with (``observed`` and ``render``, as
    :class:`scapecap.render.cost.Likelihood`).
    """
    from scapecap.fit.contour import contour_refine

    if getattr(likelihood, "observed", None) is None or not hasattr(likelihood, "render") or iterations <= 0:
        return None
    mesh_model, bmap = level_model(model, likelihood, fine_likelihood)

    def meshes(xs):  # (N, D) -> (N, V, 3), the meshes cost_fn draws
        b, p, t = space.split(np.atleast_2d(xs))
        return mesh_model.meshes(b if bmap is None else b @ bmap.T, p, t)

    jacobian = None
    low = getattr(model, "lowres", None)
    if lowres_jacobian and mesh_model is model and getattr(low, "bary_faces", None) is not None:
        lmap = lowres_beta_map(model)

        def jacobian(xs):  # (N, D) -> (N, V, 3): low-resolution meshes on the full vertices
            b, p, t = space.split(np.atleast_2d(xs))
            return low.upsample(low.meshes(b if lmap is None else b @ lmap.T, p, t))

    views = contour_views(likelihood) if views is None else views
    prior_std = np.concatenate([space.beta_std, np.full(space.dim - space.n_betas, np.inf)])
    return contour_refine(cost_fn, meshes, likelihood.render, views, x, cost, scale, space.lower, space.upper, active,
                          iterations=iterations, prior_std=prior_std, prior_weight=prior_weight, progress=progress,
                          jacobian_fn=jacobian)


def contour_views(likelihood) -> list:
    """The observed silhouettes of ``likelihood``'s active views prepared for the contour steps
    (:func:`scapecap.fit.contour.view_data`: signed distance field, boundary points, normals)."""
    from scapecap.fit.contour import view_data

    obs = likelihood.observed
    return [view_data(obs.cameras[i], obs.masks[i]) for i in likelihood.views]


def state_record(model, likelihood, space: BodySpace, x: np.ndarray, cost: float) -> tuple[np.ndarray, dict]:
    """The posed full-resolution mesh (V, 3) float32 of state ``x`` (D,) and its record fields:
    betas, pose, pose_names, translation, joints (meters, world frame), cost (``cost``, as given)
    and the silhouette precision and recall of ``likelihood`` (the full-resolution one)."""
    b, p, t = space.split(x)
    verts = np.asarray(model.mesh(b, p, t), dtype=np.float32)
    pr = likelihood.precision_recall(verts)
    return verts, {"betas": b.tolist(), "pose": p.tolist(),
                   "pose_names": list(space.names[space.n_betas:space.n_betas + space.n_dof]),
                   "translation": t.tolist(), "joints": named_joints(model, b, p, t), "cost": float(cost),
                   "precision": float(pr.get("precision", np.nan)), "recall": float(pr.get("recall", np.nan))}


def fit_round(model, likelihoods: Sequence, init_pose, init_translation, rng: np.random.Generator,
              config: FitConfig = FitConfig(), beta=None, frame: str = "", stages=None,
              progress: Callable[[int], None] | None = None) -> FrameFit:
    """One search for shape and pose of a frame (the module docstring's schedule;
    ``config.rounds`` is not read here).

    Parameters
    ----------
    model : the body model (full resolution; ``model.lowres`` is used for level 0 if present).
    likelihoods : (coarse, medium, fine) likelihood objects: medium on the low-res faces at
        :func:`search_scale`'s per-camera scales, coarse at ``config.coarse_scale`` times those,
        fine on the full faces at scale 1. Given two, they are (coarse, fine) and fine serves as
        medium; given one, it serves all levels (and the full model is used everywhere).
    init_pose : (P,) radians, the tracked pose. init_translation : (3,) meters.
    rng : np.random.Generator.
    beta : (B,) or None; if given the shape is fixed to it (``--shared-shape``).
    stages : list of Stage or None (``default_stages``).
    progress : callable(evaluations) or None.

    Returns
    -------
    FrameFit, whose record holds format_version, frame, betas, pose, translation, joints, cost,
    precision, recall, evaluations, seconds, history [[evaluations, cost, level], ...] (the
    convergence curve), init_cost and refine details.
    """
    t0 = time.perf_counter()
    space = body_space(model)
    cost_fns, liks = level_costs(model, likelihoods, space)
    fixed = beta is not None
    beta0 = np.zeros(space.n_betas) if beta is None else np.asarray(beta, dtype=np.float64).reshape(space.n_betas)
    x0 = space.join(beta0, init_pose, init_translation)
    lower, upper = space.lower.copy(), space.upper.copy()
    if fixed:
        sm = space.mask("shape")
        lower[sm] = upper[sm] = beta0
    std0 = initial_std(space, config)
    grid_n = config.shape_grid ** 2 if (not fixed and config.shape_grid > 1) else 0
    if stages is None:
        # the budget covers the grid and the 3 scoring evaluations too
        budget = max(int(config.evaluations) - grid_n - 3, 4 * config.particles)
        stages, refine_budget = default_stages(space, replace(config, evaluations=budget), fixed_shape=fixed)
    else:
        refine_budget = int(round(config.evaluations * config.refine_fraction)) if config.refine else 0
    prior_std = np.where(space.mask("shape"), np.concatenate([space.beta_std, np.zeros(space.dim - space.n_betas)]),
                         np.inf)
    if fixed:
        prior_std = np.full(space.dim, np.inf)
    init_cost = float(cost_fns[2](x0[None])[0])
    extra = 1
    if grid_n:
        x0, _, n = shape_grid_search(cost_fns[0], space, x0, shape_directions(model), config.shape_grid_extent,
                                     config.shape_grid)
        extra += n
    history = [[1, init_cost, 2]]

    def search(start, stage_list):
        nonlocal extra
        r = importance_search(cost_fns, start, std0, lower, upper, stage_list, rng, prior_mean=np.zeros(space.dim),
                              prior_std=prior_std, survival=config.survival, progress=progress)
        history.extend([int(e) + extra, float(c), int(lv)] for e, c, lv in r.history)
        extra += r.evaluations
        return r

    twin = twin_state(model, space, x0) if config.twin else None
    if twin is not None and stages:
        # front/back: short first stages from the tracked state and from its twin; the better goes on
        # (at least one iteration each, so a tiny budget may get one iteration more)
        m = max(1, min(int(config.twin_stages), len(stages)))
        probe = [replace(st, iterations=max(1, st.iterations // 3)) for st in stages[:m]]
        mark = len(history)
        probes = [search(s0, probe) for s0 in (x0, np.clip(twin, lower, upper))]
        ends = [(r.best, r.cost) for r in probes]
        if config.twin_limbs and config.scan_arms:  # each start with its limbs put right first
            ends = []
            for r in probes:
                xs_, cs_, na, _ = arm_scan(cost_fns[r.level], cost_fns[min(r.level + 1, 2)], model, space, r.best,
                                           r.cost, progress, limb_grids(config))
                extra += na
                ends.append((xs_, cs_))
        x0 = min(ends, key=lambda e: e[1])[0]
        for h in history[mark:]:  # the convergence curve: best so far over both probes, per level
            h[1] = min(h[1], min(g[1] for g in history[mark:] if g[0] <= h[0] and g[2] == h[2]))
        rest = [replace(st, iterations=st.iterations - 2 * pr.iterations) for st, pr in zip(stages[:m], probe)]
        stages = [st for st in rest if st.iterations > 0] + list(stages[m:])
    names = [st.name for st in stages]
    if config.scans > 0 and config.scan_before in names and names.index(config.scan_before) > 0:
        k = names.index(config.scan_before)
        r0 = search(x0, stages[:k])
        xs, cs = r0.best, r0.cost
        if config.scan_arms:  # on top of the budget (out of the next stage it cost more than it won)
            xs, cs, na, hist = arm_scan(cost_fns[r0.level], cost_fns[min(r0.level + 1, 2)], model, space, xs, cs,
                                        progress, limb_grids(config))
            history.extend([extra + e, c, r0.level] for e, c in hist)
            extra += na
        x0, _, n, hist = chain_scans(cost_fns[r0.level], model, space, xs, cs, config.scans,
                                     config.scan_width, config.scan_points, config.scan_lengths and not fixed,
                                     progress)
        history.extend([extra + e, c, r0.level] for e, c in hist)
        extra += n
        # the chain scans' evaluations come out of the next stage
        left = max(1, stages[k].iterations - n // max(stages[k].particles, 1))
        stages = [replace(stages[k], iterations=left)] + list(stages[k + 1:])
    res = search(x0, stages)
    evaluations = extra
    x, cost = res.best, res.cost
    if res.level != 1:
        cost = float(cost_fns[1](x[None])[0])
        evaluations += 1
        history.append([evaluations, cost, 1])
    refine_info = {"evaluations": 0, "gain": 0.0, "kept": False, "stopped": "off"}
    if refine_budget > 0:
        # the rate the stochastic search was achieving in its last stage, per evaluation
        last = [h for h in history if h[2] == 1]
        rate = max((last[0][1] - last[-1][1]) / max(last[-1][0] - last[0][0], 1), 0.0) if len(last) > 1 else 0.0
        active = space.free(fixed)
        steps = refine_steps(space)
        dirs = compensated_directions(model, space, x) if config.compensated_moves else None
        rr = pattern_search(cost_fns[1], x, cost, steps, lower, upper, refine_budget, active=active,
                            min_steps=steps / 8.0, min_gain_per_evaluation=rate * config.refine_min_rate,
                            directions=dirs, direction_steps=0.1, progress=progress)
        for e, c in rr.history:
            history.append([evaluations + e, float(c), 1])
        evaluations += rr.evaluations
        kept = rr.cost < cost
        refine_info = {"evaluations": rr.evaluations, "gain": float(cost - rr.cost), "kept": bool(kept),
                       "stopped": rr.stopped, "search_rate_per_evaluation": rate}
        if kept:
            x, cost = rr.x, rr.cost
    search_cost = cost
    # full resolution at the end: the cost of the result, and an optional short polish
    cost = float(cost_fns[2](x[None])[0])
    evaluations += 1
    history.append([evaluations, cost, 2])
    if config.full_refine > 0:
        steps = refine_steps(space) / 4.0
        active = space.free(fixed)
        rr = pattern_search(cost_fns[2], x, cost, steps, lower, upper, int(config.full_refine), active=active,
                            progress=progress)
        for e, c in rr.history:
            history.append([evaluations + e, float(c), 2])
        evaluations += rr.evaluations
        if rr.cost < cost:
            x, cost = rr.x, rr.cost
    verts, state = state_record(model, liks[2], space, x, cost)
    record = {
        "format_version": FORMAT_VERSION,
        "frame": frame,
        **state,
        "init_cost": init_cost,
        "search_cost": float(search_cost),
        "evaluations": int(evaluations),
        "seconds": float(time.perf_counter() - t0),
        "shared_shape": bool(fixed),
        "refine": refine_info,
        "history": history,
    }
    return FrameFit(x=x, vertices=verts, record=record)
