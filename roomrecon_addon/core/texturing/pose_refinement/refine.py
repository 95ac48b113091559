"""The refinement of every photo's pose: registrations, references, tracking and solves.

A photo with depth is registered to the planes first; when that pins every direction it is the
result. Otherwise its corners are tracked into its references and one joint solve moves it;
when that solve moved the photo's view by more than a pixel, the warps were that far off: the
corners are tracked again from the new pose and solved once more.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Callable

import numpy as np

from ...camera import pixels_in_front
from ...layout import Layout
from ...pipeline.parallel import parallel_map, single_threaded_blas
from ...pipeline.progress import Progress, no_progress
from ...scan import Frame
from .joint_solve import scaled_focal, solve_jointly
from .planes import LayoutPlanes, on_planes
from .references import Candidate, Reference, choose_references
from .registration import PlaneRegistrations, Registration, reusable_registrations, spread
from .result import REFINED, PoseRefinement, kept, refinement
from .settings import PoseRefinementSettings
from .tracking import Matches, corner_planes, photo_image, tracked_matches


def refine_poses(photos: list[Frame], layout: Layout, references: list[Frame],
                 settings: PoseRefinementSettings = PoseRefinementSettings(),
                 progress: Progress = no_progress,
                 images: list[np.ndarray] | Callable[[], list[np.ndarray]] | None = None,
                 registrations: PlaneRegistrations | None = None
                 ) -> list[PoseRefinement]:
    """Refine each photo's pose against the layout planes (one result per photo, in order).

    A photo with a depth map is first registered to the planes; when that pins every
    direction, it is the result. Otherwise (or without depth) the photo picks the
    `references` (frames with depth, typically the scan's) that see what it sees, those are
    registered the same way, and its corners are tracked into them. Scan frames may be passed
    as photos too (C_sampled): they have depth. `images` are the photos' decoded RGB images
    (8-bit or 0..1 float) when the caller has them, or a function that returns them: it is
    called once the references are ready, so the photos can be decoded meanwhile. References and
    photos are processed in parallel threads, BLAS on one thread (single_threaded_blas).
    `registrations` (of this layout, with these settings) are reused and added to, so that
    a later registration of the same frames (gap filling's) is not worked out again.
    """
    with single_threaded_blas():
        return _refine_poses(photos, references, settings, progress, images,
                             reusable_registrations(registrations, layout, settings))


def _refine_poses(photos: list[Frame], references: list[Frame],
                  settings: PoseRefinementSettings, progress: Progress,
                  images: list[np.ndarray] | Callable[[], list[np.ndarray]] | None,
                  registrations: PlaneRegistrations) -> list[PoseRefinement]:
    planes = registrations.planes
    candidates = parallel_map(lambda frame: Candidate(frame, frame.load_depth()),
                              [frame for frame in references if frame.depth is not None])
    photo_registration = _photo_registrations(photos, candidates, registrations)
    chosen = [[] if _pinned(registration, settings) else
              choose_references(photo, candidates, planes, settings)
              for photo, registration in zip(photos, photo_registration)]
    needed = sorted(set().union(*chosen))
    progress(0.0, f"Registering {len(needed)} reference frames to the layout planes")
    registered = dict(zip(needed, parallel_map(
        lambda index: Reference.of(candidates[index], settings,
                                   registrations.of(candidates[index].tracked,
                                                    candidates[index].depth)),
        needed)))
    images = images() if callable(images) else images
    images = images if images is not None else [None] * len(photos)

    def refine(number: int) -> PoseRefinement:
        return _refine_one(photos[number], [registered[i] for i in chosen[number]], planes,
                           settings, photo_registration[number], images[number])

    progress(0.0, f"Refining the poses of {len(photos)} photos")
    results = parallel_map(refine, range(len(photos)), lambda count, number: progress(
        count / len(photos), f"Refined the pose of {photos[number].name}"))
    shared = _shared_focals(photos, results) if settings.share_focal_length else {}
    if shared:
        progress(0.9, f"Refining {len(shared)} photos again with their camera's focal length")
        again = parallel_map(lambda number: _with_shared_focal(
            photos[number], results[number], shared[number],
            [registered[i] for i in chosen[number]], planes, settings, images[number]),
            list(shared))
        for number, result in zip(shared, again):
            results[number] = result
    progress(1.0, "Poses refined")
    return results


def _shared_focals(photos: list[Frame], results: list[PoseRefinement]
                   ) -> dict[int, tuple[float, int]]:
    """The photos whose focal length was solved and that share a camera with another such
    photo, by number: its camera's focal length (the mean of the refined photos' log focal
    lengths, weighted by their posterior information: each photo alone confounds its focal
    length with its distance to the wall it faces, together they pin the camera's) and how
    many photos share it."""
    cameras: dict[str, list[int]] = {}
    for number, photo in enumerate(photos):
        if photo.focal_uncertainty > 0 and photo.camera_id:
            cameras.setdefault(photo.camera_id, []).append(number)
    shared = {}
    for members in cameras.values():
        solved = [n for n in members if results[n].moved and results[n].focal_sigma > 0]
        if len(members) < 2 or not solved:
            continue
        weights = np.array([results[n].focal_sigma ** -2 for n in solved])
        focals = np.log([results[n].frame.intrinsics.fx for n in solved])
        focal = float(np.exp(weights @ focals / weights.sum()))
        shared.update({number: (focal, len(members)) for number in members})
    return shared


def _with_shared_focal(photo: Frame, first: PoseRefinement, camera: tuple[float, int],
                       references: list[Reference], planes: LayoutPlanes,
                       settings: PoseRefinementSettings, rgb: np.ndarray | None
                       ) -> PoseRefinement:
    """The photo refined again from its first refinement's pose with its camera's focal
    length (pixels, and the photos sharing it) held; the first result when that fails."""
    focal, sharing = camera
    intrinsics = scaled_focal(photo.intrinsics, focal / photo.intrinsics.fx)
    held = replace(photo, intrinsics=intrinsics, focal_uncertainty=0.0)
    again = _refine_photo(held, references, planes, settings,
                          replace(first.frame, intrinsics=intrinsics), rgb=rgb)
    if not again.moved:
        return first
    return replace(again, frame=replace(again.frame, focal_uncertainty=photo.focal_uncertainty),
                   reason=f"focal length {focal:.1f} px, shared by the {sharing} photos of its "
                          "camera")


def _photo_registrations(photos: list[Frame], candidates: list[Candidate],
                         registrations: PlaneRegistrations) -> list[Registration | None]:
    """Each photo's registration to the planes by its depth map (None without depth); a
    photo that is also a candidate reference (a scan frame) has its depth read already."""
    depths = {c.tracked.view_key(): c.depth for c in candidates}

    def registration(photo: Frame) -> Registration | None:
        if photo.depth is None:
            return None
        return registrations.of(photo, depths.get(photo.view_key()))

    return parallel_map(registration, photos)


def _pinned(registration: Registration | None, settings: PoseRefinementSettings) -> bool:
    """Whether a photo's registration to the planes is tight enough to keep untracked."""
    if registration is None or not registration[0].moved:
        return False
    spread_m, spread_deg = spread(registration[2])
    return spread_m <= settings.pinned_translation_m and \
        spread_deg <= settings.pinned_rotation_deg


def _refine_one(photo: Frame, references: list[Reference], planes: LayoutPlanes,
                settings: PoseRefinementSettings, registration: Registration | None,
                rgb: np.ndarray | None = None) -> PoseRefinement:
    """A photo with depth is registered to the planes first (`registration`); a pinned
    registration is the result. Otherwise its corners are tracked into the references,
    starting from that registration and held by its information (so the planes it sees keep
    their say). When tracking finds too little, the registration alone is used: the
    directions its planes leave free stay where they were."""
    if registration is None or not registration[0].moved:
        return _refine_photo(photo, references, planes, settings, rgb=rgb)
    registered, _, information = registration
    if _pinned(registration, settings):
        return replace(registered, reason="registered to the planes: its depth pins every "
                                          "direction")
    tracked = _refine_photo(photo, references, planes, settings, registered.frame,
                            information, rgb)
    if tracked.moved:
        return tracked
    return replace(registered, reason=f"registered to the planes only ({tracked.reason}); "
                                      + (registered.reason or "every direction constrained"))


def _refine_photo(photo: Frame, references: list[Reference], planes: LayoutPlanes,
                  settings: PoseRefinementSettings, start: Frame | None = None,
                  prior: np.ndarray | None = None, rgb: np.ndarray | None = None
                  ) -> PoseRefinement:
    """Refine one photo (no depth needed) by corners tracked into its chosen references (those
    registered to the planes).

    The solve starts from `start` (the photo itself by default) held by `prior` (6x6, by
    default the photo's expected error); the change is reported from the photo's own pose.
    `rgb` is the photo's decoded image, when the caller has it.
    """
    start, given = start or photo, photo
    prior = _photo_prior(settings) if prior is None else prior
    chosen = [r for r in references if r.refinement.moved]
    if not chosen:
        return kept(photo, "no registered reference frame sees what this photo sees")
    image = photo_image(photo, settings, rgb)
    names = [r.frame.name for r in chosen]
    pose = start.camera_to_world
    for _ in range(settings.rounds):
        labels = corner_planes(photo, pose, image, planes)
        matches = [m for m in (tracked_matches(photo, pose, image, labels, r, planes, settings)
                               for r in chosen) if m is not None and len(m)]
        start = replace(start, intrinsics=photo.intrinsics)
        count = sum(len(m) for m in matches)
        if count < settings.min_matches:
            return kept(given, f"only {count} matches on the layout planes "
                               f"(need {settings.min_matches})", inliers=count,
                        references=names)
        solved, norms, focal_scale, focal_sigma = solve_jointly(start, matches, prior, settings,
                                                                photo.focal_uncertainty)
        inliers = int(np.sum(norms < 3 * settings.robust_px))
        if inliers < settings.min_matches:
            return kept(given, f"only {inliers} consistent matches", inliers=inliers,
                        references=names)
        refocused = replace(photo, intrinsics=scaled_focal(photo.intrinsics, focal_scale))
        shift = _view_shift_px(photo, pose, refocused, solved, matches) * image.scale
        pose, photo = solved, refocused
        if shift <= settings.retrack_px:
            break
    names = [m.reference.frame.name for m in matches]
    result = refinement(replace(photo, camera_to_world=given.camera_to_world), pose, REFINED,
                        inliers=inliers,
                        residual_px=float(np.median(norms[norms < 3 * settings.robust_px])),
                        references=names, focal_sigma=focal_sigma)
    if result.residual_px > settings.max_median_residual_px:
        return kept(given, f"refused: matches disagree ({result.residual_px:.1f} px median "
                           "reprojection error)", inliers=result.inliers, references=names)
    if result.translation_m > settings.max_translation_m or \
            result.rotation_deg > settings.max_rotation_deg:
        return kept(given, f"refused: the matches move the pose {result.translation_m * 1000:.0f}"
                           f" mm and {result.rotation_deg:.2f} degrees", inliers=result.inliers,
                    references=names)
    return result


def _photo_prior(settings: PoseRefinementSettings) -> np.ndarray:
    """The 6x6 information of a photo's reported pose: its expected rotation and translation
    error."""
    return np.diag(np.concatenate([np.full(3, np.radians(settings.photo_prior_rotation_deg) ** -2),
                                   np.full(3, settings.photo_prior_translation_m ** -2)]))


def _view_shift_px(photo: Frame, before: np.ndarray, refocused: Frame, after: np.ndarray,
                   matches: list[Matches]) -> float:
    """How far (median, full-resolution pixels) the matched plane points moved in the photo
    from pose `before` to `after` (with the `refocused` photo's focal length)."""
    pixels = np.concatenate([m.photo_pixels for m in matches])
    normals = np.concatenate([m.normals for m in matches])
    offsets = np.concatenate([m.offsets for m in matches])
    points = on_planes(photo, before, pixels, normals, offsets)
    moved = pixels_in_front(refocused.intrinsics, after, points)
    return float(np.nanmedian(np.linalg.norm(moved - pixels, axis=1)))
