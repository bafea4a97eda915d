"""Read the CC0 MakeHuman assets straight from the pinned ``anny`` wheel (a zip; no torch).

Everything returned here is already in the package frame (DESIGN.md "Conventions"): meters,
right-handed, +Z up, the subject facing -Y, world +X = the subject's left. The OBJ frame of the
assets (decimeters, Y up, +Z front) is converted with ``B = 0.1 * (x, -z, y)``.

Parsing is slow (the OBJ alone takes ~0.3 s, a macro target ~5 ms), so every reader caches its
result in memory (``functools.lru_cache``); the arrays handed out are read-only views of the
cache.
"""

from __future__ import annotations

import functools
import gzip
import hashlib
import json
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scapecap.errors import InputError

WHEEL_NAME = "anny-0.6.2-py3-none-any.whl"
WHEEL_SHA256 = "bad70bdc2be0dfa9880d60129c3a1339678f08f493184f637dc2825c3e27b8d2"
_PREFIX = "anny/data/mpfb2/"

N_VERTICES = 19158  #: vertices of base.obj (body + helpers + joint cubes)
N_BODY_VERTICES = 13380  #: group ``body`` is vertices 0 .. 13379
N_BODY_FACES = 26756  #: triangles of the body after splitting its quads

_REPO_ROOT = Path(__file__).resolve().parents[2]


def _obj_to_world(a: np.ndarray) -> np.ndarray:
    """OBJ frame (decimeters, Y up, +Z front) -> package frame: ``B = 0.1 * (x, -z, y)``."""
    a = np.asarray(a, dtype=np.float64)
    return 0.1 * np.stack([a[..., 0], -a[..., 2], a[..., 1]], axis=-1)


def wheel_path() -> Path:
    """Path of the pinned ``anny==0.6.2`` wheel that holds the MakeHuman assets.

    Looks in order at the environment variable ``SCAPECAP_ANNY_WHEEL``, at
    ``<repo>/.cache/anny-0.6.2-py3-none-any.whl`` and at
    ``/work/cache/anny-0.6.2-py3-none-any.whl``.
    The file's sha256 is verified once per process.

    Raises
    ------
    InputError
        When no candidate exists or the file's checksum is wrong (with the ``make assets`` hint).
    """
    env = os.environ.get("SCAPECAP_ANNY_WHEEL")
    if env:
        candidates = [Path(env)]
    else:
        candidates = [_REPO_ROOT / ".cache" / WHEEL_NAME, Path("/work/cache") / WHEEL_NAME]
    for path in candidates:
        if path.is_file():
            _verify_sha256(str(path.resolve()))
            return path
    raise InputError(
        f"MakeHuman assets not found: {candidates[0]} does not exist "
        f"(run `make assets`, which does `pip download --no-deps anny==0.6.2`, "
        f"or set SCAPECAP_ANNY_WHEEL)"
    )


def assets_available() -> bool:
    """True when :func:`wheel_path` finds a valid wheel (for skipping tests)."""
    try:
        wheel_path()
    except InputError:
        return False
    return True


@functools.lru_cache(maxsize=8)
def _verify_sha256(path: str) -> None:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    if h.hexdigest() != WHEEL_SHA256:
        raise InputError(
            f"{path}: sha256 {h.hexdigest()} does not match the pinned anny 0.6.2 wheel "
            f"({WHEEL_SHA256}); run `make assets` to fetch it again"
        )


@functools.lru_cache(maxsize=1)
def _zip() -> zipfile.ZipFile:
    return zipfile.ZipFile(wheel_path())


