"""Calibration files: scapecap ``calibration.yaml`` (or the same as ``calibration.json``),
Anipose/FreeMoCap/Pose2Sim ``calibration.toml``, EasyMocap ``intri.yml`` + ``extri.yml`` (also
one OpenCV FileStorage ``.yml`` holding both, under any name, and the same as FileStorage XML).

All readers return cameras in the file's listed order (never sorted by name) and raise
:class:`~scapecap.errors.InputError` naming the file and the field for malformed input.
Units inside the package are meters; a file in centimetres or millimetres is detected (from how far
the camera centres lie from the origin) or named (``units`` in YAML/JSON, ``units=`` for TOML).
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import cv2
import numpy as np

from scapecap.errors import InputError
from scapecap.geometry.camera import Camera
from scapecap.io.files import (atomic_write_bytes, atomic_write_text, read_json, read_text, read_yaml, write_json,
                               write_yaml)

FORMAT_VERSION = 1
#: Metres per file unit, by the names a file or ``--units`` may give.
UNIT_SCALES = {"m": 1.0, "cm": 0.01, "mm": 0.001}
#: A median camera centre further than this from the world origin, in file units, means
#: centimetres (as CMU Panoptic writes); further than :data:`MM_DETECT_M`, millimetres.
#: (Cameras that frame a whole body stand 1.5-10 m away: 150-1000 cm, 1500-10000 mm.)
CM_DETECT_M = 50.0
MM_DETECT_M = 1000.0
CALIBRATION_NAMES = ("calibration.yaml", "calibration.yml", "calibration.json", "calibration.toml", "intri.yml",
                     "calibration.xml", "intri.xml")


def _camera(path, where, **fields) -> Camera:
    try:
        return Camera(**fields)
    except (ValueError, TypeError) as e:
        raise InputError(f"{path}: {where}: {e}") from None


def _field(path, where, entry, key):
    if not isinstance(entry, dict) or key not in entry:
        raise InputError(f"{path}: {where}: missing key '{key}'")
    return entry[key]


def _check_names(path, cameras):
    seen = set()
    for cam in cameras:
        if cam.name in seen:
            raise InputError(f"{path}: duplicate camera name '{cam.name}'")
        seen.add(cam.name)
    if not cameras:
        raise InputError(f"{path}: no cameras")


# ---------------------------------------------------------------------------- scapecap yaml
def _size(path, where, entry, key, name, size_lookup):
    """``entry[key]`` (a mapping of ``width``/``w`` and ``height``/``h`` is read as [w, h]), or
    when it is missing ``size_lookup(name)`` (the frames' size), if given."""
    if isinstance(entry, dict) and key not in entry and size_lookup is not None:
        return size_lookup(name)
    size = _field(path, where, entry, key)
    if isinstance(size, dict):
        w, h = _first(size, ("width", "w")), _first(size, ("height", "h"))
        if w[0] is None or h[0] is None:
            raise InputError(f"{path}: {where}: {key}: expected [width, height] or a mapping of width and height")
        size = [w[1], h[1]]
    return size


#: Other names of the scapecap format's camera fields, as other tools write them (first found wins).
FIELD_ALIASES = {
    "K": ("K", "camera_matrix", "intrinsics", "matrix", "intrinsic", "intrinsic_matrix", "cameraMatrix"),
    "dist": ("dist", "distortion", "distortions", "dist_coeffs", "distCoeffs", "distortion_coefficients", "D",
             "distCoef", "dist_coef"),
    "R": ("R", "rotation", "rvec", "rotation_matrix"),
    "t": ("t", "translation", "tvec", "T", "translation_vector"),
    "image_size": ("image_size", "size", "resolution", "img_size", "imgSize", "image_wh"),
}
#: Keys of a 3x4 projection matrix ``P = K [R | t]`` (read when K is missing).
PROJECTION_KEYS = ("P", "projection", "projection_matrix", "proj")
#: Keys of a world -> camera extrinsic matrix ``[R | t]`` (3x4, or 4x4 with the row 0 0 0 1).
WORLD_TO_CAMERA_KEYS = ("extrinsic", "extrinsics", "extrinsic_matrix", "RT", "Rt", "world_to_camera", "w2c",
                        "T_cw", "cam_from_world")
#: Keys of a camera -> world pose matrix (the inverse of the extrinsic matrix), 3x4 or 4x4.
CAMERA_TO_WORLD_KEYS = ("camera_to_world", "c2w", "T_wc", "world_from_cam", "pose")
#: Keys of the camera centre in the world (read with R when t is missing: ``t = -R @ C``).
CENTER_KEYS = ("center", "camera_center", "position", "C")


def _canonical(entry) -> dict:
    """A camera entry with aliased keys (:data:`FIELD_ALIASES`) under the format's names, and
    separate ``width`` and ``height`` joined into ``image_size``."""
    if not isinstance(entry, dict):
        return entry
    out = dict(entry)
    for key, names in FIELD_ALIASES.items():
        if key not in out:
            for n in names:
                if n in entry:
                    out[key] = entry[n]
                    break
    if "image_size" not in out and "width" in entry and "height" in entry:
        out["image_size"] = [entry["width"], entry["height"]]
    return out


def _first(entry, keys):
    """(key, value) of the first of ``keys`` in ``entry``; (None, None) if none is."""
    for k in keys:
        if k in entry:
            return k, entry[k]
    return None, None


def _matrix(path, where, key, value, shapes) -> np.ndarray:
    """``value`` as a float64 matrix of one of ``shapes`` (a flat list of the right length is
    read row by row); InputError naming the field otherwise."""
    a = _num(path, where, key, value)
    for shape in shapes:
        if a.shape == shape or a.size == int(np.prod(shape)) and a.ndim == 1:
            a = a.reshape(shape)
            if not np.all(np.isfinite(a)):
                raise InputError(f"{path}: {where}: {key}: contains NaN or infinite values")
            return a
    raise InputError(f"{path}: {where}: {key}: expected a {' or '.join('x'.join(map(str, s)) for s in shapes)} "
                     f"matrix; got shape {a.shape}")


def decompose_projection(P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K, R, t) of a finite camera's (3, 4) projection matrix ``P ~ K [R | t]`` (any scale or
    sign): K upper triangular with positive focal lengths and ``K[2, 2] = 1``, R a rotation
    (det +1), t in P's units. Raises ValueError for a singular left 3x3 block."""
    from scipy.linalg import rq

    P = np.asarray(P, dtype=np.float64)
    M = P[:, :3]
    d = np.linalg.det(M)
    if not np.isfinite(d) or abs(d) < 1e-12 * max(1.0, np.abs(M).max()) ** 3:
        raise ValueError("the projection matrix's left 3x3 block is singular")
    if d < 0:  # P and -P are the same camera; pick the sign that gives det(R) = +1
        P, M = -P, -M
    K, R = rq(M)
    D = np.diag(np.sign(np.diag(K)))  # make K's diagonal positive: K R = (K D)(D R)
    K, R = K @ D, D @ R
    t = np.linalg.solve(K, P[:, 3])
    return K / K[2, 2], R, t


