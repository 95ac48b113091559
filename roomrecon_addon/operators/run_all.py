"""roomrecon.run_all: run the steps that are not done yet, in order, each through its own
operator. In the UI it is modal: one step per timer tick, progress in the status bar, and Esc
cancels after the step that is running. In background mode it runs straight through."""

from pathlib import Path

import bpy

from ..blender.step_status import step_states
from ..core.pipeline.steps import STEPS, pipeline_step, to_run
from .modal_step import modal_wanted, refused_while_busy, start_modal, stop_modal


#: What a step's operator needs when its poll refuses to run.
POLL_HINTS = {"plane_to_image": "switch the 3D Viewport to Object Mode",
              "inpaint_all_planes": "there are no plane images: run Plane2Image",
              "export_room": "there are no reverted planes"}


def default_export_path(scan_path: str) -> Path:
    """Where Run All exports when no path is set: beside the scan, never inside it."""
    scan = Path(bpy.path.abspath(scan_path))
    folder = scan if scan.is_dir() else scan.parent
    return folder.parent / f"{folder.name}_roomrecon" / "room.glb"


def run_step_operators(context, step: str) -> str:
    """Run one step's operators; why one of them did not finish, or "" when all did."""
    props = context.scene.roomrecon
    for name in pipeline_step(step).operators:
        operator = getattr(bpy.ops.roomrecon, name)
        arguments = {}
        if name == "import_scan":
            arguments["filepath"] = bpy.path.abspath(props.scan_path)
        elif name == "export_room":
            arguments["filepath"] = bpy.path.abspath(props.export_path) if props.export_path \
                else str(default_export_path(props.scan_path))
        if not operator.poll():
            return f"roomrecon.{name} cannot run now: {POLL_HINTS.get(name, 'see its panel')}"
        try:
            if operator(**arguments) != {"FINISHED"}:
                return f"roomrecon.{name} was cancelled"
        except RuntimeError as error:
            return str(error).strip().splitlines()[-1]
    return ""


class ROOMRECON_OT_run_all(bpy.types.Operator):
    """Run every step that is not done yet (stale, failed or never run), in pipeline order"""

    bl_idname = "roomrecon.run_all"
    bl_label = "Run All"

    @classmethod
    def poll(cls, context):
        return bool(context.scene.roomrecon.scan_path)

    def execute(self, context):
        for step in to_run(step_states(context.scene)):
            failure = run_step_operators(context, step)
            if failure:
                self.report({"ERROR"}, f"Run All stopped: {STEPS[step]} failed: {failure}")
                return {"CANCELLED"}
        self.report({"INFO"}, "Run All: every step is done")
        return {"FINISHED"}

    def invoke(self, context, event):
        if not modal_wanted(context):
            return self.execute(context)
        if refused_while_busy(self):
            return {"CANCELLED"}
        self._steps = to_run(step_states(context.scene))
        self._total = max(1, len(self._steps))
        return start_modal(self, context, 0.1)

    def modal(self, context, event):
        if event.type == "ESC":
            stop_modal(self, context)
            self.report({"WARNING"}, "Run All cancelled")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        if not self._steps:
            stop_modal(self, context)
            self.report({"INFO"}, "Run All: every step is done")
            return {"FINISHED"}
        step = self._steps.pop(0)
        done = self._total - len(self._steps) - 1
        context.window_manager.progress_update(int(100 * done / self._total))
        context.workspace.status_text_set(f"RoomRecon Run All: {STEPS[step]} "
                                          f"({done + 1} of {self._total}; Esc cancels)")
        failure = run_step_operators(context, step)
        if failure:
            stop_modal(self, context)
            self.report({"ERROR"}, f"Run All stopped: {STEPS[step]} failed: {failure}")
            return {"CANCELLED"}
        return {"RUNNING_MODAL"}


classes = (ROOMRECON_OT_run_all,)
register, unregister = bpy.utils.register_classes_factory(classes)
