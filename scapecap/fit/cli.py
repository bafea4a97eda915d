"""``scapecap fit TAKE/``: fit the SCAPE model to every frame's silhouettes (thin CLI over run.py)."""

from __future__ import annotations

import os

#: BLAS threads the fit runs with, set before numpy loads: with the machine's default (2 on these
#: machines) the same seed gave a different fit than with 1 (the demo's first frame: final cost
#: 2.010e-6 against 1.952e-6), so ``OMP_NUM_THREADS`` in a studio's environment would change the
#: result. The fit's parallelism is ``--jobs`` (processes); its matrices are small.
BLAS_THREADS = "1"
for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_name] = BLAS_THREADS

import click  # noqa: E402 - after the thread settings

from scapecap.fit.frame import FULL_FINISH_POLISH, FitConfig  # noqa: E402


@click.command("fit")
@click.argument("take", type=click.Path(file_okay=False, path_type=str))
@click.option("-o", "--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="Output folder (default: TAKE/out).")
@click.option("--frames", default=None, help="Frames: names, indices 'a,b' or ranges 'i:j[:step]' (default all).")
@click.option("--views", type=int, default=None, help="Use the first N cameras of the calibration.")
@click.option("--cameras", default=None, help="Cameras by name, comma-separated.")
@click.option("--jobs", type=click.IntRange(min=0), default=0,
              help="Frames fitted in parallel processes (default 0: one per CPU this process may use, "
                   "as many as the free memory holds at 0.6 GB each, at most one per frame).")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--evaluations", type=click.IntRange(min=20), default=FitConfig.evaluations, show_default=True,
              help="Likelihood evaluations per search round (the paper: about 1,500).")
@click.option("--rounds", type=click.IntRange(min=1), default=FitConfig.rounds, show_default=True,
              help="Search rounds per frame, each from the best pose so far (1: the paper's single search).")
@click.option("--particles", type=click.IntRange(min=4), default=FitConfig.particles, show_default=True)
@click.option("--polish", type=click.FloatRange(min=0), default=None,
              help=f"CMA-ES polish of the best round, evaluations as a fraction of --evaluations (0: off; default "
                   f"{FitConfig.polish:g}, {FULL_FINISH_POLISH:g} with --full-finish).")
@click.option("--full-finish", is_flag=True,
              help="The contour steps and the polish on the full-resolution mesh instead of the decimated one: "
                   "about 1.3x the time, arm spans nearer the truth on average.")
@click.option("--contour", type=click.IntRange(min=0), default=FitConfig.contour_iterations, show_default=True,
              help="Levenberg-Marquardt iterations on the silhouette contours after the rounds (0: off).")
@click.option("--silhouette-weight", "a", type=click.FloatRange(0, 1), default=FitConfig.a, show_default=True,
              help="Weight a of the model-outside-silhouette term of eq. 5 (default 0.5; the paper: more, for clothing).")
@click.option("--max-width", type=click.IntRange(min=0), default=FitConfig.max_width, show_default=True,
              help="Widest image of the search, pixels: each wider camera is searched scaled down "
                   "(0: full resolution).")
@click.option("--shared-shape", is_flag=True, help="One shape for all frames, then per-frame pose refinement.")
@click.option("--no-refine", is_flag=True, help="Skip the deterministic refinement after the search.")
@click.option("--force", is_flag=True, help="Refit frames already fitted.")
@click.option("--model", "model_path", type=click.Path(dir_okay=False), default=None,
              help="SCAPE model file (default: the embedded model).")
@click.option("--track", "track_path", type=click.Path(dir_okay=False), default=None,
              help="Initial poses (default: TAKE/track/cylinders.json).")
def command(take, out_dir, frames, views, cameras, jobs, seed, evaluations, rounds, particles, polish, full_finish,
            contour, a, max_width, shared_shape, no_refine, force, model_path, track_path):
    """Fit shape and pose to the silhouettes of TAKE (after track-cylinders).

    Writes out/fit/<frame>.json and .ply, out/overlays/<frame>.jpg, out/convergence.png and
    out/summary.json, and prints the precision/recall table of SCAPE against the cylinders.
    """
    from tqdm import tqdm

    from scapecap.cpus import default_jobs
    from scapecap.fit.run import WORKER_BYTES, fit_take, poor_fits, summary_table

    jobs = jobs or default_jobs(WORKER_BYTES)

    if polish is None:
        polish = FULL_FINISH_POLISH if full_finish else FitConfig.polish
    config = FitConfig(evaluations=evaluations, rounds=rounds, particles=particles, polish=polish, refine=not no_refine,
                       a=a, max_width=max_width, contour_iterations=contour, finish_level=2 if full_finish else 1)
    bar = tqdm(desc="fit", unit="frame", leave=True, delay=1.0)  # no bar for an input error at once

    def on_frame(frame, rec, err):
        bar.update(1)
        if err is not None:
            tqdm.write(f"frame {frame}: failed: {err}")
        elif rec is not None and (rec.get("missing_masks") or rec.get("empty_masks")):
            n = len(rec.get("cameras", []))
            miss, empty = rec.get("missing_masks", []), rec.get("empty_masks", [])
            said = ([f"no mask for {', '.join(miss)}"] if miss else []) + (
                [f"empty mask for {', '.join(empty)} (no subject found there)"] if empty else [])
            tqdm.write(f"frame {frame}: warning: {'; '.join(said)}; fitted on {n - len(miss) - len(empty)} of {n} views")

    def on_todo(n):
        bar.total = n  # shown from the first frame on (the bar's delay)

    try:
        res = fit_take(take, out_dir, frames=frames, views=views, cameras=cameras, config=config, seed=seed, jobs=jobs,
                       shared=shared_shape, force=force, model_path=model_path, track_path=track_path,
                       on_frame=on_frame, on_todo=on_todo)
    finally:
        bar.close()
    if res.skipped:
        click.echo(f"skipped {len(res.skipped)} frame(s) already fitted (use --force to refit)")
    if res.records:
        click.echo(summary_table(res.summary))
        for frame, p, r in poor_fits(res.records):
            overlay = res.out_dir / "overlays" / f"{frame}.jpg"
            click.echo(f"frame {frame}: warning: the model matches the silhouettes poorly (precision {100 * p:.1f} %, "
                       f"recall {100 * r:.1f} %): see {overlay}; another seed may find a better pose (the same "
                       f"command with --frames {frame} --seed {seed + 1} --force)", err=True)
    if res.failed:
        names = ", ".join(sorted(res.failed))
        click.echo(f"error: {len(res.failed)} frame(s) failed: {names}", err=True)
        raise SystemExit(1)
