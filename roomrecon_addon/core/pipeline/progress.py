"""How long work reports its progress: a callable of (fraction done 0..1, what it is doing)."""

from __future__ import annotations

from typing import Callable

Progress = Callable[[float, str], None]


def no_progress(fraction: float, text: str) -> None:
    """A Progress that reports nowhere."""