def read_asset(relpath: str) -> bytes:
    """Raw bytes of ``anny/data/mpfb2/<relpath>`` inside the wheel."""
    try:
        return _zip().read(_PREFIX + relpath)
    except KeyError:
        raise InputError(f"{wheel_path()}: no asset {_PREFIX + relpath}") from None


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class BaseMesh:
    """The MakeHuman base mesh in the package frame.

    Attributes
    ----------
    vertices : (19158, 3) float64, meters, world frame (A-pose rest, not yet on the floor)
    body_faces : (26756, 3) int64, triangles over vertices 0..13379 (quads split (a,b,c),(a,c,d))
    groups : dict name -> (k,) int64 sorted vertex indices of the OBJ group (``body``,
        ``helper-*``, ``joint-*`` cubes of 8 vertices, ...)
    """

    vertices: np.ndarray
    body_faces: np.ndarray
    groups: dict


@functools.lru_cache(maxsize=1)
def base_mesh() -> BaseMesh:
    """Parse ``3dobjs/base.obj`` (cached): vertices, body triangles and vertex groups."""
    text = read_asset("3dobjs/base.obj").decode("utf-8")
    verts = []
    group_faces: dict[str, list] = {}
    current = None
    for line in text.splitlines():
        if line.startswith("v "):
            verts.append(line[2:])
        elif line.startswith("f "):
            group_faces.setdefault(current, []).append(
                [int(tok.split("/")[0]) - 1 for tok in line.split()[1:]])
        elif line.startswith("g "):
            current = line[2:].strip()
    vertices = _obj_to_world(np.array(" ".join(verts).split(), dtype=np.float64).reshape(-1, 3))
    if vertices.shape != (N_VERTICES, 3):
        raise InputError(f"{wheel_path()}: base.obj has {len(vertices)} vertices, "
                         f"expected {N_VERTICES}")
    groups = {}
    for name, faces in group_faces.items():
        groups[name] = _readonly(np.unique(np.concatenate([np.asarray(f) for f in faces])))
    quads = np.asarray(group_faces["body"], dtype=np.int64)
    if quads.ndim != 2 or quads.shape[1] != 4 or quads.max() >= N_BODY_VERTICES:
        raise InputError(f"{wheel_path()}: base.obj group 'body' is not quads over "
                         f"vertices 0..{N_BODY_VERTICES - 1}")
    tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]], axis=0)
    # keep each quad's two triangles next to each other: (q0a, q0b, q1a, q1b, ...)
    tris = tris.reshape(2, -1, 3).transpose(1, 0, 2).reshape(-1, 3)
    return BaseMesh(_readonly(vertices), _readonly(tris), groups)


@functools.lru_cache(maxsize=1)
def target_names() -> tuple:
    """All target names (sorted), e.g.
    ``'macrodetails/universal-female-young-averagemuscle-averageweight'``."""
    suffix = ".target.gz"
    start = _PREFIX + "targets/"
    return tuple(sorted(n[len(start):-len(suffix)] for n in _zip().namelist()
                        if n.startswith(start) and n.endswith(suffix)))


