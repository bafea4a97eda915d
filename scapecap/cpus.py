"""How many worker processes a stage starts by default (``--jobs 0``)."""

from __future__ import annotations

import os


def available_cpus() -> int:
    """The CPUs this process may run on: its affinity mask (a container's or ``taskset``'s
    limit), else the machine's count; at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def available_memory_bytes() -> int | None:
    """``MemAvailable`` of ``/proc/meminfo`` (Linux), bytes; None where it cannot be read."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def default_jobs(worker_bytes: int = 0) -> int:
    """Workers for ``--jobs 0``: one per available CPU, and no more than the available memory
    holds at ``worker_bytes`` each (0: no memory bound); at least 1."""
    jobs = available_cpus()
    mem = available_memory_bytes() if worker_bytes > 0 else None
    if mem is not None:
        jobs = min(jobs, max(1, mem // worker_bytes))
    return int(jobs)
