"""Thread-parallel maps for work that releases the GIL (OpenCV decoding and tracking, large
numpy operations): texturing runs on a phone-scan-sized workload where two to four cores
make a difference."""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from typing import Callable, Iterable, TypeVar

Item = TypeVar("Item")
Result = TypeVar("Result")

#: More threads than this gains nothing on the per-photo work, and costs memory.
MAX_WORKERS = 4


def worker_count() -> int:
    """Threads to use: the machine's cores, at most MAX_WORKERS."""
    return max(1, min(MAX_WORKERS, os.cpu_count() or 1))


def parallel_map(function: Callable[[Item], Result], items: Iterable[Item]) -> list[Result]:
    """`function` over `items` in a thread pool, results in order; exceptions propagate."""
    items = list(items)
    if len(items) < 2 or worker_count() == 1:
        return [function(item) for item in items]
    with ThreadPoolExecutor(max_workers=worker_count()) as pool:
        return list(pool.map(function, items))
