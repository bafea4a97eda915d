"""The synthetic studio: a simple textured room, a light, and the subject's clothing colours.

Everything here is plain data made from an ``np.random.Generator`` (deterministic with the seed);
:mod:`scapecap.synth.render` draws it. Colours are RGB in [0, 1]; the world frame is DESIGN.md's
(+Z up, floor z = 0, meters).
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass

import cv2
import numpy as np

#: Half the side of the square room (walls at x, y = +/- this), meters.
ROOM_HALF_M = 4.5
#: Wall height, meters.
ROOM_HEIGHT_M = 3.2
#: Texels of the floor texture along each side.
FLOOR_TEXELS = 2048
#: Texels of the floor shadow map along each side (covers the whole floor).
SHADOW_TEXELS = 512
#: Fraction by which the cast shadow darkens the floor at its core (DESIGN: 30-50 %).
SHADOW_STRENGTH = 0.4

#: Clothing region of each body part (part names of :mod:`scapecap.synth.subject`).
PART_REGION = {
    "pelvis": "trousers",
    "torso": "shirt",
    "head": "skin",
    "l_upper_arm": "shirt",
    "r_upper_arm": "shirt",
    "l_lower_arm": "sleeve",
    "r_lower_arm": "sleeve",
    "l_hand": "skin",
    "r_hand": "skin",
    "l_upper_leg": "trousers",
    "r_upper_leg": "trousers",
    "l_lower_leg": "trousers",
    "r_lower_leg": "trousers",
    "l_foot": "shoes",
    "r_foot": "shoes",
}

_SKIN_TONES = np.array([[0.93, 0.76, 0.64], [0.85, 0.64, 0.50], [0.72, 0.52, 0.38], [0.55, 0.38, 0.26], [0.40, 0.27, 0.19]])


@dataclass(frozen=True)
class Light:
    """A directional key light plus ambient and a weak opposite fill.

    direction : (3,) unit vector, world frame, pointing from the scene towards the light (z > 0).
    """

    direction: np.ndarray
    ambient: float = 0.35
    diffuse: float = 0.65
    fill: float = 0.15


@dataclass(frozen=True)
class Room:
    """Textures of the room (RGB uint8, (N, N, 3)); floor spans [-ROOM_HALF_M, ROOM_HALF_M]^2."""

    floor: np.ndarray
    walls: tuple  # four (H, W, 3) uint8 textures: walls at -y, +x, +y, -x
    ceiling_rgb: tuple


def _smooth_noise(rng: np.random.Generator, size: int, octaves=(4, 16, 64), amps=(1.0, 0.5, 0.25)) -> np.ndarray:
    """Multi-octave value noise, (size, size) float32 with zero mean and unit-ish amplitude."""
    out = np.zeros((size, size), np.float32)
    for n, a in zip(octaves, amps):
        small = rng.normal(size=(n + 1, n + 1)).astype(np.float32)
        out += a * cv2.resize(small, (size, size), interpolation=cv2.INTER_CUBIC)
    return out / sum(amps)


def make_room(rng: np.random.Generator, floor_texels: int = FLOOR_TEXELS, wall_texels: int = 512) -> Room:
    """A room with a tiled floor (tiles 0.6 m, grout, per-tile tint, noise) and noisy pastel walls."""
    n = floor_texels
    m_per_texel = 2 * ROOM_HALF_M / n
    hue = rng.uniform(0.05, 0.12)
    base = np.array(colorsys.hsv_to_rgb(hue, rng.uniform(0.15, 0.35), rng.uniform(0.55, 0.7)), np.float32)
    tile_m = 0.6
    coords = (np.arange(n) + 0.5) * m_per_texel
    ti = np.floor(coords / tile_m).astype(int)
    n_tiles = ti.max() + 1
    tint = 1 + 0.07 * rng.normal(size=(n_tiles, n_tiles)).astype(np.float32)
    floor = base[None, None, :] * tint[ti[:, None], ti[None, :]][..., None]
    floor = floor * (1 + 0.06 * _smooth_noise(rng, n, (8, 32), (1.0, 0.5)))[..., None]
    frac = np.abs(coords / tile_m - np.round(coords / tile_m)) * tile_m  # distance to nearest grout line
    grout = (frac < 0.008)
    grout_mask = grout[:, None] | grout[None, :]
    floor[grout_mask] = base * 0.45
    floor = np.clip(floor * 255, 0, 255).astype(np.uint8)
    walls = []
    for _ in range(4):
        whue = rng.uniform(0, 1)
        wc = np.array(colorsys.hsv_to_rgb(whue, rng.uniform(0.08, 0.25), rng.uniform(0.6, 0.8)), np.float32)
        tex = wc[None, None, :] * (1 + 0.08 * _smooth_noise(rng, wall_texels, (3, 12), (1.0, 0.4)))[..., None]
        walls.append(np.clip(tex * 255, 0, 255).astype(np.uint8))
    return Room(floor, tuple(walls), (0.8, 0.8, 0.8))


def make_light(rng: np.random.Generator) -> Light:
    """A key light 50-65 degrees above the horizon at a random azimuth."""
    el = math.radians(rng.uniform(50, 65))
    az = rng.uniform(0, 2 * math.pi)
    d = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    return Light(d)


def clothing_colours(rng: np.random.Generator) -> dict:
    """RGB colours in [0, 1] of the regions skin, shirt, sleeve, trousers, shoes (random hues)."""
    skin = _SKIN_TONES[rng.integers(len(_SKIN_TONES))] * rng.uniform(0.95, 1.05, 3)
    shirt = np.array(colorsys.hsv_to_rgb(rng.uniform(0, 1), rng.uniform(0.45, 0.85), rng.uniform(0.45, 0.85)))
    trousers = np.array(colorsys.hsv_to_rgb(rng.uniform(0, 1), rng.uniform(0.2, 0.6), rng.uniform(0.15, 0.4)))
    shoes = np.array(colorsys.hsv_to_rgb(rng.uniform(0, 1), rng.uniform(0.0, 0.3), rng.uniform(0.08, 0.2)))
    long_sleeves = rng.uniform() < 0.5
    return {
        "skin": np.clip(skin, 0, 1),
        "shirt": shirt,
        "sleeve": shirt if long_sleeves else np.clip(skin, 0, 1),
        "trousers": trousers,
        "shoes": shoes,
    }


def vertex_colours(part_of_vertex: np.ndarray, part_names, colours: dict) -> np.ndarray:
    """(V,) part index -> (V, 3) float32 RGB from the clothing region of each part."""
    table = np.array([colours[PART_REGION.get(p, "shirt")] for p in part_names], np.float32)
    return table[np.asarray(part_of_vertex)]
