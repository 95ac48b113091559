"""Plane2Image in Blender (paper 3.7): each wall, the floor and the ceiling of M_textured
rendered orthographically (Workbench, EEVEE) or baked (Cycles EMIT, selected to active) to
its plane image, RGB plus alpha = 1 where the plane's textured faces cover the pixel.

Everything happens in a temporary scene that holds one plane at a time: a temporary object
with only that plane's textured faces (rr_semantic = the plane's label, material not
`RR untextured`), so other planes, furniture and the untextured faces are never seen.
The scene, its objects, cameras and images, and the one preference changed on the way
(anisotropic texture filtering, which blurs software-GPU renders) are removed or restored
afterwards. Renders are read back as linear EXR files and turned into sRGB like the
Standard view transform.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Generator, Iterator

import bpy
import numpy as np

from ..core import conventions
from ..core.errors import RoomReconError
from ..core.layout import Layout
from ..core.pipeline.lazy_import import lazy_module
from ..core.pipeline.parallel import worker_count
from ..core.pipeline.progress import Progress, no_progress
from ..core.settings import PLANE2IMAGE_ENGINES
from ..core.plane2image.atlas_lookup import (TexturedTriangles, plane_lookup, sampled_image,
                                             unseen_pixels)
from ..core.plane2image.cameras import (bake_quad, orthographic_view, plane_labels,
                                        srgb_from_linear)
from ..core.pipeline.timing import StepClock
from ..core.plane_frames import PIXELS_PER_METRE, PlaneFrame, layout_plane_frames
from .datablocks import remove_created_since, snapshot, undone_on_error
from .plane_images import (eight_bit_png, encoded_png, image_pixels, image_size,
                           new_plane_image, plane_image_from_file, plane_image_name,
                           remember_plane_images, remembered_pixels)
from .simulation import quiet_stdout
from .texturing import TEXTURED_OBJECT, UNTEXTURED_MATERIAL

cv2 = lazy_module("cv2", "opencv-python-headless")

SCENE_NAME = "RoomRecon Plane2Image"
UV_MAP = "UVMap"
#: Blender's engine names (EEVEE was BLENDER_EEVEE_NEXT in 4.2-4.5).
BLENDER_ENGINES = {"WORKBENCH": "BLENDER_WORKBENCH", "CYCLES_BAKE": "CYCLES",
                   "EEVEE": "BLENDER_EEVEE" if bpy.app.version >= (5, 0, 0)
                   else "BLENDER_EEVEE_NEXT"}
#: The bake casts rays from this far in front of the target quad, up to twice as far.
BAKE_CAGE_EXTRUSION = 0.01


@dataclass
class TexturedFaces:
    """M_textured's polygons as arrays: world vertices, loops, UVs, labels, materials."""

    vertices: np.ndarray
    loop_vertices: np.ndarray
    loop_starts: np.ndarray
    loop_totals: np.ndarray
    uvs: np.ndarray
    labels: np.ndarray
    material_indices: np.ndarray
    textured: np.ndarray
    materials: list

    @classmethod
    def read(cls, obj: bpy.types.Object) -> "TexturedFaces":
        """Read a textured mesh object; it needs the rr_semantic attribute and UV map UVMap."""
        if obj.type != "MESH" or "rr_semantic" not in obj.data.attributes:
            raise RoomReconError(f"{obj.name!r} has no rr_semantic face labels to find its "
                                 f"planes by")
        mesh = obj.data
        if UV_MAP not in mesh.uv_layers:
            raise RoomReconError(f"{obj.name!r} has no UV map {UV_MAP!r}")
        vertices = _array(mesh.vertices, "co", np.float32, 3)
        matrix = np.array(obj.matrix_world)
        materials = [slot.material for slot in obj.material_slots]
        material_indices = _array(mesh.polygons, "material_index", np.int32)
        textured_slots = np.array([_is_textured(m) for m in materials] + [False])
        return cls(vertices=vertices @ matrix[:3, :3].T + matrix[:3, 3],
                   loop_vertices=_array(mesh.loops, "vertex_index", np.int32),
                   loop_starts=_array(mesh.polygons, "loop_start", np.int32),
                   loop_totals=_array(mesh.polygons, "loop_total", np.int32),
                   uvs=_array(mesh.uv_layers[UV_MAP].data, "uv", np.float32, 2),
                   labels=_array(mesh.attributes["rr_semantic"].data, "value", np.int32),
                   material_indices=material_indices,
                   textured=textured_slots[np.minimum(material_indices, len(materials))],
                   materials=materials)


    def triangles(self, label: int) -> TexturedTriangles:
        """The textured faces labelled `label` as triangles (fans of their polygons), with
        their UVs and their material slot as the atlas index."""
        keep = np.flatnonzero((self.labels == label) & self.textured)
        totals = self.loop_totals[keep]
        fans = np.repeat(keep, np.maximum(totals - 2, 0))
        step = np.arange(len(fans)) - np.repeat(np.cumsum(totals - 2) - (totals - 2),
                                                np.maximum(totals - 2, 0))
        start = self.loop_starts[fans]
        loops = np.stack([start, start + step + 1, start + step + 2], axis=1)
        return TexturedTriangles(corners=self.vertices[self.loop_vertices[loops]],
                                 uvs=self.uvs[loops], atlas=self.material_indices[fans])

    def atlas_sizes(self) -> list[tuple[int, int]]:
        """(width, height) of each material slot's image (1 x 1 for a slot without one)."""
        return [image_size(node.image) if node else (1, 1)
                for node in map(_image_node, self.materials)]

    def atlases(self) -> tuple[list[np.ndarray], list[np.ndarray | None]]:
        """Each material slot's image (sRGB, top row first; one black pixel for a slot
        without one) and its alpha (None where opaque), as the direct lookup samples them."""
        images = [_material_image_pixels(material) for material in self.materials]
        return [rgb for rgb, _ in images], [alpha for _, alpha in images]


