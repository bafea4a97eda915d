"""Fit every selected frame of a take: resumable, parallel, with per-frame failure reports.

Outputs (DESIGN.md): ``out/fit/<frame>.json`` and ``.ply``, ``out/overlays/<frame>.jpg``,
``out/convergence.png`` and ``out/summary.json``. Every file is written atomically; frames whose
JSON exists are skipped unless ``force``. A frame that fails (e.g. every mask empty) is reported
in the summary and the others go on.

The world: where the calibration's is not +Z up, the fit works in it turned to +Z up
(:meth:`scapecap.io.take.Take.to_z_up`, as track-cylinders did), and the record's ``pose`` and
``translation`` are in that turned world (the body model's parameters); the ``.ply`` mesh and
the record's ``joints`` are turned back to the calibration's world, and ``world_turn`` (3, 3)
says by what.

Randomness: frame f uses ``np.random.default_rng([seed, crc32(f)])``, so a frame's result does
not depend on which other frames are fitted, nor on ``jobs``.
"""

from __future__ import annotations

import multiprocessing as mp
import time
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from scapecap.errors import InputError
from scapecap.fit.frame import FORMAT_VERSION, FitConfig, body_space, fit_frame, search_scale
from scapecap.io.exporters import ply_bytes
from scapecap.io.files import atomic_write_bytes, natural_key, read_json, write_image, write_json


def frame_rng(seed: int, frame: str) -> np.random.Generator:
    """The generator of one frame (independent of the other frames and of the job count)."""
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, zlib.crc32(str(frame).encode())])


def read_track(path) -> dict:
    """``track/cylinders.json`` -> {frame: {'pose': (P,), 'translation': (3,), 'precision', 'recall', ...}}.

    Accepts ``frames`` as a list of per-frame dicts (with a ``frame`` key) or a dict keyed by frame.
    """
    path = Path(path)
    doc = read_json(path)
    frames = doc.get("frames", doc) if isinstance(doc, dict) else doc
    out = {}
    items = frames.items() if isinstance(frames, dict) else ((f.get("frame"), f) for f in frames)
    for name, rec in items:
        if not isinstance(rec, dict) or name is None or "pose" not in rec:
            continue
        out[str(name)] = rec
    if not out:
        raise InputError(f"{path}: no per-frame poses found")
    return out


@dataclass
class TakeFit:
    """What :func:`fit_take` returns: records of the frames fitted now or earlier, the failures
    ``{frame: message}``, the skipped frames, the summary dict and the output folder."""

    records: dict = field(default_factory=dict)
    failed: dict = field(default_factory=dict)
    skipped: list = field(default_factory=list)
    summary: dict = field(default_factory=dict)
    out_dir: Path | None = None


