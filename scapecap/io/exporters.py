"""Pure exporters: arrays in, ``bytes`` or ``str`` out. Files are written by the CLI only
(``scapecap export``, with :func:`scapecap.io.files.atomic_write_bytes`).

Axis conventions of the foreign formats (DESIGN.md: the world is right-handed, +Z up, meters):

* PLY and OBJ keep the world frame as it is (Z up, meters), like the per-frame ``.ply`` of
  ``scapecap fit``. Blender's OBJ importer assumes Y up by default; import with "Up: Z".
* glTF/GLB and BVH are Y-up formats. Points are converted with the proper rotation
  ``C = [[1, 0, 0], [0, 0, 1], [0, -1, 0]]``: ``(x, y, z)_file = (x_w, z_w, -y_w)``, i.e. world
  up (+Z) becomes the file's +Y and the world's -Y (the body's front in the MakeHuman frame)
  becomes the file's +Z (glTF's "front"). A rotation ``R`` (world axes) becomes ``C R C^T``.
  Blender's glTF importer and its BVH importer (defaults: up Y, forward -Z) apply the inverse,
  so the motion arrives in Blender exactly in world coordinates, the right way up; three.js is
  Y-up natively.
"""

from __future__ import annotations

import csv
import io
import json
import struct

import numpy as np

from scapecap.geometry.mesh import check_mesh

#: world (Z up) -> Y-up file axes: (x, y, z) -> (x, z, -y).
Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def _colors_u8(colors, n):
    c = np.asarray(colors)
    if c.ndim != 2 or c.shape[0] != n or c.shape[1] not in (3, 4):
        raise ValueError(f"colors must be (V, 3) or (V, 4) with V = {n}; got {c.shape}")
    if np.issubdtype(c.dtype, np.floating):
        c = np.clip(np.round(c * 255.0), 0, 255)
    return c.astype(np.uint8)


# ----------------------------------------------------------------------------- PLY / OBJ
def ply_bytes(vertices, faces, colors=None, comment: str = "scapecap: meters, world frame, +Z up",
              compact_indices: bool = False) -> bytes:
    """Binary little-endian PLY of a triangle mesh.

    Parameters
    ----------
    vertices : (V, 3) float, meters, world frame (written as float32 x, y, z)
    faces : (F, 3) int, vertex indices (written as a uchar-counted int list)
    colors : (V, 3) or (V, 4), optional
        uint8 RGB(A), or float in [0, 1] (scaled to 0..255).
    comment : str
        The header's comment line.
    compact_indices : bool
        Store indices as ushort when V <= 65535 (smaller files; trimesh, Open3D, MeshLab and
        Blender read both).

    Returns
    -------
    bytes
    """
    v, f = check_mesh(vertices, faces)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    names = ["red", "green", "blue", "alpha"]
    c = None
    if colors is not None:
        c = _colors_u8(colors, len(v))
        fields += [(names[i], "u1") for i in range(c.shape[1])]
    vert = np.empty(len(v), dtype=fields)
    vert["x"], vert["y"], vert["z"] = v[:, 0], v[:, 1], v[:, 2]
    if c is not None:
        for i in range(c.shape[1]):
            vert[names[i]] = c[:, i]
    idx_type, idx_dtype = ("ushort", "<u2") if compact_indices and len(v) <= 65535 else ("int", "<i4")
    face = np.empty(len(f), dtype=[("n", "u1"), ("i", idx_dtype, (3,))])
    face["n"] = 3
    face["i"] = f
    header = ["ply", "format binary_little_endian 1.0", f"comment {comment}",
              f"element vertex {len(v)}", "property float x", "property float y", "property float z"]
    if c is not None:
        header += [f"property uchar {names[i]}" for i in range(c.shape[1])]
    header += [f"element face {len(f)}", f"property list uchar {idx_type} vertex_indices", "end_header"]
    return ("\n".join(header) + "\n").encode("ascii") + vert.tobytes() + face.tobytes()


def obj_bytes(vertices, faces) -> bytes:
    """Wavefront OBJ text (``v x y z`` in meters, world frame; ``f a b c`` 1-based), as UTF-8 bytes."""
    v, f = check_mesh(vertices, faces)
    out = io.StringIO()
    out.write("# scapecap: meters, world frame, +Z up\n")
    np.savetxt(out, v, fmt="v %.6f %.6f %.6f")
    np.savetxt(out, f + 1, fmt="f %d %d %d")
    return out.getvalue().encode("utf-8")


