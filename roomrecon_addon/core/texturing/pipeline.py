"""The texturing step, one function for the operators and batch mode: the method's photos,
their pose refinement, view selection, chart alignment (seamlesstex), the atlas and seam
leveling; or, for colormapopt, Open3D's colour map optimisation baked into an atlas; or, for
planeopt, texels on the layout planes optimised jointly with the camera poses.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from typing import Callable

import numpy as np

from ..errors import RoomReconError
from ..layout import Layout
from ..plane_frames import wall_plane_name
from ..pipeline.progress import Progress
from ..pipeline.timing import StepClock
from ..scan import Frame
from ..settings import TexturingSettings
from ..triangle_mesh import TriangleMesh
from .atlas import TextureAtlas, build_atlas
from .texel_visibility import hidden_face_areas, hidden_texels
from .borrowed_depth import with_borrowed_depth
from .exposure import (ExposureGains, ExposureSettings, compensated_images, reduced_rgb,
                       view_gains)
from .gap_filling import fill_gaps
from .texture_sources import photo_usage, plane_sources
from .view_selection import SelectionSettings, ViewSelection, select_among
from .views import Candidates, RayBlocked, ViewSettings, read_rgb8_images, view_candidates



@dataclass
class TexturingResult:
    """M_textured's geometry and atlas, the photos it used and what was changed on the way."""

    method: str
    mesh: TriangleMesh
    atlas: TextureAtlas
    frames: list[Frame]
    selection: ViewSelection | None = None
    pose_changes: list[dict] = field(default_factory=list)
    timings_ms: dict = field(default_factory=dict)
    seam_leveling: dict = field(default_factory=dict)
    #: frames[:photo_count] are the method's photos; those after them, scan frames that
    #: texture what the photos miss (None: all are photos).
    photo_count: int | None = None
    #: Per part (wall_00.., floor, ceiling, objects): the area shares textured from photos,
    #: from scan frames and left untextured (texture_sources.plane_sources).
    sources: dict = field(default_factory=dict)
    #: Per photo: the faces it textures, or why none (texture_sources.photo_usage).
    photo_usage: list = field(default_factory=list)

    @property
    def photos(self) -> list[Frame]:
        """The method's own photos (without the scan frames that filled their gaps)."""
        return self.frames if self.photo_count is None else self.frames[:self.photo_count]

    def registration(self) -> dict:
        """The frames that textured M_textured with their refined poses and intrinsics, as
        a nerfstudio transforms.json document (refined_transforms.json)."""
        from ..formats.nerfstudio import registration_document

        photos = len(self.photos)
        return registration_document(self.frames, ["photo"] * photos + ["scan frame"] * (
            len(self.frames) - photos))

    @property
    def textured_share(self) -> float:
        """Share of faces with a texture."""
        return float(np.mean(~self.atlas.untextured)) if self.mesh.face_count else 0.0

    @property
    def views_used(self) -> int:
        """How many of the photos texture at least one face."""
        return len({patch.label for patch in self.atlas.patches})

    def summary(self) -> dict:
        """The report's "texturing" section."""
        photos = len(self.photos)
        return {"method": self.method, "photos": photos,
                "views_used": self.views_used, "textured_share": self.textured_share,
                "faces": self.mesh.face_count,
                "atlases": [[image.shape[1], image.shape[0]] for image in self.atlas.images],
                "energy": self.selection.energy if self.selection else None,
                "pose_changes": self.pose_changes, "seam_leveling": self.seam_leveling,
                "sources": self.sources, "photo_usage": self.photo_usage,
                "fill_frames": [f.name for f in self.frames[photos:]],
                "exposure": self.selection.gains.to_report([f.name for f in self.frames])
                if self.selection and self.selection.gains is not None else None,
                "timings_ms": {k: round(v, 3) for k, v in self.timings_ms.items()}}


