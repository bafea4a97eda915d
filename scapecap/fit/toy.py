"""A tiny articulated stand-in with the body model's API, for tests of the fit machinery.

Six closed capsules (torso, head, two arms, two legs) on a three-level tree. Shape: 2
coefficients (beta0 scales the height, beta1 the width, 4 % per unit). Pose: 7 angles
(``root_twist`` about +Z, ``torso_flex``, ``l/r_shoulder_abd``, ``l/r_hip_flex``,
``l_knee_flex`` on the left lower leg). T: translation of the pelvis, meters. It offers
``n_betas``, ``beta_std``, ``n_dof``, ``dof_names``, ``pose_limits``, ``faces``,
``meshes``, ``mesh``, ``joints``, ``joint_names``, ``tpose``, ``lowres`` like
``scapecap.body.model.ScapeModel``. Not a body model: only for tests and examples of the API.
"""

from __future__ import annotations

import numpy as np

from scapecap.fit.frame import JOINT_NAMES
from scapecap.geometry.rotations import rodrigues

DOF_NAMES = ("root_twist", "torso_flex", "l_shoulder_abd", "r_shoulder_abd", "l_hip_flex", "r_hip_flex",
             "l_knee_flex")
LIMITS = np.array([[-np.pi, np.pi], [-0.5, 0.8], [-0.3, 2.0], [-0.3, 2.0], [-0.5, 1.5], [-0.5, 1.5],
                   [0.0, 2.0]])


