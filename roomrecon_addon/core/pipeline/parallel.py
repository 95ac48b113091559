"""Thread-parallel maps for work that releases the GIL (OpenCV decoding and tracking, large
numpy operations): texturing runs on a phone-scan-sized workload where two to four cores
make a difference."""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from typing import Callable, Iterable, Iterator, TypeVar

Item = TypeVar("Item")
Result = TypeVar("Result")

#: More threads than this gains nothing on the per-photo work, and costs memory.
MAX_WORKERS = 4


def worker_count() -> int:
    """Threads to use: the machine's cores, at most MAX_WORKERS."""
    return max(1, min(MAX_WORKERS, os.cpu_count() or 1))


def parallel_map(function: Callable[[Item], Result], items: Iterable[Item],
                 on_done: Callable[[int, Item], None] | None = None) -> list[Result]:
    """`function` over `items` in a thread pool, results in order; exceptions propagate.
    `on_done(count, item)` is told of each finished item (count: how many are done so far),
    one call at a time: for progress reports."""
    items = list(items)
    done, lock = [0], threading.Lock()

    def run(item: Item) -> Result:
        result = function(item)
        if on_done is not None:
            with lock:
                done[0] += 1
                on_done(done[0], item)
        return result

    if len(items) < 2 or worker_count() == 1:
        return [run(item) for item in items]
    with ThreadPoolExecutor(max_workers=worker_count()) as pool:
        return list(pool.map(run, items))


@contextmanager
def single_threaded_blas() -> Iterator[None]:
    """BLAS (the OpenBLAS under numpy and scipy) on one thread while the block runs.

    Pose refinement does many small matrix products, from its own threads: OpenBLAS's threads
    gain nothing on them, and while idle they spin on the cores that OpenCV and the other
    threads need (on two cores: a third of the run spent in the kernel, 1.4x slower).
    Without threadpoolctl (an add-on install may lack it) BLAS keeps its threads.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        yield
        return
    with threadpool_limits(limits=1, user_api="blas"):
        yield
