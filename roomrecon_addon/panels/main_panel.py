"""The RoomRecon N-panel: one sub-panel per pipeline step, in pipeline order. Each shows its
essential settings open and folds the advanced groups (Blender's `layout.panel`, as the glTF
exporter folds its options); settings that do not apply now are greyed with the reason."""

import textwrap

import bpy

from ..blender.step_status import step_failure, step_states
from ..core.pipeline.steps import DONE, FAILED, STALE, STEPS, to_run
from ..properties import export_file_path

#: A failure's reason is wrapped to lines this long: the sidebar is narrow.
FAILURE_LINE_CHARS = 42

_STATE_LOOK = {DONE: ("Done", "CHECKMARK"), STALE: ("Stale: an earlier step or a setting "
                                                    "changed", "TIME"),
               FAILED: ("Failed", "CANCEL")}


def property_split(layout):
    """`layout` set up for settings as Blender's own panels show them: labels in a column on
    the left, values on the right, no animation dots."""
    layout.use_property_split = True
    layout.use_property_decorate = False
    return layout


def draw_settings(layout, owner, names: tuple[str, ...], greyed: tuple[str, ...] = ()) -> None:
    """A column of `owner`'s properties `names`; those in `greyed` are shown inactive (they
    do not apply with the other settings as they are)."""
    column = layout.column()
    for name in names:
        row = column.row()
        row.active = name not in greyed
        row.prop(owner, name)


def settings_section(layout, idname: str, title: str, owner, names: tuple[str, ...],
                     greyed: tuple[str, ...] = (), inactive_reason: str = "") -> None:
    """A folded group of advanced settings (Blender 4.1's layout.panel, `idname` keeping its
    open state in the file): closed until the user opens it. With `inactive_reason` every
    setting in it is greyed under that reason."""
    header, body = layout.panel(idname, default_closed=True)
    header.label(text=title)
    if body is None:
        return
    if inactive_reason:
        body.label(text=inactive_reason, icon="INFO")
    draw_settings(body, owner, names, names if inactive_reason else greyed)


def next_to_run(context, step: str) -> bool:
    """Whether `step` is the next one Run All would run."""
    return to_run(step_states(context.scene))[:1] == [step]


def draw_step_status(layout, context, step: str, figures: str = "") -> None:
    """A step's state: when it failed, why; when it has run, its result figures; and
    whether it is the next step Run All would run."""
    state = getattr(context.scene.roomrecon.steps, step)
    if next_to_run(context, step) and state != FAILED:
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


def length_text(context, metres: float) -> str:
    """A length as the scene's unit settings show lengths (2.44 m, 8' 0\")."""
    return bpy.utils.units.to_string(context.scene.unit_settings.system, "LENGTH", metres,
                                     precision=3)


def draw_export_path(layout, context) -> None:
    """The one export path, labelled, with where an empty one exports."""
    props = context.scene.roomrecon
    placeholder = str(export_file_path(context.scene)) if props.scan_path else ""
    layout.prop(props, "export_path", placeholder=placeholder)


class RoomReconSidebar:
    """Where every RoomRecon panel lives: the 3D Viewport's sidebar, tab RoomRecon."""

    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "RoomRecon"


class StepPanel(RoomReconSidebar):
    """A pipeline step's sub-panel under the main one, labelled as the step list names the
    step (`step`); its id is its class name. Its header shows the step's state, which stays
    in sight while the panel is folded."""

    bl_parent_id = "ROOMRECON_PT_main"
    step = ""

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        cls.bl_idname, cls.bl_label = cls.__name__, STEPS[cls.step]

    def draw_header(self, context):
        state = getattr(context.scene.roomrecon.steps, self.step)
        icon = _STATE_LOOK[state][1] if state in _STATE_LOOK else \
            "TRIA_RIGHT" if next_to_run(context, self.step) else "DOT"
        self.layout.label(icon=icon)


class ROOMRECON_PT_main(RoomReconSidebar, bpy.types.Panel):
    """The sidebar tab that holds every step: the scan, Run All and where it exports."""

    bl_label = "RoomRecon"
    bl_idname = "ROOMRECON_PT_main"

    def draw(self, context):
        props = context.scene.roomrecon
        layout = property_split(self.layout)
        layout.label(text=props.scan_path or "No scan imported", icon="FILE_FOLDER")
        layout.operator("roomrecon.run_all", icon="PLAY")
        draw_export_path(layout, context)


class ROOMRECON_PT_import(StepPanel, bpy.types.Panel):
    """Import: the scan, a layout file to take instead of its own, and what it holds (the
    other import options are the file browser's, beside the file list)."""

    step = "import"

    def draw(self, context):
        props = context.scene.roomrecon
        layout = property_split(self.layout)
        row = layout.row(align=True)
        row.operator("roomrecon.import_scan", icon="IMPORT")
        row.operator("roomrecon.generate_sample_room", text="Sample Room", icon="HOME")
        layout.prop(props, "layout_path")
        draw_step_status(layout, context, "import", props.import_status)
        if props.scan_format and props.wall_count:
            layout.label(text=f"Floor {length_text(context, props.floor_height)}, ceiling "
                              f"{length_text(context, props.ceiling_height)}")