def _intrinsics_dict(path, where, value):
    """K from a mapping of ``fx``, ``fy`` (or one ``f``/``focal``), ``cx``, ``cy`` and an
    optional ``skew``."""
    def get(*keys):
        k, v = _first(value, keys)
        if k is None:
            raise InputError(f"{path}: {where}: intrinsics: missing key '{keys[0]}'")
        return float(_num(path, where, f"intrinsics.{k}", v))

    fx = get("fx", "f", "focal", "focal_length")
    fy = get("fy", "f", "focal", "focal_length") if any(k in value for k in ("fy", "f", "focal", "focal_length")) else fx
    skew = float(_num(path, where, "intrinsics.skew", value.get("skew", value.get("s", 0.0))))
    return np.array([[fx, skew, get("cx")], [0.0, fy, get("cy")], [0.0, 0.0, 1.0]])


def _pose_fields(path, where, e) -> tuple:
    """(K, R, t) of a canonical camera entry (t in file units), from the format's ``K``, ``R``,
    ``t``, or else from the other ways tools write a camera: a 3x4 projection matrix
    (:data:`PROJECTION_KEYS`), a mapping of ``fx fy cx cy`` (as ``intrinsics`` or in the entry
    itself), a world -> camera ``[R | t]`` (:data:`WORLD_TO_CAMERA_KEYS`), a camera -> world
    pose (:data:`CAMERA_TO_WORLD_KEYS`), or R with the camera centre (:data:`CENTER_KEYS`)."""
    K = R = t = None
    if "K" in e and isinstance(e["K"], dict):
        K = _intrinsics_dict(path, where, e["K"])
    elif "K" in e:
        K = _num(path, where, "K", e["K"])
        if K.size == 9:  # also a flat list of 9, row by row
            K = K.reshape(3, 3)
    elif all(k in e for k in ("fx", "cx", "cy")):
        K = _intrinsics_dict(path, where, e)
    else:
        key, value = _first(e, PROJECTION_KEYS)
        if key is not None:
            try:
                K, R, t = decompose_projection(_matrix(path, where, key, value, [(3, 4)]))
            except ValueError as err:
                raise InputError(f"{path}: {where}: {key}: {err}") from None
    if R is None:
        key, value = _first(e, WORLD_TO_CAMERA_KEYS)
        inverse = False
        if key is None:
            key, value = _first(e, CAMERA_TO_WORLD_KEYS)
            inverse = key is not None
        if "R" not in e and key is not None:
            T = _matrix(path, where, key, value, [(3, 4), (4, 4)])
            R, t = T[:3, :3], T[:3, 3]
            if inverse:
                R, t = R.T, -R.T @ t
        else:
            R = _num(path, where, "R", _field(path, where, e, "R"))
            if R.size == 3 and np.all(np.isfinite(R)):  # also a Rodrigues vector (as OpenCV and Anipose write)
                R = cv2.Rodrigues(R.reshape(3, 1))[0]
    if t is None:
        key, value = _first(e, CENTER_KEYS)
        if "t" not in e and key is not None and R.shape == (3, 3):
            t = -R @ _num(path, where, key, value).reshape(-1)
        else:
            t = _num(path, where, "t", _field(path, where, e, "t"))
    if K is None:
        K = _field(path, where, e, "K")
    return K, R, t