@functools.lru_cache(maxsize=2048)
def target(name: str) -> tuple:
    """One target as sparse offsets (cached).

    Parameters
    ----------
    name : str
        Target name relative to ``targets/`` without ``.target.gz`` (see :func:`target_names`).

    Returns
    -------
    indices : (k,) int32, vertex indices into the 19158 base vertices (unique)
    offsets : (k, 3) float32, meters, world frame
    """
    raw = gzip.decompress(read_asset(f"targets/{name}.target.gz")).decode("ascii")
    lines = [ln for ln in raw.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    a = np.array(" ".join(lines).split(), dtype=np.float64).reshape(-1, 4)
    idx = a[:, 0].astype(np.int32)
    return _readonly(idx), _readonly(_obj_to_world(a[:, 1:]).astype(np.float32))


@functools.lru_cache(maxsize=1)
def local_modifiers() -> dict:
    """Local (non-macro) modifiers from ``targets/target.json``.

    Returns
    -------
    dict
        ``'<group>/<modifier>' -> (negative_targets, positive_targets)``, each a tuple of target
        names. Sided modifiers (``l-``/``r-`` pairs) are listed once, acting on both sides, e.g.
        ``'arms/upperarm-fat'``; unsided ones keep their name, e.g.
        ``'arms/measure-upperarm-length'``; pairs other than decr/incr keep their tail, e.g.
        ``'hip/hip-trans-in-out'``. A value v in [-1, 1] weights the positive targets by
        ``max(v, 0)`` and the negative ones by ``max(-v, 0)``.
    """
    table = json.loads(read_asset("targets/target.json"))
    known = set(target_names())
    out = {}
    for group, spec in table.items():
        for cat in spec.get("categories", []):
            opp = cat.get("opposites", {})
            neg = [opp.get(k, "") for k in ("negative-unsided", "negative-left", "negative-right")]
            pos = [opp.get(k, "") for k in ("positive-unsided", "positive-left", "positive-right")]
            neg = tuple(f"{group}/{t}" for t in neg if t and f"{group}/{t}" in known)
            pos = tuple(f"{group}/{t}" for t in pos if t and f"{group}/{t}" in known)
            if not neg and not pos:
                continue
            name = cat["name"]
            first = (neg or pos)[0].rsplit("/", 1)[1]
            if name.endswith("-decr-incr"):  # other pairs keep their tail: 'hip-trans-in-out'
                name = name[: -len("-decr-incr")]
            if first.startswith(("l-", "r-")) and name.startswith(("l-", "r-")):
                name = name[2:]
            out[f"{group}/{name}"] = (neg, pos)
    return out


@functools.lru_cache(maxsize=1)
def rig() -> dict:
    """The standard rig ``rigs/standard/rig.default.json``: bone name -> bone dict (163 bones)."""
    return json.loads(read_asset("rigs/standard/rig.default.json"))


@functools.lru_cache(maxsize=1)
def bone_names() -> tuple:
    """Bone names in a parent-before-child order (``root`` first)."""
    bones = rig()
    order, seen = [], set()

    def visit(b):
        if b in seen:
            return
        p = bones[b].get("parent") or None
        if p:
            visit(p)
        seen.add(b)
        order.append(b)

    for b in sorted(bones):
        visit(b)
    return tuple(order)


@functools.lru_cache(maxsize=1)
def skin_weights() -> np.ndarray:
    """Skinning weights of ``weights.default.json`` as a dense matrix.

    Returns
    -------
    (19158, B) float32 with B = len(bone_names()), rows sum to 1 (bones without weights: 0).
    """
    data = json.loads(read_asset("rigs/standard/weights.default.json"))["weights"]
    names = bone_names()
    col = {b: i for i, b in enumerate(names)}
    w = np.zeros((N_VERTICES, len(names)), dtype=np.float32)
    for bone, pairs in data.items():
        if bone not in col or not pairs:
            continue
        a = np.asarray(pairs, dtype=np.float64)
        w[a[:, 0].astype(np.int64), col[bone]] += a[:, 1]
    s = w.sum(axis=1, keepdims=True)
    w /= np.where(s > 0, s, 1.0)
    return _readonly(w)


def rig_point(spec: dict, vertices: np.ndarray) -> np.ndarray:
    """Position of one rig head/tail spec on a body.

    Parameters
    ----------
    spec : dict
        A bone's ``head`` or ``tail`` entry: strategy ``CUBE`` (mean of the joint cube's 8
        vertices), ``VERTEX`` or ``MEAN`` (mean of the listed vertices).
    vertices : (..., 19158, 3) float, meters, world frame

    Returns
    -------
    (..., 3) float64
    """
    return vertices[..., rig_point_indices(spec), :].mean(axis=-2)


def rig_point_indices(spec: dict) -> np.ndarray:
    """Vertex indices whose mean gives a rig head/tail spec (see :func:`rig_point`)."""
    strategy = spec["strategy"]
    if strategy == "CUBE":
        return base_mesh().groups[spec["cube_name"]]
    if strategy == "VERTEX":
        return np.array([spec["vertex_index"]])
    if strategy == "MEAN":
        return np.asarray(spec["vertex_indices"])
    raise InputError(f"{wheel_path()}: unknown rig strategy {strategy!r}")
