"""Reading JSON documents so that every malformation becomes a ScanFormatError, and writing
them whole or not at all."""

from __future__ import annotations

import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

from ..errors import ScanFormatError


def load_json(path: Path) -> Any:
    """Parse a JSON file, naming the file in the error when it is missing or invalid."""
    if not path.is_file():
        raise ScanFormatError(path, "file is missing")
    try:
        with open(path, "rb") as handle:
            return json.loads(handle.read().decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ScanFormatError(path, f"not UTF-8 text ({exc.reason})") from None
    except json.JSONDecodeError as exc:
        raise ScanFormatError(path, f"bad JSON at line {exc.lineno} column {exc.colno}: "
                                    f"{exc.msg}") from None
    except RecursionError:
        raise ScanFormatError(path, "bad JSON: nested too deeply") from None
    except ValueError as exc:
        raise ScanFormatError(path, f"bad JSON: {exc}") from None


@contextmanager
def malformed_as_format_error(path: Path, what: str) -> Iterator[None]:
    """Turn a structural surprise while reading `what` into a ScanFormatError for `path`."""
    try:
        yield
    except ScanFormatError:
        raise
    except KeyError as exc:
        raise ScanFormatError(path, f"{what}: missing key {exc}") from None
    except (TypeError, ValueError, IndexError, AttributeError, OverflowError) as exc:
        raise ScanFormatError(path, f"{what}: malformed ({exc})") from None


def require(mapping: Any, key: str, path: Path, kind: type | tuple[type, ...] = object) -> Any:
    """mapping[key], raising ScanFormatError when it is absent or of the wrong type."""
    if not isinstance(mapping, dict):
        raise ScanFormatError(path, f"expected a JSON object holding {key!r}")
    if key not in mapping:
        raise ScanFormatError(path, f"missing key {key!r}")
    value = mapping[key]
    if kind is float:
        kind = (int, float)
    if not isinstance(value, kind) or (isinstance(value, bool) and kind is not bool):
        raise ScanFormatError(path, f"{key!r} has the wrong type ({type(value).__name__})")
    return value


def write_json(path: Path, document: Any) -> None:
    """Write a JSON document whole or not at all: to a temporary file beside `path`, then
    renamed over it, so a full disk or an interruption never leaves a truncated file. An
    OSError names `path`."""
    path = Path(path)
    text = json.dumps(document, indent=1)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.",
                                         suffix=".partial")
    try:
        with os.fdopen(handle, "w", encoding="utf-8") as stream:
            stream.write(text)
        os.replace(temporary, path)
    except BaseException as error:
        Path(temporary).unlink(missing_ok=True)
        if isinstance(error, OSError):
            raise OSError(error.errno, f"{path}: could not be written ({error.strerror})") \
                from None
        raise
