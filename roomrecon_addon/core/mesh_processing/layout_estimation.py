"""Layout estimation: a room layout from the scanned surface alone, for scans that bring none.

Most captures (nerfstudio, ScanNet, 7-Scenes, an ARKit export without annotation) come without
a layout. The floor and the ceiling are the lowest and the highest strong horizontal surfaces
around the cameras. Walls are the vertical surfaces that reach the ceiling, found above the
furniture: the faces' normal directions (no Manhattan assumption) and, per direction, their
distances along it give candidate planes, each fitted robustly and cut into the spans the
scan covers. Walls follow each other where one's line meets the next one's near both their
ends, walking clockwise with the room on the right: every such loop is looked at, and the one
around the most cameras is the room (a wall found twice, at two slightly different angles,
cannot break it). With no loop, a minimum-cost assignment of successors gives the longest
chain, an open room that ends where its walls end.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import RoomReconError
from ..layout import Layout, Wall, signed_area, validate_layout
from ..layout_geometry import point_in_polygon
from ..pipeline.lazy_import import lazy_module
from ..triangle_mesh import TriangleMesh
from .surface_fit import BIN_M, INLIER_BAND_M, MeshFaces, weighted_line

optimize = lazy_module("scipy.optimize", "scipy")

ESTIMATED_SOURCE = "estimated from the scan"
#: What a user can do when no layout can be estimated.
GIVE_A_LAYOUT = "give a layout file: batch/run.py --layout FILE, or the Layout file in Import"
#: A face this close to vertical (or horizontal) counts as a wall (or floor, ceiling) face.
VERTICAL_NZ = 0.3
HORIZONTAL_NZ = np.cos(np.radians(20.0))
#: Faces of one wall lean from its mean normal by at most this much.
NORMAL_TOLERANCE_DEG = 20.0
#: Planes closer than this in direction and offset are one.
SAME_DIRECTION_DEG = 10.0
SAME_OFFSET_M = 0.10
#: Cells along a wall line, for the spans the scan covers and the reach to the ceiling.
SPAN_CELL_M = 0.05
#: How far behind a plane a larger surface makes it furniture in front of a wall.
BEHIND_M = 3.0
#: Consecutive walls closer to parallel than this do not meet in a corner.
MIN_CORNER_DEG = 20.0
#: Cost of a wall with no successor: an open end of the room.
OPEN_END_COST_M = 3.0
#: The most wall loops looked at: candidate walls meet only near their ends, so a room has a
#: handful; this only bounds a pathological mesh.
MAX_LOOPS = 10_000


@dataclass(frozen=True)
class LayoutEstimationSettings:
    """What counts as a wall, and how far apart two walls may end and still meet."""

    #: A wall's surface above the furniture must cover this much.
    min_wall_area_m2: float = 0.3
    #: ...and span this length along its line.
    min_wall_length_m: float = 0.3
    #: A gap wider than this along a line splits it into two walls.
    max_span_gap_m: float = 2.0
    #: A wall's observed end may stop short of its corner by this much (occlusion, noise)...
    max_corner_gap_m: float = 2.0
    #: ...or run past it by this much (the fused surface bulges round the corner).
    max_overshoot_m: float = 0.15
    #: Wall faces are looked for above this height over the floor, where furniture rarely
    #: stands (lower for low rooms: at most 40 % of the room height).
    above_furniture_m: float = 1.0
    #: A wall reaches the ceiling: this much of its surface lies in the band below it.
    min_ceiling_reach_m2: float = 0.05
    ceiling_band_m: float = 0.5
    #: A faint wall, which the scan barely shows (looked at briefly, or only low down), has
    #: at least this much surface, and this much near the ceiling; it only closes a room
    #: that the clear walls leave open.
    min_faint_area_m2: float = 0.05
    min_faint_reach_m2: float = 0.01


@dataclass(frozen=True)
class WallCandidate:
    """A vertical plane the scan shows: a line (point, unit direction with the room on its
    right) and the span [a, b] along it that the scan covers, with the area supporting it."""

    point: np.ndarray
    direction: np.ndarray
    span: tuple[float, float]
    area: float
    faint: bool = False

    @property
    def normal(self) -> np.ndarray:
        """The unit normal (x, y) pointing into the room."""
        return np.array([self.direction[1], -self.direction[0]])

    @property
    def start(self) -> np.ndarray:
        return self.point + self.span[0] * self.direction

    @property
    def end(self) -> np.ndarray:
        return self.point + self.span[1] * self.direction


def estimate_layout(mesh: TriangleMesh, camera_positions: np.ndarray,
                    settings: LayoutEstimationSettings = LayoutEstimationSettings(),
                    source: str = "scan") -> Layout:
    """The room layout that `mesh` (M_original) shows around `camera_positions` (N, 3): its
    floor and ceiling heights and a clockwise loop (or open chain) of walls."""
    faces = MeshFaces.of(mesh)
    cameras = np.asarray(camera_positions, dtype=float).reshape(-1, 3)
    floor, ceiling = estimate_heights(faces, cameras, source)
    candidates = wall_candidates(faces, floor, ceiling, settings)
    if len(candidates) < 3:
        raise RoomReconError(f"{source}: found {len(candidates)} wall(s) in the scan; a "
                             f"layout needs at least 3 ({GIVE_A_LAYOUT})")
    corners, closed = room_outline(candidates, cameras[:, :2], settings)
    if len(corners) < (3 if closed else 4):
        raise RoomReconError(f"{source}: the walls found in the scan do not bound a room "
                             f"({GIVE_A_LAYOUT})")
    walls = [Wall(corners[i].copy(), corners[(i + 1) % len(corners)].copy(), floor, ceiling)
             for i in range(len(corners) if closed else len(corners) - 1)]
    layout = Layout(walls, floor, ceiling, source=ESTIMATED_SOURCE)
    validate_layout(layout, source)
    return layout


def estimate_heights(faces: MeshFaces, cameras: np.ndarray, source: str = "scan"
                     ) -> tuple[float, float]:
    """The floor's and the ceiling's heights: the lowest strong up-facing surface below the
    cameras and the highest strong down-facing one above them (a table top is a weaker,
    higher up-facing surface)."""
    heights = faces.centroids[:, 2]
    low, high = (cameras[:, 2].min(), cameras[:, 2].max()) if len(cameras) else \
        (np.inf, -np.inf)
    floor = _extreme_surface(heights, faces.areas,
                             (faces.normals[:, 2] > HORIZONTAL_NZ) & (heights < low), lowest=True)
    ceiling = _extreme_surface(heights, faces.areas,
                               (faces.normals[:, 2] < -HORIZONTAL_NZ) & (heights > high),
                               lowest=False)
    if floor is None:
        raise RoomReconError(f"{source}: no floor found in the scan below its cameras")
    if ceiling is None:
        vertical = np.abs(faces.normals[:, 2]) < VERTICAL_NZ
        ceiling = float(np.percentile(heights[vertical], 99.5)) if vertical.any() else None
    if ceiling is None or ceiling - floor < 1.0:
        raise RoomReconError(f"{source}: no ceiling found in the scan above its cameras")
    return floor, ceiling


def _extreme_surface(heights: np.ndarray, areas: np.ndarray, candidates: np.ndarray,
                     lowest: bool, strong_share: float = 0.3) -> float | None:
    """The height of the lowest (or highest) horizontal surface holding at least
    `strong_share` of the largest one's area, refined to its faces' weighted mean."""
    if areas[candidates].sum() <= 0:
        return None
    z, weights = heights[candidates], areas[candidates]
    edges = np.arange(z.min() - BIN_M, z.max() + 2 * BIN_M, BIN_M)
    histogram, _ = np.histogram(z, bins=edges, weights=weights)
    smoothed = np.convolve(histogram, np.ones(3))[1:-1]
    strong = np.flatnonzero((smoothed >= strong_share * smoothed.max()) & (histogram > 0))
    peak = strong[0] if lowest else strong[-1]
    while 0 < peak < len(smoothed) - 1 and smoothed[peak + (1 if lowest else -1)] > smoothed[peak]:
        peak += 1 if lowest else -1
    centre = (edges[peak] + edges[peak + 1]) / 2
    near = np.abs(z - centre) <= INLIER_BAND_M
    return float((z[near] * weights[near]).sum() / weights[near].sum())


def wall_candidates(faces: MeshFaces, floor: float, ceiling: float,
                    settings: LayoutEstimationSettings = LayoutEstimationSettings()
                    ) -> list[WallCandidate]:
    """The vertical planes that reach the ceiling, each cut into the spans the scan covers."""
    vertical = ((np.abs(faces.normals[:, 2]) < VERTICAL_NZ)
                & (faces.centroids[:, 2] > floor + 0.05) & (faces.centroids[:, 2] < ceiling - 0.05))
    if not vertical.any():
        return []
    faces = faces.subset(vertical)
    azimuth = np.degrees(np.arctan2(faces.normals[:, 1], faces.normals[:, 0]))
    candidates = []
    for angle in _direction_peaks(azimuth, faces.areas, settings.min_faint_area_m2):
        facing = faces.subset(_angle_between(azimuth, angle) <= NORMAL_TOLERANCE_DEG)
        for line in _planes_along(facing, angle, settings.min_faint_area_m2):
            candidates += _spans(line, facing, ceiling, settings)
    return _distinct(candidates)


def _distinct(candidates: list[WallCandidate]) -> list[WallCandidate]:
    """The candidates without those that another, larger one already covers (one wall
    found again from a neighbouring normal direction)."""
    kept: list[WallCandidate] = []
    for candidate in sorted(candidates, key=lambda c: (c.faint, -c.area)):
        if not any(_same_wall(candidate, other) for other in kept):
            kept.append(candidate)
    return kept


def _same_wall(first: WallCandidate, second: WallCandidate) -> bool:
    """Whether two candidates face the same way, lie on nearly one line and overlap."""
    if first.direction @ second.direction < np.cos(np.radians(SAME_DIRECTION_DEG)):
        return False
    middle = (first.start + first.end) / 2
    if abs((middle - second.point) @ second.normal) > SAME_OFFSET_M:
        return False
    ends = [(p - second.point) @ second.direction for p in (first.start, first.end)]
    return min(ends) < second.span[1] and max(ends) > second.span[0]


def _direction_peaks(azimuth: np.ndarray, areas: np.ndarray, min_area: float) -> list[float]:
    """The normal directions (degrees) that hold at least `min_area` of wall faces: peaks of
    the area-weighted azimuth histogram, at least SAME_DIRECTION_DEG apart."""
    histogram, _ = np.histogram(azimuth, bins=360, range=(-180, 180), weights=areas)
    window = np.ones(2 * int(SAME_DIRECTION_DEG) + 1)
    mass = np.convolve(np.r_[histogram[-10:], histogram, histogram[:10]], window, "valid")
    smoothed = np.convolve(np.r_[histogram[-2:], histogram, histogram[:2]], np.ones(5), "valid")
    peaks = []
    for index in np.argsort(-smoothed):
        angle = index - 179.5
        if mass[index] < min_area or smoothed[index] < smoothed[index - 1] \
                or smoothed[index] < smoothed[(index + 1) % 360]:
            continue
        if all(_angle_between(angle, other) > SAME_DIRECTION_DEG for other in peaks):
            peaks.append(float(angle))
    return peaks


def _angle_between(a, b):
    """The absolute difference of two angles in degrees, in [0, 180]."""
    return np.abs((np.asarray(a) - b + 180.0) % 360.0 - 180.0)


def _planes_along(facing: MeshFaces, angle: float, min_area: float
                  ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The planes among the faces facing `angle`: peaks of their offsets along it, each
    refitted as a line; returned as (point, direction, inlier mask)."""
    normal = np.array([np.cos(np.radians(angle)), np.sin(np.radians(angle))])
    points = facing.centroids[:, :2]
    offsets = points @ normal
    edges = np.arange(offsets.min() - BIN_M, offsets.max() + 2 * BIN_M, BIN_M)
    histogram, _ = np.histogram(offsets, bins=edges, weights=facing.areas)
    smoothed = np.convolve(histogram, np.ones(3))[1:-1]
    lines, taken = [], []
    padded = np.r_[0.0, smoothed, 0.0]
    for index in np.argsort(-smoothed):
        if smoothed[index] < min_area:
            break
        if padded[index + 1] < max(padded[index], padded[index + 2]):
            continue
        offset = (edges[index] + edges[index + 1]) / 2
        if any(abs(offset - other) < SAME_OFFSET_M for other in taken):
            continue
        taken.append(offset)
        inliers = np.abs(offsets - offset) <= INLIER_BAND_M
        direction = np.array([-normal[1], normal[0]])
        for _ in range(3):
            point, direction = weighted_line(points[inliers], facing.areas[inliers], direction)
            inliers = np.abs((points - point) @ np.array([direction[1], -direction[0]])) \
                <= INLIER_BAND_M
        if facing.areas[inliers].sum() >= min_area:
            lines.append((point, direction, inliers))
    return lines


