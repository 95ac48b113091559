"""roomrecon.plane_to_image: Plane2Image, one image per wall, floor and ceiling of M_textured,
rendered or baked orthographically."""

import bpy

from ..blender.plane2image import plane_image_steps, textured_object
from ..blender.step_status import mark_failed, mark_finished
from ..blender.pipeline import scene_scan
from ..core.errors import RoomReconError
from ..core.pipeline.background_work import SteppedWork
from ..core.settings import PLANE2IMAGE_ENGINES
from ..core.plane_frames import PIXELS_PER_METRE, layout_plane_frames
from ..properties import enum_items
from .modal_step import modal_tick, modal_wanted, refused_while_busy, start_modal
from .progress import run_step

class ROOMRECON_OT_plane_to_image(bpy.types.Operator):
    """Render or bake each wall, the floor and the ceiling of the textured room to an image
    (engine and resolution from the panel unless given; Esc cancels)"""

    bl_idname = "roomrecon.plane_to_image"
    bl_label = "Plane2Image"
    bl_options = {"REGISTER", "UNDO"}
    step = "plane2image"

    engine: bpy.props.EnumProperty(name="Engine", items=enum_items(PLANE2IMAGE_ENGINES),
                                   default="WORKBENCH")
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
            steps = self._steps(context)
        except (RoomReconError, OSError) as error:
            self.report({"ERROR"}, str(error))
            mark_failed(context.scene, self.step)
            return {"CANCELLED"}
        self._job = SteppedWork(steps, self._count)
        return start_modal(self, context, 0.05)

    def modal(self, context, event):
        outcome = modal_tick(self, context, event, self._job)
        if outcome == "RUNNING":
            return {"RUNNING_MODAL"}  # no edits while it renders: it removes what it made
        if outcome == "CANCELLED":
            return {"CANCELLED"}
        if self._job.error is not None:
            self.report({"ERROR"}, str(self._job.error))
            mark_failed(context.scene, self.step)
            return {"CANCELLED"}
        mark_finished(context.scene, self.step)
        self._report_result(context, self._job.result)
        return {"FINISHED"}

    def _report_result(self, context, images) -> None:
        props = context.scene.roomrecon
        props.plane2image_status = (f"{len(images)} plane images at "
                                    f"{self.pixels_per_metre:g} px/m ({self.engine})")
        self.report({"INFO"}, props.plane2image_status)


classes = (ROOMRECON_OT_plane_to_image,)
register, unregister = bpy.utils.register_classes_factory(classes)
