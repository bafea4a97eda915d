"""``scapecap learn``: learn a SCAPE model file from the MakeHuman assets or registered meshes."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from scapecap.errors import InputError

__all__ = ["command", "read_registered_meshes"]

_MESH_SUFFIXES = (".ply", ".obj")
#: Shape components of ``learn`` by default (the embedded model's): 98.0 % of the training
#: bodies' shape-deformation variance. 15 (95 %) left the synthesized subjects 2-4 prior stds
#: out and 2.4-2.9 x the fit's cost at their projected truth; 25 halved the surface distance on
#: a take of such a subject (3.5 -> 1.8 mm) and cut its arm-span error from +91 to +17 mm.
DEFAULT_COMPONENTS = 25


def _read_mesh(path):
    import trimesh

    try:
        m = trimesh.load(str(path), process=False, maintain_order=True, force="mesh")
    except Exception as exc:  # noqa: BLE001 - any unreadable file is a user error
        raise InputError(f"{path}: cannot read mesh ({exc})") from None
    v = np.asarray(m.vertices, dtype=np.float64)
    f = np.asarray(m.faces, dtype=np.int64)
    if len(v) == 0 or len(f) == 0:
        raise InputError(f"{path}: mesh has no vertices or no faces")
    return v, f


def read_registered_meshes(folder, template_path):
    """Read ``folder/pose/*`` and ``folder/shape/*`` (PLY/OBJ, meters) in correspondence with a
    template mesh file.

    Returns
    -------
    template : (V, 3), faces : (F, 3), pose_meshes : (K, V, 3), shape_meshes : (N, V, 3)

    Raises
    ------
    InputError
        A missing folder, an unreadable file, or a mesh whose vertex count or faces differ from
        the template's (the message names the file).
    """
    from scapecap.io.files import natural_key

    folder = Path(folder)
    tv, tf = _read_mesh(template_path)
    out = []
    for sub in ("pose", "shape"):
        d = folder / sub
        if not d.is_dir():
            raise InputError(f"{d}: folder not found (expected {sub}/ with PLY or OBJ meshes)")
        files = sorted((p for p in d.iterdir() if p.suffix.lower() in _MESH_SUFFIXES),
                       key=lambda p: natural_key(p.name))
        if not files:
            raise InputError(f"{d}: no .ply or .obj meshes")
        meshes = []
        for p in files:
            v, f = _read_mesh(p)
            if v.shape != tv.shape:
                raise InputError(f"{p}: {len(v)} vertices, the template has {len(tv)}; "
                                 "meshes must be in correspondence with the template")
            if f.shape != tf.shape or not np.array_equal(f, tf):
                raise InputError(f"{p}: faces differ from the template's; meshes must share its triangles")
            meshes.append(v)
        out.append(np.array(meshes))
    return tv, tf, out[0], out[1]


def _user_training_set(folder, template_path):
    """TrainingSet from registered meshes on the MakeHuman body topology (Procrustes rotations)."""
    from scapecap.body import assets, learn, scape, skeleton
    from scapecap.body.bodies import default_body

    tv, tf, pm, sm = read_registered_meshes(folder, template_path)
    if len(tv) != assets.N_BODY_VERTICES:
        raise InputError(
            f"{template_path}: {len(tv)} vertices; the template must have the MakeHuman body "
            f"topology ({assets.N_BODY_VERTICES} vertices) so that its 15 parts and skeleton apply"
        )
    # joint centres of the user's bodies: a vertex regressor fitted on MakeHuman's default body
    body = default_body()
    piv, named = skeleton.rest_joints(body)
    ref = np.concatenate([piv, named])
    reg = scape.fit_joint_regressor(body[: len(tv)], body[None, : len(tv)], ref[None], ridge=1e-2)
    sj = np.einsum("jv,nvc->njc", reg.toarray(), sm)
    return learn.TrainingSet(
        template=tv, faces=tf, vertex_parts=skeleton.vertex_parts(),
        parents=np.asarray(skeleton.PART_PARENTS), part_names=list(skeleton.PART_NAMES),
        pose_meshes=pm, shape_meshes=sm, shape_joints=sj, kinematics="makehuman15",
        source=f"registered meshes in {folder} (template {template_path})",
    )


@click.command("learn")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Model file to write (default: the embedded scapecap/data/scape_default.npz).")
@click.option("--meshes", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Folder with pose/ (the template body in many poses) and shape/ (many bodies "
                   "in the template's pose) subfolders of PLY/OBJ meshes registered to --template "
                   "(meters, +Z up, MakeHuman body topology). Default: generate the training sets "
                   "from the MakeHuman assets.")
@click.option("--template", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Template mesh (PLY/OBJ) the --meshes are registered to.")
@click.option("--components", type=click.IntRange(1), default=None,
              help=f"Number of shape components (default: {DEFAULT_COMPONENTS}, unless --variance is given).")
@click.option("--variance", type=click.FloatRange(0.0, 1.0, min_open=True), default=None,
              help="Keep as many shape components as this fraction of the shape-deformation variance needs "
                   "(instead of --components).")
@click.option("--poses", "n_poses", type=click.IntRange(0), default=24, show_default=True,
              help="Random poses added to the 59 scripted ones (walk, run, ...) of the pose set.")
@click.option("--bodies", "n_bodies", type=click.IntRange(2), default=300, show_default=True,
              help="Bodies in the generated shape set.")
@click.option("--pose-bodies", type=click.IntRange(0), default=100, show_default=True,
              help="Bodies of the generated shape set also posed in the training poses, so that the pose "
                   "deformations learn how posing changes with the body (0: the template's poses only).")
@click.option("--pose-body-poses", type=click.IntRange(1), default=12, show_default=True,
              help="About how many of the training poses each of the --pose-bodies is shown in (at least "
                   "that many, spread so that together they cover every pose).")
@click.option("--pose-model", type=click.Choice(["structured", "linear"]), default="structured",
              show_default=True,
              help="Pose deformations: offsets with the structure of skinning that depend on the shape, "
                   "or the paper's linear Q (pose only).")
@click.option("--pose-shape-terms", type=click.IntRange(0), default=None,
              help="Shape coefficients the structured pose offsets depend on (default: all of them when "
                   "there are --pose-bodies, else 0).")
@click.option("--lowres-faces", type=click.IntRange(0), default=3000, show_default=True,
              help="Triangles of the low-resolution model (0: none).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the generated sets.")
def command(output, meshes, template, components, variance, n_poses, n_bodies, pose_bodies, pose_body_poses,
            pose_model, pose_shape_terms, lowres_faces, seed):
    """Learn a SCAPE body model (paper section 3) and write it as a .npz model file."""
    from tqdm import tqdm

    from scapecap.body import learn
    from scapecap.body.model import DEFAULT_PATH, save_arrays

    output = Path(output) if output is not None else DEFAULT_PATH
    if components is not None and variance is not None:
        raise InputError("--components and --variance: give one of them")
    if components is None and variance is None:
        components = DEFAULT_COMPONENTS
    if meshes is not None:  # registered meshes: the template's poses only
        pose_bodies = 0
    if pose_shape_terms and (pose_model != "structured" or pose_bodies < 2):
        raise InputError("--pose-shape-terms needs --pose-model structured and --pose-bodies 2 or more "
                         "(the generated training set)")
    bar = tqdm(total=100, unit="%", desc="learn", leave=False)

    def progress(stage, fraction):
        bar.set_description(stage)
        bar.update(max(0, int(round(fraction * 100)) - bar.n))

    try:
        if meshes is not None:
            if template is None:
                raise InputError("--meshes needs --template FILE (the mesh they are registered to)")
            ts = _user_training_set(meshes, template)
        else:
            from scapecap.body import assets, scape_data

            if not assets.assets_available():
                raise InputError("MakeHuman assets not found: run `make assets` (the anny wheel)")
            ts = scape_data.training_set(seed=seed, n_poses=n_poses, n_shapes=n_bodies, pose_bodies=pose_bodies,
                                         pose_body_poses=pose_body_poses,
                                         progress=lambda s, f: progress(s, 0.1 * f))
        arrays = learn.learn_model(
            ts, **({"variance": variance} if variance is not None else {"n_components": components}),
            lowres_faces=lowres_faces,
            pose_shape_terms=pose_shape_terms, pose_model=pose_model,
            progress=lambda s, f: progress(s, 0.1 + 0.9 * f),
        )
        output.parent.mkdir(parents=True, exist_ok=True)
        save_arrays(output, arrays)
    finally:
        bar.close()
    click.echo(f"wrote {output}")