def _image_node(material: bpy.types.Material | None):
    """A material's image texture node holding an image, or None."""
    if material is None or material.node_tree is None:
        return None
    return next((node for node in material.node_tree.nodes
                 if node.type == "TEX_IMAGE" and node.image is not None), None)


def _material_image_pixels(material: bpy.types.Material | None
                           ) -> tuple[np.ndarray, np.ndarray | None]:
    """A material's image as the direct lookup samples it: (H, W, 3) RGB, top row first,
    uint8 for an 8-bit image (its exact values, a quarter of the memory), float32 otherwise;
    and its alpha (H, W), 0 at texels their view did not see (None when it has none). A
    packed PNG is decoded by OpenCV, or not at all when texturing has just made it."""
    node = _image_node(material)
    if node is None:
        return np.zeros((1, 1, 3), np.uint8), None
    packed = node.image.packed_file
    if packed is not None and not node.image.is_dirty:
        data = packed.data
        remembered = remembered_pixels(data)
        if remembered is not None:  # the atlas texturing just packed: not even Blender loads it
            return _split_decoded(remembered)
        if not node.image.is_float:
            decoded = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
            if (decoded is not None and decoded.dtype == np.uint8 and decoded.ndim == 3
                    and decoded.shape[1::-1] == image_size(node.image)):
                return _split_decoded(decoded)  # the packed PNG: 10x faster
    rgba = image_pixels(node.image)
    if not node.image.is_float:
        rgba = np.round(rgba * 255.0).astype(np.uint8)
    return np.ascontiguousarray(rgba[..., :3]), _alpha_if_any(rgba[..., 3])


