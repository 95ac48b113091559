"""Post-texturing operators in Blender: each changes the plane image as it should, and a
failure is reported (bpy.ops raises it as a RuntimeError in background mode) with the image
untouched."""

from __future__ import annotations

import numpy as np
import pytest

from recording_layout import RecordingLayout

bpy = pytest.importorskip("bpy")
cv2 = pytest.importorskip("cv2")

from roomrecon_addon.blender.plane_images import image_pixels, new_plane_image  # noqa: E402
from roomrecon_addon.core.post_texturing.sample_mode import (SampleSettings,  # noqa: E402
                                                             tile_sample)
from test_post_texturing import mean_fill_model, plane_with_holes  # noqa: E402

STEP = 1 / 255 + 1e-6  # plane images are 8-bit


@pytest.fixture
def post_texturing(addon):
    """The add-on with the post-texturing modules registered (until roomrecon_addon does)."""
    from roomrecon_addon import preferences
    from roomrecon_addon.operators import post_texturing as operators
    from roomrecon_addon.panels import post_texturing_panel as panel

    modules = [] if hasattr(bpy.types, "ROOMRECON_OT_inpaint_plane") else [preferences,
                                                                            operators, panel]
    for module in modules:
        module.register()
    yield addon
    for module in reversed(modules):
        module.unregister()


@pytest.fixture
def floor(post_texturing):
    """`RR plane floor`, 1.5 x 1 m at 100 px/m, a gradient with two untextured blocks."""
    return new_plane_image("floor", plane_with_holes(100, 150), 100.0)


def write_png(path, rgb: np.ndarray):
    cv2.imwrite(str(path), np.round(rgb[..., ::-1] * 255).astype(np.uint8))
    return path


def image_names() -> set[str]:
    return {i.name for i in bpy.data.images}


def test_replace_puts_the_file_on_the_plane_top_row_first(floor, tmp_path):
    file = np.zeros((40, 60, 3))
    file[:20] = (1.0, 0.0, 0.0)
    file[20:] = (0.0, 0.0, 1.0)
    path = write_png(tmp_path / "red_over_blue.png", file)
    result = bpy.ops.roomrecon.replace_plane_image(filepath=str(path), plane="RR plane floor")
    assert result == {"FINISHED"}
    pixels = image_pixels(floor)
    assert pixels.shape == (100, 150, 4)
    np.testing.assert_allclose(pixels[:45], np.broadcast_to((1, 0, 0, 1), (45, 150, 4)))
    np.testing.assert_allclose(pixels[55:], np.broadcast_to((0, 0, 1, 1), (45, 150, 4)))
    assert floor.packed_file is not None


def test_a_16_bit_file_replaces_with_the_same_srgb_values_as_an_8_bit_one(floor, tmp_path):
    grey = np.full((10, 10, 3), 0.5)
    path = tmp_path / "grey16.png"
    cv2.imwrite(str(path), np.round(grey * 65535).astype(np.uint16))
    bpy.ops.roomrecon.replace_plane_image(filepath=str(path), plane="RR plane floor")
    np.testing.assert_allclose(image_pixels(floor)[..., :3], 0.5, atol=STEP)


def test_replace_with_a_missing_file_cancels_and_keeps_the_image(floor, tmp_path):
    before, names = image_pixels(floor), image_names()
    with pytest.raises(RuntimeError, match="absent.png: image file is missing"):
        bpy.ops.roomrecon.replace_plane_image(filepath=str(tmp_path / "absent.png"),
                                              plane="RR plane floor")
    np.testing.assert_array_equal(image_pixels(floor), before)
    assert image_names() == names


def test_telea_inpainting_fills_every_untextured_pixel_only(floor):
    before = image_pixels(floor)
    holes = before[..., 3] < 0.5
    assert bpy.ops.roomrecon.inpaint_plane(plane="RR plane floor", method="telea") == {
        "FINISHED"}
    after = image_pixels(floor)
    assert (after[..., 3] == 1).all()
    np.testing.assert_array_equal(after[~holes], before[~holes])
    rows, columns = np.mgrid[0:100, 0:150] / 150
    gradient = np.dstack([0.2 + 0.5 * columns, 0.3 + 0.4 * rows, 0.6 - 0.3 * columns])
    assert np.abs(after[holes, :3] - gradient[holes]).max() < 0.08


