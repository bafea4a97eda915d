"""Benchmark of ``scapecap synth``: time to synthesize a small 4-camera take at 640x480."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path


def bench(n_frames: int = 3, boards: int = 4) -> list[dict]:
    """Rows (name, value, unit, target) for ``make bench``.

    Synthesizes a 4-camera 640x480 walking take with ``n_frames`` frames and ``boards`` board
    images per camera into a temporary folder.
    """
    from scapecap.synth.take import synthesize_take

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        result = synthesize_take(Path(tmp) / "take", n_cameras=4, n_frames=n_frames, motion="walk", seed=0, boards=boards)
        total = time.perf_counter() - t0
        size = sum(p.stat().st_size for p in (Path(tmp) / "take").rglob("*") if p.is_file())
    return [
        {"name": "synth: render 4 views of a frame (640x480)", "value": result["seconds_per_frame"], "unit": "s", "target": "< 2"},
        {"name": f"synth: whole take ({n_frames} frames, {boards} boards/cam)", "value": total, "unit": "s", "target": "< 60"},
        {"name": "synth: take size per frame", "value": size / n_frames / 1e6, "unit": "MB", "target": "-"},
    ]
