"""Plane2Image: with the sample room's ground-truth textures as M_textured, every engine gives
back gt/planes, the engines agree, untextured faces come out as alpha 0, and the scene is
left as it was."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from roomrecon_addon.core.errors import RoomReconError
from roomrecon_addon.core.formats import load_scan
from roomrecon_addon.core.evaluation.metrics import psnr
from roomrecon_addon.core.plane2image.cameras import (bake_quad, orthographic_view, plane_labels,
                                                      srgb_from_linear)
from roomrecon_addon.core.plane_frames import PlaneFrame, layout_plane_frames
from roomrecon_addon.core.export.plane_geometry import plane_uvs

#: The small sample scan's ground truth resolution.
PIXELS_PER_METRE = 100.0
GRID = (5, 3)
#: The plane and triangle of the grid whose material is `RR untextured`.
UNTEXTURED = ("wall_00", 7)
ENGINES = ("WORKBENCH", "CYCLES_BAKE", "EEVEE", "DIRECT")


def _tilted_frame() -> PlaneFrame:
    normal = np.array([0.6, -0.8, 0.0])
    up = np.array([0.0, 0.0, 1.0])
    return PlaneFrame("wall_00", np.array([1.0, 2.0, 1.3]), np.cross(-normal, up), up, normal,
                      2.3456, 1.5017)


def test_orthographic_camera_sees_pixel_centres_where_the_convention_puts_them():
    frame = _tilted_frame()
    view = orthographic_view(frame, 200)
    width, height = view.resolution
    rows, columns = np.mgrid[0:height:7, 0:width:11]
    points = frame.pixel_to_world(columns, rows, 200)
    local = (points - view.camera_to_world[:3, 3]) @ view.camera_to_world[:3, :3]
    metres_per_pixel = view.ortho_scale / width
    np.testing.assert_allclose(local[..., 0] / metres_per_pixel + width / 2 - 0.5, columns,
                               atol=1e-6)
    np.testing.assert_allclose(local[..., 1] / metres_per_pixel + height / 2 - 0.5, rows,
                               atol=1e-6)
    assert view.clip_start < local[..., 2].min() and local[..., 2].max() < view.clip_end
    assert (width, height) == frame.image_size(200)


def test_a_plane_narrower_than_a_pixel_still_gets_a_one_pixel_image():
    from roomrecon_addon.core.layout import layout_from_corners

    layout = layout_from_corners([(0, 0), (0, 2), (0.004, 2), (0.004, 4), (3, 4), (3, 0)],
                                 0.0, 2.5)
    sliver = next(f for f in layout_plane_frames(layout) if f.width < 0.01)
    assert sliver.image_size(100.0) == (1, 250)


def test_bake_quad_uvs_put_pixel_centres_on_the_plane_convention():
    frame = _tilted_frame()
    corners, uvs = bake_quad(frame, 200)
    width, height = frame.image_size(200)
    column, row = 17, 123
    u, v = (column + 0.5) / width, 1 - (row + 0.5) / height
    bottom_left, bottom_right, top_left = corners[1], corners[2], corners[0]
    point = bottom_left + u * (bottom_right - bottom_left) + v * (top_left - bottom_left)
    np.testing.assert_allclose(point, frame.pixel_to_world(column, row, 200), atol=1e-9)
    np.testing.assert_allclose(uvs, [[0, 1], [0, 0], [1, 0], [1, 1]], atol=1e-9)
    facing = np.cross(corners[1] - corners[0], corners[2] - corners[0])
    assert facing @ frame.normal > 0


def test_renders_are_encoded_like_the_standard_view_transform():
    linear = np.array([-0.1, 0.0, 0.0031308, 0.2140411, 0.5, 1.0, 1.5])
    expected = [0.0, 0.0, 0.04045, 0.5, 0.7353570, 1.0, 1.0]
    np.testing.assert_allclose(srgb_from_linear(linear), expected, atol=2e-6)


def test_plane_labels_follow_the_semantic_convention_and_need_the_whole_layout(
        small_sample_scan):
    frames = layout_plane_frames(load_scan(small_sample_scan).layout)
    labels = plane_labels(frames)
    assert labels["wall_00"] == 0 and labels["floor"] == len(frames) - 2
    assert labels["ceiling"] == len(frames) - 1
    with pytest.raises(RoomReconError, match="every plane"):
        plane_labels(frames[1:])


def _grid(frame: PlaneFrame) -> tuple[np.ndarray, np.ndarray]:
    """A jittered grid of triangles over the plane, facing along its normal."""
    columns, rows = GRID
    xs = np.linspace(-frame.width / 2, frame.width / 2, columns + 1)
    ys = np.linspace(-frame.height / 2, frame.height / 2, rows + 1)
    xs[1:-1] += 0.23 * (xs[1] - xs[0]) * np.sin(np.arange(1, columns))
    ys[1:-1] += 0.19 * (ys[1] - ys[0]) * np.cos(np.arange(1, rows))
    x, y = np.meshgrid(xs, ys)
    points = frame.center + x.reshape(-1, 1) * frame.right + y.reshape(-1, 1) * frame.up
    triangles = []
    for j in range(rows):
        for i in range(columns):
            a, b = j * (columns + 1) + i, j * (columns + 1) + i + 1
            c, d = b + columns + 1, a + columns + 1
            triangles += [[a, b, c], [a, c, d]] if (i + j) % 2 else [[a, b, d], [b, c, d]]
    return points, np.array(triangles)


def _emission_material(bpy, name: str, image=None):
    material = bpy.data.materials.new(name)
    nodes, links = material.node_tree.nodes, material.node_tree.links
    nodes.clear()
    emission = nodes.new("ShaderNodeEmission")
    links.new(emission.outputs["Emission"],
              nodes.new("ShaderNodeOutputMaterial").inputs["Surface"])
    if image is None:
        emission.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
        return material
    texture = nodes.new("ShaderNodeTexImage")
    texture.image, texture.interpolation, texture.extension = image, "Linear", "EXTEND"
    links.new(texture.outputs["Color"], emission.inputs["Color"])
    return material


def _ground_truth_textured(bpy, scan_path, frames: list[PlaneFrame]):
    """M_textured built from gt/planes: a grid per plane, UVs onto its ground-truth image."""
    vertices, faces, uvs, labels, slots = [], [], [], [], []
    for label, frame in enumerate(frames):
        points, triangles = _grid(frame)
        size = frame.image_size(PIXELS_PER_METRE)
        faces += (triangles + sum(len(v) for v in vertices)).tolist()
        uvs += [plane_uvs(frame, points[t], size, PIXELS_PER_METRE) for t in triangles]
        vertices.append(points)
        labels += [label] * len(triangles)
        plane_slots = [label] * len(triangles)
        if frame.name == UNTEXTURED[0]:
            plane_slots[UNTEXTURED[1]] = len(frames)
        slots += plane_slots
    mesh = bpy.data.meshes.new("RoomRecon Textured")
    mesh.from_pydata(np.concatenate(vertices).tolist(), [], faces)
    mesh.uv_layers.new(name="UVMap").data.foreach_set(
        "uv", np.concatenate(uvs).astype(np.float32).ravel())
    mesh.attributes.new("rr_semantic", "INT", "FACE").data.foreach_set("value", labels)
    for label, frame in enumerate(frames):
        image = bpy.data.images.load(str(scan_path / "gt" / "planes" / f"{frame.name}.png"))
        mesh.materials.append(_emission_material(bpy, f"RR atlas {label:02d}", image))
    mesh.materials.append(_emission_material(bpy, "RR untextured"))
    mesh.polygons.foreach_set("material_index", slots)
    collection = bpy.data.collections.new("RoomRecon Textured")
    bpy.context.scene.collection.children.link(collection)
    obj = bpy.data.objects.new("RoomRecon Textured", mesh)
    collection.objects.link(obj)
    return obj


def _read_png(folder, name: str) -> np.ndarray:
    bgra = cv2.imread(str(folder / f"{name}.png"), cv2.IMREAD_UNCHANGED)
    return cv2.cvtColor(bgra, cv2.COLOR_BGRA2RGBA).astype(np.float32) / 255.0


@pytest.fixture(scope="module")
def room(small_sample_scan):
    """The plane frames, the ground-truth images and M_textured made from them."""
    bpy = pytest.importorskip("bpy")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    frames = layout_plane_frames(load_scan(small_sample_scan).layout)
    truth = {f.name: _read_png(small_sample_scan / "gt" / "planes", f.name) for f in frames}
    return frames, truth, _ground_truth_textured(bpy, small_sample_scan, frames)


@pytest.fixture(scope="module")
def plane_images(room):
    """Plane2Image of the room per engine, made once (EEVEE: a reason to skip instead)."""
    from roomrecon_addon.blender.plane2image import render_plane_images

    frames, _, textured = room
    made = {}

    def of(engine: str) -> dict[str, np.ndarray]:
        if engine not in made:
            try:
                made[engine] = render_plane_images(textured, frames, engine, PIXELS_PER_METRE)
            except RoomReconError as error:
                if engine != "EEVEE":
                    raise
                made[engine] = f"EEVEE cannot render headless here: {error}"
        if isinstance(made[engine], str):
            pytest.skip(made[engine])
        return made[engine]

    return of


def _untextured_pixels(frame: PlaneFrame, margin_px: float) -> np.ndarray:
    """Pixels whose centre lies inside the untextured triangle, `margin_px` from its edges
    (a negative margin: within that distance outside it)."""
    points, triangles = _grid(frame)
    columns, rows = frame.world_to_pixel(points[triangles[UNTEXTURED[1]]], PIXELS_PER_METRE)
    corners = np.c_[columns, rows]
    width, height = frame.image_size(PIXELS_PER_METRE)
    grid = np.stack(np.mgrid[0:height, 0:width][::-1], axis=-1).astype(float)
    inside = np.ones((height, width), bool)
    area = np.cross(corners[1] - corners[0], corners[2] - corners[0])
    for k in range(3):
        a, b = corners[k], corners[(k + 1) % 3]
        edge = b - a
        distance = np.sign(area) * np.cross(edge, grid - a) / np.linalg.norm(edge)
        inside &= distance > margin_px
    return inside


@pytest.mark.parametrize("engine", ENGINES)
def test_plane2image_reproduces_the_ground_truth_planes(room, plane_images, engine):
    frames, truth, _ = room
    images = plane_images(engine)
    for frame in frames:
        image = images[frame.name]
        assert image.shape == truth[frame.name].shape
        textured = (image[..., 3] == 1) & (truth[frame.name][..., 3] == 1)
        value = psnr(image[..., :3], truth[frame.name][..., :3], textured)
        assert value >= 40.0, (engine, frame.name, value)


@pytest.mark.parametrize("engine", ENGINES)
def test_untextured_faces_come_out_as_alpha_zero_and_the_rest_as_one(room, plane_images,
                                                                     engine):
    frames, _, _ = room
    images = plane_images(engine)
    for frame in frames:
        alpha = images[frame.name][..., 3]
        assert set(np.unique(alpha)) <= {0.0, 1.0}
        if frame.name != UNTEXTURED[0]:
            assert alpha.min() == 1.0, (engine, frame.name)
            continue
        inside, near = _untextured_pixels(frame, 0.5), _untextured_pixels(frame, -1.0)
        assert inside.sum() > 100
        assert (alpha[inside] == 0).all() and (alpha[~near] == 1).all()
        assert (images[frame.name][..., :3][alpha == 0] == 0).all()


@pytest.mark.parametrize("pair", [("WORKBENCH", "CYCLES_BAKE"), ("WORKBENCH", "EEVEE"),
                                  ("CYCLES_BAKE", "EEVEE"), ("DIRECT", "CYCLES_BAKE"),
                                  ("DIRECT", "WORKBENCH")])
def test_the_engines_agree(room, plane_images, pair):
    frames, _, _ = room
    first, second = (plane_images(engine) for engine in pair)
    for frame in frames:
        a, b = first[frame.name], second[frame.name]
        both = (a[..., 3] == 1) & (b[..., 3] == 1)
        assert (a[..., 3] != b[..., 3]).mean() < 1e-3
        assert psnr(a[..., :3], b[..., :3], both) >= 40.0, (pair, frame.name)


def test_plane_images_are_stored_and_written_and_the_scene_is_left_as_it_was(room,
                                                                            tmp_path):
    import bpy

    from roomrecon_addon.blender.plane2image import render_plane_images
    from roomrecon_addon.blender.plane_images import image_pixels

    frames, _, textured = room
    kinds = ("objects", "meshes", "materials", "images", "cameras", "scenes", "collections")
    before = {kind: set(getattr(bpy.data, kind).keys()) for kind in kinds}
    filtering = bpy.context.preferences.system.anisotropic_filter
    images = render_plane_images(textured, frames, "WORKBENCH", PIXELS_PER_METRE,
                                 out_dir=tmp_path / "planes")
    after = {kind: set(getattr(bpy.data, kind).keys()) for kind in kinds}
    names = {f"RR plane {frame.name}" for frame in frames}
    assert after["images"] - before["images"] <= names
    assert all(after[kind] == before[kind] for kind in kinds if kind != "images")
    assert bpy.context.preferences.system.anisotropic_filter == filtering
    for frame in frames:
        stored = bpy.data.images[f"RR plane {frame.name}"]
        assert tuple(stored.size) == frame.image_size(PIXELS_PER_METRE)
        assert stored["rr_plane"] == frame.name
        assert stored["rr_pixels_per_metre"] == PIXELS_PER_METRE
        assert np.abs(image_pixels(stored) - images[frame.name]).max() <= 0.5 / 255 + 1e-6
        written = _read_png(tmp_path / "planes", frame.name)
        assert np.abs(written - images[frame.name]).max() <= 0.5 / 255 + 1e-6
    assert sorted(p.name for p in (tmp_path / "planes").iterdir()) == \
        sorted(f"{frame.name}.png" for frame in frames)


def test_operator_is_greyed_out_without_a_textured_mesh_and_says_why(addon, small_sample_scan):
    addon.context.scene.roomrecon.scan_path = str(small_sample_scan)
    with pytest.raises(RuntimeError, match="Run Texture first"):
        addon.ops.roomrecon.plane_to_image(engine="WORKBENCH")
    assert not [i for i in addon.data.images if i.name.startswith("RR plane")]


def test_operator_makes_the_plane_images_of_the_imported_scan(addon, small_sample_scan):
    bpy = addon
    bpy.context.scene.roomrecon.scan_path = str(small_sample_scan)
    frames = layout_plane_frames(load_scan(small_sample_scan).layout)
    _ground_truth_textured(bpy, small_sample_scan, frames)
    result = bpy.ops.roomrecon.plane_to_image(engine="WORKBENCH", pixels_per_metre=50.0)
    assert result == {"FINISHED"}
    for frame in frames:
        image = bpy.data.images[f"RR plane {frame.name}"]
        assert tuple(image.size) == frame.image_size(50.0)
        assert image["rr_pixels_per_metre"] == 50.0


@pytest.mark.parametrize("engine", ["DIRECT", "WORKBENCH"])
def test_atlas_texels_marked_hidden_come_out_as_holes(room, small_sample_scan, engine):
    """An atlas made by texturing with a block of hidden texels (its view saw furniture
    there): every engine leaves exactly that block out of the plane image."""
    import bpy

    from roomrecon_addon.blender.plane2image import render_plane_images
    from roomrecon_addon.blender.texturing import atlas_images

    frames, truth, _ = room
    textured = _ground_truth_textured(bpy, small_sample_scan, frames)
    name = "wall_01"
    label = [frame.name for frame in frames].index(name)
    rgb = truth[name][..., :3]
    hidden = np.zeros(rgb.shape[:2], bool)
    hidden[40:90, 100:180] = True
    material = textured.data.materials[label]
    node = next(n for n in material.node_tree.nodes if n.type == "TEX_IMAGE")
    node.image = atlas_images([rgb], [hidden])[0]
    try:
        image = render_plane_images(textured, frames, engine, PIXELS_PER_METRE)[name]
    finally:
        bpy.data.objects.remove(textured)
    assert (image[42:88, 102:178] == 0).all()
    seen = np.ones(hidden.shape, bool)
    seen[38:92, 98:182] = False
    assert (image[seen, 3] == 1).all()
    assert psnr(image[..., :3], rgb, seen) >= 40.0
