"""``scapecap calibrate`` and ``scapecap convert-calibration``: parse, load, call the core, save."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from scapecap.errors import InputError


def _table(headers, rows) -> str:
    cells = [[str(h) for h in headers]] + [[str(v) for v in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    lines = ["  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths))) for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _fmt(v, digits=3):
    return f"{v:.{digits}f}"


@click.command("calibrate")
@click.argument("board_images", required=False, type=click.Path(path_type=Path))
@click.option("--board", "board_path", required=True, type=click.Path(path_type=Path),
              help="Board definition YAML (e.g. calib/charuco_7x5.yaml).")
@click.option("-o", "--output", type=click.Path(path_type=Path), default=None,
              help="Calibration file to write (.yaml scapecap, .toml Anipose, intri.yml EasyMocap); "
                   "with --print-board, the PNG to write. Default: calibration.yaml.")
@click.option("--floor-image", default=None,
              help="Name of the image showing the board on the floor (defines the world). Default: the first by name.")
@click.option("--truth", type=click.Path(path_type=Path), default=None,
              help="Known calibration to compare with: prints a per-camera error table.")
@click.option("--print-board", is_flag=True, help="Write the printable board image to -o and exit.")
@click.option("--px-per-square", default=120, show_default=True, help="Printable image resolution.")
@click.option("--min-images", default=4, show_default=True, help="Fewest usable board images per camera.")
@click.option("--k3/--no-k3", default=False, show_default=True, help="Estimate the k3 radial coefficient.")
@click.option("--max-blur", default=2.5, show_default=True, help="Reject images blurred beyond this sigma (px).")
@click.option("--min-corners", default=0.5, show_default=True, help="Reject detections with fewer corners than this fraction.")
def command(board_images, board_path, output, floor_image, truth, print_board, px_per_square, min_images, k3,
            max_blur, min_corners):
    """Calibrate all cameras from board images BOARD_IMAGES/<cam>/*.png.

    The first image by name (or --floor-image) must show the board lying on the floor,
    printed face up: it defines the world (origin at board corner 0, z up).

    Example: scapecap calibrate boards/ --board calib/charuco_7x5.yaml -o calibration.yaml
    """
    from tqdm import tqdm

    from scapecap.calib.board import read_board, write_board_image
    from scapecap.calib.calibrate import board_image_files, calibrate_rig, camera_errors, detect_all
    from scapecap.io.calibration import read_calibration, write_calibration

    board = read_board(board_path)
    if print_board:
        out = output or Path(board_path).with_suffix(".png")
        write_board_image(out, board, px_per_square)
        w, h = board.extent_m
        click.echo(f"wrote {out}: print it so that the squares measure {board.square_m * 1000:.0f} mm "
                   f"(squares area {w:.2f} m x {h:.2f} m)")
        return
    if board_images is None:
        raise InputError("calibrate: give the board image folder (BOARD_IMAGES/<cam>/*.png), or --print-board")
    output = output or Path("calibration.yaml")
    known = read_calibration(truth) if truth is not None else None  # a bad --truth fails before the work
    cams, files = board_image_files(board_images)
    total = sum(len(v) for v in files.values())
    with tqdm(total=total, desc="detect", unit="img", leave=False) as bar:
        detections, rejected, sizes = detect_all(board, files, min_corners, max_blur, progress=bar.update)
    click.echo("adjusting ...", err=True)
    result = calibrate_rig(board, detections, sizes, cams, floor_image, rejected, fix_k3=not k3, min_images=min_images)
    for w in result.warnings:
        click.echo(f"warning: {w}", err=True)
    errs = camera_errors(result.cameras, known) if known is not None else None
    write_calibration(output, result.cameras, result.metadata(board))
    rows = [[r.name, len(r.images_used), len(r.images_without_board), len(r.images_rejected),
             _fmt(r.rms_intrinsics_px), _fmt(r.rms_before_px), _fmt(r.rms_after_px)] for r in result.reports]
    click.echo(_table(["camera", "images", "no board", "rejected", "rms intr px", "rms before px", "rms after px"], rows))
    if errs is not None:
        click.echo("")
        click.echo("errors against " + str(truth))
        click.echo(_table(["camera", "focal %", "principal px", "centre mm", "rotation deg"],
                          [[e["name"], _fmt(e["focal_pct"]), _fmt(e["principal_px"], 2), _fmt(e["centre_mm"], 2),
                            _fmt(e["rotation_deg"])] for e in errs]))
    click.echo(f"wrote {output} (floor image '{result.floor_image}')")


@click.command("convert-calibration")
@click.argument("src", type=click.Path(path_type=Path))
@click.argument("dst", type=click.Path(path_type=Path))
@click.option("--units", type=click.Choice(["m", "cm", "mm"]), default=None,
              help="Units of a TOML input (default: detected from the camera centres).")
@click.option("--image-size", default=None, help="WxH for EasyMocap input files that do not store image sizes.")
@click.option("--up", default=None, type=click.Choice(["auto", "+x", "-x", "+y", "-y", "+z", "-z"]),
              help="Turn the world so that this source direction is +Z (auto: from the cameras, which "
                   "must stand upright).")
@click.option("--floor-from", "floor_from", type=click.Path(path_type=Path), default=None,
              help="A take filmed with this calibration, after subtract-background: its subject's "
                   "feet put the floor at z = 0.")
def convert_command(src, dst, units, image_size, up, floor_from):
    """Convert a calibration between scapecap YAML, Anipose/FreeMoCap/Pose2Sim TOML and EasyMocap
    intri.yml/extri.yml (chosen by file name), optionally re-expressed in scapecap's world
    (+Z up, floor at z = 0) with --up and --floor-from.

    Examples: scapecap convert-calibration calibration.toml calibration.yaml;
    scapecap convert-calibration yup.yaml take/calibration.yaml --up auto --floor-from take
    """
    from scapecap.io.calibration import read_calibration_with_metadata, write_calibration

    lookup = None
    if image_size:
        try:
            wh = tuple(int(v) for v in image_size.lower().split("x"))
            if len(wh) != 2 or min(wh) <= 0:
                raise ValueError
        except ValueError:
            raise InputError(f"--image-size: expected WxH (e.g. 640x480); got {image_size!r}") from None
        lookup = lambda name: wh  # noqa: E731
    if Path(dst).resolve() == Path(src).resolve():
        raise InputError(f"{dst}: is the source calibration; write the converted one elsewhere")
    cameras, metadata = read_calibration_with_metadata(src, size_lookup=lookup, units=units)
    metadata = dict(metadata or {})
    if up is not None or floor_from is not None:
        from scapecap.calib.align import align_world

        cameras, info = align_world(cameras, up or "+z", floor_from, calibration=src)
        info["source"] = str(src)
        metadata["world_alignment"] = info
    write_calibration(dst, cameras, metadata or None)
    click.echo(f"wrote {dst}: {len(cameras)} cameras ({', '.join(c.name for c in cameras)})")
    if "world_alignment" in metadata:
        info = metadata["world_alignment"]
        floor = ""
        if floor_from is not None:
            floor = f", floor at {-info['translation'][2]:+.3f} m along up from the source origin"
        click.echo(f"world: source up {np.round(info['up_in_source'], 3).tolist()} turned to +Z "
                   f"({info['tilt_deg']:.1f} deg){floor}")