def _pick_name(name, key, present) -> str:
    """A camera's name: its ``name`` field, unless the take (``present``: the camera names its
    folders use) has no camera of that name but one named as the camera's key in the file (a
    TOML section, a mapping's key), as Pose2Sim writes ``[cam_01]`` with ``name = "M11139"``."""
    name = str(name)
    if key is not None and present is not None and name not in present and str(key) in present:
        return str(key)
    return name


def _camera_entries(path, entries):
    """(where, key, entry) of each camera: a list of entries with ``name`` (key None), or a
    mapping key -> entry (in file order; the key is the name where the entry has none)."""
    if isinstance(entries, dict):
        return [(f"cameras.{k}", k, {"name": k, **v} if isinstance(v, dict) and "name" not in v else v)
                for k, v in entries.items()]
    if isinstance(entries, list):
        return [(f"cameras[{i}]", None, e) for i, e in enumerate(entries)]
    raise InputError(f"{path}: cameras: expected a list of cameras (or a mapping of names to cameras)")


def read_calibration_yaml(path, size_lookup=None, present=None) -> tuple[list[Camera], dict]:
    """Read a scapecap ``calibration.yaml`` (or the same document as ``calibration.json``).
    Returns (cameras, metadata).

    Leniencies for files written by other tools: ``format_version`` may be missing; ``cameras``
    may be a mapping of names to cameras, and the document may be the cameras alone (a list, or
    such a mapping); fields may have other common names (:data:`FIELD_ALIASES`, e.g.
    ``camera_matrix``, ``rvec``, ``tvec``, ``width`` + ``height``); beside the format's 3x3 ``K``
    and ``R``, a flat list of 9 numbers (row by row) is read as K, a mapping ``fx fy cx cy`` as K,
    and 3 numbers as R's Rodrigues vector; ``t`` may be a column; a camera may instead be given
    as a 3x4 projection matrix, a world -> camera or camera -> world matrix, or R and the camera
    centre (:func:`_pose_fields`); ``dist`` may be missing (none); ``units`` may be missing
    (centimetres or millimetres are detected as in the TOML reader); and ``image_size`` may be missing when
    ``size_lookup(name) -> (w, h)`` gives it (the take's frames). With ``present`` (the camera
    names of the take's folders), a mapping's key names a camera whose ``name`` the take lacks
    (:func:`_pick_name`).
    """
    path = Path(path)
    doc = read_json(path) if path.suffix.lower() == ".json" else read_yaml(path)
    if isinstance(doc, list) or isinstance(doc, dict) and "cameras" not in doc and doc and all(
            isinstance(v, dict) and any(k in v for k in ("K", *FIELD_ALIASES["K"], *PROJECTION_KEYS, "fx"))
            for v in doc.values()):
        doc = {"cameras": doc}  # the cameras alone: a list, or a mapping of names to cameras
    if not isinstance(doc, dict):
        raise InputError(f"{path}: expected a mapping with 'cameras'")
    version = doc.get("format_version", FORMAT_VERSION)
    if version != FORMAT_VERSION:
        raise InputError(f"{path}: format_version: expected {FORMAT_VERSION}; got {version!r}")
    units = doc.get("units")
    if units is not None and units not in UNIT_SCALES:
        raise InputError(f"{path}: units: expected one of {', '.join(UNIT_SCALES)}; got {units!r}")
    raw = []
    for where, key, e in _camera_entries(path, doc.get("cameras")):
        e = _canonical(e)
        name = _pick_name(_field(path, where, e, "name"), key, present)
        where = f"camera '{name}'"
        K, R, t = _pose_fields(path, where, e)
        size = _size(path, where, e, "image_size", str(name), size_lookup)
        raw.append((where, str(name), size, K, _num(path, where, "dist", e.get("dist", [0, 0, 0, 0, 0])), R,
                    _num(path, where, "t", t)))
    return _cameras(path, raw, units), dict(doc.get("metadata") or {})


