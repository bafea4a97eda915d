"""Multi-camera calibration from board images (``scapecap calibrate``).

Steps: detect the board in every image (:mod:`scapecap.calib.detect`); intrinsics per camera
(``cv2.calibrateCamera``); extrinsics of every camera in one world frame, defined by the floor
image (board lying on the floor, printed face up; DESIGN.md) and chained through shared board
views; a joint bundle adjustment over all intrinsics, extrinsics and board poses
(``scipy.optimize.least_squares`` with a sparse Jacobian); plausibility checks.

Poses are (4, 4) float64 rigid transforms ``T_a_b`` taking b-frame points to the a frame.
Residuals and RMS values are in pixels; RMS is ``sqrt(mean(du^2 + dv^2))`` over corners.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

from scapecap.calib.board import FLOOR_BOARD_TO_WORLD, Board
from scapecap.calib.detect import MAX_BLUR_PX, MIN_CORNER_FRACTION, Detection, detect_board, make_detector
from scapecap.errors import InputError
from scapecap.geometry.camera import Camera
from scapecap.geometry.rotations import rotvec_matrices
from scapecap.io.files import list_images, natural_key, read_image

#: Default minimum of usable images per camera.
MIN_IMAGES = 4
#: Default: a camera whose reprojection RMS after the adjustment exceeds this fails (pixels).
MAX_RMS_PX = 2.0


@dataclass
class CameraReport:
    """Per-camera calibration summary."""

    name: str
    images_used: list = field(default_factory=list)
    images_without_board: list = field(default_factory=list)
    images_rejected: dict = field(default_factory=dict)  # image -> reason
    rms_intrinsics_px: float = float("nan")
    rms_before_px: float = float("nan")
    rms_after_px: float = float("nan")
    corners_dropped: int = 0

    def as_dict(self) -> dict:
        return {
            "images_used": len(self.images_used),
            "images_without_board": list(self.images_without_board),
            "images_rejected": dict(self.images_rejected),
            "corners_dropped": int(self.corners_dropped),
            "rms_intrinsics_px": float(self.rms_intrinsics_px),
            "rms_before_px": float(self.rms_before_px),
            "rms_after_px": float(self.rms_after_px),
        }


@dataclass
class CalibrationResult:
    cameras: list
    reports: list
    floor_image: str
    board_poses: dict  # image -> (4, 4) T_world_board
    warnings: list = field(default_factory=list)

    def metadata(self, board: Board | None = None) -> dict:
        """Plain dict for the calibration file's ``metadata``."""
        from scapecap.calib.board import board_document

        md = {"calibrated_by": "scapecap calibrate", "floor_image": self.floor_image,
              "cameras": {r.name: r.as_dict() for r in self.reports}}
        if board is not None:
            md["board"] = board_document(board)
        return md


# ---------------------------------------------------------------------------- small geometry
def rt_to_T(rvec, tvec) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, float).reshape(3))[0]
    T[:3, 3] = np.asarray(tvec, float).ravel()
    return T


def T_to_rt(T) -> tuple[np.ndarray, np.ndarray]:
    return cv2.Rodrigues(np.ascontiguousarray(T[:3, :3]))[0].ravel(), T[:3, 3].copy()