def test_onnx_inpainting_runs_the_model_from_the_addon_preferences(floor, tmp_path):
    pytest.importorskip("onnxruntime")
    from roomrecon_addon.preferences import ADDON_PACKAGE

    addon = bpy.context.preferences.addons.new()
    addon.module = ADDON_PACKAGE
    try:
        addon.preferences.onnx_model_path = str(mean_fill_model(tmp_path / "mean_fill.onnx"))
        before = image_pixels(floor)
        holes = before[..., 3] < 0.5
        assert bpy.ops.roomrecon.inpaint_plane(plane="RR plane floor", method="onnx") == {
            "FINISHED"}
    finally:
        bpy.context.preferences.addons.remove(addon)
    after = image_pixels(floor)
    filled = after[holes, :3]
    np.testing.assert_array_equal(filled, np.broadcast_to(filled[0], filled.shape))
    # The model sees the 150 x 100 image padded to 152 x 104, so its mean moves a little.
    np.testing.assert_allclose(filled[0], before[~holes, :3].mean(axis=0), atol=0.01)
    np.testing.assert_array_equal(after[~holes], before[~holes])
    assert (after[..., 3] == 1).all()


def test_onnx_inpainting_without_a_model_cancels_and_keeps_the_image(floor, tmp_path):
    before = image_pixels(floor)
    with pytest.raises(RuntimeError, match="add-on preferences"):
        bpy.ops.roomrecon.inpaint_plane(plane="RR plane floor", method="onnx")
    with pytest.raises(RuntimeError, match="absent.onnx"):
        bpy.ops.roomrecon.inpaint_plane(plane="RR plane floor", method="onnx",
                                        model_path=str(tmp_path / "absent.onnx"))
    np.testing.assert_array_equal(image_pixels(floor), before)


def test_editing_in_background_mode_cancels_cleanly(floor):
    with pytest.raises(RuntimeError, match="needs Blender's UI"):
        bpy.ops.roomrecon.edit_plane_image(plane="RR plane floor")


def test_reload_reads_back_an_external_edit_of_the_saved_image(floor, tmp_path):
    path = tmp_path / "floor.png"
    floor.filepath_raw = str(path)
    floor.file_format = "PNG"
    floor.save()
    edited = np.zeros((100, 150, 3))
    edited[:, :75] = (0.0, 1.0, 0.0)
    write_png(path, edited)
    assert bpy.ops.roomrecon.reload_plane_image(plane="RR plane floor") == {"FINISHED"}
    pixels = image_pixels(floor)
    np.testing.assert_allclose(pixels[:, :75, :3], np.broadcast_to((0, 1, 0), (100, 75, 3)))
    np.testing.assert_allclose(pixels[:, 75:, :3], 0.0)


def test_reload_without_a_file_cancels_and_keeps_the_image(floor):
    before = image_pixels(floor)
    with pytest.raises(RuntimeError, match="no file on disk"):
        bpy.ops.roomrecon.reload_plane_image(plane="RR plane floor")
    np.testing.assert_array_equal(image_pixels(floor), before)


def random_sample(rows: int, columns: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).random((rows, columns, 3))


def test_sample_mode_from_a_file_repeats_the_sample_from_the_plane_centre(floor, tmp_path):
    sample = np.round(random_sample(20, 30) * 255) / 255
    path = write_png(tmp_path / "tile.png", sample)
    result = bpy.ops.roomrecon.apply_sample_mode(plane="RR plane floor", source="FILE",
                                                 filepath=str(path), width_m=0.3, height_m=0.2)
    assert result == {"FINISHED"}
    pixels = image_pixels(floor)
    rows, columns = np.mgrid[0:100, 0:150]
    np.testing.assert_allclose(pixels[..., :3], sample[(rows - 50) % 20, (columns - 75) % 30],
                               atol=STEP)
    assert (pixels[..., 3] == 1).all()
    assert "RR sample floor" in bpy.data.images


