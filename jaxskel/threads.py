"""HOST contiguous row ranges of a vectorised host computation, run in threads, one per core.

numpy, scipy's k-d tree and the BVH walks release the GIL inside their loops, so independent
ranges of rows run side by side; each range's result is its own, so the output is the same
whatever the number of cores.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

__all__ = ["CORES", "WORKERS", "over_rows"]

#: Cores this process may run on.
CORES = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
#: Threads per computation (one per core, at most 8: each range holds its own temporaries).
WORKERS = max(1, min(8, CORES))


def over_rows(fn: Callable[[int, int], object], n: int, minimum: int) -> list:
    """``[fn(lo, hi) for (lo, hi) in ranges]`` over contiguous ranges covering ``0..n``, one per
    thread (up to :data:`WORKERS`, at least ``minimum`` rows each; one range, in this thread,
    below ``2 · minimum``). Exceptions propagate."""
    workers = int(min(WORKERS, max(1, n // max(1, minimum))))
    cuts = [round(i * n / workers) for i in range(workers + 1)]
    ranges = list(zip(cuts[:-1], cuts[1:], strict=True))
    if workers == 1:
        return [fn(*ranges[0])]
    with ThreadPoolExecutor(workers) as pool:
        return list(pool.map(lambda r: fn(*r), ranges))
