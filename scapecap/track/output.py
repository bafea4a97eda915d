"""What the tracker writes: ``track/cylinders.json``, overlays and a contact sheet.

``cylinders.json`` (written atomically after every frame, so an interrupted run can resume)::

    format_version: 1
    kind: cylinder_track
    take, cameras (names, calibration order), seed, settings {...}
    body: {scale, width, height_m, joints_rest, named_rest}  # the cylinder body fitted to the subject
    floor_z: the floor's z (meters) where it is not at 0 (scapecap.track.run), else 0
    world_turn: (3, 3) the rotation from the calibration's world where that is not +Z up, else null
    pose_names: [35 names]  joint_names: [15 names]
    frames: [ {frame, pose (35, radians), translation (3, meters), joints {name: [x, y, z]},
               cost, precision, recall, views [camera names used], initialized, reinitialized,
               lost, skipped, hull_centroid, hull_height, evaluations, seconds, warnings}, ... ]

Precision and recall are silhouette overlaps of the cylinder model (paper section 6.1), pooled
over the views used, at full image resolution. ``initialized``: the frame was started by the
automatic initialization (or ``--init``); ``lost``: the track was lost in this frame (the cost
jumped or the pelvis left the visual hull) and re-initialized (``reinitialized``), or the frame
could not be tracked at all (``skipped``: no usable view or no visual hull; pose, translation
and joints are then null). ``views``: cameras whose masks were used. Joints are in the
calibration's world. Translation and hull centroid too, except where ``world_turn`` is set
(``Take.to_z_up``): then they are in the calibration's world turned by it, the +Z-up world
the body model (and the fit) work in. ``hull_height`` is the hull's top above the floor.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from scapecap.body import skeleton as sk
from scapecap.io.files import write_image, write_json
from scapecap.render.overlay import RED, outline_over_frame, tile

FORMAT_VERSION = 1
#: Width of one frame's cell on the contact sheet, pixels; most frames on one sheet.
SHEET_CELL_W = 320
SHEET_MAX_FRAMES = 30
JOINT_COLOR = (0, 255, 0)


def _num(x):
    x = float(x)
    return x if math.isfinite(x) else None


def frame_record(body, result, precision_recall=None) -> dict:
    """One ``frames`` entry of cylinders.json for a :class:`~scapecap.track.tracker.FrameResult`."""
    rec = {"frame": result.frame}
    if result.state is None:
        rec.update(pose=None, translation=None, joints=None)
    else:
        pose, T = body.split(result.state)
        rec.update(pose=[float(v) for v in pose], translation=[float(v) for v in T], joints=body.joints_dict(result.state))
    pr = precision_recall or {}
    rec.update(cost=_num(result.cost), precision=_num(pr.get("precision", float("nan"))),
               recall=_num(pr.get("recall", float("nan"))), views=list(result.views),
               initialized=bool(result.initialized), reinitialized=bool(result.reinitialized), lost=bool(result.lost),
               skipped=result.state is None, hull_centroid=result.hull_centroid,
               hull_height=None if result.hull_height is None else float(result.hull_height),
               evaluations=int(result.evaluations), seconds=float(result.seconds), warnings=list(result.warnings))
    return rec


def written_record(rec: dict, dz: float = 0.0, world_turn=None) -> dict:
    """A copy of ``rec`` (a ``frames`` entry of the tracker's world: the calibration's turned by
    ``world_turn`` (3, 3) where not None, then moved down by ``dz`` meters) with its positions
    as written (module docstring): translation and hull centroid moved up by ``dz`` (in the
    turned world, where the body model's parameters live), joints moved up by ``dz`` and turned
    back to the calibration's world. Pose and the rest unchanged."""
    out = dict(rec)
    if out.get("translation") is not None:
        out["translation"] = [*out["translation"][:2], float(out["translation"][2]) + dz]
    if out.get("hull_centroid") is not None:
        out["hull_centroid"] = [*out["hull_centroid"][:2], float(out["hull_centroid"][2]) + dz]
    if out.get("joints"):
        back = np.eye(3) if world_turn is None else np.asarray(world_turn, dtype=np.float64).T
        out["joints"] = {n: (back @ (np.asarray(p, dtype=np.float64) + [0.0, 0.0, dz])).tolist()
                         for n, p in out["joints"].items()}
    return out


def document(take_name: str, camera_names, seed: int, settings: dict, body, body_scale: float, frames: list,
             body_width: float = 1.0, floor_z: float = 0.0, world_turn=None) -> dict:
    """The whole cylinders.json document (module docstring)."""
    return {
        "format_version": FORMAT_VERSION,
        "kind": "cylinder_track",
        "take": take_name,
        "cameras": list(camera_names),
        "seed": int(seed),
        "settings": settings,
        "body": {"scale": float(body_scale), "width": float(body_width), "height_m": body.height, "joints_rest": body.joints_rest.tolist(),
                 "named_rest": body.named_rest.tolist()},
        "floor_z": float(floor_z),
        "world_turn": None if world_turn is None else np.asarray(world_turn, dtype=np.float64).tolist(),
        "pose_names": list(sk.POSE_NAMES),
        "joint_names": list(sk.JOINT_NAMES),
        "frames": frames,
    }


def write_document(path, doc) -> None:
    write_json(path, doc)


def overlay_views(images, model_masks, cameras, joints_px=None, observed=None):
    """Per view: the cylinder outline (blue) over the frame, observed outline (red), joints (green).

    images : per camera (H, W, 3) uint8 BGR frame, or None (then a dark picture of the mask).
    model_masks : per camera (h, w) bool ideal-image silhouette (or None).
    cameras : per camera Camera, full resolution.
    joints_px : per camera (J, 2) distorted pixels, optional. observed : per camera (H, W) bool mask or None.
    Returns a list of (H, W, 3) uint8 images.
    """
    out = []
    for k, cam in enumerate(cameras):
        img = images[k] if images is not None else None
        obs = observed[k] if observed is not None else None
        if img is None:
            img = np.zeros((cam.height, cam.width, 3), np.uint8)
            if obs is not None:
                img[obs] = (70, 70, 70)
        img = img.copy()
        if obs is not None:
            cs, _ = cv2.findContours(obs.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
            cv2.polylines(img, cs, True, RED, 1, cv2.LINE_AA)
        if model_masks is not None and model_masks[k] is not None:
            img = outline_over_frame(img, model_masks[k], cam, thickness=2)
        if joints_px is not None:
            for u, v in np.asarray(joints_px[k]):
                if np.isfinite(u) and np.isfinite(v):
                    cv2.circle(img, (int(round(u)), int(round(v))), max(1, cam.width // 200), JOINT_COLOR, -1,
                               cv2.LINE_AA)
        out.append(img)
    return out


def overlay_image(views, camera_names, title=None) -> np.ndarray:
    """Tile of the per-view overlays with camera names (and ``title`` on the first)."""
    labels = list(camera_names)
    if title:
        labels[0] = f"{title}  {labels[0]}"
    return tile(views, labels=labels)


def write_overlay(path, image) -> None:
    write_image(path, image)


def contact_sheet(images, labels, cell_w: int = SHEET_CELL_W, max_frames: int = SHEET_MAX_FRAMES) -> np.ndarray:
    """A grid of frame overlays (evenly spaced subset of at most ``max_frames``), each ``cell_w`` wide."""
    if not images:
        raise ValueError("need at least one image")
    idx = np.unique(np.linspace(0, len(images) - 1, min(len(images), max_frames)).round().astype(int))
    cells = []
    for i in idx:
        im = images[i]
        h = max(1, int(round(im.shape[0] * cell_w / im.shape[1])))
        cells.append(cv2.resize(im, (cell_w, h), interpolation=cv2.INTER_AREA))
    return tile(cells, cols=min(6, len(cells)), labels=[labels[i] for i in idx])
