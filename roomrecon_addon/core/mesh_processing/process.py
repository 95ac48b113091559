"""The mesh processing step: M_original (the scan's mesh, or fused depth) filtered against
the layout into M_filtered, the layout remeshed, and both combined into M_combined with a
semantic label per face (-1 object, 0..N-1 wall i, N floor, N+1 ceiling).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import RoomReconError
from ..layout import Layout
from ..layout_geometry import point_in_polygon
from ..pipeline.timing import StepClock
from ..plane_frames import layout_plane_frames
from ..scan import Scan
from ..triangle_mesh import TriangleMesh, concatenate
from .filtering import FilterSettings, filter_mesh
from .fusion import FusionSettings, fused_mesh
from .layout_estimation import LayoutEstimationSettings, estimate_layout
from .layout_fit import LayoutFitSettings, fit_layout
from .loop_check import LoopCheck, check_loop
from .mbb import MinimumBoundingBox, layout_bounding_box
from .remeshing import RemeshSettings, Triangulate, horizontal_meshes, layout_mesh, remesh_walls

OBJECT_LABEL = -1
#: A mesh wider than this is not in metres.
MAX_ROOM_EXTENT_M = 100.0
#: Below this share of vertices inside the layout, the layout does not belong to the mesh.
MIN_ENCLOSED_SHARE = 0.3
ENCLOSED_MARGIN = 0.3


@dataclass(frozen=True)
class MeshProcessingSettings:
    """Fusion, filtering and remeshing; layout fitting unless `layout_fit` is None; layout
    estimation for a scan without a layout, or for every scan with `estimate_layout`."""

    fusion: FusionSettings = FusionSettings()
    filtering: FilterSettings = FilterSettings()
    remeshing: RemeshSettings = RemeshSettings()
    layout_fit: LayoutFitSettings | None = LayoutFitSettings()
    estimate_layout: bool = False
    estimation: LayoutEstimationSettings = LayoutEstimationSettings()


@dataclass
class MeshProcessingResult:
    """Every intermediate of the step, for the scene, the report and the next steps."""

    original: TriangleMesh
    filtered: TriangleMesh
    layout_mesh: TriangleMesh
    combined: TriangleMesh
    loop: LoopCheck
    mbb: MinimumBoundingBox
    filter_counts: dict
    layout: Layout
    layout_fits: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)


def original_mesh(scan: Scan, settings: FusionSettings,
                  read_mesh: Callable[[Path, bool], TriangleMesh],
                  progress: Callable[[float, str], None] = lambda f, t: None) -> TriangleMesh:
    """M_original: the scan's own mesh when it has one, else its depth maps fused."""
    if scan.mesh_path is not None:
        return read_mesh(scan.mesh_path, scan.mesh_y_up)
    return fused_mesh(scan.frames, settings, progress)


def check_original(mesh: TriangleMesh, layout: Layout, source: str) -> list[str]:
    """Refuse an empty mesh, one in millimetres, or one the layout does not enclose."""
    if mesh.face_count == 0:
        raise RoomReconError(f"{source}: the mesh is empty")
    extent = float(np.ptp(mesh.vertices, axis=0).max())
    if extent > MAX_ROOM_EXTENT_M:
        raise RoomReconError(f"{source}: the mesh spans {extent:.0f} units; it looks like "
                             "millimetres, not metres (scale it by 0.001)")
    loop = check_loop(layout)
    inside = point_in_polygon(mesh.vertices[:, :2], _grown(loop.outline, ENCLOSED_MARGIN))
    inside &= ((mesh.vertices[:, 2] > layout.floor_height - ENCLOSED_MARGIN)
               & (mesh.vertices[:, 2] < layout.ceiling_height + ENCLOSED_MARGIN))
    share = float(inside.mean())
    if share < MIN_ENCLOSED_SHARE:
        raise RoomReconError(f"{source}: the layout encloses only {share:.0%} of the mesh; "
                             "are the layout and the scan from the same session?")
    if share < 0.8:
        return [f"{source}: {1 - share:.0%} of the mesh lies outside the layout"]
    return []


def _grown(outline: np.ndarray, margin: float) -> np.ndarray:
    """The outline pushed outwards from its centroid by about `margin`."""
    centre = outline.mean(axis=0)
    offsets = outline - centre
    return centre + offsets * (1 + margin / np.maximum(np.linalg.norm(offsets, axis=1,
                                                                      keepdims=True), 1e-9))


def estimates_layout(layout: Layout | None, settings: MeshProcessingSettings) -> bool:
    """Whether mesh processing estimates the layout from the scan rather than take `layout`."""
    return layout is None or settings.estimate_layout


def process_mesh(layout: Layout | None, original: TriangleMesh,
                 settings: MeshProcessingSettings, triangulate: Triangulate, clock: StepClock,
                 cameras: np.ndarray | None = None, source: str = "scan"
                 ) -> MeshProcessingResult:
    """Estimate the layout from `original` and the camera positions (N, 3) when there is
    none or the settings ask, fit it (unless fitting's settings are None), then filter,
    remesh and combine against it; timed under the paper's column names. The result holds
    the layout it used."""
    fits = {}
    if estimates_layout(layout, settings):
        with clock.step("layout_estimation"):
            layout = estimate_layout(original, np.zeros((0, 3)) if cameras is None else cameras,
                                     settings.estimation, source)
    if settings.layout_fit is not None:
        with clock.step("layout_fitting"):
            layout, fits = fit_layout(layout, original, settings.layout_fit)
    with clock.step("layout_parsing"):
        layout_plane_frames(layout)
    with clock.step("loop_check"):
        loop = check_loop(layout)
        mbb = layout_bounding_box(layout)
    with clock.step("form_floor_ceiling"):
        floor, ceiling = horizontal_meshes(layout, loop, mbb, settings.remeshing, triangulate)
    with clock.step("mesh_processing"):
        result = filter_mesh(original, layout, loop, settings.filtering)
        filtered = original.subset(result.keep)
        filtered.labels = np.full(filtered.face_count, OBJECT_LABEL)
        walls = remesh_walls(layout, settings.remeshing, triangulate)
        remeshed = layout_mesh(walls, floor, ceiling)
        combined = concatenate([remeshed, filtered])
    return MeshProcessingResult(original, filtered, remeshed, combined, loop, mbb,
                                result.counts(), layout, fits)
