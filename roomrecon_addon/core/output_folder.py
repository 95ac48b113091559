"""A run's output folder, whole or unchanged: the run writes into a fresh staging folder beside
OUT, and only a run that succeeds replaces OUT's contents with it (as a build tool publishes a
finished artefact). A failed, interrupted or killed run leaves OUT as it was."""

from __future__ import annotations

import os
import secrets
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

#: The file every finished run leaves in OUT; a folder holding it may be replaced by a new run.
RUN_MARKER = "report.json"


def check_replaceable(out: Path) -> None:
    """ValueError unless OUT is new, empty, or an earlier run's output (it holds report.json):
    a run replaces OUT's contents, so it must never be a folder of the user's own files."""
    if not out.exists():
        return
    if not out.is_dir():
        raise ValueError(f"{out}: the output folder is a file")
    if any(out.iterdir()) and not (out / RUN_MARKER).is_file():
        raise ValueError(f"{out}: the output folder holds files that are not a RoomRecon run's "
                         f"(no {RUN_MARKER}); give a new or empty folder")


@contextmanager
def staged(out: Path) -> Iterator[Path]:
    """A fresh, hidden folder beside OUT (the same file system, so publishing is a rename) to
    write a run into; it is removed on leaving unless `publish` has moved it to OUT."""
    check_replaceable(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = out.parent / f".{out.name}.partial-{os.getpid()}-{secrets.token_hex(4)}"
    staging.mkdir()  # with the user's umask, which the published OUT keeps (mkdtemp: 0700)
    try:
        yield staging
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def publish(staging: Path, out: Path) -> None:
    """Replace OUT's contents with the finished run in `staging`: two renames, then the earlier
    run is deleted."""
    check_replaceable(out)
    previous = None
    if out.exists():
        previous = Path(tempfile.mkdtemp(prefix=f".{out.name}.previous-", dir=out.parent))
        out.rename(previous / out.name)
    staging.rename(out)
    if previous is not None:
        shutil.rmtree(previous, ignore_errors=True)


def relocated(document: Any, staging: Path, out: Path) -> Any:
    """A JSON document with every path string under `staging` moved to the same place under
    OUT, for a report written before its folder is published."""
    if isinstance(document, dict):
        return {key: relocated(value, staging, out) for key, value in document.items()}
    if isinstance(document, list):
        return [relocated(value, staging, out) for value in document]
    if isinstance(document, str):
        prefix = str(staging)
        if document == prefix or document.startswith(prefix + os.sep):
            return str(out) + document[len(prefix):]
    return document
