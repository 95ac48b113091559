"""The mesh processing step on the Blender side: CDT from mathutils, mesh files read with
Blender's importers, and M_combined shown with a material per semantic class.

Both the operator and batch/run.py call `run_mesh_processing`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import bpy
import numpy as np
from mathutils.geometry import delaunay_2d_cdt

from ..core.errors import ScanFormatError
from ..core.mesh_processing import (OBJECT_LABEL, MeshProcessingResult, MeshProcessingSettings,
                                    check_original, original_mesh, process_mesh)
from ..core.scan import Scan
from ..core.timing import StepClock
from ..core.triangle_mesh import TriangleMesh, concatenate
from .datablocks import remove_created_since, snapshot, undone_on_error
from .scene_reading import object_triangles
from .scene_building import COLLECTION_NAME, new_collection

#: delaunay_2d_cdt's output type 1: the triangles inside the constraint edges.
CDT_INSIDE = 1
SEMANTIC_CLASSES = (("wall", (0.55, 0.65, 0.8, 1.0)), ("floor", (0.55, 0.4, 0.25, 1.0)),
                    ("ceiling", (0.92, 0.92, 0.9, 1.0)), ("object", (0.95, 0.55, 0.15, 1.0)))


def mathutils_cdt(points: np.ndarray, edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Constrained Delaunay triangulation of 2-D points inside the constraint edges."""
    vertices, _, faces, _, _, _ = delaunay_2d_cdt(
        [tuple(p) for p in np.asarray(points, float)], [tuple(e) for e in np.asarray(edges, int)],
        [], CDT_INSIDE, 1e-9)
    return np.array([tuple(v) for v in vertices]), np.array(faces, dtype=np.int64).reshape(-1, 3)


def read_mesh_file(path: Path) -> TriangleMesh:
    """A PLY or OBJ file's triangles in world coordinates, read with Blender's importer."""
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
            importer(filepath=str(path))
        parts = [object_triangles(obj) for obj in scene.objects if obj.type == "MESH"]
    finally:
        remove_created_since(before)
    if not parts:
        raise ScanFormatError(path, "holds no mesh")
    return concatenate(parts)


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


def label_name(label: int, wall_count: int) -> str:
    """The object name of one semantic group."""
    if label == OBJECT_LABEL:
        return "Objects"
    if label < wall_count:
        return f"Wall_{label:02d}_mesh"
    return "Floor_mesh" if label == wall_count else "Ceiling_mesh"


def _parent_collection(scene: bpy.types.Scene) -> bpy.types.Collection:
    collection = bpy.data.collections.get(COLLECTION_NAME)
    if collection is None or collection.name not in scene.collection.children:
        collection = new_collection(scene, COLLECTION_NAME)
    return collection


def run_mesh_processing(scene: bpy.types.Scene, scan: Scan, settings: MeshProcessingSettings,
                        clock: StepClock, separate_objects: bool = False,
                        progress: Callable[[float, str], None] = lambda f, t: None
                        ) -> MeshProcessingResult:
    """M_original, filtering, remeshing and M_combined, shown in a "Mesh Processing" collection.

    On failure the scene is left as it was.
    """
    if scan.layout is None:
        raise ScanFormatError(scan.root, "mesh processing needs a layout, and the scan has none")
    with clock.step("capture"):
        original = original_mesh(scan, settings.fusion, read_mesh_file, progress)
    warnings = check_original(original, scan.layout, str(scan.mesh_path or scan.root))
    progress(0.8, "Filtering and remeshing")
    result = process_mesh(scan.layout, original, settings, mathutils_cdt, clock)
    result.warnings += warnings
    with undone_on_error():
        collection = new_collection(scene, "Mesh Processing", _parent_collection(scene))
        walls = len(scan.layout.walls)
        hidden = mesh_object("M_original", original, collection)
        hidden.hide_viewport = hidden.hide_render = True
        mesh_object("M_combined", result.combined, collection, walls)
        if separate_objects:
            for label in np.unique(result.combined.labels):
                part = result.combined.subset(result.combined.labels == label)
                mesh_object(label_name(int(label), walls), part, collection, walls)
    progress(1.0, "Mesh processed")
    return result