def method_photos(settings: TexturingSettings, frames: list[Frame], sampled: list[int],
                  recaptured: list[Frame]) -> list[Frame]:
    """The photos a method textures from: C_recaptured for ours-*, else C_sampled."""
    photos = recaptured if settings.uses_recaptured else [frames[i] for i in sampled]
    if not photos:
        source = "C_recaptured" if settings.uses_recaptured else "C_sampled"
        raise RoomReconError(f"texturing with {settings.method} needs photos, but {source} "
                             "is empty")
    return photos


def texture_mesh(mesh: TriangleMesh, photos: list[Frame], settings: TexturingSettings,
                 layout: Layout | None, blocked: RayBlocked | None,
                 references: list[Frame] = (), progress: Progress = lambda f, t: None,
                 scan_frames: list[Frame] = ()) -> TexturingResult:
    """Texture M_combined from the photos with the chosen method. `references` (C_sampled)
    anchor the photos' poses; `scan_frames`, all the scan's, their exposure."""
    clock = StepClock()
    pose_changes: list[dict] = []
    images, unplaced, registrations = None, [], None
    decodes = settings.method not in ("colormapopt", "planeopt")
    if settings.refines_poses and layout is not None:
        from .pose_refinement import PlaneRegistrations

        registrations = PlaneRegistrations(layout)
        with clock.step("pose_refinement"), ThreadPoolExecutor(1) as reader:
            progress(0.0, "Refining photo poses")
            # The photos are decoded while the references are registered (mostly numpy
            # holding the GIL, where decoding releases it).
            decoded = reader.submit(read_rgb8_images, photos) if decodes else None
            photos, pose_changes = _refined(photos, layout, list(references),
                                            decoded.result if decoded else None,
                                            lambda f, t: progress(0.1 * f, t), registrations)
            images = decoded.result() if decoded else None
            photos, images, unplaced = _placed(photos, images, pose_changes)
    elif decodes:
        with clock.step("loading_photos"):
            progress(0.0, f"Reading {len(photos)} photos")
            images = read_rgb8_images(photos)
    if settings.method == "colormapopt":
        from .baselines.colormap import colour_map_texture

        with clock.step("colormapopt"):
            textured, atlas = colour_map_texture(mesh, photos, settings, progress)
        return TexturingResult(settings.method, textured, atlas, photos, None, pose_changes,
                               clock.timings_ms)
    if settings.method == "planeopt":
        from .baselines.planeopt import PlaneOptSettings, plane_texel_texture

        with clock.step("planeopt"):
            options = PlaneOptSettings(texel_m=settings.planeopt_texel_m,
                                       iterations=settings.planeopt_iterations)
            textured, atlas, optimised = plane_texel_texture(mesh, photos, layout, options,
                                                             progress)
        return TexturingResult(settings.method, textured, atlas, optimised, None,
                               pose_changes + _pose_changes(photos, optimised),
                               clock.timings_ms)
    view_settings = ViewSettings(max_angle_deg=settings.max_angle_deg,
                                 data_term=settings.data_term)
    with clock.step("view_selection"):
        # Photos without depth (a camera app's) borrow the scan's, so the depth test keeps
        # furniture the mesh lacks off the walls behind it (in exposure's overlaps too).
        seeing = with_borrowed_depth(photos, list(references))
        candidates = view_candidates(mesh, seeing, blocked, view_settings,
                                     lambda f, t: progress(0.1 + 0.4 * f, t), images)
        without_depth = np.array([photo.depth is None for photo in photos], bool)
        contradicted = None
        if without_depth.any() and references:
            # What the borrowed depth cannot hold (a surface no scan frame's depth saw), the
            # scan frames' colours still show.
            checked = _scan_consistent(mesh, candidates, without_depth, list(references),
                                       blocked, view_settings)
            contradicted = np.where(without_depth, _per_view(candidates, len(photos))
                                    - _per_view(checked, len(photos)), -1)
            candidates = checked
    photo_count = len(photos)
    if settings.fills_from_scan and references:
        with clock.step("gap_filling"):
            progress(0.5, "Scan frames for what the photos miss")
            register = (lambda frames: _registered(frames, layout, registrations)) \
                if registrations is not None else None
            fill = fill_gaps(mesh, photos, candidates, list(references), list(scan_frames),
                             blocked, view_settings, register)
        photos, images = photos + fill.frames, images + fill.images
        seeing = seeing + fill.frames
        candidates, pose_changes = fill.candidates, pose_changes + fill.pose_changes
    gains = None
    if settings.exposure_compensation:
        with clock.step("exposure"):
            progress(0.6, "Comparing the photos' exposures")
            gains = _exposure_gains(mesh, seeing, images, list(scan_frames))
    with clock.step("view_selection"):
        selection = select_among(mesh, candidates,
                                 SelectionSettings(settings.smoothness, settings.outlier_removal),
                                 lambda f, t: progress(0.65, t), gains)
        if selection.gains is not None:
            images = compensated_images(images, selection.gains)
    progress(0.7, "Building the atlas")
    with clock.step("atlas"):
        shifts = None
        if settings.method.endswith("seamlesstex"):
            from .chart_alignment import align_charts

            shifts = align_charts(mesh, selection.labels, photos, images,
                                  settings.chart_search_px)
        atlas = build_atlas(mesh, selection.labels, photos, images, shifts)
    with clock.step("texel_visibility"):
        atlas.hidden = hidden_texels(atlas, seeing, blocked, view_settings)
    leveling = {}
    if settings.global_leveling or settings.local_leveling:
        progress(0.85, "Leveling seams")
        with clock.step("seam_leveling"):
            from .seam_leveling import level_seams, part_mean_colours, seam_colour_jump

            jump, before = seam_colour_jump(mesh, atlas), part_mean_colours(mesh, atlas)
            atlas, report = level_seams(mesh, atlas, settings.global_leveling,
                                        settings.local_leveling, settings.seam_strip_px,
                                        settings.seam_smoothness, in_place=True)
            leveling = dict(asdict(report), jump_before=jump,
                            jump_after=seam_colour_jump(mesh, atlas),
                            mean_colours=_mean_colour_report(before,
                                                             part_mean_colours(mesh, atlas),
                                                             layout))
    return TexturingResult(
        settings.method, mesh, atlas, photos, selection, pose_changes, clock.timings_ms,
        leveling, photo_count,
        plane_sources(mesh, selection.labels, photo_count, _part_namer(layout),
                      hidden_face_areas(atlas, mesh.face_count)),
        photo_usage(photos[:photo_count], selection.candidates, selection.labels,
                    pose_changes, contradicted) + unplaced)


