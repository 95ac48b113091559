"""RoomRecon's Blender properties, which the operators and the panels both use: the Scene's
`roomrecon` (the imported scan's path, each step's settings, states and result figures) and
`roomrecon_post_texturing` (ImageMode and SampleMode, whose parameters re-tile a plane live)."""

import dataclasses
from pathlib import Path
from typing import Callable

import bpy

from .blender.plane_images import is_plane_image
from .blender.post_texturing import preview_sample
from .blender.step_status import mark_settings_changed
from .core.errors import RoomReconError
from .core.pipeline.steps import STATES, STEPS
from .core.post_texturing.sample_mode import SampleSettings
from .core.settings import (FILE_FORMAT_EXTENSIONS, INPAINT_METHOD_CHOICES,
                            AcquisitionSettings, ExportSettings, ImportSettings, MeshSettings,
                            Plane2ImageSettings, TexturingSettings)


def enum_items(choices: dict[str, tuple[str, str]]) -> list[tuple[str, str, str]]:
    """Blender enum items of a setting's choices: (id, label, description) each."""
    return [(name, label, description) for name, (label, description) in choices.items()]


#: How a settings unit shows in the N-panel: the property's unit or subtype, and a suffix of
#: the label where Blender has no unit (angles are kept in degrees, as the settings are).
_UNIT_DISPLAY = {"m": ({"unit": "LENGTH"}, ""), "deg": ({}, " (°)"),
                 "share": ({"subtype": "FACTOR"}, ""), "px": ({"subtype": "PIXEL"}, ""),
                 "": ({}, "")}


def property_label(name: str) -> str:
    """A settings field's name as a Title Case label, without its unit suffix."""
    for suffix in ("_deg", "_m", "_px"):
        if name.endswith(suffix):
            name = name[:-len(suffix)]
    return name.replace("_", " ").title()


def _blender_property(field: dataclasses.Field, update):
    """A bpy property mirroring one settings field: its type, default, label, help, unit and
    the limits batch mode enforces too."""
    unit = field.metadata.get("unit", "")
    options, suffix = _UNIT_DISPLAY[unit]
    label = field.metadata.get("label") or property_label(field.name)
    common = {"name": label + suffix, "default": field.default,
              "description": field.metadata.get("help", ""), "update": update}
    if field.metadata.get("choices"):
        return bpy.props.EnumProperty(items=enum_items(field.metadata["choices"]), **common)
    if field.type in (bool, "bool"):
        return bpy.props.BoolProperty(**common)
    if field.type in (str, "str"):
        return bpy.props.StringProperty(**common)
    limits = field.metadata.get("limits")
    if limits is not None:
        common.update(min=limits[0], max=limits[1])
    if field.type in (int, "int"):
        return bpy.props.IntProperty(**common, **({"subtype": "PIXEL"} if unit == "px" else {}))
    return bpy.props.FloatProperty(precision=3, **common, **options)


def settings_group(settings_type: type, name: str, step: str,
                   also: dict[str, Callable] | None = None) -> type:
    """A PropertyGroup with one property per field of a core settings dataclass; changing
    one makes `step` and the later steps stale, and runs its callback in `also`, if any."""
    fields = dataclasses.fields(settings_type)

    def changed(self, context) -> None:
        mark_settings_changed(context.scene, step)

    def update(f: dataclasses.Field):
        extra = (also or {}).get(f.name)
        if extra is None:
            return changed

        def both(self, context) -> None:
            changed(self, context)
            extra(self, context)
        return both

    def to_settings(self):
        return settings_type(**{f.name: getattr(self, f.name) for f in fields})

    def from_settings(self, settings) -> None:
        for f in fields:
            setattr(self, f.name, getattr(settings, f.name))

    return type(name, (bpy.types.PropertyGroup,), {
        "__annotations__": {f.name: _blender_property(f, update(f)) for f in fields},
        "__doc__": settings_type.__doc__, "to_settings": to_settings,
        "from_settings": from_settings})


RoomReconMeshSettings = settings_group(MeshSettings, "RoomReconMeshSettings", "mesh")
RoomReconCaptureSettings = settings_group(AcquisitionSettings, "RoomReconCaptureSettings",
                                          "capture")
RoomReconTexturingSettings = settings_group(TexturingSettings, "RoomReconTexturingSettings",
                                            "texturing")
RoomReconPlane2ImageSettings = settings_group(Plane2ImageSettings,
                                              "RoomReconPlane2ImageSettings", "plane2image")


def with_format_extension(path: str, file_format: str) -> str:
    """`path` with the extension of the export format (.glb or .gltf)."""
    return str(Path(path).with_suffix(FILE_FORMAT_EXTENSIONS[file_format]))


def export_file_path(scene: bpy.types.Scene) -> Path:
    """Where Run All and Export Room write the room: the Export To path, or when it is empty
    <scan>_roomrecon/room.glb (.gltf) beside the scan, never inside it."""
    props = scene.roomrecon
    if props.export_path:
        return Path(bpy.path.abspath(props.export_path))
    scan = Path(bpy.path.abspath(props.scan_path))
    folder = scan if scan.is_dir() else scan.parent
    return Path(with_format_extension(str(folder.parent / f"{folder.name}_roomrecon" / "room"),
                                      props.export.file_format))


