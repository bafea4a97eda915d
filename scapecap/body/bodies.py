"""MakeHuman bodies from macro parameters and local modifiers (formulas: DESIGN.md, assets facts).

A body is ``base + sum_i weight_i * offset_i`` over all 19158 base vertices (body, helpers and
joint cubes), so the rig's joint centres follow the shape. Macro targets are weighted by the
product of the factors of the words in their file name; local modifiers by ``max(v, 0)``
(positive target) and ``max(-v, 0)`` (negative target).

All vertices are meters, world frame (+Z up, subject facing -Y, +X = subject's left).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.sparse as sp

from . import assets

RACES = ("african", "asian", "caucasian")

#: local modifiers drawn by :func:`sample_adult`, with the standard deviation of their value
ADULT_LOCAL_MODIFIERS = {
    "arms/measure-upperarm-length": 0.35,
    "arms/measure-lowerarm-length": 0.35,
    "legs/measure-upperleg-height": 0.35,
    "legs/measure-lowerleg-height": 0.35,
    "torso/measure-shoulder-dist": 0.35,
    "torso/measure-waist-circ": 0.3,
    "torso/measure-hips-circ": 0.3,
    "torso/measure-bust-circ": 0.25,
    "torso/torso-scale-vert": 0.25,
    "neck/measure-neck-height": 0.3,
    "hip/hip-scale-horiz": 0.25,
    "stomach/stomach-pregnant": 0.2,
    "buttocks/buttocks-volume": 0.3,
    "arms/upperarm-fat": 0.25,
    "legs/upperleg-fat": 0.25,
}
_LOCAL_CLIP = 0.7


@dataclass(frozen=True)
class BodyParams:
    """MakeHuman macro parameters (each in [0, 1]) and local modifiers (each in [-1, 1]).

    ``race`` holds (african, asian, caucasian) weights (normalized by their sum). ``local`` is a
    tuple of ``(modifier_name, value)`` pairs, names from :func:`assets.local_modifiers`; build it
    from a dict with :func:`body_params`. Defaults give MakeHuman's default body (age 0.5 ~ 25 y).
    """

    gender: float = 0.5
    age: float = 0.5
    muscle: float = 0.5
    weight: float = 0.5
    height: float = 0.5
    proportions: float = 0.5
    race: tuple = (1 / 3, 1 / 3, 1 / 3)
    cupsize: float = 0.5
    firmness: float = 0.5
    local: tuple = field(default=())

    def as_dict(self) -> dict:
        """A JSON-friendly dict (``local`` as a dict)."""
        return {"gender": self.gender, "age": self.age, "muscle": self.muscle,
                "weight": self.weight, "height": self.height, "proportions": self.proportions,
                "race": list(self.race), "cupsize": self.cupsize, "firmness": self.firmness,
                "local": dict(self.local)}


def body_params(local: dict | None = None, **macros) -> BodyParams:
    """Build :class:`BodyParams` with ``local`` given as a dict ``{modifier: value}``."""
    loc = tuple(sorted((str(k), float(v)) for k, v in (local or {}).items()))
    return BodyParams(local=loc, **macros)


def _tri(v: float, low: str, mid: str, high: str) -> dict:
    hi = max(0.0, 2 * v - 1)
    lo = max(0.0, 1 - 2 * v)
    return {low: lo, mid: 1.0 - hi - lo, high: hi}


def word_factors(p: BodyParams) -> dict:
    """Factor of every macro word (``male``, ``young``, ``maxweight``, ...) for parameters ``p``."""
    f = {"male": p.gender, "female": 1.0 - p.gender, "universal": 1.0}
    a = p.age
    if a < 0.5:
        young = max(0.0, (a - 0.1875) / 0.3125)
        f.update(baby=max(0.0, 1 - a / 0.1875), young=young,
                 child=max(0.0, min(1.0, a / 0.1875) - young), old=0.0)
    else:
        old = 2 * a - 1
        f.update(baby=0.0, child=0.0, young=1 - old, old=old)
    f.update(_tri(p.muscle, "minmuscle", "averagemuscle", "maxmuscle"))
    f.update(_tri(p.weight, "minweight", "averageweight", "maxweight"))
    f.update(maxheight=max(0.0, 2 * p.height - 1), minheight=max(0.0, 1 - 2 * p.height))
    f.update(idealproportions=max(0.0, 2 * p.proportions - 1),
             uncommonproportions=max(0.0, 1 - 2 * p.proportions))
    f.update(_tri(p.cupsize, "mincup", "averagecup", "maxcup"))
    f.update(_tri(p.firmness, "minfirmness", "averagefirmness", "maxfirmness"))
    race = np.clip(np.asarray(p.race, dtype=np.float64), 0, None)
    if race.shape != (3,) or race.sum() <= 0:
        raise ValueError(f"race must be 3 non-negative weights (african, asian, caucasian); "
                         f"got {p.race!r}")
    race = race / race.sum()
    f.update(zip(RACES, race.tolist()))
    return f


@functools.lru_cache(maxsize=1)
def macro_targets() -> dict:
    """Macro target name -> tuple of its words (all targets whose words are all macro words)."""
    words = set(word_factors(BodyParams()))
    out = {}
    for name in assets.target_names():
        if not (name.startswith("macrodetails/") or name.startswith("breast/")):
            continue
        w = tuple(name.rsplit("/", 1)[1].split("-"))
        if all(x in words for x in w):
            out[name] = w
    return out


def target_weights(p: BodyParams) -> dict:
    """Weight of every target with a non-zero weight for parameters ``p`` (macro + local)."""
    f = word_factors(p)
    out = {}
    for name, words in macro_targets().items():
        w = float(np.prod([f[x] for x in words]))
        if w > 1e-9:
            out[name] = w
    mods = assets.local_modifiers()
    for mod, v in p.local:
        if mod not in mods:
            raise ValueError(f"unknown local modifier {mod!r} (see assets.local_modifiers())")
        if not -1.0 <= v <= 1.0:
            raise ValueError(f"local modifier {mod} must be in [-1, 1]; got {v}")
        neg, pos = mods[mod]
        for names, w in ((pos, max(v, 0.0)), (neg, max(-v, 0.0))):
            if w > 0:
                for t in names:
                    out[t] = out.get(t, 0.0) + w
    return out


def _offsets_matrix(names: tuple) -> sp.csc_matrix:
    """(19158*3, T) sparse matrix whose column t is target ``names[t]`` flattened (meters)."""
    if not names:
        return sp.csc_matrix((assets.N_VERTICES * 3, 0))
    rows, vals, ptr = [], [], [0]
    for name in names:
        idx, d = assets.target(name)
        rows.append((idx.astype(np.int32)[:, None] * 3 + np.arange(3, dtype=np.int32)).ravel())
        vals.append(d.ravel())
        ptr.append(ptr[-1] + rows[-1].size)
    # built column by column (CSC) with no sorting: O(nnz)
    return sp.csc_matrix((np.concatenate(vals).astype(np.float64), np.concatenate(rows),
                          np.asarray(ptr)), shape=(assets.N_VERTICES * 3, len(names)))


def body_vertices(params, on_floor: bool = True) -> np.ndarray:
    """All vertices of one body or of many bodies, in the A-pose rest.

    Parameters
    ----------
    params : BodyParams or sequence of BodyParams
    on_floor : bool
        Shift each body vertically so that the lowest body-group vertex lies on z = 0
        (:func:`stand_on_floor`).

    Returns
    -------
    (19158, 3) or (N, 19158, 3) float64, meters, world frame. Vertices 0..13379 are the body.
    """
    single = isinstance(params, BodyParams)
    plist = [params] if single else list(params)
    weights = [target_weights(p) for p in plist]
    names = tuple(sorted(set().union(*weights))) if weights else ()
    W = np.zeros((len(names), len(plist)))
    col = {n: i for i, n in enumerate(names)}
    for j, w in enumerate(weights):
        for n, v in w.items():
            W[col[n], j] = v
    # offsets[v*3+k, j] = sum_t M[v*3+k, t] W[t, j]
    off = _offsets_matrix(names) @ W
    verts = assets.base_mesh().vertices[None] + off.T.reshape(len(plist), assets.N_VERTICES, 3)
    if on_floor:
        verts = stand_on_floor(verts)
    return verts[0] if single else verts


def stand_on_floor(vertices: np.ndarray) -> np.ndarray:
    """Shift bodies vertically so the lowest body vertex (indices 0..13379) lies on z = 0.

    Parameters
    ----------
    vertices : (..., V, 3) float, meters, world frame, V = 19158 or 13380

    Returns
    -------
    (..., V, 3) float64, a new array
    """
    v = np.array(vertices, dtype=np.float64)
    if v.ndim < 2 or v.shape[-1] != 3 or v.shape[-2] < assets.N_BODY_VERTICES:
        raise ValueError(f"vertices must be (..., V>={assets.N_BODY_VERTICES}, 3); got {v.shape}")
    zmin = v[..., : assets.N_BODY_VERTICES, 2].min(axis=-1)
    v[..., 2] -= zmin[..., None]
    return v


def default_body() -> np.ndarray:
    """MakeHuman's default body (all macros 0.5) on the floor: (19158, 3) float64, meters."""
    return _default_body().copy()


