"""Layout fitting: a layout that is off (as every app's or hand-drawn one is) is moved onto
the scanned walls, floor and ceiling; planes without support stay where they were."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import realdata_path
from roomrecon_addon.core.layout import Layout, Opening, layout_from_corners
from roomrecon_addon.core.mesh_processing.layout_fit import LayoutFitSettings, fit_layout
from roomrecon_addon.core.triangle_mesh import TriangleMesh

#: Per wall: (move along its normal in m, turn about the vertical in degrees).
MOVES = [(0.30, 5.0), (-0.22, -3.0), (0.12, 4.0), (-0.28, -5.0), (0.25, 2.0), (-0.18, 3.5)]


def moved_layout(layout: Layout, moves, floor_move: float, ceiling_move: float) -> Layout:
    """`layout` with each wall line moved and turned about its centre, corners re-met."""
    lines = []
    for wall, (offset, turn) in zip(layout.walls, moves):
        angle = np.radians(turn)
        rotation = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        centre = (wall.start + wall.end) / 2 + offset * wall.normal[:2]
        lines.append((centre, rotation @ wall.direction))
    corners = [line_intersection(lines[i - 1], lines[i]) for i in range(len(lines))]
    return layout_from_corners(corners, layout.floor_height + floor_move,
                               layout.ceiling_height + ceiling_move)


def line_intersection(first, second) -> np.ndarray:
    (p, d), (q, e) = first, second
    t = np.linalg.solve(np.column_stack([d, -e]), q - p)[0]
    return p + t * d


def wall_errors(fitted: Layout, truth: Layout) -> list[tuple[float, float]]:
    """Per wall: the fitted line's distance from the true wall's centre (m) and the angle
    between them (degrees)."""
    errors = []
    for got, want in zip(fitted.walls, truth.walls):
        centre = (want.start + want.end) / 2
        distance = abs((centre - got.start) @ got.normal[:2])
        cosine = np.clip(abs(got.direction @ want.direction), -1.0, 1.0)
        errors.append((float(distance), float(np.degrees(np.arccos(cosine)))))
    return errors


def test_a_layout_moved_up_to_30_cm_and_5_degrees_per_wall_is_fitted_back(small_sample_fused):
    """Every wall back within 1 cm and 0.5 degrees of the truth; the floor and the ceiling
    back on the fused surfaces (the small scan's fused ceiling lies 1.1 cm below the true
    one: its plane_agreement offset)."""
    scan, original = small_sample_fused
    truth = scan.layout
    off = moved_layout(truth, MOVES[:len(truth.walls)], 0.15, -0.2)
    fitted, fits = fit_layout(off, original)
    for number, (distance, angle) in enumerate(wall_errors(fitted, truth)):
        assert distance < 0.01 and angle < 0.5, (number, distance, angle, fits)
    assert abs(fitted.floor_height - truth.floor_height) < 0.015
    assert abs(fitted.ceiling_height - truth.ceiling_height) < 0.015
    assert all(fit.status == "fitted" for fit in fits.values())
    assert fits["wall_00"].offset_m == pytest.approx(-0.30, abs=0.03)


def test_the_exact_layout_stays_exactly_where_it_is(small_sample_fused):
    """Its planes lie within the fused surfaces' own accuracy of them, so none moves."""
    scan, original = small_sample_fused
    fitted, fits = fit_layout(scan.layout, original)
    assert fitted is scan.layout
    np.testing.assert_array_equal(fitted.corners(), scan.layout.corners())
    assert (fitted.floor_height, fitted.ceiling_height) == \
        (scan.layout.floor_height, scan.layout.ceiling_height)
    assert all(fit.status.startswith("kept: on its surface") for fit in fits.values())


