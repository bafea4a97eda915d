"""Synthetic board images: a known board seen by known cameras (distortion, blur, noise, poses).

Used by the tests, by the benchmark and by ``scapecap synth`` to give a take its board images,
so that users can also check their own rig layout before a shoot.

Board poses are (4, 4) float64 matrices ``T_world_board`` (board frame as in
:mod:`scapecap.calib.board`, meters): ``x_world = T[:3, :3] @ x_board + T[:3, 3]``. The floor
pose, which defines the world, is ``floor_pose()`` (board origin at the world origin, printed
face up).
"""

from __future__ import annotations

import cv2
import numpy as np

from scapecap.calib.board import FLOOR_BOARD_TO_WORLD, Board
from scapecap.geometry.camera import Camera

#: Supersampling per axis when rendering (anti-aliasing of the printed squares).
SUPERSAMPLE = 2


def floor_pose() -> np.ndarray:
    """(4, 4) float64: the board lying on the floor, printed face up, origin at the world origin."""
    T = np.eye(4)
    T[:3, :3] = FLOOR_BOARD_TO_WORLD
    return T


def _pose_from_face(face_normal, in_plane_rad, centre_world, board_centre) -> np.ndarray:
    """Board pose whose printed face looks along ``face_normal`` (world), centred at ``centre_world``."""
    f = np.asarray(face_normal, float)
    f = f / np.linalg.norm(f)
    z_b = -f  # board z points into the printed face
    ref = np.array([0.0, 0.0, 1.0]) if abs(f[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x_b = np.cross(z_b, ref)  # upright boards: x to the viewer's right, y down
    x_b /= np.linalg.norm(x_b)
    y_b = np.cross(z_b, x_b)
    c, s = np.cos(in_plane_rad), np.sin(in_plane_rad)
    x_b, y_b = c * x_b + s * y_b, -s * x_b + c * y_b
    R = np.stack([x_b, y_b, z_b], axis=1)  # columns: board axes in the world
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(centre_world, float) - R @ np.asarray(board_centre, float)
    return T


def _perturb(direction, max_angle, rng, exact=False):
    """A unit vector within ``max_angle`` (radians) of ``direction`` (at exactly that angle if ``exact``)."""
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    axis = np.cross(d, rng.normal(size=3))
    axis /= np.linalg.norm(axis)
    ang = max_angle if exact else max_angle * np.sqrt(rng.uniform())
    return d * np.cos(ang) + np.cross(axis, d) * np.sin(ang)


def random_board_poses(rng: np.random.Generator, n: int, floor_first: bool = True, board: Board | None = None,
                       radius_m: float = 1.0, height_m=(0.4, 1.8), cameras: list[Camera] | None = None,
                       oblique_deg=(15.0, 45.0)) -> list[np.ndarray]:
    """``n`` varied board poses around the world origin, as a person would hold the board.

    Half are tilted up towards cameras above (seen by most cameras of a ring), half stand
    nearly upright facing a random direction (seen by the cameras on that side), all with a
    random in-plane rotation of up to 30 degrees.

    Parameters
    ----------
    rng : np.random.Generator
    n : int
        Number of poses (including the floor pose when ``floor_first``).
    floor_first : bool
        The first pose is :func:`floor_pose` (defines the world).
    board : Board, optional
        Centres the held poses on the board's centre (else on its corner 0).
    radius_m, height_m : float, (2,) float
        Board centres lie within ``radius_m`` of the z axis, at heights in ``height_m`` (meters).
    cameras : list of Camera, optional
        Aim the held boards at the cameras in turn: alternately at one camera and at the
        midpoint of two neighbouring cameras (so that views are shared, turned up to 15 degrees);
        boards aimed at one camera are turned away from it by an angle drawn from ``oblique_deg``
        (oblique views fix the focal length).

    Returns
    -------
    list of (4, 4) float64 ``T_world_board``.
    """
    centre = board.centre if board is not None else np.zeros(3)
    poses = [floor_pose()] if floor_first and n > 0 else []
    k = 0
    while len(poses) < n:
        r = radius_m * np.sqrt(rng.uniform())
        a = rng.uniform(0, 2 * np.pi)
        pos = np.array([r * np.cos(a), r * np.sin(a), rng.uniform(*height_m)])
        az = rng.uniform(0, 2 * np.pi)
        if cameras:
            C = len(cameras)
            a = cameras[k % C].center
            oblique = rng.uniform(*oblique_deg)
            if k % 2 == 1 and C > 1:  # shared by two neighbours, each sees it at about half their angle
                order = np.argsort([np.arctan2(c.center[1], c.center[0]) for c in cameras])
                j = int(np.flatnonzero(order == k % C)[0])
                a = 0.5 * (a + cameras[order[(j + 1) % C]].center)
                oblique = rng.uniform(0, 15)
            face = _perturb(a - pos, np.deg2rad(oblique), rng, exact=True)
            poses.append(_pose_from_face(face, np.deg2rad(rng.uniform(-30, 30)), pos, centre))
            k += 1
            continue
        if k % 2 == 0:  # tilted up: face within 15-50 deg of vertical
            tilt = np.deg2rad(rng.uniform(15, 50))
        else:  # nearly upright: face 55-85 deg from vertical
            tilt = np.deg2rad(rng.uniform(55, 85))
        face = np.array([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)])
        poses.append(_pose_from_face(face, np.deg2rad(rng.uniform(-30, 30)), pos, centre))
        k += 1
    return poses


def camera_rays(camera: Camera, supersample: int = SUPERSAMPLE) -> np.ndarray:
    """Ideal normalized coordinates of the (sub)pixels of a distorted camera image.

    Returns (H * s, W * s, 2) float64: (x/z, y/z) in the camera frame for the sample points
    ``u = i + (k + 0.5) / s - 0.5`` (pixel centre convention).
    """
    w, h = camera.size_wh
    s = int(supersample)
    offs = (np.arange(s) + 0.5) / s - 0.5
    us = (np.arange(w)[:, None] + offs[None]).ravel()
    vs = (np.arange(h)[:, None] + offs[None]).ravel()
    uu, vv = np.meshgrid(us, vs)
    px = np.stack([uu.ravel(), vv.ravel()], axis=1)
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 40, 1e-10)
    norm = cv2.undistortPoints(px.reshape(-1, 1, 2), camera.K, camera.dist, criteria=crit).reshape(-1, 2)
    return norm.reshape(h * s, w * s, 2)


