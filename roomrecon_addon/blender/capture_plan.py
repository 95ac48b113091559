"""The capture plan on the Blender side: line of sight through Blender's BVH tree, and the
AR-style guides (red targets with white edges, phone markers at X*, arrows along the walk).

The pipeline's capture step (blender/pipeline.py) runs the scene-free `acquire_images`,
then shows the plan with `show_guides`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import bpy
import numpy as np
from mathutils import Vector
from mathutils.bvhtree import BVHTree

from ..core.capture_plan.frame_sampling import frames_blurriness, sample_sharp_frames
from ..core.capture_plan.plan import CapturePlan, LineOfSight, PlanSettings, plan_capture
from ..core.capture_plan.photo_assignment import (Assignment, assign_photos, coverage_report,
                                                  nearest_frames)
from ..core.capture_plan.photo_localisation import Localisation, localise_photos
from ..core.errors import ScanFormatError
from ..core.formats.plain_photos import is_plain_photo_folder, read_plain_photos
from ..core.pipeline.timing import StepClock
from ..core.scan import Frame, Scan
from ..core.settings import AcquisitionSettings, ImportSettings
from ..core.simulation.capture import base_intrinsics
from ..core.triangle_mesh import TriangleMesh
from .datablocks import undone_on_error
from .scan_import import read_scan
from .scene_building import new_collection, replace_collection, roomrecon_collection

GUIDES_COLLECTION = "Capture Plan"
TARGET_RED = (0.9, 0.05, 0.05, 0.6)
PHONE_WHITE = (0.95, 0.95, 0.95, 1.0)
ARROW_CYAN = (0.0, 0.85, 0.9, 1.0)
PHONE_SIZE = (0.075, 0.155, 0.008)
#: Sight lines count as blocked when they hit something farther than this from their target
#: (m). Obstacles standing against the plane cannot be avoided by moving closer, so only
#: those farther out make a position infeasible.
SIGHT_TOLERANCE = 0.5


def bvh_line_of_sight(obstacles: TriangleMesh) -> LineOfSight | None:
    """The share of sight lines from a camera to target points that obstacles block."""
    if obstacles.face_count == 0:
        return None
    tree = BVHTree.FromPolygons([Vector(v) for v in obstacles.vertices],
                                [tuple(int(i) for i in f) for f in obstacles.faces])

    def blocked(position: np.ndarray, targets: np.ndarray) -> float:
        hits = 0
        for target in targets:
            direction = Vector(target - position)
            distance = direction.length
            location, *_ = tree.ray_cast(Vector(position), direction.normalized(),
                                         distance - SIGHT_TOLERANCE)
            hits += location is not None
        return hits / len(targets)

    return blocked


def _material(name: str, colour) -> bpy.types.Material:
    material = bpy.data.materials.get(name) or bpy.data.materials.new(name)
    material.diffuse_color = colour
    return material


def _object(name: str, vertices, faces, collection, material) -> bpy.types.Object:
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([tuple(v) for v in vertices], [], faces)
    mesh.materials.append(material)
    obj = bpy.data.objects.new(name, mesh)
    collection.objects.link(obj)
    return obj


def _phone(position, view, up) -> tuple[np.ndarray, list]:
    """A thin box at `position`, its screen facing away from `view`, its long side on `up`."""
    right = np.cross(view, up)
    right /= np.linalg.norm(right)
    up = np.cross(right, view)
    w, h, d = (s / 2 for s in PHONE_SIZE)
    corners = [position + right * x * w + up * y * h + view * z * d
               for z in (-1, 1) for y in (-1, 1) for x in (-1, 1)]
    faces = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]]
    return np.array(corners), faces


def _arrow(start: np.ndarray, end: np.ndarray, width: float = 0.03) -> tuple[np.ndarray, list]:
    """A flat arrow on the floor plane of `start`-`end` (at their heights), head at `end`."""
    along = end - start
    length = np.linalg.norm(along)
    along /= length
    side = np.cross(along, [0.0, 0.0, 1.0])
    side = side / np.linalg.norm(side) if np.linalg.norm(side) > 1e-6 else np.array([1.0, 0, 0])
    neck = end - along * min(0.25, length / 3)
    vertices = [start + side * width, start - side * width, neck - side * width,
                neck + side * width, neck + side * width * 3, neck - side * width * 3, end]
    return np.array(vertices), [[0, 1, 2, 3], [4, 5, 6]]


def build_guides(scene: bpy.types.Scene, plan: CapturePlan) -> bpy.types.Collection:
    """Targets (red quads with white edges), phone markers at X*, arrows between targets."""
    collection = new_collection(scene, GUIDES_COLLECTION, roomrecon_collection(scene))
    red, white, cyan = (_material("RR target", TARGET_RED), _material("RR phone", PHONE_WHITE),
                        _material("RR arrow", ARROW_CYAN))
    previous = None
    for number, subplane in enumerate(plan.subplanes):
        lifted = subplane.corners - subplane.view_direction * 0.01
        target = _object(f"Target_{number:02d}", lifted, [[0, 1, 2, 3]], collection, red)
        target.show_wire = True
        target["rr_subplane"] = number
        target["rr_plane"] = subplane.plane
        target["rr_captured"] = False
        target["rr_flags"] = ",".join(subplane.flags)
        vertices, faces = _phone(subplane.position, subplane.view_direction, subplane.up)
        _object(f"Phone_{number:02d}", vertices, faces, collection, white)["rr_subplane"] = number
        if previous is not None and np.linalg.norm(subplane.position - previous) > 0.05:
            vertices, faces = _arrow(previous, subplane.position)
            _object(f"Arrow_{number:02d}", vertices, faces, collection, cyan)
        previous = subplane.position
    return collection


def mark_captured(target: bpy.types.Object, captured: bool = True) -> None:
    """A captured target shows the wall's natural colour: its red quad is hidden."""
    target["rr_captured"] = captured
    target.hide_viewport = captured


