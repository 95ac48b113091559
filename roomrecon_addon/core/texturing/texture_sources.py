"""Where M_textured's texture came from: per plane, the share of its area textured from the
photos, from scan frames and left for post-texturing; and per photo, whether it was used and
why not."""

from __future__ import annotations

import numpy as np

from ..scan import Frame
from ..triangle_mesh import TriangleMesh
from .mrf import NONE
from .views import Candidates

PHOTO, SCAN, UNTEXTURED = "photo", "scan", "untextured"
#: The part of the untextured share whose view saw furniture in front of it.
HIDDEN = "hidden_by_objects"


def plane_sources(mesh: TriangleMesh, labels: np.ndarray, photo_count: int,
                  part_name, hidden_m2: np.ndarray | None = None) -> dict[str, dict[str, float]]:
    """Per part of M_combined (`part_name(semantic label)`: wall_00.., floor, ceiling,
    objects), the area shares textured from photos (views below `photo_count`), from scan
    frames (the views after them) and untextured, with the part's area (m2). `hidden_m2`
    (F,) is the area of each face its view saw something in front of: untextured too, and
    also reported on its own as hidden_by_objects."""
    areas = mesh.face_areas()
    hidden = np.zeros(len(areas)) if hidden_m2 is None else np.minimum(hidden_m2, areas)
    semantic = mesh.labels if mesh.labels is not None else np.zeros(mesh.face_count, int)
    source = np.where(labels == NONE, 2, np.where(labels - 1 < photo_count, 0, 1))
    report = {}
    for label in np.unique(semantic):
        inside = semantic == label
        total = max(float(areas[inside].sum()), 1e-12)
        shares = np.bincount(source[inside], weights=areas[inside] - hidden[inside],
                             minlength=3) / total
        hidden_share = float(hidden[inside].sum()) / total
        shares[2] += hidden_share
        report[part_name(int(label))] = {PHOTO: round(float(shares[0]), 4),
                                         SCAN: round(float(shares[1]), 4),
                                         UNTEXTURED: round(float(shares[2]), 4),
                                         HIDDEN: round(hidden_share, 4),
                                         "area_m2": round(float(areas[inside].sum()), 3)}
    return report


def photo_usage(photos: list[Frame], candidates: Candidates, labels: np.ndarray,
                pose_changes: list[dict], contradicted: np.ndarray | None = None
                ) -> list[dict]:
    """Per photo: how many faces it textures, and when none, why (it sees no face within
    the view angle, or sharper views won every face it sees); with its pose refinement, and
    for a photo checked against the scan's colours (`contradicted`, per photo, -1 where not
    checked) the faces the scan contradicted."""
    seen = np.bincount(candidates.views, minlength=len(photos))
    textured = np.bincount(labels[labels != NONE] - 1, minlength=len(photos))
    refinement = {change["photo"]: change for change in pose_changes}
    usage = []
    for index, photo in enumerate(photos):
        entry = {"photo": photo.name, "faces_seen": int(seen[index]),
                 "faces_textured": int(textured[index]), "used": bool(textured[index])}
        if not seen[index]:
            entry["reason"] = "it sees no face of the room within the view angle, unoccluded"
        elif not textured[index]:
            entry["reason"] = "other views won every face it sees"
        if contradicted is not None and contradicted[index] >= 0:
            entry["faces_contradicted_by_scan"] = int(contradicted[index])
        change = refinement.get(photo.name)
        if change is not None:
            entry["pose_refinement"] = change["status"]
            if change.get("reason"):
                entry["pose_reason"] = change["reason"]
        usage.append(entry)
    return usage


def source_lines(sources: dict[str, dict[str, float]]) -> list[str]:
    """One line per plane for the UI: its photo, scan and empty shares (objects left out),
    and how much of the empty share furniture hid from the views that saw the plane."""
    lines = []
    for name, shares in sources.items():
        if name == "objects":
            continue
        line = (f"{name}: photos {100 * shares[PHOTO]:.0f}%, scan {100 * shares[SCAN]:.0f}%, "
                f"empty {100 * shares[UNTEXTURED]:.0f}%")
        if shares.get(HIDDEN, 0.0) >= 0.0005:
            line += f" ({100 * shares[HIDDEN]:.1f}% hidden by furniture)"
        lines.append(line)
    return lines
