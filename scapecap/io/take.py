"""A take on disk (DESIGN.md, "A take on disk").

``<take>/frames/<cam>/<frame>.png|jpg`` or ``<take>/videos/<cam>.mp4``; ``background/<cam>.png`` or
``background/<cam>/*`` (in the take or a parent folder); ``masks/<cam>/<frame>.png`` written by
``subtract-background``; a calibration in the take or a parent folder. Camera order is the
calibration's order.
"""

from __future__ import annotations

import re
import struct
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from scapecap.errors import InputError, InputWarning
from scapecap.geometry.camera import Camera
from scapecap.io.calibration import find_calibration, read_calibration
from scapecap.io.files import IMAGE_SUFFIXES, list_images, natural_key, read_image, read_mask

VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm")


def image_header_wh(path) -> tuple[int, int] | None:
    """(width, height) from a PNG or JPEG header without decoding; None if not recognised."""
    with open(path, "rb") as f:
        head = f.read(32)
        if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR":
            return struct.unpack(">II", head[16:24])
        if head[:2] != b"\xff\xd8":
            return None
        f.seek(2)
        while True:
            marker = f.read(2)
            if len(marker) < 2 or marker[0] != 0xFF:
                return None
            if marker[1] in (0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF):
                data = f.read(7)
                h, w = struct.unpack(">HH", data[3:7])
                return w, h
            length = struct.unpack(">H", f.read(2))[0]
            f.seek(length - 2, 1)


def parse_camera_selection(names: list[str], views: int | None = None, cameras: str | None = None) -> list[str]:
    """Cameras chosen by ``--views N`` (the first N) or ``--cameras a,b,c`` (by name, that order)."""
    chosen = list(names)
    if cameras:
        wanted = [c.strip() for c in cameras.split(",") if c.strip()]
        unknown = [c for c in wanted if c not in names]
        if unknown:
            raise InputError(f"--cameras: unknown camera(s) {', '.join(unknown)}; the calibration has {', '.join(names)}")
        chosen = wanted
    if views is not None:
        if views < 1 or views > len(chosen):
            raise InputError(f"--views: expected 1..{len(chosen)}; got {views}")
        chosen = chosen[:views]
    return chosen


def _images_size(name: str, images_dir: Path, videos_dir: Path | None = None) -> tuple[int, int] | None:
    """(w, h) of camera ``name``'s first image (``images_dir/name/``, else its video in
    ``videos_dir``), or None when there is neither."""
    files = list_images(images_dir / name) if (images_dir / name).is_dir() else []
    if files:
        wh = image_header_wh(files[0])
        if wh is None:
            img = read_image(files[0])
            wh = (img.shape[1], img.shape[0])
        return wh
    video = _find_video(videos_dir, name) if videos_dir is not None else None
    if video is not None:
        cap = cv2.VideoCapture(str(video))
        wh = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        cap.release()
        return wh
    return None


#: Pixels by which a frame size may miss the calibration's size times one scale factor (rounding
#: when a video was resized) and still be taken as the same image, resized.
RESIZE_TOL_PX = 1.0


def fit_to_frames(calib_path, cameras: list[Camera], frames_wh: list) -> list[Camera]:
    """The ``cameras`` for frames of sizes ``frames_wh`` (one (w, h) per camera; None: unknown,
    the camera as is).

    Frames of another size with the same aspect ratio (within :data:`RESIZE_TOL_PX`: e.g. a
    1920x1080 calibration for 960x540 video) are the calibrated image resized: the camera is
    :meth:`Camera.resized` to them, with one :class:`~scapecap.errors.InputWarning` for all the
    cameras resized alike. Another aspect ratio is an InputError naming the calibration file."""
    out, resized = [], {}
    for camera, wh in zip(cameras, frames_wh):
        if wh is None or tuple(wh) == tuple(camera.size_wh):
            out.append(camera)
            continue
        (w, h), (cw, ch) = wh, camera.size_wh
        sx, sy = w / cw, h / ch
        if max(abs(w - sy * cw), abs(h - sx * ch)) > RESIZE_TOL_PX:
            raise InputError(f"{calib_path}: camera '{camera.name}': calibrated at {cw}x{ch} but the take's images are "
                             f"{w}x{h} (another aspect ratio, so not the same image resized)")
        resized.setdefault((cw, ch, w, h), []).append(camera.name)
        out.append(camera.resized((w, h)))
    for (cw, ch, w, h), names in resized.items():
        who = f"camera '{names[0]}'" if len(names) == 1 else f"cameras {', '.join(names)}"
        warnings.warn(InputWarning(f"{calib_path}: {who}: calibrated at {cw}x{ch}, the take's images are {w}x{h}: "
                                   f"using the calibration scaled by {w / cw:.4g}"), stacklevel=2)
    return out