def guides_collection() -> bpy.types.Collection | None:
    return bpy.data.collections.get(GUIDES_COLLECTION)


def set_guides_visible(visible: bool) -> None:
    """Show or hide the whole capture-plan collection."""
    collection = guides_collection()
    if collection is not None:
        collection.hide_viewport = not visible


def scan_capture_plan(scan: Scan, settings: PlanSettings,
                      obstacles: TriangleMesh | None = None) -> CapturePlan:
    """The capture plan for the scan's layout (no bpy calls: it may run in a worker)."""
    start = scan.frames[0].camera_center if scan.frames else None
    line_of_sight = bvh_line_of_sight(obstacles) if obstacles is not None else None
    return plan_capture(scan.layout, scan.k_average() if scan.frames else _default_camera(),
                        settings, line_of_sight, start)


def show_guides(scene: bpy.types.Scene, plan: CapturePlan) -> None:
    """The plan's guides in the scene, replacing old ones (left as they were on failure)."""
    old = guides_collection()
    with undone_on_error():
        new = build_guides(scene, plan)
    replace_collection(old, new, GUIDES_COLLECTION)


def _default_camera():
    """A phone camera (64 degrees across) for layout-only scans without frames."""
    return base_intrinsics(1920, 1440, 64.0)


@dataclass
class AcquisitionResult:
    """Everything texture image acquisition decided."""

    plan: CapturePlan
    blurriness: list[float]
    sampled: list[int]
    recaptured: list[Frame]
    recaptured_blurriness: list[float]
    assignments: list[Assignment]
    coverage: dict
    source: str
    #: Plain photos (no poses) localised against the scan; empty for posed photos.
    localisations: list[Localisation] = field(default_factory=list)

    def localisation_summary(self) -> list[dict]:
        """The report's entry per plain photo: localised or not, and why."""
        return [localisation.summary() for localisation in self.localisations]


def acquire_images(scan: Scan, settings: AcquisitionSettings, clock: StepClock,
                   obstacles: TriangleMesh | None = None, photos: Path | None = None,
                   progress: Callable[[float, str], None] = lambda f, t: None
                   ) -> AcquisitionResult:
    """Blurriness and C_sampled, the capture plan, and C_recaptured: every one of the user's
    photos (the plan reports which sub-planes they cover), or else the sharp scan frame
    nearest each sub-plane's planned camera. A folder of plain images (no poses) is localised
    against C_sampled first; the photos that cannot be placed are reported and left out.
    No bpy calls: the Texture operator runs it in its worker, leaving the scene's guides
    alone."""
    with clock.step("blur"):
        blurriness = frames_blurriness(scan.frames, lambda count, frame: progress(
            0.5 * count / len(scan.frames), f"Blurriness of {frame.name}"))
        sampled = sample_sharp_frames(scan.frames, blurriness, settings.sampling())
    with clock.step("capture_plan"):
        plan = scan_capture_plan(scan, settings.plan(), obstacles)
    localisations = []
    if photos is not None and is_plain_photo_folder(photos):
        with clock.step("localisation"):
            localisations = _localised(photos, [scan.frames[i] for i in sampled], progress)
    progress(0.6, "Assigning photos")
    if photos is not None:
        candidates = ([entry.frame for entry in localisations if entry.frame is not None]
                      if localisations else read_scan(photos, ImportSettings()).frames)
        candidate_blur = frames_blurriness(candidates)
        assignments = assign_photos(plan, candidates, candidate_blur, settings.assignment())
        chosen, source = list(range(len(candidates))), str(photos)
    else:
        candidates, candidate_blur = scan.frames, blurriness
        assignments = nearest_frames(plan, candidates, candidate_blur, settings.assignment())
        chosen = sorted({a.frame for a in assignments if a.frame is not None})
        source = "scan frames"
    return AcquisitionResult(plan, blurriness, sampled, [candidates[i] for i in chosen],
                             [candidate_blur[i] for i in chosen], assignments,
                             coverage_report(plan, assignments, candidates), source,
                             localisations)


def _localised(folder: Path, references: list[Frame],
               progress: Callable[[float, str], None]) -> list[Localisation]:
    """The folder's plain photos localised against the scan's sharp frames; an error naming
    the folder when none could be."""
    photos = read_plain_photos(folder)
    localisations = localise_photos(
        photos, references, progress=lambda f, text: progress(0.5 + 0.1 * f, text))
    if not any(entry.frame is not None for entry in localisations):
        raise ScanFormatError(folder, f"none of its {len(photos)} photos could be placed in "
                                      f"the scan ({photos[0].name}: "
                                      f"{localisations[0].reason})")
    return localisations
