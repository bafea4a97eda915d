"""``scapecap measure OUT/ --tpose``: anthropometric measurements of the fitted shapes."""

from __future__ import annotations

import click

from scapecap.measure.anthropometry import DEFAULT_DENSITY, QUALITY_MARGIN


@click.command("measure")
@click.argument("out", type=click.Path(file_okay=False, exists=True))
@click.option("--tpose/--no-tpose", default=True, show_default=True,
              help="Measure each frame's shape placed in a T-pose (the only mode so far).")
@click.option("--density", type=float, default=DEFAULT_DENSITY, show_default=True, help="Body density, kg/m^3.")
@click.option("--model", "model_path", type=click.Path(dir_okay=False), default=None,
              help="SCAPE model file (default: the embedded model).")
@click.option("--all-frames", is_flag=True,
              help="Summarize every frame (default: leave out the frames that fit their silhouettes "
                   "clearly worse than the best one, and height or arm span outliers).")
@click.option("--quality-margin", type=click.FloatRange(0, 1), default=QUALITY_MARGIN, show_default=True,
              help="Frames whose min(precision, recall) is more than this below the best frame's are "
                   "left out of the summary.")
def command(out, tpose, density, model_path, all_frames, quality_margin):
    """Height, arm span, leg length, shoulder breadth, chest/waist/hip circumferences, volume and
    mass of every fitted frame in OUT (out/fit/*.json); mean and std over the frames whose fits
    agree best with the silhouettes (the frames left out are listed, with why).

    Writes OUT/measurements.json and .csv, OUT/tpose.ply and OUT/shape_deviation.ply.
    """
    from scapecap.errors import InputError
    from scapecap.measure.run import measure_out, measurements_table

    if not tpose:
        raise InputError("--no-tpose: measuring in the fitted pose is not supported; use --tpose")
    from scapecap.fit.toy import load_model

    model = load_model(model_path)
    doc = measure_out(out, model, density, all_frames=all_frames, quality_margin=quality_margin)
    click.echo(measurements_table(doc))
