"""capture_plan.json: a capture plan written to and read from a file."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..formats.jsondoc import write_json
from .targets import CapturePlan, SubPlane


def plan_document(plan: CapturePlan) -> dict:
    """capture_plan.json: the sub-planes in walking order (Blender world, metres)."""
    return {"format": "roomrecon-capture-plan", "version": 1, "fov_deg": list(plan.fov_deg),
            "walk_length_m": plan.walk_length_m,
            "subplanes": [{"index": number, "plane": s.plane, "extent_m": list(s.extent),
                           "rectangle": s.corners.tolist(), "position": s.position.tolist(),
                           "view_direction": s.view_direction.tolist(), "up": s.up.tolist(),
                           "distance_m": s.distance, "fov_deg": list(s.fov_deg),
                           "flags": list(s.flags),
                           "region": None if s.region is None else s.region.tolist()}
                          for number, s in enumerate(plan.subplanes)]}


def write_plan(plan: CapturePlan, path: Path) -> None:
    """Write capture_plan.json."""
    write_json(path, plan_document(plan))


def read_plan(path: Path) -> CapturePlan:
    """Read a capture_plan.json written by write_plan."""
    from ..formats.jsondoc import load_json, malformed_as_format_error, require

    document = load_json(path)
    with malformed_as_format_error(path, "capture plan"):
        subplanes = [SubPlane(e["plane"], tuple(e["extent_m"]), np.array(e["rectangle"], float),
                              np.array(e["position"], float), np.array(e["view_direction"], float),
                              np.array(e["up"], float), float(e["distance_m"]),
                              tuple(e["fov_deg"]), list(e.get("flags", [])),
                              None if e.get("region") is None else np.array(e["region"], float))
                     for e in require(document, "subplanes", path, list)]
        return CapturePlan(subplanes, tuple(document.get("fov_deg", (0.0, 0.0))),
                           float(document.get("walk_length_m", 0.0)))
