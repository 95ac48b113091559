"""colormapopt: Zhou and Koltun's colour map optimisation (Open3D's rigid optimiser) on
C_sampled. It colours vertices, so the layout faces are subdivided first until they can hold a
texture in their vertex colours; the colours are then baked into an atlas so that the rest of
the pipeline treats every method alike.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from ...errors import RoomReconError
from ...pipeline.lazy_import import lazy_module
from ...scan import Frame
from ...settings import TexturingSettings
from ...triangle_mesh import TriangleMesh, concatenate
from ..atlas import TextureAtlas
from ..views import load_rgb

cv2 = lazy_module("cv2", "opencv-python-headless")

#: Texels per side of the square cell that holds one face's colours in the baked atlas.
CELL_PX = 4


def subdivided(mesh: TriangleMesh, edge_m: float) -> TriangleMesh:
    """The mesh with its layout faces split (midpoint, 4 to 1) until their edges are at
    most about `edge_m`; object faces, already small, are kept."""
    import open3d as o3d

    labels = mesh.labels if mesh.labels is not None else np.full(mesh.face_count, -1)
    layout = mesh.subset(labels >= 0)
    objects = mesh.subset(labels < 0)
    if layout.face_count == 0:
        return mesh
    corners = layout.vertices[layout.faces]
    longest = np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2).max(axis=1)
    levels = int(np.clip(np.ceil(np.log2(np.median(longest) / edge_m)), 0, 6))
    pieces = []
    for label in np.unique(layout.labels):
        part = layout.subset(layout.labels == label)
        legacy = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(part.vertices),
                                           o3d.utility.Vector3iVector(part.faces))
        if levels:
            legacy = legacy.subdivide_midpoint(levels)
        faces = np.asarray(legacy.triangles)
        pieces.append(TriangleMesh(np.asarray(legacy.vertices), faces,
                                   np.full(len(faces), label)))
    return concatenate(pieces + [objects])


def optimised_vertex_colours(mesh: TriangleMesh, photos: list[Frame], iterations: int
                             ) -> np.ndarray:
    """Open3D's rigid colour map optimisation: per-vertex RGB (0..1)."""
    import open3d as o3d

    with_depth = [photo for photo in photos if photo.depth is not None]
    if not with_depth:
        raise RoomReconError("colormapopt needs RGB-D frames, but C_sampled has no depth maps")
    legacy = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices),
                                       o3d.utility.Vector3iVector(mesh.faces))
    images, trajectory = [], o3d.camera.PinholeCameraTrajectory()
    parameters = []
    for photo in with_depth:
        colour = (load_rgb(photo) * 255).round().astype(np.uint8)
        k = photo.intrinsics
        depth = cv2.resize(photo.load_depth().astype(np.float32), (k.width, k.height),
                           interpolation=cv2.INTER_NEAREST)
        images.append(o3d.geometry.RGBDImage.create_from_color_and_depth(
            o3d.geometry.Image(colour), o3d.geometry.Image(depth), depth_scale=1.0,
            depth_trunc=10.0, convert_rgb_to_intensity=False))
        camera = o3d.camera.PinholeCameraParameters()
        camera.intrinsic = o3d.camera.PinholeCameraIntrinsic(k.width, k.height, k.fx, k.fy,
                                                             k.cx, k.cy)
        camera.extrinsic = np.linalg.inv(photo.camera_to_world)
        parameters.append(camera)
    trajectory.parameters = parameters
    option = o3d.pipelines.color_map.RigidOptimizerOption(maximum_iteration=iterations)
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        coloured, _ = o3d.pipelines.color_map.run_rigid_optimizer(legacy, images, trajectory,
                                                                   option)
    return np.asarray(coloured.vertex_colors, dtype=np.float32)


def vertex_colour_atlas(mesh: TriangleMesh, colours: np.ndarray,
                        textured: np.ndarray | None = None) -> TextureAtlas:
    """Bake vertex colours into an atlas: one CELL_PX square cell per face, the face's
    triangle on texel centres inside it and the colours linear over the whole cell, texels
    past the triangle's long edge included, so that a renderer's bilinear lookup anywhere in
    the triangle reproduces the vertex-colour shading."""
    face_count = mesh.face_count
    per_row = 1
    while per_row * per_row < face_count:
        per_row *= 2
    side = per_row * CELL_PX
    rows, columns = np.mgrid[0:CELL_PX, 0:CELL_PX]
    last = CELL_PX - 1
    weights = np.stack([1 - (columns + rows) / last, columns / last, rows / last], axis=-1)
    cells = np.einsum("yxk,fkc->fyxc", weights, colours[mesh.faces])
    cells = np.clip(cells, 0.0, 1.0).astype(np.float32)
    atlas = np.zeros((side, side, 3), np.float32)
    cell_y, cell_x = np.divmod(np.arange(face_count), per_row)
    atlas.reshape(per_row, CELL_PX, per_row, CELL_PX, 3)[cell_y, :, cell_x] = cells
    corners = np.array([[0, 0], [last, 0], [0, last]], float)
    origin = np.c_[cell_x, cell_y] * CELL_PX
    pixels = origin[:, None, :] + corners[None]
    uvs = np.stack([(pixels[..., 0] + 0.5) / side, 1 - (pixels[..., 1] + 0.5) / side], axis=-1)
    face_atlas = np.zeros(face_count, int)
    if textured is not None:
        face_atlas[~textured] = -1
    return TextureAtlas([atlas], face_atlas, uvs, [])


def colour_map_texture(mesh: TriangleMesh, photos: list[Frame], settings: TexturingSettings,
                       progress: Callable[[float, str], None] = lambda f, t: None
                       ) -> tuple[TriangleMesh, TextureAtlas]:
    """The subdivided mesh and its baked atlas from colour map optimisation."""
    progress(0.1, "Subdividing for vertex colours")
    dense = subdivided(mesh, settings.colormap_edge_m)
    progress(0.2, f"Colour map optimisation on {dense.face_count} faces")
    colours = optimised_vertex_colours(dense, photos, settings.colormap_iterations)
    progress(0.9, "Baking vertex colours")
    unseen = ~np.any(colours > 0, axis=1)
    return dense, vertex_colour_atlas(dense, colours, ~unseen[dense.faces].all(axis=1))