def _scan_consistent(mesh: TriangleMesh, candidates: Candidates, checked: np.ndarray,
                     references: list[Frame], blocked: RayBlocked | None,
                     view_settings: ViewSettings) -> Candidates:
    """The candidates without the pairs of the `checked` views (photos without a depth map
    of their own) that the references' colours contradict, the references seen as widely as
    gap filling sees them and decoded as reduced."""
    from .gap_filling import GapFillSettings, reduced_frames
    from .scan_consistency import scan_consistent

    frames, images = reduced_frames(references)
    wide = replace(view_settings, max_angle_deg=GapFillSettings().max_angle_deg)
    return scan_consistent(mesh, candidates, checked, frames, images, blocked, wide)


def _per_view(candidates: Candidates, view_count: int) -> np.ndarray:
    """How many faces each view is a candidate for."""
    return np.bincount(candidates.views, minlength=view_count)


#: At most this many scan frames, evenly along the scan, link the photos' exposures.
EXPOSURE_REFERENCES = 20


def _exposure_gains(mesh: TriangleMesh, photos: list[Frame], images: list[np.ndarray],
                    scan_frames: list[Frame]) -> ExposureGains:
    """The photos' exposure gains, linked and anchored by some of the scan's frames, evenly
    along it: photos along a capture plan each cover their own sub-plane and share little
    with one another, but much with the frames; and the sharpest frames (C_sampled) are
    not the scan's average exposure (they are the ones taken while standing still)."""
    chosen = scan_frames[::max(1, -(-len(scan_frames) // EXPOSURE_REFERENCES))]
    settings = ExposureSettings()
    return view_gains(mesh, photos, images, settings, chosen,
                      [reduced_rgb(frame, settings.focal_px) for frame in chosen])


def _part_namer(layout: Layout | None) -> Callable[[int], str]:
    """The name of a semantic label of M_combined: wall_00.., floor, ceiling or objects."""
    walls = len(layout.walls) if layout is not None else 0

    def name(label: int) -> str:
        if label < 0:
            return "objects"
        if label < walls:
            return wall_plane_name(label)
        return {walls: "floor", walls + 1: "ceiling"}.get(label, f"part_{label}")

    return name


def _mean_colour_report(before: dict, after: dict, layout: Layout | None) -> dict:
    """Per part (wall_00.., floor, ceiling, objects), its mean RGB (0..255) before and after
    seam leveling."""
    name = _part_namer(layout)

    def levels(colour) -> list[float]:
        return [round(255 * float(c), 2) for c in colour]

    return {name(label): {"before": levels(before[label]),
                          "after": levels(after.get(label, before[label]))}
            for label in sorted(before)}


def _refined(photos: list[Frame], layout: Layout, references: list[Frame],
             images: Callable[[], list[np.ndarray]] | None, progress: Progress,
             registrations) -> tuple[list[Frame], list[dict]]:
    """The photos with refined poses, and the change made to each."""
    from .pose_refinement import PoseRefinementSettings, refine_poses

    refinements = refine_poses(photos, layout, references, PoseRefinementSettings(), progress,
                               images, registrations)
    return [r.frame for r in refinements], [_change_entry(r) for r in refinements]


def _registered(frames: list[Frame], layout: Layout, registrations
                ) -> tuple[list[Frame], list[dict]]:
    """Scan frames registered to the layout planes by their depth (reusing pose
    refinement's `registrations` of the same frames), and the change made to each."""
    from .pose_refinement import PoseRefinementSettings, register_frames

    refined = register_frames(frames, layout, PoseRefinementSettings(), registrations)
    return [r.frame for r in refined], [_change_entry(r) for r in refined]


def _placed(photos: list[Frame], images: list[np.ndarray] | None, pose_changes: list[dict]
            ) -> tuple[list[Frame], list[np.ndarray] | None, list[dict]]:
    """The photos without those placed by localisation (a coarse pose, centimetres off)
    whose refinement failed: their texture would land that far off. Returns the photos kept,
    their images, and a photo-usage entry for each one left out."""
    from .pose_refinement.result import REFINED

    status = {change["photo"]: change for change in pose_changes}
    left_out = [index for index, photo in enumerate(photos) if photo.focal_uncertainty > 0
                and status[photo.name]["status"] != REFINED]
    if not left_out:
        return photos, images, []
    if len(left_out) == len(photos):
        raise RoomReconError(f"none of the {len(photos)} photos placed by localisation could "
                             f"have its pose refined ({photos[0].name}: "
                             f"{status[photos[0].name]['reason']})")
    unplaced = [{"photo": photos[i].name, "faces_seen": 0, "faces_textured": 0, "used": False,
                 "reason": "its pose from localisation could not be refined: "
                           + status[photos[i].name]["reason"],
                 "pose_refinement": status[photos[i].name]["status"]} for i in left_out]
    kept = [i for i in range(len(photos)) if i not in left_out]
    return ([photos[i] for i in kept], None if images is None else [images[i] for i in kept],
            unplaced)


def _change_entry(refinement) -> dict:
    """The report's pose change of one refined frame."""
    return {"photo": refinement.frame.name, "translation_m": refinement.translation_m,
            "rotation_deg": refinement.rotation_deg, "status": refinement.status,
            "inliers": refinement.inliers, "reason": refinement.reason}


def _pose_changes(before: list[Frame], after: list[Frame]) -> list[dict]:
    """The report's pose change per photo for a method that optimises poses itself."""
    from ..camera import pose_change

    changes = []
    for old, new in zip(before, after):
        translation, rotation = pose_change(old.camera_to_world, new.camera_to_world)
        changes.append({"photo": old.name, "status": "optimised", "translation_m": translation,
                        "rotation_deg": rotation})
    return changes
