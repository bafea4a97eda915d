"""Track a whole take: read masks (and frames), run the tracker, write the outputs.

The file handling of ``scapecap track-cylinders`` (the CLI only parses options and calls
:func:`track_take`). Outputs in ``out_dir`` (default ``<take>/track``): ``cylinders.json``
(see :mod:`scapecap.track.output`), ``overlays/<frame>.jpg``, ``contact_sheet.jpg``.

Resuming: unless ``force``, frames already in an existing ``cylinders.json`` are kept and the
tracker continues from the last of them (same seed, same numbers as an uninterrupted run).

The floor: scapecap's world has it at z = 0 (DESIGN.md), and the tracker assumes so (the carving
volume, the start height, the body size from the hull's top). A calibration whose floor lies
elsewhere (its origin on a wand or a board held up, a tool that puts it at the first camera's
height) is tracked all the same: the floor is found under the subject's visual hulls
(:func:`find_floor`); further than :data:`FLOOR_TOLERANCE_M` from z = 0, the tracker works in the
cameras moved to put it at z = 0, a warning says so, and every position written (translations,
joints, hull centres) is moved back up (:func:`scapecap.track.output.written_record`).
``cylinders.json`` records the shift (``floor_z``) and a resumed run keeps it. A world that is
not +Z up is first turned to it (:meth:`scapecap.io.take.Take.to_z_up`, ``world_turn``); the
joints are written turned back.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

import numpy as np

from scapecap.body import skeleton as sk
from scapecap.errors import InputError
from scapecap.geometry.world import transform_cameras
from scapecap.io.files import read_image, read_json, read_yaml, write_image
from scapecap.io.take import Take
from scapecap.render.cost import ObservedSilhouettes
from scapecap.render.silhouette import SilhouetteRenderer
from scapecap.track import output
from scapecap.track.model import N_POSE
from scapecap.track.parallel import InitPool
from scapecap.track.tracker import FrameResult, Tracker, TrackSettings, track_frames
from scapecap.track.visual_hull import FLOOR_FRAMES, floor_height, spread_frames

CYLINDERS_JSON = "cylinders.json"
#: A floor found further than this from z = 0 (meters) is tracked where it is (module docstring);
#: a nearer one is taken as z = 0. :func:`~scapecap.track.visual_hull.floor_height` reads a
#: floor at 0 from 0.4 to 1.1 cm low on five 4-camera synthetic takes, 6.5 cm low on a 3-camera
#: one (the hull reaches further below the soles with fewer views).
FLOOR_TOLERANCE_M = 0.2


def find_floor(cameras, masks_of, names, frames: int = FLOOR_FRAMES) -> float | None:
    """Height of the floor (meters, world z) under the subject: the median sole height of the
    visual hulls (:func:`~scapecap.track.visual_hull.floor_height`, whole views only) of up to
    ``frames`` of ``names`` (:func:`~scapecap.track.visual_hull.spread_frames`).
    ``masks_of(name)`` gives a frame's masks, one (H, W) bool array (or None) per camera of
    ``cameras``; a frame whose masks are unreadable is left out. None when no frame carves a
    person-sized hull."""
    frames_masks = []
    for name in spread_frames(names, frames):
        try:
            frames_masks.append(masks_of(name))
        except InputError:  # named by the stage that reads that frame, if it is selected
            continue
    try:
        return floor_height(cameras, frames_masks)[0]
    except ValueError:
        return None


def floor_shift(floor_z: float | None, tolerance: float = FLOOR_TOLERANCE_M) -> float:
    """The z (meters) the tracker's world is moved down by: ``floor_z`` when it is further than
    ``tolerance`` from 0, else 0 (None: no floor found, 0)."""
    if floor_z is None or not np.isfinite(floor_z) or abs(floor_z) <= tolerance:
        return 0.0
    return float(floor_z)


def read_init_pose(path) -> np.ndarray:
    """A starting state (P + 3,) from ``pose.yaml``; NaN translation when the file gives none.

    The file holds ``pose``: a list of the 35 angles (radians, ``skeleton.POSE_NAMES`` order) or a
    mapping ``{angle name: radians}`` (others 0); optional ``translation: [x, y, z]`` (meters, see
    the skeleton's T); optional ``units: deg`` for angles in degrees.
    """
    doc = read_yaml(path)
    if not isinstance(doc, dict) or "pose" not in doc:
        raise InputError(f"{path}: expected a mapping with a 'pose' entry")
    factor = np.pi / 180 if str(doc.get("units", "rad")).lower().startswith("deg") else 1.0
    pose = np.zeros(N_POSE)
    p = doc["pose"]
    if isinstance(p, dict):
        for name, value in p.items():
            if name not in sk.POSE_NAMES:
                raise InputError(f"{path}: unknown pose angle '{name}' (known: {', '.join(sk.POSE_NAMES)})")
            pose[sk.POSE_NAMES.index(name)] = float(value) * factor
    else:
        try:
            arr = np.asarray(p, dtype=np.float64).ravel()
        except (TypeError, ValueError):
            raise InputError(f"{path}: 'pose' must be {N_POSE} numbers or a mapping name -> angle") from None
        if arr.size != N_POSE:
            raise InputError(f"{path}: 'pose' has {arr.size} values; expected {N_POSE}")
        pose = arr * factor
    T = np.full(3, np.nan)
    if doc.get("translation") is not None:
        try:
            T = np.asarray(doc["translation"], dtype=np.float64).ravel()
        except (TypeError, ValueError):
            T = np.zeros(0)
        if T.size != 3:
            raise InputError(f"{path}: 'translation' must be 3 numbers (meters)")
    if not np.all(np.isfinite(pose)):
        raise InputError(f"{path}: 'pose' contains non-numbers")
    return np.concatenate([pose, T])


def _read_rgb(take: Take, frame: str):
    out, any_rgb = [], False
    for cam in take.camera_names:
        if take.has_rgb(cam):
            try:
                out.append(take.read_frame(cam, frame))
                any_rgb = True
                continue
            except InputError:
                pass
        out.append(None)
    return out if any_rgb else None


def _load_existing(path: Path):
    if not path.is_file():
        return {}
    try:
        doc = read_json(path)
    except InputError:
        return {}
    if not isinstance(doc, dict) or doc.get("format_version") != output.FORMAT_VERSION:
        return {}
    return doc


def track_take(take_dir, out_dir=None, settings: TrackSettings = TrackSettings(), seed: int = 0, frames: str | None = None,
               views: int | None = None, cameras: str | None = None, init_pose=None, force: bool = False,
               masks_dir=None, overlays: bool = True, backend: str = "auto",
               progress: Callable[[FrameResult], None] | None = None,
               warn: Callable[[str], None] | None = None, start: Callable[[int], None] | None = None,
               jobs: int = 1, status: Callable[[str], None] | None = None) -> dict:
    """Track the cylinder body through a take and write the outputs (module docstring).

    Parameters
    ----------
    take_dir : path of the take. out_dir : output folder (default ``<take>/track``).
    settings : TrackSettings. seed : int. frames : ``--frames`` spec. views, cameras : camera selection.
    init_pose : path of a pose.yaml (see :func:`read_init_pose`) for the first frame.
    force : re-track frames already in cylinders.json. masks_dir : default ``<take>/masks``.
    overlays : write overlays and the contact sheet.
    progress : called with each FrameResult; warn : called with each warning line;
    start : called with the number of frames to track.
    jobs : processes for the searches of an initialization (:mod:`scapecap.track.parallel`; 1:
        this process alone). The track is the same for any number.
    status : called with a line before a long step (``Tracker.on_status``: an initialization).

    Returns
    -------
    dict: summary (frames, tracked, skipped, lost, reinitialized, mean precision / recall,
    seconds per frame, output paths).
    """
    warn = warn or (lambda msg: None)
    take = Take.open(take_dir, views=views, cameras=cameras, require_frames=False)
    turn = take.to_z_up()  # a world not +Z up: tracked turned to +Z up (joints written back)
    names = take.select_frames(frames)
    if not names:
        raise InputError(f"{take.root}: no frames selected")
    mroot = Path(masks_dir) if masks_dir else take.root / "masks"
    if not any((mroot / c).is_dir() for c in take.camera_names):
        raise InputError(f"{mroot}: no masks for any camera (run `scapecap subtract-background` first)")
    for c in take.camera_names:
        if not (mroot / c).is_dir():
            warn(f"camera {c}: no mask folder {mroot / c}; tracking without this view")
    out_dir = Path(out_dir) if out_dir else take.root / "track"
    json_path = out_dir / CYLINDERS_JSON
    init_state = read_init_pose(init_pose) if init_pose else None

    existing = {} if force else _load_existing(json_path)
    if existing and existing.get("cameras") != take.camera_names:
        existing = {}
    done = {r["frame"]: r for r in existing.get("frames", [])} if existing else {}

    if existing:  # a resumed track keeps the floor it was tracked on
        shift = float(existing.get("floor_z", 0.0))
    else:
        # from the whole take's frames, whatever --frames selects: the same floor for every run
        shift = floor_shift(find_floor(take.cameras, lambda n: take.read_masks(n, masks_dir=masks_dir),
                                       take.frame_names))
    if shift:
        where = "" if turn is None else " of the world turned to +Z up"
        warn(f"{take.calibration_path}: the floor is at z = {shift:+.2f} m{where}, not 0 (DESIGN.md); tracking "
             f"with it there (`scapecap convert-calibration --floor-from` puts it at 0 for every stage)")
    # the tracker's world: the calibration's moved down by the shift (floor at z = 0)
    cams = transform_cameras(take.cameras, np.eye(3), (0.0, 0.0, -shift)) if shift else take.cameras
    if init_state is not None and shift:
        init_state = np.array(init_state, dtype=np.float64)
        init_state[N_POSE + 2] -= shift  # NaN (no translation given) stays NaN

    tracker = Tracker(cams, settings, backend=backend)
    tracker.on_status = status
    workers = min(int(jobs), settings.initial_searches)  # more would have nothing to run
    if workers > 1:
        InitPool(tracker, workers)
    records = []
    report = SilhouetteRenderer(cams, tracker.body.faces, scale=1.0, backend=backend)
    t0 = time.perf_counter()
    try:
        todo = [n for n in names if n not in done or done[n].get("skipped")]
        if start is not None:
            start(len(todo))
        # resume: keep the done frames that come before the first frame to track
        first = names.index(todo[0]) if todo else len(names)
        records = [done[n] for n in names[:first]]
        if records:
            last = records[-1]  # its translation and hull centroid back to the tracker's world
            state = None if last.get("pose") is None else np.concatenate([last["pose"], last["translation"]])
            if state is not None:
                state[N_POSE + 2] -= shift
            hull_c = last.get("hull_centroid")
            hull_c = None if hull_c is None else np.subtract(hull_c, [0.0, 0.0, shift])
            costs = [r["cost"] for r in records if r.get("cost") is not None]
            b = existing.get("body", {})
            tracker.resume(state, hull_c, costs, float(b.get("scale", 1.0)), float(b.get("width", 1.0)))
            init_state = None

        def frame_source():
            for n in names[first:]:
                yield n, take.read_masks(n, masks_dir=masks_dir), _read_rgb(take, n)

        sources = {}

        def remember():
            for n, m, rgb in frame_source():
                sources[n] = (m, rgb)
                yield n, m, rgb

        for res in track_frames(tracker, remember(), seed=seed, init_state=init_state, start_index=first):
            masks, rgb = sources.pop(res.frame)
            for w in res.warnings:
                warn(w)
            pr = None
            model_masks = None
            if res.state is not None:
                usable = [None if (m is None or not np.any(m)) else m for m in masks]
                obs = ObservedSilhouettes(usable, cams, 1.0)
                model_masks = report.render(tracker.body.vertices(res.state))
                pr = obs.precision_recall([model_masks[i] for i in obs.views])
            records.append(output.written_record(output.frame_record(tracker.body, res, pr), shift, turn))
            doc = output.document(take.root.name, take.camera_names, seed, settings.as_dict(), tracker.body,
                                  tracker.body_scale, records, tracker.body_width, shift, turn)
            output.write_document(json_path, doc)
            if overlays:
                joints_px = None
                if res.state is not None:
                    j = tracker.body.joints(res.state)
                    joints_px = [c.project(j) for c in cams]
                views_img = output.overlay_views(rgb, None if model_masks is None else list(model_masks), cams,
                                                 joints_px, masks)
                title = f"{res.frame}" + (" (skipped)" if res.state is None else f" P {pr['precision']:.2f} R {pr['recall']:.2f}")
                output.write_overlay(out_dir / "overlays" / f"{res.frame}.jpg",
                                     output.overlay_image(views_img, take.camera_names, title))
            if progress is not None:
                progress(res)
        # keep any done frames after the tracked range that were not re-tracked
        tracked = {r["frame"] for r in records}
        for n in names:
            if n in done and n not in tracked:
                records.append(done[n])
        order = {n: i for i, n in enumerate(take.frame_names)}
        records.sort(key=lambda r: order.get(r["frame"], 1 << 30))
        doc = output.document(take.root.name, take.camera_names, seed, settings.as_dict(), tracker.body,
                              tracker.body_scale, records, tracker.body_width, shift, turn)
        output.write_document(json_path, doc)
        sheet = None
        if overlays:
            files = [(r["frame"], out_dir / "overlays" / f"{r['frame']}.jpg") for r in records]
            files = [(n, p) for n, p in files if p.is_file()]
            if files:
                imgs = [read_image(p) for _, p in files]
                sheet = write_image(out_dir / "contact_sheet.jpg", output.contact_sheet(imgs, [n for n, _ in files]))
    finally:
        report.release()
        tracker.release()
        take.close()
    elapsed = time.perf_counter() - t0
    return summarize(records, json_path, sheet, elapsed, len(todo))


def summarize(records, json_path, sheet, elapsed: float, n_tracked: int) -> dict:
    tracked = [r for r in records if not r.get("skipped")]
    prec = [r["precision"] for r in tracked if r.get("precision") is not None]
    rec = [r["recall"] for r in tracked if r.get("recall") is not None]
    return {
        "frames": len(records),
        "tracked": len(tracked),
        "skipped": sum(1 for r in records if r.get("skipped")),
        "lost": sum(1 for r in records if r.get("lost")),
        "reinitialized": sum(1 for r in records if r.get("reinitialized")),
        "precision": float(np.mean(prec)) if prec else None,
        "recall": float(np.mean(rec)) if rec else None,
        "seconds_per_frame": elapsed / n_tracked if n_tracked else 0.0,
        "json": str(json_path),
        "contact_sheet": None if sheet is None else str(sheet),
    }