def _spans(line, facing: MeshFaces, ceiling: float, settings: LayoutEstimationSettings
           ) -> list[WallCandidate]:
    """The stretches of a plane that the scan covers with no gap wider than max_span_gap_m
    and that are walls: long and large enough, reaching up to the ceiling, and with no
    larger surface facing the same way behind them (furniture has the wall behind it)."""
    point, direction, inliers = line
    along = (facing.centroids[inliers, :2] - point) @ direction
    cells = np.floor((along - along.min()) / SPAN_CELL_M).astype(int)
    covered = np.bincount(cells) > 0
    areas = np.bincount(cells, weights=facing.areas[inliers], minlength=len(covered))
    near_ceiling = facing.centroids[inliers, 2] > ceiling - settings.ceiling_band_m
    reach = np.bincount(cells[near_ceiling], weights=facing.areas[inliers][near_ceiling],
                        minlength=len(covered))
    spans = []
    for lo, hi in _runs(covered, int(round(settings.max_span_gap_m / SPAN_CELL_M))):
        inside = (cells >= lo) & (cells < hi)
        span = (float(along[inside].min()), float(along[inside].max()))
        area, reaching = float(areas[lo:hi].sum()), float(reach[lo:hi].sum())
        if (span[1] - span[0] < settings.min_wall_length_m
                or area < settings.min_faint_area_m2 or reaching < settings.min_faint_reach_m2
                or _area_behind(facing, point, direction, span) >= area):
            continue
        clear = area >= settings.min_wall_area_m2 and reaching >= settings.min_ceiling_reach_m2
        spans.append(WallCandidate(point, direction, span, area, faint=not clear))
    return spans


