"""Texture image acquisition operators: plan the capture (in the UI in a worker thread, see
modal_step), show or hide its guides, mark targets as captured, and assign a folder of
photos taken along the plan."""

import bpy

from ..blender.capture_plan import guides_collection, mark_captured, set_guides_visible
from ..core.capture_plan.photo_assignment import uncovered_lines
from ..core.capture_plan.photo_localisation import localisation_lines
from . import register_classes_factory
from .modal_step import ModalStep, modal_wanted, start_step
from .progress import NeedsScan


def report_acquisition(operator, context, result) -> None:
    """Show what image acquisition made of the plan and the photos: the panel's status, and
    per plane what is still to take."""
    props = context.scene.roomrecon
    covered = sum(a.frame is not None for a in result.assignments)
    flagged = sum(bool(s.flags) and s.flags != ["sample"] for s in result.plan.subplanes)
    props.capture_todo = "\n".join(localisation_lines(result.localisations)
                                   + uncovered_lines(result.coverage)) \
        if result.source != "scan frames" else ""
    props.capture_status = (f"{len(result.plan.subplanes)} sub-planes, {covered} with a photo "
                            f"({result.source}), {flagged} flagged; walk "
                            f"{result.plan.walk_length_m:.1f} m")
    operator.report({"INFO"}, props.capture_status)


class ROOMRECON_OT_plan_capture(NeedsScan, ModalStep, bpy.types.Operator):
    """Divide the walls into sub-planes and show where to stand for each photo (Esc
    cancels)"""

    bl_idname = "roomrecon.plan_capture"
    bl_label = "Plan Capture"
    step = "capture"
    bl_options = {"REGISTER", "UNDO"}

    def report_result(self, context, result) -> None:
        report_acquisition(self, context, result)


class ROOMRECON_OT_assign_photos(NeedsScan, ModalStep, bpy.types.Operator):
    """Assign photos of the room (a scan folder of any format, or plain images without poses,
    placed against the scan) and report the sub-planes they cover"""

    bl_idname = "roomrecon.assign_photos"
    bl_label = "Assign Photos"
    step = "capture"
    bl_options = {"REGISTER", "UNDO"}

    directory: bpy.props.StringProperty(name="Photos Folder", subtype="DIR_PATH",
                                        description="The folder of photos of the room")

    def invoke(self, context, event):
        self._from_browser = True  # the file browser's Accept calls execute: run modally
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        context.scene.roomrecon.recaptured_path = self.directory
        from_browser, self._from_browser = getattr(self, "_from_browser", False), False
        if from_browser and modal_wanted(context):  # not a script's call, nor a redo
            return start_step(self, context)  # placing plain photos takes seconds
        return ModalStep.execute(self, context)

    def report_result(self, context, result) -> None:
        report_acquisition(self, context, result)


class ROOMRECON_OT_toggle_capture_guides(bpy.types.Operator):
    """Show or hide the capture plan's guides"""

    bl_idname = "roomrecon.toggle_capture_guides"
    bl_label = "Show/Hide Guides"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        if guides_collection() is not None:
            return True
        cls.poll_message_set("Run Plan Capture first: it places the guides")
        return False

    def execute(self, context):
        set_guides_visible(guides_collection().hide_viewport)
        return {"FINISHED"}


class ROOMRECON_OT_mark_captured(bpy.types.Operator):
    """Mark the selected targets as captured (or not)"""

    bl_idname = "roomrecon.mark_captured"
    bl_label = "Mark Captured"
    bl_options = {"REGISTER", "UNDO"}

    captured: bpy.props.BoolProperty(name="Captured", default=True,
                                     description="Mark the targets captured, or not")

    @classmethod
    def poll(cls, context):
        if guides_collection() is not None:
            return True
        cls.poll_message_set("Run Plan Capture first: it places the capture targets")
        return False

    def execute(self, context):
        targets = [o for o in context.selected_objects if "rr_subplane" in o
                   and o.name.startswith("Target_")]
        if not targets:
            self.report({"ERROR"}, "Select one or more capture targets (Target_NN)")
            return {"CANCELLED"}
        for target in targets:
            mark_captured(target, self.captured)
        return {"FINISHED"}


classes = (ROOMRECON_OT_plan_capture, ROOMRECON_OT_assign_photos,
           ROOMRECON_OT_toggle_capture_guides, ROOMRECON_OT_mark_captured)
register, unregister = register_classes_factory(classes)