#: Texture pyramid of the printed board: finest level px per square, number of levels.
TEXTURE_PX_PER_SQUARE = 128
TEXTURE_LEVELS = 6


def board_texture(board: Board, px_per_square: int = TEXTURE_PX_PER_SQUARE, levels: int = TEXTURE_LEVELS):
    """Mip-map pyramid of the printed board image for anti-aliased rendering.

    Returns (list of (H_k, W_k) float32 images, each half the previous by area averaging;
    A (2, 3) board-frame meters -> level-0 texel coordinates, pixel centre convention).
    """
    image, A = board.printed_image(px_per_square, margin_squares=0.5)
    pyr = [image.astype(np.float32)]
    for _ in range(levels - 1):
        im = pyr[-1]
        h, w = im.shape[0] // 2 * 2, im.shape[1] // 2 * 2
        pyr.append(im[:h, :w].reshape(h // 2, 2, w // 2, 2).mean(axis=(1, 3)))
    return pyr, A


def render_board_view(board: Board, camera: Camera, pose: np.ndarray, texture=None, rays=None,
                      background: np.ndarray | None = None) -> np.ndarray:
    """Noise-free render of one board pose in one camera -> (H, W) float32 grey levels 0..255.

    The printed face is the board's printed image (with its white margin), sampled with
    trilinear mip-mapping and 2 x 2 supersampling; the back of the board, seen from behind, is
    a flat grey. ``background`` (H, W) float32 fills the rest.
    """
    if texture is None:
        texture = board_texture(board)
    pyr, A = texture
    if rays is None:
        rays = camera_rays(camera)
    w, h = camera.size_wh
    s = rays.shape[0] // h
    T_cam_board = np.eye(4)
    T_cam_board[:3, :3] = camera.R
    T_cam_board[:3, 3] = camera.t
    T_cam_board = T_cam_board @ pose
    Rcb, tcb = T_cam_board[:3, :3], T_cam_board[:3, 3]
    n = Rcb[:, 2]
    bg = background if background is not None else np.full((h, w), 128, np.float32)
    out = np.array(bg, np.float32, copy=True)
    box = _board_box(camera, pose, A, pyr[0].shape)
    if box is None:
        return out
    x0, y0, x1, y1 = box
    rays = rays[y0 * s:y1 * s, x0 * s:x1 * s]
    d = np.concatenate([rays, np.ones(rays.shape[:2] + (1,))], axis=2)  # (hs, ws, 3) ray directions
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = (n @ tcb) / (d @ n)  # ray parameter where it meets the board plane
        q = (d * depth[..., None] - tcb) @ Rcb  # board-frame points: Rcb.T @ (s d - t)
    tex_u = A[0, 0] * q[..., 0] + A[0, 2]
    tex_v = A[1, 1] * q[..., 1] + A[1, 2]
    th, tw = pyr[0].shape
    inside = (depth > 0) & (tex_u >= -0.5) & (tex_u <= tw - 0.5) & (tex_v >= -0.5) & (tex_v <= th - 0.5)
    bg_s = np.repeat(np.repeat(bg[y0:y1, x0:x1], s, axis=0), s, axis=1)
    front = float(n @ tcb) > 0  # camera on the printed side
    if front and inside.any():
        tu = np.where(inside, tex_u, 0.0)
        tv = np.where(inside, tex_v, 0.0)
        du_y, du_x = np.gradient(tu)
        dv_y, dv_x = np.gradient(tv)
        footprint = np.sqrt(np.maximum(du_x ** 2 + dv_x ** 2, du_y ** 2 + dv_y ** 2))  # texels per sample
        with np.errstate(divide="ignore"):
            lev = np.clip(np.log2(np.maximum(footprint, 1e-6)), 0, len(pyr) - 1)
        k0 = np.floor(lev).astype(int)
        frac = (lev - k0).astype(np.float32)
        val = np.zeros(tu.shape, np.float32)
        for k in range(len(pyr)):
            use0, use1 = k0 == k, (k0 + 1 == k)
            if not (use0.any() or use1.any()):
                continue
            sc = 2.0 ** k
            mu = ((tu + 0.5) / sc - 0.5).astype(np.float32)
            mv = ((tv + 0.5) / sc - 0.5).astype(np.float32)
            sample = cv2.remap(pyr[k], mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            val += np.where(use0, (1 - frac) * sample, 0) + np.where(use1, frac * sample, 0)
        val = np.where(k0 == len(pyr) - 1, val / np.maximum(1 - frac, 1e-6), val)  # last level: no k0+1
    else:
        val = np.full(tex_u.shape, 90.0, np.float32)
    crop = np.where(inside, val, bg_s)
    out[y0:y1, x0:x1] = crop.reshape(y1 - y0, s, x1 - x0, s).mean(axis=(1, 3))
    return out


def _board_box(camera: Camera, pose, A, tex_hw, margin_px: int = 3):
    """Pixel box (x0, y0, x1, y1) holding the board's projection (its outline densely sampled,
    distorted), or None when it lies behind the camera or outside the image."""
    th, tw = tex_hw
    t = np.linspace(0, 1, 33)
    u = np.concatenate([t * tw, np.full_like(t, tw), (1 - t) * tw, np.zeros_like(t)]) - 0.5
    v = np.concatenate([np.zeros_like(t), t * th, np.full_like(t, th), (1 - t) * th]) - 0.5
    q = np.stack([(u - A[0, 2]) / A[0, 0], (v - A[1, 2]) / A[1, 1], np.zeros_like(u)], axis=1)
    pw = q @ pose[:3, :3].T + pose[:3, 3]
    if np.any(camera.depth(pw) <= 1e-3):
        x0, y0, x1, y1 = 0, 0, camera.width, camera.height  # board crosses the camera plane: full image
    else:
        px = camera.project(pw)
        x0, y0 = np.floor(px.min(axis=0)).astype(int) - margin_px
        x1, y1 = np.ceil(px.max(axis=0)).astype(int) + margin_px + 1
        x0, y0 = max(x0, 0), max(y0, 0)
        x1, y1 = min(x1, camera.width), min(y1, camera.height)
    if x1 <= x0 or y1 <= y0:
        return None
    return int(x0), int(y0), int(x1), int(y1)


def _background(rng, size_wh) -> np.ndarray:
    w, h = size_wh
    low = rng.uniform(60, 190, size=(max(2, h // 60), max(2, w // 60))).astype(np.float32)
    return cv2.resize(low, (w, h), interpolation=cv2.INTER_CUBIC)


def render_board_images(board: Board, cameras: list[Camera], poses: list[np.ndarray], rng: np.random.Generator,
                        blur_px=(0.3, 0.8), noise=2.0, gain=(0.75, 1.1), progress=None) -> dict:
    """Board images of every pose in every camera, as ``scapecap calibrate`` expects them.

    Parameters
    ----------
    board : Board
    cameras : list of Camera (with distortion; the images are the distorted views)
    poses : list of (4, 4) float64 ``T_world_board`` (e.g. :func:`random_board_poses`)
    rng : np.random.Generator
    blur_px : (2,) float
        Gaussian blur sigma in pixels, drawn per image from this range.
    noise : float
        Gaussian noise sigma, grey levels.
    gain : (2,) float
        Lighting gain drawn per image.
    progress : callable(int), optional
        Called with 1 after each rendered image.

    Returns
    -------
    dict camera name -> list (one per pose) of (H, W) uint8 grey images.
    """
    texture = board_texture(board)
    out = {}
    for cam in cameras:
        rays = camera_rays(cam)
        bg = _background(rng, cam.size_wh)
        images = []
        for pose in poses:
            img = render_board_view(board, cam, pose, texture, rays, bg) * rng.uniform(*gain)
            sigma = rng.uniform(*blur_px)
            if sigma > 0:
                img = cv2.GaussianBlur(img, (0, 0), sigma)
            img = img + rng.normal(0, noise, img.shape)
            images.append(np.clip(np.round(img), 0, 255).astype(np.uint8))
            if progress is not None:
                progress(1)
        out[cam.name] = images
    return out


def ring_cameras(n: int = 4, radius_m: float = 3.5, height_m: float = 2.2, size_wh=(640, 480), hfov_deg: float = 62.0,
                 dist=(-0.08, 0.03, 0.0, 0.0, 0.0), target=(0.0, 0.0, 0.8), rng: np.random.Generator | None = None,
                 names=None) -> list[Camera]:
    """``n`` cameras on a ring around the z axis looking at ``target`` (a test and demo rig).

    With ``rng``, focal lengths, principal points, distortion and positions are perturbed slightly.
    """
    from scapecap.geometry.camera import intrinsics, look_at

    w, h = size_wh
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n + np.pi / 4
        f = (w / 2) / np.tan(np.deg2rad(hfov_deg) / 2)
        cx, cy = (w - 1) / 2, (h - 1) / 2
        d = np.array(dist, float)
        eye = np.array([radius_m * np.cos(a), radius_m * np.sin(a), height_m])
        tgt = np.array(target, float)
        if rng is not None:
            f *= rng.uniform(0.95, 1.05)
            cx += rng.uniform(-8, 8)
            cy += rng.uniform(-6, 6)
            d = d * rng.uniform(0.7, 1.3, size=d.shape)
            eye = eye + rng.uniform(-0.2, 0.2, size=3)
            tgt = tgt + rng.uniform(-0.2, 0.2, size=3)
        name = names[i] if names else f"cam{i}"
        cams.append(look_at(name, (w, h), intrinsics(f, f, cx, cy), eye, tgt, dist=d))
    return cams


def write_board_images(folder, images: dict, ext: str = ".png") -> list:
    """Write :func:`render_board_images` output as ``folder/<cam>/000.png ...`` (image 000 = first pose,
    the floor pose when ``random_board_poses(floor_first=True)``). Returns the written paths."""
    from pathlib import Path

    from scapecap.io.files import write_image

    folder = Path(folder)
    paths = []
    for cam, imgs in images.items():
        width = max(3, len(str(len(imgs) - 1)))
        for k, img in enumerate(imgs):
            paths.append(write_image(folder / cam / f"{k:0{width}d}{ext}", img))
    return paths