def _area_behind(facing: MeshFaces, point: np.ndarray, direction: np.ndarray,
                 span: tuple[float, float]) -> float:
    """The area of the faces (facing the same way) up to BEHIND_M behind a stretch of a
    plane."""
    offset = facing.centroids[:, :2] - point
    along, across = offset @ direction, offset @ np.array([direction[1], -direction[0]])
    behind = ((along > span[0]) & (along < span[1]) & (across < -SAME_OFFSET_M)
              & (across > -BEHIND_M))
    return float(facing.areas[behind].sum())


def _runs(covered: np.ndarray, max_gap: int) -> list[tuple[int, int]]:
    """The [lo, hi) runs of covered cells, bridging gaps of at most `max_gap` cells."""
    indices = np.flatnonzero(covered)
    breaks = np.flatnonzero(np.diff(indices) > max_gap + 1)
    starts = np.r_[indices[0], indices[breaks + 1]]
    ends = np.r_[indices[breaks], indices[-1]] + 1
    return list(zip(starts.tolist(), ends.tolist()))


def room_outline(walls: list[WallCandidate], cameras: np.ndarray,
                 settings: LayoutEstimationSettings = LayoutEstimationSettings()
                 ) -> tuple[np.ndarray, bool]:
    """The room's corners, clockwise from above, and whether they close: the loop of clear
    walls that holds the most cameras (the largest of those); else the longest chain of
    them closed by one faint wall; else that chain open, its two ends where its end walls'
    spans end."""
    clear = [i for i, wall in enumerate(walls) if not wall.faint]
    outlines = [_corners(walls, loop, True) for loop in _wall_loops(walls, clear, settings)]
    outlines = [c for c in outlines if len(c) >= 3 and signed_area(c) < 0]
    if outlines:
        return max(outlines, key=lambda c: (_cameras_inside(c, cameras), -signed_area(c))), True
    _, chains = _loops_and_chains(_successors(walls, clear, settings), clear)
    if not chains:
        return np.zeros((0, 2)), False
    chain = max(chains, key=lambda c: sum(walls[i].span[1] - walls[i].span[0] for i in c))
    closing = _closing_wall(walls, chain, settings)
    if closing is not None:
        corners = _corners(walls, chain + [closing], True)
        if signed_area(corners) < 0:
            return corners, True
    return _corners(walls, chain, False), False


