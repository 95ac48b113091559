"""roomrecon.plane_to_image: Plane2Image, one image per wall, floor and ceiling of M_textured,
rendered or baked orthographically."""

import bpy

from ..blender.plane2image import plane_image_steps, textured_object
from ..blender.step_status import mark_failed, mark_finished
from ..blender.pipeline import scene_scan
from ..core.errors import RoomReconError
from ..core.plane_frames import PIXELS_PER_METRE, layout_plane_frames
from .modal_step import modal_wanted, refused_while_busy, start_modal, stop_modal
from .progress import run_step

ENGINE_ITEMS = (
    ("WORKBENCH", "Workbench", "Orthographic Workbench render: flat light, texture colour"),
    ("CYCLES_BAKE", "Cycles Bake", "Cycles emission bake, selected to active, onto a quad "
                                   "per plane"),
    ("EEVEE", "EEVEE", "Orthographic EEVEE render (slow without a GPU)"),
)


class ROOMRECON_OT_plane_to_image(bpy.types.Operator):
    """Render or bake each wall, the floor and the ceiling of the textured room to an image
    (engine and resolution from the panel unless given; Esc cancels)"""

    bl_idname = "roomrecon.plane_to_image"
    bl_label = "Plane2Image"
    bl_options = {"REGISTER", "UNDO"}
    step = "plane2image"

    engine: bpy.props.EnumProperty(name="Engine", items=ENGINE_ITEMS, default="WORKBENCH")
    pixels_per_metre: bpy.props.FloatProperty(name="Pixels per Metre",
                                              description="Resolution of the plane images",
                                              default=PIXELS_PER_METRE, min=10.0, max=2000.0)

    @classmethod
    def poll(cls, context):
        return context.mode == "OBJECT"

    def _steps(self, context, progress=lambda fraction, text: None):
        """The per-plane renders of the imported scan's layout (a generator)."""
        props = context.scene.roomrecon
        for name in ("engine", "pixels_per_metre"):
            if not self.properties.is_property_set(name):
                setattr(self, name, getattr(props.plane2image, name))
        textured = textured_object()
        if not props.scan_path:
            raise RoomReconError("Plane2Image needs the scan's layout: import a scan first")
        scan = scene_scan(context.scene)
        if scan.layout is None:
            raise RoomReconError(f"{props.scan_path}: the scan has no layout")
        frames = layout_plane_frames(scan.layout)
        self._count = len(frames)
        return plane_image_steps(textured, frames, self.engine, self.pixels_per_metre,
                                 progress)

    def execute(self, context):
        def work(progress):
            steps = self._steps(context, progress)
            while True:
                try:
                    next(steps)
                except StopIteration as finished:
                    return finished.value

        images = run_step(self, context, work)
        if images is None:
            return {"CANCELLED"}
        self._report_result(context, images)
        return {"FINISHED"}

    def invoke(self, context, event):
        """In the UI: one plane per timer tick, progress in the status bar, Esc cancels."""
        if not modal_wanted(context):
            return self.execute(context)
        if refused_while_busy(self):
            return {"CANCELLED"}
        try:
            self._generator, self._done = self._steps(context), 0
        except (RoomReconError, OSError) as error:
            self.report({"ERROR"}, str(error))
            mark_failed(context.scene, self.step)
            return {"CANCELLED"}
        return start_modal(self, context, 0.05)

    def modal(self, context, event):
        if event.type == "ESC":
            self._generator.close()
            stop_modal(self, context)
            self.report({"WARNING"}, "Plane2Image cancelled; nothing was changed")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"RUNNING_MODAL"}  # no edits while it renders: it removes what it made
        try:
            name = next(self._generator)
        except StopIteration as finished:
            stop_modal(self, context)
            mark_finished(context.scene, self.step)
            self._report_result(context, finished.value)
            return {"FINISHED"}
        except (RoomReconError, OSError) as error:
            stop_modal(self, context)
            self.report({"ERROR"}, str(error))
            mark_failed(context.scene, self.step)
            return {"CANCELLED"}
        self._done += 1
        context.window_manager.progress_update(int(100 * self._done / self._count))
        context.workspace.status_text_set(f"RoomRecon Plane2Image: {name} done "
                                          f"({self._done} of {self._count}; Esc cancels)")
        return {"RUNNING_MODAL"}

    def _report_result(self, context, images) -> None:
        props = context.scene.roomrecon
        props.plane2image_status = (f"{len(images)} plane images at "
                                    f"{self.pixels_per_metre:g} px/m ({self.engine})")
        self.report({"INFO"}, props.plane2image_status)


classes = (ROOMRECON_OT_plane_to_image,)
register, unregister = bpy.utils.register_classes_factory(classes)
