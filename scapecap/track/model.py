"""The cylinder body model of the tracker: cone geometry + the SCAPE model's skeleton.

The state searched by the tracker is ``s = (pose, T)``: the P = 35 joint angles of
:mod:`scapecap.body.skeleton` (radians, the same parametrization as the SCAPE model, so a
tracked pose initializes the SCAPE fit directly) followed by the translation T (3, meters: the
displacement of the pelvis pivot from its rest position). A state vector is therefore
``(P + 3,)``; batches are ``(N, P + 3)``.

The cones are fitted (:func:`scapecap.track.cylinders.geometry_from_mesh`) to the rest mesh of
the SCAPE mean shape when the SCAPE model is installed, else to MakeHuman's default body (the
template the SCAPE model is learned on).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from scapecap.body import skeleton as sk
from scapecap.track.cylinders import DEFAULT_SIDES, CylinderGeometry, geometry_from_mesh, pose_points, posed_segments

N_POSE = sk.N_POSE
STATE_DIM = N_POSE + 3
#: Pose angles that barely change a cylinder silhouette: kept at their starting value by the search.
FROZEN_DOFS = ("l_elbow_twist", "r_elbow_twist", "l_wrist_flex", "l_wrist_dev", "r_wrist_flex", "r_wrist_dev",
               "l_ankle_inv", "r_ankle_inv")


@dataclass(frozen=True)
class CylinderBody:
    """Cylinder body on the 15-part skeleton.

    Attributes
    ----------
    geometry : CylinderGeometry
        Rest-pose cones, one per part (``skeleton.PART_NAMES`` order).
    joints_rest : (15, 3) float64, meters, world frame: part pivots in the rest pose.
    named_rest : (15, 3) float64: the named joints (``skeleton.JOINT_NAMES``) in the rest pose.
    sides : int, sides of each cone's mesh.
    """

    geometry: CylinderGeometry
    joints_rest: np.ndarray
    named_rest: np.ndarray
    sides: int = DEFAULT_SIDES
    _mesh: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        for key in ("joints_rest", "named_rest"):
            v = np.asarray(getattr(self, key), dtype=np.float64)
            if v.shape != (sk.N_PARTS, 3):
                raise ValueError(f"{key} must be ({sk.N_PARTS}, 3); got {v.shape}")
            object.__setattr__(self, key, v)
        if self.geometry.parts != sk.N_PARTS:
            raise ValueError(f"geometry must have {sk.N_PARTS} parts; got {self.geometry.parts}")
        object.__setattr__(self, "_mesh", self.geometry.template(self.sides))

    # ------------------------------------------------------------------ construction
    @classmethod
    def default(cls, sides: int = DEFAULT_SIDES) -> "CylinderBody":
        """Cones fitted to the SCAPE mean shape (or MakeHuman's default body, see module docstring)."""
        geometry, joints, named = _default_parts()
        return cls(geometry, joints, named, sides)

    def scaled(self, factor: float) -> "CylinderBody":
        """The body scaled uniformly about the floor point below its rest pelvis (e.g. to a subject's height)."""
        o = np.array([self.joints_rest[0, 0], self.joints_rest[0, 1], 0.0])
        return CylinderBody(self.geometry.scaled(factor, o), o + factor * (self.joints_rest - o),
                            o + factor * (self.named_rest - o), self.sides)

    def widened(self, factor: float) -> "CylinderBody":
        """The body with every cone's radii multiplied by ``factor`` (lengths and joints unchanged)."""
        g = self.geometry
        return CylinderBody(CylinderGeometry(g.names, g.a, g.b, factor * g.radii, g.e1), self.joints_rest,
                            self.named_rest, self.sides)

    # ------------------------------------------------------------------ state
    @property
    def faces(self) -> np.ndarray:
        """(F, 3) int32 triangles of the cone mesh (outward counter-clockwise)."""
        return self._mesh[1]

    @property
    def rest_vertices(self) -> np.ndarray:
        return self._mesh[0]

    @property
    def height(self) -> float:
        """Top of the rest mesh above the floor, meters."""
        return float(self._mesh[0][:, 2].max())

    @staticmethod
    def split(states: np.ndarray):
        """``(..., P + 3)`` states -> pose ``(..., P)``, translation ``(..., 3)``."""
        s = np.asarray(states, dtype=np.float64)
        if s.shape[-1] != STATE_DIM:
            raise ValueError(f"state must be (..., {STATE_DIM}) (pose {N_POSE} + translation 3); got {s.shape}")
        return s[..., :N_POSE], s[..., N_POSE:]

    @staticmethod
    def join(pose, translation) -> np.ndarray:
        return np.concatenate([np.asarray(pose, dtype=np.float64), np.asarray(translation, dtype=np.float64)], axis=-1)

    def translation_for(self, pelvis_xy, pelvis_z: float | None = None) -> np.ndarray:
        """T that puts the pelvis pivot at ``pelvis_xy`` (2,) (and height ``pelvis_z``; default: rest height)."""
        z = self.joints_rest[0, 2] if pelvis_z is None else pelvis_z
        return np.array([pelvis_xy[0], pelvis_xy[1], z]) - self.joints_rest[0]

    def state_bounds(self):
        """(lower, upper) (P + 3,): joint limits of the skeleton, +-inf for T."""
        lim = sk.pose_limits()
        lo = np.concatenate([lim[:, 0], np.full(3, -np.inf)])
        hi = np.concatenate([lim[:, 1], np.full(3, np.inf)])
        return lo, hi

    def forward(self, states):
        """Part rotations (..., 15, 3, 3) and pivots (..., 15, 3) of states (..., P + 3)."""
        pose, T = self.split(states)
        return sk.forward_kinematics(pose, self.joints_rest, T)

    def vertices(self, states) -> np.ndarray:
        """(..., V, 3) float64 posed cone-mesh vertices, meters, world frame."""
        G, C = self.forward(states)
        v, _, part = self._mesh
        return pose_points(v, part, self.joints_rest, G, C)

    def segments(self, states) -> np.ndarray:
        """(..., 15, 2, 3) posed cone axis ends."""
        G, C = self.forward(states)
        return posed_segments(self.geometry, self.joints_rest, G, C)

    def joints(self, states) -> np.ndarray:
        """(..., 15, 3) named joints (``skeleton.JOINT_NAMES`` order), meters, world frame."""
        pose, T = self.split(states)
        return sk.named_joints(pose, self.joints_rest, self.named_rest, T)

    def joints_dict(self, state) -> dict:
        """Named joints of one state as ``{name: [x, y, z]}`` (DESIGN.md names)."""
        j = self.joints(state)
        return {n: [float(x) for x in j[i]] for i, n in enumerate(sk.JOINT_NAMES)}


@functools.lru_cache(maxsize=1)
def _default_parts():
    mesh = _scape_mean()
    if mesh is None:
        mesh = _makehuman_default()
    verts, labels, joints, named = mesh
    geometry = geometry_from_mesh(verts, labels, sk.PART_NAMES, joints, sk.PART_PARENTS)
    return geometry, joints, named


def _scape_mean():
    """(vertices, part labels, joints_rest, named_rest) of the SCAPE mean shape, or None."""
    try:
        from scapecap.body.model import ScapeModel
    except ImportError:
        return None
    try:
        model = ScapeModel.load()
    except Exception:  # no model file installed yet: fall back to the template body
        return None
    try:
        return _from_scape(model)
    except (AttributeError, TypeError, ValueError):
        return None


def _from_scape(model):
    beta = np.zeros(int(model.n_betas))
    verts = np.asarray(model.tpose(beta), dtype=np.float64)
    labels = np.asarray(model.part_labels)
    rows = np.asarray(model.rest_joints(beta), dtype=np.float64).reshape(-1, 3)
    joints = rows[: sk.N_PARTS]
    if rows.shape[0] >= 2 * sk.N_PARTS:
        named = rows[sk.N_PARTS: 2 * sk.N_PARTS]
    else:
        named = np.asarray(model.joints(beta, np.zeros(N_POSE), np.zeros(3)), dtype=np.float64)
    if joints.shape != (sk.N_PARTS, 3) or named.shape != (sk.N_PARTS, 3) or labels.shape != (len(verts),):
        raise ValueError("unexpected SCAPE model shapes")
    return verts, labels, joints, named


def _makehuman_default():
    from scapecap.body import assets, bodies

    v = bodies.default_body()
    joints, named = sk.rest_joints(v)
    return v[: assets.N_BODY_VERTICES], sk.vertex_parts(), joints, named
