"""Running a pipeline step from an operator: progress in the status bar, errors reported."""

from __future__ import annotations

from typing import Callable, TypeVar

from ..blender.step_status import mark_failed, mark_finished
from ..core.errors import RoomReconError

Result = TypeVar("Result")
Progress = Callable[[float, str], None]

#: The pipeline step (see core.pipeline_steps) whose state each operator sets.
OPERATOR_STEPS = {"ROOMRECON_OT_import_scan": "import",
                  "ROOMRECON_OT_generate_sample_room": "import",
                  "ROOMRECON_OT_process_mesh": "mesh", "ROOMRECON_OT_plan_capture": "capture",
                  "ROOMRECON_OT_assign_photos": "capture", "ROOMRECON_OT_texture": "texturing",
                  "ROOMRECON_OT_plane_to_image": "plane2image",
                  "ROOMRECON_OT_replace_plane_image": "post_texturing",
                  "ROOMRECON_OT_inpaint_plane": "post_texturing",
                  "ROOMRECON_OT_inpaint_all_planes": "post_texturing",
                  "ROOMRECON_OT_apply_sample_mode": "post_texturing",
                  "ROOMRECON_OT_export_room": "export"}


def run_step(operator, context, work: Callable[[Progress], Result]) -> Result | None:
    """Run `work(progress)`; on a RoomRecon or file error, report it and return None. The
    operator's pipeline step is marked done (later ones stale) or failed."""
    window_manager = context.window_manager
    window_manager.progress_begin(0, 100)

    def progress(fraction: float, text: str) -> None:
        window_manager.progress_update(int(fraction * 100))
        if context.workspace is not None:
            context.workspace.status_text_set(f"RoomRecon: {text}")

    step = OPERATOR_STEPS.get(type(operator).__name__)
    try:
        result = work(progress)
    except (RoomReconError, OSError) as error:
        operator.report({"ERROR"}, str(error))
        if step is not None:
            mark_failed(context.scene, step)
        return None
    finally:
        window_manager.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)
    if step is not None:
        mark_finished(context.scene, step)
    return result
