"""Scene-level RoomRecon state: the imported scan's path, settings and result figures."""

from __future__ import annotations

import bpy

from ..core.settings import ImportSettings


class ImportSettingsProperties:
    """The import settings as Blender properties, shared by the operator and the Scene."""

    story: bpy.props.IntProperty(name="Story", default=-1, min=-1,
                                 description="RoomPlan story to import (-1: the lowest)")
    create_cameras: bpy.props.BoolProperty(name="Cameras", default=False,
                                           description="Add a camera object per frame")
    import_mesh: bpy.props.BoolProperty(name="Scan Mesh", default=True,
                                        description="Add the scan's own mesh when it has one")

    def import_settings(self) -> ImportSettings:
        """These properties as core settings."""
        return ImportSettings(self.story, self.create_cameras, self.import_mesh)

    def set_import_settings(self, settings: ImportSettings) -> None:
        """Copy core settings into these properties."""
        self.story, self.create_cameras = settings.story, settings.create_cameras
        self.import_mesh = settings.import_mesh


class RoomReconSceneProperties(ImportSettingsProperties, bpy.types.PropertyGroup):
    """Stored on each Scene as `scene.roomrecon`."""

    scan_path: bpy.props.StringProperty(name="Scan", subtype="FILE_PATH",
                                        description="The imported scan folder or layout file")
    scan_format: bpy.props.StringProperty(name="Format")
    frame_count: bpy.props.IntProperty(name="Frames")
    wall_count: bpy.props.IntProperty(name="Walls")
    closed: bpy.props.BoolProperty(name="Closed")
    floor_height: bpy.props.FloatProperty(name="Floor", unit="LENGTH")
    ceiling_height: bpy.props.FloatProperty(name="Ceiling", unit="LENGTH")
    import_status: bpy.props.StringProperty(name="Status")


classes = (RoomReconSceneProperties,)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register() -> None:
    """Register the property group and attach it to every Scene."""
    _register_classes()
    bpy.types.Scene.roomrecon = bpy.props.PointerProperty(type=RoomReconSceneProperties)


def unregister() -> None:
    """Detach the Scene property, then unregister the group."""
    del bpy.types.Scene.roomrecon
    _unregister_classes()
