"""The synthetic subject: a held-out MakeHuman body, posed by the rig's linear blend skinning.

Frames and units: DESIGN.md (meters, world frame, +Z up, floor z = 0, subject facing -Y at rest).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scapecap.body import assets, bodies, lbs, skeleton


@dataclass(frozen=True, eq=False)
class Subject:
    """A body ready to pose.

    Attributes
    ----------
    params : bodies.BodyParams
        Macro parameters and local modifiers.
    vertices_rest : (V, 3) float64, meters, world frame: the body group (V = 13380), A-pose rest on z = 0.
    faces : (F, 3) int64, F = 26756, outward-facing.
    part_of_vertex : (V,) int64, index into ``skeleton.PART_NAMES``.
    joints_rest : (15, 3) float64, part pivots (``skeleton.PART_NAMES`` order).
    named_rest : (15, 3) float64, named joints (``skeleton.JOINT_NAMES`` order).
    tpose : (P,) float64, the pose vector of this body's T-pose.
    """

    params: object
    vertices_rest: np.ndarray
    faces: np.ndarray
    part_of_vertex: np.ndarray
    joints_rest: np.ndarray
    named_rest: np.ndarray
    tpose: np.ndarray

    @property
    def part_names(self) -> tuple:
        return skeleton.PART_NAMES

    def posed(self, pose: np.ndarray, translation=None) -> tuple[np.ndarray, np.ndarray]:
        """Pose the body.

        pose : (P,) float radians; translation : (3,) float meters (pelvis displacement).

        Returns
        -------
        vertices : (V, 3) float64, meters, world frame.
        joints : (15, 3) float64, named joints (``skeleton.JOINT_NAMES`` order), meters, world frame.
        """
        v = lbs.pose_body(self.vertices_rest, pose, translation, joints_rest=self.joints_rest)
        j = skeleton.named_joints(pose, self.joints_rest, self.named_rest, translation)
        return v, j


#: Standing heights (meters) a synthetic subject is drawn within (redrawn otherwise).
HEIGHT_RANGE_M = (1.5, 1.95)


def make_subject(rng: np.random.Generator, height_range_m=HEIGHT_RANGE_M, candidates: int = 6) -> Subject:
    """A random adult body that is not in the SCAPE training set (``sample_adult(kind='heldout')``).

    ``candidates`` bodies are drawn at once; the first whose rest height lies in
    ``height_range_m`` is kept (else the one closest to the range), so that takes show typical
    adult studio subjects.
    """
    params_list = [bodies.sample_adult(rng, kind="heldout") for _ in range(int(candidates))]
    allvs = bodies.body_vertices(params_list)  # (N, 19158, 3)
    h = allvs[:, : assets.N_BODY_VERTICES, 2].max(axis=1)
    miss = np.maximum(height_range_m[0] - h, 0) + np.maximum(h - height_range_m[1], 0)
    k = int(np.flatnonzero(miss == 0)[0]) if np.any(miss == 0) else int(np.argmin(miss))
    params, allv = params_list[k], allvs[k]
    joints, named = skeleton.rest_joints(allv)
    n = assets.N_BODY_VERTICES
    return Subject(
        params=params,
        vertices_rest=allv[:n].copy(),
        faces=np.asarray(assets.base_mesh().body_faces, dtype=np.int64),
        part_of_vertex=np.asarray(skeleton.vertex_parts(), dtype=np.int64),
        joints_rest=joints,
        named_rest=named,
        tpose=skeleton.tpose_angles(joints),
    )


def height_and_span(subject: Subject) -> tuple[float, float, np.ndarray]:
    """Height (floor to top of head) and arm span (fingertip to fingertip) in the T-pose, meters.

    Returns (height_m, arm_span_m, tpose_vertices (V, 3) standing on z = 0).
    """
    v, _ = subject.posed(subject.tpose)
    v = v - [0.0, 0.0, v[:, 2].min()]
    hands = np.isin(subject.part_of_vertex, [skeleton.PART_NAMES.index("l_hand"), skeleton.PART_NAMES.index("r_hand")])
    span = float(v[hands, 0].max() - v[hands, 0].min())
    return float(v[:, 2].max()), span, v
