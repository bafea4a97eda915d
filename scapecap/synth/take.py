"""Write a complete synthetic take (DESIGN.md layout) with its ground truth kept apart in ``truth/``.

Layout written under ``out_dir``::

    calibration.yaml                 the studio ring (scapecap format, distortion included)
    frames/<cam>/000000.png ...      RGB frames (BGR PNG, compression 9)
    background/<cam>.png             a clean plate per camera (or background/<cam>/000.png ... for plates > 1)
    boards/<cam>/000.png ...         grey board images for ``scapecap calibrate`` (000: board on the floor)
    boards/board.yaml                the board they show
    truth/masks/<cam>/000000.png     exact rendered silhouettes (distorted, as the frames), 0/255
    truth/meshes/000000.ply          posed meshes, world frame, meters
    truth/tpose.ply                  the subject in its T-pose, standing on z = 0
    truth/subject.json               format_version, body parameters, height_m, arm_span_m, poses,
                                     translations, joints (DESIGN.md names)

The take is assembled in a temporary sibling folder and renamed into place at the end, so an
interrupted run leaves no half-written take; every file inside is written atomically as well.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from scapecap.errors import InputError
from scapecap.io.calibration import write_calibration
from scapecap.io.exporters import ply_bytes
from scapecap.io.files import atomic_write_bytes, write_json, write_yaml
from scapecap.synth import motion as motion_mod
from scapecap.synth import rig, scene
from scapecap.synth.render import StudioRenderer, expose
from scapecap.synth.subject import height_and_span, make_subject

FORMAT_VERSION = 1
#: Relative spread of the per-frame exposure gain (flicker), DESIGN: about +/- 3 %.
FLICKER = 0.03
#: PNG compression level of every image written.
PNG_LEVEL = 9
#: The board of the board images: the repository's ``calib/charuco_7x5.yaml`` (this copy is used
#: when the package runs without the repository's ``calib/`` folder).
BOARD_FILE = Path(__file__).resolve().parents[2] / "calib" / "charuco_7x5.yaml"
DEFAULT_BOARD = {
    "format_version": 1,
    "type": "charuco",
    "squares": [7, 5],
    "square_m": 0.2,
    "marker_m": 0.15,
    "dictionary": "DICT_4X4_250",
}
#: Child random streams, one per concern (so e.g. more frames leave the subject unchanged).
_STREAMS = ("rig", "room", "light", "subject", "colours", "motion", "frames", "plates", "boards")


def frame_name(i: int) -> str:
    return f"{i:06d}"


def png_bytes(image: np.ndarray) -> bytes:
    """(H, W) or (H, W, 3) uint8 (BGR) -> PNG bytes at ``PNG_LEVEL``."""
    import cv2

    ok, buf = cv2.imencode(".png", np.ascontiguousarray(image), [cv2.IMWRITE_PNG_COMPRESSION, PNG_LEVEL])
    if not ok:  # pragma: no cover - cv2 encodes any uint8 image
        raise ValueError("could not encode PNG")
    return buf.tobytes()


def truth_ply_bytes(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    """A truth mesh as binary PLY (meters, world frame; ushort indices keep the example take small)."""
    return ply_bytes(vertices, faces, comment="scapecap synth, meters, world frame (+Z up)", compact_indices=True)


#: Entries that mark a folder as a take (``--force`` replaces only such folders, or empty ones).
TAKE_MARKERS = ("calibration.yaml", "frames", "background", "truth", "boards")


def _check_out(out_dir: Path, force: bool) -> None:
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"{out_dir}: exists and is not a folder")
    if out_dir.is_dir() and any(out_dir.iterdir()):
        if not force:
            raise InputError(f"{out_dir}: already exists and is not empty; use --force to overwrite it")
        if not any((out_dir / m).exists() for m in TAKE_MARKERS):
            raise InputError(
                f"{out_dir}: not empty and does not look like a take (no {', '.join(TAKE_MARKERS)}); "
                "refusing to replace it even with --force"
            )


def _floor_contact(vertices: np.ndarray) -> float:
    """Vertical shift (meters) that puts the lowest vertex on the floor."""
    return -float(vertices[:, 2].min())


def synthesize_take(
    out_dir,
    n_cameras: int = 4,
    n_frames: int = 5,
    motion: str = "walk",
    seed: int = 0,
    boards: int = 20,
    size_wh=rig.DEFAULT_SIZE_WH,
    plates: int = 1,
    force: bool = False,
    fps: float = motion_mod.FPS,
    board_noise: float = 0.0,
    progress=None,
) -> dict:
    """Synthesize a take (see the module docstring for the layout).

    Parameters
    ----------
    out_dir : path
        The take folder to create. An existing non-empty folder is replaced only with ``force``.
    n_cameras, n_frames : int >= 1
    motion : {'walk', 'poses', 'stand'}
    seed : int
        Same seed (and arguments) -> byte-identical files.
    boards : int >= 0
        Board images per camera (0: none); the first shows the board on the floor.
    size_wh : (2,) int
        Image width and height, pixels (focal lengths scale with the width).
    plates : int >= 1
        Clean plates per camera: 1 writes ``background/<cam>.png``, more write ``background/<cam>/NNN.png``.
    force : bool
        Replace an existing take.
    fps : float
        Frame rate of the motion, frames per second.
    board_noise : float
        Sensor noise of the board images, grey levels (0 keeps the example take small).
    progress : callable(str, int), optional
        Called with (stage, units done) after each rendered camera-frame / plate / board image.

    Returns
    -------
    dict with ``out_dir``, ``cameras``, ``frames``, ``seconds`` and ``seconds_per_frame``.
    """
    out_dir = Path(out_dir)
    n_cameras, n_frames, boards, plates = int(n_cameras), int(n_frames), int(boards), int(plates)
    if n_cameras < 1 or n_frames < 1 or boards < 0 or plates < 1:
        raise ValueError(
            f"need n_cameras >= 1, n_frames >= 1, boards >= 0, plates >= 1; got {n_cameras}, {n_frames}, {boards}, {plates}"
        )
    if motion not in motion_mod.MOTIONS:
        raise ValueError(f"motion must be one of {', '.join(motion_mod.MOTIONS)}; got {motion!r}")
    _check_out(out_dir, force)
    tick = progress or (lambda stage, n: None)
    t0 = time.perf_counter()
    rngs = dict(zip(_STREAMS, (np.random.default_rng(s) for s in np.random.SeedSequence(int(seed)).spawn(len(_STREAMS)))))

    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix="." + out_dir.name + ".", suffix=".tmp", dir=out_dir.parent))
    tmp.chmod(0o755)
    try:
        cameras = rig.studio_ring(n_cameras, rngs["rig"], size_wh)
        write_calibration(
            tmp / "calibration.yaml", cameras, metadata={"generator": "scapecap synth", "seed": int(seed)}
        )
        result = _render_take(tmp, cameras, n_frames, motion, fps, plates, rngs, tick)
        if boards > 0:
            _write_boards(tmp / "boards", cameras, boards, rngs["boards"], board_noise, tick, result["plates_grey"])
        _replace_dir(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    seconds = time.perf_counter() - t0
    return {
        "out_dir": str(out_dir),
        "cameras": [c.name for c in cameras],
        "frames": n_frames,
        "seconds": seconds,
        "seconds_per_frame": result["render_seconds"] / n_frames,
    }


def _replace_dir(tmp: Path, out_dir: Path) -> None:
    """Rename ``tmp`` to ``out_dir``, replacing an existing ``out_dir`` (the old one is removed last)."""
    old = None
    if out_dir.exists():
        old = out_dir.with_name("." + out_dir.name + f".old-{time.time_ns()}")
        out_dir.rename(old)
    tmp.rename(out_dir)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


class _Writer:
    """Encode PNGs and write files on worker threads (zlib level 9 dominates the run time).

    ``png(path, image)`` queues an image; ``close()`` waits and re-raises the first error.
    """

    def __init__(self, workers: int = 2):
        from concurrent.futures import ThreadPoolExecutor

        self._pool = ThreadPoolExecutor(max_workers=workers)
        self._jobs = []

    def png(self, path, image):
        image = np.ascontiguousarray(image)
        self._jobs.append(self._pool.submit(lambda: atomic_write_bytes(path, png_bytes(image))))
        if len(self._jobs) > 64:
            self._drain(32)

    def _drain(self, keep=0):
        while len(self._jobs) > keep:
            self._jobs.pop(0).result()

    def close(self):
        try:
            self._drain()
        finally:
            self._pool.shutdown(wait=True, cancel_futures=True)


def _render_take(root: Path, cameras, n_frames, motion, fps, plates, rngs, tick) -> dict:
    writer = _Writer()
    try:
        out = _render_take_frames(root, cameras, n_frames, motion, fps, plates, rngs, tick, writer)
    finally:
        writer.close()
    return out


def _render_take_frames(root, cameras, n_frames, motion, fps, plates, rngs, tick, writer) -> dict:
    from scapecap.body import skeleton

    subject = make_subject(rngs["subject"])
    colours = scene.clothing_colours(rngs["colours"])
    vcol = scene.vertex_colours(subject.part_of_vertex, subject.part_names, colours)
    room = scene.make_room(rngs["room"])
    light = scene.make_light(rngs["light"])
    warps = [rig.distortion_warp(c) for c in cameras]
    renderer = StudioRenderer(room, light, warps)
    mo = motion_mod.make_motion(motion, n_frames, rngs["motion"], fps, tpose=subject.tpose)

    # clean plates: the room without the person and without the shadow
    plates_grey = {}
    for ci, cam in enumerate(cameras):
        rgb, _ = renderer.render(ci, with_body=False, shadow=None)
        plates_grey[cam.name] = rgb.mean(axis=2)
        for k in range(plates):
            img = expose(rgb, 1.0, rngs["plates"])[..., ::-1]
            path = root / "background" / (f"{cam.name}.png" if plates == 1 else f"{cam.name}/{k:03d}.png")
            writer.png(path, img)
            tick("plates", 1)

    poses, translations, joints = [], [], []
    t_render = time.perf_counter()
    for i in range(n_frames):
        name = frame_name(i)
        pose = mo.poses[i]
        T = np.array([mo.root_xy[i, 0] - subject.joints_rest[0, 0], mo.root_xy[i, 1] - subject.joints_rest[0, 1], 0.0])
        verts, _ = subject.posed(pose, T)
        T[2] = _floor_contact(verts)
        verts, jts = subject.posed(pose, T)
        renderer.set_body(verts, subject.faces, vcol)
        shadow = renderer.shadow_map(verts, subject.faces)
        for ci, cam in enumerate(cameras):
            rgb, cover = renderer.render(ci, with_body=True, shadow=shadow)
            gain = 1.0 + rngs["frames"].uniform(-FLICKER, FLICKER)
            img = expose(rgb, gain, rngs["frames"])[..., ::-1]
            mask = np.where(cover >= 0.5, 255, 0).astype(np.uint8)
            writer.png(root / "frames" / cam.name / f"{name}.png", img)
            writer.png(root / "truth" / "masks" / cam.name / f"{name}.png", mask)
            tick("frames", 1)
        atomic_write_bytes(root / "truth" / "meshes" / f"{name}.ply", truth_ply_bytes(verts, subject.faces))
        poses.append(pose)
        translations.append(T)
        joints.append({jn: jts[k] for k, jn in enumerate(skeleton.JOINT_NAMES)})
    render_seconds = time.perf_counter() - t_render

    height_m, span_m, tverts = height_and_span(subject)
    body = subject.params.as_dict()
    local = body.pop("local")
    atomic_write_bytes(root / "truth" / "tpose.ply", truth_ply_bytes(tverts, subject.faces))
    write_json(
        root / "truth" / "subject.json",
        {
            "format_version": FORMAT_VERSION,
            "generator": "scapecap synth",
            "macro": body,
            "local_modifiers": local,
            "height_m": height_m,
            "arm_span_m": span_m,
            "motion": motion,
            "fps": fps,
            "pose_names": list(skeleton.POSE_NAMES),
            "tpose": subject.tpose,
            "colours_rgb": colours,
            "light_direction": light.direction,
            "frames": [
                {"frame": frame_name(i), "time_s": float(mo.times[i]), "pose": poses[i], "translation": translations[i], "joints": joints[i]}
                for i in range(n_frames)
            ],
        },
    )
    return {"render_seconds": render_seconds, "plates_grey": plates_grey}


def _load_board():
    from scapecap.calib.board import board_from_dict, read_board

    if BOARD_FILE.is_file():
        return read_board(BOARD_FILE)
    return board_from_dict(dict(DEFAULT_BOARD), source="scapecap.synth.take.DEFAULT_BOARD")


def _write_boards(folder: Path, cameras, n_boards, rng, noise, tick, plates=None) -> None:
    """Board images ``folder/<cam>/NNN.png`` (grey, 000 = the board on the floor) and ``folder/board.yaml``.

    The board (``calib/charuco_7x5.yaml``) is rendered by :mod:`scapecap.calib.synthetic` in the
    same distorted cameras, in front of a plain backdrop of the studio's mean grey level
    (``plates``: camera name -> grey plate), with a per-image gain (0.85-1.05), a slight blur
    (0.3-0.7 px) and ``noise`` grey levels of noise (0 keeps the PNGs small: the board images
    dominate a take's size otherwise).
    """
    import cv2

    from scapecap.calib import synthetic
    from scapecap.calib.board import board_document

    board = _load_board()
    poses = synthetic.random_board_poses(rng, n_boards, floor_first=True, board=board, cameras=cameras)
    texture = synthetic.board_texture(board)
    for cam in cameras:
        rays = synthetic.camera_rays(cam)
        level = float(plates[cam.name].mean()) if plates else 128.0
        backdrop = np.full((cam.height, cam.width), level, np.float32)
        for k, pose in enumerate(poses):
            img = synthetic.render_board_view(board, cam, pose, texture, rays, backdrop) * rng.uniform(0.85, 1.05)
            img = cv2.GaussianBlur(img, (0, 0), rng.uniform(0.3, 0.7))
            if noise > 0:
                img = img + rng.normal(0.0, noise, img.shape)
            img = np.clip(np.rint(img), 0, 255).astype(np.uint8)
            atomic_write_bytes(folder / cam.name / f"{k:03d}.png", png_bytes(img))
            tick("boards", 1)
    write_yaml(folder / "board.yaml", board_document(board))
