"""``scapecap track-cylinders``: track the cylinder body through a take (thin wrapper)."""

from __future__ import annotations

import sys

import click
from tqdm import tqdm

from scapecap.errors import InputError
from scapecap.track.tracker import TrackSettings


@click.command("track-cylinders")
@click.argument("take", type=click.Path(file_okay=False, path_type=str))
@click.option("--views", type=int, default=None, help="Use the first N cameras of the calibration.")
@click.option("--cameras", default=None, help="Use these cameras, comma-separated, in this order.")
@click.option("--frames", default=None, help="Frames: names or indices 'a,b', ranges 'i:j[:step]', or 'all'.")
@click.option("--particles", type=click.IntRange(min=2), default=TrackSettings.particles, show_default=True,
              help="Particles per annealing layer (twice as many for an initialization).")
@click.option("--layers", type=click.IntRange(min=1), default=TrackSettings.layers, show_default=True,
              help="Annealing layers per frame (4 more for an initialization).")
@click.option("--seed", type=int, default=0, show_default=True, help="Random seed (same seed, same result).")
@click.option("--init", "init_pose", type=click.Path(dir_okay=False, exists=True, path_type=str), default=None,
              help="pose.yaml with the first frame's pose (instead of the automatic initialization).")
@click.option("--scale", type=click.FloatRange(min=0.05, max=1.0), default=None,
              help="Working image scale (default: about 160 pixels wide).")
@click.option("--masks", "masks_dir", type=click.Path(file_okay=False, path_type=str), default=None,
              help="Mask folder (default TAKE/masks).")
@click.option("-o", "--output", "out_dir", type=click.Path(file_okay=False, path_type=str), default=None,
              help="Output folder (default TAKE/track).")
@click.option("--jobs", type=click.IntRange(min=0), default=0,
              help="Processes for the searches of an initialization (the first frame, a lost track), which "
                   "run side by side; the track is the same for any number (default 0: one per CPU this "
                   "process may use).")
@click.option("--no-overlays", is_flag=True, help="Do not write overlays and the contact sheet.")
@click.option("--force", is_flag=True, help="Re-track frames already in cylinders.json.")
def command(take, views, cameras, frames, particles, layers, seed, init_pose, scale, masks_dir, out_dir,
            jobs, no_overlays, force):
    """Track a cylinder body through TAKE's masks (annealed particle filter).

    Writes TAKE/track/cylinders.json (pose, translation, joint centres, cost, silhouette precision
    and recall per frame), overlays/<frame>.jpg and contact_sheet.jpg. The first frame is
    initialized automatically from the visual hull of the masks (or from --init).
    """
    from scapecap.cpus import default_jobs
    from scapecap.track.parallel import WORKER_BYTES
    from scapecap.track.run import track_take

    settings = TrackSettings(particles=particles, layers=layers, scale=scale, init_particles=2 * particles,
                             init_layers=layers + 4)
    bar = None

    def start(n):
        nonlocal bar
        bar = tqdm(total=n, unit="frame", desc="track-cylinders", leave=False)

    def progress(res):
        if bar is not None:
            bar.update(1)
            bar.set_postfix(cost=f"{res.cost:.3g}")

    def status(line):  # an initialization takes tens of seconds: say so on the bar
        if bar is not None:
            bar.set_postfix_str(line)

    def warn(msg):
        tqdm.write(f"warning: {msg}", file=sys.stderr)

    try:
        summary = track_take(take, out_dir, settings, seed=seed, frames=frames, views=views, cameras=cameras,
                             init_pose=init_pose, force=force, masks_dir=masks_dir, overlays=not no_overlays,
                             progress=progress, warn=warn, start=start, status=status,
                             jobs=jobs if jobs > 0 else default_jobs(WORKER_BYTES))
    finally:
        if bar is not None:
            bar.close()
    pr = ""
    if summary["precision"] is not None:
        pr = f", silhouette precision {summary['precision']:.1%} recall {summary['recall']:.1%}"
    click.echo(f"{summary['json']}: {summary['tracked']} of {summary['frames']} frames tracked"
               f" ({summary['lost']} lost, {summary['reinitialized']} re-initialized, {summary['skipped']} skipped)"
               f"{pr}, {summary['seconds_per_frame']:.1f} s/frame")
    if summary["tracked"] == 0:
        raise InputError(f"{take}: no frame could be tracked")