def world_turn(cameras) -> np.ndarray | None:
    """(3, 3) the smallest rotation taking a rig's up to +Z where the rig is confidently one of
    upright cameras whose up is more than ``Z_UP_MAX_DEG`` from +Z; else None (module
    :mod:`scapecap.geometry.world`)."""
    from scapecap.geometry.world import Z_UP_MAX_DEG, angle_deg, rotation_between, upright_up

    up = upright_up(cameras)
    if up is None or angle_deg(up, (0.0, 0.0, 1.0)) <= Z_UP_MAX_DEG:
        return None
    return rotation_between(up, (0.0, 0.0, 1.0))


@dataclass
class Take:
    """An opened take. Use :meth:`Take.open`."""

    root: Path
    calibration_path: Path
    cameras: list[Camera]
    frame_names: list[str]
    _frame_files: dict = field(default_factory=dict, repr=False)  # cam -> {frame: Path}
    _videos: dict = field(default_factory=dict, repr=False)  # cam -> Path
    _captures: dict = field(default_factory=dict, repr=False)
    #: (3, 3) rotation turning the calibration's world to +Z up (:meth:`to_z_up`), or None
    #: where it is +Z up already (or up cannot be told from the cameras).
    world_turn: np.ndarray | None = None
    _turned: bool = field(default=False, repr=False)

    @property
    def camera_names(self) -> list[str]:
        return [c.name for c in self.cameras]

    def to_z_up(self) -> np.ndarray | None:
        """Turn the cameras into a +Z-up world where the calibration's is not (DESIGN.md), and say so.

        :attr:`world_turn` comes from the whole calibration's cameras (whatever ``--views``
        selects, so every stage turns alike): where the rig is confidently one of upright
        cameras (:func:`scapecap.geometry.world.upright_up`) and its up is more than
        ``Z_UP_MAX_DEG`` from +Z (a +Y-up world, a board-on-the-floor world with +Z down), the
        smallest rotation about the origin taking that up to +Z. The stages that use the
        geometry (track-cylinders, fit) then work in the turned world, what ``scapecap
        convert-calibration --up auto`` writes as a calibration: its pose and translation
        parameters are written in it, meshes and joints turned back (:mod:`scapecap.fit.run`). One
        :class:`~scapecap.errors.InputWarning` says so. Cameras on their side, a mix, or one
        camera are left as they are. The floor need not be at z = 0 (:mod:`scapecap.track.run`).

        Returns the rotation (3, 3) applied (world -> turned world), or None. Idempotent.
        """
        from scapecap.geometry.world import angle_deg, nearest_axis, transform_cameras

        if self.world_turn is None or self._turned:
            return self.world_turn
        up = self.world_turn.T @ np.array([0.0, 0.0, 1.0])  # the calibration's up
        self.cameras = transform_cameras(self.cameras, self.world_turn, np.zeros(3))
        self._turned = True
        warnings.warn(InputWarning(
            f"{self.calibration_path}: the world is not +Z up (the cameras' up is nearest {nearest_axis(up)}, "
            f"{angle_deg(up, (0.0, 0.0, 1.0)):.0f} deg from +Z): working in it turned about its origin to +Z up "
            f"(meshes and joints are written back in its axes; `scapecap convert-calibration --up auto` writes the "
            f"turned calibration)"), stacklevel=1)  # one place: said once however many opens turn
        return self.world_turn

    def camera(self, name: str) -> Camera:
        for c in self.cameras:
            if c.name == name:
                return c
        raise InputError(f"{self.root}: no camera '{name}'")

    # ------------------------------------------------------------------ opening
    @classmethod
    def open(cls, root, calibration=None, views: int | None = None, cameras: str | None = None,
             require_frames: bool = True) -> "Take":
        """Open a take folder and check it against its calibration.

        ``require_frames=False`` accepts a take that has only masks (frame names then come from masks/).
        """
        root = Path(root)
        if not root.is_dir():
            raise InputError(f"{root}: take folder not found")
        calib_path = Path(calibration) if calibration else find_calibration(root)
        frames_dir, videos_dir = root / "frames", root / "videos"

        seen = {}  # camera -> its frames' (w, h) or None: each camera's first frame is read once

        def frames_size(name):
            if name not in seen:
                seen[name] = _images_size(name, frames_dir, videos_dir)
            return seen[name]

        def size_lookup(name):
            wh = frames_size(name)
            if wh is None:
                raise InputError(f"{calib_path}: camera '{name}': image size unknown (no frames/{name}/)")
            return wh

        present = {p.name for d in (frames_dir, root / "masks") if d.is_dir() for p in d.iterdir() if p.is_dir()}
        if videos_dir.is_dir():
            present |= {p.stem for p in videos_dir.iterdir() if p.suffix.lower() in VIDEO_SUFFIXES}
        all_cams = read_calibration(calib_path, size_lookup=size_lookup, present=present)
        turn = world_turn(all_cams)
        names = [c.name for c in all_cams]
        chosen = parse_camera_selection(names, views, cameras)
        cams = [c for n in chosen for c in all_cams if c.name == n]
        # the images' size: the frames', else (a take of masks only) the masks'
        cams = fit_to_frames(calib_path, cams, [frames_size(c.name) or _images_size(c.name, root / "masks")
                                                for c in cams])

        frame_files, videos = {}, {}
        if frames_dir.is_dir():
            folders = sorted([p.name for p in frames_dir.iterdir() if p.is_dir()], key=natural_key)
            unknown = [f for f in folders if f not in names]
            if unknown:
                raise InputError(f"{frames_dir}: folder(s) {', '.join(unknown)} name no camera in {calib_path.name} ({', '.join(names)})")
        for name in chosen:
            folder = frames_dir / name
            if folder.is_dir():
                frame_files[name] = {p.stem: p for p in list_images(folder)}
                continue
            video = _find_video(videos_dir, name)
            if video is not None:
                videos[name] = video
                continue
            if require_frames:
                raise InputError(f"{root}: camera '{name}': no frames/{name}/ folder and no videos/{name}.mp4")
        frame_files = _numbered_alike(frame_files)
        take = cls(root, calib_path, cams, [], frame_files, videos, world_turn=turn)
        take.frame_names = take._consistent_frames(require_frames)
        if require_frames and not take.frame_names:
            raise InputError(f"{root}: empty take (no frames)")
        return take

    def _consistent_frames(self, require_frames: bool) -> list[str]:
        sets = {}
        for name in self.camera_names:
            if name in self._frame_files:
                sets[name] = list(self._frame_files[name])
            elif name in self._videos:
                sets[name] = [f"{i:06d}" for i in range(_video_length(self._videos[name]))]
            elif not require_frames:
                mdir = self.root / "masks" / name
                sets[name] = [p.stem for p in list_images(mdir)] if mdir.is_dir() else []
        if not sets:
            return []
        common = set.intersection(*(set(v) for v in sets.values()))
        extra = {name: sorted(set(v) - common, key=natural_key) for name, v in sets.items()}
        extra = {name: v for name, v in extra.items() if v}
        if extra and not common:
            first_cam = next(iter(sets))
            other = next(n for n in sets if n != first_cam)
            diff = sorted(set(sets[first_cam]) ^ set(sets[other]), key=natural_key)
            raise InputError(f"{self.root}: camera '{other}' and camera '{first_cam}' have no frame in common "
                             f"(e.g. '{diff[0]}')")
        if extra:  # a dropped frame, or videos a frame or two longer than the others
            said = "; ".join(f"camera '{n}' has {len(v)} the others lack (e.g. '{v[0]}')" for n, v in extra.items())
            warnings.warn(InputWarning(f"{self.root}: the cameras have different frames: {said}; using the "
                                       f"{len(common)} frames all cameras have"), stacklevel=3)
        return sorted(common, key=natural_key)

    # ------------------------------------------------------------------ frames
    def select_frames(self, spec: str | None) -> list[str]:
        """Frames chosen by ``--frames``: None/'all', names or indices 'a,b', ranges 'i:j[:step]' (indices)."""
        return select_frames(self.frame_names, spec)

    def frame_path(self, cam: str, frame: str) -> Path | None:
        return self._frame_files.get(cam, {}).get(frame)

    def read_frame(self, cam: str, frame: str) -> np.ndarray:
        """(H, W, 3) uint8 BGR frame of camera ``cam``; checked against the calibration's image size."""
        if cam in self._frame_files:
            path = self._frame_files[cam].get(frame)
            if path is None:
                raise InputError(f"{self.root / 'frames' / cam}: frame '{frame}' missing")
            img = read_image(path)
            where = path
        elif cam in self._videos:
            img = self._read_video_frame(cam, int(frame))
            where = f"{self._videos[cam]} frame {frame}"
        else:
            raise InputError(f"{self.root}: camera '{cam}': no frames")
        w, h = self.camera(cam).size_wh
        if img.shape[:2] != (h, w):
            raise InputError(f"{where}: image is {img.shape[1]}x{img.shape[0]} but the calibration says {w}x{h} for camera '{cam}'")
        return img

    def _read_video_frame(self, cam, index):
        cap, pos = self._captures.get(cam, (None, -1))
        if cap is None or index != pos + 1:
            if cap is not None:
                cap.release()
            cap = cv2.VideoCapture(str(self._videos[cam]))
            cap.set(cv2.CAP_PROP_POS_FRAMES, index)
        ok, img = cap.read()
        self._captures[cam] = (cap, index)
        if not ok:
            raise InputError(f"{self._videos[cam]}: cannot read frame {index}")
        return img

    def has_rgb(self, cam: str) -> bool:
        return cam in self._frame_files or cam in self._videos

    # ------------------------------------------------------------------ background
    def plate_files(self, cam: str) -> tuple[Path | None, list[Path]]:
        """Clean plates of camera ``cam``: (the ``background/`` folder they are in, the files).

        Every image in ``background/<cam>/``, or ``background/<cam>.<ext>``, or a video
        ``background/<cam>.mp4`` (any of ``VIDEO_SUFFIXES``: a clean-plate recording), in the take
        folder or else the nearest parent folder that has one for this camera (one set of plates
        may serve a session's takes, like a calibration). ``(None, [])`` when there is none.
        """
        for folder in [self.root, *self.root.resolve().parents]:
            bdir = folder / "background"
            files = list_images(bdir / cam) if (bdir / cam).is_dir() else []
            files = files or [bdir / f"{cam}{s}" for s in IMAGE_SUFFIXES if (bdir / f"{cam}{s}").is_file()][:1]
            files = files or [v for v in [_find_video(bdir, cam)] if v is not None]
            if files:
                return bdir, files
        return None, []

    def background_plates(self, cam: str) -> list[np.ndarray]:
        """Clean plates of camera ``cam`` (:meth:`plate_files`), (H, W, 3) uint8 BGR each."""
        files = self.plate_files(cam)[1]
        if not files:
            raise InputError(f"{self.root / 'background'}: no clean plate for camera '{cam}' (expected "
                             f"background/{cam}.png, background/{cam}/ or background/{cam}.mp4, in the take or a parent folder; "
                             f"subtract-background --method mog2 needs none)")
        w, h = self.camera(cam).size_wh
        plates = []
        for p in files:
            for img in (_video_plates(p) if p.suffix.lower() in VIDEO_SUFFIXES else [read_image(p)]):
                if img.shape[:2] != (h, w):
                    raise InputError(f"{p}: background is {img.shape[1]}x{img.shape[0]} but camera '{cam}' is {w}x{h}")
                plates.append(img)
        return plates

    # ------------------------------------------------------------------ masks
    def mask_path(self, cam: str, frame: str, masks_dir=None) -> Path:
        return Path(masks_dir or self.root / "masks") / cam / f"{frame}.png"

    def read_mask(self, cam: str, frame: str, masks_dir=None) -> np.ndarray | None:
        """(H, W) bool mask, or None when the file does not exist."""
        p = self.mask_path(cam, frame, masks_dir)
        if not p.is_file():
            return None
        m = read_mask(p)
        w, h = self.camera(cam).size_wh
        if m.shape != (h, w):
            raise InputError(f"{p}: mask is {m.shape[1]}x{m.shape[0]} but camera '{cam}' is {w}x{h}")
        return m

    def read_masks(self, frame: str, masks_dir=None) -> list[np.ndarray | None]:
        """Masks of one frame, camera-first (C entries, None where missing)."""
        return [self.read_mask(c, frame, masks_dir) for c in self.camera_names]

    def close(self):
        for cap, _ in self._captures.values():
            cap.release()
        self._captures.clear()


