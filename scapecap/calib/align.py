"""Re-express a calibration in scapecap's world: +Z up, the floor at z = 0 (``convert-calibration
--up --floor-from``).

The up direction comes from a rig of upright cameras (:func:`scapecap.geometry.world.upright_up`)
or is named; the floor from the subject's visual hull in a take's masks
(:func:`scapecap.track.visual_hull.floor_height`). The rotation is the smallest one taking up to
+Z, so the horizontal axes move as little as possible; the horizontal origin stays where it was.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from scapecap.errors import InputError
from scapecap.geometry.world import AXES, angle_deg, rotation_between, transform_cameras, upright_up



def up_direction(cameras, up: str) -> np.ndarray:
    """(3,) unit up direction of the calibration's world: 'auto' (from a rig of upright cameras,
    :func:`scapecap.geometry.world.upright_up`) or a signed axis name ('+y', '-z', ...)."""
    if up == "auto":
        found = upright_up(cameras)
        if found is None:
            raise InputError("--up auto: the cameras are not a rig of upright cameras (some on their side, or "
                             "only one), so their orientations do not tell up; name it, e.g. --up +y")
        return found
    if up not in AXES:
        raise InputError(f"--up: expected auto or one of {', '.join(AXES)}; got {up!r}")
    return np.asarray(AXES[up], dtype=np.float64)


def take_masks(take_dir, calibration, n_frames: int | None = None):
    """Masks of up to ``n_frames`` (default :data:`~scapecap.track.visual_hull.FLOOR_FRAMES`)
    frames spread over a take: (camera names, a list of per-frame
    camera lists in the calibration's camera order, {name: (w, h)} the masks' image size, which
    is the frames' size). Raises InputError when the take has no masks."""
    from scapecap.io.take import Take
    from scapecap.track.visual_hull import FLOOR_FRAMES, spread_frames  # scipy: only when a take is read

    take = Take.open(take_dir, calibration=calibration, require_frames=False)
    mroot = Path(take.root) / "masks"
    if not any((mroot / c).is_dir() for c in take.camera_names):
        raise InputError(f"{mroot}: no masks for any camera (run `scapecap subtract-background {take.root}` first)")
    names = take.frame_names
    if not names:
        raise InputError(f"{take.root}: no frames")
    return (take.camera_names, [take.read_masks(f) for f in spread_frames(names, FLOOR_FRAMES if n_frames is None else n_frames)],
            {c.name: c.size_wh for c in take.cameras})


def align_world(cameras, up: str = "auto", take_dir=None, calibration=None, n_frames: int | None = None):
    """The cameras in a +Z-up world with (given a take) the floor at z = 0.

    Parameters
    ----------
    cameras : list of Camera, the calibration as read.
    up : 'auto' or a signed axis name, the source world's up (see :func:`up_direction`).
    take_dir : a take filmed with this calibration, with masks: its subject's visual hull places
        the floor. None keeps the height origin.
    calibration : the calibration file (for opening the take); default: the take's own.
    n_frames : frames of the take whose hulls place the floor (default
        :data:`~scapecap.track.visual_hull.FLOOR_FRAMES`).

    Returns
    -------
    (cameras, info) : the re-expressed cameras (same order, same images), and a dict for the
        file's metadata: ``up_in_source``, ``rotation`` and ``translation`` (``x_new = rotation
        @ x_old + translation``, meters), ``tilt_deg``, and with a take ``floor_soles_z_m``.
    """
    u = up_direction(cameras, up)
    rot = rotation_between(u, (0.0, 0.0, 1.0))
    moved = transform_cameras(cameras, rot, np.zeros(3))
    shift = np.zeros(3)
    info = {"up_in_source": u.tolist(), "tilt_deg": angle_deg(u, (0.0, 0.0, 1.0))}
    if take_dir is not None:
        from scapecap.track.visual_hull import floor_height

        names, frames_masks, sizes = take_masks(take_dir, calibration, n_frames)
        by_name = {c.name: c for c in moved}
        missing = [n for n in names if n not in by_name]
        if missing:
            raise InputError(f"{take_dir}: camera(s) {', '.join(missing)} are not in the calibration")
        # the take's frames may be the calibrated images resized (Take.open scales the cameras)
        seeing = [by_name[n] if by_name[n].size_wh == sizes[n] else by_name[n].resized(sizes[n]) for n in names]
        try:
            floor, soles = floor_height(seeing, frames_masks)
        except ValueError as exc:
            raise InputError(f"{take_dir}: cannot place the floor: {exc}") from None
        shift = np.array([0.0, 0.0, -floor])
        moved = transform_cameras(moved, np.eye(3), shift)
        info["floor_soles_z_m"] = [round(s - floor, 4) for s in soles]
    info["rotation"] = rot.tolist()
    info["translation"] = shift.tolist()
    return moved, info
