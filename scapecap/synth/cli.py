"""``scapecap synth OUT_TAKE/``: write a synthetic take with ground truth (thin wrapper of :mod:`.take`)."""

from __future__ import annotations

import click

from scapecap.synth.motion import MOTIONS


def _size(ctx, param, value):
    if value is None:
        return None
    try:
        w, h = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"expected WIDTHxHEIGHT like 640x480; got {value!r}") from None
    if w < 16 or h < 16:
        raise click.BadParameter(f"image size must be at least 16x16; got {value!r}")
    return (w, h)


@click.command("synth")
@click.argument("out_take", type=click.Path(file_okay=False, path_type=str))
@click.option("--cameras", "n_cameras", type=click.IntRange(1, 64), default=4, show_default=True, help="Cameras in the ring.")
@click.option("--frames", "n_frames", type=click.IntRange(1, 100000), default=5, show_default=True, help="Frames to render.")
@click.option("--motion", type=click.Choice(MOTIONS), default="walk", show_default=True, help="What the subject does.")
@click.option("--seed", type=int, default=0, show_default=True, help="Random seed: the same seed gives identical files.")
@click.option("--boards", type=click.IntRange(0, 1000), default=20, show_default=True,
              help="Board images per camera for `scapecap calibrate` (the first shows the board on the floor).")
@click.option("--size", "size_wh", callback=_size, default="640x480", show_default=True, help="Image size WIDTHxHEIGHT.")
@click.option("--plates", type=click.IntRange(1, 100), default=1, show_default=True,
              help="Clean plates per camera (more than 1: background/<cam>/NNN.png).")
@click.option("--fps", type=click.FloatRange(1, 1000), default=25.0, show_default=True, help="Frame rate of the motion.")
@click.option("--force", is_flag=True, help="Replace an existing take folder.")
def command(out_take, n_cameras, n_frames, motion, seed, boards, size_wh, plates, fps, force):
    """Synthesize a take: calibrated ring of cameras, RGB frames of a MakeHuman subject, clean
    plates, board images, and ground truth in OUT_TAKE/truth/ (never read by the other stages)."""
    from tqdm import tqdm

    from scapecap.synth.take import synthesize_take

    total = n_cameras * (n_frames + plates + boards)
    with tqdm(total=total, unit="img", desc="synth", disable=None) as bar:
        def progress(stage, n):
            bar.set_postfix_str(stage, refresh=False)
            bar.update(n)

        result = synthesize_take(
            out_take, n_cameras=n_cameras, n_frames=n_frames, motion=motion, seed=seed, boards=boards,
            size_wh=size_wh, plates=plates, force=force, fps=fps, progress=progress,
        )
    click.echo(
        f"wrote {result['out_dir']}: {len(result['cameras'])} cameras x {result['frames']} frames "
        f"in {result['seconds']:.1f} s ({result['seconds_per_frame']:.2f} s per frame rendered)"
    )