def _export_format_changed(self, context) -> None:
    """A new export format rewrites the Export To path's extension."""
    props = self.id_data.roomrecon
    if props.export_path:
        props.export_path = with_format_extension(props.export_path, self.file_format)


RoomReconExportSettings = settings_group(ExportSettings, "RoomReconExportSettings", "export",
                                         {"file_format": _export_format_changed})
_STATE_DESCRIPTIONS = {"NONE": "The step has not run yet", "DONE": "The step ran and is up to "
                       "date", "STALE": "The step ran, but an earlier step or one of its "
                       "settings changed since", "FAILED": "The step failed on its last run"}
_STATE_ITEMS = [(state, state.title(), _STATE_DESCRIPTIONS[state]) for state in STATES]
RoomReconStepStates = type("RoomReconStepStates", (bpy.types.PropertyGroup,), {
    "__doc__": "Each pipeline step's state: not run, done, stale or failed.",
    "__annotations__": {
        **{step: bpy.props.EnumProperty(name=label, items=_STATE_ITEMS,
                                        description=f"Whether {label} ran, and is up to date")
           for step, label in STEPS.items()},
        **{f"{step}_failure": bpy.props.StringProperty(
            name=f"{label} Failure", description=f"Why {label} failed on its last run")
           for step, label in STEPS.items()}}})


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
    scan_format: bpy.props.StringProperty(name="Format", description="The imported scan's "
                                          "format (ARKit keyframes, RoomPlan, ScanNet, ...)")
    frame_count: bpy.props.IntProperty(name="Frames", description="Frames the scan holds")
    wall_count: bpy.props.IntProperty(name="Walls", description="Walls of the room's layout")
    closed: bpy.props.BoolProperty(name="Closed",
                                   description="Whether the walls close into a loop")
    scan_has_mesh: bpy.props.BoolProperty(
        name="Scan Has a Mesh", description="Whether the imported scan brings its own mesh "
                                            "(then Process Mesh fuses no depth maps)")
    floor_height: bpy.props.FloatProperty(name="Floor", unit="LENGTH",
                                          description="Height of the layout's floor, as "
                                                      "imported (shown, not set)")
    ceiling_height: bpy.props.FloatProperty(name="Ceiling", unit="LENGTH",
                                            description="Height of the layout's ceiling, as "
                                                        "imported (shown, not set)")
    import_status: bpy.props.StringProperty(name="Status",
                                            description="What Import found in the scan")
    mesh: bpy.props.PointerProperty(type=RoomReconMeshSettings, name="Mesh Processing")
    mesh_status: bpy.props.StringProperty(name="Mesh Status",
                                          description="What Process Mesh made")
    capture: bpy.props.PointerProperty(type=RoomReconCaptureSettings, name="Capture Plan")
    capture_status: bpy.props.StringProperty(name="Capture Status",
                                             description="What Plan Capture planned")
    capture_todo: bpy.props.StringProperty(
        name="Still to Take", description="Per plane, the sub-planes no photo covers yet "
                                          "(one line each)")
    texture_sources: bpy.props.StringProperty(
        name="Texture Sources", description="Per plane, the shares textured from photos, from "
                                            "scan frames and left empty (one line each)")
    recaptured_path: bpy.props.StringProperty(
        name="Photos", subtype="DIR_PATH",
        description="Folder of photos of the room: a scan folder, or plain images without poses")
    texturing: bpy.props.PointerProperty(type=RoomReconTexturingSettings, name="Texturing")
    plane2image: bpy.props.PointerProperty(type=RoomReconPlane2ImageSettings,
                                           name="Plane2Image")
    plane2image_status: bpy.props.StringProperty(name="Plane2Image Status",
                                                 description="What Plane2Image rendered")
    steps: bpy.props.PointerProperty(type=RoomReconStepStates, name="Step States")
    export_status: bpy.props.StringProperty(name="Export Status",
                                            description="What Export wrote")
    export: bpy.props.PointerProperty(type=RoomReconExportSettings, name="Export")
    export_path: bpy.props.StringProperty(
        name="Export To", subtype="FILE_PATH",
        description="The file Run All and Export Room write (its extension follows the "
                    "format); empty: <scan>_roomrecon/room.glb beside the scan")
    texturing_status: bpy.props.StringProperty(name="Texturing Status",
                                               description="What Texture did")


#: The inpainting methods of the post-texturing operators (batch's "none" is not one).
INPAINT_METHODS = [item for item in enum_items(INPAINT_METHOD_CHOICES) if item[0] != "none"]

SAMPLE_SOURCES = [("FILE", "File", "An image file"),
                  ("PLANE", "Plane Rectangle", "A rectangle cut out of a plane image")]



