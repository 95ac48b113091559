"""The mesh processing step on the Blender side: CDT from mathutils, mesh files read with
Blender's importers, and M_combined shown with a material per semantic class.

The pipeline's mesh step (blender/pipeline.py) calls its two halves, `mesh_processing_work`
(no bpy calls after reading the scan's own mesh) and `show_mesh_processing`.
"""

from __future__ import annotations

from typing import Callable

import bpy
import numpy as np
from mathutils.geometry import delaunay_2d_cdt

from ..core.mesh_processing.process import (OBJECT_LABEL, MeshProcessingResult,
                                            MeshProcessingSettings, check_original,
                                            estimates_layout, original_mesh, process_mesh)
from ..core.pipeline.timing import StepClock
from ..core.scan import Scan
from .datablocks import undone_on_error
from .mesh_io import mesh_object, read_mesh_file
from .scene_building import new_collection, replace_collection, roomrecon_collection

MESH_COLLECTION = "Mesh Processing"

#: delaunay_2d_cdt's output type 1: the triangles inside the constraint edges.
CDT_INSIDE = 1

def mathutils_cdt(points: np.ndarray, edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Constrained Delaunay triangulation of 2-D points inside the constraint edges."""
    vertices, _, faces, _, _, _ = delaunay_2d_cdt(
        [tuple(p) for p in np.asarray(points, float)], [tuple(e) for e in np.asarray(edges, int)],
        [], CDT_INSIDE, 1e-9)
    return np.array([tuple(v) for v in vertices]), np.array(faces, dtype=np.int64).reshape(-1, 3)


def label_name(label: int, wall_count: int) -> str:
    """The object name of one semantic group."""
    if label == OBJECT_LABEL:
        return "Objects"
    if label < wall_count:
        return f"Wall_{label:02d}_mesh"
    return "Floor_mesh" if label == wall_count else "Ceiling_mesh"


def mesh_processing_work(scan: Scan, settings: MeshProcessingSettings, clock: StepClock
                         ) -> Callable[[Callable[[float, str], None]], MeshProcessingResult]:
    """The mesh processing computation, ready to run. A scan's own mesh is read here with
    Blender's importer; the rest (fusion, filtering, remeshing) makes no bpy calls, so the
    UI can run it in a worker thread."""
    own = None
    if scan.mesh_path is not None:
        with clock.step("fusion"):
            own = original_mesh(scan, settings.fusion, read_mesh_file)

    def work(progress: Callable[[float, str], None]) -> MeshProcessingResult:
        original = own
        if original is None:
            with clock.step("fusion"):
                original = original_mesh(scan, settings.fusion, read_mesh_file, progress)
        source = str(scan.mesh_path or scan.root)
        warnings = [] if estimates_layout(scan.layout, settings) else \
            check_original(original, scan.layout, source)
        progress(0.8, "Filtering and remeshing")
        cameras = np.array([frame.camera_to_world[:3, 3] for frame in scan.frames]
                           ).reshape(-1, 3)
        result = process_mesh(scan.layout, original, settings, mathutils_cdt, clock, cameras,
                              source)
        result.warnings += warnings
        return result

    return work


def show_mesh_processing(scene: bpy.types.Scene, scan: Scan, result: MeshProcessingResult,
                         separate_objects: bool = False) -> None:
    """M_original (hidden) and M_combined in a "Mesh Processing" collection that replaces an
    earlier run's; on failure the scene is left as it was."""
    old = bpy.data.collections.get(MESH_COLLECTION)
    with undone_on_error():
        collection = new_collection(scene, MESH_COLLECTION, roomrecon_collection(scene))
        walls = len(result.layout.walls)
        hidden = mesh_object("M_original", result.original, collection)
        hidden.hide_viewport = hidden.hide_render = True
        mesh_object("M_combined", result.combined, collection, walls)
        if separate_objects:
            for label in np.unique(result.combined.labels):
                part = result.combined.subset(result.combined.labels == label)
                mesh_object(label_name(int(label), walls), part, collection, walls)
    replace_collection(old, collection, MESH_COLLECTION)