@functools.lru_cache(maxsize=1)
def _default_body() -> np.ndarray:
    v = body_vertices(BodyParams())
    v.setflags(write=False)
    return v


def template() -> tuple:
    """The body-only template mesh (the SCAPE template): the default body in its A-pose rest.

    Returns
    -------
    vertices : (13380, 3) float64, meters, world frame, standing on z = 0
    faces : (26756, 3) int64, watertight, outward-facing
    """
    return _default_body()[: assets.N_BODY_VERTICES].copy(), assets.base_mesh().body_faces.copy()


_DOMAINS = {"train": 0x5CA9E1, "heldout": 0x4E1D0}


def sample_adult(rng: np.random.Generator, kind: str = "train") -> BodyParams:
    """Random adult body parameters.

    Parameters
    ----------
    rng : np.random.Generator
    kind : {'train', 'heldout'}
        Seed domain: the draw comes from a child generator seeded by ``(domain(kind), rng)``,
        so the same ``rng`` state gives different bodies for 'train' and 'heldout'.

    Returns
    -------
    BodyParams
        Sex male or female (gender within 0.15 of 0 or 1), age 0.4-1 (~20-90 y), muscle 0.2-0.8,
        weight 0.15-0.85, height 0.3-0.7, proportions 0.3-1, race from a Dirichlet(1, 1, 1), and
        the local modifiers of :data:`ADULT_LOCAL_MODIFIERS` (normal, clipped to +/-0.7).
    """
    if kind not in _DOMAINS:
        raise ValueError(f"kind must be 'train' or 'heldout'; got {kind!r}")
    g = np.random.default_rng([_DOMAINS[kind], *rng.integers(0, 2**32, size=4).tolist()])
    male = bool(g.integers(0, 2))
    gender = 1.0 - g.uniform(0, 0.15) if male else g.uniform(0, 0.15)
    local = {}
    for name, sd in ADULT_LOCAL_MODIFIERS.items():
        local[name] = float(np.clip(g.normal(0, sd), -_LOCAL_CLIP, _LOCAL_CLIP))
    return body_params(
        local=local, gender=float(gender), age=float(g.uniform(0.4, 1.0)),
        muscle=float(g.uniform(0.2, 0.8)), weight=float(g.uniform(0.15, 0.85)),
        height=float(g.uniform(0.3, 0.7)), proportions=float(g.uniform(0.3, 1.0)),
        race=tuple(g.dirichlet([1.0, 1.0, 1.0]).tolist()),
        cupsize=float(g.uniform(0.2, 0.8)) if not male else 0.5,
        firmness=float(g.uniform(0.3, 0.8)) if not male else 0.5)


def with_params(p: BodyParams, **changes) -> BodyParams:
    """A copy of ``p`` with some fields changed (``local`` may be a dict)."""
    if isinstance(changes.get("local"), dict):
        changes["local"] = tuple(sorted(changes["local"].items()))
    return replace(p, **changes)
