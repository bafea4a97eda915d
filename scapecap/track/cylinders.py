"""The cylinder body: one truncated elliptic cone per body part, posed rigidly by the skeleton.

Each of the 15 parts is a truncated cone with an elliptic cross-section, fixed to its part's
frame. In the rest pose (the skeleton's zero pose) cone ``p`` runs from ``a[p]`` to ``b[p]``
(meters, world frame); its cross-section at ``a`` has semi-axes ``radii[p, 0] = (r1, r2)`` along
``e1[p]`` and ``e2[p] = u × e1`` (``u`` the unit axis from a to b), at ``b`` ``radii[p, 1]``.
A posed point is ``x = R_p (x_rest - J_p) + J'_p`` with the part's world rotation ``R_p`` and
its joint centre ``J_p`` in the rest pose and ``J'_p`` posed (the skeleton's forward kinematics).

The mesh of the cones (``sides`` per cone, capped, outward counter-clockwise faces, every cone a
closed surface) is rendered with the same silhouette renderer as the SCAPE mesh.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Default number of sides of each cone.
DEFAULT_SIDES = 12
#: Percentiles of the vertices' axial coordinates that define a cone's ends.
END_PERCENTILES = (1.0, 99.0)
#: Percentile of the vertices' |coordinate| across the axis that gives a semi-axis.
RADIUS_PERCENTILE = 90.0


@dataclass(frozen=True)
class CylinderGeometry:
    """Rest-pose geometry of the cones (module docstring).

    Attributes
    ----------
    names : tuple of str, (P,) part names.
    a, b : (P, 3) float64, meters, world frame, rest pose: cone axis ends.
    radii : (P, 2, 2) float64, meters: [part, end (a, b), semi-axis (e1, e2)].
    e1 : (P, 3) float64, unit, perpendicular to the axis.
    """

    names: tuple
    a: np.ndarray
    b: np.ndarray
    radii: np.ndarray
    e1: np.ndarray

    def __post_init__(self):
        p = len(self.names)
        for key, shape in (("a", (p, 3)), ("b", (p, 3)), ("radii", (p, 2, 2)), ("e1", (p, 3))):
            v = np.asarray(getattr(self, key), dtype=np.float64)
            if v.shape != shape:
                raise ValueError(f"{key} must be {shape}; got {v.shape}")
            object.__setattr__(self, key, v)
        u = self.axes
        e1 = self.e1 - np.sum(self.e1 * u, axis=1, keepdims=True) * u
        n = np.linalg.norm(e1, axis=1, keepdims=True)
        if np.any(n < 1e-9):
            raise ValueError("e1 must not be parallel to a cone's axis")
        object.__setattr__(self, "e1", e1 / n)

    @property
    def parts(self) -> int:
        return len(self.names)

    @property
    def axes(self) -> np.ndarray:
        """(P, 3) unit axis directions a -> b."""
        d = self.b - self.a
        n = np.linalg.norm(d, axis=1, keepdims=True)
        if np.any(n < 1e-9):
            raise ValueError("a cone has zero length")
        return d / n

    @property
    def lengths(self) -> np.ndarray:
        return np.linalg.norm(self.b - self.a, axis=1)

    @property
    def mean_radius(self) -> np.ndarray:
        """(P,) mean of the four semi-axes, meters (used by the interpenetration penalty)."""
        return self.radii.reshape(self.parts, 4).mean(axis=1)

    def scaled(self, factor: float, origin=(0.0, 0.0, 0.0)) -> "CylinderGeometry":
        """The geometry scaled uniformly about ``origin`` (e.g. the floor point below the body)."""
        o = np.asarray(origin, dtype=np.float64)
        return CylinderGeometry(self.names, o + factor * (self.a - o), o + factor * (self.b - o),
                                factor * self.radii, self.e1)

    def template(self, sides: int = DEFAULT_SIDES):
        """Rest-pose triangle mesh of all cones.

        Returns
        -------
        vertices : (P * (2 sides + 2), 3) float64, meters, world frame.
        faces : (P * 4 sides, 3) int32, outward counter-clockwise.
        part : (V,) int, the part of each vertex.
        """
        if sides < 3:
            raise ValueError(f"sides must be >= 3; got {sides}")
        u, e1 = self.axes, self.e1
        e2 = np.cross(u, e1)
        th = 2 * np.pi * np.arange(sides) / sides
        c, s = np.cos(th), np.sin(th)
        verts, faces, part = [], [], []
        for p in range(self.parts):
            rings = []
            for end, centre in ((0, self.a[p]), (1, self.b[p])):
                r1, r2 = self.radii[p, end]
                rings.append(centre + np.outer(r1 * c, e1[p]) + np.outer(r2 * s, e2[p]))
            v = np.concatenate([rings[0], rings[1], self.a[p][None], self.b[p][None]])
            i = np.arange(sides)
            j = (i + 1) % sides
            ca, cb = 2 * sides, 2 * sides + 1
            f = np.concatenate([
                np.stack([i, j, sides + j], axis=1), np.stack([i, sides + j, sides + i], axis=1),  # side
                np.stack([np.full(sides, ca), j, i], axis=1),  # cap at a
                np.stack([np.full(sides, cb), sides + i, sides + j], axis=1),  # cap at b
            ])
            if _signed_volume(v, f) < 0:
                f = f[:, ::-1]
            faces.append(f + sum(len(x) for x in verts))
            verts.append(v)
            part.append(np.full(len(v), p))
        return np.concatenate(verts), np.concatenate(faces).astype(np.int32), np.concatenate(part)


def _signed_volume(v, f):
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.sum(np.einsum("ij,ij->i", a, np.cross(b, c))) / 6.0)


def pose_points(points_rest: np.ndarray, part: np.ndarray, joints_rest: np.ndarray, rotations: np.ndarray,
                joints: np.ndarray) -> np.ndarray:
    """Pose rest points rigidly with their parts.

    Parameters
    ----------
    points_rest : (V, 3) float, meters, world frame, rest pose.
    part : (V,) int, part of each point.
    joints_rest : (P, 3) float, joint centre of each part, rest pose.
    rotations : (..., P, 3, 3) float, world rotation of each part relative to the rest pose.
    joints : (..., P, 3) float, posed joint centres, meters, world frame.

    Returns
    -------
    (..., V, 3) float64: ``x = R_part (x_rest - J_rest_part) + J_part``.
    """
    local = np.asarray(points_rest, dtype=np.float64) - joints_rest[part]  # (V, 3)
    R = np.asarray(rotations)[..., part, :, :]  # (..., V, 3, 3)
    return np.einsum("...vij,vj->...vi", R, local) + np.asarray(joints)[..., part, :]  # R (x - J) + J'


def posed_segments(geometry: CylinderGeometry, joints_rest, rotations, joints):
    """(..., P, 2, 3) posed cone axis ends (a, b) for rotations (..., P, 3, 3) and joints (..., P, 3)."""
    pts = np.stack([geometry.a, geometry.b], axis=1).reshape(-1, 3)
    part = np.repeat(np.arange(geometry.parts), 2)
    out = pose_points(pts, part, np.asarray(joints_rest, dtype=np.float64), rotations, joints)
    return out.reshape(out.shape[:-2] + (geometry.parts, 2, 3))


def _ellipse_radii(d, e1, e2, pct):
    r1 = np.percentile(np.abs(d @ e1), pct) if len(d) else 0.0
    r2 = np.percentile(np.abs(d @ e2), pct) if len(d) else 0.0
    return r1, r2


def geometry_from_mesh(vertices: np.ndarray, part_labels: np.ndarray, names, joints_rest: np.ndarray,
                       parents, vertical_parts=("pelvis", "torso"), round_parts=None,
                       min_radius: float = 0.015) -> CylinderGeometry:
    """Fit one truncated elliptic cone per part to a rest-pose mesh (e.g. the SCAPE mean shape).

    Parameters
    ----------
    vertices : (V, 3) float, meters, world frame, rest pose.
    part_labels : (V,) int, part of each vertex (0..P-1).
    names : sequence of P part names.
    joints_rest : (P, 3) float, joint centre of each part (its pivot), rest pose.
    parents : (P,) int, parent part (-1 for the root).
    vertical_parts : names of parts whose axis is world +Z (pelvis, torso).
    round_parts : names of parts given circular cross-sections (default: every part not in
        ``vertical_parts`` and not a head, hand or foot).
    min_radius : float, meters, smallest semi-axis.

    Axis: +Z for ``vertical_parts``; the direction from the part's joint to its only child's joint
    for parts with one child (limbs); otherwise the principal axis of the part's vertices. The
    axis passes through the vertices' centroid; its ends are the 1st and 99th percentiles of the
    vertices' axial coordinates; each end's semi-axes are the 90th percentile of |coordinate|
    along e1 (world +X projected, or the second principal axis) and e2 over the vertices of
    that end's half of the part.
    """
    v = np.asarray(vertices, dtype=np.float64)
    labels = np.asarray(part_labels)
    names = tuple(names)
    parents = np.asarray(parents)
    j = np.asarray(joints_rest, dtype=np.float64)
    P = len(names)
    if v.ndim != 2 or v.shape[1] != 3 or labels.shape != (len(v),) or j.shape != (P, 3) or parents.shape != (P,):
        raise ValueError(f"need vertices (V, 3), part_labels (V,), joints_rest ({P}, 3), parents ({P},); got "
                         f"{v.shape}, {labels.shape}, {j.shape}, {parents.shape}")
    if round_parts is None:
        round_parts = [n for n in names if n not in vertical_parts and not any(k in n for k in ("head", "hand", "foot"))]
    A, B, radii, E1 = np.zeros((P, 3)), np.zeros((P, 3)), np.zeros((P, 2, 2)), np.zeros((P, 3))
    for p, name in enumerate(names):
        pts = v[labels == p]
        if len(pts) < 4:
            raise ValueError(f"part '{name}' has {len(pts)} vertices; need at least 4")
        c = pts.mean(axis=0)
        d = pts - c
        w, vec = np.linalg.eigh(d.T @ d)
        children = np.flatnonzero(parents == p)
        if name in vertical_parts:
            u = np.array([0.0, 0.0, 1.0])
        elif len(children) == 1 and np.linalg.norm(j[children[0]] - j[p]) > 1e-6:
            u = (j[children[0]] - j[p]) / np.linalg.norm(j[children[0]] - j[p])
        else:
            u = vec[:, -1]
            if u @ (c - j[p]) < 0:
                u = -u
        ref = np.array([1.0, 0.0, 0.0])
        if abs(ref @ u) > 0.9:
            ref = vec[:, -2]
        e1 = ref - (ref @ u) * u
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(u, e1)
        t = d @ u
        t0, t1 = np.percentile(t, END_PERCENTILES)
        A[p], B[p], E1[p] = c + t0 * u, c + t1 * u, e1
        mid = 0.5 * (t0 + t1)
        for end, sel in ((0, t <= mid), (1, t > mid)):
            perp = d[sel] - np.outer(t[sel], u)
            r1, r2 = _ellipse_radii(perp, e1, e2, RADIUS_PERCENTILE)
            if name in round_parts:
                r1 = r2 = 0.5 * (r1 + r2)
            radii[p, end] = max(r1, min_radius), max(r2, min_radius)
    return CylinderGeometry(names, A, B, radii, E1)
