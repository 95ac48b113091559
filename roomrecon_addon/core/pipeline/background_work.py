"""Long computations for the UI's modal operators, polled on each timer tick through one
interface (fraction, text, advance, done, result, error, cancel): BackgroundWork runs in a
worker thread and must make no bpy calls; SteppedWork runs a piece per tick on the main
thread, for work that needs bpy (renders, operators)."""

from __future__ import annotations

import threading
from typing import Callable, Generator

from ..errors import RoomReconError


class Cancelled(RoomReconError):
    """The user cancelled the work."""


class BackgroundWork:
    """Runs `work(progress)` in a daemon thread; poll `done`, then read `result` or `error`."""

    def __init__(self, work: Callable[[Callable[[float, str], None]], object]):
        self.fraction, self.text = 0.0, "Starting"
        self.result, self.error = None, None
        self._cancel = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(work,), daemon=True)
        self._thread.start()

    def _progress(self, fraction: float, text: str) -> None:
        if self._cancel.is_set():
            raise Cancelled("cancelled")
        self.fraction, self.text = fraction, text

    def _run(self, work) -> None:
        try:
            self.result = work(self._progress)
        except Exception as error:  # noqa: BLE001 - handed to the main thread to report
            self.error = error

    @property
    def done(self) -> bool:
        return not self._thread.is_alive()

    def advance(self) -> None:
        """Nothing to do on a tick: the worker thread advances by itself."""

    def cancel(self) -> None:
        """Ask the work to stop at its next progress report."""
        self._cancel.set()

    def wait(self, timeout: float | None = None) -> None:
        self._thread.join(timeout)


class SteppedWork:
    """Runs a generator a step per `advance()` on the caller's thread: each yield is the text
    of the step just done, `count` steps in all; the generator's return value is the result."""

    def __init__(self, steps: Generator[str, None, object], count: int):
        self.fraction, self.text = 0.0, "Starting"
        self.result, self.error, self.done = None, None, False
        self._steps, self._count, self._finished = steps, max(1, count), 0

    def advance(self) -> None:
        """Run the next step, or record the result or the error that ended the steps."""
        if self.done:
            return
        try:
            self.text = next(self._steps)
            self._finished += 1
            self.fraction = min(1.0, self._finished / self._count)
        except StopIteration as finished:
            self.result, self.done = finished.value, True
        except Exception as error:  # noqa: BLE001 - handed to the operator to report
            self.error, self.done = error, True

    def cancel(self) -> None:
        """Stop before the next step; the generator's cleanup runs now."""
        self._steps.close()
        self.error, self.done = Cancelled("cancelled"), True
