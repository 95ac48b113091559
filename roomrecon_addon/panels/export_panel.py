"""The Export sub-panel: the format and the one export path, revert the layout planes, then
export them as glTF."""

import bpy

from ..blender.revert import PLANES_COLLECTION, plane_image_node
from .main_panel import StepPanel, draw_export_path, draw_settings, draw_step_status, \
    property_split


class ROOMRECON_PT_export(StepPanel, bpy.types.Panel):
    """Export: format and path, the reverted planes, how many carry their image, and the
    export button."""

    bl_options = {"DEFAULT_CLOSED"}
    step = "export"

    def draw(self, context):
        layout = property_split(self.layout)
        props = context.scene.roomrecon
        draw_settings(layout, props.export, ("file_format", "image_format", "include_objects"))
        draw_export_path(layout, context)
        layout.operator("roomrecon.revert_planes", icon="MESH_PLANE")
        collection = bpy.data.collections.get(PLANES_COLLECTION)
        planes = list(collection.objects) if collection else []
        if planes:
            textured = sum(plane_image_node(obj) is not None for obj in planes)
            layout.label(text=f"{len(planes)} planes, {textured} textured")
        layout.operator("roomrecon.export_room", icon="EXPORT")
        draw_step_status(layout, context, "export", props.export_status)


classes = (ROOMRECON_PT_export,)

register, unregister = bpy.utils.register_classes_factory(classes)
