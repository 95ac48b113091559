"""Running a pipeline step from an operator: progress in the status bar, errors reported."""

from __future__ import annotations

from typing import Callable, TypeVar

from ..blender.step_status import mark_failed, mark_finished
from ..core.errors import RoomReconError
from ..core.pipeline.progress import Progress

Result = TypeVar("Result")

def run_step(operator, context, work: Callable[[Progress], Result]) -> Result | None:
    """Run `work(progress)`; on a RoomRecon or file error, report it and return None. The
    operator's pipeline step (its `step` attribute, see core.pipeline.steps) is marked done,
    and the later ones stale, or failed."""
    window_manager = context.window_manager
    window_manager.progress_begin(0, 100)

    def progress(fraction: float, text: str) -> None:
        window_manager.progress_update(int(fraction * 100))
        if context.workspace is not None:
            context.workspace.status_text_set(f"RoomRecon: {text}")

    step = getattr(operator, "step", None)
    try:
        result = work(progress)
    except (RoomReconError, OSError) as error:
        operator.report({"ERROR"}, str(error))
        if step:
            mark_failed(context.scene, step, str(error))
        return None
    finally:
        window_manager.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)
    if step:
        mark_finished(context.scene, step)
    return result


class NeedsScan:
    """Operator mixin: it runs on the imported scan; without one it is greyed out and says
    why (Blender shows the poll message in its tooltip)."""

    @classmethod
    def poll(cls, context):
        if context.scene.roomrecon.scan_path:
            return True
        cls.poll_message_set("Import a scan first (Import Scan, or Sample Room)")
        return False
