"""The Plane2Image sub-panel: render or bake the plane images, and list the ones there are."""

import bpy

from ..blender.plane_images import plane_images
from .main_panel import StepPanel, draw_settings, draw_step_status, property_split


class ROOMRECON_PT_plane2image(StepPanel, bpy.types.Panel):
    """Plane2Image: one orthographic image per wall, floor and ceiling of M_textured."""

    bl_options = {"DEFAULT_CLOSED"}
    step = "plane2image"

    def draw(self, context):
        layout = property_split(self.layout)
        props = context.scene.roomrecon
        draw_settings(layout, props.plane2image, ("engine", "pixels_per_metre"))
        layout.operator("roomrecon.plane_to_image", icon="RENDER_STILL")
        draw_step_status(layout, context, "plane2image", props.plane2image_status)
        images = plane_images()
        if not images:
            layout.label(text="No plane images yet")
            return
        column = layout.column(align=True)
        for image in images:
            width, height = image.size
            column.label(text=f"{image.get('rr_plane', image.name)}: {width} x {height}",
                         icon="IMAGE_DATA")


classes = (ROOMRECON_PT_plane2image,)
register, unregister = bpy.utils.register_classes_factory(classes)
