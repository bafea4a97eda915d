"""Background subtraction over a whole take: masks/<cam>/<frame>.png for every camera and frame.

The core of ``scapecap subtract-background``; no printing, no progress bars (the CLI passes a
``progress`` callback). Work is split into chunks of consecutive frames of one camera, so that a
worker builds each camera's background model once and reads videos sequentially.
"""

from __future__ import annotations

import itertools
import multiprocessing
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from scapecap.background.cleanup import clean_mask
from scapecap.background.model import Classifier, Thresholds, estimate_noise_sigma, fit_background_model
from scapecap.errors import InputError
from scapecap.io.files import atomic_write_bytes, read_mask, write_json
from scapecap.io.take import Take, image_header_wh

FORMAT_VERSION = 1
METHODS = ("horprasert", "mog2")


@dataclass(frozen=True)
class Options:
    """What to run: the method, its thresholds and the noise level (None = estimated)."""

    method: str = "horprasert"
    thresholds: Thresholds = Thresholds()
    sigma: float | None = None
    mog2_history: int = 200
    mog2_var_threshold: float = 16.0
    mog2_noise_floor: bool = True  # False: OpenCV's own variance floor (for comparisons)


@dataclass(frozen=True)
class FrameResult:
    """Outcome of one camera-frame.

    ``status``: 'written', 'kept' (mask existed, not --force) or 'failed' (``error`` says why).
    ``iou``: against ``truth/masks`` when it exists, else None. ``fg_px``, ``shadow_px``: pixel
    counts (shadow only for frames computed now with the Horprasert method; else -1).
    """

    camera: str
    frame: str
    status: str
    iou: float | None = None
    fg_px: int = -1
    shadow_px: int = -1
    error: str | None = None
    cpu_s: float = 0.0  # CPU seconds the worker spent on this camera-frame (model building included)