def _cameras(path, raw, units: str | None) -> list[Camera]:
    """The cameras of a file's ``raw`` entries ``(where, name, size, K, dist, R, t)`` (t in file
    units: ``units``, or None to detect them, :func:`_detect_units`), names checked."""
    scale = UNIT_SCALES[units if units is not None else _detect_units(raw)]
    cameras = [_camera(path, where, name=name, size_wh=size, K=K, dist=dist, R=R, t=t * scale)
               for (where, name, size, K, dist, R, t) in raw]
    _check_names(path, cameras)
    return cameras


def _detect_units(raw) -> str:
    """The file's unit from the median distance of the camera centres of ``raw`` entries
    ``(where, name, size, K, dist, R, t)`` to the origin: 'mm' beyond :data:`MM_DETECT_M`, 'cm'
    beyond :data:`CM_DETECT_M`, else 'm'."""
    centres = []
    for (_, _, _, _, _, R, t) in raw:
        R, t = np.asarray(R, dtype=np.float64), np.asarray(t, dtype=np.float64).reshape(-1)
        if R.shape == (3, 3) and t.shape == (3,) and np.all(np.isfinite(R)) and np.all(np.isfinite(t)):
            centres.append(np.linalg.norm(R.T @ t))
    d = float(np.median(centres)) if centres else 0.0
    return "mm" if d > MM_DETECT_M else "cm" if d > CM_DETECT_M else "m"