def test_openings_stay_where_they_were_in_the_room(small_sample_fused):
    scan, original = small_sample_fused
    off = moved_layout(scan.layout, [(0.1, 0.0)] * len(scan.layout.walls), 0.0, 0.0)
    door_wall = off.walls[0]
    door_wall.openings.append(Opening("door", 1.0, 1.9, 0.0, 2.0))
    world_before = door_wall.start + 1.0 * door_wall.direction
    fitted, _ = fit_layout(off, original)
    wall = fitted.walls[0]
    world_after = wall.start + wall.openings[0].u0 * wall.direction
    along = (world_after - world_before) @ wall.direction
    assert abs(along) < 0.01 and wall.openings[0].u1 - wall.openings[0].u0 == pytest.approx(0.9)


def test_a_plane_without_support_stays_and_says_so():
    layout = layout_from_corners([(0, 0), (0, 4), (5, 4), (5, 0)], 0.0, 2.6)
    floor_only = TriangleMesh(np.array([[0.5, 0.5, 0.05], [4.5, 0.5, 0.05], [4.5, 3.5, 0.05],
                                        [0.5, 3.5, 0.05]]), np.array([[0, 1, 2], [0, 2, 3]]))
    fitted, fits = fit_layout(layout, floor_only, LayoutFitSettings(min_faces=1))
    assert fits["wall_00"].status.startswith("kept")
    np.testing.assert_allclose(fitted.corners(), layout.corners())
    assert fits["floor"].status == "fitted" and fitted.floor_height == pytest.approx(0.05)
    assert fitted.ceiling_height == 2.6


def test_the_real_scans_seen_walls_end_on_the_fused_walls():
    """The iPhone scan's annotated walls are 8-37 cm off its fused walls; after fitting,
    the walls with a clear surface lie on it (plane_agreement median within 3 cm)."""
    from roomrecon_addon.core.formats import load_scan
    from roomrecon_addon.core.mesh_processing.fusion import fused_mesh
    from roomrecon_addon.core.mesh_processing.plane_agreement import plane_agreement

    scan = load_scan(realdata_path("roomscanalpha"))
    mesh = fused_mesh(scan.frames)
    before = plane_agreement(mesh, scan.layout)
    fitted, fits = fit_layout(scan.layout, mesh)
    after = plane_agreement(mesh, fitted)
    for name in ("wall_02", "wall_04", "wall_05"):
        assert before[name]["median_m"] > 0.07 and after[name]["median_m"] < 0.03, name
    assert abs(fitted.floor_height - scan.layout.floor_height) < 0.03


def quad(corners) -> tuple[np.ndarray, np.ndarray]:
    """Two triangles of a planar quad, wound so that their normal is (b - a) x (c - a)."""
    return np.array(corners, float), np.array([[0, 1, 2], [0, 2, 3]])


def room_surfaces(width: float, depth: float, height: float) -> TriangleMesh:
    """The four walls of a box room (0..width, 0..depth), facing inwards, floor and ceiling."""
    w, d, h = width, depth, height
    quads = [[(0, 0, 0), (0, d, 0), (0, d, h), (0, 0, h)],
             [(0, d, 0), (w, d, 0), (w, d, h), (0, d, h)],
             [(w, d, 0), (w, 0, 0), (w, 0, h), (w, d, h)],
             [(w, 0, 0), (0, 0, 0), (0, 0, h), (w, 0, h)],
             [(0, 0, 0.0), (w, 0, 0.0), (w, d, 0.0), (0, d, 0.0)],
             [(0, 0, h), (0, d, h), (w, d, h), (w, 0, h)]]
    vertices, faces = [], []
    for corners in quads:
        v, f = quad(corners)
        faces.append(f + len(vertices) * 4)
        vertices.append(v)
    return TriangleMesh(np.concatenate(vertices), np.concatenate(faces))


def fitted_jogged_room(jog_m: float, far_wall_x: float):
    """A 4 x 3 m room's surfaces, and a layout of it with a jog of `jog_m` in the wall x = 0
    (which the scan shows as one plane) and its far wall at `far_wall_x`: the layout, the
    fitted layout and the fits."""
    mesh = room_surfaces(4.0, 3.0, 2.5)
    corners = [(0.0, 0.0), (0.0, 1.5), (jog_m, 1.5), (jog_m, 3.0), (far_wall_x, 3.0),
               (far_wall_x, 0.0)]
    layout = layout_from_corners(corners, 0.0, 2.5)
    return (layout, *fit_layout(layout, mesh, LayoutFitSettings(min_faces=1)))