class FrameFitter:
    """The per-process state: the model and the likelihoods (renderers built once, reused)."""

    def __init__(self, take_dir, views, cameras, model_path, masks_dir=None):
        from scapecap.io.take import Take

        self.take = Take.open(take_dir, views=views, cameras=cameras, require_frames=False)
        self.take.to_z_up()
        from scapecap.fit.toy import load_model

        self.model = load_model(model_path)  # 'toy': the test stand-in, not a body model
        self.masks_dir = masks_dir
        self._liks = None

    def likelihoods(self, masks, config: FitConfig):
        from scapecap.render.cost import Likelihood

        cams = self.take.cameras
        if self._liks is None:
            low = self.model.lowres
            kw = {} if config.a is None else {"a": config.a}
            s = search_scale(cams, config.max_width)  # per camera
            coarse = Likelihood(cams, masks, (low if low is not None else self.model).faces,
                                [config.coarse_scale * v for v in s], **kw)
            fine = Likelihood(cams, masks, self.model.faces, 1.0, **kw)
            if low is not None or min(s) < 1.0:
                medium = Likelihood(cams, masks, (low if low is not None else self.model).faces, s, **kw)
                self._liks = (coarse, medium, fine)
            else:
                self._liks = (coarse, fine)
        else:
            for lk in self._liks:
                lk.set_masks(masks)
        return self._liks

    def read_masks(self, frame):
        """A frame's masks for the likelihood: camera-first, None for a missing mask *and* for an
        empty one (as the tracker does, :func:`scapecap.track.tracker.usable_views`). An empty
        mask is a failed segmentation or a subject out of that view; kept, it pulls the body out
        of the camera (one take-A frame with one camera's mask blanked fitted 175 mm off the true
        surface). Returns (masks, names of the empty ones)."""
        masks = self.take.read_masks(frame, self.masks_dir)
        blank = [m is not None and not np.any(m) for m in masks]
        empty = [n for n, b in zip(self.take.camera_names, blank) if b]
        return [None if b else m for m, b in zip(masks, blank)], empty

    def fit(self, frame, init, config: FitConfig, seed: int, out_dir, beta=None, progress=None, write=True):
        """Fit one frame and (``write``) save its JSON, PLY and overlay. Returns the record."""
        masks, empty = self.read_masks(frame)
        if not any(m is not None for m in masks):
            if empty:
                raise InputError(f"frame {frame}: every mask is empty (no subject in view)")
            raise InputError(f"frame {frame}: no masks (run subtract-background first)")
        liks = self.likelihoods(masks, config)
        pose = np.asarray(init["pose"], dtype=np.float64)
        trans = np.asarray(init.get("translation", np.zeros(3)), dtype=np.float64)
        if pose.shape != (self.model.n_dof,):
            raise InputError(f"frame {frame}: the tracked pose has {pose.size} angles; the model needs {self.model.n_dof}")
        res = fit_frame(self.model, liks, pose, trans, frame_rng(seed, frame), config, beta=beta, frame=frame,
                        progress=progress)
        rec = res.record
        rec["seed"] = int(seed)
        rec["cameras"] = self.take.camera_names
        missing = [n for n, m in zip(self.take.camera_names, masks) if m is None and n not in empty]
        if missing:  # fitted on the other views; said in the record and by the CLI
            rec["missing_masks"] = missing
        if empty:
            rec["empty_masks"] = empty
        turn = self.take.world_turn
        if turn is not None:  # joints in the calibration's world (module docstring)
            rec["joints"] = {n: (turn.T @ np.asarray(p, dtype=np.float64)).tolist() for n, p in rec["joints"].items()}
            rec["world_turn"] = np.asarray(turn).tolist()
        if write:
            self.write(frame, rec, res.vertices, out_dir)
        return rec

    def write(self, frame, rec, vertices, out_dir):
        """Save a frame's PLY (in the calibration's world), overlay and JSON; ``vertices`` (V, 3)
        in the world the fit worked in."""
        out_dir = Path(out_dir)
        turn = self.take.world_turn
        mesh = vertices if turn is None else (np.asarray(vertices, dtype=np.float64) @ turn).astype(np.float32)
        atomic_write_bytes(out_dir / "fit" / f"{frame}.ply", ply_bytes(mesh, self.model.faces))
        try:
            write_image(out_dir / "overlays" / f"{frame}.jpg", self.overlay(frame, vertices))
        except Exception as exc:  # noqa: BLE001 - a picture must not fail the fit
            rec["overlay_error"] = str(exc)
        write_json(out_dir / "fit" / f"{frame}.json", rec)  # last: its presence marks the frame done

    def overlay(self, frame, vertices):
        from scapecap.fit.figures import fit_overlay

        fine = self._liks[-1]
        views = list(fine.views)
        models = fine.render(vertices)
        observed = [fine.observed.masks[i] for i in views]
        cams = [self.take.cameras[i] for i in views]
        frames = []
        for c in cams:
            frames.append(self.take.read_frame(c.name, frame) if self.take.has_rgb(c.name) else None)
        if any(f is None for f in frames):
            frames = None
        return fit_overlay(frames, observed, models, cams, names=[c.name for c in cams])


# ---------------------------------------------------------------------- process pool plumbing
_WORKER: FrameFitter | None = None
#: Memory to allow a fit worker for ``--jobs 0`` (bytes): one held about 0.39 GB on the bench's
#: 640x480 take, with the model, its renderers and a frame's masks.
WORKER_BYTES = 600 * 2**20


def _init_worker(args):
    global _WORKER
    import os
    import signal
    import warnings

    from scapecap.errors import InputWarning

    # a Ctrl-C reaches the whole process group: the parent's pool stops the workers (with its
    # traceback each, half printed, otherwise)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    warnings.simplefilter("ignore", InputWarning)  # the parent opened the same take and said it
    _WORKER = FrameFitter(*args)


def _work(task, progress=None):
    frame, init, config, seed, out_dir, beta, write = task
    try:
        return frame, _WORKER.fit(frame, init, config, seed, out_dir, beta=beta, write=write, progress=progress), None
    except InputError as exc:
        return frame, None, str(exc)
    except Exception as exc:  # noqa: BLE001 - report and go on with the other frames
        return frame, None, f"{type(exc).__name__}: {exc}"


