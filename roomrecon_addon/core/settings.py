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


def setting(default, help_text: str):
    """A settings field with the one-line help that the UI shows as its tooltip."""
    return field(default=default, metadata={"help": help_text})


@dataclass
class ImportSettings:
    """How a scan is read and shown."""

    story: int = setting(-1, "RoomPlan story to import; -1 takes the lowest")
    create_cameras: bool = setting(False, "Add a camera object per frame")
    import_mesh: bool = setting(True, "Add the scan's own mesh when it has one")


@dataclass
class MeshSettings:
    """Capturing (TSDF fusion) and mesh processing: the paper's section 3.3-3.4 parameters."""

    voxel_size: float = setting(0.02, "TSDF voxel size (m)")
    truncation_voxels: float = setting(4.0, "TSDF truncation distance, in voxels")
    depth_max: float = setting(4.0, "Depth beyond this is not fused (m)")
    simplify_ratio: float = setting(0.5, "QEM simplification keeps this share of the faces")
    filter_distance: float = setting(0.05, "Faces this close to a layout plane are removed (m)")
    normal_band: float = setting(0.10, "Faces up to this far from a plane are removed when "
                                       "their normal is aligned with it (m)")
    normal_angle_deg: float = setting(10.0, "Aligned: the face normal within this angle of "
                                            "the plane's (degrees)")
    loop_filter: bool = setting(True, "Remove faces outside the wall loop (or hull) and "
                                      "outside the floor-to-ceiling range")
    wall_points_per_metre: float = setting(5.0, "Remeshing grid density on walls (per metre)")
    floor_grid: int = setting(15, "Floor and ceiling grid points per side of the bounding box")
    separate_objects: bool = setting(False, "Also make one object per semantic group")

    def processing(self):
        """The typed settings of the core mesh-processing functions."""
        from .fusion import FusionSettings
        from .mesh_filtering import FilterSettings
        from .mesh_processing import MeshProcessingSettings
        from .remeshing import RemeshSettings

        return MeshProcessingSettings(
            FusionSettings(self.voxel_size, self.truncation_voxels, self.depth_max,
                           self.simplify_ratio),
            FilterSettings(self.filter_distance, self.normal_band, self.normal_angle_deg,
                           self.loop_filter),
            RemeshSettings(self.wall_points_per_metre, self.floor_grid))


@dataclass
class Settings:
    """Every step's settings."""

    import_: ImportSettings = field(default_factory=ImportSettings)
    mesh: MeshSettings = field(default_factory=MeshSettings)

    SECTIONS = {"import": "import_", "mesh": "mesh"}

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