def test_sample_mode_from_a_plane_rectangle_tiles_that_rectangle(floor):
    wall = np.ones((100, 200, 4), np.float32)
    wall[..., :3] = np.round(random_sample(100, 200, seed=3) * 255) / 255
    new_plane_image("wall_00", wall, 100.0)
    result = bpy.ops.roomrecon.apply_sample_mode(
        plane="RR plane floor", source="PLANE", source_plane="RR plane wall_00",
        cut_left_m=0.4, cut_top_m=0.3, cut_width_m=0.25, cut_height_m=0.1, width_m=0.25,
        height_m=0.1)
    assert result == {"FINISHED"}
    cut = wall[30:40, 40:65]
    rows, columns = np.mgrid[0:100, 0:150]
    np.testing.assert_allclose(image_pixels(floor), cut[(rows - 50) % 10, (columns - 75) % 25],
                               atol=STEP)


def test_a_sample_rectangle_outside_the_plane_cancels_and_changes_nothing(floor):
    before, names = image_pixels(floor), image_names()
    with pytest.raises(RuntimeError, match="leaves the 1.5 x 1 m image"):
        bpy.ops.roomrecon.apply_sample_mode(plane="RR plane floor", source="PLANE",
                                            source_plane="RR plane floor", cut_left_m=1.4,
                                            cut_width_m=0.5)
    np.testing.assert_array_equal(image_pixels(floor), before)
    assert image_names() == names


def test_changing_a_sample_parameter_re_tiles_the_plane_live(floor, tmp_path):
    sample = np.round(random_sample(20, 20, seed=5) * 255) / 255
    path = write_png(tmp_path / "tile.png", sample)
    bpy.ops.roomrecon.apply_sample_mode(plane="RR plane floor", filepath=str(path),
                                        width_m=0.2, height_m=0.2)
    settings = bpy.context.scene.roomrecon_post_texturing
    settings.plane = floor
    settings.width_m, settings.height_m = 0.2, 0.2
    settings.angle_deg = 30.0
    settings.offset_m = 0.05
    expected = tile_sample(sample, (150, 100), SampleSettings(0.2, 0.2, 0.05, 30.0,
                                                              tuple(settings.gap_colour)), 100.0)
    np.testing.assert_allclose(image_pixels(floor)[..., :3], expected, atol=2 * STEP)


@pytest.mark.parametrize("source", ["FILE", "PLANE"])
def test_the_panel_draws_both_modes_under_the_roomrecon_tab(floor, source):
    from roomrecon_addon.panels.post_texturing_panel import ROOMRECON_PT_post_texturing

    settings = bpy.context.scene.roomrecon_post_texturing
    settings.plane, settings.sample_source, settings.sample_plane = floor, source, floor
    drawn = []
    panel = type("Panel", (), {"layout": RecordingLayout(drawn)})()
    ROOMRECON_PT_post_texturing.draw(panel, bpy.context)
    assert ROOMRECON_PT_post_texturing.bl_parent_id == "ROOMRECON_PT_main"
    assert {"roomrecon.replace_plane_image", "roomrecon.inpaint_plane",
            "roomrecon.edit_plane_image", "roomrecon.reload_plane_image",
            "roomrecon.apply_sample_mode", "angle_deg", "offset_m"} <= set(drawn)
    assert ("sample_path" in drawn) == (source == "FILE")


def test_the_live_preview_of_a_large_plane_tiles_at_low_resolution_close_to_the_full(
        post_texturing):
    from roomrecon_addon.blender.post_texturing import (PREVIEW_PIXELS, apply_sample,
                                                        preview_sample)

    image = new_plane_image("ceiling", np.zeros((600, 1000, 4), np.float32), 200.0)
    rows, columns = np.mgrid[0:100, 0:100] / 100
    smooth = np.dstack([rows, columns, 0.5 + 0.0 * rows]).astype(np.float32)
    settings = SampleSettings(0.5, 0.5, 0.0, 20.0)
    apply_sample(image, smooth, settings)
    full = image_pixels(image)
    assert 1000 * 600 > PREVIEW_PIXELS
    assert preview_sample(image, settings)
    preview = image_pixels(image)
    assert np.abs(preview - full).mean() < 0.02


