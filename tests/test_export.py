"""Reverting the layout planes (paper 3.7) and exporting them as glTF (section 3.8, A.3).

Known answers: the plane frames of rectangular and L-shaped layouts, synthetic gradient plane
images of the exact Plane2Image size, and the Khronos glTF Validator (when node and the
npm package gltf-validator are installed: batch/install_gltf_validator.sh).
"""

from __future__ import annotations


import cv2
import numpy as np
import pytest

pytest.importorskip("bpy")

from conftest import khronos_report  # noqa: E402

from roomrecon_addon.blender import export as gltf_export  # noqa: E402
from roomrecon_addon.blender.export import export_room, export_rooms  # noqa: E402
from roomrecon_addon.blender.mesh_processing import mathutils_cdt  # noqa: E402
from roomrecon_addon.blender.revert import (PLANES_COLLECTION, RoomPlanes,  # noqa: E402
                                            load_plane_images, plane_image_node, revert_layout)
from roomrecon_addon.core.errors import RoomReconError, ScanFormatError  # noqa: E402
from roomrecon_addon.core.export.gltf_check import read_document, summarize  # noqa: E402
from roomrecon_addon.core.layout import layout_from_corners, signed_area  # noqa: E402
from roomrecon_addon.core.layout_geometry import floor_outline, point_in_polygon  # noqa: E402
from roomrecon_addon.core.plane_frames import layout_plane_frames  # noqa: E402
from roomrecon_addon.core.export.plane_geometry import (layout_plane_geometry,  # noqa: E402
                                                        overlapping_rooms, plane_uvs, uv_to_world)

#: Small plane images keep the tests fast; the exporter does not care about the density.
PIXELS_PER_METRE = 20.0

RECTANGLE = [(0.0, 0.0), (0.0, 3.0), (4.0, 3.0), (4.0, 0.0)]
L_SHAPE = [(0.0, 0.0), (0.0, 3.0), (2.0, 3.0), (2.0, 1.5), (4.0, 1.5), (4.0, 0.0)]


def room(corners, offset=(0.0, 0.0), closed=True):
    return layout_from_corners(np.asarray(corners) + offset, 0.1, 2.6, closed=closed)


def gradient_image(bpy, name: str, size: tuple[int, int], shade: float):
    """An RGBA image whose red grows along columns and green down the rows (numpy order)."""
    width, height = size
    rows, columns = np.mgrid[0:height, 0:width]
    pixels = np.stack([(columns + 0.5) / width, (rows + 0.5) / height,
                       np.full(rows.shape, shade), np.ones(rows.shape)], axis=-1)
    image = bpy.data.images.new(name, width, height, alpha=True)
    image.pixels.foreach_set(pixels[::-1].astype(np.float32).ravel())
    return image, pixels


def plane_images(bpy, layout, prefix: str = "RR plane "):
    """A distinct gradient image of the Plane2Image size for every plane of a layout."""
    images = {}
    for index, frame in enumerate(layout_plane_frames(layout)):
        image, _ = gradient_image(bpy, prefix + frame.name, frame.image_size(PIXELS_PER_METRE),
                                  index / 10)
        image["rr_plane"], image["rr_pixels_per_metre"] = frame.name, PIXELS_PER_METRE
        images[frame.name] = image
    return images


def world_vertices(obj) -> np.ndarray:
    matrix = np.array(obj.matrix_world)
    local = np.array([v.co for v in obj.data.vertices])
    return local @ matrix[:3, :3].T + matrix[:3, 3]


# ---- core: quads, polygons and UVs ---------------------------------------------------------

@pytest.mark.parametrize("corners, closed", [(RECTANGLE, True), (L_SHAPE, True), (L_SHAPE, False)],
                         ids=["rectangle", "L", "open L"])
def test_every_vertex_uv_maps_back_through_its_plane_frame_to_the_vertex(corners, closed):
    layout = room(corners, closed=closed)
    for plane in layout_plane_geometry(layout, mathutils_cdt, image_sizes={}):
        back = uv_to_world(plane.frame, plane.uvs, plane.image_size, plane.pixels_per_metre)
        np.testing.assert_allclose(back, plane.vertices, atol=1e-9)


