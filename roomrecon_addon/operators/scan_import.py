"""roomrecon.import_scan: pick a scan folder or layout file and show it in the scene."""

from pathlib import Path

import bpy
from bpy_extras.io_utils import ImportHelper

from ..blender.pipeline import RunOptions, prepare_step, scene_settings, scene_state
from ..core.pipeline.timing import StepClock
from ..core.settings import ImportSettings
from ..properties import ImportSettingsProperties
from . import register_classes_factory
from .progress import run_step


class ROOMRECON_OT_import_scan(ImportSettingsProperties, bpy.types.Operator, ImportHelper):
    """Import a scan (RoomRecon, ARKit, nerfstudio, ScanNet, 7-Scenes) or a RoomPlan layout"""

    bl_idname = "roomrecon.import_scan"
    bl_label = "Import Scan"
    step = "import"
    bl_options = {"REGISTER", "UNDO"}

    filter_glob: bpy.props.StringProperty(default="*.json;*.usdz", options={"HIDDEN"})
    filter_folder: bpy.props.BoolProperty(default=True, options={"HIDDEN"})

    def invoke(self, context, event):
        self._take_scene_settings(context.scene.roomrecon)
        return ImportHelper.invoke(self, context, event)

    def execute(self, context):
        self._take_scene_settings(context.scene.roomrecon)
        settings = self.import_settings()
        scan = run_step(self, context, lambda progress: pipeline_import(
            context.scene, settings, Path(self.filepath), progress))
        if scan is None:
            return {"CANCELLED"}
        store_import(context.scene.roomrecon, scan, settings, self.filepath)
        for warning in scan.warnings:
            self.report({"WARNING"}, warning)
        self.report({"INFO"}, context.scene.roomrecon.import_status)
        return {"FINISHED"}

    def _take_scene_settings(self, props) -> None:
        """Import settings not given to the operator come from the scene (the panel's)."""
        for name in ("story", "create_cameras", "import_mesh", "layout_path"):
            if not self.properties.is_property_set(name):
                setattr(self, name, getattr(props, name))


def pipeline_import(scene, settings: ImportSettings, path: Path, progress):
    """The pipeline's import step on the scene (main thread): the scan read and shown, the
    scene's earlier results forgotten. Returns the scan."""
    everything = scene_settings(scene)
    everything.import_ = settings
    prepared = prepare_step("import", scene, scene_state(scene), everything, StepClock(),
                            RunOptions(path))
    scan = prepared.work(progress)
    prepared.apply(scan)
    return scan


def store_import(props, scan, settings: ImportSettings, filepath: str) -> None:
    """Remember the imported scan and its figures on the scene for the panel and the later
    steps."""
    props.scan_path = str(scan.root if scan.frames else filepath)
    props.scan_format = scan.format
    props.set_import_settings(settings)
    props.frame_count = len(scan.frames)
    props.scan_has_mesh = scan.mesh_path is not None
    layout = scan.layout
    props.wall_count = len(layout.walls) if layout else 0
    props.closed = bool(layout and layout.closed)
    if layout is not None:
        props.floor_height, props.ceiling_height = layout.floor_height, layout.ceiling_height
    props.import_status = (f"{scan.format}: {len(scan.frames)} frames, "
                           f"{props.wall_count} walls"
                           + (" (closed)" if props.closed else " (open)" if layout else
                              ": Process Mesh estimates the layout"))


classes = (ROOMRECON_OT_import_scan,)

register, unregister = register_classes_factory(classes)