def write_mask(path, mask: np.ndarray) -> Path:
    """Write a 0/255 mask PNG atomically (temp file in the same folder, then rename).

    Through :func:`scapecap.io.files.atomic_write_bytes` without fsync per file: an
    interrupted run can never leave a half-written mask under its final name, and a mask lost
    to a power cut is simply recomputed on the next (resumed) run. fsync per mask costs more
    than computing it.

    The PNG is 1-bit grey (``IMWRITE_PNG_BILEVEL``): a fifth of the encoding time of an 8-bit
    one and a third of its size; every PNG reader expands it to 0/255 (OpenCV's ``imread``, as
    8-bit grey, ``IMREAD_UNCHANGED`` included).
    """
    path = Path(path)
    ok, buf = cv2.imencode(".png", mask, [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_BILEVEL, 1])
    if not ok:
        raise InputError(f"{path}: could not encode mask")
    return atomic_write_bytes(path, buf.tobytes(), fsync=False)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two (H, W) bool masks (1.0 when both are empty)."""
    union = np.count_nonzero(a | b)
    return 1.0 if union == 0 else float(np.count_nonzero(a & b)) / union


def truth_path(root, cam: str, frame: str) -> Path:
    return Path(root) / "truth" / "masks" / cam / f"{frame}.png"


#: Video codecs (FourCC) that store frames losslessly, without chroma subsampling.
LOSSLESS_FOURCC = {"FFV1", "HFYU", "FFVH", "UTVD", "MAGY", "PNG ", "MPNG", "RGBA", "BGRA", "RAW ", "LAGS"}


def video_fourcc(path) -> str:
    cap = cv2.VideoCapture(str(path))
    code = int(cap.get(cv2.CAP_PROP_FOURCC))
    cap.release()
    return "".join(chr((code >> (8 * i)) & 0xFF) for i in range(4))


def lossy_input(take: Take) -> bool:
    """True when any selected camera's frames are JPEG files or a video in a lossy codec
    (chroma subsampled: colour bleeds next to the person; see Thresholds.halo_px)."""
    for cam in take.camera_names:
        video = take._videos.get(cam)
        if video is not None and video_fourcc(video).upper() not in LOSSLESS_FOURCC:
            return True
        files = take._frame_files.get(cam, {})
        if any(p.suffix.lower() in (".jpg", ".jpeg") for p in files.values()):
            return True
    return False


#: Noise floor for lossy input (grey levels): JPEG smooths a plate's sensor noise away (its
#: estimate falls to the lossless floor, 1.5) while the frame and the plate, compressed apart,
#: still differ by their quantization noise. JPEG q90 frames and plates of four synthesized takes
#: measured mask IoU 0.972 / 0.988 / 0.985 / 0.983 at 2.5 against 0.966 / 0.981 / 0.976 / 0.977 at
#: 1.5 (3.0: 0.970 / 0.987 / 0.985 / 0.984).
LOSSY_SIGMA_FLOOR = 2.5


def input_defaults(take: Take) -> dict:
    """The :class:`Thresholds` fields whose defaults depend on the take's input: for lossy
    input (:func:`lossy_input`) ``halo_px`` 2 and ``sigma_floor`` :data:`LOSSY_SIGMA_FLOOR`,
    else ``halo_px`` 0 and the lossless ``sigma_floor``."""
    if lossy_input(take):
        return {"halo_px": 2, "sigma_floor": LOSSY_SIGMA_FLOOR}
    return {"halo_px": 0, "sigma_floor": Thresholds().sigma_floor}


def check_take(take: Take, frames: list[str], options: Options) -> None:
    """Up-front checks before anything is written; InputError naming the camera and file.

    Every selected camera needs frames (Take.open checks that and equal frame sets) and, for the
    Horprasert method, a clean plate of the calibration's size; every frame file's header must
    give the calibration's image size.
    """
    if not frames:
        raise InputError(f"{take.root}: no frames selected")
    for cam in take.camera_names:
        if not take.has_rgb(cam):
            raise InputError(f"{take.root}: camera '{cam}': no frames/{cam}/ folder and no videos/{cam}.*")
        if options.method == "horprasert":
            take.background_plates(cam)  # raises naming the camera and folder
        w, h = take.camera(cam).size_wh
        video = take._videos.get(cam)
        if video is not None:
            cap = cv2.VideoCapture(str(video))
            vw, vh = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
            cap.release()
            if (vw, vh) != (w, h):
                raise InputError(f"{video}: video is {vw}x{vh} but the calibration says {w}x{h} for camera '{cam}'")
        for frame in frames:
            path = take.frame_path(cam, frame)
            if path is None:
                continue  # a video: checked when read
            wh = image_header_wh(path)
            if wh is not None and tuple(wh) != (w, h):
                raise InputError(f"{path}: image is {wh[0]}x{wh[1]} but the calibration says {w}x{h} for camera '{cam}'")


# ----------------------------------------------------------------------------- workers
_WORKER: dict = {}


def _init_worker(take: Take, options: Options, masks_dir: Path, force: bool):
    cv2.setNumThreads(1)
    _WORKER.clear()
    _WORKER.update(take=take, options=options, masks_dir=masks_dir, force=force, classifiers={})


def _classifier(cam: str) -> Classifier:
    cache = _WORKER["classifiers"]
    if cam not in cache:
        take, opt = _WORKER["take"], _WORKER["options"]
        model = fit_background_model(take.background_plates(cam), sigma=opt.sigma, sigma_floor=opt.thresholds.sigma_floor)
        cache[cam] = Classifier(model, opt.thresholds)
    return cache[cam]


def _score(root, cam, frame, mask: np.ndarray) -> float | None:
    tp = truth_path(root, cam, frame)
    if not tp.is_file():
        return None
    truth = read_mask(tp)
    if truth.shape != mask.shape:
        raise InputError(f"{tp}: truth mask is {truth.shape[1]}x{truth.shape[0]} but the mask is {mask.shape[1]}x{mask.shape[0]}")
    return iou(mask, truth)


def _kept(take, cam, frame, path) -> FrameResult:
    score = None
    if truth_path(take.root, cam, frame).is_file():
        score = _score(take.root, cam, frame, read_mask(path))
    return FrameResult(cam, frame, "kept", score)


def _horprasert_chunk(cam: str, frames: list[str]) -> list[FrameResult]:
    take, opt, masks_dir, force = (_WORKER[k] for k in ("take", "options", "masks_dir", "force"))
    t = opt.thresholds
    out = []
    for frame in frames:
        path = Path(masks_dir) / cam / f"{frame}.png"
        c0 = time.process_time()
        try:
            if path.is_file() and not force:
                out.append(_kept(take, cam, frame, path))
                continue
            clf = _classifier(cam)
            fg, shadow, _ = clf(take.read_frame(cam, frame))
            mask = clean_mask(fg, t.median, t.open_px, t.close_px, t.max_hole, t.keep_fraction, t.min_area)
            binary = mask > 0
            score = _score(take.root, cam, frame, binary)
            write_mask(path, mask)
            out.append(FrameResult(cam, frame, "written", score, int(np.count_nonzero(binary)),
                                   int(np.count_nonzero(shadow & ~binary)), cpu_s=time.process_time() - c0))
        except InputError as e:
            out.append(FrameResult(cam, frame, "failed", error=str(e)))
    return out


def mog2_masks(frames_iter, plates=(), history: int = 200, var_threshold: float = 16.0,
               thresholds: Thresholds = Thresholds(), plate_repeats: int = 30, sigma: float | None = None,
               noise_floor: bool = True):
    """OpenCV MOG2 over a sequence of frames, fed in order; yields (H, W) uint8 masks (0/255).

    Clean plates, when given, are fed first (``plate_repeats`` times in all) so the model starts
    from the empty scene. MOG2's smallest variance is set to the sensor noise (``sigma``, else
    estimated from the first plate or frame): a repeated single plate would otherwise teach it a
    near-zero variance and every noisy pixel would be foreground. MOG2's shadow label (127)
    counts as background; the masks get the same clean-up as the Horprasert method.
    ``noise_floor=False`` keeps OpenCV's defaults (for comparisons).
    """
    sub = cv2.createBackgroundSubtractorMOG2(history=history, varThreshold=var_threshold, detectShadows=True)
    plates = list(plates)
    t = thresholds
    frames_iter = iter(frames_iter)
    pending = []
    if not noise_floor:
        sigma = 0.0
    elif sigma is None:
        ref = plates[0] if plates else None
        while ref is None:
            try:
                ref = next(frames_iter)
            except StopIteration:
                return
            pending.append(ref)
        sigma = float(np.mean(estimate_noise_sigma(ref)))
    if noise_floor:
        var_min = 2.0 * max(sigma, t.sigma_floor) ** 2  # frame minus background: twice the noise
        sub.setVarMin(var_min)
        sub.setVarInit(max(sub.getVarInit(), 1.5 * var_min))
    for i in range(plate_repeats if plates else 0):
        sub.apply(plates[i % len(plates)])
    for frame in itertools.chain(pending, frames_iter):
        if frame is None:
            yield None
            continue
        raw = sub.apply(frame) == 255
        yield clean_mask(raw, t.median, t.open_px, t.close_px, t.max_hole, t.keep_fraction, t.min_area)


def _mog2_camera(cam: str, frames: list[str]) -> list[FrameResult]:
    """All frames of one camera in order (MOG2 is sequential); existing masks are still fed."""
    take, opt, masks_dir, force = (_WORKER[k] for k in ("take", "options", "masks_dir", "force"))
    try:
        plates = take.background_plates(cam)
    except InputError:
        plates = []
    out, errors = [], {}

    def reader():
        for frame in frames:
            try:
                yield take.read_frame(cam, frame)
            except InputError as e:
                errors[frame] = str(e)
                yield None

    c0 = time.process_time()
    gen = mog2_masks(reader(), plates, opt.mog2_history, opt.mog2_var_threshold, opt.thresholds, sigma=opt.sigma,
                     noise_floor=opt.mog2_noise_floor)
    for frame, mask in zip(frames, gen):
        path = Path(masks_dir) / cam / f"{frame}.png"
        try:
            if mask is None:
                raise InputError(errors[frame])
            if path.is_file() and not force:
                out.append(_kept(take, cam, frame, path))
                continue
            binary = mask > 0
            score = _score(take.root, cam, frame, binary)
            write_mask(path, mask)
            c1 = time.process_time()
            out.append(FrameResult(cam, frame, "written", score, int(np.count_nonzero(binary)), cpu_s=c1 - c0))
            c0 = c1
        except InputError as e:
            out.append(FrameResult(cam, frame, "failed", error=str(e)))
    return out


def _run_task(task):
    kind, cam, frames = task
    return _mog2_camera(cam, frames) if kind == "mog2" else _horprasert_chunk(cam, frames)


def _pool_context():
    """How workers start: a fork of this process, the fastest, unless an OpenGL renderer may be
    running here (moderngl imported, e.g. ``scapecap synth`` ran in the same process): forking a
    process whose driver threads hold locks deadlocks the children, so the workers then come
    from a fork server, which imports this module once (and re-imports the main script: a
    script needs the usual ``if __name__ == "__main__":`` guard in that case)."""
    if "moderngl" not in sys.modules:
        return multiprocessing.get_context("fork")
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(["scapecap.background.subtract"])
    return ctx


def _chunks(take: Take, frames: list[str], options: Options, jobs: int) -> list[tuple]:
    if options.method == "mog2":
        return [("mog2", cam, list(frames)) for cam in take.camera_names]
    # about two tasks per worker, each of one camera's consecutive frames, so that a worker
    # builds few background models (one per camera it serves, ~40 ms each); at most 256
    # frames per task, for the progress bar
    per_camera = max(1, -(-2 * jobs // len(take.camera_names)))
    size = max(1, min(256, -(-len(frames) // per_camera)))
    return [("horprasert", cam, frames[i:i + size]) for cam in take.camera_names for i in range(0, len(frames), size)]


# ----------------------------------------------------------------------------- the stage
def subtract_take(take: Take, frames: list[str] | None = None, options: Options = Options(), masks_dir=None,
                  jobs: int = 2, force: bool = False, progress=None) -> list[FrameResult]:
    """Write ``masks/<cam>/<frame>.png`` (0/255 uint8) for every selected camera and frame.

    Parameters
    ----------
    take : Take
        The opened take (its cameras are the selected ones).
    frames : list of frame names, optional (default: all)
    options : Options
    masks_dir : path, optional (default ``<take>/masks``)
    jobs : int
        Worker processes; 1 runs in this process. Workers are forked, or come from a fork
        server when an OpenGL renderer may run in this process (see ``_pool_context``).
    force : bool
        Recompute masks that exist already.
    progress : callable(n_done: int), optional
        Called with the number of camera-frames finished since the last call.

    Returns
    -------
    list of FrameResult, camera-major then frame order. Failed frames are reported there (the
    caller raises); nothing is written for them.
    """
    if options.method not in METHODS:
        raise InputError(f"--method: expected one of {', '.join(METHODS)}; got '{options.method}'")
    options.thresholds.validated()
    frames = list(take.frame_names if frames is None else frames)
    check_take(take, frames, options)
    masks_dir = Path(masks_dir) if masks_dir is not None else take.root / "masks"
    take.close()
    tasks = _chunks(take, frames, options, jobs)
    results = []
    if jobs <= 1 or len(tasks) == 1:
        threads = cv2.getNumThreads()
        _init_worker(take, options, masks_dir, force)
        try:
            for task in tasks:
                r = _run_task(task)
                results += r
                if progress:
                    progress(len(r))
        finally:
            _WORKER.clear()
            take.close()
            cv2.setNumThreads(threads)  # the caller's setting back
    else:
        # OpenCV's worker threads must not be running when this process forks: a child that
        # then calls cv2.setNumThreads (each worker does) waits for threads it does not have.
        # That hung the workers after the caller had run parallel OpenCV code just before
        # (a 320x240 float blur, then the pool at once); one thread here stops them first.
        threads = cv2.getNumThreads()
        cv2.setNumThreads(1)
        try:
            with ProcessPoolExecutor(max_workers=jobs, mp_context=_pool_context(), initializer=_init_worker,
                                     initargs=(take, options, masks_dir, force)) as pool:
                for r in pool.map(_run_task, tasks):
                    results += r
                    if progress:
                        progress(len(r))
        finally:
            cv2.setNumThreads(threads)
    order = {c: i for i, c in enumerate(take.camera_names)}
    index = {f: i for i, f in enumerate(frames)}
    results.sort(key=lambda r: (order[r.camera], index[r.frame]))
    return results


def summarize(results: list[FrameResult], camera_names: list[str], options: Options, image_px: dict,
              plates: dict | None = None) -> dict:
    """The ``masks/summary.json`` document: per camera mean/min IoU (when truth exists), frames,
    foreground and shadow fractions of the image, and the clean-plate files used (``plates``:
    {camera: [path, ...]}, when given), with the method and thresholds used."""
    cams = {}
    for cam in camera_names:
        rs = [r for r in results if r.camera == cam]
        ious = [r.iou for r in rs if r.iou is not None]
        written = [r for r in rs if r.status == "written"]
        shadow = [r.shadow_px / image_px[cam] for r in written if r.shadow_px >= 0]
        cams[cam] = {
            "frames": len(rs),
            "written": len(written),
            "kept": sum(r.status == "kept" for r in rs),
            "failed": sum(r.status == "failed" for r in rs),
            "iou_mean": float(np.mean(ious)) if ious else None,
            "iou_min": float(np.min(ious)) if ious else None,
            "foreground_fraction": float(np.mean([r.fg_px / image_px[cam] for r in written])) if written else None,
            "shadow_fraction": float(np.mean(shadow)) if shadow else None,
        }
        if plates is not None:
            cams[cam]["plates"] = [str(p) for p in plates.get(cam, [])]
    return {
        "format_version": FORMAT_VERSION,
        "method": options.method,
        "thresholds": options.thresholds.as_dict(),
        "sigma": options.sigma,
        "cameras": cams,
    }


def write_summary(masks_dir, summary: dict) -> Path:
    return write_json(Path(masks_dir) / "summary.json", summary)


def failure_message(results: list[FrameResult]) -> str | None:
    """One line naming the failed camera-frames (first error quoted), or None when all went well."""
    failed = [r for r in results if r.status == "failed"]
    if not failed:
        return None
    more = f" (and {len(failed) - 1} more camera-frame(s))" if len(failed) > 1 else ""
    return f"{failed[0].error}{more}; nothing was written for the failed frame(s)"
