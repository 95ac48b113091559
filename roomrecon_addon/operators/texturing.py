"""roomrecon.texture: texture M_combined with the chosen method and show M_textured.

In the UI it is modal: the texturing itself (no bpy calls) runs in a worker thread, the
status bar shows its progress and Esc cancels it. Scripts, Run All and background mode run
it straight through."""

from pathlib import Path

import bpy

from ..blender.capture_planning import run_acquisition
from ..blender.scan_import import read_scan
from ..blender.scene_reading import filtered_objects, object_triangles
from ..blender.step_status import mark_failed, mark_finished
from ..blender.texturing import show_textured, show_textures, texturing_work
from ..core.background_work import BackgroundWork, Cancelled
from ..core.errors import RoomReconError
from ..core.timing import StepClock
from .progress import run_step


class ROOMRECON_OT_texture(bpy.types.Operator):
    """Choose a view per face, level the seams and pack the atlases of M_textured (Esc
    cancels)"""

    bl_idname = "roomrecon.texture"
    bl_label = "Texture"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return bool(context.scene.roomrecon.scan_path)

    def _prepare(self, context, progress):
        """Everything that reads the scene (main thread): the work to run, and the layout."""
        props = context.scene.roomrecon
        combined = bpy.data.objects.get("M_combined")
        if combined is None:
            raise RoomReconError("Texturing needs M_combined: run Process Mesh first")
        scan = read_scan(Path(props.scan_path), props.import_settings())
        photos = Path(bpy.path.abspath(props.recaptured_path)) if props.recaptured_path \
            else None
        self._clock = StepClock()
        acquisition = run_acquisition(context.scene, scan, props.capture.to_settings(),
                                      self._clock, filtered_objects(), photos,
                                      lambda f, t: progress(0.2 * f, t))
        work = texturing_work(scan.layout, object_triangles(combined), scan.frames,
                              acquisition.sampled, acquisition.recaptured,
                              props.texturing.to_settings(), self._clock)
        return work, scan.layout

    def execute(self, context):
        def work(progress):
            texture, layout = self._prepare(context, progress)
            result = texture(lambda f, t: progress(0.2 + 0.8 * f, t))
            show_textured(context.scene, layout, result)
            return result

        result = run_step(self, context, work)
        if result is None:
            return {"CANCELLED"}
        self._report_result(context, result)
        return {"FINISHED"}

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        try:
            work, self._layout = self._prepare(context, lambda fraction, text: None)
        except (RoomReconError, OSError) as error:
            self.report({"ERROR"}, str(error))
            mark_failed(context.scene, "texturing")
            return {"CANCELLED"}
        self._job = BackgroundWork(work)
        window_manager = context.window_manager
        self._timer = window_manager.event_timer_add(0.2, window=context.window)
        window_manager.modal_handler_add(self)
        window_manager.progress_begin(0, 100)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type == "ESC":
            self._job.cancel()
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        context.window_manager.progress_update(int(100 * self._job.fraction))
        context.workspace.status_text_set(f"RoomRecon: {self._job.text} (Esc cancels)")
        if not self._job.done:
            return {"RUNNING_MODAL"}
        self._stop(context)
        if isinstance(self._job.error, Cancelled):
            self.report({"WARNING"}, "Texturing cancelled; M_textured is as it was")
            return {"CANCELLED"}
        try:
            if self._job.error is not None:
                raise self._job.error
            show_textured(context.scene, self._layout, self._job.result)
        except (RoomReconError, OSError) as error:
            self.report({"ERROR"}, str(error))
            mark_failed(context.scene, "texturing")
            return {"CANCELLED"}
        mark_finished(context.scene, "texturing")
        self._report_result(context, self._job.result)
        return {"FINISHED"}

    def _stop(self, context) -> None:
        window_manager = context.window_manager
        window_manager.event_timer_remove(self._timer)
        window_manager.progress_end()
        context.workspace.status_text_set(None)

    def _report_result(self, context, result) -> None:
        props = context.scene.roomrecon
        show_textures(context.screen)
        props.texturing_status = (f"{result.method}: {result.views_used} of "
                                  f"{len(result.frames)} photos used, "
                                  f"{100 * result.textured_share:.0f}% of faces textured "
                                  f"({self._clock.timings_ms['texturing']:.0f} ms)")
        self.report({"INFO"}, props.texturing_status)


classes = (ROOMRECON_OT_texture,)
register, unregister = bpy.utils.register_classes_factory(classes)
