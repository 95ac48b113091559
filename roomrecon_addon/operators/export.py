"""roomrecon.revert_planes and roomrecon.export_room: the layout planes reverted to light
textured objects, and those exported as glTF with their plane images."""

from pathlib import Path

import bpy
from bpy_extras.io_utils import ExportHelper

from ..blender.export import export_room
from ..blender.pipeline import scene_layout
from ..blender.revert import PLANES_COLLECTION, revert_layout, scene_plane_images
from ..core.errors import RoomReconError
from .progress import NeedsScan, run_step

FILE_FORMATS = (("GLB", "glTF Binary (.glb)", "One file with the images embedded"),
                ("GLTF_SEPARATE", "glTF Separate (.gltf + .bin)",
                 "JSON and binary files that reference the images in planes/"))
IMAGE_FORMATS = (("PNG", "PNG", "Lossless"), ("JPEG", "JPEG", "Smaller files, no alpha"))


def reverted_planes() -> list:
    """The objects of the `RoomRecon Planes` collection, or an error saying to revert first."""
    collection = bpy.data.collections.get(PLANES_COLLECTION)
    if collection is None or not collection.objects:
        raise RoomReconError("no reverted planes: run Revert Planes first")
    return list(collection.objects)


class ROOMRECON_OT_revert_planes(NeedsScan, bpy.types.Operator):
    """Revert the layout planes to light quads and polygons textured by their plane images"""

    bl_idname = "roomrecon.revert_planes"
    bl_label = "Revert Planes"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):

        def work(progress):
            layout = scene_layout(context.scene)
            images = scene_plane_images(layout)
            return revert_layout(context.scene, layout, None, images), len(images)

        result = run_step(self, context, work)
        if result is None:
            return {"CANCELLED"}
        objects, textured = result
        self.report({"INFO"}, f"{len(objects)} planes reverted, {textured} with plane images")
        return {"FINISHED"}


class ROOMRECON_OT_export_room(bpy.types.Operator, ExportHelper):
    """Export the reverted planes (and optionally the objects) as glTF, images in planes/"""

    bl_idname = "roomrecon.export_room"
    bl_label = "Export Room"
    step = "export"
    bl_options = {"REGISTER"}

    filename_ext = ".glb"
    filter_glob: bpy.props.StringProperty(default="*.glb;*.gltf", options={"HIDDEN"})
    file_format: bpy.props.EnumProperty(name="Format", items=FILE_FORMATS, default="GLB")
    image_format: bpy.props.EnumProperty(name="Images", items=IMAGE_FORMATS, default="PNG")
    include_objects: bpy.props.BoolProperty(
        name="Include Objects", default=False,
        description="Also export the object faces of the textured mesh (RoomRecon Textured)")

    def invoke(self, context, event):
        if not self.filepath:
            self.filepath = "room.glb"
        return ExportHelper.invoke(self, context, event)

    def execute(self, context):
        path = Path(self.filepath)
        result = run_step(self, context, lambda progress: export_room(
            context.scene, reverted_planes(), path.parent, self.file_format, self.image_format,
            self.include_objects, name=path.stem or "room"))
        if result is None:
            return {"CANCELLED"}
        for warning in result.warnings:
            self.report({"WARNING"}, warning)
        context.scene.roomrecon.export_status = (f"{result.path.name}: "
                                                 f"{len(result.plane_images)} plane images")
        self.report({"INFO"}, f"Exported {result.path} with {len(result.plane_images)} "
                              f"plane images")
        return {"FINISHED"}


classes = (ROOMRECON_OT_revert_planes, ROOMRECON_OT_export_room)

register, unregister = bpy.utils.register_classes_factory(classes)
