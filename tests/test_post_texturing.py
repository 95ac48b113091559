"""Post-texturing core: SampleMode tiling against the analytic lattice, sample cutting, and
inpainting (OpenCV and a real ONNX model file) filling exactly the untextured pixels."""

from __future__ import annotations

import numpy as np
import pytest

from roomrecon_addon.core.errors import MissingDependencyError, RoomReconError
from roomrecon_addon.core.layout import layout_from_corners
from roomrecon_addon.core.plane_frames import layout_plane_frames
from roomrecon_addon.core.post_texturing.inpainting import inpaint, untextured_mask
from roomrecon_addon.core.post_texturing.sample_mode import (SampleSettings, cut_sample,
                                                             tile_sample)

DARK, LIGHT, GAP = (0.1, 0.2, 0.3), (0.9, 0.8, 0.7), (0.5, 0.0, 1.0)


def checkerboard(columns: int, rows: int) -> np.ndarray:
    """A 2 x 2 checkerboard sample: DARK in its top-left and bottom-right quarters."""
    r, c = np.mgrid[0:rows, 0:columns]
    light = (r >= rows // 2) ^ (c >= columns // 2)
    return np.where(light[..., None], LIGHT, DARK).astype(np.float32)


def rotated(vector: np.ndarray, axis: np.ndarray, angle_deg: float) -> np.ndarray:
    """Rodrigues' rotation of a vector about a unit axis."""
    angle = np.radians(angle_deg)
    return (vector * np.cos(angle) + np.cross(axis, vector) * np.sin(angle)
            + axis * np.dot(axis, vector) * (1 - np.cos(angle)))


def tilted_room_floor():
    """The floor frame of a 3 x 2 m room turned 20 degrees about +Z (MBB_align not on X/Y)."""
    turn = np.radians(20.0)
    axes = np.array([[np.cos(turn), np.sin(turn)], [-np.sin(turn), np.cos(turn)]])
    corners = np.array([[0, 0], [0, 2], [3, 2], [3, 0]], float) @ axes
    layout = layout_from_corners(corners, 0.0, 2.5)
    return next(f for f in layout_plane_frames(layout) if f.name == "floor")


@pytest.mark.parametrize("angle_deg", [0.0, 30.0, 117.0])
def test_a_checkerboard_tiles_the_floor_as_the_lattice_turned_about_the_normal(angle_deg):
    floor, p = tilted_room_floor(), 100.0
    settings = SampleSettings(width_m=0.4, height_m=0.2, offset_m=0.05, angle_deg=angle_deg,
                              gap_colour=GAP)
    image = tile_sample(checkerboard(40, 20), floor, settings, p)
    assert image.shape == (*floor.image_size(p)[::-1], 3)
    # The analytic lattice in world space: a sample's rows run along `right` and its columns
    # down `-up` (+MBB_align on the floor), both turned by the angle about the plane normal.
    along = rotated(floor.right, floor.normal, angle_deg)
    down = rotated(-floor.up, floor.normal, angle_deg)
    offset = floor.pixel_grid(p) - floor.center
    x, y = np.mod(offset @ along, 0.45), np.mod(offset @ down, 0.25)
    gap = (x >= 0.4) | (y >= 0.2)
    light = (x >= 0.2) ^ (y >= 0.1)
    expected = np.where(gap[..., None], GAP, np.where(light[..., None], LIGHT, DARK))
    edges_x, edges_y = np.array([0.0, 0.2, 0.4, 0.45]), np.array([0.0, 0.1, 0.2, 0.25])
    near_x = np.abs(x[..., None] - edges_x).min(-1) < 1.0 / p
    near_y = np.abs(y[..., None] - edges_y).min(-1) < 1.0 / p
    interior = ~(near_x | near_y)
    assert interior.mean() > 0.6
    np.testing.assert_allclose(image[interior], expected[interior], atol=1e-4)
    gap_share = np.isclose(image, GAP).all(axis=-1).mean()
    assert gap_share == pytest.approx(1 - (0.4 * 0.2) / (0.45 * 0.25), abs=0.02)


def test_without_angle_and_offset_the_sample_repeats_pixel_for_pixel_from_the_centre():
    rng = np.random.default_rng(0)
    sample = rng.random((20, 40, 4)).astype(np.float32)
    image = tile_sample(sample, (300, 200), SampleSettings(0.4, 0.2, 0.0, 0.0), 100.0)
    rows, columns = np.mgrid[0:200, 0:300]
    np.testing.assert_allclose(image, sample[(rows - 100) % 20, (columns - 150) % 40], atol=1e-5)


def test_a_quarter_turn_is_a_counter_clockwise_rotation_of_the_image():
    rng = np.random.default_rng(1)
    sample = rng.random((20, 30, 3)).astype(np.float32)
    settings = SampleSettings(0.3, 0.2, 0.04, 0.0)
    upright = tile_sample(sample, (160, 240), settings, 100.0)
    turned = tile_sample(sample, (240, 160), SampleSettings(0.3, 0.2, 0.04, 90.0), 100.0)
    np.testing.assert_allclose(turned, np.rot90(upright), atol=1e-3)


def test_a_large_sample_photo_is_averaged_down_to_its_size_on_the_plane():
    photo = np.kron(checkerboard(2, 2), np.ones((200, 200, 1), np.float32))
    image = tile_sample(photo, (100, 100), SampleSettings(0.2, 0.2), 500.0)
    np.testing.assert_allclose(image[50, 50], DARK, atol=1e-5)
    np.testing.assert_allclose(image[50, 0], LIGHT, atol=1e-5)


@pytest.mark.parametrize("settings", [SampleSettings(0.0, 0.2), SampleSettings(0.2, -1.0),
                                      SampleSettings(0.2, 0.2, -0.01)])
def test_sizes_that_cannot_tile_are_refused(settings):
    with pytest.raises(RoomReconError):
        tile_sample(checkerboard(4, 4), (10, 10), settings)


def test_a_rectangle_cut_in_metres_gives_exactly_its_pixels():
    image = np.arange(200 * 300 * 4, dtype=np.float32).reshape(200, 300, 4)
    cut = cut_sample(image, left_m=0.5, top_m=0.2, width_m=0.3, height_m=0.1,
                     pixels_per_metre=100.0)
    np.testing.assert_array_equal(cut, image[20:30, 50:80])
    with pytest.raises(RoomReconError, match="leaves"):
        cut_sample(image, 2.9, 0.0, 0.3, 0.1, 100.0)
    with pytest.raises(RoomReconError):
        cut_sample(image, 0.5, 0.5, 0.0, 0.1, 100.0)


def plane_with_holes(height: int = 48, width: int = 64) -> np.ndarray:
    """An RGBA plane image (a smooth gradient) with two untextured, black blocks."""
    rows, columns = np.mgrid[0:height, 0:width] / max(height, width)
    image = np.dstack([0.2 + 0.5 * columns, 0.3 + 0.4 * rows, 0.6 - 0.3 * columns,
                       np.ones_like(rows)]).astype(np.float32)
    image[10:20, 8:24] = (0, 0, 0, 0)
    image[30:40, 40:56] = (0, 0, 0, 0)
    return image


@pytest.mark.parametrize("method", ["telea", "ns"])
def test_opencv_inpainting_fills_every_untextured_pixel_and_keeps_the_rest(method):
    image = plane_with_holes()
    holes = untextured_mask(image)
    result = inpaint(image, method=method)
    assert (result[..., 3] == 1).all()
    np.testing.assert_array_equal(result[~holes], image[~holes])
    rows, columns = np.mgrid[0:48, 0:64] / 64
    gradient = np.dstack([0.2 + 0.5 * columns, 0.3 + 0.4 * rows, 0.6 - 0.3 * columns])
    assert np.abs(result[holes, :3] - gradient[holes]).max() < 0.08


def test_a_hole_too_large_for_one_pass_is_filled_coarse_to_fine():
    """A floor no photo saw: 600 x 700 of 800 x 800 pixels missing (past the single-pass
    limit) is still filled everywhere, smoothly, and the known pixels are kept."""
    rows, columns = np.mgrid[0:800, 0:800] / 800
    gradient = np.dstack([0.2 + 0.5 * columns, 0.3 + 0.4 * rows, 0.6 - 0.3 * columns,
                          np.ones_like(rows)]).astype(np.float32)
    image = gradient.copy()
    image[100:700, 50:750] = 0.0
    holes = untextured_mask(image)
    assert holes.sum() > 400_000
    result = inpaint(image, method="telea")
    assert (result[..., 3] == 1).all()
    np.testing.assert_array_equal(result[~holes], image[~holes])
    assert np.abs(result[holes, :3] - gradient[holes, :3]).mean() < 0.08
    band_edge = 100 + 12  # the fine pass redoes the 12 px along the known pixels
    step = np.abs(result[band_edge + 1, 300:500, :3] - result[band_edge - 1, 300:500, :3])
    assert step.max() < 0.01, "no visible seam where the coarse fill meets the fine band"


def test_an_rgb_image_with_an_explicit_mask_is_filled_only_there():
    image = plane_with_holes()[..., :3].copy()
    mask = np.zeros(image.shape[:2], bool)
    mask[10:20, 8:24] = True
    result = inpaint(image, mask, method="telea", radius=5)
    assert result.shape == image.shape
    np.testing.assert_array_equal(result[~mask], image[~mask])
    assert (result[mask].min(axis=-1) > 0.05).all()


def test_inpainting_refuses_what_it_cannot_fill():
    image = plane_with_holes()
    with pytest.raises(RoomReconError, match="whole image"):
        inpaint(np.zeros((8, 8, 4), np.float32))
    with pytest.raises(RoomReconError, match="unknown inpainting method"):
        inpaint(image, method="zit")
    with pytest.raises(RoomReconError, match="mask"):
        inpaint(image[..., :3], np.zeros((4, 4), bool))
    np.testing.assert_array_equal(inpaint(np.ones((4, 4, 4), np.float32)), 1.0)


def mean_fill_model(path, height="H", width="W", names=("image", "mask")):
    """A real ONNX file with LaMa's interface: masked pixels become the mean of the known."""
    from onnx import TensorProto, helper, save

    image_name, mask_name = names
    nodes = [
        helper.make_node("Sub", ["one", mask_name], ["known"]),
        helper.make_node("Mul", [image_name, "known"], ["kept"]),
        helper.make_node("ReduceSum", ["kept", "axes"], ["colour_sum"], keepdims=1),
        helper.make_node("ReduceSum", ["known", "axes"], ["known_sum"], keepdims=1),
        helper.make_node("Div", ["colour_sum", "known_sum"], ["mean"]),
        helper.make_node("Mul", [mask_name, "mean"], ["fill"]),
        helper.make_node("Add", ["kept", "fill"], ["output"]),
    ]
    graph = helper.make_graph(
        nodes, "mean_fill",
        [helper.make_tensor_value_info(image_name, TensorProto.FLOAT, [1, 3, height, width]),
         helper.make_tensor_value_info(mask_name, TensorProto.FLOAT, [1, 1, height, width])],
        [helper.make_tensor_value_info("output", TensorProto.FLOAT, [1, 3, height, width])],
        initializer=[helper.make_tensor("one", TensorProto.FLOAT, [], [1.0]),
                     helper.make_tensor("axes", TensorProto.INT64, [2], [2, 3])])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 9
    save(model, str(path))
    return path


def test_the_onnx_path_runs_a_real_model_file_on_the_masked_pixels(tmp_path):
    pytest.importorskip("onnxruntime")
    model = mean_fill_model(tmp_path / "mean_fill.onnx")
    image = plane_with_holes(48, 64)
    holes = untextured_mask(image)
    result = inpaint(image, method="onnx", model_path=model)
    known_mean = image[~holes, :3].mean(axis=0)
    np.testing.assert_allclose(result[holes, :3], np.broadcast_to(known_mean, (holes.sum(), 3)),
                               atol=1e-5)
    np.testing.assert_array_equal(result[~holes], image[~holes])
    assert (result[..., 3] == 1).all()


def test_sizes_that_are_not_multiples_of_8_are_padded_and_cropped_back(tmp_path):
    pytest.importorskip("onnxruntime")
    model = mean_fill_model(tmp_path / "mean_fill.onnx", names=("img", "msk"))
    image = plane_with_holes(45, 61)
    holes = untextured_mask(image)
    result = inpaint(image, method="onnx", model_path=model)
    assert result.shape == image.shape
    filled = result[holes, :3]
    np.testing.assert_allclose(filled, np.broadcast_to(filled[0], filled.shape), atol=1e-6)
    np.testing.assert_allclose(filled[0], image[~holes, :3].mean(axis=0), atol=0.02)


def test_a_fixed_size_model_gets_the_image_resized_to_its_input(tmp_path):
    pytest.importorskip("onnxruntime")
    model = mean_fill_model(tmp_path / "fixed.onnx", 32, 32)
    image = plane_with_holes(48, 64)
    holes = untextured_mask(image)
    result = inpaint(image, method="onnx", model_path=model)
    np.testing.assert_array_equal(result[~holes], image[~holes])
    assert np.abs(result[15, 16, :3] - image[~holes, :3].mean(axis=0)).max() < 0.02


def test_onnx_errors_name_the_model_file(tmp_path, monkeypatch):
    pytest.importorskip("onnxruntime")
    from onnx import TensorProto, helper, save

    image = plane_with_holes()
    missing = tmp_path / "absent.onnx"
    with pytest.raises(RoomReconError, match="absent.onnx"):
        inpaint(image, method="onnx", model_path=missing)
    with pytest.raises(RoomReconError, match="preferences"):
        inpaint(image, method="onnx", model_path=None)
    garbage = tmp_path / "garbage.onnx"
    garbage.write_bytes(b"not a model")
    with pytest.raises(RoomReconError, match="garbage.onnx"):
        inpaint(image, method="onnx", model_path=garbage)
    single = tmp_path / "single_input.onnx"
    graph = helper.make_graph(
        [helper.make_node("Identity", ["image"], ["output"])], "identity",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, "H", "W"])],
        [helper.make_tensor_value_info("output", TensorProto.FLOAT, [1, 3, "H", "W"])])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 9
    save(model, str(single))
    with pytest.raises(RoomReconError, match="single_input.onnx.*LaMa-style"):
        inpaint(image, method="onnx", model_path=single)
    monkeypatch.setitem(__import__("sys").modules, "onnxruntime", None)
    with pytest.raises(MissingDependencyError, match="onnxruntime"):
        inpaint(image, method="onnx", model_path=mean_fill_model(tmp_path / "m.onnx"))
