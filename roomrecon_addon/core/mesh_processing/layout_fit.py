"""Layout fitting: each plane of a given layout moved onto the scanned surface it stands for.

A layout from RoomPlan, another app or a hand drawing is never exact (the real iPhone scan's
annotated walls lie 7-37 cm off its fused walls), and texturing projects photos onto the
planes, so a plane off its wall paints the room beyond onto it. Each wall gets an offset
along its normal and a small turn about the vertical, from the faces of M_original that face
into the room near it (the area-weighted mode of their distances picks the wall's surface
over furniture in front of it, then a weighted line fit through that surface), within a
bounded search window; the floor and the ceiling get their heights the same way. The
corners are then re-intersected from the fitted wall lines, so the layout keeps its walls,
their order and their openings. A plane with too little support stays where it was.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..layout import Layout, Opening, Wall
from ..plane_frames import wall_plane_name
from ..triangle_mesh import TriangleMesh
from .surface_fit import INLIER_BAND_M, MeshFaces, dominant_surface, weighted_line

#: How far a face may lean from the plane's normal and still belong to its surface.
NORMAL_TOLERANCE_DEG = 20.0
#: Consecutive walls closer to parallel than this meet where the old corner projects.
PARALLEL_DEG = 5.0
_ON_SURFACE = "kept: on its surface already ({:+.3f} m, {:+.2f} deg)"
#: A fitted wall shorter than this (or than a fifth of its given length) has collapsed.
MIN_FITTED_WALL_M = 0.05
#: A jog opened to its shortest length gets this much more (m), so that rounding cannot leave
#: it a hair too short and collapsed again.
JOG_MARGIN_M = 1e-4
#: Faces this far beyond a wall's ends still count for it (its corners move too).
END_MARGIN_M = 0.3
#: Above this height over the floor a wall's surface is rarely hidden by furniture (tables,
#: sofas, desks), so its surface is looked for there first.
ABOVE_FURNITURE_M = 1.0


@dataclass(frozen=True)
class LayoutFitSettings:
    """How far a plane may move and what support it needs to move at all."""

    max_offset_m: float = 0.5
    max_turn_deg: float = 10.0
    min_support_m2: float = 0.2
    min_faces: int = 50
    #: A wall's surface must hold this share of the area facing into the room near it; with
    #: less, several surfaces at other depths compete (furniture along it, a jog the layout
    #: lacks) and none is clearly the wall. Measured: 0.56-0.82 on the real scan's clear
    #: walls, 1.0 on the simulated rooms, 0.20 on its wall_03 (two surfaces 16 cm apart).
    min_share: float = 0.35
    #: A plane this close to its surface stays: the fused surface itself is only this
    #: accurate (a 2 cm TSDF puts a simulated room's walls up to 1.6 cm off the true ones).
    min_offset_m: float = 0.02
    min_turn_deg: float = 0.5


@dataclass(frozen=True)
class PlaneFit:
    """What fitting did to one plane: its move along its normal (into the room positive),
    its turn about the vertical, the surface area that supported it and why it stayed."""

    offset_m: float
    turn_deg: float
    support_m2: float
    faces: int
    status: str

    def to_report(self) -> dict:
        """This fit as a report.json entry."""
        return {"offset_m": round(self.offset_m, 4), "turn_deg": round(self.turn_deg, 3),
                "support_m2": round(self.support_m2, 3), "faces": self.faces,
                "status": self.status}


def fit_layout(layout: Layout, mesh: TriangleMesh,
               settings: LayoutFitSettings = LayoutFitSettings()) -> tuple[Layout, dict]:
    """The layout with every supported plane moved onto `mesh`'s surface (the given layout
    itself when no plane moved), and each plane's PlaneFit by name (wall_00.., floor,
    ceiling)."""
    faces = MeshFaces.of(mesh)
    lines, fits = [], {}
    for index, wall in enumerate(layout.walls):
        line, fits[wall_plane_name(index)] = _fit_wall(wall, faces, settings)
        lines.append(line)
    floor, fits["floor"] = _fit_height(layout, faces, settings, up=True)
    ceiling, fits["ceiling"] = _fit_height(layout, faces, settings, up=False)
    if ceiling - floor < 0.5:
        floor, ceiling = layout.floor_height, layout.ceiling_height
        fits["floor"] = fits["ceiling"] = PlaneFit(0.0, 0.0, 0.0, 0, "kept: fitted room too low")
    if not any(fit.status.startswith("fitted") for fit in fits.values()):
        return layout, fits
    walls = _kept_whole(layout, lines, fits, floor, ceiling)
    return replace(layout, walls=walls, floor_height=floor, ceiling_height=ceiling), fits


def _kept_whole(layout: Layout, lines: list, fits: dict, floor: float, ceiling: float
                ) -> list[Wall]:
    """The walls between the fitted lines, with no wall collapsed or turned round. A short
    jog between two walls fitted onto nearly one line (the annotation's jog hardly exists)
    keeps its `shortest_fitted_length`, the less supported neighbour moved by the shortfall;
    any other collapse keeps the less supported neighbour's line as given, then the
    other's."""
    given = [(wall.start, wall.direction) for wall in layout.walls]
    count = len(lines)
    for _ in range(2 * count):
        walls = intersected_walls(layout, lines, floor, ceiling)
        collapsed = [index for index, (new, old) in enumerate(zip(walls, layout.walls))
                     if new.length < shortest_fitted_length(old)
                     or new.direction @ old.direction < 0]
        if not collapsed:
            return walls
        index = collapsed[0]
        if not _open_jog(lines, fits, index, layout.walls[index], walls[index]):
            _keep_a_neighbour(lines, given, fits, index)
    return list(layout.walls)


def _open_jog(lines: list, fits: dict, index: int, given: Wall, fitted: Wall) -> bool:
    """Move the less supported of the two near-parallel neighbours of wall `index` away from
    the other, so that the wall keeps its `shortest_fitted_length`; False where they are not
    near parallel."""
    count = len(lines)
    before, after = (index - 1) % count, (index + 1) % count
    (_, d), (_, e) = lines[before], lines[after]
    if abs(d[0] * e[1] - d[1] * e[0]) >= np.sin(np.radians(PARALLEL_DEG)):
        return False
    needed = shortest_fitted_length(given) + JOG_MARGIN_M
    shortfall = needed - float((fitted.end - fitted.start) @ given.direction)
    moved = min((before, after), key=lambda i: fits[wall_plane_name(i)].support_m2)
    point, direction = lines[moved]
    normal = np.array([direction[1], -direction[0]])
    across = float(normal @ given.direction)
    if abs(across) < 1e-6:
        return False
    # Its corner on the wall slides along the wall by (line shift) / across: outwards.
    sign = -1.0 if moved == before else 1.0
    lines[moved] = (point + normal * sign * shortfall * across, direction)
    fit = fits[wall_plane_name(moved)]
    fits[wall_plane_name(moved)] = replace(
        fit, offset_m=fit.offset_m + sign * shortfall * across,
        status=f"fitted, {shortfall * 100:.1f} cm off its surface so that "
               f"{wall_plane_name(index)} keeps {needed * 100:.0f} cm")
    return True


def shortest_fitted_length(wall: Wall) -> float:
    """How short a fitted wall may become before it counts as collapsed: MIN_FITTED_WALL_M,
    or a fifth of its given length."""
    return max(MIN_FITTED_WALL_M, 0.2 * wall.length)


def _keep_a_neighbour(lines: list, given: list, fits: dict, index: int) -> None:
    """Give the less supported fitted neighbour of wall `index` (or the wall itself) its
    line as given, and say why."""
    count = len(lines)
    moved = [i for i in ((index - 1) % count, (index + 1) % count, index)
             if fits[wall_plane_name(i)].status == "fitted"] or [index]
    keep = min(moved[:2], key=lambda i: fits[wall_plane_name(i)].support_m2)
    lines[keep] = given[keep]
    fit = fits[wall_plane_name(keep)]
    fits[wall_plane_name(keep)] = PlaneFit(0.0, 0.0, fit.support_m2, fit.faces,
                                           f"kept: fitting would collapse "
                                           f"{wall_plane_name(index)}")


def _fit_wall(wall: Wall, faces: MeshFaces, settings: LayoutFitSettings
              ) -> tuple[tuple[np.ndarray, np.ndarray], PlaneFit]:
    """The fitted wall line (a point and a unit direction in x, y) and its PlaneFit."""
    direction, normal = wall.direction, wall.normal[:2]
    offset = faces.centroids[:, :2] - wall.start
    along, across = offset @ direction, offset @ normal
    height = faces.centroids[:, 2]
    facing = faces.normals[:, :2] @ normal
    reach = min(END_MARGIN_M, wall.length / 2)
    candidates = ((along >= -reach) & (along <= wall.length + reach)
                  & (np.abs(across) <= settings.max_offset_m)
                  & (height > wall.floor_height + 0.1) & (height < wall.ceiling_height - 0.1)
                  & (facing >= np.cos(np.radians(NORMAL_TOLERANCE_DEG + settings.max_turn_deg)))
                  & (np.abs(faces.normals[:, 2]) < 0.5))
    kept = (wall.start, direction)
    above = candidates & (height > wall.floor_height + ABOVE_FURNITURE_M)
    if faces.areas[above].sum() >= settings.min_support_m2:
        surface = dominant_surface(across, faces.areas, above, settings.max_offset_m)
    else:
        surface = dominant_surface(across, faces.areas, candidates, settings.max_offset_m)
    if surface is None:
        return kept, PlaneFit(0.0, 0.0, 0.0, 0, "kept: no surface near it")
    inliers = candidates & (np.abs(across - surface) <= INLIER_BAND_M)
    for _ in range(3):
        point, fitted = weighted_line(faces.centroids[inliers, :2], faces.areas[inliers],
                                       direction)
        distance = (faces.centroids[:, :2] - point) @ np.array([-fitted[1], fitted[0]])
        inliers = candidates & (np.abs(distance) <= INLIER_BAND_M)
    support, count = float(faces.areas[inliers].sum()), int(inliers.sum())
    cross = direction[0] * fitted[1] - direction[1] * fitted[0]
    turn = float(np.degrees(np.arctan2(cross, direction @ fitted)))
    centre = (wall.start + wall.end) / 2
    move = float((point - centre) @ np.array([fitted[1], -fitted[0]]))
    if support < settings.min_support_m2 or count < settings.min_faces:
        return kept, PlaneFit(0.0, 0.0, support, count,
                              f"kept: too little support ({support:.2f} m2, {count} faces)")
    share = support / float(faces.areas[candidates].sum())
    if share < settings.min_share:
        return kept, PlaneFit(0.0, 0.0, support, count,
                              f"kept: no clear surface (the likeliest holds {share:.0%} of the "
                              "faces near it)")
    if abs(turn) > settings.max_turn_deg or abs(move) > settings.max_offset_m:
        return kept, PlaneFit(0.0, 0.0, support, count,
                              f"kept: the surface found is {move:+.2f} m and {turn:+.1f} deg "
                              "off, outside the search window")
    if abs(move) <= settings.min_offset_m and abs(turn) <= settings.min_turn_deg:
        return kept, PlaneFit(0.0, 0.0, support, count, _ON_SURFACE.format(move, turn))
    return (point, fitted), PlaneFit(move, turn, support, count, "fitted")


def _fit_height(layout: Layout, faces: MeshFaces, settings: LayoutFitSettings, up: bool
                ) -> tuple[float, PlaneFit]:
    """The floor's (up) or the ceiling's fitted height, from faces facing into the room."""
    height = layout.floor_height if up else layout.ceiling_height
    sign = 1.0 if up else -1.0
    across = sign * (faces.centroids[:, 2] - height)
    candidates = ((faces.normals[:, 2] * sign >= np.cos(np.radians(NORMAL_TOLERANCE_DEG)))
                  & (np.abs(across) <= settings.max_offset_m))
    surface = dominant_surface(across, faces.areas, candidates, settings.max_offset_m)
    if surface is None:
        return height, PlaneFit(0.0, 0.0, 0.0, 0, "kept: no surface near it")
    inliers = candidates & (np.abs(across - surface) <= INLIER_BAND_M)
    support, count = float(faces.areas[inliers].sum()), int(inliers.sum())
    if support < settings.min_support_m2 or count < settings.min_faces:
        return height, PlaneFit(0.0, 0.0, support, count,
                                f"kept: too little support ({support:.2f} m2, {count} faces)")
    weights = faces.areas[inliers]
    move = float((across[inliers] * weights).sum() / weights.sum())
    if abs(move) <= settings.min_offset_m:
        return height, PlaneFit(0.0, 0.0, support, count, _ON_SURFACE.format(move, 0.0))
    return height + sign * move, PlaneFit(move, 0.0, support, count, "fitted")


def intersected_walls(layout: Layout, lines: list[tuple[np.ndarray, np.ndarray]],
                       floor: float, ceiling: float) -> list[Wall]:
    """The walls between the corners where consecutive fitted lines meet (an open chain's
    two ends: the old ends projected onto their lines), openings kept where they were."""
    count, closed = len(layout.walls), layout.closed
    starts, ends = [], []
    for index, wall in enumerate(layout.walls):
        previous = (index - 1) % count if closed or index > 0 else None
        following = (index + 1) % count if closed or index < count - 1 else None
        starts.append(_corner(lines, previous, index, wall.start))
        ends.append(_corner(lines, index, following, wall.end))
    return [_moved_wall(wall, start, end, floor, ceiling)
            for wall, start, end in zip(layout.walls, starts, ends)]


def _corner(lines, first: int | None, second: int | None, old: np.ndarray) -> np.ndarray:
    """Where line `first` meets line `second`; with one of them missing or the two near
    parallel, the old corner projected onto the line(s) there are (averaged)."""
    present = [lines[i] for i in (first, second) if i is not None]
    if len(present) == 2:
        (p, d), (q, e) = present
        cross = d[0] * e[1] - d[1] * e[0]
        if abs(cross) >= np.sin(np.radians(PARALLEL_DEG)):
            t = ((q - p)[0] * e[1] - (q - p)[1] * e[0]) / cross
            return p + t * d
    projections = [p + ((old - p) @ d) * d for p, d in present]
    return np.mean(projections, axis=0)


def _moved_wall(wall: Wall, start: np.ndarray, end: np.ndarray, floor: float,
                ceiling: float) -> Wall:
    """`wall` between new corners and heights, its openings where they were in the room."""
    length = np.linalg.norm(end - start)
    direction = (end - start) / length if length > 1e-12 else wall.direction
    shift = float((wall.start - start) @ direction)
    openings = [Opening(o.kind, o.u0 + shift, o.u1 + shift, o.z0, o.z1) for o in wall.openings]
    return Wall(start, end, floor, ceiling, openings)
