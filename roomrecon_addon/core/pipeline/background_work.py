"""Long computations in a worker thread, for the UI's modal operators: progress is passed
back through a shared state, and a cancel request stops the work at its next progress call.
The work must make no bpy calls."""

from __future__ import annotations

import threading
from typing import Callable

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

    def cancel(self) -> None:
        """Ask the work to stop at its next progress report."""
        self._cancel.set()

    def wait(self, timeout: float | None = None) -> None:
        self._thread.join(timeout)
