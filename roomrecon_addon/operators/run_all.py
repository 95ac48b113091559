"""roomrecon.run_all: run the steps that are not done yet, in order, each through its own
operator. In the UI it runs in the one modal loop (modal_step.modal_tick): one step per timer
tick, progress in the status bar, and Esc cancels after the step that is running. In
background mode it runs straight through."""

from pathlib import Path

import bpy

from ..blender.step_status import step_states
from ..core.errors import RoomReconError
from ..core.pipeline.background_work import SteppedWork
from ..core.pipeline.steps import STEPS, pipeline_step, to_run
from .modal_step import modal_tick, modal_wanted, refused_while_busy, start_modal
from .progress import NeedsScan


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


class ROOMRECON_OT_run_all(NeedsScan, bpy.types.Operator):
    """Run every step that is not done yet (stale, failed or never run), in pipeline order"""

    bl_idname = "roomrecon.run_all"
    bl_label = "Run All"

    def execute(self, context):
        steps = to_run(step_states(context.scene))
        job = SteppedWork(step_runs(context, steps), len(steps))
        while not job.done:
            job.advance()
        return self._finish(job)

    def invoke(self, context, event):
        if not modal_wanted(context):
            return self.execute(context)
        if refused_while_busy(self):
            return {"CANCELLED"}
        steps = to_run(step_states(context.scene))
        self._job = SteppedWork(step_runs(context, steps), len(steps))
        return start_modal(self, context, 0.1)

    def modal(self, context, event):
        outcome = modal_tick(self, context, event, self._job)
        if outcome == "RUNNING":
            return {"RUNNING_MODAL"} if event.type == "TIMER" else {"PASS_THROUGH"}
        return {"CANCELLED"} if outcome == "CANCELLED" else self._finish(self._job)

    def _finish(self, job) -> set:
        """Report how the run ended: every step done, or the step that failed and why."""
        if job.error is not None:
            self.report({"ERROR"}, f"Run All stopped: {job.error}")
            return {"CANCELLED"}
        self.report({"INFO"}, "Run All: every step is done")
        return {"FINISHED"}


def step_runs(context, steps: list[str]):
    """Run All's work for SteppedWork: one step's operators per step, yielding its label."""
    for step in steps:
        failure = run_step_operators(context, step)
        if failure:
            raise RoomReconError(f"{STEPS[step]} failed: {failure}")
        yield f"{STEPS[step]} done"


classes = (ROOMRECON_OT_run_all,)
register, unregister = bpy.utils.register_classes_factory(classes)