def _split_decoded(decoded: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """OpenCV's BGR or BGRA decoding as RGB and alpha (None without one)."""
    if decoded.shape[2] == 3:
        return cv2.cvtColor(decoded, cv2.COLOR_BGR2RGB), None
    return cv2.cvtColor(decoded, cv2.COLOR_BGRA2RGB), _alpha_if_any(decoded[..., 3])


def _alpha_if_any(alpha: np.ndarray) -> np.ndarray | None:
    """An image's alpha channel (contiguous), or None when it is opaque everywhere."""
    opaque = 255 if alpha.dtype == np.uint8 else 1.0
    return None if alpha.min() >= opaque else np.ascontiguousarray(alpha)


def _array(collection, attribute: str, dtype, width: int = 1) -> np.ndarray:
    values = np.empty(len(collection) * width, dtype)
    collection.foreach_get(attribute, values)
    return values.reshape(-1, width) if width > 1 else values


def _is_textured(material: bpy.types.Material | None) -> bool:
    return material is not None and material.name.split(".")[0] != UNTEXTURED_MATERIAL


def plane_mesh(faces: TexturedFaces, label: int, name: str) -> bpy.types.Mesh | None:
    """A mesh of the textured faces labelled `label` (world coordinates), or None if none."""
    keep = (faces.labels == label) & faces.textured
    if not keep.any():
        return None
    starts, totals = faces.loop_starts[keep], faces.loop_totals[keep]
    new_starts = np.cumsum(totals) - totals
    loops = np.arange(totals.sum()) - np.repeat(new_starts - starts, totals)
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(faces.vertices))
    mesh.vertices.foreach_set("co", faces.vertices.astype(np.float32).ravel())
    mesh.loops.add(len(loops))
    mesh.loops.foreach_set("vertex_index", faces.loop_vertices[loops])
    mesh.polygons.add(len(starts))
    mesh.polygons.foreach_set("loop_start", new_starts.astype(np.int32))
    for material in faces.materials:
        mesh.materials.append(material)
    mesh.polygons.foreach_set("material_index", faces.material_indices[keep])
    mesh.uv_layers.new(name=UV_MAP).data.foreach_set("uv", faces.uvs[loops].ravel())
    mesh.update()
    return mesh


def _new_scene(engine: str) -> bpy.types.Scene:
    """The temporary scene, set up for exact texture colours at pixel centres."""
    scene = bpy.data.scenes.new(SCENE_NAME)
    scene.render.engine = BLENDER_ENGINES[engine]
    render = scene.render
    render.resolution_percentage = 100
    render.film_transparent = True
    render.dither_intensity = 0.0
    render.use_compositing = render.use_sequencer = False
    settings = render.image_settings
    settings.file_format, settings.color_depth, settings.color_mode = "PNG", "8", "RGBA"
    scene.view_settings.view_transform, scene.view_settings.look = "Standard", "None"
    scene.display_settings.display_device = "sRGB"
    if engine == "WORKBENCH":
        scene.display.render_aa = "OFF"
        shading = scene.display.shading
        shading.light, shading.color_type = "FLAT", "TEXTURE"
        shading.show_shadows = shading.show_cavity = shading.show_object_outline = False
    elif engine == "EEVEE":
        scene.eevee.taa_render_samples = 1
        scene.eevee.use_shadows = scene.eevee.use_raytracing = False
    else:
        cycles = scene.cycles
        cycles.device, cycles.samples, cycles.max_bounces = "CPU", 1, 0
        cycles.use_adaptive_sampling = cycles.use_denoising = False
        cycles.filter_width = 0.01
    camera = bpy.data.objects.new(f"{SCENE_NAME} camera", bpy.data.cameras.new(SCENE_NAME))
    camera.data.type, camera.data.sensor_fit = "ORTHO", "HORIZONTAL"
    scene.collection.objects.link(camera)
    scene.camera = camera
    return scene


@contextmanager
def _sharp_texture_filtering() -> Iterator[None]:
    """Turn anisotropic filtering off (software OpenGL blurs with it), then restore it."""
    system = bpy.context.preferences.system
    before = system.anisotropic_filter
    system.anisotropic_filter = "FILTER_0"
    try:
        yield
    finally:
        system.anisotropic_filter = before


