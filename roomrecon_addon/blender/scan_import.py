"""The import step on the Blender side: read a scan, then show it in a RoomRecon collection.

Both the operator and batch/run.py call `import_scan`; the reading itself is core's.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import bpy

from ..core.errors import ScanFormatError
from ..core.formats import ImportOptions, load_scan
from ..core.scan import Scan
from ..core.settings import ImportSettings
from . import scene_building
from .datablocks import undone_on_error
from .usd_roomplan import read_usdz_meshes

#: The files a user may pick in a file browser that stand for their whole folder.
FOLDER_INDEX_FILES = ("scan.json", "transforms.json", "metadata.json")


@dataclass
class ImportResult:
    """What the import produced: the scan and the collection holding its objects."""

    scan: Scan
    collection: bpy.types.Collection


def resolve_scan_path(path: str | Path) -> Path:
    """The scan a picked path stands for: an index file means its folder."""
    path = Path(bpy.path.abspath(str(path))) if str(path).startswith("//") else Path(path)
    if path.is_file() and path.name in FOLDER_INDEX_FILES:
        return path.parent
    return path


def read_scan(path: Path, settings: ImportSettings) -> Scan:
    """Read any supported scan, with Blender's USD importer available for RoomPlan USDZ; its
    layout replaced by the one in `settings.layout_path` when that is set."""
    story = None if settings.story < 0 else settings.story
    options = ImportOptions(story=story, usdz_reader=read_usdz_meshes)
    scan = load_scan(path, options)
    if settings.layout_path:
        layout_path = Path(settings.layout_path)
        layout = load_scan(layout_path, options).layout
        if layout is None:
            raise ScanFormatError(layout_path, "holds no room layout")
        scan.layout = layout
        scan.warnings.append(f"layout taken from {layout_path}")
    return scan


def import_scan(scene: bpy.types.Scene, path: str | Path, settings: ImportSettings,
                progress: Callable[[float, str], None] = lambda fraction, text: None
                ) -> ImportResult:
    """Read the scan at `path` and build its objects; on failure the file is left unchanged."""
    progress(0.0, "Reading scan")
    scan = read_scan(resolve_scan_path(path), settings)
    with undone_on_error():
        collection = scene_building.new_collection(scene, scene_building.COLLECTION_NAME)
        if scan.layout is not None:
            progress(0.3, "Building layout planes")
            scene_building.layout_objects(scan.layout, collection)
        if settings.import_mesh and scan.mesh_path is not None:
            progress(0.4, "Importing the scan mesh")
            scene_building.scan_mesh_object(scan.mesh_path, scan.mesh_y_up, collection)
        if settings.create_cameras and scan.frames:
            cameras = scene_building.new_collection(scene, "Cameras", collection)
            for number, frame in enumerate(scan.frames):
                progress(0.5 + 0.5 * number / len(scan.frames), f"Camera {frame.name}")
                scene_building.camera_object(frame, cameras)
        scene_building.replace_earlier_imports(scene, collection)
    progress(1.0, "Imported")
    return ImportResult(scan, collection)