class ROOMRECON_PT_mesh_processing(StepPanel, bpy.types.Panel):
    """Mesh Processing: the layout and the run button open; fusion, filtering and remeshing
    folded, fusion greyed when the scan brings its own mesh."""

    bl_options = {"DEFAULT_CLOSED"}
    step = "mesh"

    def draw(self, context):
        props = context.scene.roomrecon
        settings = props.mesh
        layout = property_split(self.layout)
        draw_settings(layout, settings, ("estimate_layout", "fit_layout"))
        settings_section(layout, "ROOMRECON_mesh_fitting", "Layout Fitting", settings,
                         ("fit_max_offset", "fit_max_turn_deg"),
                         inactive_reason="" if settings.fit_layout else
                         "Fit Layout to Scan is off")
        settings_section(layout, "ROOMRECON_mesh_fusion", "Fusion", settings,
                         ("voxel_size", "truncation_voxels", "depth_max", "min_views",
                          "simplify_ratio"),
                         inactive_reason="The scan brings its own mesh"
                         if props.scan_has_mesh else "")
        settings_section(layout, "ROOMRECON_mesh_filtering", "Filtering", settings,
                         ("filter_distance", "normal_band", "normal_angle_deg",
                          "loop_filter"))
        settings_section(layout, "ROOMRECON_mesh_remeshing", "Remeshing", settings,
                         ("wall_points_per_metre", "floor_grid", "separate_objects"))
        layout.operator("roomrecon.apply_layout_edits", icon="MOD_LATTICE")
        layout.operator("roomrecon.process_mesh", icon="MOD_REMESH")
        draw_step_status(layout, context, "mesh", props.mesh_status)


class ROOMRECON_PT_capture_plan(StepPanel, bpy.types.Panel):
    """Capture Plan: where to stand open; sub-plane division, the sharp scan frames and the
    coverage report folded; the plan, its guides and the photos."""

    bl_options = {"DEFAULT_CLOSED"}
    step = "capture"

    def draw(self, context):
        props = context.scene.roomrecon
        settings = props.capture
        layout = property_split(self.layout)
        draw_settings(layout, settings, ("eye_height_m", "max_distance", "full_floor_ceiling"))
        settings_section(layout, "ROOMRECON_capture_subplanes", "Sub-Planes", settings,
                         ("margin", "min_subplane_m", "wall_clearance_m", "max_blocked"))
        settings_section(layout, "ROOMRECON_capture_frames", "Sharp Scan Frames", settings,
                         ("sample_window", "sample_min_translation_m",
                          "sample_min_rotation_deg"))
        settings_section(layout, "ROOMRECON_capture_coverage", "Coverage Report", settings,
                         ("cover_share", "cover_angle_deg"))
        layout.operator("roomrecon.plan_capture", icon="VIEW_CAMERA")
        row = layout.row(align=True)
        row.operator("roomrecon.toggle_capture_guides", icon="HIDE_OFF")
        row.operator("roomrecon.mark_captured", icon="CHECKMARK")
        layout.operator("roomrecon.assign_photos", icon="IMAGE_DATA")
        draw_step_status(layout, context, "capture", props.capture_status)
        draw_lines(layout, props.capture_todo, "Still to take", "ERROR")


class ROOMRECON_PT_texturing(StepPanel, bpy.types.Panel):
    """Texturing: the method and what it uses open; view selection and seams folded, with
    the settings the method ignores greyed."""

    bl_options = {"DEFAULT_CLOSED"}
    step = "texturing"

    def draw(self, context):
        props = context.scene.roomrecon
        settings = props.texturing
        layout = property_split(self.layout)
        recaptured = settings.method.startswith("ours-")
        draw_settings(layout, settings, ("method", "pose_refinement", "fill_from_scan"),
                      greyed=() if recaptured else ("fill_from_scan",))
        if settings.method == "colormapopt":
            draw_settings(layout, settings, ("colormap_iterations", "colormap_edge_m"))
        if settings.method == "planeopt":
            draw_settings(layout, settings, ("planeopt_texel_m", "planeopt_iterations"))
        settings_section(layout, "ROOMRECON_texturing_views", "View Selection", settings,
                         ("data_term", "max_angle_deg", "smoothness", "outlier_removal",
                          "exposure_compensation"))
        seamless = settings.method.endswith("seamlesstex")
        settings_section(layout, "ROOMRECON_texturing_seams", "Seams", settings,
                         ("global_leveling", "seam_smoothness", "local_leveling",
                          "seam_strip_px", "chart_search_px"),
                         greyed=tuple(name for name, applies in (
                             ("seam_smoothness", settings.global_leveling),
                             ("seam_strip_px", settings.local_leveling),
                             ("chart_search_px", seamless)) if not applies))
        layout.operator("roomrecon.texture", icon="TEXTURE")
        draw_step_status(layout, context, "texturing", props.texturing_status)
        draw_lines(layout, props.texture_sources, "Texture sources", "IMAGE_DATA")


classes = (ROOMRECON_PT_main, ROOMRECON_PT_import, ROOMRECON_PT_mesh_processing,
           ROOMRECON_PT_capture_plan, ROOMRECON_PT_texturing)

register, unregister = bpy.utils.register_classes_factory(classes)
