"""Calibration benchmark: 4 cameras x 15 synthetic board images (``make bench``)."""

from __future__ import annotations

import time

import numpy as np

from scapecap.calib import synthetic as S
from scapecap.calib.board import board_from_dict
from scapecap.calib.calibrate import calibrate_rig, camera_errors, detect_all

BOARD = dict(type="charuco", squares=[7, 5], square_m=0.2, marker_m=0.15, dictionary="DICT_4X4_250")


def bench(n_cameras: int = 4, n_images: int = 15, seed: int = 0) -> list[dict]:
    """Rows (name, value, unit, target): detection and bundle-adjusted calibration times, accuracy."""
    board = board_from_dict(BOARD)
    rng = np.random.default_rng(seed)
    cams = S.ring_cameras(n_cameras, radius_m=2.5, rng=rng)
    poses = S.random_board_poses(rng, n_images, board=board, cameras=cams)
    t0 = time.perf_counter()
    images = S.render_board_images(board, cams, poses, rng)
    t1 = time.perf_counter()
    files = {c: {f"{k:03d}": im for k, im in enumerate(v)} for c, v in images.items()}
    det, rej, sizes = detect_all(board, files)
    t2 = time.perf_counter()
    res = calibrate_rig(board, det, sizes, [c.name for c in cams], None, rej)
    t3 = time.perf_counter()
    errs = camera_errors(res.cameras, cams)
    tag = f"{n_cameras} cams x {n_images} images"
    return [
        {"name": f"calib: render synthetic board images ({tag})", "value": round(t1 - t0, 2), "unit": "s", "target": ""},
        {"name": f"calib: detect boards ({tag})", "value": round(t2 - t1, 2), "unit": "s", "target": "< 10"},
        {"name": f"calib: intrinsics + bundle adjustment ({tag})", "value": round(t3 - t2, 2), "unit": "s",
         "target": "< 30"},
        {"name": "calib: worst reprojection RMS after adjustment", "value": round(max(r.rms_after_px for r in res.reports), 3),
         "unit": "px", "target": "< 0.5"},
        {"name": "calib: worst camera centre error", "value": round(max(e["centre_mm"] for e in errs), 2), "unit": "mm",
         "target": "< 5"},
        {"name": "calib: worst rotation error", "value": round(max(e["rotation_deg"] for e in errs), 3), "unit": "deg",
         "target": "< 0.2"},
    ]


if __name__ == "__main__":  # pragma: no cover
    for row in bench():
        print(f"{row['name']:<60} {row['value']:>8} {row['unit']:<4} {row['target']}")
