"""Exporters: PLY/OBJ/GLB round trips through trimesh and a GLB parser; BVH re-parsed and
re-composed; CSV through the csv module."""

import csv
import io
import struct

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from scapecap.io.exporters import (Z_UP_TO_Y_UP, bvh_text, csv_text, euler_zxy_deg, glb_sequence_bytes, obj_bytes,
                                   parse_glb, ply_bytes, rotation_zxy_deg)


@pytest.fixture()
def mesh():
    m = trimesh.creation.icosphere(subdivisions=2)
    return np.asarray(m.vertices), np.asarray(m.faces)


def test_ply_round_trip(mesh):
    v, f = mesh
    data = ply_bytes(v, f)
    assert data.startswith(b"ply\nformat binary_little_endian 1.0\n")
    m = trimesh.load(io.BytesIO(data), file_type="ply", process=False)
    np.testing.assert_allclose(m.vertices, v, atol=1e-6)
    np.testing.assert_array_equal(m.faces, f)
    rgb = np.random.default_rng(0).integers(0, 256, (len(v), 3)).astype(np.uint8)
    m = trimesh.load(io.BytesIO(ply_bytes(v, f, colors=rgb)), file_type="ply", process=False)
    np.testing.assert_array_equal(m.visual.vertex_colors[:, :3], rgb)
    m = trimesh.load(io.BytesIO(ply_bytes(v, f, colors=np.full((len(v), 3), 0.5))), file_type="ply", process=False)
    assert (m.visual.vertex_colors[:, :3] == 128).all()
    # exact size: header + V * 12 + F * 13 bytes
    header_end = data.index(b"end_header\n") + len(b"end_header\n")
    assert len(data) - header_end == len(v) * 12 + len(f) * 13


def test_obj_round_trip(mesh):
    v, f = mesh
    text = obj_bytes(v, f).decode()
    assert text.count("\nv ") == len(v) and text.count("\nf ") == len(f)
    m = trimesh.load(io.BytesIO(text.encode()), file_type="obj", process=False)
    np.testing.assert_allclose(m.vertices, v, atol=1e-6)
    np.testing.assert_array_equal(m.faces, f)


def test_mesh_bad_input(mesh):
    v, f = mesh
    with pytest.raises(ValueError, match=r"vertices must be \(V, 3\)"):
        ply_bytes(v[:, :2], f)
    with pytest.raises(ValueError, match="faces must be integer indices"):
        obj_bytes(v, f + len(v))
    with pytest.raises(ValueError, match="colors"):
        ply_bytes(v, f, colors=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="vertices_seq"):
        glb_sequence_bytes(v, f, 25)
    with pytest.raises(ValueError, match="fps"):
        glb_sequence_bytes(v[None], f, 0)


def _accessor_array(doc, binary, i):
    a = doc["accessors"][i]
    view = doc["bufferViews"][a["bufferView"]]
    ncomp = {"SCALAR": 1, "VEC3": 3}[a["type"]]
    dtype = {5126: "<f4", 5125: "<u4"}[a["componentType"]]
    arr = np.frombuffer(binary, dtype=dtype, count=a["count"] * ncomp, offset=view["byteOffset"] + a.get("byteOffset", 0))
    assert view["byteLength"] == a["count"] * ncomp * 4
    assert view["byteOffset"] % 4 == 0
    return arr.reshape(a["count"], ncomp) if ncomp > 1 else arr


