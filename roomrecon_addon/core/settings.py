"""The pipeline's settings in one place: the UI, batch mode and the tests all read these.

Defaults are the paper's parameters where it gives one. A settings.json for batch mode
holds any subset, by section: {"import": {"story": 1, "create_cameras": false}}.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

from .errors import ScanFormatError


@dataclass
class ImportSettings:
    """How a scan is read and shown."""

    story: int = -1
    """RoomPlan story to import; -1 takes the lowest."""
    create_cameras: bool = False
    """Add a camera object per frame."""
    import_mesh: bool = True
    """Add the scan's own mesh when it has one."""


@dataclass
class Settings:
    """Every step's settings."""

    import_: ImportSettings = field(default_factory=ImportSettings)

    SECTIONS = {"import": "import_"}

    def to_document(self) -> dict:
        """The settings as a JSON-ready dict keyed by section name."""
        return {name: dataclasses.asdict(getattr(self, attr))
                for name, attr in self.SECTIONS.items()}


def load_settings(path: Path | None) -> Settings:
    """Settings from a settings.json (any subset), the defaults for the rest."""
    settings = Settings()
    if path is None:
        return settings
    from .formats.jsondoc import load_json

    document = load_json(Path(path))
    if not isinstance(document, dict):
        raise ScanFormatError(path, "settings must be a JSON object of sections")
    for name, values in document.items():
        if name not in Settings.SECTIONS:
            raise ScanFormatError(path, f"unknown settings section {name!r}; "
                                        f"known: {sorted(Settings.SECTIONS)}")
        section = getattr(settings, Settings.SECTIONS[name])
        _apply(section, values, path, name)
    return settings


def _apply(section, values, path: Path, name: str) -> None:
    if not isinstance(values, dict):
        raise ScanFormatError(path, f"settings section {name!r} must be an object")
    fields = {f.name: f for f in dataclasses.fields(section)}
    for key, value in values.items():
        if key not in fields:
            raise ScanFormatError(path, f"unknown setting {name}.{key}; known: {sorted(fields)}")
        expected = type(getattr(section, key))
        if expected is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if type(value) is not expected:
            raise ScanFormatError(path, f"setting {name}.{key} must be {expected.__name__}")
        setattr(section, key, value)
