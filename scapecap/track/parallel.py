"""Worker processes for the tracker's initialization (``track-cylinders --jobs``).

An initialization (:meth:`scapecap.track.tracker.Tracker.initialize`) runs ``init_restarts``
broad searches and the extremity branch, each on a random stream of its own and independent of
the others. :class:`InitPool` runs them side by side: each worker holds a tracker of its own
(cameras, settings, cylinder body and renderer as the parent's), takes the parent's body scale
and the frame's masks and frames with each task, and returns the task's (state, cost,
evaluations). The costs are the same bits in every process (rounded, fixed-point sums), so a
take tracks to the same numbers with any number of workers. Where the workers cannot run (they
die, or cannot start), one warning is given and the searches run in the caller's process, to
the same result.

Workers start by ``spawn`` (an OpenGL context does not survive ``fork``), on the first
initialization, and stay for the take.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
import signal
import warnings
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

#: Memory to allow an initialization worker for ``--jobs 0`` (bytes): one held 0.21 GB RSS at
#: most on the bench's 640x480 take (the interpreter, numpy, OpenCV, an EGL context and a
#: frame's masks and frames).
WORKER_BYTES = 400 * 2**20

_WORKER = None


def _init_worker(cameras, settings, body, backend, undistort):
    global _WORKER
    # a Ctrl-C reaches the whole process group: the parent stops the workers (InitPool.terminate)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from scapecap.track.tracker import Tracker

    _WORKER = Tracker(cameras, settings, body=body, backend=backend, undistort=undistort)


def _run_task(frame_state, kind, rng, start_pose):
    scale, width, masks, frames, hull = frame_state
    tracker = _WORKER
    tracker.set_body_scale(scale, width)
    tracker.cost.set_frame(masks, frames)
    return tracker.initial_search(kind, hull, rng, start_pose)


class InitPool:
    """Up to ``jobs`` worker processes for the searches of a tracker's initializations.

    tracker : the :class:`~scapecap.track.tracker.Tracker` whose cameras, settings, base body,
    backend and undistortion the workers copy (its ``init_pool`` is set to this pool).
    """

    def __init__(self, tracker, jobs: int):
        self.jobs = max(1, int(jobs))
        self._args = (tracker.cameras, tracker.settings, tracker.base_body, tracker.backend, tracker.undistort)
        self._executor = None
        self.broken = False  # the workers failed once: the searches run in the caller's process
        tracker.init_pool = self

    def run(self, tracker, hull, tasks) -> list:
        """Run ``tasks`` ((kind, rng, start_pose) each, see ``Tracker.initial_search``) on the
        frame set in ``tracker.cost``; returns their results in the order of ``tasks``."""
        if not self.broken:
            masks, frames = tracker.cost.frame_inputs
            state = (tracker.body_scale, tracker.body_width, masks, frames, hull)
            try:
                if self._executor is None:
                    self._executor = ProcessPoolExecutor(max_workers=self.jobs, mp_context=mp.get_context("spawn"),
                                                         initializer=_init_worker, initargs=self._args)
                futures = [self._executor.submit(_run_task, state, kind, rng, pose) for kind, rng, pose in tasks]
                return [f.result() for f in futures]
            except (BrokenProcessPool, OSError, pickle.PicklingError) as exc:
                self.broken = True
                self.terminate()
                warnings.warn(f"the tracker's worker processes failed ({type(exc).__name__}: {exc}); "
                              f"initializing in this process (same result, slower)", RuntimeWarning, stacklevel=2)
            except BaseException:  # an interrupt (Ctrl-C) or a failed search: stop the others at once
                self.terminate()
                raise
        return [tracker.initial_search(kind, hull, rng, pose) for kind, rng, pose in tasks]

    def close(self) -> None:
        """Stop the idle workers (between initializations no search is running)."""
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None

    def terminate(self) -> None:
        """Stop the workers now, searches running or not (a Ctrl-C: the workers ignore it, and
        shutting the pool down would wait for the searches already queued; one interrupted take
        took 30 s to exit that way)."""
        if self._executor is None:
            return
        processes = list(getattr(self._executor, "_processes", {}).values())
        for p in processes:  # first, so that the pool's own shutdown finds them gone
            if p.is_alive():
                p.terminate()
        for p in processes:
            p.join(timeout=10)
            if p.is_alive():
                p.kill()
                p.join()
        self._executor.shutdown(wait=True, cancel_futures=True)
        self._executor = None
