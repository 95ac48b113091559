"""The Post-Texturing sub-panel: ImageMode and SampleMode on the Scene's
`roomrecon_post_texturing` settings (roomrecon_addon.properties)."""

import bpy

from ..blender.post_texturing import estimated_tile, kept_sample
from ..properties import PREVIEWED_SAMPLE_PARAMETERS
from .main_panel import StepPanel, draw_step_status, property_split


class ROOMRECON_PT_post_texturing(StepPanel, bpy.types.Panel):
    """Post-Texturing: ImageMode edits and SampleMode tiling of the plane images."""

    bl_options = {"DEFAULT_CLOSED"}
    step = "post_texturing"

    def draw(self, context):
        settings = context.scene.roomrecon_post_texturing
        layout = property_split(self.layout)
        row = layout.row(align=True)
        row.use_property_split = False  # the method menu beside the button it sets
        row.prop(settings, "inpaint_method", text="")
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
    inpaint = box.operator("roomrecon.inpaint_plane", icon="BRUSH_DATA")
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
        for name in ("cut_left_m", "cut_top_m", "cut_width_m", "cut_height_m"):
            column.prop(settings, name)
    tile = estimated_tile(settings.plane)
    if tile is not None:
        box.label(text=f"Repeats every {tile['width_m']:.3f} x {tile['height_m']:.3f} m at "
                       f"{tile['angle_deg']:.1f}\u00b0 (found by exemplar inpainting)",
                  icon="MOD_ARRAY")
        box.operator("roomrecon.use_estimated_tile", icon="IMPORT").plane = plane
    column = box.column(align=True)
    for name in PREVIEWED_SAMPLE_PARAMETERS:
        column.prop(settings, name)
    box.prop(settings, "live_preview")
    if settings.live_preview and kept_sample(settings.plane) is None:
        box.label(text="Apply once; then changes preview live", icon="INFO")
    apply = box.operator("roomrecon.apply_sample_mode", icon="TEXTURE")
    apply.plane, apply.source = plane, settings.sample_source
    apply.filepath = settings.sample_path
    if settings.sample_plane is not None:
        apply.source_plane = settings.sample_plane.name
    for name in (*PREVIEWED_SAMPLE_PARAMETERS, "cut_left_m", "cut_top_m", "cut_width_m", "cut_height_m"):
        setattr(apply, name, getattr(settings, name))


classes = (ROOMRECON_PT_post_texturing,)
register, unregister = bpy.utils.register_classes_factory(classes)
