"""The RoomRecon N-panel: one sub-panel per pipeline step, in pipeline order."""

import textwrap

import bpy

from ..blender.step_status import step_failure, step_states
from ..core.pipeline.steps import DONE, FAILED, STALE, STEPS, to_run

#: A failure's reason is wrapped to lines this long: the sidebar is narrow.
FAILURE_LINE_CHARS = 42

_STATE_LOOK = {DONE: ("Done", "CHECKMARK"), STALE: ("Stale: an earlier step or a setting "
                                                    "changed", "TIME"),
               FAILED: ("Failed", "CANCEL")}


def draw_settings(layout, owner, names: tuple[str, ...], title: str = ""):
    """A column of `owner`'s properties `names`, under `title` when there is one."""
    column = layout.column(align=True)
    if title:
        column.label(text=title)
    for name in names:
        column.prop(owner, name)
    return column


def draw_step_status(layout, context, step: str, figures: str = "") -> None:
    """A step's state: when it failed, why; when it has run, its result figures; and
    whether it is the next step Run All would run."""
    state = getattr(context.scene.roomrecon.steps, step)
    if to_run(step_states(context.scene))[:1] == [step] and state != FAILED:
        layout.label(text="Next to run", icon="TRIA_RIGHT")
    if state not in _STATE_LOOK:
        layout.label(text="Not run yet", icon="DOT")
        return
    text, icon = _STATE_LOOK[state]
    layout.label(text=text, icon=icon)
    if state == FAILED:
        for line in textwrap.wrap(step_failure(context.scene, step), FAILURE_LINE_CHARS):
            layout.label(text=line)
    elif figures:
        layout.label(text=figures)


def draw_lines(layout, text: str, heading: str, icon: str) -> None:
    """A box with a heading and one label per line of `text` (nothing when it is empty)."""
    if not text:
        return
    box = layout.box()
    box.label(text=heading, icon=icon)
    for line in text.splitlines():
        box.label(text=line)


class RoomReconSidebar:
    """Where every RoomRecon panel lives: the 3D Viewport's sidebar, tab RoomRecon."""

    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "RoomRecon"


class StepPanel(RoomReconSidebar):
    """A pipeline step's sub-panel under the main one, labelled as the step list names the
    step (`step`); its id is its class name."""

    bl_parent_id = "ROOMRECON_PT_main"
    step = ""

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        cls.bl_idname, cls.bl_label = cls.__name__, STEPS[cls.step]


class ROOMRECON_PT_main(RoomReconSidebar, bpy.types.Panel):
    """The sidebar tab that holds every step."""

    bl_label = "RoomRecon"
    bl_idname = "ROOMRECON_PT_main"

    def draw(self, context):
        props = context.scene.roomrecon
        layout = self.layout
        layout.label(text=props.scan_path or "No scan imported", icon="FILE_FOLDER")
        row = layout.row(align=True)
        row.operator("roomrecon.run_all", icon="PLAY")
        row.prop(props, "export_path", text="")


class ROOMRECON_PT_import(StepPanel, bpy.types.Panel):
    """Import: the scan, its format and what it holds."""

    step = "import"

    def draw(self, context):
        props = context.scene.roomrecon
        layout = self.layout
        row = layout.row(align=True)
        row.operator("roomrecon.import_scan", icon="IMPORT")
        row.operator("roomrecon.generate_sample_room", text="Sample Room", icon="HOME")
        layout.prop(props, "layout_path")
        draw_step_status(layout, context, "import", props.import_status)
        if not props.scan_format:
            return
        column = layout.column(align=True)
        if props.wall_count:
            row = column.row(align=True)
            row.prop(props, "floor_height", emboss=False)
            row.prop(props, "ceiling_height", emboss=False)


class ROOMRECON_PT_mesh_processing(StepPanel, bpy.types.Panel):
    """Mesh Processing: fusion, filtering and remeshing settings, and the run button."""

    step = "mesh"

    def draw(self, context):
        props = context.scene.roomrecon
        layout = self.layout
        settings = props.mesh
        draw_settings(layout, settings, ("estimate_layout", "fit_layout", "fit_max_offset",
                                         "fit_max_turn_deg"), "Layout")
        layout.operator("roomrecon.apply_layout_edits", icon="MOD_LATTICE")
        draw_settings(layout, settings, ("voxel_size", "truncation_voxels", "depth_max",
                                         "simplify_ratio"), "Fusion (when the scan has no mesh)")
        draw_settings(layout, settings, ("filter_distance", "normal_band", "normal_angle_deg",
                                         "loop_filter"), "Filtering")
        draw_settings(layout, settings, ("wall_points_per_metre", "floor_grid",
                                         "separate_objects"), "Remeshing")
        layout.operator("roomrecon.process_mesh", icon="MOD_REMESH")
        draw_step_status(layout, context, "mesh", props.mesh_status)


class ROOMRECON_PT_capture_plan(StepPanel, bpy.types.Panel):
    """Capture Plan: divide and conquer settings, the plan, its guides and the photos."""

    step = "capture"

    def draw(self, context):
        props = context.scene.roomrecon
        layout = self.layout
        draw_settings(layout, props.capture, ("margin", "max_distance", "min_subplane_m",
                                              "wall_clearance_m", "eye_height_m",
                                              "full_floor_ceiling"))
        draw_settings(layout, props.capture, ("sample_window", "sample_min_translation_m",
                                              "sample_min_rotation_deg"),
                      "Sharp frames (C_sampled)")
        layout.operator("roomrecon.plan_capture", icon="VIEW_CAMERA")
        row = layout.row(align=True)
        row.operator("roomrecon.toggle_capture_guides", icon="HIDE_OFF")
        row.operator("roomrecon.mark_captured", icon="CHECKMARK")
        layout.operator("roomrecon.assign_photos", icon="IMAGE_DATA")
        draw_step_status(layout, context, "capture", props.capture_status)
        draw_lines(layout, props.capture_todo, "Still to take", "ERROR")


class ROOMRECON_PT_texturing(StepPanel, bpy.types.Panel):
    """Texturing: the method, view selection, seam leveling and pose refinement."""

    step = "texturing"

    def draw(self, context):
        props = context.scene.roomrecon
        layout = self.layout
        settings = props.texturing
        layout.prop(settings, "method")
        draw_settings(layout, settings, ("data_term", "max_angle_deg", "smoothness",
                                         "outlier_removal", "fill_from_scan",
                                         "exposure_compensation"), "View selection")
        draw_settings(layout, settings, ("global_leveling", "local_leveling", "seam_strip_px",
                                         "seam_smoothness", "pose_refinement",
                                         "chart_search_px"), "Seams and poses")
        if settings.method == "colormapopt":
            draw_settings(layout, settings, ("colormap_iterations", "colormap_edge_m"))
        if settings.method == "planeopt":
            draw_settings(layout, settings, ("planeopt_texel_m", "planeopt_iterations"))
        layout.operator("roomrecon.texture", icon="TEXTURE")
        draw_step_status(layout, context, "texturing", props.texturing_status)
        draw_lines(layout, props.texture_sources, "Texture sources", "IMAGE_DATA")


classes = (ROOMRECON_PT_main, ROOMRECON_PT_import, ROOMRECON_PT_mesh_processing,
           ROOMRECON_PT_capture_plan, ROOMRECON_PT_texturing)

register, unregister = bpy.utils.register_classes_factory(classes)
