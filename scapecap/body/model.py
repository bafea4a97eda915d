"""The learned SCAPE body model: loading, saving and mesh synthesis (paper eq. 4).

``ScapeModel`` holds the arrays of a model file and evaluates meshes from
``(beta, pose, translation)``; the maths lives in `scapecap.body.scape`.

A mesh is built in four steps (all batched over hypotheses):

1. rest joints of the shape: ``joints_rest(beta)``, regressed from the rest mesh of beta, which is
   affine in beta and precomputed per component at load time;
2. forward kinematics of the pose: part rotations ``R`` (P, 3, 3) and posed joints;
3. target edges ``e_t = R_p(t) D_t(beta) Q_t(R) dx_t`` (eq. 1; ``D = mu + U beta`` with mu the
   identity, ``Q dx`` from the linear pose regression), or in a "structured" model
   ``e_t = R_p(t) (D_t(beta) dx_t + o_t(R, beta))`` with the offsets o of
   `scape.fit_structured_pose_regression`; and the factorized solve of eq. 4;
4. placement: the mesh is translated so that its regressed root joint lies at the posed root
   joint plus ``translation``.

Units are meters; world frame +Z up (DESIGN.md). Pose vectors are the skeleton's joint angles
(radians, see ``model.dof_names`` and ``model.pose_limits``).
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from scapecap.errors import InputError
from scapecap.body import scape
from scapecap.geometry.rotations import rotvec_matrices

FORMAT_VERSION = 1
DEFAULT_PATH = Path(__file__).resolve().parent.parent / "data" / "scape_default.npz"

__all__ = ["ScapeModel", "AxisAngleKinematics", "MakeHumanKinematics", "DEFAULT_PATH", "FORMAT_VERSION"]




class AxisAngleKinematics:
    """A generic kinematic tree: one axis-angle (3 DOF) per part, relative to its parent.

    Used for models learned from user meshes on a non-MakeHuman skeleton and in tests.
    ``R_p = R_parent(p) exp([a_p]x)``; joint p (where part p hangs from its parent) moves
    rigidly with the parent: ``j_p = j_parent + R_parent (j_p^rest - j_parent^rest)``; the root
    joint stays at its rest position.

    Parameters
    ----------
    parents : (P,) int, -1 for the root (index 0), parents before children.
    """

    name = "axis_angle"

    def __init__(self, parents, part_names=None):
        self.parents = np.asarray(parents, dtype=np.int64)
        p = len(self.parents)
        self.part_names = list(part_names) if part_names is not None else [f"part{i}" for i in range(p)]
        self.joint_names = list(self.part_names)
        self.n_dof = 3 * p
        self.dof_names = [f"{n}_{a}" for n in self.part_names for a in "xyz"]
        self.lower = np.full(self.n_dof, -np.pi)
        self.upper = np.full(self.n_dof, np.pi)

    def forward_kinematics(self, pose, joints_rest):
        """Part rotations ``(..., P, 3, 3)`` and posed joints ``(..., P, 3)``."""
        pose = np.asarray(pose, dtype=np.float64)
        jr = np.asarray(joints_rest, dtype=np.float64)
        p = len(self.parents)
        local = rotvec_matrices(pose.reshape(pose.shape[:-1] + (p, 3)))
        rot = np.empty_like(local)
        jt = np.empty(np.broadcast_shapes(pose.shape[:-1], jr.shape[:-2]) + (p, 3))
        for i, par in enumerate(self.parents):
            if par < 0:
                rot[..., i, :, :] = local[..., i, :, :]
                jt[..., i, :] = jr[..., i, :]
            else:
                rot[..., i, :, :] = rot[..., par, :, :] @ local[..., i, :, :]
                d = jr[..., i, :] - jr[..., par, :]
                jt[..., i, :] = jt[..., par, :] + np.einsum("...ij,...j->...i", rot[..., par, :, :], d)
        return rot, jt


class MakeHumanKinematics:
    """The 15-part MakeHuman skeleton of `scapecap.body.skeleton` (35 joint angles)."""

    name = "makehuman15"

    def __init__(self):
        from scapecap.body import skeleton

        self._sk = skeleton
        self.parents = np.asarray(skeleton.PART_PARENTS)
        self.part_names = list(skeleton.PART_NAMES)
        self.joint_names = list(skeleton.JOINT_NAMES)
        self.named_joint_parts = np.asarray(skeleton.NAMED_JOINT_PART)
        self.n_dof = int(skeleton.N_POSE)
        self.dof_names = list(skeleton.POSE_NAMES)
        lim = skeleton.pose_limits()
        self.lower, self.upper = lim[:, 0], lim[:, 1]

    def forward_kinematics(self, pose, joints_rest):
        """Part rotations ``(..., 15, 3, 3)`` and posed pivots ``(..., 15, 3)`` (no translation)."""
        return self._sk.forward_kinematics(pose, joints_rest)


def _kinematics_from(arrays):
    """The kinematics object named in a model file."""
    name = str(arrays["kinematics"])
    parents = arrays["parents"]
    names = [str(s) for s in arrays["part_names"]]
    if name == "axis_angle":
        return AxisAngleKinematics(parents, names)
    if name == "makehuman15":
        return MakeHumanKinematics()
    raise InputError(f"model file: unknown kinematics {name!r}")


class ScapeModel:
    """A SCAPE body model (shape space, pose-deformation regression, fixed eq.-4 solver).

    Build with `ScapeModel.load` (a ``.npz`` model file) or `ScapeModel.from_arrays`.

    Attributes
    ----------
    faces : (F, 3) int32, triangles (sorted by body part).
    template : (V, 3) float32, meters, the template mesh in its rest pose.
    part_labels : (V,) int, body part of each vertex; ``face_parts`` (F,) per triangle.
    part_names, joint_names : list of str
    n_betas : int
    beta_mean, beta_std : (n_betas,) float, mean and standard deviation of the training
        bodies' coefficients: the shape prior is N(beta_mean, diag(beta_std^2)). beta = 0 is
        the template body (MakeHuman's default body), a plausible average adult; the PCA is
        of the deformations about it, so beta_mean is not zero.
    n_dof : int; pose_limits : (n_dof, 2) float radians, [lower, upper].
    lowres : ScapeModel or None, the decimated model (3000 triangles by default), with
        ``vertex_map`` (its vertices as indices of the full ones), ``bary_faces`` and
        ``bary_weights`` (each full vertex on a low-res triangle) and ``upsample``.
    metadata : dict
    """

    def __init__(self, arrays, kinematics=None):
        a = {k: arrays[k] for k in arrays}
        self._arrays = a
        self.metadata = json.loads(str(a["metadata"])) if "metadata" in a else {}
        self.template = np.asarray(a["template"], dtype=np.float32)
        self.faces = np.asarray(a["faces"], dtype=np.int32)
        self.part_labels = np.asarray(a["vertex_parts"], dtype=np.int64)
        self.face_parts = np.asarray(a["face_parts"], dtype=np.int64)
        self.parents = np.asarray(a["parents"], dtype=np.int64)
        self.part_names = [str(s) for s in a["part_names"]]
        self.kinematics = kinematics if kinematics is not None else _kinematics_from(a)
        self.n_vertices = len(self.template)
        self.n_faces = len(self.faces)
        self.n_parts = len(self.parents)
        self.root = int(np.nonzero(self.parents < 0)[0][0])
        if "pose_neighbors" in a:
            self.neighbors = [list(np.nonzero(row)[0]) for row in a["pose_neighbors"]]
        else:
            self.neighbors = scape.part_neighbors(self.parents)
        # pose regression blocks
        sizes = np.asarray(a["pose_coef_sizes"], dtype=np.int64)  # (P, 2) rows, cols
        flat = np.asarray(a["pose_coef"], dtype=np.float32)
        self._coefs, off = [], 0
        for r, c in sizes:
            self._coefs.append(flat[off : off + r * c].reshape(r, c))
            off += r * c
        # "structured": pose offsets sum_c F_c u_c(z) added to D dx, with z the first L shape
        # coefficients in prior standard deviations (scape.fit_structured_pose_regression)
        self.pose_model = str(a.get("pose_model", "linear"))
        self._zscale = np.asarray(a.get("pose_shape_scale", np.zeros(0)), dtype=np.float32)  # (L,)
        self.n_pose_shape_terms = len(self._zscale)
        if self.pose_model not in ("linear", "structured") or (self.pose_model == "linear" and len(self._zscale)):
            raise InputError(f"model file: pose_model {self.pose_model!r} with {len(self._zscale)} shape terms "
                             "(expected 'linear' with none or 'structured')")
        counts = np.bincount(self.face_parts, minlength=self.n_parts)
        starts = np.concatenate([[0], np.cumsum(counts)])
        self._slices = [(int(starts[i]), int(starts[i + 1])) for i in range(self.n_parts)]
        if "pose_active" in a:  # regression blocks: the deforming triangles at each part's start
            self._pslices = [(s, s + int(n)) for (s, _), n in zip(self._slices, a["pose_active"])]
        else:
            self._pslices = self._slices
        self._rest_cm = np.ascontiguousarray(
            scape.triangle_edges(self.template.astype(np.float64), self.faces).transpose(1, 0, 2)
        ).astype(np.float32)  # (3, F, 2)
        # shape space (stored float16 with per-component scale)
        scale = np.asarray(a["shape_scale"], dtype=np.float32)
        self._basis = np.asarray(a["shape_basis"], dtype=np.float32) * scale[:, None]  # (k, 9F)
        self.n_betas = len(scale)
        self.beta_std = np.asarray(a["beta_std"], dtype=np.float64)
        self.beta_mean = (np.asarray(a["beta_mean"], dtype=np.float64) if "beta_mean" in a
                          else np.zeros(self.n_betas))
        # joints and placement
        self.joint_regressor = sp.csr_matrix(
            (a["jreg_vals"].astype(np.float64), (a["jreg_rows"], a["jreg_cols"])),
            shape=(int(a["jreg_shape"][0]), self.n_vertices),
        )
        # rows 0..P-1: part pivots (for the kinematics); rows P..: named joints, if any
        n_rows = self.joint_regressor.shape[0]
        self._named_rows = slice(self.n_parts, n_rows) if n_rows > self.n_parts else slice(0, n_rows)
        self.joint_names = (list(getattr(self.kinematics, "joint_names", self.part_names))
                            if n_rows > self.n_parts else list(self.part_names))
        self._rest_offset = np.asarray(a["rest_offset"], dtype=np.float64)  # (3,)
        self._rest_offset_basis = np.asarray(a["rest_offset_basis"], dtype=np.float64)  # (3, k)
        self.solver = scape.MeshSolver(self.faces, self.n_vertices)
        # rest mesh, affine in beta: Y(beta) = Y0 + sum_k beta_k Yk (anchored; offset added later)
        eye = np.zeros((1, 3, 3, self.n_faces), np.float32)
        eye[0, [0, 1, 2], [0, 1, 2]] = 1.0
        d = np.concatenate([eye, self._basis.reshape(self.n_betas, 3, 3, self.n_faces)])
        e = np.einsum("bijt,jtk->bitk", d, self._rest_cm)  # D dx
        y = self.solver.solve(e).astype(np.float64)
        self._rest0, self._rest_basis = y[0], y[1:]  # (V,3), (k,V,3)
        # placement: the root part's vertices move rigidly with the root (mean over them)
        self._place_idx = (np.asarray(a["place_idx"], dtype=np.int64) if "place_idx" in a
                           else np.nonzero(self.part_labels == self.root)[0])
        self._place0 = self._rest0[self._place_idx].mean(0)
        self._placeb = self._rest_basis[:, self._place_idx].mean(1)  # (k, 3)
        self._place_coef = (np.asarray(a["place_coef"], dtype=np.float64) if "place_coef" in a
                            else None)  # (n_features_root, 3)
        self._prepare_fast_rhs()
        self._shape_cache = None
        self._rest_jreg0 = self.joint_regressor @ self._rest0
        self._rest_jregb = np.stack([self.joint_regressor @ yk for yk in self._rest_basis])
        self.n_dof = int(self.kinematics.n_dof)
        self.dof_names = list(getattr(self.kinematics, "dof_names", [f"dof{i}" for i in range(self.n_dof)]))
        self.pose_limits = np.stack([self.kinematics.lower, self.kinematics.upper], axis=1)
        self.lowres = None
        if "lowres/template" in a:
            sub = {k[len("lowres/") :]: v for k, v in a.items() if k.startswith("lowres/")}
            for k in ("kinematics", "parents", "part_names", "metadata", "pose_neighbors"):
                if k not in sub and k in a:
                    sub[k] = a[k]
            self.lowres = ScapeModel(sub, kinematics=self.kinematics)
            self.lowres.vertex_map = np.asarray(a["lowres_vertex_map"], dtype=np.int64)
            self.lowres.bary_faces = np.asarray(a["lowres_bary_faces"], dtype=np.int64)
            self.lowres.bary_weights = np.asarray(a["lowres_bary_weights"], dtype=np.float32)

    # ------------------------------------------------------------------ construction / io
    @classmethod
    def from_arrays(cls, arrays, kinematics=None):
        """Model from a dict of arrays (the contents of a model file)."""
        return cls(arrays, kinematics=kinematics)

    @classmethod
    def load(cls, path=None):
        """Load a model file (``.npz``); ``None`` loads the embedded default model.

        Raises
        ------
        InputError
            If the file is missing or not a SCAPE model file.
        """
        p = Path(path) if path is not None else DEFAULT_PATH
        if not p.is_file():
            hint = " (run `make model` to build the default model)" if path is None else ""
            raise InputError(f"{p}: SCAPE model file not found{hint}")
        try:
            with np.load(p, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except Exception as exc:  # noqa: BLE001 - any unreadable file is a user error
            raise InputError(f"{p}: not a readable .npz model file ({exc})") from None
        if "format_version" not in arrays or int(arrays["format_version"]) != FORMAT_VERSION:
            raise InputError(f"{p}: not a scapecap SCAPE model file of format_version {FORMAT_VERSION}")
        return cls(arrays)

    def save(self, path):
        """Write the model (compressed ``.npz``) atomically."""
        save_arrays(path, self._arrays)

    # ------------------------------------------------------------------ input checks
    def _check(self, betas, poses, translations, batch):
        nb, nd = self.n_betas, self.n_dof
        b = np.asarray(betas, dtype=np.float64)
        q = np.asarray(poses, dtype=np.float64)
        t = np.asarray(translations, dtype=np.float64)
        if batch:
            if b.ndim != 2 or b.shape[1] != nb:
                raise ValueError(f"betas must be (B, {nb}); got {b.shape}")
            n = len(b)
            if q.shape != (n, nd):
                raise ValueError(f"poses must be ({n}, {nd}); got {q.shape}")
            if t.shape != (n, 3):
                raise ValueError(f"translations must be ({n}, 3); got {t.shape}")
        else:
            if b.shape != (nb,):
                raise ValueError(f"beta must be ({nb},); got {b.shape}")
            if q.shape != (nd,):
                raise ValueError(f"pose must be ({nd},); got {q.shape}")
            if t.shape != (3,):
                raise ValueError(f"translation must be (3,); got {t.shape}")
        for name, x in (("beta", b), ("pose", q), ("translation", t)):
            if not np.all(np.isfinite(x)):
                raise ValueError(f"{name} contains NaN or infinite values")
        return b, q, t

    # ------------------------------------------------------------------ evaluation
    def rest_joints(self, betas):
        """Rest-pose pivots (part order) and named joints of shapes, ``(B, k) -> (B, J', 3)``
        (world, meters; rows as the joint regressor's)."""
        b = np.atleast_2d(np.asarray(betas, dtype=np.float64))
        off = self._rest_offset + b @ self._rest_offset_basis.T  # (B,3)
        return self._rest_jreg0 + np.einsum("bk,kjc->bjc", b, self._rest_jregb) + off[:, None, :]

    def _synthesize(self, betas, poses, translations, chunk=None):
        """Meshes ``(B, V, 3)`` float32 from checked float64 inputs (the fast path: no checks).

        Batches go in chunks of ``chunk`` hypotheses (default: about 120k vertices a chunk, at
        most 32, which keeps the working arrays in cache: 8 at full and 32 at low resolution).
        """
        n = len(betas)
        if chunk is None:
            chunk = max(1, min(32, 120_000 // self.n_vertices))
        nv = self.n_vertices
        out = np.empty((n, nv, 3), dtype=np.float32)
        for s in range(0, n, chunk):
            b = betas[s : s + chunk]
            m = len(b)
            jr = self.rest_joints(b)
            rot, joints = self.kinematics.forward_kinematics(poses[s : s + chunk], jr[:, : self.n_parts])
            flat = self._pose_features(rot)
            x = self._solve_anchored(self._fast_rhs(b, rot, flat))  # (V-1, 3m), vertex 0 at 0
            xt = x.T  # (3m, V-1), C-contiguous
            # rest centroid of the root part (affine in beta), moved by the root's rotation about
            # its pivot, plus the learned non-rigid offset (root frame, linear in its features)
            c_rest = self._place0 + b @ self._placeb + self._rest_offset + b @ self._rest_offset_basis.T
            local = c_rest - jr[:, self.root]
            if self._place_coef is not None and self._place_coef.shape[0]:
                c0, c1 = self._feat_cuts[self.root]
                local = local + flat[:, c0:c1] @ self._place_coef
            c_pose = np.einsum("bij,bj->bi", rot[:, self.root], local) + joints[:, self.root]
            shift = c_pose + translations[s : s + chunk] - (xt @ self._place_w).reshape(m, 3)
            shift = shift.astype(np.float32)
            o = out[s : s + chunk]
            o[:, 0] = shift
            np.add(xt.reshape(m, 3, nv - 1).transpose(0, 2, 1), shift[:, None, :], out=o[:, 1:])
        return out

    def _pose_features(self, rotations):
        """All parts' pose features ``(B, sum n_p)`` float64, concatenated in part order (as
        `scape.pose_features`; part p's are the columns ``_feat_cuts[p]``)."""
        rel = np.swapaxes(rotations[:, self._feat_pp], -1, -2) @ rotations[:, self._feat_qq]
        rel -= self._eye3
        return rel.reshape(len(rotations), -1)

    def _solve_anchored(self, rhs):
        """Eq.-4 solve of a right-hand side ``(V, 3B)`` [vertex, (b, coord)]: the vertices but
        vertex 0 (fixed at the origin), ``(V-1, 3B)`` float32."""
        return self.solver._lu.solve(np.asfortranarray(rhs[1:]))

    _ROW_BLOCK = 32  # rows of the shape term rotated together (see _prepare_fast_rhs)

    def _prepare_fast_rhs(self):
        """Precompute the fused right-hand side of eq. 4 (see `_fast_rhs`)."""
        f32 = np.float32
        k = self.n_betas
        basis = self._basis.reshape(k, 3, 3, self.n_faces)
        # shape edges D dx, affine in beta: S0 = dx, Sk = U_k dx        (k+1, 3, F, 2)
        s_edges = np.concatenate(
            [self._rest_cm[None], np.einsum("kijt,jte->kite", basis, self._rest_cm)]
        ).astype(np.float64)
        gt = self.solver.gt.astype(np.float64).tocsc()
        blocks, verts, self._shape_slices = [], [], []
        v0 = 0
        for p, (s, t) in enumerate(self._slices):
            g = gt[:, 2 * s : 2 * t].tocsr()
            vp = np.unique(self.faces[s:t])
            x = s_edges[:, :, s:t, :].reshape(k + 1, 3, -1)  # (k+1, 3, 2n) [coef, coord, edge]
            blocks.append(np.stack([g[vp] @ x[c].T for c in range(k + 1)], axis=-1))  # (Vp,3,k+1)
            verts.append(vp)
            self._shape_slices.append((v0, v0 + len(vp)))
            v0 += len(vp)
        # all parts' per-vertex shape terms (sum Vp * 3, k+1) and the scatter onto vertices
        # stored transposed (k+1, sum Vp * 3), so that [1, beta] @ it is a contiguous (B, sum Vp, 3)
        # The rows go in blocks of _ROW_BLOCK rows of one part each (zero rows pad each part's
        # last block), so that one batched matmul rotates all of them.
        rb = self._ROW_BLOCK
        pos, block_part, nb = [], [], 0
        self._padded_slices = []
        for p, (v0, v1) in enumerate(self._shape_slices):
            m = -(-(v1 - v0) // rb)
            pos.append(nb * rb + np.arange(v1 - v0))
            self._padded_slices.append((nb * rb, nb * rb + v1 - v0))
            block_part += [p] * m
            nb += m
        pos = np.concatenate(pos) if pos else np.zeros(0, np.int64)
        self._block_part = np.asarray(block_part, dtype=np.int64)
        rows = np.concatenate(blocks).reshape(-1, 3, k + 1)  # (sum Vp, 3, k+1)
        padded = np.zeros((nb * rb, 3, k + 1))
        padded[pos] = rows
        self._shape_rhs = np.ascontiguousarray(padded.reshape(-1, k + 1).T).astype(f32)
        self._n_rows = nb * rb
        vv = np.concatenate(verts)
        self._scatter = sp.csr_matrix((np.ones(len(vv), f32), (vv, pos)),
                                      shape=(self.n_vertices, nb * rb))
        # pose offsets on the active triangles: gathered basis, edge operator
        act = np.concatenate([np.arange(s, t) for s, t in self._pslices]) if self._pslices else np.zeros(0, int)
        self._active = act
        self._active_slices = []
        a0 = 0
        for s, t in self._pslices:
            self._active_slices.append((a0, a0 + (t - s)))
            a0 += t - s
        self._basis_active = np.ascontiguousarray(
            basis[:, :, :, act].reshape(k, -1)).astype(f32)  # (k, 9 Fa)
        cols = np.stack([2 * act, 2 * act + 1], axis=1).ravel()
        # one operator for both terms: [scatter of the rotated shape rows | G^T of the active edges]
        self._gt_all = sp.hstack([self._scatter, self.solver.gt[:, cols]]).tocsr().astype(f32)
        # the regression maps with their columns reordered (coord, triangle, edge) -> (edge,
        # coord, triangle), for offsets with the triangle index innermost
        self._coefs_t = []
        n1 = 1 + self.n_pose_shape_terms
        for (a0, a1), c in zip(self._active_slices, self._coefs):
            m = a1 - a0
            if self.pose_model == "structured":  # rows (c, j, l) -> (l, (c, j)), columns (edge, face)
                if c.shape[1] != 2 * m or c.shape[0] % (3 * n1):
                    raise InputError(f"model file: structured pose block {c.shape} for {m} triangles and "
                                     f"{self.n_pose_shape_terms} shape terms")
                nc3 = c.shape[0] // n1
                self._coefs_t.append(np.ascontiguousarray(
                    c.reshape(nc3, n1, 2 * m).transpose(1, 0, 2).reshape(n1, nc3 * 2 * m)))
                continue
            if c.shape[1] != 6 * m:
                raise InputError(f"model file: pose regression block of {c.shape[1]} columns for {m} triangles")
            self._coefs_t.append(np.ascontiguousarray(
                c.reshape(c.shape[0], 3, m, 2).transpose(0, 3, 1, 2).reshape(c.shape[0], 6 * m)))  # m may be 0
        # pose features: all (part, neighbour) pairs at once, split by column ranges
        self._feat_pp = np.array([p for p, nb in enumerate(self.neighbors) for _ in nb], dtype=np.int64)
        self._feat_qq = np.array([q for nb in self.neighbors for q in nb], dtype=np.int64)
        ends = np.cumsum([9 * len(nb) for nb in self.neighbors])
        self._feat_cuts = [(int(e - 9 * len(nb)), int(e)) for e, nb in zip(ends, self.neighbors)]
        rows_per_feature = (1 + self.n_pose_shape_terms) / 3 if self.pose_model == "structured" else 1
        for (c0, c1), c in zip(self._feat_cuts, self._coefs):
            if c.shape[1] and c.shape[0] != round((c1 - c0) * rows_per_feature):
                raise InputError(f"model file: pose regression block of {c.shape[0]} rows for {c1 - c0} "
                                 f"features and {self.n_pose_shape_terms} shape terms")
        self._eye3 = np.eye(3)
        # placement: mean of the solved vertices _place_idx (vertex 0, fixed at 0, is not solved)
        w = np.bincount(self._place_idx, minlength=self.n_vertices).astype(np.float32)
        self._place_w = w[1:] / np.float32(len(self._place_idx))

    def _fast_rhs(self, betas, rotations, feats):
        """``G^T e`` of eq. 4 ``(V, 3B)`` float32 [vertex, (b, coord)], fused; ``feats`` from
        `_pose_features`.

        With ``Q dx = dx + o`` (o the pose regression, zero off the active triangles), each
        part's contribution splits into the shape term ``G_p^T (R_p D dx)``, which is affine in
        beta and precomputed per part as ``(G_p^T [dx, U_1 dx, ...])``, rotated by ``R_p`` on the
        part's vertices only, and the pose term ``G_a^T (R_p D o)`` on the active triangles.
        """
        n = len(betas)
        f32 = np.float32
        r32 = rotations.astype(f32)
        rot_t = r32.transpose(0, 1, 3, 2)  # R_p^T, for row vectors
        y, d = self._shape_terms(betas)
        rb, nbk = self._ROW_BLOCK, len(self._block_part)
        y = y.reshape(n, nbk, rb, 3)  # rows in blocks of one part each
        nr, na = self._n_rows, len(self._active)
        buf = np.empty((nr + 2 * na, n, 3), f32)  # operands of _gt_all, [row, (b, coord)]
        if n == 1:  # one call for all rows (x^T R_p^T); the padding rows are never read
            np.matmul(y, rot_t[:, self._block_part], out=buf[:nr].reshape(nbk, rb, n, 3).transpose(2, 0, 1, 3))
        else:  # part by part: larger products, no gathered rotations
            y = y.reshape(n, nr, 3)
            for p, (v0, v1) in enumerate(self._padded_slices):
                np.matmul(y[:, v0:v1], rot_t[:, p], out=buf[v0:v1].transpose(1, 0, 2))
        if na:
            f = feats.astype(f32)
            # pose offsets o, (B, edge, coord, Fa): triangle index innermost (long vector loops)
            off = np.empty((n, 2, 3, na), f32)
            if self.pose_model == "structured":  # o is added after D: no D o
                self._structured_offsets(f, self._shape_z(betas), off)
            else:
                for (a0, a1), (c0, c1), c in zip(self._active_slices, self._feat_cuts, self._coefs_t):
                    if a1 > a0:
                        off[:, :, :, a0:a1] = (f[:, c0:c1] @ c).reshape(n, 2, 3, a1 - a0)
                if d is not None:  # D o = o + d o
                    off += np.einsum("bijt,bejt->beit", d.reshape(n, 3, 3, na), off)
            e = np.empty_like(off)  # R_p D o
            for p, (a0, a1) in enumerate(self._active_slices):
                if a1 > a0:
                    np.matmul(r32[:, p, None], off[:, :, :, a0:a1], out=e[:, :, :, a0:a1])
            np.copyto(buf[nr:].reshape(na, 2, n, 3), e.transpose(3, 1, 0, 2))  # rows (triangle, edge)
        else:
            buf = buf[:nr]
            return self._gt_all[:, :nr] @ buf.reshape(nr, 3 * n)
        return self._gt_all @ buf.reshape(-1, 3 * n)

    def _structured_offsets(self, f, z, off):
        """Offsets ``o = sum_c F_c u_c(z)`` of a structured model into ``off`` (B, edge, coord, Fa)
        float32; ``f`` (B, sum n_p) float32 features, ``z`` (B, L) float32."""
        n = len(f)
        b1 = np.empty((n, 1 + z.shape[1]), np.float32)
        b1[:, 0] = 1.0
        b1[:, 1:] = z
        if n > 1 and bool((b1 == b1[:1]).all()):  # one shape: u once, broadcast over the batch
            b1 = b1[:1]
        for (a0, a1), (c0, c1), w in zip(self._active_slices, self._feat_cuts, self._coefs_t):
            m, nc = a1 - a0, (c1 - c0) // 9
            if m == 0 or nc == 0:
                off[:, :, :, a0:a1] = 0.0
                continue
            u = (b1 @ w).reshape(len(b1), 3 * nc, 2 * m)  # rows (c, j), columns (edge, face)
            fm = f[:, c0:c1].reshape(n, nc, 3, 3).transpose(0, 2, 1, 3).reshape(n, 3, 3 * nc)  # [i, (c, j)]
            off[:, :, :, a0:a1] = np.matmul(fm, u).reshape(n, 3, 2, m).transpose(0, 2, 1, 3)

    def _shape_z(self, betas):
        """The shape coefficients of the structured pose offsets, ``(B, k) -> (B, L)`` float32
        (L = 0: offsets that do not depend on the shape)."""
        return betas[:, : self.n_pose_shape_terms].astype(np.float32) * self._zscale

    def _shape_terms(self, betas):
        """The beta-only factors of `_fast_rhs`: the shape rows ``[1, beta] S`` (B, rows * 3) and
        the shape deformations ``D - I`` of the active triangles (B, 9 Fa), or None for beta = 0.

        The last result is kept: consecutive calls with the same betas (a pose search with the
        shape fixed) reuse it. The cache is a tuple replaced as a whole (safe across threads).
        """
        key = (betas.shape, betas.dtype.str, betas.tobytes())
        hit = self._shape_cache
        if hit is not None and hit[0] == key:
            return hit[1], hit[2]
        f32 = np.float32
        n = len(betas)
        same = n > 1 and bool((betas == betas[:1]).all())  # one shape for the whole batch
        bb = betas[:1] if same else betas
        b1 = np.empty((len(bb), self.n_betas + 1), f32)
        b1[:, 0] = 1.0
        b1[:, 1:] = bb
        y = b1 @ self._shape_rhs
        need_d = len(self._active) and np.any(bb) and self.pose_model != "structured"
        d = bb.astype(f32) @ self._basis_active if need_d else None
        if same:  # read-only broadcast views
            y = np.broadcast_to(y, (n, y.shape[1]))
            d = None if d is None else np.broadcast_to(d, (n, d.shape[1]))
        self._shape_cache = (key, y, d)
        return y, d

    def _mesh_from_rotations(self, betas, rotations):
        """Anchored eq.-4 solution ``(B, V, 3)`` for shapes ``(B, k)`` and part rotations."""
        n = len(betas)
        x = self._solve_anchored(self._fast_rhs(betas, rotations, self._pose_features(rotations)))
        out = np.zeros((n, self.n_vertices, 3), np.float32)
        out[:, 1:] = x.T.reshape(n, 3, -1).transpose(0, 2, 1)
        return out

    def _mesh_from_rotations_reference(self, betas, rotations, feats=None):
        """Unfused version of `_mesh_from_rotations` (edges of eq. 1, then ``G^T``); for tests."""
        n = len(betas)
        if feats is None:
            feats = scape.pose_features(rotations, self.neighbors)
        if self.pose_model == "structured":  # D dx, plus the offsets after D
            eq = np.broadcast_to(self._rest_cm, (n,) + self._rest_cm.shape).copy()
            offsets = scape.predict_structured_offsets(feats, self._coefs, self._shape_z(betas), self.n_faces,
                                                       self._pslices)
        else:
            eq = scape.predict_pose_edges(feats, self._coefs, self._rest_cm, self._pslices)  # Q dx
            offsets = None
        if np.any(betas):
            d = (betas.astype(np.float32) @ self._basis).reshape(n, 3, 3, self.n_faces, 1)
            de = np.empty_like(eq)
            for i in range(3):  # (D Q dx)_i = (delta_ij + d_ij) (Q dx)_j
                de[:, i] = eq[:, i] + d[:, i, 0] * eq[:, 0] + d[:, i, 1] * eq[:, 1] + d[:, i, 2] * eq[:, 2]
            eq = de
        if offsets is not None:
            eq = eq + offsets.astype(eq.dtype)
        e = np.empty_like(eq)
        rot = rotations.astype(np.float32)
        eq2 = eq.reshape(n, 3, -1)
        e2 = e.reshape(n, 3, -1)
        for p, (s, t) in enumerate(self._slices):  # R_p (D Q dx) on each part's block
            np.matmul(rot[:, p], eq2[:, :, 2 * s : 2 * t], out=e2[:, :, 2 * s : 2 * t])
        return self.solver.solve(e)

    def meshes(self, betas, poses, translations):
        """Meshes for a batch of hypotheses.

        Parameters
        ----------
        betas : (B, n_betas) float
        poses : (B, n_dof) float, radians
        translations : (B, 3) float, meters, world frame

        Returns
        -------
        vertices : (B, V, 3) float32, meters, world frame.
        """
        b, q, t = self._check(betas, poses, translations, batch=True)
        return self._synthesize(b, q, t)

    def mesh(self, beta, pose, translation):
        """One mesh ``(V, 3)`` float32 (meters, world) from beta ``(n_betas,)``, pose ``(n_dof,)``
        radians and translation ``(3,)`` meters."""
        b, q, t = self._check(beta, pose, translation, batch=False)
        return self._synthesize(b[None], q[None], t[None])[0]

    def joints(self, beta, pose, translation):
        """Named joint centres ``(J, 3)`` (``joint_names``, meters, world frame).

        The shape's rest joints are regressed from its rest mesh (``tpose(beta)``, sparse vertex
        regressor), then moved by the skeleton's forward kinematics, each rigidly with its part.
        This is more accurate than regressing them from the posed mesh (0.06 mm against 0.37 mm
        mean on held-out poses of the template body; `regress_joints` does the latter) and
        needs no mesh synthesis.
        """
        b, q, t = self._check(beta, pose, translation, batch=False)
        return self._fk_joints(b[None], q[None], t[None])[0]

    def joints_batch(self, betas, poses, translations):
        """Named joint centres ``(B, J, 3)`` of a batch of hypotheses (see `joints`)."""
        b, q, t = self._check(betas, poses, translations, batch=True)
        return self._fk_joints(b, q, t)

    def _fk_joints(self, b, q, t):
        jr = self.rest_joints(b)  # (B, P [+ J], 3)
        rot, piv = self.kinematics.forward_kinematics(q, jr[:, : self.n_parts])
        if self.joint_regressor.shape[0] == self.n_parts:
            return piv + t[:, None, :]
        parts = np.asarray(self.kinematics.named_joint_parts)
        named = jr[:, self.n_parts :]
        # x' = G_k (x - c_k) + c'_k for the part k of each named joint
        return (np.einsum("bjac,bjc->bja", rot[:, parts], named - jr[:, parts])
                + piv[:, parts] + t[:, None, :])

    def regress_joints(self, vertices):
        """Named joint centres ``(..., J, 3)`` of meshes ``(..., V, 3)`` of this model."""
        v = np.asarray(vertices, dtype=np.float64)
        if v.shape[-2:] != (self.n_vertices, 3):
            raise ValueError(f"vertices must be (..., {self.n_vertices}, 3); got {v.shape}")
        w = self.joint_regressor[self._named_rows]
        flat = np.moveaxis(v, -2, 0).reshape(self.n_vertices, -1)
        return np.moveaxis((w @ flat).reshape((w.shape[0],) + v.shape[:-2] + (3,)), 0, -2)

    def tpose(self, beta):
        """Rest-pose mesh ``(V, 3)`` of a shape (zero pose, zero translation), meters."""
        b, _, _ = self._check(beta, np.zeros(self.n_dof), np.zeros(3), batch=False)
        off = self._rest_offset + self._rest_offset_basis @ b
        return (self._rest0 + np.einsum("k,kvc->vc", b, self._rest_basis) + off).astype(np.float32)

    def upsample(self, vertices_low):
        """Full-resolution vertices ``(..., V_full, 3)`` from this low-res model's ``(..., V, 3)``
        (barycentric map; only on ``model.lowres``)."""
        if getattr(self, "bary_faces", None) is None:
            raise ValueError("upsample is only available on a low-resolution model (model.lowres)")
        v = np.asarray(vertices_low)
        tri = v[..., self.faces[self.bary_faces], :]  # (..., Vf, 3, 3)
        return np.einsum("...vkc,vk->...vc", tri, self.bary_weights)

    def summary(self):
        """Counts as a dict (for reports)."""
        return dict(
            vertices=self.n_vertices, faces=self.n_faces, parts=self.n_parts,
            betas=self.n_betas, dof=self.n_dof,
        )


def save_arrays(path, arrays):
    """Write a dict of arrays as a compressed ``.npz`` atomically."""
    from scapecap.io.files import atomic_write_bytes

    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(Path(path), buf.getvalue())