def _wall_loops(walls: list[WallCandidate], among: list[int],
                settings: LayoutEstimationSettings, limit: int = MAX_LOOPS) -> list[list[int]]:
    """Every loop of the walls `among` in which each wall's line meets the next one's near
    both their ends (a finite `_junction_cost`), each once, from its smallest wall; at most
    `limit` of them, found within 20 `limit` steps of the walk."""
    following = {i: [j for j in among if j != i
                     and np.isfinite(_junction_cost(walls[i], walls[j], settings))]
                 for i in among}
    loops: list[list[int]] = []
    steps = 0
    for start in sorted(among):
        stack = [(start, [start])]
        while stack and len(loops) < limit and steps < 20 * limit:
            node, path = stack.pop()
            steps += 1
            for after in following[node]:
                if after == start and len(path) >= 3:
                    loops.append(path)
                elif after > start and after not in path:
                    stack.append((after, path + [after]))
    return loops[:limit]


def _closing_wall(walls: list[WallCandidate], chain: list[int],
                  settings: LayoutEstimationSettings) -> int | None:
    """The faint wall that joins the chain's last wall to its first at the least cost."""
    costs = {index: _junction_cost(walls[chain[-1]], wall, settings)
             + _junction_cost(wall, walls[chain[0]], settings)
             for index, wall in enumerate(walls) if wall.faint}
    finite = {index: cost for index, cost in costs.items() if np.isfinite(cost)}
    return min(finite, key=finite.get) if finite else None


