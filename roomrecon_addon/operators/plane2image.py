"""roomrecon.plane_to_image: Plane2Image, one image per wall, floor and ceiling of M_textured,
rendered or baked orthographically."""

import bpy

from ..blender.pipeline import scene_layout
from ..blender.plane2image import plane_image_steps, textured_object
from ..blender.texturing import TEXTURED_OBJECT
from ..core.errors import RoomReconError
from ..core.pipeline.background_work import SteppedWork
from ..core.plane_frames import PIXELS_PER_METRE, layout_plane_frames
from ..core.settings import PLANE2IMAGE_ENGINES, Plane2ImageSettings
from ..properties import enum_items
from . import register_classes_factory
from .modal_step import ModalStep
from .progress import run_step


class ROOMRECON_OT_plane_to_image(ModalStep, bpy.types.Operator):
    """Render or bake each wall, the floor and the ceiling of the textured room to an image
    (engine and resolution from the panel unless given; Esc cancels)"""

    bl_idname = "roomrecon.plane_to_image"
    bl_label = "Plane2Image"
    bl_options = {"REGISTER", "UNDO"}
    step = "plane2image"
    blocks_edits = True  # its renders add and remove datablocks as they go

    engine: bpy.props.EnumProperty(name="Engine", items=enum_items(PLANE2IMAGE_ENGINES),
                                   default=Plane2ImageSettings().engine,
                                   description="How each plane becomes its image")
    pixels_per_metre: bpy.props.FloatProperty(name="Pixels per Meter",
                                              description="Resolution of the plane images",
                                              default=PIXELS_PER_METRE, min=10.0, max=2000.0)

    @classmethod
    def poll(cls, context):
        if not context.scene.roomrecon.scan_path:
            cls.poll_message_set("Import a scan first (Import Scan, or Sample Room)")
            return False
        if bpy.data.objects.get(TEXTURED_OBJECT) is None:
            cls.poll_message_set("Run Texture first: Plane2Image renders the textured room")
            return False
        if context.mode != "OBJECT":
            cls.poll_message_set("Switch the 3D Viewport to Object Mode")
            return False
        return True

    def _steps(self, context, progress=lambda fraction, text: None):
        """The per-plane renders of the imported scan's layout (a generator)."""
        props = context.scene.roomrecon
        for name in ("engine", "pixels_per_metre"):
            if not self.properties.is_property_set(name):
                setattr(self, name, getattr(props.plane2image, name))
        textured = textured_object()
        if not props.scan_path:
            raise RoomReconError("Plane2Image needs the scan's layout: import a scan first")
        frames = layout_plane_frames(scene_layout(context.scene))
        self._count = len(frames)
        return plane_image_steps(textured, frames, self.engine, self.pixels_per_metre,
                                 progress)

    def execute(self, context):
        def work(progress):
            job = SteppedWork(self._steps(context, progress), self._count)
            while not job.done:
                job.advance()
            if job.error is not None:
                raise job.error
            return job.result

        images = run_step(self, context, work)
        if images is None:
            return {"CANCELLED"}
        self.report_result(context, images)
        return {"FINISHED"}

    def start_job(self, context):
        """In the UI: one plane rendered per timer tick."""
        steps = self._steps(context)
        return SteppedWork(steps, self._count)

    def apply(self, context, images) -> None:
        """Nothing to do: the renders made the plane images as they went."""

    def report_result(self, context, images) -> None:
        props = context.scene.roomrecon
        props.plane2image_status = (f"{len(images)} plane images at "
                                    f"{self.pixels_per_metre:g} px/m "
                                    f"({PLANE2IMAGE_ENGINES[self.engine][0]})")
        self.report({"INFO"}, props.plane2image_status)


classes = (ROOMRECON_OT_plane_to_image,)
register, unregister = register_classes_factory(classes)
