"""Render a simulated room with Cycles on the CPU: emission-only, exact texture colours.

Every surface emits its appearance (albedo times baked lighting), so a pixel shows the
texture colour at the point its centre sees, with no noise: one sample per pixel at the
pixel centre, no bounces, no dither, the Standard view transform.
"""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import bpy
import numpy as np

from ..core import conventions
from ..core.formats.blender_lens import blender_camera_settings
from ..core.pipeline.lazy_import import lazy_module
from ..core.scan import Intrinsics
from ..core.simulation.appearance import PlaneAppearance, irradiance
from ..core.simulation.geometry import Box, RoomGeometry
from ..core.simulation.textures import evaluate
from .datablocks import remove_created_since, snapshot

cv2 = lazy_module("cv2", "opencv-python-headless")

SCENE_NAME = "RoomRecon simulation"
FURNITURE_TEXELS_PER_METRE = 256
BACKGROUND = (0.5, 0.5, 0.5)


def _emission_material(name: str, image: bpy.types.Image, repeat: bool,
                       strength: float = 1.0) -> bpy.types.Material:
    """A material that emits `image` at `strength` (a face's baked light level)."""
    material = bpy.data.materials.new(name)
    material.use_nodes = True
    nodes, links = material.node_tree.nodes, material.node_tree.links
    nodes.clear()
    texture = nodes.new("ShaderNodeTexImage")
    texture.image, texture.interpolation = image, "Linear"
    texture.extension = "REPEAT" if repeat else "EXTEND"
    emission = nodes.new("ShaderNodeEmission")
    emission.inputs["Strength"].default_value = strength
    output = nodes.new("ShaderNodeOutputMaterial")
    links.new(texture.outputs["Color"], emission.inputs["Color"])
    links.new(emission.outputs["Emission"], output.inputs["Surface"])
    return material


def _load_image(path: Path) -> bpy.types.Image:
    image = bpy.data.images.load(str(path))
    image.colorspace_settings.name = "sRGB"
    return image


def _write_png(path: Path, rgb: np.ndarray) -> None:
    """Write float RGB 0..1 as an 8-bit sRGB PNG."""
    path.parent.mkdir(parents=True, exist_ok=True)
    pixels = np.clip(np.round(rgb * 255.0), 0, 255).astype(np.uint8)
    if not cv2.imwrite(str(path), cv2.cvtColor(pixels, cv2.COLOR_RGB2BGR)):
        raise OSError(f"{path}: could not write the image")


def _plane_object(scene, appearance: PlaneAppearance, geometry: RoomGeometry, texture_dir: Path,
                  pixels_per_metre: float) -> None:
    frame = appearance.frame
    path = texture_dir / f"{frame.name}.png"
    _write_png(path, appearance.rendered)
    if frame.name.startswith("wall_"):
        index = int(frame.name.split("_")[1])
        a, b = geometry.wall_starts[index], geometry.wall_ends[index]
        floor, ceiling = geometry.room.floor_height, geometry.room.ceiling_height
        vertices = np.array([[*a, floor], [*b, floor], [*b, ceiling], [*a, ceiling]])
    else:
        height = geometry.room.floor_height if frame.name == "floor" else geometry.room.ceiling_height
        vertices = np.c_[geometry.outline, np.full(len(geometry.outline), height)]
    mesh = bpy.data.meshes.new(frame.name)
    mesh.from_pydata([tuple(v) for v in vertices], [], [list(range(len(vertices)))])
    width, height = frame.image_size(pixels_per_metre)
    columns, rows = frame.world_to_pixel(vertices, pixels_per_metre)
    uv = mesh.uv_layers.new()
    for loop in mesh.loops:
        i = loop.vertex_index
        uv.data[loop.index].uv = ((columns[i] + 0.5) / width, 1.0 - (rows[i] + 0.5) / height)
    mesh.materials.append(_emission_material(frame.name, _load_image(path), repeat=False))
    obj = bpy.data.objects.new(frame.name, mesh)
    scene.collection.objects.link(obj)


def _box_object(scene, box: Box, geometry: RoomGeometry, image: bpy.types.Image) -> None:
    """A furniture box: UVs in metres over a repeating tile, each face its own material
    emitting at the face's light level."""
    corners = box.corners()
    faces = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]]
    mesh = bpy.data.meshes.new("furniture")
    mesh.from_pydata([tuple(c) for c in corners], [], faces)
    mesh.validate()
    uv = mesh.uv_layers.new()
    for polygon in mesh.polygons:
        points = corners[[mesh.loops[i].vertex_index for i in polygon.loop_indices]]
        normal = np.array(polygon.normal)
        axis_u = (points[1] - points[0]) / np.linalg.norm(points[1] - points[0])
        axis_v = np.cross(normal, axis_u)
        level = float(np.clip(irradiance(geometry, np.array([polygon.center]), normal, True)[0],
                              0.0, 1.0))
        for loop_index, point in zip(polygon.loop_indices, points):
            uv.data[loop_index].uv = ((point - points[0]) @ axis_u, (point - points[0]) @ axis_v)
        mesh.materials.append(_emission_material("furniture", image, repeat=True, strength=level))
        polygon.material_index = polygon.index
    obj = bpy.data.objects.new("furniture", mesh)
    scene.collection.objects.link(obj)


