"""roomrecon.plane_to_image: Plane2Image, one image per wall, floor and ceiling of M_textured,
rendered or baked orthographically."""

from pathlib import Path

import bpy

from ..blender.plane2image import run_plane2image, textured_object
from ..blender.scan_import import read_scan
from ..core.errors import RoomReconError
from ..core.plane_frames import PIXELS_PER_METRE
from .progress import run_step

ENGINE_ITEMS = (
    ("WORKBENCH", "Workbench", "Orthographic Workbench render: flat light, texture colour"),
    ("CYCLES_BAKE", "Cycles Bake", "Cycles emission bake, selected to active, onto a quad "
                                   "per plane"),
    ("EEVEE", "EEVEE", "Orthographic EEVEE render (slow without a GPU)"),
)


class ROOMRECON_OT_plane_to_image(bpy.types.Operator):
    """Render or bake each wall, the floor and the ceiling of the textured room to an image
    (engine and resolution from the panel unless given)"""

    bl_idname = "roomrecon.plane_to_image"
    bl_label = "Plane2Image"
    bl_options = {"REGISTER", "UNDO"}

    engine: bpy.props.EnumProperty(name="Engine", items=ENGINE_ITEMS, default="WORKBENCH")
    pixels_per_metre: bpy.props.FloatProperty(name="Pixels per Metre",
                                              description="Resolution of the plane images",
                                              default=PIXELS_PER_METRE, min=10.0, max=2000.0)

    @classmethod
    def poll(cls, context):
        return context.mode == "OBJECT"

    def execute(self, context):
        props = context.scene.roomrecon
        for name in ("engine", "pixels_per_metre"):
            if not self.properties.is_property_set(name):
                setattr(self, name, getattr(props.plane2image, name))

        def work(progress):
            textured = textured_object()
            if not props.scan_path:
                raise RoomReconError("Plane2Image needs the scan's layout: import a scan first")
            scan = read_scan(Path(props.scan_path), props.import_settings())
            if scan.layout is None:
                raise RoomReconError(f"{props.scan_path}: the scan has no layout")
            return run_plane2image(scan.layout, self.engine, self.pixels_per_metre,
                                   progress=progress, textured=textured)

        images = run_step(self, context, work)
        if images is None:
            return {"CANCELLED"}
        props.plane2image_status = (f"{len(images)} plane images at "
                                    f"{self.pixels_per_metre:g} px/m ({self.engine})")
        self.report({"INFO"}, props.plane2image_status)
        return {"FINISHED"}


classes = (ROOMRECON_OT_plane_to_image,)
register, unregister = bpy.utils.register_classes_factory(classes)