def _successors(walls: list[WallCandidate], among: list[int],
                settings: LayoutEstimationSettings) -> dict[int, int]:
    """Each wall's next wall clockwise, among the walls `among`: a minimum-cost one-to-one
    assignment over the pairs whose lines meet near the end of the first and the start of
    the second, where leaving a wall without a successor costs OPEN_END_COST_M."""
    count = len(among)
    cost = np.full((count, 2 * count), np.inf)
    cost[:, count:] = np.where(np.eye(count, dtype=bool), OPEN_END_COST_M, np.inf)
    for row, i in enumerate(among):
        for column, j in enumerate(among):
            if i != j:
                cost[row, column] = _junction_cost(walls[i], walls[j], settings)
    rows, columns = optimize.linear_sum_assignment(np.where(np.isfinite(cost), cost, 1e9))
    return {among[row]: among[column] for row, column in zip(rows, columns)
            if column < count and np.isfinite(cost[row, column])}


def _junction_cost(first: WallCandidate, second: WallCandidate,
                   settings: LayoutEstimationSettings) -> float:
    """How far (m) the two walls stop short of the corner where their lines meet, or inf
    when they cannot meet there (near parallel, overshooting, too far)."""
    corner = _intersection(first, second)
    if corner is None:
        return np.inf
    short_of_end = (corner - first.point) @ first.direction - first.span[1]
    short_of_start = second.span[0] - (corner - second.point) @ second.direction
    gaps = np.array([short_of_end, short_of_start])
    if gaps.min() < -settings.max_overshoot_m or gaps.max() > settings.max_corner_gap_m:
        return np.inf
    return float(np.clip(gaps, 0.0, None).sum())


def _intersection(first: WallCandidate, second: WallCandidate) -> np.ndarray | None:
    """Where the two walls' lines meet; None when they are within MIN_CORNER_DEG of parallel."""
    d, e = first.direction, second.direction
    cross = d[0] * e[1] - d[1] * e[0]
    if abs(cross) < np.sin(np.radians(MIN_CORNER_DEG)):
        return None
    offset = second.point - first.point
    return first.point + (offset[0] * e[1] - offset[1] * e[0]) / cross * d


def _loops_and_chains(successors: dict[int, int], nodes: list[int]
                      ) -> tuple[list[list[int]], list[list[int]]]:
    """The successor graph over `nodes` split into loops and open chains (each from its
    first wall; a wall on its own is a chain of one)."""
    predecessors = {j: i for i, j in successors.items()}
    nodes = set(nodes)
    seen, loops, chains = set(), [], []
    for head in sorted(n for n in nodes if n not in predecessors):
        chain = [head]
        while chain[-1] in successors:
            chain.append(successors[chain[-1]])
        chains.append(chain)
        seen.update(chain)
    for node in sorted(nodes - seen):
        if node in seen:
            continue
        loop = [node]
        while successors[loop[-1]] != node:
            loop.append(successors[loop[-1]])
        loops.append(loop)
        seen.update(loop)
    return loops, chains


def _corners(walls: list[WallCandidate], order: list[int], closed: bool) -> np.ndarray:
    """The corners between consecutive walls of `order`: where their lines meet; an open
    chain also gets its first wall's start and its last wall's end."""
    pairs = zip(order, order[1:] + order[:1]) if closed else zip(order, order[1:])
    corners = [_intersection(walls[i], walls[j]) for i, j in pairs]
    if closed:
        return np.array(corners[-1:] + corners[:-1])
    return np.array([walls[order[0]].start, *corners, walls[order[-1]].end])


def _cameras_inside(corners: np.ndarray, cameras: np.ndarray) -> int:
    """How many camera positions (x, y) the polygon holds."""
    return int(point_in_polygon(cameras, corners).sum()) if len(cameras) else 0
