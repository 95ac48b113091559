"""The one modal loop of RoomRecon's long operators. In the UI a step's work runs as a job
(core.pipeline.background_work: in a worker thread, or a piece per timer tick), with its
progress in the status bar; Esc cancels, and the scene is changed only when the job is done.
From scripts and in background mode a step runs straight through."""

import bpy

from ..blender.pipeline import forget_scene_states, prepare_scene_step
from ..blender.step_status import mark_failed, mark_finished
from ..core.errors import RoomReconError
from ..core.pipeline.background_work import BackgroundWork, Cancelled
from ..core.pipeline.progress import no_progress
from ..core.pipeline.timing import StepClock
from .progress import run_step


#: The label of the RoomRecon operator running modally now, if any. One runs at a time: each
#: changes the scene when it ends, from what it read when it began.
_running: list[str] = []


def running_operator() -> str | None:
    """The label of the RoomRecon operator running modally now, or None."""
    return _running[0] if _running else None


def refused_while_busy(operator) -> bool:
    """Whether another RoomRecon operator is running modally (then `operator` says so and
    must not start)."""
    busy = running_operator()
    if busy is not None:
        operator.report({"ERROR"}, f"{busy} is still running: wait for it, or press Esc to "
                                   "cancel it")
    return busy is not None


def start_modal(operator, context, interval_s: float) -> set:
    """Start a modal operator's timer and the status-bar progress."""
    window_manager = context.window_manager
    operator._timer = window_manager.event_timer_add(interval_s, window=context.window)
    window_manager.modal_handler_add(operator)
    window_manager.progress_begin(0, 100)
    _running[:] = [operator.bl_label]
    return {"RUNNING_MODAL"}


def stop_modal(operator, context) -> None:
    """Remove the timer, the progress and the status text that start_modal set up."""
    _running.clear()
    window_manager = context.window_manager
    window_manager.event_timer_remove(operator._timer)
    window_manager.progress_end()
    context.workspace.status_text_set(None)


@bpy.app.handlers.persistent
def _forget_running(*args) -> None:
    """Loading a file ends the modal operators without telling them, and the pipeline's
    results kept in memory belong to the old file."""
    _running.clear()
    forget_scene_states()


def register() -> None:
    """Forget the running operator when a file is loaded."""
    bpy.app.handlers.load_pre.append(_forget_running)


def unregister() -> None:
    """Remove the file-load handler."""
    if _forget_running in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(_forget_running)


def modal_tick(operator, context, event, job) -> str:
    """One event of a modal operator running `job`: Esc cancels it, a timer tick advances it
    and shows its progress. "RUNNING" until the job is done, then "DONE" or "CANCELLED" (the
    loop has stopped; the caller reads job.result or job.error)."""
    if event.type == "ESC":
        job.cancel()
    elif event.type == "TIMER":
        job.advance()
        context.window_manager.progress_update(int(100 * job.fraction))
        context.workspace.status_text_set(f"RoomRecon {operator.bl_label}: {job.text} "
                                          "(Esc cancels)")
    if not job.done:
        return "RUNNING"
    stop_modal(operator, context)
    if isinstance(job.error, Cancelled):
        operator.report({"WARNING"}, f"{operator.bl_label} cancelled: the step that was "
                                     "running changed nothing")
        return "CANCELLED"
    return "DONE"


def modal_wanted(context) -> bool:
    """Whether there is a UI to run modally in (not background mode, and a window)."""
    return not bpy.app.background and context.window is not None


def start_step(operator, context) -> set:
    """Start a ModalStep's job and the modal loop (the UI), unless another RoomRecon operator
    is running."""
    if refused_while_busy(operator):
        return {"CANCELLED"}
    try:
        operator._job = operator.start_job(context)
    except (RoomReconError, OSError) as error:
        return operator._failed(context, error)
    return start_modal(operator, context, 0.05 if operator.blocks_edits else 0.2)


class ModalStep:
    """Mixin for an Operator of a pipeline step (`step`, a name of core.pipeline.steps):
    `prepare(context, progress)` (main thread: returns the work, a callable of progress that
    makes no bpy calls), `apply(context, result)` (main thread: show the result) and
    `report_result(context, result)`. By default the step is the pipeline's own
    (blender.pipeline), with the N-panel's settings."""

    step = ""
    #: Whether the UI takes no edits while the job runs (it changes the scene as it goes).
    blocks_edits = False

    def start_job(self, context):
        """The job the modal loop runs (main thread): the prepared work in a worker thread."""
        return BackgroundWork(self.prepare(context, no_progress))

    def prepare(self, context, progress):
        """The step's work, prepared by the pipeline on the scene's state."""
        self._clock = StepClock()
        self._prepared = prepare_scene_step(self.step, context.scene, self._clock)
        return self._prepared.work

    def apply(self, context, result) -> None:
        self._prepared.apply(result)

    def execute(self, context):
        def work(progress):
            result = self.prepare(context, progress)(progress)
            self.apply(context, result)
            return result

        result = run_step(self, context, work)
        if result is None:
            return {"CANCELLED"}
        self.report_result(context, result)
        return {"FINISHED"}

    def invoke(self, context, event):
        if not modal_wanted(context):
            return self.execute(context)
        return start_step(self, context)

    def modal(self, context, event):
        outcome = modal_tick(self, context, event, self._job)
        if outcome == "RUNNING":
            passes = event.type != "TIMER" and not self.blocks_edits
            return {"PASS_THROUGH"} if passes else {"RUNNING_MODAL"}
        if outcome == "CANCELLED":
            return {"CANCELLED"}
        try:
            if self._job.error is not None:
                raise self._job.error
            self.apply(context, self._job.result)
        except (RoomReconError, OSError) as error:
            return self._failed(context, error)
        mark_finished(context.scene, self.step)
        self.report_result(context, self._job.result)
        return {"FINISHED"}

    def _failed(self, context, error) -> set:
        self.report({"ERROR"}, str(error))
        mark_failed(context.scene, self.step, str(error))
        return {"CANCELLED"}
