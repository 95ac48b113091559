"""Work in a worker thread: its result, its error, its progress and cancelling it."""

import threading

import pytest

from roomrecon_addon.core.pipeline.background_work import BackgroundWork, Cancelled, SteppedWork


def test_the_result_and_the_last_progress_come_back():
    def work(progress):
        for step in range(5):
            progress(step / 5, f"step {step}")
        return "done"

    job = BackgroundWork(work)
    job.wait(10)
    assert job.done and job.result == "done" and job.error is None
    assert (job.fraction, job.text) == (0.8, "step 4")


def test_an_error_is_kept_for_the_main_thread():
    job = BackgroundWork(lambda progress: 1 / 0)
    job.wait(10)
    assert isinstance(job.error, ZeroDivisionError) and job.result is None


def test_cancelling_stops_the_work_at_its_next_progress_call():
    started, release = threading.Event(), threading.Event()

    def work(progress):
        started.set()
        release.wait(10)
        progress(0.5, "half way")
        return "finished anyway"

    job = BackgroundWork(work)
    started.wait(10)
    job.cancel()
    release.set()
    job.wait(10)
    assert isinstance(job.error, Cancelled) and job.result is None
    with pytest.raises(Cancelled):
        raise job.error


def test_stepped_work_runs_one_step_per_advance_and_keeps_the_result():
    def steps():
        for name in ("wall", "floor"):
            yield f"{name} done"
        return "room"

    job = SteppedWork(steps(), 2)
    job.advance()
    assert (job.text, job.fraction, job.done) == ("wall done", 0.5, False)
    job.advance()
    job.advance()
    assert (job.done, job.result, job.error) == (True, "room", None)


def test_cancelled_stepped_work_runs_its_cleanup_and_says_cancelled():
    cleaned = []

    def steps():
        try:
            yield "first"
            yield "second"
        finally:
            cleaned.append(True)

    job = SteppedWork(steps(), 2)
    job.advance()
    job.cancel()
    assert job.done and isinstance(job.error, Cancelled) and cleaned == [True]