def _num(path, where, key, value):
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{path}: {where}: {key}: not a matrix of numbers") from None


def calibration_document(cameras, metadata=None) -> dict:
    """The scapecap calibration as a plain dict (DESIGN.md format)."""
    doc = {
        "format_version": FORMAT_VERSION,
        "units": "m",
        "world": {"up": "+z", "floor": "z = 0"},
        "cameras": [
            {
                "name": c.name,
                "image_size": list(c.size_wh),
                "K": c.K.tolist(),
                "dist": c.dist.tolist(),
                "R": c.R.tolist(),
                "t": c.t.tolist(),
            }
            for c in cameras
        ],
    }
    if metadata:
        doc["metadata"] = metadata
    return doc


def write_calibration_yaml(path, cameras, metadata=None) -> Path:
    return write_yaml(path, calibration_document(cameras, metadata))


# ---------------------------------------------------------------------------- anipose toml
def read_calibration_toml(path, units: str | None = None, size_lookup=None, present=None) -> tuple[list[Camera], dict]:
    """Read an Anipose/FreeMoCap/Pose2Sim ``calibration.toml`` (``[cam_N]`` sections).

    ``units``: 'm', 'cm' or 'mm'; None detects them from the camera centres (:func:`_detect_units`).
    A section without ``size`` takes it from ``size_lookup(name) -> (w, h)`` when given;
    ``rotation`` is a Rodrigues vector (Anipose) or a 3x3 matrix. With ``present`` (the camera
    names of the take's folders), the section's key names a camera whose ``name`` the take lacks
    (:func:`_pick_name`).
    """
    path = Path(path)
    try:
        doc = tomllib.loads(read_text(path))
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{path}: not valid TOML ({e})") from None
    sections = [(k, v) for k, v in doc.items() if isinstance(v, dict) and k != "metadata"]
    raw = []
    for key, e in sections:
        name = _pick_name(e.get("name", key), key, present)
        where = f"[{key}]"
        size = _size(path, where, e, "size", name, size_lookup)
        K = _num(path, where, "matrix", _field(path, where, e, "matrix"))
        dist = _num(path, where, "distortions", e.get("distortions", [0, 0, 0, 0, 0]))
        rvec = _num(path, where, "rotation", _field(path, where, e, "rotation")).ravel()
        tvec = _num(path, where, "translation", _field(path, where, e, "translation")).ravel()
        if rvec.shape == (9,):  # a 3x3 matrix, as some tools write it
            R = rvec.reshape(3, 3)
        elif rvec.shape != (3,) or not np.all(np.isfinite(rvec)):
            raise InputError(f"{path}: {where}: rotation must be 3 finite numbers (Rodrigues) or a 3x3 matrix; "
                             f"got shape {rvec.shape}")
        else:
            R = cv2.Rodrigues(rvec)[0]
        raw.append((where, name, size, K, dist, R, tvec))
    return _cameras(path, raw, units), dict(doc.get("metadata") or {})


