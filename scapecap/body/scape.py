"""SCAPE maths as pure functions (Anguelov et al. 2005; Balan et al. 2007, section 3, eqs. 1-4).

Notation (paper section 3): a template triangle has vertices (x1, x2, x3) and edges
``dx_j = x_j - x1`` (j = 2, 3); an instance triangle has edges ``dy_j``. A mesh deforms the
template edge by edge, ``dy = R D Q dx`` (eq. 1): ``R`` is the rigid rotation of the triangle's
body part, ``Q`` the pose-dependent and ``D`` the shape-dependent non-rigid deformation, both
3x3 and per triangle.

Array conventions used throughout this module:

- *edges* ``(..., F, 3, 2)``: the two edges of each triangle as the columns of a 3x2 matrix,
  meters, in the frame of the mesh they come from.
- *deformations* ``(..., F, 3, 3)``: one 3x3 matrix per triangle.
- *part rotations* ``(..., P, 3, 3)``: world-from-rest rotation of each body part.
- Synthesis works "coordinate-major" for speed: edges ``(3, F, 2)`` (coordinate, triangle, edge)
  and deformations ``(3, 3, F)``, so that every product is a handful of long vector operations
  and the triangles of one part (sorted together) are one contiguous block.

Units are meters, frames as in ``DESIGN.md`` (world: +Z up).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla

__all__ = [
    "triangle_edges",
    "face_parts_from_vertex_parts",
    "same_part_face_adjacency",
    "procrustes_rotations",
    "DeformationSolver",
    "part_neighbors",
    "pose_features",
    "fit_pose_regression",
    "predict_pose_edges",
    "shape_pca",
    "edge_operator",
    "MeshSolver",
    "fit_joint_regressor",
]


# --------------------------------------------------------------------------- geometry helpers
def triangle_edges(vertices, faces):
    """Edges ``dx_j = x_j - x_1`` (j = 2, 3) of every triangle.

    Parameters
    ----------
    vertices : (..., V, 3) float, meters
    faces : (F, 3) int

    Returns
    -------
    edges : (..., F, 3, 2) float, the two edges as columns.
    """
    v = np.asarray(vertices)
    x1 = v[..., faces[:, 0], :]
    e2 = v[..., faces[:, 1], :] - x1
    e3 = v[..., faces[:, 2], :] - x1
    return np.stack([e2, e3], axis=-1)


def face_parts_from_vertex_parts(faces, vertex_parts):
    """Body part of each triangle: the majority part of its three vertices (ties: first vertex).

    Parameters
    ----------
    faces : (F, 3) int
    vertex_parts : (V,) int

    Returns
    -------
    face_parts : (F,) int64
    """
    lab = np.asarray(vertex_parts)[faces]
    a, b, c = lab[:, 0], lab[:, 1], lab[:, 2]
    out = a.copy()
    out[(b == c) & (b != a)] = b[(b == c) & (b != a)]
    return out.astype(np.int64)


def _face_edge_pairs(faces):
    """Pairs of triangles sharing an edge, ``(E, 2)`` int64 (each pair once)."""
    f = np.asarray(faces)
    n = len(f)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e.sort(axis=1)
    tri = np.tile(np.arange(n), 3)
    key = e[:, 0].astype(np.int64) * (int(f.max()) + 1) + e[:, 1]
    order = np.argsort(key, kind="stable")
    key, tri = key[order], tri[order]
    same = np.nonzero(key[1:] == key[:-1])[0]
    return np.stack([tri[same], tri[same + 1]], axis=1)


def same_part_face_adjacency(faces, face_parts):
    """Pairs of edge-neighbouring triangles of the same body part (SCAPE's smoothness pairs).

    Returns
    -------
    pairs : (E, 2) int64
    """
    pairs = _face_edge_pairs(faces)
    fp = np.asarray(face_parts)
    return pairs[fp[pairs[:, 0]] == fp[pairs[:, 1]]]


def procrustes_rotations(template, meshes, vertex_parts, n_parts):
    """Rigid rotation of each body part by orthogonal Procrustes (Kabsch), paper section 3.

    ``R_p = argmin_R sum_{v in p} |R (x_v - xbar_p) - (y_v - ybar_p)|^2`` over rotations.

    Parameters
    ----------
    template : (V, 3) float, meters
    meshes : (K, V, 3) float, meters, in correspondence with the template
    vertex_parts : (V,) int in [0, n_parts)
    n_parts : int

    Returns
    -------
    rotations : (K, n_parts, 3, 3) float64, instance-from-template rotation per part.
    """
    meshes = np.asarray(meshes, dtype=np.float64)
    template = np.asarray(template, dtype=np.float64)
    out = np.empty((len(meshes), n_parts, 3, 3))
    for p in range(n_parts):
        idx = np.nonzero(np.asarray(vertex_parts) == p)[0]
        x = template[idx] - template[idx].mean(0)
        y = meshes[:, idx] - meshes[:, idx].mean(1, keepdims=True)
        h = np.einsum("vi,kvj->kji", x, y)  # H = Y^T X  (K,3,3): sum_v y_v x_v^T
        u, _, vt = np.linalg.svd(h)
        d = np.sign(np.linalg.det(u @ vt))
        u[:, :, 2] *= d[:, None]
        out[:, p] = u @ vt
    return out


# --------------------------------------------------------------------------- eqs. 2 and 3
class DeformationSolver:
    """Per-triangle 3x3 deformations ``X_t`` with ``X_t a_tj ~ b_tj``, smoothed over neighbours.

    Minimises (eqs. 2 and 3 of the paper, with SCAPE's smoothness term)::

        sum_t sum_j |X_t a_tj - b_tj|^2 + w_s sum_(t,s) |X_t - X_s|_F^2 + w_r sum_t |X_t - I|_F^2

    where the pairs (t, s) are edge neighbours of the same part and the small ``w_r`` keeps the
    system definite. The rows of X decouple, and the normal matrix depends only on the source
    edges ``a``: it is factorized once and reused for every instance mesh.

    Parameters
    ----------
    source_edges : (F, 3, 2) float, the edges the deformations act on.
    pairs : (E, 2) int, smoothness pairs.
    smooth_weight, reg_weight : float, relative to the mean squared edge length.
    """

    def __init__(self, source_edges, pairs, smooth_weight=1e-2, reg_weight=1e-4):
        a = np.asarray(source_edges, dtype=np.float64)
        n = len(a)
        scale = float(np.mean(np.sum(a**2, axis=1)))
        self.scale = scale
        self.w_s = smooth_weight * scale
        self.w_r = reg_weight * scale
        self.a = a
        aat = np.einsum("tik,tjk->tij", a, a) + self.w_r * np.eye(3)  # sum_j a_j a_j^T + w_r I
        rows = np.repeat(np.arange(3 * n).reshape(n, 3, 1), 3, axis=2)
        cols = np.repeat(np.arange(3 * n).reshape(n, 1, 3), 3, axis=1)
        m = sp.csr_matrix((aat.ravel(), (rows.ravel(), cols.ravel())), shape=(3 * n, 3 * n))
        if len(pairs):
            pairs = np.asarray(pairs)
            lap = sp.csr_matrix(
                (np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n)
            )
            lap = lap + lap.T
            lap = sp.diags(np.asarray(lap.sum(1)).ravel()) - lap
            m = m + self.w_s * sp.kron(lap, sp.eye(3))
        self._lu = sla.splu(
            m.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
            options=dict(SymmetricMode=True),
        )
        self.n = n

    def solve(self, target_edges):
        """Deformations for each instance.

        Parameters
        ----------
        target_edges : (K, F, 3, 2) float

        Returns
        -------
        X : (K, F, 3, 3) float64
        """
        b = np.asarray(target_edges, dtype=np.float64)
        k = len(b)
        # right-hand side: X (sum a a^T + w_r I) = sum_j b_j a_j^T + w_r I, row i of X per column
        rhs = np.einsum("ktie,tje->ktij", b, self.a) + self.w_r * np.eye(3)  # (K,F,3rows,3)
        rhs = rhs.transpose(1, 3, 0, 2).reshape(3 * self.n, k * 3)  # [(t,col), (k,row)]
        x = self._lu.solve(rhs)
        return x.reshape(self.n, 3, k, 3).transpose(2, 0, 3, 1)


# --------------------------------------------------------------------------- Q_alpha(R)
def part_neighbors(parents):
    """Parts adjacent to each part in the kinematic tree: its parent, then its children.

    Parameters
    ----------
    parents : (P,) int, ``-1`` for the root.

    Returns
    -------
    neighbors : list of P lists of int
    """
    parents = list(parents)
    out = []
    for p, par in enumerate(parents):
        nb = [par] if par >= 0 else []
        nb += [c for c, cp in enumerate(parents) if cp == p]
        out.append(nb)
    return out


def pose_features(part_rotations, neighbors):
    """Regression features of each part: the relative rotations of its adjacent joints.

    For part p and each neighbour q, the 9 entries of ``R_p^T R_q - I`` (the joint's relative
    rotation in p's frame; zero in the rest pose). Entries rather than axis-angle because a
    skinned surface deforms linearly in the rotation matrices of the bones it blends
    (``R_p^T sum_c w_c R_c``), which the linear map Q_alpha can then represent exactly
    (held-out poses of the default model: 0.37 mm mean vertex error, against 4.8 mm with the
    axis-angle vectors of the same joints).

    Parameters
    ----------
    part_rotations : (..., P, 3, 3) float
    neighbors : list of P lists (see `part_neighbors`)

    Returns
    -------
    features : list of P arrays (..., 9 * len(neighbors[p]))
    """
    r = np.asarray(part_rotations)
    pp = np.array([p for p, nb in enumerate(neighbors) for _ in nb], dtype=np.int64)
    qq = np.array([q for nb in neighbors for q in nb], dtype=np.int64)
    # all pairs at once: R_p^T R_q - I, (..., n_pairs, 3, 3) -> (..., 9 n_pairs), split per part
    rel = np.swapaxes(r[..., pp, :, :], -1, -2) @ r[..., qq, :, :] - np.eye(3)
    flat = rel.reshape(r.shape[:-3] + (9 * len(pp),))
    cuts = np.cumsum([9 * len(nb) for nb in neighbors])[:-1]
    return np.split(flat, cuts, axis=-1)


def fit_pose_regression(features, deformed_edges, rest_edges, face_parts, ridge=1e-3):
    """Learn the linear map from pose features to pose-deformed edges ``Q dx`` (paper's Q_alpha).

    The target of triangle t in part p is ``Q_t dx_t - dx_t`` (its 6 numbers), regressed with
    no intercept on the features of p, so the rest pose reproduces the template exactly:
    ``Q_alpha(R) dx = dx + C_t f_p(R)``. Only ``Q dx`` enters eq. 4, so storing the map for the
    edges rather than all 9 entries of Q loses nothing and is a third smaller.

    Parameters
    ----------
    features : list of P arrays (K, n_p), from `pose_features` of the training poses.
    deformed_edges : (K, F, 3, 2) float, ``Q_t dx_t`` from eq. 2 for each training mesh.
    rest_edges : (F, 3, 2) float, template edges ``dx``.
    face_parts : (F,) int, part of each triangle; -1 leaves a triangle out (no regression).
    ridge : float, Tikhonov weight relative to the mean squared feature.

    Returns
    -------
    coefs : list of P arrays (n_p, 6 * n_faces_p): for the faces of part p in increasing index
        order, the map from features to the (3, n_faces_p, 2) coordinate-major edge offsets.
    """
    y = np.asarray(deformed_edges) - np.asarray(rest_edges)
    coefs = []
    for p, f in enumerate(features):
        idx = np.nonzero(np.asarray(face_parts) == p)[0]
        yp = y[:, idx].transpose(0, 2, 1, 3).reshape(len(y), -1)  # (K, 3*n*2) coordinate-major
        if f.shape[1] == 0:
            coefs.append(np.zeros((0, yp.shape[1])))
            continue
        lam = ridge * max(float(np.mean(f**2)), 1e-12) * len(f)
        a = f.T @ f + lam * np.eye(f.shape[1])
        coefs.append(np.linalg.solve(a, f.T @ yp))
    return coefs


def predict_pose_edges(features, coefs, rest_edges_cm, part_slices):
    """Pose-deformed edges ``Q_alpha(R) dx`` (coordinate-major) for a batch of poses.

    Parameters
    ----------
    features : list of P arrays (B, n_p)
    coefs : list of P arrays (n_p, 6 n_faces_p), from `fit_pose_regression`.
    rest_edges_cm : (3, F, 2) float, template edges, faces sorted by part.
    part_slices : list of P (start, stop), the faces of each part.

    Returns
    -------
    edges : (B, 3, F, 2)
    """
    b = len(features[0])
    out = np.empty((b,) + rest_edges_cm.shape, dtype=rest_edges_cm.dtype)
    out[:] = rest_edges_cm
    for f, c, (s, e) in zip(features, coefs, part_slices):
        if c.shape[0]:
            out[:, :, s:e, :] += (f.astype(c.dtype) @ c).reshape(b, 3, e - s, 2)
    return out


def fit_structured_pose_regression(features, offsets, face_parts, z, ridge=1e-5):
    """Learn shape-dependent pose offsets with the structure of linear blend skinning.

    In part p's frame a skinned edge is the body's rest edge plus ``sum_c F_c u_c``, with
    ``F_c = R_p^T R_c - I`` the relative rotation of each influencing part c (the features of
    `pose_features`) and ``u_c`` a 3-vector made of the body's vertex positions relative to its
    joints (weighted by the skinning weights): affine in the body's shape. So per triangle t and
    edge e the offset is modelled as ``o_te = sum_c F_c (U_tc0e + sum_l z_l U_tcle)``, with z the
    first L shape coefficients in prior standard deviations (L = 0: the template's shape only).
    All triangles of a part share the design, which makes the fit one small least-squares
    problem per part with a right-hand side per edge.

    Parameters
    ----------
    features : list of P arrays (K, 9 n_p), the entries of each ``F_c`` row-major, c-major.
    offsets : (K, F, 3, 2) float, ``R_p^T dy - dx_body`` of each training mesh (meters).
    face_parts : (F,) int, part of each triangle; -1 leaves a triangle out.
    z : (K, L) float, the shape coefficients of each training mesh's body.
    ridge : float, Tikhonov weight relative to the mean squared design entry.

    Returns
    -------
    coefs : list of P arrays (3 n_p (1 + L), 2 n_faces_p): rows (c, j, l), columns (edge, face)
        for the faces of part p in increasing index order.
    """
    z = np.asarray(z, dtype=np.float64)
    k = len(z)
    b1 = np.concatenate([np.ones((k, 1)), z], axis=1)  # (K, 1+L)
    y = np.asarray(offsets)
    coefs = []
    for p, f in enumerate(features):
        idx = np.nonzero(np.asarray(face_parts) == p)[0]
        nc = f.shape[1] // 9
        if nc == 0:
            coefs.append(np.zeros((0, 2 * len(idx))))
            continue
        x = np.einsum("scij,sl->sicjl", f.reshape(k, nc, 3, 3), b1).reshape(3 * k, -1)
        yp = y[:, idx].transpose(0, 2, 3, 1).reshape(3 * k, -1)  # rows (s, i), columns (e, t)
        a = x.T @ x
        lam = ridge * max(float(np.mean(np.diag(a))), 1e-300)
        coefs.append(np.linalg.solve(a + lam * np.eye(len(a)), x.T @ yp))
    return coefs


def predict_structured_offsets(features, coefs, z, n_faces, part_slices):
    """Pose offsets ``o = sum_c F_c u_c(z)`` (coordinate-major) of `fit_structured_pose_regression`.

    Parameters
    ----------
    features : list of P arrays (B, 9 n_p); coefs : list of P arrays from the fit
    z : (B, L) float; n_faces : int F; part_slices : list of P (start, stop), the faces of each
        part that have coefficients.

    Returns
    -------
    offsets : (B, 3, F, 2), zero on the faces without coefficients.
    """
    z = np.asarray(z)
    b = len(z)
    b1 = np.concatenate([np.ones((b, 1), z.dtype), z], axis=1)
    out = np.zeros((b, 3, n_faces, 2), dtype=np.result_type(features[0], coefs[0]) if coefs else np.float64)
    for f, c, (s, e) in zip(features, coefs, part_slices):
        nc = f.shape[1] // 9
        if nc == 0 or e == s:
            continue
        u = np.einsum("bl,cjlx->bcjx", b1, c.reshape(nc, 3, b1.shape[1], -1))  # (B, nc, 3, 2n)
        o = np.einsum("bcij,bcjx->bix", f.reshape(b, nc, 3, 3), u)  # (B, 3, 2n), x = (edge, face)
        out[:, :, s:e, :] = o.reshape(b, 3, 2, e - s).transpose(0, 1, 3, 2)
    return out


# --------------------------------------------------------------------------- shape space
def shape_pca(deformations, reference=None, variance=0.95, n_components=None):
    """PCA of per-body shape deformations D about a reference (paper: D = U beta + mu).

    The reference ``mu`` is the template's own deformation (identity) unless given, so that
    beta = 0 is the template; the components are those of the second moment about it.

    Parameters
    ----------
    deformations : (N, F, 3, 3) float
    reference : (F, 3, 3) float or None (identity)
    variance : float in (0, 1], fraction of the second moment to keep.
    n_components : int or None, overrides ``variance``.

    Returns
    -------
    basis : (k, F*9) float64, orthonormal rows (U^T).
    betas : (N, k) float64, the training bodies' coefficients.
    explained : (min(N, F*9),) float64, cumulative fraction explained by 1, 2, ... components.
    """
    d = np.asarray(deformations, dtype=np.float64)
    n = len(d)
    ref = np.broadcast_to(np.eye(3), d.shape[1:]) if reference is None else reference
    x = (d - ref).reshape(n, -1)
    gram = x @ x.T
    w, v = np.linalg.eigh(gram)
    w, v = w[::-1].clip(0), v[:, ::-1]
    total = w.sum() if w.sum() > 0 else 1.0
    explained = np.cumsum(w) / total
    if n_components is None:
        k = int(np.searchsorted(explained, variance - 1e-12) + 1)
    else:
        k = int(n_components)
    k = max(1, min(k, int((w > 1e-12 * w[0]).sum()) if w[0] > 0 else 1))
    basis = (v[:, :k] / np.sqrt(np.maximum(w[:k], 1e-300))).T @ x  # (k, F*9) orthonormal rows
    betas = x @ basis.T
    return basis, betas, explained


# --------------------------------------------------------------------------- eq. 4
def edge_operator(faces, n_vertices):
    """Sparse ``G`` with ``(G y)`` = the edges of mesh y, rows ordered (triangle t, edge j).

    Row ``2 t + j`` is ``y[f_t,j+1] - y[f_t,0]`` (j = 0, 1).

    Returns
    -------
    G : (2F, V) scipy.sparse.csr_matrix, float64
    """
    f = np.asarray(faces)
    n = len(f)
    rows = np.repeat(np.arange(2 * n), 2)
    cols = np.stack([f[:, 1], f[:, 0], f[:, 2], f[:, 0]], 1).ravel()
    vals = np.tile([1.0, -1.0], 2 * n)
    return sp.csr_matrix((vals, (rows, cols)), shape=(2 * n, n_vertices))


class MeshSolver:
    """Factorized least-squares solve of eq. 4: ``y = argmin |G y - e|^2`` with vertex 0 at 0.

    The matrix ``G^T G`` is fixed for a template, so it is factorized once (SuperLU, float32,
    symmetric mode, minimum-degree ordering); each mesh costs one sparse ``G^T e`` and two
    triangular solves. The result is defined up to a translation, fixed later by placement.

    Parameters
    ----------
    faces : (F, 3) int
    n_vertices : int
    dtype : numpy float dtype of the factorization and solves.
    """

    def __init__(self, faces, n_vertices, dtype=np.float32):
        g = edge_operator(faces, n_vertices)
        self.dtype = np.dtype(dtype)
        self.gt = g.T.tocsr().astype(self.dtype)
        lap = (g.T @ g).tocsc()[1:, 1:]
        self._lu = sla.splu(
            lap.astype(self.dtype),
            permc_spec="MMD_AT_PLUS_A",
            diag_pivot_thresh=0.0,
            options=dict(SymmetricMode=True),
        )
        self.n_vertices = n_vertices
        self.n_faces = len(faces)

    def solve(self, edges_cm):
        """Vertices from target edges.

        Parameters
        ----------
        edges_cm : (B, 3, F, 2) float, coordinate-major target edges (rows of G order).

        Returns
        -------
        vertices : (B, V, 3), vertex 0 at the origin.
        """
        b = len(edges_cm)
        e = np.asarray(edges_cm, dtype=self.dtype).reshape(b * 3, 2 * self.n_faces)
        rhs = self.gt @ e.T  # (V, 3B) = G^T e
        return self.solve_normal(rhs.reshape(self.n_vertices, b, 3).transpose(1, 0, 2))

    def solve_normal(self, rhs):
        """Vertices from a right-hand side ``G^T e`` already built.

        Parameters
        ----------
        rhs : (B, V, 3) float

        Returns
        -------
        vertices : (B, V, 3), vertex 0 at the origin.
        """
        b = len(rhs)
        r = np.asarray(rhs, dtype=self.dtype).transpose(1, 0, 2).reshape(self.n_vertices, 3 * b)
        x = self._lu.solve(np.asfortranarray(r[1:]))
        out = np.zeros((self.n_vertices, b * 3), dtype=self.dtype)
        out[1:] = x
        return out.reshape(self.n_vertices, b, 3).transpose(1, 0, 2)


# --------------------------------------------------------------------------- joints
def fit_joint_regressor(template, meshes, joints, n_neighbors=300, ridge=1e-7, reference=None):
    """Sparse affine joint regressor: each joint as a weighted sum of nearby vertices.

    For joint j the candidates are the ``n_neighbors`` template vertices nearest to it; the
    weights minimise ``sum_i |sum_v w_v y_iv - J_ij|^2 + ridge * n |w - 1/n|^2`` subject to
    ``sum_v w_v = 1`` (so the regressor commutes with translations).

    Parameters
    ----------
    template : (V, 3) float, meters
    meshes : (N, V, 3) float, training meshes
    joints : (N, J, 3) float, their joint centres
    n_neighbors : int
    ridge : float, relative to the mean squared centred coordinate.
    reference : (J, 3) float or None, joint positions near the template's, to pick the
        candidate vertices (default: the mean over ``joints``; pass the rest-pose mean when
        ``meshes`` include posed bodies).

    Returns
    -------
    regressor : (J, V) scipy.sparse.csr_matrix, float64, rows summing to 1.
    """
    template = np.asarray(template, dtype=np.float64)
    meshes = np.asarray(meshes, dtype=np.float64)
    joints = np.asarray(joints, dtype=np.float64)
    n_j = joints.shape[1]
    rows, cols, vals = [], [], []
    ref = joints.mean(0) if reference is None else np.asarray(reference, dtype=np.float64)
    for j in range(n_j):
        idx = np.argsort(np.sum((template - ref[j]) ** 2, axis=1))[:n_neighbors]
        m = len(idx)
        # centre on the target joint so the constraint makes the problem translation-free
        a = (meshes[:, idx, :] - joints[:, j : j + 1, :]).transpose(0, 2, 1).reshape(-1, m)
        lam = ridge * float(np.mean(a**2)) * len(a)
        w0 = np.full(m, 1.0 / m)
        # min |A w|^2 + lam |w - w0|^2  s.t. 1^T w = 1   (KKT system)
        kkt = np.zeros((m + 1, m + 1))
        kkt[:m, :m] = a.T @ a + lam * np.eye(m)
        kkt[:m, m] = kkt[m, :m] = 1.0
        rhs = np.concatenate([lam * w0, [1.0]])
        w = np.linalg.solve(kkt, rhs)[:m]
        rows += [j] * m
        cols += list(idx)
        vals += list(w)
    return sp.csr_matrix((vals, (rows, cols)), shape=(n_j, len(template)))