def test_walls_of_whole_pixel_size_map_their_corners_to_the_unit_square():
    layout = room(RECTANGLE)
    for plane in layout_plane_geometry(layout, mathutils_cdt, image_sizes={})[:4]:
        np.testing.assert_allclose(plane.uvs, [(0, 0), (1, 0), (1, 1), (0, 1)], atol=1e-12)
        assert len(plane.triangles) == 2


def test_pixel_centres_sit_at_their_texel_centres():
    frame = layout_plane_frames(room(RECTANGLE))[1]
    size = frame.image_size(PIXELS_PER_METRE)
    columns, rows = np.array([0, 7, size[0] - 1]), np.array([size[1] - 1, 3, 0])
    points = frame.pixel_to_world(columns, rows, PIXELS_PER_METRE)
    expected = np.column_stack([(columns + 0.5) / size[0], 1 - (rows + 0.5) / size[1]])
    np.testing.assert_allclose(plane_uvs(frame, points, size, PIXELS_PER_METRE), expected,
                               atol=1e-12)


def test_plane_triangles_face_into_the_room():
    layout = room(L_SHAPE)
    for plane in layout_plane_geometry(layout, mathutils_cdt):
        corners = plane.vertices[plane.triangles]
        normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        np.testing.assert_allclose(normals, np.tile(plane.frame.normal, (len(normals), 1)),
                                   atol=1e-12)


def test_concave_floor_is_triangulated_inside_its_outline_with_its_area():
    layout = room(L_SHAPE)
    outline = floor_outline(layout)
    floor = layout_plane_geometry(layout, mathutils_cdt)[-2]
    corners = floor.vertices[floor.triangles][:, :, :2]
    areas = 0.5 * np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    assert len(floor.triangles) == len(outline) - 2
    assert areas.sum() == pytest.approx(abs(signed_area(outline)), abs=1e-12)
    assert point_in_polygon(corners.mean(axis=1), outline).all()


def test_overlapping_rooms_are_flagged_and_neighbours_are_not():
    left, right = room(RECTANGLE), room(RECTANGLE, (4.0, 0.0))
    shifted = room(RECTANGLE, (1.0, 0.5))
    assert overlapping_rooms([left, right]) == []
    assert overlapping_rooms([left, right, shifted]) == [(0, 2), (1, 2)]


# ---- Blender: revert -----------------------------------------------------------------------

def test_revert_makes_light_textured_planes_with_exact_uvs(clean_blender):
    bpy = clean_blender
    layout = room(L_SHAPE)
    images = plane_images(bpy, layout)
    objects = revert_layout(bpy.context.scene, layout, None, images)
    frames = {frame.name: frame for frame in layout_plane_frames(layout)}
    assert [obj.name for obj in objects] == [f"RR plane {name}" for name in frames]
    assert {obj.users_collection[0].name for obj in objects} == {PLANES_COLLECTION}
    for obj in objects:
        plane = obj["rr_plane"]
        mesh = obj.data
        assert obj.active_material.name == obj.name
        assert plane_image_node(obj).image == images[plane]
        if plane.startswith("wall"):
            assert len(mesh.polygons) == 2
        uvs = np.array([d.uv for d in mesh.uv_layers["UVMap"].data])
        corners = np.array([mesh.vertices[loop.vertex_index].co for loop in mesh.loops])
        back = uv_to_world(frames[plane], uvs, tuple(images[plane].size), PIXELS_PER_METRE)
        np.testing.assert_allclose(back, corners, atol=1e-5)


def test_a_second_revert_replaces_the_first_with_plain_names(clean_blender):
    bpy = clean_blender
    layout = room(RECTANGLE)
    images = plane_images(bpy, layout)
    revert_layout(bpy.context.scene, layout, None, images)
    objects = revert_layout(bpy.context.scene, layout, None, images)
    assert len(bpy.data.collections[PLANES_COLLECTION].objects) == 6
    assert [obj.active_material.name for obj in objects] == [obj.name for obj in objects]
    assert len(bpy.data.materials) == 6