def _numbered_alike(frame_files: dict) -> dict:
    """``{cam: {frame: Path}}`` with the frames renamed by their number when the cameras name
    their files differently but number them alike (``cam0_0001.png`` and ``cam1_0001.png``;
    ``img001.png`` and ``0001.png``): each file's last group of digits, zero-padded to the widest
    such group, names its frame. Unchanged when the cameras share any file name, or when some
    file has no number, two files of a camera share one, or the cameras share no number."""
    sets = [set(files) for files in frame_files.values()]
    if len(sets) < 2 or set.intersection(*sets):
        return frame_files
    numbered = {}
    for cam, files in frame_files.items():
        nums = {}
        for stem, path in files.items():
            m = _LAST_NUMBER.search(stem)
            if m is None or int(m.group(1)) in nums:
                return frame_files
            nums[int(m.group(1))] = (m.group(1), path)
        numbered[cam] = nums
    if not set.intersection(*(set(n) for n in numbered.values())):
        return frame_files
    width = max(len(d) for nums in numbered.values() for d, _ in nums.values())
    return {cam: {f"{i:0{width}d}": path for i, (_, path) in nums.items()} for cam, nums in numbered.items()}


_LAST_NUMBER = re.compile(r"(\d+)\D*$")


def _find_video(videos_dir: Path, name: str):
    for s in VIDEO_SUFFIXES:
        p = videos_dir / f"{name}{s}"
        if p.is_file():
            return p
    return None