# ----------------------------------------------------------------------------- GLB
_FLOAT, _UINT = 5126, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963


class _Bin:
    """The GLB binary chunk: appends 4-byte aligned buffer views."""

    def __init__(self):
        self.parts, self.size, self.views = [], 0, []

    def add(self, data: bytes, target=None) -> int:
        pad = (-self.size) % 4
        if pad:
            self.parts.append(b"\0" * pad)
            self.size += pad
        view = {"buffer": 0, "byteOffset": self.size, "byteLength": len(data)}
        if target is not None:
            view["target"] = target
        self.views.append(view)
        self.parts.append(data)
        self.size += len(data)
        return len(self.views) - 1

    def bytes(self) -> bytes:
        b = b"".join(self.parts)
        return b + b"\0" * ((-len(b)) % 4)


def glb_sequence_bytes(vertices_seq, faces, fps: float) -> bytes:
    """One binary glTF 2.0 (GLB) holding a mesh sequence as morph targets.

    The base mesh is frame 0; frame ``k`` is morph target ``k`` (POSITION deltas against frame
    0; target 0 is all zeros) and an animation of the node's morph weights with STEP
    interpolation shows target ``k`` alone at time ``k / fps``. Blender imports it as a mesh
    with shape keys and an action; three.js plays it with an AnimationMixer. Points are
    converted to glTF's Y-up frame (module docstring).

    Parameters
    ----------
    vertices_seq : (T, V, 3) float, meters, world frame
    faces : (F, 3) int
    fps : float, frames per second (> 0)

    Returns
    -------
    bytes
    """
    seq = np.asarray(vertices_seq, dtype=np.float64)
    if seq.ndim != 3 or seq.shape[2] != 3 or seq.shape[0] < 1:
        raise ValueError(f"vertices_seq must be (T, V, 3) with T >= 1; got {seq.shape}")
    _, f = check_mesh(seq[0], faces)
    if not np.isfinite(seq).all():
        raise ValueError("vertices_seq must be finite; got NaN or inf")
    if not fps > 0:
        raise ValueError(f"fps must be > 0; got {fps}")
    T, V = seq.shape[:2]
    pts = (seq @ Z_UP_TO_Y_UP.T).astype(np.float32)  # (T, V, 3), glTF frame
    base = pts[0]
    b = _Bin()
    accessors = []

    def accessor(view, count, ctype, atype, lo=None, hi=None):
        a = {"bufferView": view, "componentType": ctype, "count": int(count), "type": atype}
        if lo is not None:
            a["min"], a["max"] = lo, hi
        accessors.append(a)
        return len(accessors) - 1

    pos = accessor(b.add(base.tobytes(), _ARRAY_BUFFER), V, _FLOAT, "VEC3", base.min(0).tolist(), base.max(0).tolist())
    idx = accessor(b.add(f.astype("<u4").tobytes(), _ELEMENT_ARRAY_BUFFER), f.size, _UINT, "SCALAR")
    targets = []
    for k in range(T):
        d = np.ascontiguousarray(pts[k] - base)
        targets.append({"POSITION": accessor(b.add(d.tobytes(), _ARRAY_BUFFER), V, _FLOAT, "VEC3",
                                             d.min(0).tolist(), d.max(0).tolist())})
    times = (np.arange(T) / float(fps)).astype(np.float32)
    t_acc = accessor(b.add(times.tobytes()), T, _FLOAT, "SCALAR", [float(times[0])], [float(times[-1])])
    weights = np.eye(T, dtype=np.float32)  # keyframe k: weight 1 on target k
    w_acc = accessor(b.add(weights.tobytes()), T * T, _FLOAT, "SCALAR")
    names = [f"frame{k:06d}" for k in range(T)]
    doc = {
        "asset": {"version": "2.0", "generator": "scapecap"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": "body"}],
        "meshes": [{"name": "body", "primitives": [{"attributes": {"POSITION": pos}, "indices": idx, "mode": 4,
                                                    "targets": targets}],
                    "weights": [1.0] + [0.0] * (T - 1), "extras": {"targetNames": names}}],
        "animations": [{"name": "sequence", "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}],
                        "samplers": [{"input": t_acc, "output": w_acc, "interpolation": "STEP"}]}],
        "buffers": [{"byteLength": 0}],
        "bufferViews": b.views,
        "accessors": accessors,
    }
    binary = b.bytes()
    doc["buffers"][0]["byteLength"] = len(binary)
    js = json.dumps(doc, separators=(",", ":")).encode("utf-8")
    js += b" " * ((-len(js)) % 4)
    total = 12 + 8 + len(js) + 8 + len(binary)
    return (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(js), b"JSON") + js
            + struct.pack("<I4s", len(binary), b"BIN\0") + binary)


