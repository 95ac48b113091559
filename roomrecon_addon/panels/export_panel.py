"""The Export sub-panel: revert the layout planes, then export them as glTF."""

import bpy

from ..blender.revert import PLANES_COLLECTION, plane_image_node
from .main_panel import StepPanel, draw_step_status


class ROOMRECON_PT_export(StepPanel, bpy.types.Panel):
    """Export: the reverted planes, how many carry their image, and the export button."""

    step = "export"

    def draw(self, context):
        layout = self.layout
        layout.operator("roomrecon.revert_planes", icon="MESH_PLANE")
        collection = bpy.data.collections.get(PLANES_COLLECTION)
        planes = list(collection.objects) if collection else []
        if planes:
            textured = sum(plane_image_node(obj) is not None for obj in planes)
            layout.label(text=f"{len(planes)} planes, {textured} textured")
        row = layout.row()
        row.enabled = bool(planes)
        row.operator("roomrecon.export_room", icon="EXPORT")
        draw_step_status(layout, context, "export", context.scene.roomrecon.export_status)


classes = (ROOMRECON_PT_export,)

register, unregister = bpy.utils.register_classes_factory(classes)