def _render(scene: bpy.types.Scene, frame: PlaneFrame, pixels_per_metre: float,
            scratch: Path) -> Path:
    """Render the scene through the plane's orthographic camera to an 8-bit RGBA PNG (sRGB
    by the Standard view transform, straight alpha: 0 where nothing is drawn)."""
    view = orthographic_view(frame, pixels_per_metre)
    camera = scene.camera
    camera.data.ortho_scale = view.ortho_scale
    camera.data.clip_start, camera.data.clip_end = view.clip_start, view.clip_end
    camera.matrix_world = conventions.opencv_to_opengl_camera(view.camera_to_world).T.tolist()
    scene.render.resolution_x, scene.render.resolution_y = view.resolution
    scene.render.filepath = str(scratch / f"{frame.name}.png")
    try:
        with quiet_stdout():
            bpy.ops.render.render(write_still=True, scene=scene.name)
    except RuntimeError as error:
        raise RoomReconError(f"{scene.render.engine} could not render {frame.name}: "
                             f"{error}") from None
    return Path(scene.render.filepath)


def _bake(scene: bpy.types.Scene, source: bpy.types.Object, frame: PlaneFrame,
          pixels_per_metre: float) -> np.ndarray:
    """Bake the source's emission onto a quad that is the plane's image: linear RGBA."""
    width, height = frame.image_size(pixels_per_metre)
    image = bpy.data.images.new(f"{SCENE_NAME} {frame.name}", width, height, alpha=True,
                                float_buffer=True)
    image.generated_color = (0.0, 0.0, 0.0, 0.0)
    target = _target_quad(frame, pixels_per_metre, image)
    scene.collection.objects.link(target)
    selected = [source, target]
    view_layer = scene.view_layers[0]
    for obj in selected:
        obj.select_set(True, view_layer=view_layer)
    view_layer.objects.active = target
    with bpy.context.temp_override(scene=scene, view_layer=view_layer, active_object=target,
                                   object=target, selected_objects=selected,
                                   selected_editable_objects=selected), quiet_stdout():
        bpy.ops.object.bake(type="EMIT", use_selected_to_active=True,
                            cage_extrusion=BAKE_CAGE_EXTRUSION,
                            max_ray_distance=2 * BAKE_CAGE_EXTRUSION, margin=0,
                            use_clear=False, target="IMAGE_TEXTURES", save_mode="INTERNAL")
    return image_pixels(image)


def _target_quad(frame: PlaneFrame, pixels_per_metre: float,
                 image: bpy.types.Image) -> bpy.types.Object:
    """The bake target: the image's quad on the plane, its material holding `image`."""
    corners, uvs = bake_quad(frame, pixels_per_metre)
    mesh = bpy.data.meshes.new(image.name)
    mesh.from_pydata([tuple(c) for c in corners], [], [[0, 1, 2, 3]])
    mesh.uv_layers.new(name=UV_MAP).data.foreach_set("uv", uvs.astype(np.float32).ravel())
    material = bpy.data.materials.new(image.name)
    material.use_nodes = True
    node = material.node_tree.nodes.new("ShaderNodeTexImage")
    node.image = image
    material.node_tree.nodes.active = node
    mesh.materials.append(material)
    return bpy.data.objects.new(image.name, mesh)


def _plane_pixels(scene: bpy.types.Scene, engine: str, faces: TexturedFaces, label: int,
                  frame: PlaneFrame, pixels_per_metre: float, scratch: Path
                  ) -> tuple[np.ndarray, Path | None]:
    """One plane's image: sRGB RGB and the textured mask as alpha (all 0 without faces),
    and the rendered PNG that holds exactly those pixels (None for the bake). Where nothing
    covers a pixel the render's (straight alpha) or the bake's colour is 0."""
    width, height = frame.image_size(pixels_per_metre)
    mesh = plane_mesh(faces, label, f"{SCENE_NAME} {frame.name}")
    if mesh is None:
        return np.zeros((height, width, 4), np.float32), None
    source = bpy.data.objects.new(mesh.name, mesh)
    scene.collection.objects.link(source)
    try:
        if engine == "CYCLES_BAKE":
            linear = _bake(scene, source, frame, pixels_per_metre)
            textured = linear[..., 3] > 0.5
            rgba = srgb_from_linear(linear)
            rgba[..., 3] = textured
            return rgba, None
        path = _render(scene, frame, pixels_per_metre, scratch)
    finally:
        bpy.data.objects.remove(source)
        bpy.data.meshes.remove(mesh)
    rendered = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if rendered is None or rendered.shape[:2] != (height, width):
        raise RoomReconError(f"{path}: the render of {frame.name} is missing or mis-sized")
    return cv2.cvtColor(rendered, cv2.COLOR_BGRA2RGBA).astype(np.float32) / 255.0, path