# ---- Blender: export -----------------------------------------------------------------------

def exported_room(bpy, tmp_path, corners=L_SHAPE, **options):
    layout = room(corners)
    images = plane_images(bpy, layout)
    objects = revert_layout(bpy.context.scene, layout, None, images)
    expected = {obj["rr_plane"]: (world_vertices(obj), tuple(images[obj["rr_plane"]].size))
                for obj in objects}
    return export_room(bpy.context.scene, objects, tmp_path / "export", **options), expected


FORMATS = [("GLB", "PNG"), ("GLTF_SEPARATE", "JPEG")]


@pytest.mark.parametrize("file_format, image_format", FORMATS)
def test_export_passes_the_khronos_validator(clean_blender, tmp_path, file_format, image_format):
    result, _ = exported_room(clean_blender, tmp_path, file_format=file_format,
                              image_format=image_format)
    report = khronos_report(result.path)
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"]
    assert report["issues"]["numWarnings"] == 0, report["issues"]["messages"]
    walls = len(L_SHAPE)
    assert report["info"]["totalTriangleCount"] == 2 * walls + 2 * (walls - 2)


@pytest.mark.parametrize("file_format, image_format", FORMATS)
def test_reimport_gives_the_same_planes_texture_sizes_and_world_positions(
        clean_blender, tmp_path, file_format, image_format):
    bpy = clean_blender
    result, expected = exported_room(bpy, tmp_path, file_format=file_format,
                                     image_format=image_format)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(result.path))
    planes = {obj["rr_plane"]: obj for obj in bpy.data.objects if "rr_plane" in obj}
    assert sorted(planes) == sorted(expected)
    for name, obj in planes.items():
        vertices, size = expected[name]
        back = world_vertices(obj)
        gaps = np.linalg.norm(back[:, None] - vertices[None], axis=2)
        assert gaps.min(axis=1).max() < 1e-5 and gaps.min(axis=0).max() < 1e-5
        assert tuple(plane_image_node(obj).image.size) == size


@pytest.mark.parametrize("file_format, image_format", FORMATS)
def test_plane_images_are_written_under_planes_top_row_first(clean_blender, tmp_path,
                                                             file_format, image_format):
    result, expected = exported_room(clean_blender, tmp_path, file_format=file_format,
                                     image_format=image_format)
    assert sorted(result.plane_images) == sorted(expected)
    suffix = ".png" if image_format == "PNG" else ".jpg"
    summary = summarize(result.path)
    assert len(summary.images) == len(expected) == summary.mesh_count
    assert {p.parent.name for p in result.plane_images.values()} == {"planes"}
    assert all(p.suffix == suffix and p.is_file() for p in result.plane_images.values())
    frame = layout_plane_frames(room(L_SHAPE))[0]
    _, pixels = gradient_image(clean_blender, "reference", frame.image_size(PIXELS_PER_METRE), 0)
    written = cv2.imread(str(result.plane_images["wall_00"]), cv2.IMREAD_COLOR)[..., ::-1] / 255
    tolerance = 1 / 255 if image_format == "PNG" else 0.03
    np.testing.assert_allclose(written[..., :2], pixels[..., :2], atol=tolerance)


def test_the_object_faces_of_the_textured_mesh_export_alongside(clean_blender, tmp_path):
    bpy = clean_blender
    mesh = bpy.data.meshes.new("RoomRecon Textured")
    mesh.from_pydata([(1, 1, 0.1), (2, 1, 0.1), (2, 2, 0.1), (1, 1, 1), (2, 1, 1), (2, 2, 1)],
                     [], [(0, 1, 2), (3, 4, 5)])
    labels = mesh.attributes.new("rr_semantic", "INT", "FACE")
    labels.data.foreach_set("value", [4, -1])
    mesh.uv_layers.new(name="UVMap")
    mesh.materials.append(emission_material(bpy, "RR atlas 00"))
    textured = bpy.data.objects.new("RoomRecon Textured", mesh)
    bpy.context.scene.collection.objects.link(textured)
    result, _ = exported_room(bpy, tmp_path, include_objects=True)
    document = summarize(result.path)
    assert "RR objects" in document.nodes and len(document.nodes) == 9
    assert "RR objects" not in bpy.data.objects
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(result.path))
    objects = bpy.data.objects["RR objects"]
    np.testing.assert_allclose(world_vertices(objects)[:, 2], 1.0, atol=1e-6)
    assert khronos_report(result.path)["issues"]["numErrors"] == 0


