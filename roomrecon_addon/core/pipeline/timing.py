"""Per-step timings in milliseconds, with an optional listener for progress lines."""

from __future__ import annotations

import time
from contextlib import contextmanager
from typing import Callable, Iterator


class StepClock:
    """Times named steps; `listener(name, milliseconds or None, part)` hears starts and ends."""

    def __init__(self, listener: Callable[[str, float | None, str | None], None] | None = None):
        self.timings_ms: dict[str, float] = {}
        self._listener = listener

    @contextmanager
    def step(self, name: str, part: str | None = None) -> Iterator[None]:
        """Time the block as `name` (adding to earlier time under the same name); `part` says
        which part of the step it is, for the listener (e.g. "showing the result")."""
        if self._listener:
            self._listener(name, None, part)
        start = time.perf_counter()
        try:
            yield
        finally:
            elapsed = (time.perf_counter() - start) * 1000.0
            self.timings_ms[name] = round(self.timings_ms.get(name, 0.0) + elapsed, 3)
            if self._listener:
                self._listener(name, elapsed, part)