def _toml_value(v) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def toml_text(cameras) -> str:
    """The Anipose ``calibration.toml`` text of ``cameras`` (meters; Rodrigues rotations).

    A minimal serializer for this flat schema (tables of scalars and nested lists); Python's
    ``repr`` of a float round-trips exactly.
    """
    lines = []
    for i, c in enumerate(cameras):
        rvec = cv2.Rodrigues(c.R)[0].ravel()
        table = {
            "name": c.name,
            "size": [int(v) for v in c.size_wh],
            "matrix": c.K.tolist(),
            "distortions": c.dist.tolist(),
            "rotation": rvec.tolist(),
            "translation": c.t.tolist(),
        }
        lines.append(f"[cam_{i}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in table.items()]
        lines.append("")
    lines += ["[metadata]", 'adjusted = false', "error = 0.0", ""]
    return "\n".join(lines)


def write_calibration_toml(path, cameras) -> Path:
    return atomic_write_text(path, toml_text(cameras))


# ---------------------------------------------------------------------------- easymocap
def _fs_open(path):
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    if not fs.isOpened():
        raise InputError(f"{path}: not an OpenCV FileStorage file")
    return fs


def _fs_names(path, fs):
    node = fs.getNode("names")
    if node.empty():
        raise InputError(f"{path}: missing key 'names'")
    return [node.at(i).string() for i in range(node.size())]


def _fs_mat(path, fs, key, shape=None):
    node = fs.getNode(key)
    if node.empty():
        raise InputError(f"{path}: missing key '{key}'")
    m = node.mat()
    if m is None:
        raise InputError(f"{path}: {key}: not a matrix")
    m = np.asarray(m, dtype=np.float64)
    if shape is not None and m.size != int(np.prod(shape)):
        raise InputError(f"{path}: {key}: expected {shape}; got {m.shape}")
    return m.reshape(shape) if shape is not None else m


def read_calibration_easymocap(intri_path, extri_path=None, size_lookup=None) -> tuple[list[Camera], dict]:
    """Read EasyMocap ``intri.yml`` + ``extri.yml`` (OpenCV FileStorage).

    EasyMocap files do not store image sizes: ``size_lookup(name) -> (w, h)`` provides them
    (a take reads them from its frames); otherwise ``H_<name>``/``W_<name>`` keys are used when present.
    Translations in centimetres or millimetres are detected (:func:`_detect_units`).
    """
    intri_path = Path(intri_path)
    extri_path = Path(extri_path) if extri_path is not None else intri_path.with_name("extri.yml")
    fi, fe = _fs_open(intri_path), _fs_open(extri_path)
    names = _fs_names(intri_path, fi)
    raw = []
    for name in names:
        K = _fs_mat(intri_path, fi, f"K_{name}", (3, 3))
        dist = _fs_mat(intri_path, fi, f"dist_{name}").ravel()
        rot = fe.getNode(f"Rot_{name}")
        if not rot.empty():
            R = _fs_mat(extri_path, fe, f"Rot_{name}", (3, 3))
        else:
            R = cv2.Rodrigues(_fs_mat(extri_path, fe, f"R_{name}", (3, 1)))[0]
        t = _fs_mat(extri_path, fe, f"T_{name}", (3, 1)).ravel()
        hn, wn = fi.getNode(f"H_{name}"), fi.getNode(f"W_{name}")
        if not hn.empty() and not wn.empty():
            size = (int(wn.real()), int(hn.real()))
        elif size_lookup is not None:
            size = size_lookup(name)
        else:
            raise InputError(f"{intri_path}: camera '{name}': image size unknown (EasyMocap files need the take's frames)")
        raw.append((f"camera '{name}'", name, size, K, dist, R, t))
    # EasyMocap writes metres; other tools' FileStorage files may not
    return _cameras(intri_path, raw, None), {}


def _fs_write(path, write):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name("." + path.name + ".tmp.yml")
    fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
    try:
        write(fs)
    finally:
        fs.release()
    data = tmp.read_bytes()
    tmp.unlink()
    atomic_write_bytes(path, data)


def write_calibration_easymocap(intri_path, extri_path, cameras) -> None:
    """Write EasyMocap ``intri.yml`` and ``extri.yml`` (image sizes as ``H_``/``W_`` keys too)."""

    def intri(fs):
        fs.write("names", [c.name for c in cameras])
        for c in cameras:
            fs.write(f"K_{c.name}", c.K)
            fs.write(f"dist_{c.name}", c.dist.reshape(1, -1))
            fs.write(f"H_{c.name}", int(c.height))
            fs.write(f"W_{c.name}", int(c.width))

    def extri(fs):
        fs.write("names", [c.name for c in cameras])
        for c in cameras:
            fs.write(f"R_{c.name}", cv2.Rodrigues(c.R)[0])
            fs.write(f"Rot_{c.name}", c.R)
            fs.write(f"T_{c.name}", c.t.reshape(3, 1))

    _fs_write(intri_path, intri)
    _fs_write(extri_path, extri)


# ---------------------------------------------------------------------------- dispatch
def _is_opencv_storage(path) -> bool:
    """Whether a .yaml/.yml file is OpenCV FileStorage (a ``%YAML`` header and ``!!opencv-matrix``
    nodes, which plain YAML readers reject), not plain YAML; an .xml file, whether it is
    FileStorage XML (an ``<opencv_storage>`` element)."""
    with open(path, "rb") as fh:
        head = fh.read(1 << 16)
    if Path(path).suffix.lower() == ".xml":
        return b"<opencv_storage>" in head
    return head.startswith(b"%YAML") and b"opencv-matrix" in head


def _extrinsics_file(path) -> Path:
    """An OpenCV FileStorage calibration holds its extrinsics (``Rot_``/``R_`` and ``T_`` per
    camera, EasyMocap names) itself, or they lie in ``extri.yml`` beside it."""
    fs = _fs_open(path)
    try:
        names = _fs_names(path, fs)
        own = all(not fs.getNode(f"T_{n}").empty() for n in names)
    finally:
        fs.release()
    return Path(path) if own else Path(path).with_name("extri" + (".xml" if Path(path).suffix.lower() == ".xml" else ".yml"))


def read_calibration(path, size_lookup=None, units: str | None = None, present=None) -> list[Camera]:
    """Read any supported calibration file (by name/suffix). Returns the cameras in file order.

    ``present``: the camera names a take's folders use, or None (see :func:`_pick_name`)."""
    return read_calibration_with_metadata(path, size_lookup, units, present)[0]


def read_calibration_with_metadata(path, size_lookup=None, units: str | None = None,
                                   present=None) -> tuple[list[Camera], dict]:
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: calibration file not found")
    suffix = path.suffix.lower()
    if suffix == ".toml":
        return read_calibration_toml(path, units, size_lookup, present)
    if path.name in ("intri.yml", "extri.yml", "intri.xml", "extri.xml"):
        return read_calibration_easymocap(path.with_name("intri" + suffix), path.with_name("extri" + suffix),
                                          size_lookup)
    if suffix in (".yaml", ".yml", ".xml") and _is_opencv_storage(path):
        return read_calibration_easymocap(path, _extrinsics_file(path), size_lookup)
    if suffix in (".yaml", ".yml", ".json"):
        return read_calibration_yaml(path, size_lookup, present)
    raise InputError(f"{path}: unknown calibration format (expected .yaml, .json, .toml, EasyMocap intri.yml "
                     f"or OpenCV FileStorage .xml)")


def write_calibration(path, cameras, metadata=None) -> Path:
    """Write by the target's name: ``.toml`` Anipose, ``intri.yml`` EasyMocap (plus extri.yml), ``.json`` the
    scapecap document as JSON, else scapecap YAML."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: is a folder; give a file name for the calibration")
    if path.suffix.lower() == ".toml":
        return write_calibration_toml(path, cameras)
    if path.name == "intri.yml":
        write_calibration_easymocap(path, path.with_name("extri.yml"), cameras)
        return path
    if path.suffix.lower() == ".json":
        return write_json(path, calibration_document(cameras, metadata))
    return write_calibration_yaml(path, cameras, metadata)


def find_calibration(take_dir) -> Path:
    """The calibration that serves a take: in the take folder, else the nearest parent folder."""
    take_dir = Path(take_dir).resolve()
    for folder in [take_dir, *take_dir.parents]:
        for name in CALIBRATION_NAMES:
            p = folder / name
            if p.is_file():
                return p
    raise InputError(f"{take_dir}: no calibration.yaml, calibration.json, calibration.toml, intri.yml or "
                     f"calibration.xml in the take or its parent folders")