class SampleParameters:
    """SampleMode's parameters, shared by the operator and the Scene's settings."""

    width_m: bpy.props.FloatProperty(name="Sample Width", default=SampleSettings.width_m,
                                     min=0.01, unit="LENGTH",
                                     description="Width one sample covers on the plane")
    height_m: bpy.props.FloatProperty(name="Sample Height", default=SampleSettings.height_m,
                                      min=0.01, unit="LENGTH",
                                      description="Height one sample covers on the plane")
    offset_m: bpy.props.FloatProperty(name="Offset", default=SampleSettings.offset_m, min=0.0,
                                      unit="LENGTH",
                                      description="Spacing between consecutive samples")
    angle_deg: bpy.props.FloatProperty(name="Angle", default=SampleSettings.angle_deg,
                                       description="Counter-clockwise turn of the samples "
                                                   "from the room's main axis, about the "
                                                   "plane normal (degrees)")
    gap_colour: bpy.props.FloatVectorProperty(name="Gap Color", subtype="COLOR", size=3,
                                              min=0.0, max=1.0,
                                              default=SampleSettings.gap_colour,
                                              description="Color between the samples")
    cut_left_m: bpy.props.FloatProperty(name="Left", default=0.0, min=0.0, unit="LENGTH",
                                        description="Rectangle's left edge, from the image's")
    cut_top_m: bpy.props.FloatProperty(name="Top", default=0.0, min=0.0, unit="LENGTH",
                                       description="Rectangle's top edge, from the image's")
    cut_width_m: bpy.props.FloatProperty(name="Width", default=0.5, min=0.01, unit="LENGTH",
                                         description="Rectangle's width")
    cut_height_m: bpy.props.FloatProperty(name="Height", default=0.5, min=0.01, unit="LENGTH",
                                          description="Rectangle's height")

    def sample_settings(self) -> SampleSettings:
        """These properties as core SampleSettings."""
        return SampleSettings(self.width_m, self.height_m, self.offset_m, self.angle_deg,
                              tuple(self.gap_colour))

    def cut_rectangle(self) -> tuple[float, float, float, float]:
        """(left, top, width, height) in metres of the rectangle to cut a sample from."""
        return self.cut_left_m, self.cut_top_m, self.cut_width_m, self.cut_height_m


PREVIEWED_SAMPLE_PARAMETERS = ("width_m", "height_m", "offset_m", "angle_deg", "gap_colour")


def _plane_poll(self, image) -> bool:
    return is_plane_image(image)


def _preview(self, context) -> None:
    """Re-tile the chosen plane from its kept sample when a SampleMode parameter changes."""
    if not (self.live_preview and self.plane):
        return
    try:
        preview_sample(self.plane, self.sample_settings())
    except RoomReconError as error:
        print(f"RoomRecon SampleMode preview: {error}")


def _with_update(deferred, update):
    """The same bpy property declaration, with an update callback."""
    return deferred.function(**{**deferred.keywords, "update": update})


_annotations = {name: _with_update(SampleParameters.__annotations__[name], _preview)
                for name in PREVIEWED_SAMPLE_PARAMETERS}
_annotations.update({
    "plane": bpy.props.PointerProperty(type=bpy.types.Image, name="Plane", poll=_plane_poll,
                                       description="The plane image to edit"),
    "inpaint_method": bpy.props.EnumProperty(name="Method", default="exemplar",
                                             items=INPAINT_METHODS,
                                             description="How untextured pixels are filled"),
    "sample_source": bpy.props.EnumProperty(name="Sample From", items=SAMPLE_SOURCES,
                                            description="Where SampleMode's sample comes from"),
    "sample_path": bpy.props.StringProperty(name="Sample File", subtype="FILE_PATH",
                                            description="The image SampleMode tiles"),
    "sample_plane": bpy.props.PointerProperty(type=bpy.types.Image, name="Sample Plane",
                                              poll=_plane_poll,
                                              description="The plane image to cut the sample "
                                                          "from"),
    "live_preview": bpy.props.BoolProperty(
        name="Live Preview", default=True,
        description="Re-tile the plane (at preview resolution) whenever a parameter changes; "
                    "Apply tiles it at full resolution"),
})

RoomReconSampleModeSettings = type("RoomReconSampleModeSettings",
                                   (SampleParameters, bpy.types.PropertyGroup),
                                   {"__annotations__": _annotations,
                                    "__doc__": "Post-texturing settings on each Scene"})


classes = (RoomReconMeshSettings, RoomReconCaptureSettings, RoomReconTexturingSettings,
           RoomReconPlane2ImageSettings, RoomReconExportSettings, RoomReconStepStates,
           RoomReconSceneProperties, RoomReconSampleModeSettings)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register() -> None:
    """Register the property group and attach it to every Scene."""
    _register_classes()
    bpy.types.Scene.roomrecon = bpy.props.PointerProperty(type=RoomReconSceneProperties)
    bpy.types.Scene.roomrecon_post_texturing = bpy.props.PointerProperty(
        type=RoomReconSampleModeSettings)


def unregister() -> None:
    """Detach the Scene property, then unregister the group."""
    del bpy.types.Scene.roomrecon_post_texturing
    del bpy.types.Scene.roomrecon
    _unregister_classes()
