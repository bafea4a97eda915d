"""File handling in one place: atomic writes, readers that fail with one-line messages.

Every artifact is written to a temporary file in the target folder, then renamed over the
target, so an interrupted run never leaves a half-written file.
"""

from __future__ import annotations

import functools
import json
import os
import re
import tempfile
from pathlib import Path

import cv2
import numpy as np
import yaml

from scapecap.errors import InputError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def atomic_write_bytes(path, data: bytes, fsync: bool = True) -> Path:
    """Write ``data`` to ``path`` atomically (temp file in the same folder, fsync, rename).

    ``fsync=False`` skips the flush to disk for many small, recomputable files (masks): an
    interrupted run still never leaves a half-written file under the final name.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix="." + path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            if fsync:
                f.flush()
                os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600 files; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


@functools.lru_cache(maxsize=1)
def _umask() -> int:
    mask = os.umask(0)  # os.umask can only be read by setting it: do it once per process
    os.umask(mask)
    return mask


def atomic_write_text(path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def _plain(obj):
    """numpy scalars/arrays to plain Python for serializers."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_json(path, obj) -> Path:
    return atomic_write_text(path, json.dumps(_plain(obj), indent=2, allow_nan=True) + "\n")


def write_yaml(path, obj) -> Path:
    return atomic_write_text(path, yaml.safe_dump(_plain(obj), sort_keys=False, default_flow_style=None, width=120))


def write_image(path, image: np.ndarray) -> Path:
    """Encode with OpenCV by the file's suffix (BGR order for colour) and write atomically."""
    path = Path(path)
    ok, buf = cv2.imencode(path.suffix or ".png", np.ascontiguousarray(image))
    if not ok:
        raise InputError(f"{path}: could not encode image")
    return atomic_write_bytes(path, buf.tobytes())


def read_text(path) -> str:
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read ({e.__class__.__name__})") from None


def read_yaml(path):
    text = read_text(path)
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise InputError(f"{path}: not valid YAML{where}") from None


def read_json(path):
    text = read_text(path)
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(f"{path}: not valid JSON at line {e.lineno}") from None


def read_image(path, flags: int = cv2.IMREAD_COLOR) -> np.ndarray:
    """Read an image; a missing, unreadable or truncated file raises InputError naming it."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: image not found")
    data = np.fromfile(str(path), dtype=np.uint8)
    img = cv2.imdecode(data, flags) if data.size else None
    if img is None:
        raise InputError(f"{path}: unreadable or truncated image")
    return img


def read_mask(path) -> np.ndarray:
    """A binary mask image -> (H, W) bool: grey above 127, or, in a mask whose values are only
    0 and 1 (as label images and some tools write them), 1."""
    grey = read_image(path, cv2.IMREAD_GRAYSCALE)
    return grey > (127 if grey.max() > 1 else 0)


def natural_key(name: str):
    """Sort key that orders ``cam2`` before ``cam10`` and ``frame9`` before ``frame10``."""
    return [int(p) if p.isdigit() else p.lower() for p in re.split(r"(\d+)", str(name))]


def list_images(folder) -> list[Path]:
    """Image files directly in ``folder``, in natural order (hidden and temporary files skipped)."""
    folder = Path(folder)
    files = [p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith(".")]
    return sorted(files, key=lambda p: natural_key(p.name))