def test_a_jog_that_the_scan_does_not_show_keeps_a_short_wall_and_says_so():
    """The annotation puts a 10 cm jog in the wall x = 0 that the scan shows as one plane:
    both parts land on it, but the jog keeps 5 cm rather than collapse to nothing."""
    layout, fitted, fits = fitted_jogged_room(jog_m=0.1, far_wall_x=4.0)
    lengths = [wall.length for wall in fitted.walls]
    assert min(lengths) == pytest.approx(0.05, abs=2e-4)
    assert any("keeps 5 cm" in fit.status for fit in fits.values())
    assert all(wall.direction @ given.direction > 0.99
               for wall, given in zip(fitted.walls, layout.walls))


def test_a_long_jog_the_scan_does_not_show_keeps_a_fifth_and_the_rest_is_fitted():
    """A 30 cm jog collapses below a fifth of its length (6 cm), not 5 cm: opening it to 5 cm
    left it collapsed, and after a few rounds the whole room went back to its given walls.
    The far wall, 12 cm off, must still land on its surface."""
    _, fitted, fits = fitted_jogged_room(jog_m=0.3, far_wall_x=4.12)
    lengths = [wall.length for wall in fitted.walls]
    assert min(lengths) == pytest.approx(0.06, abs=2e-4)
    assert any("keeps 6 cm" in fit.status for fit in fits.values())
    far = max(fitted.walls, key=lambda wall: wall.start[0] + wall.end[0])
    assert far.start[0] == pytest.approx(4.0, abs=0.01) and far.end[0] == pytest.approx(4.0,
                                                                                         abs=0.01)


def test_a_wall_of_surfaces_at_several_depths_stays_and_says_so():
    """The wall x = 0 is four strips at four depths, 10 cm apart (furniture as tall as the
    room, jogs the layout lacks): no surface is clearly the wall, so it keeps its place."""
    strips = [quad([(-depth, y, 0), (-depth, y + 0.75, 0), (-depth, y + 0.75, 2.5),
                    (-depth, y, 2.5)])
              for depth, y in zip((0.0, 0.1, 0.2, 0.3), (0.0, 0.75, 1.5, 2.25))]
    mesh = TriangleMesh(np.concatenate([v for v, _ in strips]),
                        np.concatenate([f + 4 * i for i, (_, f) in enumerate(strips)]))
    layout = layout_from_corners([(0.1, 0.0), (0.1, 3.0), (4.0, 3.0), (4.0, 0.0)], 0.0, 2.5)
    fitted, fits = fit_layout(layout, mesh, LayoutFitSettings(min_faces=1))
    assert fits["wall_00"].status.startswith("kept: no clear surface")
    assert fitted.walls[0].start[0] == pytest.approx(0.1)


def test_plane_agreement_finds_every_wall_of_an_l_shaped_room(recwarn):
    """The L's corner mean is its inner corner: every wall of the room's own surfaces must
    still be found on its plane (offset 0), with no division by zero on the way."""
    from roomrecon_addon.core.layout import layout_from_corners
    from roomrecon_addon.core.mesh_processing.plane_agreement import plane_agreement

    corners = [[0, 0], [0, 5], [3, 5], [3, 2.5], [6, 2.5], [6, 0]]
    layout = layout_from_corners(corners, 0.0, 2.5)
    vertices, faces = [], []
    for index, (a, b) in enumerate(zip(corners, corners[1:] + corners[:1])):
        v, f = quad([(*a, 0.0), (*b, 0.0), (*b, 2.5), (*a, 2.5)])
        vertices.append(v)
        faces.append(f + 4 * index)
    report = plane_agreement(TriangleMesh(np.concatenate(vertices), np.concatenate(faces)),
                             layout)
    for index in range(len(corners)):
        wall = report[f"wall_{index:02d}"]
        assert wall["faces"] > 0 and abs(wall["offset_m"]) < 1e-9, index
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]
