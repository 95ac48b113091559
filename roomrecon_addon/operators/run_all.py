"""roomrecon.run_all: run the steps that are not done yet, in order, each through its own
operator. In the UI it runs in the one modal loop (modal_step.modal_tick) as a StepChain:
each long step's work runs as that step's own operator runs it when clicked (in a worker
thread, or a piece per timer tick), so Blender stays live; progress and the step running are
in the status bar, and Esc cancels the running step, which changes nothing. In background
mode it runs straight through."""

import types
from types import SimpleNamespace

import bpy

from ..blender.step_status import mark_failed, mark_finished, step_states
from ..core.errors import RoomReconError
from ..core.pipeline.background_work import Cancelled, SteppedWork
from ..core.pipeline.steps import STEPS, pipeline_step, to_run
from . import register_classes_factory
from .modal_step import ModalStep, modal_tick, modal_wanted, refused_while_busy, start_modal
from .progress import NeedsScan


#: What a step's operator needs when its poll refuses to run.
POLL_HINTS = {"plane_to_image": "switch the 3D Viewport to Object Mode",
              "inpaint_all_planes": "there are no plane images: run Plane2Image",
              "export_room": "there are no reverted planes"}


def run_step_operators(context, step: str) -> str:
    """Run one step's operators; why one of them did not finish, or "" when all did."""
    for name in pipeline_step(step).operators:
        failure = run_operator(context, name)
        if failure:
            return failure
    return ""


def run_operator(context, name: str) -> str:
    """Run one RoomRecon operator straight through; why it did not finish, or ""."""
    props = context.scene.roomrecon
    operator = getattr(bpy.ops.roomrecon, name)
    arguments = {}
    if name == "import_scan":  # export_room writes to the panel's path in its format
        arguments["filepath"] = bpy.path.abspath(props.scan_path)
    if not operator.poll():
        return f"roomrecon.{name} cannot run now: {POLL_HINTS.get(name, 'see its panel')}"
    try:
        if operator(**arguments) != {"FINISHED"}:
            return f"roomrecon.{name} was cancelled"
    except RuntimeError as error:
        return str(error).strip().splitlines()[-1]
    return ""


class StepRunner:
    """Stands in for a long step's operator (a ModalStep) while Run All runs its job: the
    operator class's methods on this object, its properties at their defaults (unset, so
    they follow the N-panel as when the button is clicked), its reports collected."""

    def __init__(self, name: str):
        self._class = getattr(bpy.types, f"ROOMRECON_OT_{name}")
        self.properties = SimpleNamespace(is_property_set=lambda name: False)
        self.reports: list[tuple[set, str]] = []
        for prop in getattr(bpy.ops.roomrecon, name).get_rna_type().properties:
            if prop.identifier != "rna_type":
                setattr(self, prop.identifier, getattr(prop, "default", None))

    def report(self, kind: set, text: str) -> None:
        self.reports.append((kind, text))

    def __getattr__(self, name: str):
        attribute = getattr(self._class, name)
        return types.MethodType(attribute, self) if callable(attribute) else attribute


class StepChain:
    """Run All's job in the UI, polled like BackgroundWork on each timer tick: the steps in
    turn; a long step's job as its operator would run it modally, applied to the scene on the
    main thread when it ends; a quick step's operator straight through. Cancelling stops the
    running step's job (its result is never applied) and the steps after it."""

    def __init__(self, context, steps: list[str]):
        self._context, self._steps = context, list(steps)
        self._index, self._pending = 0, []
        self._job, self._runner = None, None
        self.fraction, self.text = 0.0, "Starting"
        self.result, self.error, self.done = None, None, not self._steps

    @property
    def step(self) -> str:
        """The step running now (or next)."""
        return self._steps[min(self._index, len(self._steps) - 1)]

    @property
    def blocks_edits(self) -> bool:
        """Whether the running step's job changes the scene as it goes (the UI then takes no
        edits until it ends)."""
        return self._runner is not None and self._runner.blocks_edits

    def advance(self) -> None:
        """Start the next operator, or advance the running job and apply it when it ends."""
        if self.done:
            return
        try:
            if self._job is None:
                self._start_next()
            else:
                self._job.advance()
                if self._job.done:
                    self._finish_job()
        except Exception as error:  # noqa: BLE001 - handed to the operator to report
            self.error, self.done = error, True
        self._show()

    def cancel(self) -> None:
        """Stop the running job (it ends at its next progress report) and the steps after."""
        if self._job is not None and not self._job.done:
            self._job.cancel()
        else:
            self.error, self.done = Cancelled("cancelled"), True

    def _start_next(self) -> None:
        if not self._pending:
            if self._index >= len(self._steps):
                self.done = True
                return
            self._pending = list(pipeline_step(self.step).operators)
        name = self._pending.pop(0)
        operator_class = getattr(bpy.types, f"ROOMRECON_OT_{name}")
        if not issubclass(operator_class, ModalStep):
            failure = run_operator(self._context, name)
            if failure:
                raise RoomReconError(f"{STEPS[self.step]} failed: {failure}")
            self._operator_done()
            return
        if not getattr(bpy.ops.roomrecon, name).poll():
            raise RoomReconError(f"{STEPS[self.step]} failed: roomrecon.{name} cannot run "
                                 f"now: {POLL_HINTS.get(name, 'see its panel')}")
        self._runner = StepRunner(name)
        try:
            self._job = self._runner.start_job(self._context)
        except (RoomReconError, OSError) as error:
            self._failed(error)

    def _finish_job(self) -> None:
        job, runner = self._job, self._runner
        self._job = None
        if isinstance(job.error, Cancelled):
            raise job.error
        try:
            if job.error is not None:
                raise job.error
            runner.apply(self._context, job.result)
        except (RoomReconError, OSError) as error:
            self._failed(error)
        mark_finished(self._context.scene, runner.step)
        runner.report_result(self._context, job.result)
        self._runner = None
        self._operator_done()

    def _failed(self, error: Exception) -> None:
        mark_failed(self._context.scene, self.step, str(error))
        raise RoomReconError(f"{STEPS[self.step]} failed: {error}") from error

    def _operator_done(self) -> None:
        if not self._pending:
            self._index += 1
            self.done = self._index >= len(self._steps)

    def _show(self) -> None:
        running = 0.0 if self._job is None else self._job.fraction
        self.fraction = min(1.0, (self._index + running) / max(1, len(self._steps)))
        label = STEPS[self.step]
        self.text = f"{label}: {self._job.text}" if self._job is not None else label


class ROOMRECON_OT_run_all(NeedsScan, bpy.types.Operator):
    """Run every step that is not done yet (stale, failed or never run), in pipeline order"""

    bl_idname = "roomrecon.run_all"
    bl_label = "Run All"
    # One undo step for the whole run: the operators it runs push none of their own.
    bl_options = {"REGISTER", "UNDO"}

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
        self._job = StepChain(context, to_run(step_states(context.scene)))
        return start_modal(self, context, 0.1)

    def modal(self, context, event):
        outcome = modal_tick(self, context, event, self._job)
        if outcome == "RUNNING":
            passes = event.type != "TIMER" and not self._job.blocks_edits
            return {"PASS_THROUGH"} if passes else {"RUNNING_MODAL"}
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
register, unregister = register_classes_factory(classes)
