"""Small synthetic takes for the background-subtraction tests and benchmark.

Not a body renderer (that is ``scapecap synth``): a 2D "person" made of shaded ellipses (head,
torso, arms, legs) walks over a textured wall-and-floor background, casting a soft darker shadow
on the floor, under global exposure flicker and Gaussian sensor noise. Written in the take layout
of DESIGN.md with the truth apart: ``truth/masks/<cam>/<frame>.png`` (the person) and
``truth/shadow/<cam>/<frame>.png`` (cast-shadow pixels not covered by the person).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from scapecap.geometry.camera import intrinsics, look_at
from scapecap.io.calibration import write_calibration
from scapecap.io.files import write_image


def background_image(size_wh, rng: np.random.Generator) -> np.ndarray:
    """(H, W, 3) uint8 BGR: a textured wall above a tiled floor."""
    w, h = size_wh
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    horizon = int(h * rng.uniform(0.35, 0.5))
    # studio-like tinted greys
    wall = (rng.uniform(90, 200) * (1 + rng.uniform(-0.15, 0.15, 3))).astype(np.float32)
    floor = (rng.uniform(70, 170) * (1 + rng.uniform(-0.15, 0.15, 3))).astype(np.float32)
    low = cv2.resize(rng.normal(0, 1, (h // 16 + 1, w // 16 + 1, 3)).astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC)
    fine = cv2.GaussianBlur(rng.normal(0, 1, (h, w, 3)).astype(np.float32), (0, 0), 1.2)
    img = np.where((yy < horizon)[..., None], wall, floor) + 12 * low + 6 * fine
    tile = max(8, w // 16)
    checker = ((xx // tile + (yy - horizon) // (tile // 2)) % 2 == 0) & (yy >= horizon)
    img = img * np.where(checker, 0.85, 1.0)[..., None]
    # a few posters on the wall
    for _ in range(3):
        x0, y0 = int(rng.uniform(0, w * 0.9)), int(rng.uniform(0, max(1, horizon * 0.7)))
        cv2.rectangle(img, (x0, y0), (x0 + int(w * 0.08), y0 + int(h * 0.1)), rng.uniform(30, 230, 3).tolist(), -1)
    return np.clip(img, 0, 255).astype(np.uint8)


def _parts(cx: float, foot_y: float, height: float, phase: float):
    """Ellipses (centre x, centre y, half-axis a, half-axis b, angle deg, part) of the figure."""
    s = height
    swing = 14.0 * np.sin(phase)
    hip_y = foot_y - 0.5 * s
    return [
        (cx, foot_y - 0.92 * s, 0.065 * s, 0.08 * s, 0.0, "skin"),  # head
        (cx, foot_y - 0.67 * s, 0.12 * s, 0.19 * s, 0.0, "shirt"),  # torso
        (cx - 0.15 * s, foot_y - 0.66 * s, 0.035 * s, 0.17 * s, 8.0 - swing, "skin"),  # arms
        (cx + 0.15 * s, foot_y - 0.66 * s, 0.035 * s, 0.17 * s, -8.0 + swing, "skin"),
        (cx - 0.05 * s + 0.12 * s * np.sin(np.radians(swing)), hip_y + 0.24 * s, 0.05 * s, 0.25 * s, swing, "trousers"),
        (cx + 0.05 * s - 0.12 * s * np.sin(np.radians(swing)), hip_y + 0.24 * s, 0.05 * s, 0.25 * s, -swing, "trousers"),
    ]


def render_frame(background: np.ndarray, cx: float, foot_y: float, height: float, phase: float,
                 colors: dict, gain: float, noise_sigma: float, shadow_darkness: float,
                 rng: np.random.Generator):
    """Composite the figure and its shadow over ``background``.

    Returns
    -------
    image : (H, W, 3) uint8 BGR
    person : (H, W) bool, the true silhouette
    shadow : (H, W) bool, cast-shadow pixels (darkening > 20 % of the full darkness) not under the person
    """
    h, w = background.shape[:2]
    img = background.astype(np.float32)
    # soft cast shadow on the floor: an ellipse from the feet towards one side
    sh = np.zeros((h, w), np.float32)
    cv2.ellipse(sh, (int(cx + 0.3 * height), int(foot_y - 0.02 * height)), (int(0.38 * height), int(0.07 * height)),
                -8.0, 0, 360, 1.0, -1)
    sh = cv2.GaussianBlur(sh, (0, 0), 0.02 * height + 1)
    img *= (1.0 - shadow_darkness * sh)[..., None]
    person = np.zeros((h, w), np.uint8)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    light = np.array([-0.4, -0.5, 0.77], np.float32)
    for (px, py, a, b, ang, part) in _parts(cx, foot_y, height, phase):
        part_mask = np.zeros((h, w), np.uint8)
        cv2.ellipse(part_mask, (int(round(px)), int(round(py))), (max(1, int(a)), max(1, int(b))), ang, 0, 360, 255, -1)
        sel = part_mask > 0
        # Lambertian shading of the ellipsoid: normal from the ellipse coordinates
        c, s_ = np.cos(np.radians(ang)), np.sin(np.radians(ang))
        u = ((xx[sel] - px) * c + (yy[sel] - py) * s_) / max(a, 1)
        v = (-(xx[sel] - px) * s_ + (yy[sel] - py) * c) / max(b, 1)
        nz = np.sqrt(np.clip(1 - u * u - v * v, 0, 1))
        shade = 0.35 + 0.65 * np.clip(light[0] * u + light[1] * v + light[2] * nz, 0, 1)
        img[sel] = shade[:, None] * np.asarray(colors[part], np.float32)[None, :]
        person |= part_mask
    img = img * gain + rng.normal(0, noise_sigma, img.shape).astype(np.float32)
    out = np.clip(np.round(img), 0, 255).astype(np.uint8)
    truth = person > 0
    return out, truth, (sh > 0.2) & ~truth


def make_toy_take(root, n_cameras: int = 2, n_frames: int = 4, size_wh=(160, 120), n_plates: int = 1,
                  noise_sigma: float = 3.0, shadow_darkness: float = 0.45, flicker: float = 0.06,
                  seed: int = 0, video: bool = False) -> Path:
    """Write a toy take (calibration, frames or videos, clean plates, truth) and return its folder.

    Parameters
    ----------
    root : path of the take folder to create
    n_cameras, n_frames : int
    size_wh : (width, height) pixels
    n_plates : int
        Clean plates per camera: 1 writes ``background/<cam>.png``, more write ``background/<cam>/``.
    noise_sigma : float, grey levels
    shadow_darkness : float
        Fraction of light the shadow takes away at its centre (0.45: alpha about 0.55).
    flicker : float
        Exposure gain is drawn uniformly from ``1 +- flicker`` per frame and camera.
    seed : int
    video : bool
        Write ``videos/<cam>.avi`` (lossless FFV1 when available, else MJPG) instead of frame folders.
    """
    root = Path(root)
    rng = np.random.default_rng(seed)
    w, h = size_wh
    K = intrinsics(0.9 * w, 0.9 * w, w / 2, h / 2)
    cams = []
    for i in range(n_cameras):
        ang = 2 * np.pi * i / n_cameras
        eye = (4 * np.cos(ang), 4 * np.sin(ang), 1.2)
        cams.append(look_at(f"cam{i}", (w, h), K, eye, (0, 0, 1.0)))
    write_calibration(root / "calibration.yaml", cams)
    # BGR: skin tones, a saturated shirt, darker trousers (bluish jeans to dark grey)
    skin = np.array([120.0, 150.0, 200.0]) * rng.uniform(0.6, 1.15)
    shirt = rng.permutation(np.array([rng.uniform(20, 60), rng.uniform(80, 160), rng.uniform(170, 240)]))
    trousers = np.array([rng.uniform(90, 150), rng.uniform(50, 90), rng.uniform(20, 60)])
    colors = {"skin": skin, "shirt": shirt, "trousers": trousers}
    for cam in cams:
        bg = background_image(size_wh, rng)
        plates = [np.clip(np.round(bg + rng.normal(0, noise_sigma, bg.shape)), 0, 255).astype(np.uint8) for _ in range(n_plates)]
        if n_plates == 1:
            write_image(root / "background" / f"{cam.name}.png", plates[0])
        else:
            for j, p in enumerate(plates):
                write_image(root / "background" / cam.name / f"{j:03d}.png", p)
        writer = None
        for f in range(n_frames):
            t = f / max(1, n_frames - 1)
            height = h * rng.uniform(0.6, 0.7)
            cx = w * (0.3 + 0.4 * t)
            foot_y = h * 0.93
            img, truth, shadow = render_frame(bg, cx, foot_y, height, 2 * np.pi * t, colors,
                                              rng.uniform(1 - flicker, 1 + flicker), noise_sigma, shadow_darkness, rng)
            name = f"{f:06d}"
            if video:
                if writer is None:
                    (root / "videos").mkdir(parents=True, exist_ok=True)
                    writer = cv2.VideoWriter(str(root / "videos" / f"{cam.name}.avi"), cv2.VideoWriter_fourcc(*"FFV1"), 25, (w, h))
                writer.write(img)
            else:
                write_image(root / "frames" / cam.name / f"{name}.png", img)
            write_image(root / "truth" / "masks" / cam.name / f"{name}.png", truth.astype(np.uint8) * 255)
            write_image(root / "truth" / "shadow" / cam.name / f"{name}.png", shadow.astype(np.uint8) * 255)
        if writer is not None:
            writer.release()
    return root
