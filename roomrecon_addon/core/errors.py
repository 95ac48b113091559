"""The error types of RoomRecon: each names the file and the problem."""

from __future__ import annotations

from pathlib import Path


class RoomReconError(Exception):
    """Base of every error RoomRecon raises on purpose (bad input, impossible settings)."""


class ScanFormatError(RoomReconError):
    """A scan or layout file is missing, malformed or inconsistent.

    The message always starts with the offending file, so a user can find and fix it.
    """

    def __init__(self, path: str | Path | None, problem: str):
        self.path = None if path is None else Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}" if self.path is not None else problem)


class LayoutError(ScanFormatError):
    """A room layout is geometrically invalid (too few walls, zero-area walls, ...)."""


class MissingDependencyError(RoomReconError):
    """An optional package that a feature needs is not installed."""