def test_batch_post_texturing_tiles_the_floor_and_inpaints_the_walls(post_texturing, tmp_path):
    from roomrecon_addon.blender.post_texturing import post_texture_planes

    floor = new_plane_image("floor", plane_with_holes(100, 150), 100.0)
    wall = new_plane_image("wall_00", plane_with_holes(48, 64), 100.0)
    path = write_png(tmp_path / "tile.png", np.full((10, 10, 3), 0.25))
    done = post_texture_planes("ns", samples={"floor": path},
                               sample_settings=SampleSettings(0.1, 0.1))
    assert done == {"RR plane floor": "tiled with tile.png",
                    "RR plane wall_00": "320 pixels inpainted (ns)"}
    np.testing.assert_allclose(image_pixels(floor), np.broadcast_to((0.25, 0.25, 0.25, 1),
                                                                    (100, 150, 4)), atol=STEP)
    assert (image_pixels(wall)[..., 3] == 1).all()


def test_a_sample_cut_over_untextured_pixels_is_tiled_with_a_warning(floor, capfd):
    result = bpy.ops.roomrecon.apply_sample_mode(
        plane="RR plane floor", source="PLANE", source_plane="RR plane floor",
        cut_width_m=0.3, cut_height_m=0.3, width_m=0.3, height_m=0.3)
    assert result == {"FINISHED"}
    assert "The sample holds 160 untextured pixels" in capfd.readouterr().out
    assert (image_pixels(floor)[..., 3] == 1).all()


def test_undo_and_redo_bring_back_the_pixels_before_and_after_an_edit(floor):
    before = image_pixels(floor)
    window = bpy.context.window_manager.windows[0]
    with bpy.context.temp_override(window=window, screen=window.screen):
        bpy.ops.ed.undo_push(message="Plane images made")
        bpy.ops.roomrecon.inpaint_plane(plane="RR plane floor", method="ns")
        bpy.ops.ed.undo_push(message="Inpaint")
        after = image_pixels(bpy.data.images["RR plane floor"])
        assert not np.array_equal(after, before)
        bpy.ops.ed.undo()
        np.testing.assert_array_equal(image_pixels(bpy.data.images["RR plane floor"]), before)
        bpy.ops.ed.redo()
        np.testing.assert_array_equal(image_pixels(bpy.data.images["RR plane floor"]), after)


def test_exemplar_inpainting_finds_the_tile_and_use_found_tile_sets_sample_mode(
        post_texturing):
    """Inpaint All with the default method on a tiled floor: the holes are filled along its
    0.3 m tiles, the SampleMode box shows the tile, and Use Found Tile (greyed out before)
    copies it into the sample width, height and angle."""
    from test_exemplar_inpainting import hole, material

    from roomrecon_addon.blender.post_texturing import estimated_tile
    from roomrecon_addon.panels.post_texturing_panel import ROOMRECON_PT_post_texturing

    tiles = material({"pattern": "tiles", "color": [0.9, 0.88, 0.85],
                      "grout": [0.5, 0.5, 0.48], "tile_size": 0.3, "seed": 3}, (2.0, 1.5))
    pixels = np.concatenate([tiles, np.ones((*tiles.shape[:2], 1), np.float32)], axis=2)
    pixels[hole(tiles.shape[:2]), 3] = 0.0
    floor = new_plane_image("floor", pixels, 200.0)
    settings = bpy.context.scene.roomrecon_post_texturing
    settings.plane = floor
    assert not bpy.ops.roomrecon.use_estimated_tile.poll()
    assert bpy.ops.roomrecon.inpaint_all_planes("EXEC_DEFAULT") == {"FINISHED"}
    assert (image_pixels(floor)[..., 3] == 1).all()
    tile = estimated_tile(floor)
    assert tile["width_m"] == pytest.approx(0.3, rel=0.03)
    drawn = []
    panel = type("Panel", (), {"layout": RecordingLayout(drawn)})()
    ROOMRECON_PT_post_texturing.draw(panel, bpy.context)
    assert "roomrecon.use_estimated_tile" in drawn
    assert bpy.ops.roomrecon.use_estimated_tile(plane=floor.name) == {"FINISHED"}
    assert settings.width_m == pytest.approx(tile["width_m"])
    assert settings.height_m == pytest.approx(tile["height_m"])
    assert settings.angle_deg == pytest.approx(tile["angle_deg"])