def test_glb_sequence_structure_and_reload(mesh):
    v, f = mesh
    T = 4
    rng = np.random.default_rng(1)
    seq = np.stack([v + [0.1 * k, 0.0, 0.05 * k] + rng.normal(0, 0.01, v.shape) for k in range(T)])
    data = glb_sequence_bytes(seq, f, fps=25)
    assert data[:4] == b"glTF" and struct.unpack_from("<I", data, 8)[0] == len(data) and len(data) % 4 == 0
    doc, binary = parse_glb(data)
    assert doc["asset"]["version"] == "2.0"
    assert len(binary) == doc["buffers"][0]["byteLength"]
    prim = doc["meshes"][0]["primitives"][0]
    assert len(prim["targets"]) == T and len(doc["meshes"][0]["weights"]) == T
    assert doc["meshes"][0]["extras"]["targetNames"][1] == "frame000001"
    base = _accessor_array(doc, binary, prim["attributes"]["POSITION"])
    C = Z_UP_TO_Y_UP
    np.testing.assert_allclose(base, seq[0] @ C.T, atol=1e-6)
    # glTF is Y-up: the world's z became y
    np.testing.assert_allclose(base[:, 1], seq[0][:, 2], atol=1e-6)
    idx = _accessor_array(doc, binary, prim["indices"]).reshape(-1, 3)
    np.testing.assert_array_equal(idx, f)
    for k, tgt in enumerate(prim["targets"]):
        d = _accessor_array(doc, binary, tgt["POSITION"])
        acc = doc["accessors"][tgt["POSITION"]]
        np.testing.assert_allclose(acc["min"], d.min(0), atol=1e-7)
        np.testing.assert_allclose(base + d, seq[k] @ C.T, atol=1e-5)
    anim = doc["animations"][0]
    assert anim["channels"][0]["target"] == {"node": 0, "path": "weights"}
    sampler = anim["samplers"][0]
    assert sampler["interpolation"] == "STEP"
    times = _accessor_array(doc, binary, sampler["input"])
    np.testing.assert_allclose(times, np.arange(T) / 25.0, atol=1e-7)
    weights = _accessor_array(doc, binary, sampler["output"])
    assert weights.size == T * T
    np.testing.assert_array_equal(weights.reshape(T, T), np.eye(T))
    for a in doc["accessors"]:
        assert a["bufferView"] < len(doc["bufferViews"])
    # trimesh reads the base mesh
    scene = trimesh.load(io.BytesIO(data), file_type="glb", process=False)
    geom = list(scene.geometry.values())[0] if hasattr(scene, "geometry") else scene
    assert len(geom.vertices) == len(v) and len(geom.faces) == len(f)


def test_euler_zxy_round_trip():
    R = Rotation.random(200, random_state=3).as_matrix()
    ang = euler_zxy_deg(R)
    np.testing.assert_allclose(rotation_zxy_deg(ang), R, atol=1e-9)
    # the same convention as scipy's intrinsic 'ZXY' (R = Rz Rx Ry)
    np.testing.assert_allclose(ang, Rotation.from_matrix(R).as_euler("ZXY", degrees=True), atol=1e-6)
    # gimbal lock
    lock = rotation_zxy_deg(np.array([[30.0, 90.0, 0.0], [-10.0, -90.0, 0.0]]))
    np.testing.assert_allclose(rotation_zxy_deg(euler_zxy_deg(lock)), lock, atol=1e-9)


def parse_bvh(text):
    """A small independent BVH reader: joints (name, parent, offset, channels) and motion rows."""
    tokens = text.split()
    i = 0
    joints, stack = [], []
    assert tokens[0] == "HIERARCHY"
    i = 1
    while tokens[i] != "MOTION":
        tok = tokens[i]
        if tok in ("ROOT", "JOINT"):
            joints.append({"name": tokens[i + 1], "parent": stack[-1] if stack else -1, "end": False})
            i += 2
        elif tok == "End":
            joints.append({"name": None, "parent": stack[-1], "end": True})
            i += 2
        elif tok == "{":
            stack.append(len(joints) - 1)
            i += 1
        elif tok == "}":
            stack.pop()
            i += 1
        elif tok == "OFFSET":
            joints[stack[-1]]["offset"] = np.array([float(t) for t in tokens[i + 1:i + 4]])
            i += 4
        elif tok == "CHANNELS":
            n = int(tokens[i + 1])
            joints[stack[-1]]["channels"] = tokens[i + 2:i + 2 + n]
            i += 2 + n
        else:
            raise AssertionError(tok)
    assert tokens[i + 1] == "Frames:" and tokens[i + 3:i + 5] == ["Frame", "Time:"]
    frames, dt = int(tokens[i + 2]), float(tokens[i + 5])
    vals = np.array([float(t) for t in tokens[i + 6:]]).reshape(frames, -1)
    return joints, dt, vals


def _axis_rot(axis, deg):
    return Rotation.from_euler(axis, deg, degrees=True).as_matrix()


def _angles(row, j):
    """(z, x, y) of joint j in a motion row: the root's after its 3 positions, then 3 per joint."""
    return row[3:6] if j == 0 else row[6 + 3 * (j - 1):9 + 3 * (j - 1)]


