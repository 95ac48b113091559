"""roomrecon.revert_planes and roomrecon.export_room: the layout planes reverted to light
textured objects, and those exported as glTF with their plane images."""

import dataclasses
from pathlib import Path

import bpy
from bpy_extras.io_utils import ExportHelper

from ..blender.export import export_room
from ..blender.pipeline import scene_layout
from ..blender.revert import PLANES_COLLECTION, revert_layout, scene_plane_images
from ..core.errors import RoomReconError
from ..core.settings import ExportSettings
from ..properties import enum_items, export_file_path, with_format_extension
from . import register_classes_factory
from .progress import NeedsScan, run_step

_EXPORT_FIELDS = {f.name: f for f in dataclasses.fields(ExportSettings)}

#: The settings Export Room takes from the N-panel unless it is given them.
SCENE_SETTINGS = ("file_format", "image_format", "include_objects")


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


def _format_changed(self, context) -> None:
    """In the file browser, a new format rewrites the file name's extension (as Blender's
    glTF exporter does)."""
    browser = context.space_data
    if isinstance(browser, bpy.types.SpaceFileBrowser) and browser.params.filename:
        browser.params.filename = with_format_extension(browser.params.filename,
                                                        self.file_format)


class ROOMRECON_OT_export_room(bpy.types.Operator, ExportHelper):
    """Export the reverted planes (and optionally the objects) as glTF, images in planes/;
    by default to the panel's Export To path, in the panel's format"""

    bl_idname = "roomrecon.export_room"
    bl_label = "Export Room"
    step = "export"
    bl_options = {"REGISTER"}

    filename_ext = ""  # it follows the format: check() sets it
    filter_glob: bpy.props.StringProperty(default="*.glb;*.gltf", options={"HIDDEN"})
    file_format: bpy.props.EnumProperty(
        name="Format", items=enum_items(_EXPORT_FIELDS["file_format"].metadata["choices"]),
        default="GLB", description=_EXPORT_FIELDS["file_format"].metadata["help"],
        update=_format_changed)
    image_format: bpy.props.EnumProperty(
        name="Images", items=enum_items(_EXPORT_FIELDS["image_format"].metadata["choices"]),
        default="PNG", description=_EXPORT_FIELDS["image_format"].metadata["help"])
    include_objects: bpy.props.BoolProperty(
        name="Include Objects", default=False,
        description="Also export the object faces of the textured mesh (RoomRecon Textured)")

    @classmethod
    def poll(cls, context):
        collection = bpy.data.collections.get(PLANES_COLLECTION)
        if collection is not None and collection.objects:
            return True
        cls.poll_message_set("There are no reverted planes: run Revert Planes first")
        return False

    def invoke(self, context, event):
        self._take_scene_settings(context.scene)
        if not self.filepath:
            self.filepath = str(export_file_path(context.scene))
        return ExportHelper.invoke(self, context, event)

    def check(self, context):
        """Keep the file's extension that of the chosen format."""
        old = self.filepath
        self.filepath = with_format_extension(self.filepath, self.file_format)
        return self.filepath != old

    def execute(self, context):
        self._take_scene_settings(context.scene)
        path = Path(with_format_extension(self.filepath or str(export_file_path(
            context.scene)), self.file_format))
        self._remember(context.scene, path)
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

    def _take_scene_settings(self, scene) -> None:
        """The format, images and objects not given to the operator come from the panel."""
        for name in SCENE_SETTINGS:
            if not self.properties.is_property_set(name):
                setattr(self, name, getattr(scene.roomrecon.export, name))

    def _remember(self, scene, path: Path) -> None:
        """The panel keeps what was exported where: Run All exports there next time."""
        props = scene.roomrecon
        for name in SCENE_SETTINGS:
            if getattr(props.export, name) != getattr(self, name):
                setattr(props.export, name, getattr(self, name))
        if export_file_path(scene) != path:
            props.export_path = str(path)


classes = (ROOMRECON_OT_revert_planes, ROOMRECON_OT_export_room)

register, unregister = register_classes_factory(classes)