def _run_tasks(tasks, worker_args, jobs, on_frame, progress=None):
    """Run (frame, ...) tasks in this process or a spawn pool; calls on_frame(frame, record, error)."""
    if jobs <= 1 or len(tasks) <= 1:
        _get_local_worker(worker_args)
        for t in tasks:
            on_frame(*_work(t, progress))
        return
    ctx = mp.get_context("spawn")
    with ctx.Pool(min(jobs, len(tasks)), initializer=_init_worker, initargs=(worker_args,)) as pool:
        for r in pool.imap_unordered(_work, tasks):
            on_frame(*r)


def shared_shape(fitter: FrameFitter, records: dict, config: FitConfig, budget: int) -> np.ndarray:
    """One beta for several frames: start at the mean of their betas, then a pattern search on
    beta minimizing the mean full-resolution cost over those frames (poses fixed).

    records : {frame: record} of a first per-frame pass. Returns beta (B,).
    """
    from scapecap.fit.refine import pattern_search
    from scapecap.render.cost import Likelihood

    model = fitter.model
    space = body_space(model)
    frames = list(records)
    betas = np.array([records[f]["betas"] for f in frames])
    poses = np.array([records[f]["pose"] for f in frames])
    trans = np.array([records[f]["translation"] for f in frames])
    masks = [fitter.read_masks(f)[0] for f in frames]
    base = fitter.likelihoods(masks[0], config)[-1]
    liks = [Likelihood(fitter.take.cameras, m, model.faces, 1.0, a=base.a, renderer=base.renderer) for m in masks]

    def cost(bs):
        out = np.zeros(len(bs))
        for k, lk in enumerate(liks):
            n = len(bs)
            out += lk.costs(model.meshes(bs, np.repeat(poses[k][None], n, 0), np.repeat(trans[k][None], n, 0)))
        return out / len(liks)

    b0 = np.median(betas, axis=0)
    c0 = float(cost(b0[None])[0])
    std = space.beta_std
    rr = pattern_search(cost, b0, c0, 0.25 * std, -4 * std, 4 * std, max(budget // max(len(frames), 1), 8),
                        min_steps=std / 64)
    return rr.x


def _summary(records: dict, failed: dict, track: dict | None, seconds: float) -> dict:
    frames = sorted(records)
    rows = []
    for f in frames:
        r = records[f]
        tr = (track or {}).get(f, {})
        rows.append({"frame": f, "scape_precision": r.get("precision"), "scape_recall": r.get("recall"),
                     "cylinder_precision": tr.get("precision"), "cylinder_recall": tr.get("recall"),
                     "cost": r.get("cost"), "evaluations": r.get("evaluations"), "seconds": r.get("seconds")})

    def mean(key):
        v = [r[key] for r in rows if r.get(key) is not None and np.isfinite(r[key])]
        return float(np.mean(v)) if v else None

    return {"format_version": FORMAT_VERSION, "frames": rows, "failed": failed,
            "mean": {k: mean(k) for k in ("scape_precision", "scape_recall", "cylinder_precision",
                                          "cylinder_recall", "cost", "evaluations", "seconds")},
            "wall_seconds": seconds}


def summary_table(summary: dict) -> str:
    """The section 6.1 table as text: precision and recall of the cylinder and SCAPE models."""
    m = summary["mean"]
    n = len(summary["frames"])

    def pct(v):
        return "   n/a" if v is None else f"{100 * v:6.2f}%"

    lines = [f"{n} frames        Precision   Recall",
             f"Cylinder Model   {pct(m['cylinder_precision'])}    {pct(m['cylinder_recall'])}",
             f"SCAPE Model      {pct(m['scape_precision'])}    {pct(m['scape_recall'])}"]
    return "\n".join(lines)


#: Silhouette precision or recall under which a frame's fit is pointed out (the issue's target
#: for both): a limb the search left in the wrong place, or masks that miss the subject.
POOR_FIT = 0.95


def poor_fits(records: dict, floor: float | None = None) -> list[tuple[str, float, float]]:
    """``(frame, precision, recall)`` of the records ``{frame: fit record}`` whose precision or
    recall is below ``floor`` (default :data:`POOR_FIT`), in frame order (records without them
    are skipped)."""
    floor = POOR_FIT if floor is None else float(floor)
    out = []
    for frame in sorted(records, key=natural_key):
        r = records[frame] or {}
        p, q = r.get("precision"), r.get("recall")
        if p is not None and q is not None and min(p, q) < floor:
            out.append((frame, float(p), float(q)))
    return out


def fit_take(take_dir, out_dir=None, frames: str | None = None, views: int | None = None, cameras: str | None = None,
             config: FitConfig = FitConfig(), seed: int = 0, jobs: int = 1, shared: bool = False, force: bool = False,
             model_path=None, track_path=None, masks_dir=None,
             on_frame: Callable[[str, dict | None, str | None], None] | None = None,
             progress: Callable[[int], None] | None = None,
             on_todo: Callable[[int], None] | None = None) -> TakeFit:
    """Fit the selected frames of a take (see the module docstring).

    Parameters
    ----------
    take_dir : take folder. out_dir : output folder (default ``<take>/out``).
    frames, views, cameras : selections as the CLI options (``Take.select_frames``).
    config : FitConfig. seed : int. jobs : worker processes (each builds its own renderer).
    shared : one shape for all frames (``--shared-shape``).
    force : refit frames whose JSON exists.
    on_frame : callable(frame, record or None, error or None) after each frame.
    progress : callable(evaluations) inside frames (only with jobs == 1).
    on_todo : callable(n) once, before any fitting: the number of frames to fit (those not skipped
        or failed for want of a track), e.g. a progress bar's total.
    """
    from scapecap.io.take import Take

    t0 = time.perf_counter()
    take_dir = Path(take_dir)
    out_dir = Path(out_dir) if out_dir is not None else take_dir / "out"
    take = Take.open(take_dir, views=views, cameras=cameras, require_frames=False)
    turn = take.to_z_up()  # as track-cylinders turned it: the track's poses are in that world
    chosen = take.select_frames(frames)
    track_path = Path(track_path) if track_path is not None else take_dir / "track" / "cylinders.json"
    if not track_path.is_file():
        raise InputError(f"{track_path}: no cylinder track (run `scapecap track-cylinders {take_dir}` first)")
    track = read_track(track_path)
    worker_args = (str(take_dir), views, cameras, None if model_path is None else str(model_path),
                   None if masks_dir is None else str(masks_dir))
    result = TakeFit(out_dir=out_dir)
    todo = []
    for f in chosen:
        done = out_dir / "fit" / f"{f}.json"
        if done.is_file() and not force:
            result.skipped.append(f)
            try:
                result.records[f] = read_json(done)
            except InputError:
                todo.append(f)
                result.skipped.pop()
            continue
        if f not in track:
            result.failed[f] = f"frame {f}: not in {track_path}"
            continue
        todo.append(f)
    if on_todo is not None:
        on_todo(len(todo))

    def done_cb(frame, rec, err):
        if err is None:
            result.records[frame] = rec
        else:
            result.failed[frame] = err
        if on_frame is not None:
            on_frame(frame, rec, err)

    beta = None
    if shared and todo:
        # pass 1: a few frames spread over the take, each with its own shape
        k = min(4, len(todo))
        picks = [todo[int(round(i))] for i in np.linspace(0, len(todo) - 1, k)]
        first = {}
        _run_tasks([(f, track[f], config, seed, out_dir, None, False) for f in picks], worker_args, jobs,
                   lambda f, r, e: first.__setitem__(f, r) if e is None else None)
        if not first:
            raise InputError(f"{take_dir}: --shared-shape: no frame could be fitted to estimate the shape")
        fitter = _get_local_worker(worker_args)
        beta = shared_shape(fitter, first, config, config.evaluations)
        result.summary["shared_beta"] = beta.tolist()
    tasks = [(f, track[f], config, seed, out_dir, beta, True) for f in todo]
    _run_tasks(tasks, worker_args, jobs, done_cb, progress if jobs <= 1 else None)
    # figures and summary over everything fitted (now or earlier)
    from scapecap.fit.figures import convergence_plot

    curves = {f: [(h[0], h[1]) for h in r.get("history", [])] for f, r in sorted(result.records.items())}
    write_image(out_dir / "convergence.png", convergence_plot(curves))
    summ = _summary(result.records, result.failed, track, time.perf_counter() - t0)
    summ.update({k: v for k, v in result.summary.items()})
    summ["config"] = asdict(config)
    summ["seed"] = seed
    summ["world_turn"] = None if turn is None else np.asarray(turn).tolist()
    summ["skipped"] = result.skipped
    result.summary = summ
    write_json(out_dir / "summary.json", summ)
    return result


def _get_local_worker(worker_args) -> FrameFitter:
    global _WORKER
    if _WORKER is None or getattr(_WORKER, "_args", None) != worker_args:
        _WORKER = FrameFitter(*worker_args)
        _WORKER._args = worker_args
    return _WORKER
