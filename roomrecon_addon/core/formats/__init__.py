"""Scan and layout file formats: detection, readers into `Scan`, and writers.

Each format module offers `detect(path) -> str | None` (the format's name when `path` is in
it) and `read(path, options) -> Scan`; most also offer `write(scan, folder)`. `load_scan`
picks the format automatically.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ..errors import ScanFormatError
from ..scan import Scan
from .plausibility import check_camera_positions, check_scan_limits, drop_cut_short_frames


@dataclass(frozen=True)
class ImportOptions:
    """Choices a user makes when importing.

    `story` selects one story of a multi-story RoomPlan file (None: the lowest).
    `usdz_reader` turns a RoomPlan USDZ into wall meshes; it needs Blender, so the
    Blender side passes it in (see roomrecon_addon.blender.usd_roomplan).
    """

    story: int | None = None
    usdz_reader: Callable | None = None


def _format_modules():
    from . import arkit_keyframes, nerfstudio, roomplan, roomrecon_scan, scannet

    # Most specific first: a RoomRecon scan folder may also hold a RoomPlan file.
    return [roomrecon_scan, arkit_keyframes, nerfstudio, scannet, roomplan]


def detect_format(path: Path) -> str:
    """Name of the format of the scan at `path` (a folder, or a layout file)."""
    return _detected(Path(path))[1]


def _detected(path: Path):
    """The format module that reads the scan at `path`, and the format's name."""
    if not path.exists():
        raise ScanFormatError(path, "scan path does not exist")
    for module in _format_modules():
        name = module.detect(path)
        if name:
            return module, name
    raise ScanFormatError(path, "not a recognised scan: expected scan.json, an ARKit keyframe "
                                "export (metadata.json + poses/), transforms.json, a ScanNet "
                                "or 7-Scenes folder, or a RoomPlan .json/.usdz")


def load_scan(path: str | Path, options: ImportOptions | None = None) -> Scan:
    """Read the scan at `path` in whatever supported format it is in."""
    path = Path(path)
    options = options or ImportOptions()
    module, _ = _detected(path)
    scan = module.read(path, options)
    check_scan_limits(scan)
    check_camera_positions(scan)
    scan.warnings.extend(drop_cut_short_frames(scan))
    return scan