def emission_material(bpy, name: str):
    """An atlas material as texturing makes it: Image Texture -> Emission -> Output."""
    image, _ = gradient_image(bpy, f"{name}.png", (16, 16), 0.5)
    image.pack()
    material = bpy.data.materials.new(name)
    material.use_nodes = True
    nodes = material.node_tree.nodes
    nodes.remove(nodes["Principled BSDF"])
    texture, emission = nodes.new("ShaderNodeTexImage"), nodes.new("ShaderNodeEmission")
    texture.image = image
    material.node_tree.links.new(texture.outputs["Color"], emission.inputs["Color"])
    material.node_tree.links.new(emission.outputs["Emission"],
                                 nodes["Material Output"].inputs["Surface"])
    return material


def test_a_failed_export_leaves_no_folder_and_keeps_an_earlier_export(clean_blender, tmp_path,
                                                                      monkeypatch):
    bpy = clean_blender
    result, _ = exported_room(bpy, tmp_path)
    earlier = result.path.read_bytes()
    objects = list(bpy.data.collections[PLANES_COLLECTION].objects)

    def fail(scene, objects, planes, path, file_format):
        path.write_bytes(b"partial")
        raise RoomReconError("the exporter failed")

    monkeypatch.setattr(gltf_export, "_run_exporter", fail)
    with pytest.raises(RoomReconError):
        export_room(bpy.context.scene, objects, tmp_path / "fresh")
    assert not (tmp_path / "fresh").exists()
    with pytest.raises(RoomReconError):
        export_room(bpy.context.scene, objects, result.path.parent)
    assert result.path.read_bytes() == earlier
    assert sorted(p.name for p in result.path.parent.iterdir()) == ["planes", "room.glb"]


def test_plane_images_read_from_files_are_exported_byte_for_byte(clean_blender, tmp_path):
    bpy = clean_blender
    layout = room(RECTANGLE)
    sources = {}
    for index, frame in enumerate(layout_plane_frames(layout)):
        width, height = frame.image_size(PIXELS_PER_METRE)
        sources[frame.name] = tmp_path / f"{frame.name}.png"
        cv2.imwrite(str(sources[frame.name]), np.full((height, width, 3), index * 30, np.uint8))
    images = load_plane_images(sources, PIXELS_PER_METRE)
    objects = revert_layout(bpy.context.scene, layout, None, images)
    result = export_room(bpy.context.scene, objects, tmp_path / "export")
    for name, path in result.plane_images.items():
        assert path.read_bytes() == sources[name].read_bytes()


def test_packed_plane_images_are_exported_as_packed(clean_blender, tmp_path):
    bpy = clean_blender
    layout = room(RECTANGLE)
    images = plane_images(bpy, layout)
    for image in images.values():
        image.pack()
    objects = revert_layout(bpy.context.scene, layout, None, images)
    result = export_room(bpy.context.scene, objects, tmp_path / "export")
    for name, path in result.plane_images.items():
        assert path.read_bytes() == bytes(images[name].packed_file.data)


def test_the_file_is_y_up_in_metres_in_the_scan_world_frame(clean_blender, tmp_path):
    result, expected = exported_room(clean_blender, tmp_path)
    document, _ = read_document(result.path)
    for node in document["nodes"]:
        assert "translation" not in node and "rotation" not in node and "scale" not in node
        accessor = document["accessors"][
            document["meshes"][node["mesh"]]["primitives"][0]["attributes"]["POSITION"]]
        vertices = expected[node["extras"]["rr_plane"]][0]
        y_up = vertices[:, [0, 2, 1]] * (1, 1, -1)
        np.testing.assert_allclose(accessor["min"], y_up.min(axis=0), atol=1e-6)
        np.testing.assert_allclose(accessor["max"], y_up.max(axis=0), atol=1e-6)