def _plane_maker(engine: str, faces: TexturedFaces, frames: list[PlaneFrame],
                 labels: dict[str, int], pixels_per_metre: float, scratch: Path,
                 setup: ExitStack) -> Callable[[PlaneFrame], tuple[np.ndarray, Path | None]]:
    """What makes one plane's image with `engine` (see _plane_pixels): the direct lookup
    reads the atlases once; the engines render in a temporary scene with sharp texture
    filtering, both undone when `setup` closes."""
    if engine == "DIRECT":
        # The atlases are read while the first planes are rasterised, and the planes are
        # looked up side by side (OpenCV and numpy release the GIL); each is taken when its
        # turn comes, and closing `setup` drops the ones not yet begun.
        # Their PNGs' pixels are remembered once the pool is done, for post-texturing.
        encoded: dict[str, tuple[bytes, np.ndarray]] = {}
        setup.callback(lambda: remember_plane_images(
            {plane_image_name(name): pair for name, pair in encoded.items()}))
        pool = setup.enter_context(ThreadPoolExecutor(max_workers=worker_count()))
        setup.callback(pool.shutdown, wait=True, cancel_futures=True)
        atlases = pool.submit(faces.atlases)
        sizes = faces.atlas_sizes()

        def looked_up(frame: PlaneFrame) -> tuple[np.ndarray, Path]:
            lookup = plane_lookup(frame, faces.triangles(labels[frame.name]), sizes,
                                  pixels_per_metre)
            pixels = sampled_image(lookup, *atlases.result())
            encoded[frame.name] = encoded_png(pixels)
            return pixels, _write_bytes(encoded[frame.name][0], scratch / f"{frame.name}.png")

        planes = {frame.name: pool.submit(looked_up, frame) for frame in frames}
        return lambda frame: planes[frame.name].result()
    setup.enter_context(_sharp_texture_filtering())
    scene = _new_scene(engine)
    alphas = faces.atlases()[1]
    sizes = faces.atlas_sizes()

    def rendered(frame: PlaneFrame) -> tuple[np.ndarray, Path | None]:
        pixels, path = _plane_pixels(scene, engine, faces, labels[frame.name], frame,
                                     pixels_per_metre, scratch)
        if all(alpha is None for alpha in alphas):
            return pixels, path
        lookup = plane_lookup(frame, faces.triangles(labels[frame.name]), sizes,
                              pixels_per_metre)
        unseen = unseen_pixels(lookup, alphas) & (pixels[..., 3] >= 0.5)
        if not unseen.any():
            return pixels, path
        pixels[unseen] = 0.0
        return pixels, None

    return rendered


def render_plane_images(textured: bpy.types.Object, frames: list[PlaneFrame],
                        engine: str = "WORKBENCH",
                        pixels_per_metre: float = PIXELS_PER_METRE,
                        progress: Progress = no_progress,
                        out_dir: Path | None = None) -> dict[str, np.ndarray]:
    """Each plane's image (H, W, 4) float32, row 0 at the top: sRGB and alpha = textured.

    `frames` are the whole layout's, in `layout_plane_frames` order. The images are also
    stored as Blender images `RR plane <name>`, and written as RGBA PNGs to `out_dir` if
    given. The scene is left as it was, apart from those images.
    """
    steps = plane_image_steps(textured, frames, engine, pixels_per_metre, progress, out_dir)
    while True:
        try:
            next(steps)
        except StopIteration as finished:
            return finished.value


