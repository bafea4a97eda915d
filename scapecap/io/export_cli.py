"""``scapecap export OUT/ --format obj|ply|glb|bvh|csv``: files that studio tools open.

Reads what ``fit`` and ``measure`` wrote in OUT and writes into ``OUT/export/``:

- ``obj``, ``ply``: one mesh per frame, ``<frame>.obj`` / ``<frame>.ply`` (meters, the
  calibration's world, like ``out/fit/<frame>.ply``: Z up unless the fit turned that world to
  +Z up, ``world_turn``, and then in the calibration's own axes);
- ``glb``: ``sequence.glb``, one glTF binary holding the whole sequence (from the +Z-up world
  the fit worked in, so upright; for a +Y-up calibration that is its own axes);
- ``bvh``: ``motion.bvh``, the skeleton motion (15 parts; offsets from the mean shape's rest
  joints; local rotations from the pose vectors; the root translation);
- ``csv``: ``measurements.csv`` (per frame, mean and std) and ``poses.csv`` (the pose vectors).

The byte formats are written by :mod:`scapecap.io.exporters` (pure ``mesh -> bytes``); this
module gathers the data and names the files. Every file is written atomically.
"""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from scapecap.errors import InputError
from scapecap.io.files import atomic_write_bytes, atomic_write_text
from scapecap.fit.toy import load_model
from scapecap.measure.run import read_fits

FORMATS = ("obj", "ply", "glb", "bvh", "csv")


def frame_meshes(model, records: dict) -> dict:
    """{frame: (V, 3) float32} meshes of the fitted states (meters, the +Z-up world the fit worked in:
    the calibration's, turned by a record's ``world_turn`` where it has one)."""
    return {f: np.asarray(model.mesh(np.asarray(r["betas"], float), np.asarray(r["pose"], float),
                                     np.asarray(r["translation"], float)), dtype=np.float32)
            for f, r in records.items()}


def skeleton_motion(model, records: dict) -> dict:
    """The skeleton motion of the fitted frames, Z-up world frame, meters.

    Returns
    -------
    dict with names (J,) part names, parents (J,) int (-1 root), offsets (J, 3) rest offsets of
    each joint from its parent's (the root's: its rest position), rotations (F, J, 3, 3) local
    rotations (relative to the parent, in the rest frame: world-aligned), root_positions (F, 3).
    """
    from scapecap.body import skeleton

    frames = list(records)
    betas = np.array([records[f]["betas"] for f in frames], dtype=np.float64)
    poses = np.array([records[f]["pose"] for f in frames], dtype=np.float64)
    trans = np.array([records[f]["translation"] for f in frames], dtype=np.float64)
    if poses.shape[1] != skeleton.N_POSE:
        raise InputError(f"bvh export needs the 15-part skeleton's {skeleton.N_POSE} pose angles; "
                         f"the fit has {poses.shape[1]}")
    parents = np.asarray(skeleton.PART_PARENTS)
    rest = np.asarray(model.rest_joints(betas.mean(axis=0)[None])[0], dtype=np.float64)[: len(parents)]
    offsets = rest.copy()
    offsets[1:] = rest[1:] - rest[parents[1:]]
    rot = skeleton.local_rotations(poses)
    return {"names": list(skeleton.PART_NAMES), "parents": parents, "offsets": offsets, "rotations": rot,
            "root_positions": rest[0] + trans, "frames": frames}


def export(out_dir, fmt: str, model=None, fps: float = 25.0) -> list[Path]:
    """Write ``OUT/export/`` files of one format; returns the paths written."""
    from scapecap.io import exporters

    if fmt not in FORMATS:
        raise InputError(f"--format: expected one of {', '.join(FORMATS)}; got {fmt!r}")
    out_dir = Path(out_dir)
    dest = out_dir / "export"
    written = []
    if fmt == "csv":
        src = out_dir / "measurements.csv"
        if src.is_file():
            written.append(atomic_write_bytes(dest / "measurements.csv", src.read_bytes()))
        recs = read_fits(out_dir)
        names = next(iter(recs.values())).get("pose_names") or [f"dof{i}" for i in
                                                                  range(len(next(iter(recs.values()))["pose"]))]
        rows = [{"frame": f, **dict(zip(("tx", "ty", "tz"), r["translation"])), **dict(zip(names, r["pose"]))}
                for f, r in recs.items()]
        written.append(atomic_write_text(dest / "poses.csv", exporters.csv_text(rows)))
        return written
    recs = read_fits(out_dir)
    model = model if model is not None else load_model()
    if fmt == "bvh":
        m = skeleton_motion(model, recs)
        text = exporters.bvh_text(m["names"], m["parents"], m["offsets"], m["rotations"], m["root_positions"],
                                  fps=fps)
        return [atomic_write_text(dest / "motion.bvh", text)]
    meshes = frame_meshes(model, recs)
    faces = np.asarray(model.faces)
    if fmt == "glb":
        data = exporters.glb_sequence_bytes(np.stack(list(meshes.values())), faces, fps=fps)
        return [atomic_write_bytes(dest / "sequence.glb", data)]
    writer = exporters.obj_bytes if fmt == "obj" else exporters.ply_bytes
    for f, v in meshes.items():
        turn = recs[f].get("world_turn")
        if turn is not None:  # back to the calibration's world, as fit's own .ply
            v = (np.asarray(v, dtype=np.float64) @ np.asarray(turn, dtype=np.float64)).astype(np.float32)
        written.append(atomic_write_bytes(dest / f"{f}.{fmt}", writer(v, faces)))
    return written


@click.command("export")
@click.argument("out", type=click.Path(file_okay=False, exists=True))
@click.option("--format", "formats", type=click.Choice(FORMATS), multiple=True, required=True,
              help="obj, ply (per frame), glb (the sequence), bvh (skeleton motion), csv (measurements, poses); "
                   "repeat for several.")
@click.option("--fps", type=float, default=25.0, show_default=True, help="Frame rate of the sequence (glb, bvh).")
@click.option("--model", "model_path", type=click.Path(dir_okay=False), default=None,
              help="SCAPE model file (default: the embedded model).")
def command(out, formats, fps, model_path):
    """Export the fitted meshes, motion and measurements of OUT into OUT/export/."""
    model = None
    for fmt in formats:
        if fmt != "csv" and model is None:
            model = load_model(model_path)
        paths = export(out, fmt, model=model, fps=fps)
        click.echo(f"{fmt}: {len(paths)} file(s) in {Path(out) / 'export'}")
