"""``make demo``: the whole pipeline on the shipped example take, then the paper-style tables.

Copies ``examples/take01`` (frames, clean plates, board images, truth) into a work folder,
calibrates from the board images, subtracts the background, tracks the cylinder body, fits the
SCAPE model to a few frames, measures and exports, then prints the tables of the paper's
sections 6.1 (silhouette precision/recall, cylinders vs SCAPE) and 6.3 (height and arm span,
truth vs mean +/- std), using the example's ``truth/``. Only this demo reads ``truth/``.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from pathlib import Path

import click

from scapecap.fit.frame import FitConfig
from scapecap.io.files import read_json


def _run(args: list[str]) -> None:
    cmd = [sys.executable, "-m", "scapecap", *args]
    click.echo("$ scapecap " + " ".join(args), err=True)
    t0 = time.perf_counter()
    rc = subprocess.call(cmd)
    if rc != 0:
        raise click.ClickException(f"'scapecap {args[0]}' failed with exit status {rc}")
    click.echo(f"  ({time.perf_counter() - t0:.1f} s)", err=True)


def _copy_take(src: Path, dst: Path) -> None:
    if dst.exists():
        shutil.rmtree(dst)
    dst.mkdir(parents=True)
    for name in ("frames", "videos", "background", "boards", "truth"):
        if (src / name).is_dir():
            shutil.copytree(src / name, dst / name)


@click.command()
@click.argument("example", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.argument("workdir", type=click.Path(file_okay=False, path_type=Path))
@click.option("--frames", default="0:3", show_default=True, help="Frames to track and fit.")
@click.option("--evaluations", default=FitConfig.evaluations, show_default=True,
              help=f"Likelihood evaluations per search round of the fit (the fit's default: {FitConfig.rounds} rounds "
                   f"and a polish of {FitConfig.polish:g} x as many).")
@click.option("--seed", default=0, show_default=True)
def main(example: Path, workdir: Path, frames: str, evaluations: int, seed: int):
    """Run the pipeline on EXAMPLE (a synthesized take with truth/) inside WORKDIR."""
    take = workdir / example.name
    _copy_take(example, take)
    truth_calib = example / "calibration.yaml"
    board = Path("calib") / "charuco_7x5.yaml"
    calib_args = ["calibrate", str(take / "boards"), "--board", str(board), "-o", str(take / "calibration.yaml")]
    if truth_calib.is_file():
        calib_args += ["--truth", str(truth_calib)]
    _run(calib_args)
    _run(["subtract-background", str(take), "--force"])
    _run(["track-cylinders", str(take), "--frames", frames, "--seed", str(seed), "--force"])
    _run(["fit", str(take), "--views", "4", "--frames", frames, "--evaluations", str(evaluations), "--seed", str(seed), "--force"])
    _run(["measure", str(take / "out"), "--tpose"])
    for fmt in ("ply", "glb", "bvh", "csv"):
        _run(["export", str(take / "out"), "--format", fmt])
    print_tables(take)


def print_tables(take: Path) -> None:
    """The paper's tables (sections 6.1 and 6.3) from the demo's outputs and the example's truth."""
    from scapecap.fit.evaluate import evaluate_take, evaluation_table
    from scapecap.fit.run import summary_table

    out = take / "out"
    click.echo("")
    click.echo("Silhouette precision and recall (paper section 6.1)")
    click.echo(summary_table(read_json(out / "summary.json")))
    click.echo("")
    click.echo("Against the example's truth (paper section 6.3)")
    click.echo(evaluation_table(evaluate_take(take, out)))
    click.echo("")
    click.echo(f"outputs: {out} (fit/, overlays/, convergence.png, measurements.csv, tpose.ply, export/)")


if __name__ == "__main__":
    main()