def invert_T(T) -> np.ndarray:
    Ti = np.eye(4)
    Ti[:3, :3] = T[:3, :3].T
    Ti[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return Ti


def _project(points_cam, fx, fy, cx, cy, dist):
    """(M, 3) camera-frame points with per-point intrinsics (M,) and dist (M, 5) -> (M, 2) pixels."""
    z = points_cam[:, 2]
    x, y = points_cam[:, 0] / z, points_cam[:, 1] / z
    k1, k2, p1, p2, k3 = dist.T
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([fx * xd + cx, fy * yd + cy], axis=1)


# ---------------------------------------------------------------------------- images and detection
def board_image_files(folder) -> tuple[list[str], dict]:
    """Cameras and image files of a board image folder ``DIR/<cam>/*.png|jpg``.

    Returns (camera names in natural order, {camera: {image name (stem): Path}}).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: board image folder not found")
    cams = sorted([p.name for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".")], key=natural_key)
    files = {c: {p.stem: p for p in list_images(folder / c)} for c in cams}
    cams = [c for c in cams if files[c]]
    if not cams:
        raise InputError(f"{folder}: no camera folders with images (expected {folder}/<cam>/*.png)")
    return cams, {c: files[c] for c in cams}


def detect_all(board: Board, files: dict, min_corner_fraction=MIN_CORNER_FRACTION, max_blur_px=MAX_BLUR_PX,
               progress=None) -> tuple[dict, dict, dict]:
    """Detect the board in every image.

    files : {camera: {image name: Path or (H, W[, 3]) uint8 array}}

    Returns (detections {cam: {image: Detection}}, rejected {cam: {image: reason}},
    sizes {cam: (w, h)}).
    """
    detector = make_detector(board)
    detections, rejected, sizes = {}, {}, {}
    for cam, images in files.items():
        detections[cam], rejected[cam] = {}, {}
        for name in sorted(images, key=natural_key):
            src = images[name]
            img = read_image(src, cv2.IMREAD_GRAYSCALE) if isinstance(src, (str, Path)) else np.asarray(src)
            wh = (img.shape[1], img.shape[0])
            if cam not in sizes:
                sizes[cam] = wh
            elif sizes[cam] != wh:
                raise InputError(f"{src if isinstance(src, (str, Path)) else cam + '/' + name}: image is {wh[0]}x{wh[1]} "
                                 f"but camera '{cam}' images are {sizes[cam][0]}x{sizes[cam][1]}")
            det, reason = detect_board(board, img, min_corner_fraction, max_blur_px, detector)
            if det is None:
                rejected[cam][name] = reason
            else:
                detections[cam][name] = det
            if progress is not None:
                progress(1)
    return detections, rejected, sizes


# ---------------------------------------------------------------------------- intrinsics
def _calibrate_camera(board, detections, names, size_wh, camera, fix_k3):
    obj = board.object_points()
    objp = [obj[detections[n].ids].astype(np.float32) for n in names]
    imgp = [detections[n].corners.astype(np.float32).reshape(-1, 1, 2) for n in names]
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    try:
        return cv2.calibrateCamera(objp, imgp, tuple(size_wh), None, None, flags=flags, criteria=crit)
    except cv2.error as e:
        raise InputError(f"camera '{camera}': intrinsic calibration failed ({str(e).strip().splitlines()[-1]})") from None


def calibrate_intrinsics(board: Board, detections: dict, size_wh, camera: str, fix_k3: bool = True,
                         min_images: int = MIN_IMAGES, outlier_sigmas: float = 4.0, outlier_min_px: float = 0.25,
                         outlier_rounds: int = 2):
    """Intrinsics of one camera with ``cv2.calibrateCamera``, with rounds of outlier removal.

    Corners reprojecting further than ``max(outlier_min_px, outlier_sigmas * 1.4826 * median)``
    from the first solution are dropped (mislocated corners), then the camera is re-solved.

    Returns (K (3, 3), dist (5,), rms px, {image: T_cam_board (4, 4)}, cleaned detections,
    number of corners dropped).
    """
    names = sorted(detections, key=natural_key)
    if len(names) < min_images:
        raise InputError(f"camera '{camera}': only {len(names)} usable board image(s) "
                         f"({', '.join(names) or 'none'}); need at least {min_images}")
    rms, K, dist, rvecs, tvecs = _calibrate_camera(board, detections, names, size_wh, camera, fix_k3)
    obj = board.object_points()
    nx = board.inner_corners[0]
    current, dropped = dict(detections), 0
    for _ in range(outlier_rounds):
        errs = {}
        for n, r, t in zip(names, rvecs, tvecs):
            d = current[n]
            proj = cv2.projectPoints(obj[d.ids], r, t, K, dist)[0].reshape(-1, 2)
            errs[n] = np.linalg.norm(proj - d.corners, axis=1)
        allerr = np.concatenate(list(errs.values()))
        limit = max(outlier_min_px, outlier_sigmas * 1.4826 * float(np.median(allerr)))
        cleaned, n_drop = {}, 0
        for n in names:
            d, keep = current[n], errs[n] <= limit
            n_drop += int((~keep).sum())
            ids = d.ids[keep]
            if len(ids) >= 6 and len(np.unique(ids % nx)) >= 2 and len(np.unique(ids // nx)) >= 2:
                cleaned[n] = Detection(ids, d.corners[keep], d.blur_px)
        if not n_drop:
            break
        dropped += n_drop
        current = cleaned
        names = sorted(current, key=natural_key)
        if len(names) < min_images:
            raise InputError(f"camera '{camera}': only {len(names)} usable board image(s) after removing "
                             f"mislocated corners; need at least {min_images}")
        rms, K, dist, rvecs, tvecs = _calibrate_camera(board, current, names, size_wh, camera, fix_k3)
    cleaned = current
    poses = {n: rt_to_T(r, t) for n, r, t in zip(names, rvecs, tvecs)}
    return K, np.asarray(dist, float).ravel()[:5], float(rms), poses, cleaned, dropped


# ---------------------------------------------------------------------------- extrinsics
def chain_extrinsics(cams: list[str], poses: dict, floor_image: str, counts: dict):
    """Place every camera in the world defined by the floor image, through shared board views.

    poses : {cam: {image: T_cam_board}}; counts : {cam: {image: number of corners}}.

    Returns ({cam: T_cam_world}, {image: T_world_board}); cameras that cannot be linked are missing.
    """
    F = np.eye(4)
    F[:3, :3] = FLOOR_BOARD_TO_WORLD
    boards = {floor_image: F}
    placed = {}
    changed = True
    while changed:
        changed = False
        for c in cams:
            if c in placed:
                continue
            shared = [i for i in poses[c] if i in boards]
            if shared:
                best = max(shared, key=lambda i: (i == floor_image, counts[c][i]))
                placed[c] = poses[c][best] @ invert_T(boards[best])
                changed = True
        for c, T_cw in placed.items():
            for i, T_cb in poses[c].items():
                if i not in boards:
                    boards[i] = invert_T(T_cw) @ T_cb
                    changed = True
    return placed, boards


# ---------------------------------------------------------------------------- bundle adjustment
@dataclass
class _Problem:
    cam_idx: np.ndarray  # (M,)
    img_idx: np.ndarray  # (M,) -1 for the floor image (fixed)
    X: np.ndarray  # (M, 3) board points
    uv: np.ndarray  # (M, 2) observations
    n_cams: int
    n_boards: int


NCAM = 15  # fx fy cx cy k1 k2 p1 p2 k3 rx ry rz tx ty tz
NBOARD = 6


def _unpack(x, pb: _Problem):
    cp = x[: pb.n_cams * NCAM].reshape(pb.n_cams, NCAM)
    bp = x[pb.n_cams * NCAM:].reshape(pb.n_boards, NBOARD)
    return cp, bp


def _residuals(x, pb: _Problem, F: np.ndarray, fix_k3: bool):
    cp, bp = _unpack(x, pb)
    Rc = rotvec_matrices(cp[:, 9:12])
    Rb = np.concatenate([rotvec_matrices(bp[:, :3]), F[None, :3, :3]])  # index -1 -> floor
    tb = np.concatenate([bp[:, 3:], F[None, :3, 3]])
    ib = pb.img_idx
    pw = np.einsum("mij,mj->mi", Rb[ib], pb.X) + tb[ib]  # x_world = R_wb X + t_wb
    c = pb.cam_idx
    pc = np.einsum("mij,mj->mi", Rc[c], pw) + cp[c, 12:15]  # x_cam = R_cw x_world + t_cw
    dist = cp[c, 4:9].copy()
    if fix_k3:
        dist[:, 4] = 0
    uv = _project(pc, cp[c, 0], cp[c, 1], cp[c, 2], cp[c, 3], dist)
    return (uv - pb.uv).ravel()


def _sparsity(pb: _Problem, fix_k3: bool):
    M = len(pb.cam_idx)
    n = pb.n_cams * NCAM + pb.n_boards * NBOARD
    S = lil_matrix((2 * M, n), dtype=np.int8)
    rows = np.arange(M)
    for k in range(NCAM):
        if fix_k3 and k == 8:
            continue
        S[2 * rows, pb.cam_idx * NCAM + k] = 1
        S[2 * rows + 1, pb.cam_idx * NCAM + k] = 1
    has = pb.img_idx >= 0
    for k in range(NBOARD):
        cols = pb.n_cams * NCAM + pb.img_idx[has] * NBOARD + k
        S[2 * rows[has], cols] = 1
        S[2 * rows[has] + 1, cols] = 1
    return S.tocsr()


def bundle_adjust(board: Board, cams: list[str], intr: dict, T_cw: dict, T_wb: dict, detections: dict,
                  floor_image: str, fix_k3: bool = True, loss: str = "huber", f_scale: float = 1.0):
    """Joint refinement of intrinsics, camera poses and board poses (floor board fixed: it is the world).

    intr : {cam: (K, dist)}; T_cw : {cam: T_cam_world}; T_wb : {image: T_world_board}.

    Returns (intr, T_cw, T_wb, per-camera RMS before, per-camera RMS after), RMS as dicts.
    """
    images = [i for i in sorted(T_wb, key=natural_key) if i != floor_image]
    img_index = {i: k for k, i in enumerate(images)}
    img_index[floor_image] = -1
    obj = board.object_points()
    ci, ii, X, uv = [], [], [], []
    for k, c in enumerate(cams):
        for i, d in detections[c].items():
            if i not in img_index:
                continue
            ci.append(np.full(len(d.ids), k))
            ii.append(np.full(len(d.ids), img_index[i]))
            X.append(obj[d.ids])
            uv.append(d.corners)
    pb = _Problem(np.concatenate(ci), np.concatenate(ii), np.concatenate(X), np.concatenate(uv), len(cams), len(images))
    F = np.eye(4)
    F[:3, :3] = FLOOR_BOARD_TO_WORLD
    x0 = []
    for c in cams:
        K, dist = intr[c]
        r, t = T_to_rt(T_cw[c])
        x0 += [K[0, 0], K[1, 1], K[0, 2], K[1, 2], *np.r_[dist, np.zeros(5)][:5], *r, *t]
    for i in images:
        r, t = T_to_rt(T_wb[i])
        x0 += [*r, *t]
    x0 = np.asarray(x0, float)

    def per_camera_rms(x):
        e = _residuals(x, pb, F, fix_k3).reshape(-1, 2)
        sq = (e ** 2).sum(axis=1)
        return {c: float(np.sqrt(sq[pb.cam_idx == k].mean())) for k, c in enumerate(cams)}

    before = per_camera_rms(x0)
    res = least_squares(_residuals, x0, jac_sparsity=_sparsity(pb, fix_k3), args=(pb, F, fix_k3), method="trf",
                        x_scale="jac", loss=loss, f_scale=f_scale, ftol=1e-9, xtol=1e-10, gtol=1e-10, max_nfev=100,
                        tr_options={"atol": 1e-14, "btol": 1e-14})  # tight LSMR: else it stalls
    after = per_camera_rms(res.x)
    cp, bp = _unpack(res.x, pb)
    intr_out, T_cw_out, T_wb_out = {}, {}, {floor_image: F}
    for k, c in enumerate(cams):
        p = cp[k]
        K = np.array([[p[0], 0, p[2]], [0, p[1], p[3]], [0, 0, 1.0]])
        dist = p[4:9].copy()
        if fix_k3:
            dist[4] = 0
        intr_out[c] = (K, dist)
        T_cw_out[c] = rt_to_T(p[9:12], p[12:15])
    for k, i in enumerate(images):
        T_wb_out[i] = rt_to_T(bp[k, :3], bp[k, 3:])
    return intr_out, T_cw_out, T_wb_out, before, after


# ---------------------------------------------------------------------------- checks
def check_plausible(cams: list[str], T_cw: dict, poses: dict, floor_image: str):
    """Cameras above the floor; every board seen from its printed side (a mirrored world or a
    mirrored detection shows as a board seen from behind). InputError naming cameras and images."""
    behind = []
    for c in cams:
        for i, T in poses[c].items():
            n = T[:3, 2]  # board z (into the printed face) in the camera frame
            if float(n @ T[:3, 3]) <= 0:
                behind.append(f"{c}/{i}")
    if behind:
        raise InputError(f"board seen from behind (mirrored image or detection) in {', '.join(behind[:8])}"
                         f"{' ...' if len(behind) > 8 else ''}")
    below = []
    for c in cams:
        centre = -T_cw[c][:3, :3].T @ T_cw[c][:3, 3]
        if centre[2] <= 0:
            below.append(f"{c} (z = {centre[2]:.2f} m)")
    if below:
        raise InputError(f"camera(s) below the floor: {', '.join(below)}; the floor image '{floor_image}' must show "
                         "the board lying on the floor, printed face up (choose it with --floor-image)")


# ---------------------------------------------------------------------------- the whole pipeline
def calibrate_rig(board: Board, detections: dict, sizes: dict, cams: list[str] | None = None,
                  floor_image: str | None = None, rejected: dict | None = None, fix_k3: bool = True,
                  min_images: int = MIN_IMAGES, loss: str = "huber", max_rms_px: float = MAX_RMS_PX) -> CalibrationResult:
    """Calibrate all cameras from board detections (:func:`detect_all`).

    Parameters
    ----------
    board : Board
    detections : {cam: {image: Detection}}
    sizes : {cam: (w, h)}
    cams : camera order (default: natural order of ``detections``' keys)
    floor_image : image name of the board on the floor (default: the first image name)
    rejected : {cam: {image: reason}} for the report
    fix_k3 : estimate k1 k2 p1 p2 only (k3 = 0)
    min_images : fewest usable images per camera (else InputError naming it)
    loss : robust loss of the bundle adjustment (scipy ``least_squares``; scale 1 px)
    max_rms_px : a camera above this RMS after the adjustment fails the calibration
    """
    cams = list(cams) if cams is not None else sorted(detections, key=natural_key)
    rejected = rejected or {c: {} for c in cams}
    all_images = sorted({i for c in cams for i in list(detections[c]) + list(rejected.get(c, {}))}, key=natural_key)
    if floor_image is None:
        if not all_images:
            raise InputError("no board images")
        floor_image = all_images[0]
    elif floor_image not in all_images:
        stem = Path(floor_image).stem
        if stem in all_images:
            floor_image = stem
        else:
            raise InputError(f"--floor-image: no image '{floor_image}' (images: {', '.join(all_images[:6])} ...)")
    if not any(floor_image in detections[c] for c in cams):
        why = "; ".join(f"{c}: {rejected.get(c, {}).get(floor_image, 'missing')}" for c in cams)
        raise InputError(f"floor image '{floor_image}': the board was not found in any camera ({why})")
    reports, warnings, intr, poses, counts, cleaned = [], [], {}, {}, {}, {}
    for c in cams:
        rep = CameraReport(c)
        rep.images_rejected = {i: r for i, r in rejected.get(c, {}).items() if r != "no board"}
        rep.images_without_board = [i for i, r in rejected.get(c, {}).items() if r == "no board"]
        if rep.images_without_board:
            warnings.append(f"camera '{c}': board not found in {', '.join(rep.images_without_board)}")
        if rep.images_rejected:
            warnings.append(f"camera '{c}': images rejected: "
                            + ", ".join(f"{i} ({r})" for i, r in rep.images_rejected.items()))
        K, dist, rms, pc, cleaned[c], rep.corners_dropped = calibrate_intrinsics(board, detections[c], sizes[c], c,
                                                                                 fix_k3, min_images)
        intr[c], poses[c], rep.rms_intrinsics_px = (K, dist), pc, rms
        counts[c] = {i: len(d.ids) for i, d in cleaned[c].items()}
        reports.append(rep)
    detections = cleaned
    for c in cams:  # single-image poses seen from behind: a flipped planar pose or a mirrored image
        behind = sorted([i for i, T in poses[c].items() if float(T[:3, 2] @ T[:3, 3]) <= 0], key=natural_key)
        if len(behind) * 2 > len(poses[c]):
            raise InputError(f"camera '{c}': board seen from behind in {len(behind)} of {len(poses[c])} images "
                             f"({', '.join(behind[:6])}): mirrored images?")
        if behind:
            warnings.append(f"camera '{c}': ignoring images whose board pose is ambiguous: {', '.join(behind)}")
            for i in behind:
                poses[c].pop(i)
                detections[c].pop(i)
    if not any(floor_image in poses[c] for c in cams):
        raise InputError(f"floor image '{floor_image}': its board view is unusable in every camera (mislocated corners "
                         "or an ambiguous pose); retake it or name another with --floor-image")
    T_cw, T_wb = chain_extrinsics(cams, poses, floor_image, counts)
    lost = [c for c in cams if c not in T_cw]
    if lost:
        raise InputError(
            "camera(s) not linked to the world through shared board views: "
            + "; ".join(f"{c} (sees {', '.join(sorted(detections[c], key=natural_key)[:6])})" for c in lost)
            + f"; the world is defined by '{floor_image}': take board images seen by these and placed cameras together")
    check_plausible(cams, T_cw, poses, floor_image)
    intr, T_cw, T_wb, before, after = bundle_adjust(board, cams, intr, T_cw, T_wb, detections, floor_image, fix_k3, loss)
    check_plausible(cams, T_cw, {c: {i: T_cw[c] @ T_wb[i] for i in detections[c] if i in T_wb} for c in cams},
                    floor_image)
    bad = [f"{c} ({after[c]:.2f} px)" for c in cams if not after[c] <= max_rms_px]
    if bad:
        raise InputError(f"camera(s) inconsistent with the rig after adjustment: {', '.join(bad)} reprojection RMS "
                         f"above {max_rms_px} px; mirrored images, images out of sync, or a moved camera?")
    cameras = []
    for rep in reports:
        c = rep.name
        rep.images_used = sorted([i for i in detections[c] if i in T_wb], key=natural_key)
        rep.rms_before_px, rep.rms_after_px = before[c], after[c]
        K, dist = intr[c]
        cameras.append(Camera(c, sizes[c], K, dist, T_cw[c][:3, :3], T_cw[c][:3, 3]))
    return CalibrationResult(cameras, reports, floor_image, T_wb, warnings)


def calibrate_folder(board: Board, folder, floor_image: str | None = None, progress=None, **kwargs) -> CalibrationResult:
    """:func:`detect_all` + :func:`calibrate_rig` on ``folder/<cam>/*`` images."""
    cams, files = board_image_files(folder)
    detections, rejected, sizes = detect_all(board, files, progress=progress)
    return calibrate_rig(board, detections, sizes, cams, floor_image, rejected, **kwargs)


def camera_errors(estimated: list[Camera], truth: list[Camera]) -> list[dict]:
    """Per-camera errors against known cameras (matched by name).

    Rows: name, focal_pct (max |f - f_true| / f_true, percent), principal_px (distance, px),
    centre_mm (camera centre distance, mm), rotation_deg (angle of R R_true^T, degrees).
    """
    by_name = {c.name: c for c in truth}
    rows = []
    for c in estimated:
        t = by_name.get(c.name)
        if t is None:
            raise InputError(f"truth calibration has no camera '{c.name}'")
        f = np.array([c.K[0, 0], c.K[1, 1]])
        ft = np.array([t.K[0, 0], t.K[1, 1]])
        dR = c.R @ t.R.T
        angle = np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
        rows.append({
            "name": c.name,
            "focal_pct": float(100 * np.max(np.abs(f - ft) / ft)),
            "principal_px": float(np.linalg.norm(c.K[:2, 2] - t.K[:2, 2])),
            "centre_mm": float(1000 * np.linalg.norm(c.center - t.center)),
            "rotation_deg": float(angle),
        })
    return rows