def _furniture_images(geometry: RoomGeometry, texture_dir: Path) -> list[bpy.types.Image]:
    """A one-metre repeating tile of each furniture piece's texture."""
    images = []
    size = FURNITURE_TEXELS_PER_METRE
    rows, columns = np.mgrid[0:size, 0:size]
    s, t = (columns + 0.5) / size, 1.0 - (rows + 0.5) / size
    for index, piece in enumerate(geometry.room.furniture):
        path = texture_dir / f"furniture_{index:02d}.png"
        _write_png(path, evaluate(piece.texture, s, t, (1.0, 1.0), geometry.room.source_dir))
        images.append(_load_image(path))
    return images


def build_render_scene(geometry: RoomGeometry, appearances: list[PlaneAppearance],
                       texture_dir: Path, pixels_per_metre: float) -> bpy.types.Scene:
    """A new scene holding the room's emissive planes and furniture, set up for rendering."""
    scene = bpy.data.scenes.new(SCENE_NAME)
    for appearance in appearances:
        _plane_object(scene, appearance, geometry, texture_dir, pixels_per_metre)
    images = _furniture_images(geometry, texture_dir)
    for box in geometry.boxes:
        _box_object(scene, box, geometry, images[box.furniture])
    world = bpy.data.worlds.new(SCENE_NAME)
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (*BACKGROUND, 1.0)
    scene.world = world
    camera = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    scene.collection.objects.link(camera)
    scene.camera = camera
    _configure_render(scene)
    return scene


def _configure_render(scene: bpy.types.Scene) -> None:
    scene.render.engine = "CYCLES"
    cycles = scene.cycles
    cycles.device = "CPU"
    cycles.samples = 1
    cycles.use_adaptive_sampling = False
    cycles.use_denoising = False
    cycles.max_bounces = 0
    cycles.filter_width = 0.01
    cycles.seed = 0
    cycles.use_animated_seed = False
    scene.render.use_persistent_data = True
    scene.render.dither_intensity = 0.0
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.render.image_settings.color_depth = "8"
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    scene.display_settings.display_device = "sRGB"


def set_camera(scene: bpy.types.Scene, k: Intrinsics, camera_to_world: np.ndarray) -> None:
    """Point the scene camera like an OpenCV camera with intrinsics `k`."""
    settings = blender_camera_settings(k)
    data = scene.camera.data
    data.lens, data.sensor_fit = settings.lens, settings.sensor_fit
    data.sensor_width, data.sensor_height = settings.sensor_width, settings.sensor_height
    data.shift_x, data.shift_y = settings.shift_x, settings.shift_y
    data.clip_start, data.clip_end = 0.01, 100.0
    scene.render.resolution_x, scene.render.resolution_y = settings.resolution_x, settings.resolution_y
    scene.render.pixel_aspect_x = settings.pixel_aspect_x
    scene.render.pixel_aspect_y = settings.pixel_aspect_y
    scene.camera.matrix_world = conventions.opencv_to_opengl_camera(camera_to_world).T.tolist()


@contextmanager
def quiet_stdout() -> Iterator[None]:
    """Silence Blender's per-render log lines, which it prints from C to file descriptor 1."""
    sys.stdout.flush()
    saved = os.dup(1)
    with open(os.devnull, "wb") as devnull:
        os.dup2(devnull.fileno(), 1)
    try:
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def render_view(scene: bpy.types.Scene, k: Intrinsics, camera_to_world: np.ndarray,
                path: Path) -> None:
    """Render one view to a PNG file."""
    set_camera(scene, k, camera_to_world)
    path.parent.mkdir(parents=True, exist_ok=True)
    scene.render.filepath = str(path)
    with quiet_stdout():
        bpy.ops.render.render(write_still=True, scene=scene.name)
    pixels = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if pixels is None:
        raise OSError(f"{path}: Cycles did not write the render")
    # Re-encoding drops Cycles' render-time metadata, so equal renders give equal files.
    cv2.imwrite(str(path), pixels)


class RenderSession:
    """A render scene that exists only inside a `with` block, removed with all it made."""

    def __init__(self, geometry: RoomGeometry, appearances: list[PlaneAppearance],
                 texture_dir: Path, pixels_per_metre: float):
        self._arguments = (geometry, appearances, texture_dir, pixels_per_metre)

    def __enter__(self) -> bpy.types.Scene:
        self._before = snapshot()
        self.scene = build_render_scene(*self._arguments)
        return self.scene

    def __exit__(self, *exc) -> None:
        remove_created_since(self._before)
