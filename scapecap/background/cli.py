"""``scapecap subtract-background TAKE/``: silhouettes masks/<cam>/<frame>.png from frames and clean plates."""

from __future__ import annotations

from pathlib import Path

import click

from scapecap.background.model import Thresholds
from scapecap.background.subtract import (LOSSY_SIGMA_FLOOR, METHODS, Options, failure_message, input_defaults,
                                          subtract_take, summarize, write_summary)
from scapecap.errors import InputError
from scapecap.io.take import Take

_D = Thresholds()


@click.command("subtract-background")
@click.argument("take_dir", type=click.Path(file_okay=False, path_type=Path))
@click.option("--views", type=int, default=None, help="Use the first N cameras of the calibration.")
@click.option("--cameras", default=None, help="Comma-separated camera names (in that order).")
@click.option("--frames", "frames_spec", default=None, help="Frames: 'all', names or indices 'a,b', ranges 'i:j[:step]'.")
@click.option("--method", type=click.Choice(METHODS), default="horprasert", show_default=True,
              help="horprasert: clean-plate model with shadow suppression; mog2: OpenCV MOG2 (no clean plate needed).")
@click.option("--jobs", type=click.IntRange(min=0), default=0,
              help="Worker processes (default 0: one per CPU this process may use).")
@click.option("--force", is_flag=True, help="Recompute masks that exist already.")
@click.option("-o", "--output", "masks_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Masks folder (default: TAKE/masks).")
@click.option("--calibration", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Calibration file (default: found in the take or its parent folders).")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Accepted like every stage's; this stage is deterministic (no randomness).")
@click.option("--cd", type=float, default=_D.cd, show_default=True, help="Chromaticity distortion threshold, noise std devs.")
@click.option("--shadow-low", type=float, default=_D.shadow_low, show_default=True, help="Darkest brightness ratio still taken as shadow.")
@click.option("--highlight-high", type=float, default=_D.highlight_high, show_default=True, help="Brightest ratio still taken as highlight.")
@click.option("--sigma", type=float, default=None, help="Sensor noise std dev, grey levels (default: estimated from the plates).")
@click.option("--sigma-floor", type=float, default=None,
              help=f"Lower bound of the noise spread, grey levels (default: {_D.sigma_floor}; {LOSSY_SIGMA_FLOOR} for JPEG "
                   f"frames and lossy videos, whose compression noise the plates' estimate misses).")
@click.option("--ncc", type=float, default=_D.ncc, show_default=True, help="Texture correlation below which a shadow candidate is foreground (0: off).")
@click.option("--cd-local", type=float, default=_D.cd_local, show_default=True,
              help="RMS chromaticity distortion around a shadow candidate above which it is foreground (0: off).")
@click.option("--halo-px", type=int, default=None,
              help="Ring along the silhouette's border where only luma evidence counts (lossy input's colour bleed); "
                   "default: 2 for JPEG frames and lossy videos, 0 for lossless input.")
@click.option("--halo-alpha", type=float, default=_D.halo_alpha, show_default=True,
              help="In that ring, keep a pixel the luma test drops when it is at least this much a blend of the "
                   "person's colour nearby (0: off).")
@click.option("--median", type=int, default=_D.median, show_default=True, help="Median filter size (odd; 1: off).")
@click.option("--open-px", type=int, default=_D.open_px, show_default=True, help="Opening radius, pixels.")
@click.option("--close-px", type=int, default=_D.close_px, show_default=True, help="Closing radius, pixels.")
@click.option("--max-hole", type=float, default=_D.max_hole, show_default=True, help="Fill holes up to this fraction of the silhouette area.")
@click.option("--keep-fraction", type=float, default=_D.keep_fraction, show_default=True, help="Keep components of at least this fraction of the largest.")
@click.option("--min-area", type=int, default=_D.min_area, show_default=True, help="Drop components smaller than this, pixels.")
def command(take_dir, views, cameras, frames_spec, method, jobs, force, masks_dir, calibration, seed, cd, shadow_low,
            highlight_high, sigma, sigma_floor, ncc, cd_local, halo_px, halo_alpha, median, open_px, close_px, max_hole, keep_fraction, min_area):
    """Binary silhouettes masks/<cam>/<frame>.png for every camera and frame of TAKE_DIR.

    Frames come from frames/<cam>/ or videos/<cam>.mp4, clean plates from background/<cam>.png
    (or background/<cam>/, several plates) in the take or its nearest parent folder that has them.
    Existing masks are kept unless --force. When the take has truth/masks/, the IoU per camera is
    printed; masks/summary.json records the run.
    """
    from tqdm import tqdm

    if jobs == 0:
        from scapecap.cpus import default_jobs

        jobs = default_jobs()
    take = Take.open(take_dir, calibration=calibration, views=views, cameras=cameras)
    defaults = input_defaults(take)
    halo_px = defaults["halo_px"] if halo_px is None else halo_px
    sigma_floor = defaults["sigma_floor"] if sigma_floor is None else sigma_floor
    try:
        thresholds = Thresholds(cd=cd, shadow_low=shadow_low, highlight_high=highlight_high, sigma_floor=sigma_floor,
                                median=median, open_px=open_px, close_px=close_px, max_hole=max_hole,
                                keep_fraction=keep_fraction, min_area=min_area, ncc=ncc,
                                cd_local=cd_local, halo_px=halo_px, halo_alpha=halo_alpha).validated()
    except ValueError as e:
        raise InputError(f"threshold option: {e}") from None
    frames = take.select_frames(frames_spec)
    options = Options(method=method, thresholds=thresholds, sigma=sigma)
    out_dir = masks_dir if masks_dir is not None else take.root / "masks"
    total = len(frames) * len(take.camera_names)
    # the bar shows after 1 s: none flashes before an input error found at the start
    with tqdm(total=total, unit="cam-frame", desc="subtract-background", leave=False, delay=1.0) as bar:
        results = subtract_take(take, frames, options, out_dir, jobs=jobs, force=force, progress=bar.update)
    sizes = {c.name: c.size_wh[0] * c.size_wh[1] for c in take.cameras}
    found = {cam: take.plate_files(cam) for cam in take.camera_names}
    summary = summarize(results, take.camera_names, options, sizes, {cam: files for cam, (_, files) in found.items()})
    write_summary(out_dir, summary)
    written = sum(r.status == "written" for r in results)
    kept = sum(r.status == "kept" for r in results)
    click.echo(f"{out_dir}: {written} mask(s) written, {kept} kept ({method})")
    shared = sorted({str(d) for d, _ in found.values() if d is not None and d != take.root / "background"})
    if shared:  # both methods use the plates found
        click.echo(f"  clean plates from {', '.join(shared)} (a parent folder of the take)")
    for cam, s in summary["cameras"].items():
        if s["iou_mean"] is not None:
            click.echo(f"  {cam}: IoU vs truth mean {s['iou_mean']:.4f}, min {s['iou_min']:.4f} over {s['frames']} frame(s)")
    message = failure_message(results)
    if message:
        raise InputError(message)