def parse_glb(data: bytes) -> tuple[dict, bytes]:
    """(JSON document, binary chunk) of a GLB; ValueError when it is not a GLB 2.0."""
    if len(data) < 20:
        raise ValueError(f"GLB must be at least 20 bytes; got {len(data)}")
    magic, version, total = struct.unpack_from("<4sII", data, 0)
    if magic != b"glTF" or version != 2 or total != len(data):
        raise ValueError(f"not a GLB 2.0 (magic {magic!r}, version {version}, length {total} of {len(data)})")
    jlen, jtype = struct.unpack_from("<I4s", data, 12)
    if jtype != b"JSON":
        raise ValueError("GLB: first chunk is not JSON")
    doc = json.loads(data[20:20 + jlen].decode("utf-8"))
    off = 20 + jlen
    binary = b""
    if off < len(data):
        blen, btype = struct.unpack_from("<I4s", data, off)
        if btype != b"BIN\0":
            raise ValueError("GLB: second chunk is not BIN")
        binary = data[off + 8:off + 8 + blen]
    return doc, binary


# ----------------------------------------------------------------------------- BVH
def euler_zxy_deg(R) -> np.ndarray:
    """Euler angles (z, x, y) in degrees with ``R = Rz(z) @ Rx(x) @ Ry(y)`` (BVH channel order
    ``Zrotation Xrotation Yrotation``, applied in that order as listed).

    Parameters
    ----------
    R : (..., 3, 3) rotation matrices

    Returns
    -------
    (..., 3) float64: (z, x, y) degrees; x in [-90, 90]. At x = +-90 (gimbal lock) y is set to 0.
    """
    R = np.asarray(R, dtype=np.float64)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"R must be (..., 3, 3); got {R.shape}")
    # R = Rz Rx Ry: R[2,1] = sin x, R[0,1] = -sin z cos x, R[1,1] = cos z cos x,
    # R[2,0] = -cos x sin y, R[2,2] = cos x cos y
    sx = np.clip(R[..., 2, 1], -1.0, 1.0)
    x = np.arcsin(sx)
    cx = np.sqrt(R[..., 0, 1] ** 2 + R[..., 1, 1] ** 2)
    lock = cx < 1e-9
    z = np.where(lock, np.arctan2(R[..., 1, 0], R[..., 0, 0]), np.arctan2(-R[..., 0, 1], R[..., 1, 1]))
    y = np.where(lock, 0.0, np.arctan2(-R[..., 2, 0], R[..., 2, 2]))
    return np.degrees(np.stack([z, x, y], axis=-1))


def rotation_zxy_deg(angles) -> np.ndarray:
    """Inverse of :func:`euler_zxy_deg`: (..., 3) (z, x, y) degrees -> (..., 3, 3) ``Rz @ Rx @ Ry``."""
    a = np.radians(np.asarray(angles, dtype=np.float64))
    z, x, y = a[..., 0], a[..., 1], a[..., 2]
    o, l = np.zeros_like(z), np.ones_like(z)

    def m(rows):
        return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)

    Rz = m([[np.cos(z), -np.sin(z), o], [np.sin(z), np.cos(z), o], [o, o, l]])
    Rx = m([[l, o, o], [o, np.cos(x), -np.sin(x)], [o, np.sin(x), np.cos(x)]])
    Ry = m([[np.cos(y), o, np.sin(y)], [o, l, o], [-np.sin(y), o, np.cos(y)]])
    return Rz @ Rx @ Ry


