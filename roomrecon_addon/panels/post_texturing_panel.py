"""The Post-Texturing sub-panel (ImageMode and SampleMode) and its Scene settings,
`scene.roomrecon_post_texturing`, whose SampleMode parameters re-tile the plane live."""

import bpy

from ..blender.plane_images import is_plane_image
from ..blender.post_texturing import kept_sample, preview_sample
from ..core.errors import RoomReconError
from ..operators.post_texturing import INPAINT_METHODS, SAMPLE_SOURCES, SampleParameters
from .main_panel import RoomReconSidebar, draw_step_status

_PREVIEWED = ("width_m", "height_m", "offset_m", "angle_deg", "gap_colour")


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
                for name in _PREVIEWED}
_annotations.update({
    "plane": bpy.props.PointerProperty(type=bpy.types.Image, name="Plane", poll=_plane_poll,
                                       description="The plane image to edit"),
    "inpaint_method": bpy.props.EnumProperty(name="Method", default="telea",
                                             items=INPAINT_METHODS),
    "sample_source": bpy.props.EnumProperty(name="Sample From", items=SAMPLE_SOURCES),
    "sample_path": bpy.props.StringProperty(name="Sample File", subtype="FILE_PATH"),
    "sample_plane": bpy.props.PointerProperty(type=bpy.types.Image, name="Sample Plane",
                                              poll=_plane_poll),
    "live_preview": bpy.props.BoolProperty(
        name="Live Preview", default=True,
        description="Re-tile the plane (at preview resolution) whenever a parameter changes; "
                    "Apply tiles it at full resolution"),
})

RoomReconSampleModeSettings = type("RoomReconSampleModeSettings",
                                   (SampleParameters, bpy.types.PropertyGroup),
                                   {"__annotations__": _annotations,
                                    "__doc__": "Post-texturing settings on each Scene"})


class ROOMRECON_PT_post_texturing(RoomReconSidebar, bpy.types.Panel):
    """Post-Texturing: ImageMode edits and SampleMode tiling of the plane images."""

    bl_label = "Post-Texturing"
    bl_idname = "ROOMRECON_PT_post_texturing"
    bl_parent_id = "ROOMRECON_PT_main"

    def draw(self, context):
        settings = context.scene.roomrecon_post_texturing
        layout = self.layout
        row = layout.row(align=True)
        row.operator("roomrecon.inpaint_all_planes", icon="BRUSH_DATA").method = \
            settings.inpaint_method
        draw_step_status(layout, context, "post_texturing")
        layout.prop(settings, "plane")
        if settings.plane is None:
            layout.label(text="Choose a plane image (RR plane ...)", icon="INFO")
            return
        plane = settings.plane.name
        _draw_image_mode(layout.box(), settings, plane)
        _draw_sample_mode(layout.box(), settings, plane)


def _draw_image_mode(box, settings, plane: str) -> None:
    """Replace, touch up, reload and inpaint the chosen plane image."""
    box.label(text="ImageMode")
    row = box.row(align=True)
    row.operator("roomrecon.replace_plane_image", icon="FILEBROWSER").plane = plane
    row.operator("roomrecon.edit_plane_image", icon="TPAINT_HLT").plane = plane
    row.operator("roomrecon.reload_plane_image", icon="FILE_REFRESH").plane = plane
    row = box.row(align=True)
    row.prop(settings, "inpaint_method", text="")
    inpaint = row.operator("roomrecon.inpaint_plane", icon="BRUSH_DATA")
    inpaint.plane, inpaint.method = plane, settings.inpaint_method


def _draw_sample_mode(box, settings, plane: str) -> None:
    """The sample source, the tiling parameters and the Apply button."""
    box.label(text="SampleMode")
    box.prop(settings, "sample_source", expand=True)
    column = box.column(align=True)
    if settings.sample_source == "FILE":
        column.prop(settings, "sample_path")
    else:
        column.prop(settings, "sample_plane")
        row = column.row(align=True)
        row.prop(settings, "cut_left_m")
        row.prop(settings, "cut_top_m")
        row = column.row(align=True)
        row.prop(settings, "cut_width_m")
        row.prop(settings, "cut_height_m")
    column = box.column(align=True)
    for name in _PREVIEWED:
        column.prop(settings, name)
    box.prop(settings, "live_preview")
    if settings.live_preview and kept_sample(settings.plane) is None:
        box.label(text="Apply once; then changes preview live", icon="INFO")
    apply = box.operator("roomrecon.apply_sample_mode", icon="TEXTURE")
    apply.plane, apply.source = plane, settings.sample_source
    apply.filepath = settings.sample_path
    if settings.sample_plane is not None:
        apply.source_plane = settings.sample_plane.name
    for name in (*_PREVIEWED, "cut_left_m", "cut_top_m", "cut_width_m", "cut_height_m"):
        setattr(apply, name, getattr(settings, name))


classes = (RoomReconSampleModeSettings, ROOMRECON_PT_post_texturing)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register() -> None:
    """Register the settings and the panel, and give each Scene its settings."""
    _register_classes()
    bpy.types.Scene.roomrecon_post_texturing = bpy.props.PointerProperty(
        type=RoomReconSampleModeSettings)


def unregister() -> None:
    """Remove the Scene settings, then the classes."""
    del bpy.types.Scene.roomrecon_post_texturing
    _unregister_classes()
