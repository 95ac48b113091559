"""The thread-parallel map the texturing steps share."""

from __future__ import annotations

import time

import pytest

from roomrecon_addon.core.pipeline.parallel import parallel_map


def test_results_keep_their_order_and_every_item_is_reported_done_once():
    reports = []

    def slow_square(value: int) -> int:
        time.sleep(0.002 * (5 - value % 5))
        return value * value

    results = parallel_map(slow_square, range(10), lambda count, item: reports.append(
        (count, item)))
    assert results == [value * value for value in range(10)]
    assert [count for count, _ in reports] == list(range(1, 11))
    assert sorted(item for _, item in reports) == list(range(10))


def test_an_exception_in_an_item_reaches_the_caller():
    def fails_on_three(value: int) -> int:
        if value == 3:
            raise ValueError("three")
        return value

    with pytest.raises(ValueError, match="three"):
        parallel_map(fails_on_three, range(6))


def test_blas_runs_on_one_thread_inside_the_block_and_as_before_after_it():
    threadpoolctl = pytest.importorskip("threadpoolctl")
    import numpy  # noqa: F401  (loads the OpenBLAS whose threads are limited)

    from roomrecon_addon.core.pipeline.parallel import single_threaded_blas

    def blas_threads() -> list[int]:
        return [pool["num_threads"] for pool in threadpoolctl.threadpool_info()
                if pool["user_api"] == "blas"]

    before = blas_threads()
    with single_threaded_blas():
        assert blas_threads() and set(blas_threads()) == {1}
    assert blas_threads() == before