def plane_image_steps(textured: bpy.types.Object, frames: list[PlaneFrame],
                      engine: str = "WORKBENCH", pixels_per_metre: float = PIXELS_PER_METRE,
                      progress: Progress = no_progress, out_dir: Path | None = None
                      ) -> Generator[str, None, dict[str, np.ndarray]]:
    """render_plane_images one plane at a time: yields each plane's name once it is
    rendered, and returns the images. Closing it early (a cancelled modal operator) removes
    what it made and stores nothing."""
    if engine not in PLANE2IMAGE_ENGINES:
        raise RoomReconError(f"unknown Plane2Image engine {engine!r}; use one of "
                             f"{', '.join(PLANE2IMAGE_ENGINES)}")
    labels = plane_labels(frames)
    faces = TexturedFaces.read(textured)
    images, files = {}, {}
    with tempfile.TemporaryDirectory() as scratch:
        before = snapshot()
        try:
            with ExitStack() as engine_setup:
                make = _plane_maker(engine, faces, frames, labels, pixels_per_metre,
                                    Path(scratch), engine_setup)
                for number, frame in enumerate(frames):
                    progress(number / len(frames), f"Plane2Image ({engine}): {frame.name}")
                    images[frame.name], files[frame.name] = make(frame)
                    yield frame.name
        finally:
            remove_created_since(before)
        with undone_on_error():
            for name, pixels in images.items():
                if files[name] is not None:
                    plane_image_from_file(name, files[name], pixels_per_metre)
                else:
                    new_plane_image(name, pixels, pixels_per_metre)
        if out_dir is not None:
            write_plane_pngs(images, Path(out_dir), files)
    progress(1.0, "Plane images made")
    return images


def write_plane_pngs(images: dict[str, np.ndarray], folder: Path,
                     files: dict[str, Path | None] | None = None) -> list[Path]:
    """Write `<name>.png` (8-bit RGBA) for every plane image, all of them or none; a plane
    whose PNG already exists in `files` (holding exactly its pixels) is copied, not encoded
    again."""
    folder.mkdir(parents=True, exist_ok=True)
    staged = {}
    try:
        for name, pixels in images.items():
            staged[name] = folder / f".{name}.partial.png"
            if files and files.get(name) is not None:
                _copy_png(files[name], staged[name])
            else:
                _write_png(pixels, staged[name])
    except BaseException:
        for path in staged.values():
            path.unlink(missing_ok=True)
        raise
    written = []
    for name, path in staged.items():
        written.append(folder / f"{name}.png")
        os.replace(path, written[-1])
    return written


def _copy_png(source: Path, path: Path) -> None:
    """Copy a plane image's PNG; an OSError (a full disk) names the file being written."""
    try:
        shutil.copyfile(source, path)
    except OSError as error:
        raise OSError(f"{path}: could not write the plane image ({error.strerror})") from None


def _write_png(pixels: np.ndarray, path: Path) -> Path:
    """An (H, W, 4) 0..1 image as an 8-bit RGBA PNG."""
    return _write_bytes(eight_bit_png(pixels), path)


def _write_bytes(png: bytes, path: Path) -> Path:
    """Write a plane image's PNG; an OSError (a full disk) names the file."""
    try:
        path.write_bytes(png)
    except OSError as error:
        raise OSError(f"{path}: could not write the plane image ({error.strerror})") from None
    return path


def textured_object() -> bpy.types.Object:
    """M_textured, or a RoomReconError when texturing has not run."""
    obj = bpy.data.objects.get(TEXTURED_OBJECT)
    if obj is None or obj.type != "MESH":
        raise RoomReconError(f"there is no textured mesh {TEXTURED_OBJECT!r}: run texturing "
                             f"first")
    return obj


def run_plane2image(layout: Layout, engine: str = "WORKBENCH",
                    pixels_per_metre: float = PIXELS_PER_METRE,
                    clock: StepClock | None = None, progress: Progress = no_progress,
                    out_dir: Path | None = None,
                    textured: bpy.types.Object | None = None) -> dict[str, np.ndarray]:
    """Plane2Image of M_textured (default: the `RoomRecon Textured` object) over the
    layout's planes, floor and ceiling aligned to its MBB, timed as the step `plane2image`."""
    textured = textured or textured_object()
    clock = clock or StepClock()
    with clock.step("plane2image"):
        return render_plane_images(textured, layout_plane_frames(layout), engine,
                                   pixels_per_metre, progress, out_dir)