#: Frames read, evenly spaced, from a clean-plate video (more add little to the per-pixel
#: mean and spread, and cost reading time).
PLATE_VIDEO_FRAMES = 16


def _video_plates(path) -> list[np.ndarray]:
    """Up to :data:`PLATE_VIDEO_FRAMES` frames spread evenly over a clean-plate video (the first
    ones when its length is unknown), (H, W, 3) uint8 BGR each; InputError naming the file when
    it holds none."""
    n = _video_length(path)
    if n > 0:
        want = set(np.linspace(0, n - 1, min(PLATE_VIDEO_FRAMES, n)).round().astype(int).tolist())
    else:
        want = set(range(PLATE_VIDEO_FRAMES))
    cap = cv2.VideoCapture(str(path))
    frames = []
    try:
        for i in range(max(want) + 1):  # decoded in order: seeking is not exact in every codec
            ok, img = cap.read()
            if not ok:
                break
            if i in want:
                frames.append(img)
    finally:
        cap.release()
    if not frames:
        raise InputError(f"{path}: no frames could be read from the clean-plate video")
    return frames


def _video_length(path) -> int:
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise InputError(f"{path}: cannot open video")
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    cap.release()
    return n


def select_frames(frame_names: list[str], spec: str | None) -> list[str]:
    """``--frames`` grammar: None or 'all'; a comma list of frame names or integer indices;
    Python-style index ranges 'start:stop[:step]' (e.g. '0:10', '::2')."""
    if spec is None or spec.strip() in ("", "all"):
        return list(frame_names)
    out = []
    for part in spec.split(","):
        part = part.strip()
        if not part:
            continue
        if part in frame_names:
            out.append(part)
        elif ":" in part:
            try:
                bits = [int(b) if b.strip() else None for b in part.split(":")]
                out += frame_names[slice(*bits)]
            except (ValueError, TypeError):
                raise InputError(f"--frames: cannot read range '{part}'") from None
        else:
            try:
                i = int(part)
            except ValueError:
                raise InputError(f"--frames: no frame '{part}' in the take") from None
            if not -len(frame_names) <= i < len(frame_names):
                raise InputError(f"--frames: index {i} out of range (the take has {len(frame_names)} frames)")
            out.append(frame_names[i])
    seen = set()
    return [f for f in out if not (f in seen or seen.add(f))]
