"""Launches split over the CPU's cores.

Warp's CPU backend runs every thread of a launch on one core, and releases the GIL while the kernel
runs. A launch whose threads each write only their own outputs (a query's neighbours, a pose's
normal-equation row) can therefore be cut into chunks over the thread index and the chunks run on
Python threads, one a core. Each output entry is still computed by one thread, in the same order, so
the result is the same to the bit for any number of chunks. On CUDA it stays one launch.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

CHUNKS_PER_CORE = 4

_pool: ThreadPoolExecutor | None = None


def cpu_cores() -> int:
    """The cores this process may run on, at most ``OMP_NUM_THREADS`` where that is set
    (``growsplat batch`` gives each worker its share of the cores that way, batch.worker_specs)."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # no affinity on this platform
        cores = os.cpu_count() or 1
    limit = os.environ.get("OMP_NUM_THREADS", "")
    if limit.isdigit() and int(limit) > 0:
        cores = min(cores, int(limit))
    return max(1, cores)


def chunks(count: int, parts: int, min_chunk: int) -> list[tuple[int, int]]:
    """[lo, hi) ranges covering [0, count): ``parts`` or fewer, none shorter than ``min_chunk``
    (one range when ``count`` is below 2 * ``min_chunk``)."""
    parts = max(1, min(parts, count // max(1, min_chunk)))
    bounds = [count * i // parts for i in range(parts + 1)]
    return [(lo, hi) for lo, hi in zip(bounds[:-1], bounds[1:]) if hi > lo]


def over_chunks(count: int, is_cuda: bool, launch: Callable[[int, int], None], min_chunk: int = 1) -> None:
    """``launch(lo, hi)`` over chunks of the thread range [0, count) (module doc): one call on CUDA;
    on the CPU CHUNKS_PER_CORE chunks a core (the threads' work varies along the range: a dense
    region's queries cost more), each at least ``min_chunk`` threads (a chunk's start costs ~0.1 ms).
    ``launch`` must write only outputs of its own threads."""
    ranges = [(0, count)] if is_cuda else chunks(count, CHUNKS_PER_CORE * cpu_cores(), min_chunk)
    if len(ranges) == 1:
        launch(*ranges[0])
        return
    global _pool
    if _pool is None:
        _pool = ThreadPoolExecutor(cpu_cores(), thread_name_prefix="warp-cpu")
    for future in [_pool.submit(launch, lo, hi) for lo, hi in ranges]:
        future.result()