def test_bvh_reparse_recompose_and_upright():
    # a little walker in the world frame (Z up): pelvis -> spine -> head, pelvis -> l_hip -> l_knee
    names = ["pelvis", "spine", "head", "l_hip", "l_knee"]
    parents = [-1, 0, 1, 0, 3]
    offsets = np.array([[0, 0, 0], [0, 0, 0.3], [0, 0, 0.5], [0.1, 0, -0.05], [0, 0, -0.45]], float)
    T = 5
    rng = np.random.default_rng(4)
    # a mostly upright walker: small random rotations
    small = Rotation.from_rotvec(rng.normal(0, 0.3, (T * 5, 3))).as_matrix().reshape(T, 5, 3, 3)
    root_pos = np.stack([np.array([0.1 * t, 0.0, 0.95]) for t in range(T)])
    text = bvh_text(names, parents, offsets, small, root_pos, fps=30)
    joints, dt, vals = parse_bvh(text)
    assert abs(dt - 1 / 30) < 1e-7 and vals.shape == (T, 6 + 3 * 4)
    real = [j for j in joints if not j["end"]]
    assert [j["name"] for j in real] == names  # depth-first order equals the input order here
    assert real[0]["channels"] == ["Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"]
    assert all(j["channels"] == ["Zrotation", "Xrotation", "Yrotation"] for j in real[1:])
    C = Z_UP_TO_Y_UP
    for j, jt in enumerate(real):
        np.testing.assert_allclose(jt["offset"], C @ offsets[j], atol=1e-6)
    # re-compose each local rotation from the parsed channels (Z, then X, then Y)
    for t in range(T):
        np.testing.assert_allclose(vals[t, :3], C @ root_pos[t], atol=1e-6)
        for j in range(5):
            z, x, y = _angles(vals[t], j)
            R = _axis_rot("z", z) @ _axis_rot("x", x) @ _axis_rot("y", y)
            np.testing.assert_allclose(C.T @ R @ C, small[t, j], atol=1e-5)
    # forward kinematics in the file frame: the head is above the pelvis along +Y (BVH up)
    for t in range(T):
        G = [None] * 5
        P = [None] * 5
        for j in range(5):
            z, x, y = _angles(vals[t], j)
            R = _axis_rot("z", z) @ _axis_rot("x", x) @ _axis_rot("y", y)
            p = parents[j]
            if p < 0:
                G[j], P[j] = R, vals[t, :3]
            else:
                G[j], P[j] = G[p] @ R, P[p] + G[p] @ real[j]["offset"]
        # the same joints by world-frame kinematics, converted to the file frame
        Gw, Pw = [None] * 5, [None] * 5
        for j in range(5):
            p = parents[j]
            if p < 0:
                Gw[j], Pw[j] = small[t, j], root_pos[t]
            else:
                Gw[j], Pw[j] = Gw[p] @ small[t, j], Pw[p] + Gw[p] @ offsets[j]
        for j in range(5):
            np.testing.assert_allclose(P[j], C @ Pw[j], atol=1e-5)
        assert P[0][1] == pytest.approx(0.95, abs=1e-6)  # world height becomes BVH Y


def test_bvh_world_yaw_is_bvh_y_rotation():
    # turning in place about the world's up axis (Z) is a rotation about BVH's up axis (Y)
    R = _axis_rot("z", 90.0)[None, None]
    text = bvh_text(["pelvis"], [-1], np.zeros((1, 3)), R, np.array([[1.0, 2.0, 0.9]]), fps=25)
    _, _, vals = parse_bvh(text)
    np.testing.assert_allclose(vals[0], [1.0, 0.9, -2.0, 0.0, 0.0, 90.0], atol=1e-6)


def test_bvh_bad_input():
    with pytest.raises(ValueError, match="offsets"):
        bvh_text(["a"], [-1], np.zeros((2, 3)), np.tile(np.eye(3), (1, 1, 1, 1)), np.zeros((1, 3)), 30)
    with pytest.raises(ValueError, match="parents"):
        bvh_text(["a", "b"], [1, -1], np.zeros((2, 3)), np.tile(np.eye(3), (1, 2, 1, 1)), np.zeros((1, 3)), 30)
    with pytest.raises(ValueError, match="whitespace"):
        bvh_text(["a b"], [-1], np.zeros((1, 3)), np.tile(np.eye(3), (1, 1, 1, 1)), np.zeros((1, 3)), 30)


def test_csv_text():
    rows = [{"frame": "000000", "height_m": 1.7512, "arm_span_m": np.float64(1.69)}, {"frame": "000001", "note": "a, b"}]
    text = csv_text(rows)
    back = list(csv.DictReader(io.StringIO(text)))
    assert list(back[0]) == ["frame", "height_m", "arm_span_m", "note"]
    assert float(back[0]["height_m"]) == 1.7512 and float(back[0]["arm_span_m"]) == 1.69
    assert back[1]["note"] == "a, b" and back[1]["height_m"] == ""
    assert csv_text([]) == ""
    with pytest.raises(ValueError, match="dicts"):
        csv_text([1])
