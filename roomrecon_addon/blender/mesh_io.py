"""Triangle meshes between files, numpy arrays and Blender objects."""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np

from ..core import conventions
from ..core.errors import ScanFormatError
from ..core.mesh_processing.process import OBJECT_LABEL
from ..core.triangle_mesh import TriangleMesh, concatenate
from .datablocks import remove_created_since, snapshot
from .scene_reading import object_triangles

SEMANTIC_CLASSES = (("wall", (0.55, 0.65, 0.8, 1.0)), ("floor", (0.55, 0.4, 0.25, 1.0)),
                    ("ceiling", (0.92, 0.92, 0.9, 1.0)), ("object", (0.95, 0.55, 0.15, 1.0)))


def read_mesh_file(path: Path, y_up: bool = False) -> TriangleMesh:
    """A PLY or OBJ file's triangles in Blender's world, read with Blender's importer.

    The file is taken as it is (no axis change by the importer); `y_up` marks a file in
    ARKit's +Y-up world, which core.conventions converts. Duplicate faces are merged.
    """
    importers = {".ply": bpy.ops.wm.ply_import, ".obj": bpy.ops.wm.obj_import}
    importer = importers.get(path.suffix.lower())
    if importer is None:
        raise ScanFormatError(path, "unsupported mesh type (use .ply or .obj)")
    if not path.is_file():
        raise ScanFormatError(path, "mesh file is missing")
    before = snapshot()
    scene = bpy.data.scenes.new("RoomRecon mesh import")
    try:
        with bpy.context.temp_override(scene=scene, view_layer=scene.view_layers[0]):
            importer(filepath=str(path), forward_axis="Y", up_axis="Z")
        parts = [object_triangles(obj) for obj in scene.objects if obj.type == "MESH"]
    finally:
        remove_created_since(before)
    if not parts:
        raise ScanFormatError(path, "holds no mesh")
    mesh = concatenate(parts)
    if y_up:
        mesh.vertices = conventions.arkit_points_to_blender(mesh.vertices)
    return mesh


def _semantic_materials() -> list[bpy.types.Material]:
    materials = []
    for name, colour in SEMANTIC_CLASSES:
        material = bpy.data.materials.get(f"RR {name}") or bpy.data.materials.new(f"RR {name}")
        material.diffuse_color = colour
        materials.append(material)
    return materials


def mesh_object(name: str, mesh: TriangleMesh, collection: bpy.types.Collection,
                wall_count: int | None = None) -> bpy.types.Object:
    """A Blender object from arrays; with labels, an `rr_semantic` face attribute and a
    material per semantic class (needs `wall_count` to tell floor and ceiling apart)."""
    data = bpy.data.meshes.new(name)
    data.vertices.add(len(mesh.vertices))
    data.vertices.foreach_set("co", mesh.vertices.astype(np.float32).ravel())
    data.loops.add(mesh.face_count * 3)
    data.loops.foreach_set("vertex_index", mesh.faces.astype(np.int32).ravel())
    data.polygons.add(mesh.face_count)
    data.polygons.foreach_set("loop_start", np.arange(0, mesh.face_count * 3, 3, dtype=np.int32))
    data.update()
    if mesh.labels is not None:
        attribute = data.attributes.new("rr_semantic", "INT", "FACE")
        attribute.data.foreach_set("value", mesh.labels.astype(np.int32))
        for material in _semantic_materials():
            data.materials.append(material)
        classes = np.select([mesh.labels == OBJECT_LABEL, mesh.labels < wall_count,
                             mesh.labels == wall_count], [3, 0, 1], 2)
        data.polygons.foreach_set("material_index", classes.astype(np.int32))
    obj = bpy.data.objects.new(name, data)
    collection.objects.link(obj)
    return obj
