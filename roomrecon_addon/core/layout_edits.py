"""A layout as the user corrected it in Blender: walls moved or turned, floor or ceiling
raised or lowered. Each wall keeps its place in the loop; its line is taken from the edited
wall and the corners re-meet where neighbouring lines cross, so one moved wall drags its
two corners along, as in a floor-plan editor."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .errors import LayoutError
from .layout import Layout, MIN_WALL_LENGTH, validate_layout
from .mesh_processing.layout_fit import intersected_walls


def edited_layout(layout: Layout, bottoms: list[np.ndarray], floor_height: float,
                  ceiling_height: float, source: str = "the edited layout") -> Layout:
    """`layout` with wall i on the line through `bottoms[i]` ((2, 2): its edited first and
    second bottom corners, x, y) and the given heights; the same walls, order and
    openings."""
    if len(bottoms) != len(layout.walls):
        raise LayoutError(source, f"{len(bottoms)} wall objects for the layout's "
                                  f"{len(layout.walls)} walls: walls can be moved and turned, "
                                  "not added or deleted")
    lines = []
    for index, bottom in enumerate(bottoms):
        start, end = np.asarray(bottom, dtype=float)[:, :2]
        length = float(np.linalg.norm(end - start))
        if length < MIN_WALL_LENGTH:
            raise LayoutError(source, f"wall {index} has zero length")
        lines.append((start, (end - start) / length))
    walls = intersected_walls(layout, lines, float(floor_height), float(ceiling_height))
    edited = replace(layout, walls=walls, floor_height=float(floor_height),
                     ceiling_height=float(ceiling_height))
    validate_layout(edited, source)
    for index, (new, old) in enumerate(zip(walls, layout.walls)):
        if new.direction @ old.direction < 0:
            raise LayoutError(source, f"wall {index} would turn round: its neighbours cross "
                                      "beyond it")
    return edited
