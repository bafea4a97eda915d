"""Learning a SCAPE model from meshes in correspondence (paper section 3, eqs. 1-3).

`learn_arrays` is the core: template + pose set + shape set -> the arrays of a model file
(see `scapecap.body.model.ScapeModel`). It is deterministic; progress is reported through an
optional ``progress(stage: str, fraction: float)`` callback.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from scapecap.body import scape

__all__ = ["learn_arrays", "learn_model", "TrainingSet", "project_shapes", "sort_faces_by_part"]


def sort_faces_by_part(faces, face_parts):
    """Faces reordered so each part's triangles are contiguous (stable within a part).

    Returns
    -------
    faces : (F, 3), face_parts : (F,), order : (F,) the permutation applied.
    """
    order = np.argsort(face_parts, kind="stable")
    return np.asarray(faces)[order], np.asarray(face_parts)[order], order


def _noop(stage, fraction):
    return None


def learn_arrays(
    template,
    faces,
    vertex_parts,
    parents,
    part_names,
    pose_meshes,
    shape_meshes,
    shape_joints,
    *,
    pose_rotations=None,
    pose_joints=None,
    pose_bodies=None,
    pose_body_index=None,
    pose_body_betas=None,
    pose_model="linear",
    pose_shape_terms=None,
    neighbors=None,
    shape_betas=None,
    kinematics="axis_angle",
    variance=0.95,
    n_components=None,
    smooth_weight=1e-3,
    ridge=1e-5,
    active_tol=2e-6,
    source="",
    progress=None,
):
    """Learn the SCAPE model arrays.

    Parameters
    ----------
    template : (V, 3) float, meters, the template mesh in the rest pose (world frame).
    faces : (F, 3) int
    vertex_parts : (V,) int, body part of each vertex, in [0, P).
    parents : (P,) int, kinematic tree over parts (-1 for the root).
    part_names : list of P str
    pose_meshes : (K, V, 3) float, the template body in K poses.
    shape_meshes : (N, V, 3) float, N bodies in the rest pose (their part rotations are identity).
    shape_joints : (N, J, 3) float, their joint centres (for the joint regressor and placement).
    pose_rotations : (K, P, 3, 3) float or None
        Part rotations of the pose meshes from the skeleton (forward kinematics of the known
        joint angles); ``None`` estimates them by Procrustes alignment of each part.
    pose_joints : (K, J, 3) float or None, joint centres of the pose meshes (joint regressor).
    pose_bodies : (M, V, 3) float or None, rest meshes of other bodies some pose meshes show;
        ``pose_body_index`` (K,) int says which (-1: the template). For "linear" their pose
        deformations are learned in the template's frame, ``Q dx = D^-1 R^T dy`` with D the
        body's eq.-3 deformation, and pooled with the template's; for "structured" their
        offsets ``R^T dy - dx_body`` teach the shape terms; the active triangles, the placement and
        the joint regressor use the template's pose meshes only. None: the template alone.
    pose_body_betas : (M, k) float or None, the pose bodies' shape coefficients; None projects
        their deformations on the shape basis.
    pose_model : "linear" (the paper's Q_alpha, `scape.fit_pose_regression`) or "structured"
        (`scape.fit_structured_pose_regression`: pose offsets added to the body's rest edges D dx,
        with the structure of skinning, and depending on the shape).
    pose_shape_terms : int L or None, for "structured": the offsets depend on the first L shape
        coefficients (needs ``pose_bodies``); None: all k of them if there are pose bodies, else
        0. "linear" takes 0 only (the paper's Q depends on the pose alone).
    neighbors : list of P lists or None
        The parts whose relative rotations drive each part's pose deformation; default its
        neighbours in the tree. Skinned training data should add every part whose skinning
        weight reaches the part's vertices (see `influence_neighbors`): the deformation is then
        exactly linear in the features.
    shape_betas : (N, k) float or None
        Shape coefficients of the shape set to use instead of a PCA (the low-resolution model
        takes the full model's, so that the same beta means the same body in both).
    kinematics : str, name stored in the file (``"makehuman15"`` or ``"axis_angle"``).
    variance : float, fraction of shape variance to keep (ignored if ``n_components``).
    n_components : int or None
    smooth_weight : float, SCAPE smoothness weight (relative to squared edge length).
    ridge : float, ridge weight of the pose regression.
    active_tol : float, meters: triangles whose pose-set edges never deviate more than this
        from the template's get no pose regression (Q = I; rigid parts of hands, feet, head).
    source : str, recorded in the metadata.
    progress : callable(stage, fraction) or None

    Returns
    -------
    arrays : dict of numpy arrays, ready for `scapecap.body.model.save_arrays`.
    """
    progress = progress or _noop
    template = np.asarray(template, dtype=np.float64)
    vertex_parts = np.asarray(vertex_parts, dtype=np.int64)
    parents = np.asarray(parents, dtype=np.int64)
    n_parts = len(parents)
    pose_meshes = np.asarray(pose_meshes, dtype=np.float64)
    shape_meshes = np.asarray(shape_meshes, dtype=np.float64)

    fparts = scape.face_parts_from_vertex_parts(faces, vertex_parts)
    faces, fparts, _ = sort_faces_by_part(faces, fparts)
    n_faces = len(faces)
    pairs = scape.same_part_face_adjacency(faces, fparts)
    rest = scape.triangle_edges(template, faces)  # (F,3,2)

    # -- rigid part rotations of the pose set ------------------------------------------------
    progress("rotations", 0.0)
    rotations_from = "skeleton" if pose_rotations is not None else "procrustes"
    if pose_rotations is None:
        pose_rotations = scape.procrustes_rotations(template, pose_meshes, vertex_parts, n_parts)
    pose_rotations = np.asarray(pose_rotations, dtype=np.float64)

    # -- eq. 2: Q per triangle and pose, with smoothness (structured: the offsets directly) ----
    progress("pose deformations", 0.1)
    qsolver = scape.DeformationSolver(rest, pairs, smooth_weight=smooth_weight)
    dy = scape.triangle_edges(pose_meshes, faces)  # (K,F,3,2)
    rt = pose_rotations[:, fparts]  # (K,F,3,3)
    target = np.einsum("ktji,ktje->ktie", rt, dy)  # R^T dy
    own = np.ones(len(pose_meshes), dtype=bool)  # the template's own pose meshes
    index = -np.ones(len(pose_meshes), dtype=np.int64)
    if pose_model not in ("linear", "structured"):
        raise ValueError(f"pose_model: expected 'linear' or 'structured'; got {pose_model!r}")
    structured = pose_model == "structured"
    if pose_shape_terms and not (structured and pose_bodies is not None):
        raise ValueError("pose_shape_terms needs pose_model='structured' and pose_bodies (other bodies posed)")
    dk = None
    if pose_bodies is not None:
        index = np.asarray(pose_body_index, dtype=np.int64).reshape(len(pose_meshes))
        own = index < 0
        dk = qsolver.solve(scape.triangle_edges(np.asarray(pose_bodies, dtype=np.float64), faces))  # (M,F,3,3)
    if pose_bodies is not None and not structured:
        dinv = np.linalg.inv(dk)
        for m in np.unique(index[~own]):
            sel = np.flatnonzero(index == m)
            target[sel] = np.einsum("tij,ktje->ktie", dinv[m], target[sel])  # D^-1 R^T dy
        del dinv
    if structured:  # offsets o = R^T dy - dx_body
        q_edges = target
        q_edges[own] -= rest
        if pose_bodies is not None:
            body_edges = scape.triangle_edges(np.asarray(pose_bodies, dtype=np.float64), faces)
            for m in np.unique(index[~own]):
                q_edges[index == m] -= body_edges[m]
            del body_edges
    else:
        q_edges = np.empty_like(target)
        for s in range(0, len(target), 16):
            q = qsolver.solve(target[s : s + 16])
            q_edges[s : s + 16] = np.einsum("ktij,tje->ktie", q, rest)  # Q dx
            progress("pose deformations", 0.1 + 0.3 * min(1.0, (s + 16) / len(target)))
    del target, dy, rt

    # triangles that the pose set never deforms (beyond active_tol) keep Q = I: no regression
    # for them. Within each part the deforming ones come first (contiguous blocks).
    active = np.abs(q_edges[own] - (0.0 if structured else rest)).max(axis=(0, 2, 3)) > active_tol
    faces_q = faces  # the face order of qsolver
    order = np.lexsort((~active, fparts))
    faces, fparts, rest, active = faces[order], fparts[order], rest[order], active[order]
    q_edges = q_edges[:, order]
    n_active = np.array([int(np.sum(active & (fparts == p))) for p in range(n_parts)])

    root = int(np.nonzero(parents < 0)[0][0])
    place_idx = np.nonzero(vertex_parts == root)[0]

    # -- eq. 3: D per body (rest pose: R = I, Q = Q_alpha(I) = I, so the source edges are the
    # template's again and eq. 2's factorization serves eq. 3 too) ---------------------------
    progress("shape deformations", 0.4)
    dsolver = qsolver
    dys = scape.triangle_edges(shape_meshes, faces_q)
    dmats = np.empty((len(shape_meshes), n_faces, 3, 3))
    for s in range(0, len(dys), 16):
        dmats[s : s + 16] = dsolver.solve(dys[s : s + 16])[:, order]
        progress("shape deformations", 0.4 + 0.3 * min(1.0, (s + 16) / len(dys)))
    del dsolver, dys

    # -- PCA ---------------------------------------------------------------------------------
    progress("shape PCA", 0.7)
    if shape_betas is None:
        basis, betas, explained = scape.shape_pca(dmats, variance=variance, n_components=n_components)
    else:  # coefficients given (the full model's): the basis that reproduces them best
        betas = np.asarray(shape_betas, dtype=np.float64)
        x = (dmats - np.eye(3)).reshape(len(dmats), -1)
        basis, *_ = np.linalg.lstsq(betas, x, rcond=None)  # (k, 9F)
        explained = np.array([1.0 - np.sum((x - betas @ basis) ** 2) / max(np.sum(x**2), 1e-300)])
        explained = np.repeat(explained, len(basis))
    del dmats
    k = len(basis)
    std = betas.std(axis=0)
    if pose_bodies is not None and pose_body_betas is None:  # project their D on the basis
        x = (dk[:, order] - np.eye(3)).reshape(len(dk), -1)
        pose_body_betas = np.linalg.lstsq(basis.T, x.T, rcond=None)[0].T
    del dk

    # -- Q_alpha(R), or the structured offsets: regression on the influencing parts' relative
    # rotations (and, structured, their products with the shape coefficients) ----------------
    progress("pose regression", 0.75)
    if neighbors is None:
        neighbors = scape.part_neighbors(parents)
    neighbors = [sorted(set(int(q) for q in nb) - {p}) for p, nb in enumerate(neighbors)]
    feats = scape.pose_features(pose_rotations, neighbors)
    n_terms = int(pose_shape_terms if pose_shape_terms is not None else
                  (k if structured and pose_bodies is not None else 0))
    if n_terms > k:
        raise ValueError(f"pose_shape_terms {n_terms} exceeds the {k} shape components")
    z = np.zeros((len(pose_meshes), n_terms))
    if n_terms:
        z[~own] = np.asarray(pose_body_betas, dtype=np.float64)[index[~own], :n_terms] / std[:n_terms]
    pslices = [(s, s + int(na)) for (s, _), na in zip(_slices(fparts, n_parts), n_active)]
    if structured:
        coefs = scape.fit_structured_pose_regression(feats, q_edges, np.where(active, fparts, -1), z, ridge=ridge)
        fit = scape.predict_structured_offsets(feats, coefs, z, n_faces, pslices)
    else:
        coefs = scape.fit_pose_regression(feats, q_edges, rest, np.where(active, fparts, -1), ridge=ridge)
        fit = scape.predict_pose_edges(feats, coefs, rest.transpose(1, 0, 2), pslices)
    pose_fit_rms = float(np.sqrt(np.mean((fit - q_edges.transpose(0, 2, 1, 3)) ** 2)))
    del fit, q_edges

    basis_cm = basis.reshape(k, n_faces, 3, 3).transpose(0, 2, 3, 1).reshape(k, -1)  # (k,(i,j,t))
    scale = np.abs(basis_cm).max(axis=1)
    scale[scale == 0] = 1.0
    beta_mean = betas.mean(axis=0)
    beta_std = std

    arrays = dict(
        format_version=np.array(1),
        kinematics=np.array(kinematics),
        template=template.astype(np.float32),
        faces=faces.astype(np.int32),
        vertex_parts=vertex_parts.astype(np.int16),
        face_parts=fparts.astype(np.int16),
        parents=parents.astype(np.int16),
        pose_neighbors=_neighbor_matrix(neighbors),
        place_idx=place_idx.astype(np.int32),
        part_names=np.array(list(part_names)),
        pose_coef=np.concatenate([c.ravel() for c in coefs]).astype(np.float16),
        pose_coef_sizes=np.array([c.shape for c in coefs], dtype=np.int64),
        pose_active=n_active.astype(np.int32),
        shape_basis=(basis_cm / scale[:, None]).astype(np.float16),
        shape_scale=scale.astype(np.float32),
        beta_std=beta_std.astype(np.float32),
        beta_mean=beta_mean.astype(np.float32),
        shape_betas=betas.astype(np.float32),
    )
    # float16 storage of the pose coefficients: relative error 5e-4 of values that move edges
    # by millimetres, i.e. well below a micrometre
    if n_terms:  # the structured offsets' shape coefficients z = beta[:L] * pose_shape_scale
        arrays["pose_shape_scale"] = (1.0 / std[:n_terms]).astype(np.float32)
    if structured:
        arrays["pose_model"] = np.array("structured")

    # -- joint regressor and rest placement ----------------------------------------------------
    progress("joints", 0.9)
    jm = [shape_meshes]
    jj = [np.asarray(shape_joints, dtype=np.float64)]
    if pose_joints is not None:
        jm.append(pose_meshes[own])
        jj.append(np.asarray(pose_joints, dtype=np.float64)[own])
    jreg = scape.fit_joint_regressor(
        template, np.concatenate(jm), np.concatenate(jj), reference=jj[0].mean(axis=0)
    ).tocoo()
    n_j = jj[0].shape[1]
    arrays.update(
        jreg_rows=jreg.row.astype(np.int32),
        jreg_cols=jreg.col.astype(np.int32),
        jreg_vals=jreg.data.astype(np.float32),
        jreg_shape=np.array([n_j, len(template)]),
        rest_offset=np.zeros(3),
        rest_offset_basis=np.zeros((3, k)),
    )
    offset, offset_basis = _rest_placement(arrays, template, shape_meshes, betas)
    arrays["rest_offset"], arrays["rest_offset_basis"] = offset, offset_basis
    c_reg = jreg.tocsr()[root] @ template  # (3,) regressed rest root pivot
    arrays["place_coef"] = _placement_regression(
        template, pose_meshes[own], pose_rotations[own], None if pose_joints is None else np.asarray(pose_joints)[own],
        place_idx, root, c_reg, feats[root][own]
    ).astype(np.float32)

    meta = dict(
        format_version=1,
        source=source,
        kinematics=kinematics,
        vertices=int(len(template)),
        faces=int(n_faces),
        parts=int(n_parts),
        pose_meshes=int(len(pose_meshes)),
        shape_meshes=int(len(shape_meshes)),
        n_betas=int(k),
        variance_kept=float(explained[k - 1]),
        variance_explained=[float(x) for x in explained[: min(len(explained), 50)]],
        pose_rotations=rotations_from,
        pose_features="entries of R_p^T R_q - I for the parts q in pose_neighbors[p]",
        pose_regression_rms_m=pose_fit_rms,
        pose_active_triangles=int(n_active.sum()),
        shape_pca="PCA of D - I about the template (second moment); prior N(beta_mean, beta_std^2)",
        smooth_weight=smooth_weight,
        ridge=ridge,
    )
    if pose_bodies is not None:
        meta["pose_bodies"] = int(len(pose_bodies))
        arrays["pose_body_betas"] = np.asarray(pose_body_betas, dtype=np.float32)
    if n_terms:
        meta["pose_shape_terms"] = n_terms
    if structured:
        meta["pose_model"] = "structured"
    arrays["metadata"] = np.array(json.dumps(meta))
    progress("done", 1.0)
    return arrays


def _placement_regression(template, pose_meshes, rotations, pose_joints, idx, root, c_rest, feats):
    """Linear map from the root's pose features to the root-frame offset of the root part's
    centroid from its rigid motion (skinning blends the root part with its neighbours, so it
    does not move rigidly). Zero if the pose set's root pivots are unknown.

    Returns
    -------
    coef : (n_features_root, 3) float64
    """
    if pose_joints is None or feats.shape[1] == 0:
        return np.zeros((feats.shape[1], 3))
    pj = np.asarray(pose_joints)[:, root]
    t = pj - np.median(pj, axis=0)
    g = np.asarray(rotations)[:, root]
    mean_y = np.asarray(pose_meshes)[:, idx].mean(axis=1)
    r = np.einsum("kji,kj->ki", g, mean_y - c_rest - t) - (np.asarray(template)[idx].mean(0) - c_rest)
    lam = 1e-6 * max(float(np.mean(feats**2)), 1e-12) * len(feats)
    return np.linalg.solve(feats.T @ feats + lam * np.eye(feats.shape[1]), feats.T @ r)


def _neighbor_matrix(neighbors):
    n = len(neighbors)
    m = np.zeros((n, n), np.int8)
    for p, nb in enumerate(neighbors):
        m[p, nb] = 1
    return m


def influence_neighbors(parents, faces, vertex_parts, part_weights, threshold=1e-3):
    """Parts driving each part's deformation: its tree neighbours plus every part whose
    skinning weight exceeds ``threshold`` on a vertex of the part's triangles.

    Parameters
    ----------
    parents : (P,) int; faces : (F, 3) int; vertex_parts : (V,) int
    part_weights : (V, P) float, skinning weights summed per part.

    Returns
    -------
    neighbors : list of P sorted lists of int
    """
    fp = scape.face_parts_from_vertex_parts(faces, vertex_parts)
    nb = scape.part_neighbors(parents)
    out = []
    for p in range(len(parents)):
        verts = np.unique(np.asarray(faces)[fp == p])
        infl = np.nonzero(np.asarray(part_weights)[verts].max(axis=0) > threshold)[0]
        out.append(sorted((set(nb[p]) | set(int(q) for q in infl)) - {p}))
    return out


def _slices(face_parts, n_parts):
    counts = np.bincount(face_parts, minlength=n_parts)
    starts = np.concatenate([[0], np.cumsum(counts)])
    return [(int(starts[i]), int(starts[i + 1])) for i in range(n_parts)]


def _rest_placement(arrays, template, shape_meshes, betas):
    """Affine placement of the rest mesh: translation = t0 + Tb beta.

    t0 makes beta = 0 land exactly on the template; Tb is the least-squares fit of the shape
    set's own placements (mean offset between each body and its anchored reconstruction).
    """
    from scapecap.body.model import AxisAngleKinematics, ScapeModel

    tmp = dict(arrays)
    tmp["kinematics"] = np.array("axis_angle")
    m = ScapeModel(tmp, kinematics=AxisAngleKinematics(arrays["parents"]))
    t0 = np.mean(template - m._rest0, axis=0)
    recon = m._rest0 + np.einsum("nk,kvc->nvc", betas, m._rest_basis)
    ti = np.mean(shape_meshes - recon, axis=1) - t0  # (N,3)
    tb, *_ = np.linalg.lstsq(betas, ti, rcond=None)  # (k,3)
    return t0, tb.T


def project_shapes(model, meshes, method="vertices", smooth_weight=None):
    """Shape coefficients of rest-pose bodies.

    Parameters
    ----------
    model : ScapeModel
    meshes : (N, V, 3) float, bodies in the rest pose, in correspondence with the template,
        placed like the training bodies (standing on z = 0).
    method : "vertices" (default) or "deformations"
        "vertices": the least-squares fit of the rest mesh ``model.tpose(beta)`` (affine in
        beta) to the body's vertices, i.e. the closest body of the shape space.
        "deformations": the paper's projection of the body's eq.-3 deformations D on the PCA
        basis (minimises the error in D, which integrates into larger vertex errors).

    Returns
    -------
    betas : (N, n_betas) float64
    """
    meshes = np.asarray(meshes, dtype=np.float64)
    if meshes.ndim != 3 or meshes.shape[1:] != (model.n_vertices, 3):
        raise ValueError(f"meshes must be (N, {model.n_vertices}, 3); got {meshes.shape}")
    if method == "vertices":
        z = np.zeros(model.n_betas)
        y0 = model.tpose(z).astype(np.float64).ravel()
        basis = model._rest_basis + model._rest_offset_basis.T[:, None, :]  # (k,V,3)
        a = basis.reshape(model.n_betas, -1).T
        sol, *_ = np.linalg.lstsq(a, (meshes.reshape(len(meshes), -1) - y0).T, rcond=None)
        return sol.T
    if method != "deformations":
        raise ValueError(f"method must be 'vertices' or 'deformations'; got {method!r}")
    sw = model.metadata.get("smooth_weight", 1e-2) if smooth_weight is None else smooth_weight
    rest = scape.triangle_edges(model.template.astype(np.float64), model.faces)
    pairs = scape.same_part_face_adjacency(model.faces, model.face_parts)
    solver = scape.DeformationSolver(rest, pairs, smooth_weight=sw)
    basis = model._basis.astype(np.float64)  # (k, 9F) coordinate-major
    out = []
    for s in range(0, len(meshes), 16):
        d = solver.solve(scape.triangle_edges(meshes[s : s + 16], model.faces))  # (n,F,3,3)
        x = (d - np.eye(3)).transpose(0, 2, 3, 1).reshape(len(d), -1)
        out.append(x @ basis.T)
    return np.concatenate(out)


@dataclass
class TrainingSet:
    """Registered meshes for learning (all in correspondence with ``template``; meters, world).

    Attributes
    ----------
    template : (V, 3); faces : (F, 3); vertex_parts : (V,); parents : (P,); part_names : list
    pose_meshes : (K, V, 3), the template body in K poses
    shape_meshes : (N, V, 3), N bodies in the template pose
    shape_joints : (N, J, 3), their joint centres
    pose_rotations : (K, P, 3, 3) or None (Procrustes); pose_joints : (K, J, 3) or None
    pose_bodies : (M, V, 3) or None, pose_body_index : (K,) or None (see `learn_arrays`)
    neighbors : list of P lists or None (see `learn_arrays`)
    kinematics : str, the skeleton's name in the model file
    source : str, for the metadata
    """

    template: np.ndarray
    faces: np.ndarray
    vertex_parts: np.ndarray
    parents: np.ndarray
    part_names: list
    pose_meshes: np.ndarray
    shape_meshes: np.ndarray
    shape_joints: np.ndarray
    pose_rotations: np.ndarray | None = None
    pose_joints: np.ndarray | None = None
    pose_bodies: np.ndarray | None = None
    pose_body_index: np.ndarray | None = None
    neighbors: list | None = None
    kinematics: str = "axis_angle"
    source: str = ""


def learn_model(ts, *, variance=0.95, n_components=None, lowres_faces=3000, progress=None,
                **options):
    """Learn the full model and (if ``lowres_faces``) the low-resolution one, as file arrays.

    The low-resolution template is the full template decimated by `lowres.decimate`; its
    model is learned from the same training meshes restricted to the kept vertices, and the
    file also stores the barycentric map from full vertices to low-resolution triangles.

    Returns
    -------
    arrays : dict of numpy arrays (low-resolution ones under ``lowres/``).
    """
    progress = progress or _noop

    def sub(lo, hi):
        return lambda stage, x: progress(stage, lo + (hi - lo) * x)

    common = dict(
        kinematics=ts.kinematics, variance=variance, n_components=n_components, source=ts.source,
        pose_rotations=ts.pose_rotations, pose_joints=ts.pose_joints, neighbors=ts.neighbors,
        pose_body_index=ts.pose_body_index, **options,
    )
    frac = 0.75 if lowres_faces else 1.0
    arrays = learn_arrays(
        ts.template, ts.faces, ts.vertex_parts, ts.parents, ts.part_names,
        ts.pose_meshes, ts.shape_meshes, ts.shape_joints, pose_bodies=ts.pose_bodies, progress=sub(0.0, frac),
        **common,
    )
    if not lowres_faces:
        return arrays
    from scapecap.body import lowres

    progress("decimate", frac)
    keep, faces_low = lowres.decimate(ts.template, ts.faces, lowres_faces, ts.vertex_parts)
    common["n_components"] = None
    common["shape_betas"] = arrays["shape_betas"].astype(np.float64)  # same shape coordinates
    if "pose_body_betas" in arrays:
        common["pose_body_betas"] = arrays["pose_body_betas"].astype(np.float64)
    common["pose_shape_terms"] = len(arrays.get("pose_shape_scale", ()))  # the full model's L
    low = learn_arrays(
        ts.template[keep], faces_low, ts.vertex_parts[keep], ts.parents, ts.part_names,
        ts.pose_meshes[:, keep], ts.shape_meshes[:, keep], ts.shape_joints,
        pose_bodies=None if ts.pose_bodies is None else ts.pose_bodies[:, keep],
        progress=sub(frac + 0.05, 0.98), **common,
    )
    low["beta_mean"], low["beta_std"] = arrays["beta_mean"], arrays["beta_std"]
    fi, w, _ = lowres.barycentric_map(ts.template, ts.template[keep], low["faces"])
    for key, val in low.items():
        if key not in ("format_version", "kinematics", "parents", "part_names", "pose_neighbors"):
            arrays["lowres/" + key] = val
    arrays["lowres_vertex_map"] = keep.astype(np.int32)
    arrays["lowres_bary_faces"] = fi.astype(np.int32)
    arrays["lowres_bary_weights"] = w.astype(np.float32)
    progress("done", 1.0)
    return arrays