def test_a_file_that_is_not_glb_is_refused(tmp_path):
    bad = tmp_path / "room.glb"
    bad.write_bytes(b"PK\x03\x04" + bytes(16))
    with pytest.raises(ScanFormatError, match="not a glTF 2.0 binary"):
        summarize(bad)


# ---- multi-room (paper A.3) ----------------------------------------------------------------

def test_two_rooms_in_one_world_frame_export_as_one_file(clean_blender, tmp_path):
    bpy = clean_blender
    layouts = [room(RECTANGLE), room(L_SHAPE, (4.0, 0.0))]
    rooms = [RoomPlanes(layout, None, plane_images(bpy, layout, f"room {i} "))
             for i, layout in enumerate(layouts)]
    result = export_rooms(bpy.context.scene, rooms, tmp_path / "floor")
    assert result.warnings == []
    assert (tmp_path / "floor" / "planes" / "room_01" / "wall_05.png").is_file()
    report_nodes = summarize(result.path).nodes
    assert len(report_nodes) == 6 + 8 and "RR plane room_01/floor" in report_nodes
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(result.path))
    floor = world_vertices(bpy.data.objects["RR plane room_01/floor"])
    np.testing.assert_allclose(np.sort(np.unique(floor[:, 0].round(6))), [4, 6, 8], atol=1e-6)
    assert bpy.data.objects["RR plane room_00/wall_00"]["rr_plane"] == "room_00/wall_00"


# ---- operators and panel -------------------------------------------------------------------

@pytest.fixture
def export_addon(addon, tmp_path):
    """The add-on with the export operators and panel, and a rectangular room imported."""
    import roomrecon_addon
    from roomrecon_addon.core.formats.roomrecon_scan import write_document
    from roomrecon_addon.operators import export
    from roomrecon_addon.panels import export_panel

    own = [m for m in (export, export_panel)
           if m.__name__.removeprefix("roomrecon_addon.") not in roomrecon_addon._MODULES]
    for module in own:
        module.register()
    scan_file = write_document([], tmp_path, room(RECTANGLE))
    addon.ops.roomrecon.import_scan(filepath=str(scan_file))
    yield addon
    for module in reversed(own):
        module.unregister()


def test_operators_revert_the_imported_layout_and_export_it(export_addon, tmp_path):
    bpy = export_addon
    with pytest.raises(RuntimeError, match="run Revert Planes first"):
        bpy.ops.roomrecon.export_room(filepath=str(tmp_path / "out" / "flat.glb"))
    plane_images(bpy, room(RECTANGLE))
    assert bpy.ops.roomrecon.revert_planes() == {"FINISHED"}
    assert len(bpy.data.collections[PLANES_COLLECTION].objects) == 6
    assert bpy.ops.roomrecon.export_room(filepath=str(tmp_path / "out" / "flat.glb"),
                                         file_format="GLTF_SEPARATE",
                                         image_format="JPEG") == {"FINISHED"}
    assert (tmp_path / "out" / "flat.gltf").is_file()
    assert (tmp_path / "out" / "planes" / "ceiling.jpg").is_file()


def test_export_panel_counts_the_textured_planes(export_addon):
    from roomrecon_addon.panels.export_panel import ROOMRECON_PT_export

    bpy = export_addon
    images = plane_images(bpy, room(RECTANGLE))
    bpy.data.images.remove(images["floor"])
    bpy.ops.roomrecon.revert_planes()
    calls = []
    layout = type("Recorder", (), {"__getattr__": lambda self, name: (
        lambda *args, **kwargs: calls.append((name, args, kwargs)) or self)})()
    ROOMRECON_PT_export.draw(type("PanelStandIn", (), {"layout": layout})(), bpy.context)
    assert ("label", (), {"text": "6 planes, 5 textured"}) in calls
    assert ("operator", ("roomrecon.export_room",), {"icon": "EXPORT"}) in calls
