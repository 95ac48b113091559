"""Exemplar inpainting: the lattice of a repeating material found from its photographed
pixels, holes filled as an interpolated structure plus detail copied along the lattice (or
along a material's most self-similar shifts), and the local-binary-pattern distance that says
whether a fill reads as its material."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from roomrecon_addon.core.evaluation.metrics import (lbp_chi_square, lbp_histogram_distance,
                                                     lbp_histograms, psnr)
from roomrecon_addon.core.post_texturing.exemplar import (exemplar_fill, fill_plane,
                                                           find_lattice, lattice_offsets,
                                                           membrane_fill)
from roomrecon_addon.core.post_texturing.inpainting import inpaint, inpaint_with_details
from roomrecon_addon.core.simulation.textures import evaluate

PIXELS_PER_METRE = 200.0


def material(texture: dict, size_m: tuple[float, float], angle_deg: float = 0.0
             ) -> np.ndarray:
    """A plane image (RGB, 0..1) of a simulator texture, turned counter-clockwise on screen."""
    columns, rows = (round(side * PIXELS_PER_METRE) for side in size_m)
    y, x = (np.mgrid[0:rows, 0:columns] + 0.5) / PIXELS_PER_METRE
    angle = np.radians(angle_deg)
    s = x * np.cos(angle) - y * np.sin(angle)
    t = x * np.sin(angle) + y * np.cos(angle)
    return evaluate(texture, s + 10.0, t + 10.0, size_m)


def hole(shape: tuple[int, int]) -> np.ndarray:
    """A large irregular hole: a disc and a bar, about 30 % of the image."""
    rows, columns = np.mgrid[0:shape[0], 0:shape[1]]
    disc = np.hypot(rows - 0.55 * shape[0], columns - 0.6 * shape[1]) < 0.28 * min(shape)
    bar = (rows > 0.2 * shape[0]) & (rows < 0.32 * shape[0]) & (columns > 0.1 * shape[1])
    return disc | bar


@pytest.mark.parametrize("size_m, angle_deg", [(0.4, 0.0), (0.45, 20.0), (0.6, -33.0)])
def test_the_size_and_angle_of_tiles_are_found_from_the_photographed_part(size_m, angle_deg):
    """Measured: within 0.3 % and 0.1 degrees."""
    texture = {"pattern": "tiles", "color": [0.8, 0.8, 0.78], "grout": [0.5, 0.5, 0.48],
               "tile_size": size_m, "seed": 5}
    image = material(texture, (3.0, 2.5), angle_deg)
    known = ~hole(image.shape[:2])
    lattice = find_lattice(image @ np.array([0.3, 0.6, 0.1]), known, PIXELS_PER_METRE)
    assert lattice is not None and lattice.second is not None
    found = lattice.sample_settings(PIXELS_PER_METRE)
    assert found["width_m"] == pytest.approx(size_m, rel=0.03)
    assert found["height_m"] == pytest.approx(size_m, rel=0.03)
    turn = (found["angle_deg"] - angle_deg + 45.0) % 90.0 - 45.0  # a square's sides alike
    assert abs(turn) < 1.0, found


def test_a_door_of_planks_does_not_make_a_painted_wall_periodic():
    """Planks repeat strongly, but a door's worth of them on a paint wall is not the wall's
    period: no lattice (no SampleMode tile). Planks over the whole wall still are one."""
    paint = material({"pattern": "paint", "color": [0.86, 0.83, 0.76], "seed": 1}, (4.0, 2.5))
    planks = material({"pattern": "planks", "color": [0.5, 0.35, 0.2], "plank_width": 0.09,
                       "seed": 3}, (4.0, 2.5), 90.0)
    wall = paint.copy()
    wall[100:500, 300:480] = planks[100:500, 300:480]  # a 0.9 x 2 m door
    known = ~hole(wall.shape[:2])
    weights = np.array([0.3, 0.6, 0.1])
    assert find_lattice(wall @ weights, known, PIXELS_PER_METRE) is None
    assert find_lattice(planks @ weights, known, PIXELS_PER_METRE) is not None


def test_a_periodic_pattern_continues_across_a_hole_and_photographed_pixels_stay():
    texture = {"pattern": "checker", "colors": [[0.2, 0.3, 0.4], [0.9, 0.8, 0.7]],
               "tile_size": 0.15}
    truth = material(texture, (2.5, 2.0))
    fill = hole(truth.shape[:2])
    damaged = np.where(fill[..., None], 0.0, truth)
    lattice = find_lattice(damaged.mean(axis=2), ~fill, PIXELS_PER_METRE)
    filled, unreached = exemplar_fill(damaged, fill, lattice_offsets(lattice))
    assert not unreached.any()
    np.testing.assert_array_equal(filled[~fill], truth[~fill])
    assert psnr(filled, truth, fill) > 35.0
    telea = inpaint(damaged, fill, "telea")
    assert psnr(telea, truth, fill) < 20.0


def test_a_material_without_a_period_is_filled_from_its_own_pixels():
    """Gravel has no lattice: its most self-similar shifts fill the hole, which then reads as
    gravel (LBP distance far below Telea's smear)."""
    truth = material({"pattern": "gravel", "color": [0.7, 0.66, 0.6], "tile_size": 3.0},
                     (2.5, 2.0))
    fill = hole(truth.shape[:2])
    damaged = np.where(fill[..., None], 0.0, truth)
    assert find_lattice(damaged.mean(axis=2), ~fill, PIXELS_PER_METRE) is None
    filled, details = fill_plane(damaged, fill, PIXELS_PER_METRE)
    assert details["pattern"] == "aperiodic" and details["filled_px"] + details["smooth_px"] \
        == fill.sum()
    np.testing.assert_array_equal(filled[~fill], truth[~fill])
    telea = inpaint(damaged, fill, "telea")
    ours = lbp_chi_square(filled, truth, fill, PIXELS_PER_METRE)
    assert ours < 0.05 and ours < 0.3 * lbp_chi_square(telea, truth, fill, PIXELS_PER_METRE)


@pytest.mark.parametrize("seed", [1, 5])
def test_a_painted_wall_is_filled_closer_to_the_truth_than_telea_and_reads_as_paint(seed):
    """Paint: a shade over 0.35 m plus fine mottling, no period. The photographed ring along
    the hole is a little darker, as along furniture in the rooms' plane images (a soft shadow,
    a bled edge). Telea carries that ring into the hole; the structure layer, a low-pass of the
    border interpolated inwards, hardly does, and the copied detail keeps the mottling.
    Measured: PSNR 33.1 / 31.3 dB against Telea's 29.5 / 28.9, LBP 0.03 / 0.08 against 0.12."""
    truth = material({"pattern": "paint", "color": [0.86, 0.83, 0.76], "seed": seed},
                     (2.5, 2.0))
    fill = hole(truth.shape[:2])
    ring = ndimage.binary_dilation(fill, iterations=4) & ~fill
    damaged = np.where(fill[..., None], 0.0, truth - 0.03 * ring[..., None]).astype(np.float32)
    filled, details = fill_plane(damaged, fill, PIXELS_PER_METRE)
    assert details["pattern"] == "aperiodic"
    np.testing.assert_array_equal(filled[~fill], damaged[~fill])
    telea = inpaint(damaged, fill, "telea")
    assert psnr(filled, truth, fill) > psnr(telea, truth, fill) + 1.0
    ours = lbp_chi_square(filled, truth, fill, PIXELS_PER_METRE)
    assert ours < 0.8 * lbp_chi_square(telea, truth, fill, PIXELS_PER_METRE)


def test_the_structure_carries_a_light_gradient_across_a_hole():
    """Light falling off across a wall is harmonic (linear), so the membrane interpolation
    from the hole's border restores it exactly."""
    rows, columns = np.mgrid[0:60, 0:80]
    ramp = np.dstack([0.3 + 0.004 * columns + 0.002 * rows] * 3)
    unknown = (rows > 10) & (rows < 50) & (columns > 15) & (columns < 70)
    filled = membrane_fill(np.where(unknown[..., None], 0.0, ramp), unknown)
    np.testing.assert_allclose(filled, ramp, atol=1e-4)


def test_the_lbp_distance_tells_a_material_from_a_smear():
    truth = material({"pattern": "planks", "color": [0.55, 0.38, 0.22], "plank_width": 0.2,
                      "plank_length": 1.4, "seed": 3}, (2.5, 2.0))
    everywhere = np.ones(truth.shape[:2], bool)
    assert lbp_chi_square(truth, truth, everywhere, PIXELS_PER_METRE) == 0.0
    shifted = np.roll(truth, (37, 91), axis=(0, 1))
    assert lbp_chi_square(shifted, truth, everywhere, PIXELS_PER_METRE) < 0.01
    flat = np.broadcast_to(truth.mean(axis=(0, 1)), truth.shape)
    assert lbp_chi_square(flat, truth, everywhere, PIXELS_PER_METRE) > 0.5


def test_lbp_histograms_of_two_regions_add_up_to_their_union():
    """The benchmark judges the hidden parts of several walls as one region by adding their
    histograms: that must equal the histogram of the union, and the distance of a region to
    itself is 0 whichever way it is split."""
    truth = material({"pattern": "planks", "color": [0.55, 0.38, 0.22], "plank_width": 0.2,
                      "plank_length": 1.4, "seed": 3}, (2.5, 2.0))
    left = np.zeros(truth.shape[:2], bool)
    left[:, :200] = True
    right = hole(truth.shape[:2]) & ~left
    union = lbp_histograms(truth, left | right, PIXELS_PER_METRE)
    summed = (lbp_histograms(truth, left, PIXELS_PER_METRE)
              + lbp_histograms(truth, right, PIXELS_PER_METRE))
    np.testing.assert_array_equal(summed, union)
    flat = np.broadcast_to(truth.mean(axis=(0, 1)), truth.shape)
    assert lbp_histogram_distance(summed, union) == 0.0
    assert lbp_histogram_distance(lbp_histograms(flat, left | right, PIXELS_PER_METRE),
                                  union) == pytest.approx(
        lbp_chi_square(flat, truth, left | right, PIXELS_PER_METRE))


def test_exemplar_is_an_inpainting_method_that_reports_the_tile():
    texture = {"pattern": "tiles", "color": [0.9, 0.9, 0.88], "grout": [0.6, 0.6, 0.58],
               "tile_size": 0.3, "seed": 2}
    truth = material(texture, (2.0, 2.0))
    rgba = np.concatenate([truth, np.ones((*truth.shape[:2], 1), np.float32)], axis=2)
    rgba[hole(truth.shape[:2]), 3] = 0.0
    result, details = inpaint_with_details(rgba, method="exemplar",
                                           pixels_per_metre=PIXELS_PER_METRE)
    assert (result[..., 3] == 1.0).all()
    assert details["pattern"] == "periodic"
    assert details["width_m"] == pytest.approx(0.3, rel=0.03)
