"""The Plane2Image sub-panel: render or bake the plane images, and list the ones there are."""

import bpy

from ..blender.plane_images import plane_images
from .main_panel import RoomReconSidebar


class ROOMRECON_PT_plane2image(RoomReconSidebar, bpy.types.Panel):
    """Plane2Image: one orthographic image per wall, floor and ceiling of M_textured."""

    bl_label = "Plane2Image"
    bl_idname = "ROOMRECON_PT_plane2image"
    bl_parent_id = "ROOMRECON_PT_main"

    def draw(self, context):
        layout = self.layout
        layout.operator_menu_enum("roomrecon.plane_to_image", "engine", icon="RENDER_STILL")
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
