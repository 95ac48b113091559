"""Scene-level RoomRecon state: the imported scan's path, settings and result figures."""

import dataclasses

import bpy

from ..blender.step_status import mark_settings_changed
from ..core.pipeline.steps import STATES, STEPS
from ..core.settings import (AcquisitionSettings, ImportSettings, MeshSettings,
                             Plane2ImageSettings, TexturingSettings)


def _blender_property(field: dataclasses.Field, update):
    """A bpy property mirroring one settings field: its type, default and help."""
    label = field.name.replace("_deg", "").replace("_", " ").title()
    common = {"name": label, "default": field.default,
              "description": field.metadata.get("help", ""), "update": update}
    if field.metadata.get("choices"):
        items = [(choice, choice, "") for choice in field.metadata["choices"]]
        return bpy.props.EnumProperty(items=items, **common)
    if field.type in (bool, "bool"):
        return bpy.props.BoolProperty(**common)
    if field.type in (int, "int"):
        return bpy.props.IntProperty(**common)
    if field.type in (str, "str"):
        return bpy.props.StringProperty(**common)
    return bpy.props.FloatProperty(precision=3, **common)


def settings_group(settings_type: type, name: str, step: str) -> type:
    """A PropertyGroup with one property per field of a core settings dataclass; changing
    one makes `step` and the later steps stale."""
    fields = dataclasses.fields(settings_type)

    def changed(self, context) -> None:
        mark_settings_changed(context.scene, step)

    def to_settings(self):
        return settings_type(**{f.name: getattr(self, f.name) for f in fields})

    def from_settings(self, settings) -> None:
        for f in fields:
            setattr(self, f.name, getattr(settings, f.name))

    return type(name, (bpy.types.PropertyGroup,), {
        "__annotations__": {f.name: _blender_property(f, changed) for f in fields},
        "__doc__": settings_type.__doc__, "to_settings": to_settings,
        "from_settings": from_settings})


RoomReconMeshSettings = settings_group(MeshSettings, "RoomReconMeshSettings", "mesh")
RoomReconCaptureSettings = settings_group(AcquisitionSettings, "RoomReconCaptureSettings",
                                          "capture")
RoomReconTexturingSettings = settings_group(TexturingSettings, "RoomReconTexturingSettings",
                                            "texturing")
RoomReconPlane2ImageSettings = settings_group(Plane2ImageSettings,
                                              "RoomReconPlane2ImageSettings", "plane2image")
_STATE_ITEMS = [(state, state.title(), "") for state in STATES]
RoomReconStepStates = type("RoomReconStepStates", (bpy.types.PropertyGroup,), {
    "__doc__": "Each pipeline step's state: not run, done, stale or failed.",
    "__annotations__": {step: bpy.props.EnumProperty(name=label, items=_STATE_ITEMS)
                        for step, label in STEPS.items()}})


class ImportSettingsProperties:
    """The import settings as Blender properties, shared by the operator and the Scene."""

    story: bpy.props.IntProperty(name="Story", default=-1, min=-1,
                                 description="RoomPlan story to import (-1: the lowest)")
    create_cameras: bpy.props.BoolProperty(name="Cameras", default=False,
                                           description="Add a camera object per frame")
    import_mesh: bpy.props.BoolProperty(name="Scan Mesh", default=True,
                                        description="Add the scan's own mesh when it has one")

    layout_path: bpy.props.StringProperty(
        name="Layout", subtype="FILE_PATH",
        description="Take the layout from this file instead (RoomPlan JSON or USDZ, or a "
                    "RoomRecon layout.json); empty: the scan's own")

    def import_settings(self) -> ImportSettings:
        """These properties as core settings."""
        return ImportSettings(self.story, self.create_cameras, self.import_mesh,
                              bpy.path.abspath(self.layout_path) if self.layout_path else "")

    def set_import_settings(self, settings: ImportSettings) -> None:
        """Copy core settings into these properties."""
        self.story, self.create_cameras = settings.story, settings.create_cameras
        self.import_mesh = settings.import_mesh
        self["layout_path"] = settings.layout_path  # as imported: not a change to mark stale


class RoomReconSceneProperties(ImportSettingsProperties, bpy.types.PropertyGroup):
    """Stored on each Scene as `scene.roomrecon`."""

    layout_path: bpy.props.StringProperty(
        name="Layout", subtype="FILE_PATH",
        description="Take the layout from this file instead (RoomPlan JSON or USDZ, or a "
                    "RoomRecon layout.json); empty: the scan's own",
        update=lambda self, context: mark_settings_changed(context.scene, "import"))

    scan_path: bpy.props.StringProperty(name="Scan", subtype="FILE_PATH",
                                        description="The imported scan folder or layout file")
    scan_format: bpy.props.StringProperty(name="Format")
    frame_count: bpy.props.IntProperty(name="Frames")
    wall_count: bpy.props.IntProperty(name="Walls")
    closed: bpy.props.BoolProperty(name="Closed")
    floor_height: bpy.props.FloatProperty(name="Floor", unit="LENGTH")
    ceiling_height: bpy.props.FloatProperty(name="Ceiling", unit="LENGTH")
    import_status: bpy.props.StringProperty(name="Status")
    mesh: bpy.props.PointerProperty(type=RoomReconMeshSettings)
    mesh_status: bpy.props.StringProperty(name="Mesh Status")
    capture: bpy.props.PointerProperty(type=RoomReconCaptureSettings)
    capture_status: bpy.props.StringProperty(name="Capture Status")
    recaptured_path: bpy.props.StringProperty(name="Photos", subtype="DIR_PATH",
                                              description="Folder of photos taken along the plan")
    texturing: bpy.props.PointerProperty(type=RoomReconTexturingSettings)
    plane2image: bpy.props.PointerProperty(type=RoomReconPlane2ImageSettings)
    plane2image_status: bpy.props.StringProperty(name="Plane2Image Status")
    steps: bpy.props.PointerProperty(type=RoomReconStepStates)
    export_status: bpy.props.StringProperty(name="Export Status")
    export_path: bpy.props.StringProperty(
        name="Export To", subtype="FILE_PATH",
        description="The .glb Run All exports to; empty: <scan>_roomrecon/room.glb beside the "
                    "scan")
    texturing_status: bpy.props.StringProperty(name="Texturing Status")


classes = (RoomReconMeshSettings, RoomReconCaptureSettings, RoomReconTexturingSettings,
           RoomReconPlane2ImageSettings, RoomReconStepStates, RoomReconSceneProperties)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register() -> None:
    """Register the property group and attach it to every Scene."""
    _register_classes()
    bpy.types.Scene.roomrecon = bpy.props.PointerProperty(type=RoomReconSceneProperties)


def unregister() -> None:
    """Detach the Scene property, then unregister the group."""
    del bpy.types.Scene.roomrecon
    _unregister_classes()