class ToyModel:
    """See the module docstring. ``count`` sets the capsules' tessellation (trimesh ``count``)."""

    def __init__(self, count=(12, 8), lowres_count=(8, 6)):
        import trimesh

        # (name, height, radius, centre of the capsule in rest pose)
        parts = [("torso", 0.5, 0.16, (0, 0, 1.15)), ("head", 0.12, 0.1, (0, 0, 1.58)),
                 ("l_arm", 0.55, 0.045, (0.3, 0, 1.1)), ("r_arm", 0.55, 0.045, (-0.3, 0, 1.1)),
                 ("l_leg", 0.75, 0.07, (0.11, 0, 0.47)), ("r_leg", 0.75, 0.07, (-0.11, 0, 0.47))]
        verts, faces, labels, off = [], [], [], 0
        for k, (_, h, r, c) in enumerate(parts):
            m = trimesh.creation.capsule(height=h, radius=r, count=list(count))
            v = np.asarray(m.vertices) + np.asarray(c, float)
            if k in (2, 3):  # arms hang along z in rest pose: keep
                pass
            verts.append(v)
            faces.append(np.asarray(m.faces) + off)
            labels.append(np.full(len(v), k))
            off += len(v)
        self.template = np.concatenate(verts)
        self.faces = np.concatenate(faces).astype(np.int32)
        self.part_labels = np.concatenate(labels)
        self.pelvis = np.array([0.0, 0.0, 0.9])
        self.pivots = {"torso": np.array([0, 0, 0.9]), "l_arm": np.array([0.3, 0, 1.4]),
                       "r_arm": np.array([-0.3, 0, 1.4]), "l_leg": np.array([0.11, 0, 0.9]),
                       "r_leg": np.array([-0.11, 0, 0.9]), "l_knee": np.array([0.11, 0, 0.47])}
        self.n_betas = 2
        self.beta_std = np.ones(2)
        self.n_dof = len(DOF_NAMES)
        self.dof_names = list(DOF_NAMES)
        self.pose_limits = LIMITS.copy()
        self.joint_names = list(JOINT_NAMES)
        self.n_vertices = len(self.template)
        self.lowres = ToyModel(lowres_count, None) if lowres_count is not None else None

    # shape: scale about the floor / the vertical axis
    def _shaped(self, beta):
        b = np.asarray(beta, float)
        sz, sxy = 1 + 0.04 * b[0], 1 + 0.04 * b[1]
        return np.array([sxy, sxy, sz])

    def _pose_points(self, pts, labels, beta, pose, T):
        """Rest points (M, 3) with part labels (-1 = named joint of the torso) -> posed (M, 3)."""
        s = self._shaped(beta)
        p = pts * s
        piv = {k: v * s for k, v in self.pivots.items()}
        out = p.copy()
        R_root = rodrigues(np.array((0, 0, 1), float), pose[0])
        R_torso = R_root @ rodrigues(np.array((1, 0, 0), float), -pose[1])
        pel = self.pelvis * s
        # torso, head, arms move with the torso flexion (about the pelvis)
        for k in (0, 1, 2, 3):
            m = labels == k
            q = p[m]
            if k == 2:
                q = (rodrigues(np.array((0, 1, 0), float), -pose[2]) @ (q - piv["l_arm"]).T).T + piv["l_arm"]
            if k == 3:
                q = (rodrigues(np.array((0, 1, 0), float), pose[3]) @ (q - piv["r_arm"]).T).T + piv["r_arm"]
            out[m] = (R_torso @ (q - pel).T).T + pel
        for k, side, dof in ((4, "l_leg", 4), (5, "r_leg", 5)):
            m = labels == k
            q = p[m]
            if k == 4:  # knee: below the knee pivot, bend backwards
                below = q[:, 2] < piv["l_knee"][2]
                Rk = rodrigues(np.array((1, 0, 0), float), pose[6])
                q[below] = (Rk @ (q[below] - piv["l_knee"]).T).T + piv["l_knee"]
            Rh = rodrigues(np.array((1, 0, 0), float), -pose[dof])
            q = (Rh @ (q - piv[side]).T).T + piv[side]
            out[m] = (R_root @ (q - pel).T).T + pel
        return out + np.asarray(T, float)

    def mesh(self, beta, pose, translation):
        """(V, 3) float32, meters, world frame."""
        return self._pose_points(self.template, self.part_labels, beta, pose, translation).astype(np.float32)

    def meshes(self, betas, poses, translations):
        """(B, V, 3) float32."""
        return np.stack([self.mesh(b, p, t) for b, p, t in zip(betas, poses, translations)])

    def joints(self, beta, pose, translation):
        """(15, 3) joint centres in ``joint_names`` order (rough, for the API)."""
        rest = {"pelvis": (0, 0, 0.9), "neck": (0, 0, 1.45), "head": (0, 0, 1.58),
                "l_shoulder": (0.3, 0, 1.4), "r_shoulder": (-0.3, 0, 1.4), "l_elbow": (0.3, 0, 1.15),
                "r_elbow": (-0.3, 0, 1.15), "l_wrist": (0.3, 0, 0.88), "r_wrist": (-0.3, 0, 0.88),
                "l_hip": (0.11, 0, 0.9), "r_hip": (-0.11, 0, 0.9), "l_knee": (0.11, 0, 0.47),
                "r_knee": (-0.11, 0, 0.47), "l_ankle": (0.11, 0, 0.1), "r_ankle": (-0.11, 0, 0.1)}
        lab = {"pelvis": 0, "neck": 0, "head": 1, "l_shoulder": 2, "r_shoulder": 3, "l_elbow": 2, "r_elbow": 3,
               "l_wrist": 2, "r_wrist": 3, "l_hip": 4, "r_hip": 5, "l_knee": 4, "r_knee": 5, "l_ankle": 4,
               "r_ankle": 5}
        pts = np.array([rest[n] for n in JOINT_NAMES], float)
        labels = np.array([lab[n] for n in JOINT_NAMES])
        return self._pose_points(pts, labels, beta, pose, translation)

    def tpose(self, beta):
        """Rest mesh (V, 3) of a shape (arms down; the toy has no T-pose of its own)."""
        return self.mesh(beta, np.zeros(self.n_dof), np.zeros(3))


def load_model(model_path=None):
    """The body model a ``--model`` option names: ``'toy'`` (this module's test stand-in) or a
    SCAPE model file (None: the embedded default, :meth:`scapecap.body.model.ScapeModel.load`)."""
    if model_path == "toy":
        return ToyModel()
    from scapecap.body.model import ScapeModel

    return ScapeModel.load(model_path)