def bvh_text(joint_names, parents, offsets, rotations, root_positions, fps: float) -> str:
    """BVH motion of a skeleton.

    Kinematics (world frame, Z up, meters): joint ``j`` has the rest offset ``offsets[j]`` from
    its parent, in the parent's local axes (at rest, the world axes); its global rotation is
    ``G_j = G_parent @ rotations[t, j]`` and its position ``p_j = p_parent + G_parent @ offsets[j]``;
    the root (``parents[j] < 0``, exactly one, index 0) sits at ``root_positions[t]`` with
    ``G_root = rotations[t, 0]``. In the file everything is converted to BVH's Y up
    (module docstring): offsets and positions by ``C``, rotations by ``C R C^T``; the local
    rotations are written as ``Zrotation Xrotation Yrotation`` Euler angles in degrees
    (``R = Rz @ Rx @ Ry``, :func:`euler_zxy_deg`). Lengths stay in meters (Blender's importer:
    scale 1). A joint without children gets an ``End Site`` with a zero offset.

    Parameters
    ----------
    joint_names : list of J str (no whitespace)
    parents : (J,) int, parent index, -1 for the root; parents come before children
    offsets : (J, 3) float, meters
    rotations : (T, J, 3, 3) float, local rotation matrices
    root_positions : (T, 3) float, meters, world frame
    fps : float (> 0)

    Returns
    -------
    str
    """
    names = [str(n) for n in joint_names]
    J = len(names)
    par = np.asarray(parents, dtype=np.int64).reshape(-1)
    off = np.asarray(offsets, dtype=np.float64)
    rot = np.asarray(rotations, dtype=np.float64)
    root = np.asarray(root_positions, dtype=np.float64)
    if par.shape != (J,):
        raise ValueError(f"parents must be ({J},); got {par.shape}")
    if off.shape != (J, 3):
        raise ValueError(f"offsets must be ({J}, 3); got {off.shape}")
    if rot.ndim != 4 or rot.shape[1:] != (J, 3, 3):
        raise ValueError(f"rotations must be (T, {J}, 3, 3); got {rot.shape}")
    T = rot.shape[0]
    if root.shape != (T, 3):
        raise ValueError(f"root_positions must be ({T}, 3); got {root.shape}")
    if not fps > 0:
        raise ValueError(f"fps must be > 0; got {fps}")
    if J == 0 or par[0] >= 0 or (par[1:] < 0).any() or any(par[j] >= j for j in range(1, J)):
        raise ValueError("parents must have the root first (-1) and every parent before its children")
    if any(not n or any(ch.isspace() for ch in n) for n in names):
        raise ValueError(f"joint_names must be non-empty and without whitespace; got {names}")
    C = Z_UP_TO_Y_UP
    off_f = off @ C.T
    root_f = root @ C.T
    rot_f = np.einsum("ab,tjbc,dc->tjad", C, rot, C)  # C R C^T
    eul = euler_zxy_deg(rot_f)  # (T, J, 3)
    children = [[k for k in range(J) if par[k] == j] for j in range(J)]
    lines = ["HIERARCHY"]

    def num(x):
        return f"{x:.6f}"

    def write(j, depth):
        ind = "  " * depth
        head = "ROOT" if depth == 0 else "JOINT"
        lines.append(f"{ind}{head} {names[j]}")
        lines.append(f"{ind}{{")
        lines.append(f"{ind}  OFFSET {' '.join(num(v) for v in off_f[j])}")
        if depth == 0:
            lines.append(f"{ind}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
        else:
            lines.append(f"{ind}  CHANNELS 3 Zrotation Xrotation Yrotation")
        for k in children[j]:
            write(k, depth + 1)
        if not children[j]:
            lines.append(f"{ind}  End Site")
            lines.append(f"{ind}  {{")
            lines.append(f"{ind}    OFFSET 0.000000 0.000000 0.000000")
            lines.append(f"{ind}  }}")
        lines.append(f"{ind}}}")

    order = []

    def walk(j):
        order.append(j)
        for k in children[j]:
            walk(k)

    write(0, 0)
    walk(0)
    lines += ["MOTION", f"Frames: {T}", f"Frame Time: {1.0 / fps:.8f}"]
    for t in range(T):
        vals = list(root_f[t]) + [v for j in order for v in eul[t, j]]
        lines.append(" ".join(num(v) for v in vals))
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- CSV
def csv_text(rows) -> str:
    """CSV of a list of flat dicts: one header row (the keys, in order of first appearance),
    one line per dict; missing keys are empty cells; no rows give "". Written with the csv module."""
    rows = list(rows)
    if not rows:
        return ""
    fields = []
    for r in rows:
        if not isinstance(r, dict):
            raise ValueError(f"rows must be dicts; got {type(r).__name__}")
        for k in r:
            if k not in fields:
                fields.append(k)
    out = io.StringIO()
    w = csv.DictWriter(out, fieldnames=fields, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: _cell(v) for k, v in r.items()})
    return out.getvalue()


def _cell(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, float):
        return repr(v)
    return v
