"""Read pipeline results back from the scene, for steps run one at a time in the UI."""

from __future__ import annotations

import bpy
import numpy as np

from ..core.mesh_processing.process import OBJECT_LABEL
from ..core.triangle_mesh import TriangleMesh


def object_triangles(obj: bpy.types.Object) -> TriangleMesh:
    """A mesh object's triangles in world coordinates, with its rr_semantic labels if any."""
    mesh = obj.data
    mesh.calc_loop_triangles()
    vertices = np.empty(len(mesh.vertices) * 3)
    mesh.vertices.foreach_get("co", vertices)
    triangles = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int64)
    mesh.loop_triangles.foreach_get("vertices", triangles)
    matrix = np.array(obj.matrix_world)
    world = vertices.reshape(-1, 3) @ matrix[:3, :3].T + matrix[:3, 3]
    labels = None
    if "rr_semantic" in mesh.attributes:
        per_polygon = np.empty(len(mesh.polygons), dtype=np.int32)
        mesh.attributes["rr_semantic"].data.foreach_get("value", per_polygon)
        owners = np.empty(len(mesh.loop_triangles), dtype=np.int64)
        mesh.loop_triangles.foreach_get("polygon_index", owners)
        labels = per_polygon[owners]
    return TriangleMesh(world, triangles.reshape(-1, 3), labels)


def object_faces(combined: TriangleMesh) -> TriangleMesh | None:
    """The object faces (M_filtered) of M_combined read back; None without semantic labels."""
    return combined.subset(combined.labels == OBJECT_LABEL) if combined.labels is not None \
        else None


def layout_object_edits(scene: bpy.types.Scene, layout) -> tuple[list[np.ndarray], float, float]:
    """The layout's plane objects as the user left them: each wall's bottom corners (2, 2)
    in world x, y by wall index, and the floor's and the ceiling's heights (the layout's
    where their object is gone)."""
    from .scene_building import roomrecon_collection

    objects = roomrecon_collection(scene).objects
    walls = sorted((obj for obj in objects if obj.get("rr_plane") == "wall"),
                   key=lambda obj: obj["rr_wall_index"])
    bottoms = [_world_vertices(obj)[:2, :2] for obj in walls]
    heights = {}
    for name, default in (("floor", layout.floor_height), ("ceiling", layout.ceiling_height)):
        plane = next((obj for obj in objects if obj.get("rr_plane") == name), None)
        heights[name] = float(_world_vertices(plane)[:, 2].mean()) if plane else default
    return bottoms, heights["floor"], heights["ceiling"]


def _world_vertices(obj: bpy.types.Object) -> np.ndarray:
    """An object's mesh vertices in world coordinates, (N, 3)."""
    local = np.array([vertex.co[:] for vertex in obj.data.vertices], dtype=float)
    matrix = np.array(obj.matrix_world)
    return local @ matrix[:3, :3].T + matrix[:3, 3]
