"""TSDF fusion of a scan's depth maps into M_original, then QEM simplification.

Open3D's tensor VoxelBlockGrid integrates each depth map at its pose (the legacy
ScalableTSDFVolume gave no triangles on real ARKit data here). Quadric decimation (Garland and
Heckbert's error metric) then halves the face count, as in the paper. It is pyfqmr's (Sven
Forstmann's fast variant: edges under a rising error threshold collapse in sweeps, instead of
one priority queue). On the sample room's 384k fused faces it takes 0.55 s where Open3D's
`simplify_quadric_decimation` took 2.6 s, and stays nearer the fused surface: the original
vertices lie within 6.8 mm of it (Open3D's: 124 mm, a few folded collapses), 0.34 mm on
average (0.41 mm).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import MissingDependencyError, RoomReconError
from ..scan import Frame
from ..triangle_mesh import TriangleMesh, canonical_order


@dataclass(frozen=True)
class FusionSettings:
    """The paper's capture parameters: 20 mm voxels, meshes simplified to 50 % of faces."""

    voxel_size: float = 0.02
    truncation_voxels: float = 4.0
    depth_max: float = 4.0
    simplify_ratio: float = 0.5
    #: The voxel hash map's first capacity (16^3-voxel blocks); Open3D doubles it as a scan
    #: needs more. A room of 20 m2 uses about 1500; reserving 60000 up front cost 2.9 s of
    #: zero-filling 2 GB.
    block_count: int = 2048
    #: A voxel is part of the surface once this many depth maps have seen it (Open3D's
    #: default: weight above 3). A scan's keyframes see furniture in few frames each: on the
    #: sample room's 120 frames four views kept 0.02 m2 of a 0.5 x 0.9 x 1.2 m box, three
    #: 0.1 m2, two 0.54 m2, and three views raised ours-mvstex's textured walls 0.2 dB. On
    #: the real iPhone scan (47, 61 and 83 m2 of surface) three views cost the hold-out 0.3
    #: dB (fitted layout; mvstex 0.17 dB as annotated), so four stays the default.
    min_views: int = 4


def _open3d():
    try:
        import open3d
    except ImportError as error:
        raise MissingDependencyError(f"TSDF fusion needs open3d ({error}); install open3d==0.20.0 "
                                     "(and the system library libusb-1.0)") from None
    return open3d


def fuse_depth(frames: list[Frame], settings: FusionSettings = FusionSettings(),
               progress: Callable[[float, str], None] = lambda f, t: None) -> TriangleMesh:
    """Integrate every frame's depth at its pose and extract the zero-level surface, in
    canonical order (the voxel hash map's order differs from run to run)."""
    o3d = _open3d()
    with_depth = [f for f in frames if f.depth is not None]
    if not with_depth:
        raise RoomReconError("TSDF fusion needs depth maps, and the scan has none")
    device = o3d.core.Device("CPU:0")
    grid = o3d.t.geometry.VoxelBlockGrid(
        attr_names=("tsdf", "weight"), attr_dtypes=(o3d.core.float32, o3d.core.float32),
        attr_channels=((1), (1)), voxel_size=settings.voxel_size, block_resolution=16,
        block_count=settings.block_count, device=device)
    fused = 0
    for number, frame in enumerate(with_depth):
        progress(number / len(with_depth), f"Fusing {frame.name}")
        values = frame.load_depth()
        if not np.any((values > 0) & (values <= settings.depth_max)):
            continue  # Open3D refuses a depth map that touches no voxel block
        depth = o3d.t.geometry.Image(o3d.core.Tensor(values, device=device))
        k = frame.depth_camera()
        intrinsic = o3d.core.Tensor(k.matrix, o3d.core.float64)
        extrinsic = o3d.core.Tensor(np.linalg.inv(frame.camera_to_world), o3d.core.float64)
        blocks = grid.compute_unique_block_coordinates(depth, intrinsic, extrinsic, 1.0,
                                                       settings.depth_max,
                                                       settings.truncation_voxels)
        grid.integrate(blocks, depth, intrinsic, extrinsic, 1.0, settings.depth_max,
                       settings.truncation_voxels)
        fused += 1
    if not fused:
        raise RoomReconError(f"TSDF fusion: no frame has depth within {settings.depth_max:g} "
                             "m (mesh.depth_max): check the depth maps")
    try:
        # Open3D keeps voxels whose weight (one per depth map) is above the threshold.
        mesh = grid.extract_triangle_mesh(weight_threshold=settings.min_views - 0.5
                                          ).to_legacy()
    except RuntimeError:  # Open3D fails on a grid with too little surface to extract
        raise RoomReconError("TSDF fusion produced no surface: check the depth maps and "
                             "poses (one or two frames are too few)") from None
    return canonical_order(TriangleMesh(np.asarray(mesh.vertices, dtype=np.float64),
                                        np.asarray(mesh.triangles, dtype=np.int64)))


def simplify(mesh: TriangleMesh, ratio: float) -> TriangleMesh:
    """Quadric decimation to about `ratio` of the faces, the mesh's open borders kept where
    they are (the edge of what the scan saw). It is deterministic: the same mesh in the same
    order (`canonical_order`) gives the same result."""
    try:
        import pyfqmr
    except ImportError as error:
        raise MissingDependencyError(f"mesh simplification needs pyfqmr ({error}); install "
                                     "pyfqmr==0.5.0") from None
    target = max(4, int(round(mesh.face_count * ratio)))
    simplifier = pyfqmr.Simplify()
    simplifier.setMesh(np.ascontiguousarray(mesh.vertices, np.float64),
                       np.ascontiguousarray(mesh.faces, np.int32))
    simplifier.simplify_mesh(target_count=target, aggressiveness=7, preserve_border=True,
                             verbose=False)
    vertices, faces, _ = simplifier.getMesh()
    return TriangleMesh(np.asarray(vertices, np.float64), np.asarray(faces, np.int64))


def fused_mesh(frames: list[Frame], settings: FusionSettings = FusionSettings(),
               progress: Callable[[float, str], None] = lambda f, t: None) -> TriangleMesh:
    """M_original from depth: fusion, then simplification to `simplify_ratio` of the faces."""
    mesh = fuse_depth(frames, settings, progress)
    if mesh.face_count == 0:
        raise RoomReconError("TSDF fusion produced no surface: check the depth maps and poses")
    return simplify(mesh, settings.simplify_ratio) if settings.simplify_ratio < 1 else mesh
