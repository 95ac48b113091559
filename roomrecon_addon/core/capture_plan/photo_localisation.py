"""Where a plain photo was taken: its pose (and focal length) found against the scan.

SIFT features of the photo are matched to those of scan frames with depth; each scan frame's
depth lifts its matched features to 3-D, so the matches are 2-D to 3-D correspondences. Each
frame's correspondences give a pose hypothesis (PnP with RANSAC); the hypotheses are scored on
the correspondences of every frame together, the best refined on its inliers (Levenberg-
Marquardt). Without an EXIF focal length, a few fields of view are tried and the focal length
is then refined with the pose. A photo is left out, with the reason, when too few correspondences
agree with one pose. A pose is then checked against the scan's pictures: the scan frames'
depth carries the photo's pixels onto their images, and the two must correlate. This catches a
pose that a repeated pattern (tiles, gravel) lined up in the wrong place, and picks among
far-apart poses that the matches support (a tiled wall may lend the wrong one more matches);
when two that both look like the scan cannot be told apart, the photo is left out. A photo not
placed is tried once more with the features of its halvings too (a close-up of a plain wall
shares with the scan frames only the coarse detail they resolve) and more RANSAC draws. Photos
of one size without EXIF share a focal length: facing a wall, a wrong one and a wrong distance
fit nearly as well. The result is a coarse pose (centimetres); pose refinement makes it sharp.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..camera import NEAR_M, pose_change, project, to_world, unproject
from ..formats.plain_photos import PlainPhoto
from ..formats.plausibility import cut_short
from ..pipeline.lazy_import import lazy_module
from ..pipeline.parallel import parallel_map
from ..pipeline.progress import Progress, no_progress
from ..scan import Frame, Intrinsics
from ..texturing.image_sampling import sample_bilinear
from ..formats.images import read_image

cv2 = lazy_module("cv2", "opencv-python-headless")
optimize = lazy_module("scipy.optimize", "scipy")

#: The photometric check compares detail finer than this (pixels of each pyramid level).
HIGH_PASS_SIGMA_PX = 16.0

#: How far right of and below a point OpenCV's SIFT reports it, in pixels.
SIFT_OFFSET_PX = 0.25

#: OpenCV's reduced decoders (flag names), by the reduction they apply.
_REDUCED_GREY = {1: "IMREAD_GRAYSCALE", 2: "IMREAD_REDUCED_GRAYSCALE_2",
                 4: "IMREAD_REDUCED_GRAYSCALE_4", 8: "IMREAD_REDUCED_GRAYSCALE_8"}


def _read_grey(path, reduction: int) -> np.ndarray | None:
    """The image decoded in grey, `reduction` (1, 2, 4 or 8) times smaller; None if unreadable."""
    return read_image(path, getattr(cv2, _REDUCED_GREY[reduction]))


@dataclass(frozen=True)
class LocalisationSettings:
    """How photos are matched to the scan and when a pose is trusted."""

    #: Photos and scan frames are decoded reduced (by 1, 2, 4 or 8) to at least this long
    #: side in pixels.
    decoded_long_side: int = 960
    features: int = 4000
    #: SIFT's contrast threshold: lower than OpenCV's 0.04, since painted walls are faint.
    contrast_threshold: float = 0.01
    #: Lowe's ratio test: the best match must be this much closer than the second.
    ratio: float = 0.8
    #: A correspondence agrees with a pose within this many decoded photo pixels.
    reprojection_px: float = 4.0
    min_inliers: int = 30
    #: The photo's features are found in its decoded image and in this many halvings of it.
    photo_halvings: int = 0
    #: Each scan frame's correspondences give a hypothesis: RANSAC's iterations and solver.
    ransac_iterations: int = 300
    ransac_solver: str = "SOLVEPNP_EPNP"
    #: A photo not placed so is tried again with features of this many halvings too, and
    #: with more RANSAC draws of four points: a close-up of a plain wall shares with the scan
    #: frames only the coarse detail they resolve, and only a few per cent of its matches to
    #: one frame are right. The simulated L-shaped room: 5 of 14 photos placed without the
    #: retry, 8 with it. 0: no retry.
    retry_halvings: int = 2
    retry_ransac_iterations: int = 2000
    retry_ransac_solver: str = "SOLVEPNP_AP3P"
    #: Per-frame hypotheses scored on every frame's correspondences.
    hypotheses: int = 8
    #: A second pose this far from the best (m, degrees)...
    distinct_m: float = 0.3
    distinct_deg: float = 10.0
    #: ...with this share of the best's inliers of its own is a rival: the pictures decide
    #: between them. A tiled gravel wall lent a pose one tile period (0.8 m) off 1771
    #: inliers, the right pose 950.
    ambiguous_share: float = 0.5
    #: The photo seen through the scan frames' depth must correlate with their images this
    #: well (normalised cross-correlation of high-passed grey levels, weighted by overlap).
    #: Measured: placed photos of the simulated rooms 0.75-0.92 (2-6 cm off), a photo placed
    #: 0.8 m off on a tiled gravel wall 0.47, held-out real keyframes 0.81-0.92.
    min_agreement: float = 0.6
    #: Of two far-apart poses that both pass `min_agreement`, the better must correlate this
    #: much better to be taken.
    agreement_margin: float = 0.2
    #: The scan frames' images are halved to about this long side before the comparison,
    #: the photo to match: structure (corners, edges, furniture) decides, not fine texture
    #: that a repeated pattern shares at the wrong place.
    comparison_long_side: int = 100
    #: A scan frame counts in the correlation when this many of its depth samples fall in
    #: the photo.
    min_overlap_samples: int = 200
    #: Fields of view (across the long side, degrees) tried without an EXIF focal length.
    fields_of_view_deg: tuple[float, ...] = (45.0, 55.0, 65.0, 75.0, 85.0)
    #: Fields of view whose best pose has this share of the most inliers are told apart by
    #: the photometric check.
    focal_share: float = 0.8
    #: How far the focal length may move from EXIF's (a share, one sigma): the 35 mm
    #: equivalent is rounded to a millimetre. A wall seen face-on confounds focal length with
    #: distance, so the estimate leans on EXIF.
    exif_focal_sigma: float = 0.02
    #: The same without EXIF, from the best field of view tried.
    estimated_focal_sigma: float = 0.15
    #: Photos without EXIF focal lengths of one size share the median of the placed ones'
    #: when at least this many were placed; a photo whose own is further from it than
    #: `shared_focal_spread` (a share) is tried again with it. Measured without EXIF on the
    #: simulated L-shaped room: 10 of 14 photos placed with focal lengths 1503-1528 px (true
    #: 1536), three with 1049-1253 px, 0.4-0.9 m off.
    shared_focal_photos: int = 3
    shared_focal_spread: float = 0.1
    #: The shared focal length's placement may look this much less like the scan.
    shared_focal_slack: float = 0.05

    def retry(self) -> LocalisationSettings | None:
        """The settings of the second attempt at a photo the first did not place, if any."""
        if self.retry_halvings == 0:
            return None
        return replace(self, photo_halvings=self.retry_halvings, retry_halvings=0,
                       ransac_iterations=self.retry_ransac_iterations,
                       ransac_solver=self.retry_ransac_solver)


@dataclass(frozen=True)
class ReferenceFeatures:
    """A scan frame's features that have depth: world points (N, 3) and SIFT descriptors; and
    for the photometric check, its depth samples as world points (M, 3), their grey levels
    (M,) and their footprints (M,): metres per decoded pixel."""

    frame: str
    points: np.ndarray
    descriptors: np.ndarray
    surface: np.ndarray
    surface_grey: np.ndarray
    surface_footprint: np.ndarray


@dataclass(frozen=True)
class PhotoImage:
    """A photo decoded in grey as a pyramid of halvings, and the decoder's reduction."""

    pyramid: list[np.ndarray]
    reduction: int


def photo_image(path, long_side: int, settings: LocalisationSettings = LocalisationSettings()
                ) -> PhotoImage | None:
    """The photo at `path` (its long side `long_side` pixels) decoded as localisation decodes
    it; None if unreadable."""
    reduction = _reduction(long_side, settings)
    grey = _read_grey(path, reduction)
    return None if grey is None else PhotoImage(_pyramid(grey), reduction)


@dataclass
class Localisation:
    """One photo's localisation: the posed frame, or None and the reason."""

    photo: PlainPhoto
    frame: Frame | None
    inliers: int
    correspondences: int
    focal_source: str
    reason: str = ""
    #: How well the photo at its pose looks like the scan frames (photometric_agreement).
    agreement: float | None = None

    def summary(self) -> dict:
        """The report's entry for this photo."""
        entry = {"photo": self.photo.name, "localised": self.frame is not None,
                 "inliers": self.inliers, "correspondences": self.correspondences,
                 "focal_source": self.focal_source}
        if self.frame is not None:
            entry["fx"] = round(self.frame.intrinsics.fx, 2)
        if self.agreement is not None:
            entry["agreement"] = round(self.agreement, 3)
        if self.reason:
            entry["reason"] = self.reason
        return entry


@dataclass(frozen=True)
class _Pose:
    rotation: np.ndarray
    translation: np.ndarray
    inliers: np.ndarray

    @property
    def count(self) -> int:
        return int(self.inliers.sum())

    def camera_to_world(self) -> np.ndarray:
        rotation = cv2.Rodrigues(self.rotation)[0]
        pose = np.eye(4)
        pose[:3, :3] = rotation.T
        pose[:3, 3] = -rotation.T @ self.translation.ravel()
        return pose


def localisation_lines(localisations: list[Localisation]) -> list[str]:
    """For the batch log and the N-panel: how many photos were placed, and each one that was
    not, with why."""
    if not localisations:
        return []
    placed = sum(entry.frame is not None for entry in localisations)
    lines = [f"{placed} of {len(localisations)} photos without poses placed in the scan"]
    return lines + [f"{entry.photo.name} left out: {entry.reason}"
                    for entry in localisations if entry.frame is None]


def localise_photos(photos: list[PlainPhoto], references: list[Frame],
                    settings: LocalisationSettings = LocalisationSettings(),
                    progress: Progress = no_progress) -> list[Localisation]:
    """Each photo localised against `references` (scan frames with depth), in parallel;
    then photos without an EXIF focal length tried again at their size's shared one."""
    progress(0.0, "Features of the scan frames")
    features = reference_features(references, settings)
    progress(0.3, f"Localising {len(photos)} photos")
    localisations = parallel_map(lambda photo: localise_photo(photo, features, settings),
                                 photos)
    return _with_shared_focals(localisations, features, settings)


def _with_shared_focals(localisations: list[Localisation], features: list[ReferenceFeatures],
                        settings: LocalisationSettings) -> list[Localisation]:
    """Photos without an EXIF focal length that share an image size most likely share a
    camera. Where `shared_focal_photos` of them were placed, their median focal length is
    tried on each of the others that are off it (`_off_the_shared_focal`): facing a wall, a
    wrong focal length and distance fit the matches nearly as well. The shared focal
    length's placement is kept where it is about as good (`_shared_focal_kept`)."""
    result = list(localisations)
    for members in _estimated_focal_groups(localisations).values():
        focals = [localisations[i].frame.intrinsics.fx for i in members
                  if localisations[i].frame is not None]
        if len(focals) < settings.shared_focal_photos:
            continue
        shared = float(np.median(focals))
        source = f"shared by {len(focals)} photos of this size"
        outliers = [i for i in members if _off_the_shared_focal(localisations[i], shared,
                                                                settings)]
        tried = parallel_map(lambda i: localise_photo(localisations[i].photo, features,
                                                      settings, (shared, source)), outliers)
        for index, again in zip(outliers, tried):
            if _shared_focal_kept(again, result[index], settings):
                result[index] = again
    return result


def _off_the_shared_focal(entry: Localisation, shared: float,
                          settings: LocalisationSettings) -> bool:
    """Whether a photo is worth trying at the shared focal length: placed with a focal
    length more than `shared_focal_spread` from it, or left out though its features
    matched (an unreadable or featureless photo stays out whatever the focal length)."""
    if entry.frame is None:
        return entry.correspondences > 0
    return abs(entry.frame.intrinsics.fx / shared - 1) > settings.shared_focal_spread


def _shared_focal_kept(again: Localisation, alone: Localisation,
                       settings: LocalisationSettings) -> bool:
    """Whether the placement with the shared focal length replaces the photo's own: it
    does when it places the photo, with nearly as many inliers (`focal_share`) and a
    picture nearly as like the scan (`shared_focal_slack`). On a wall seen face-on the
    pictures hardly tell a wrong focal length and distance apart: 0.93 against 0.92, the
    wrong one 0.94 m off."""
    if again.frame is None:
        return False
    if alone.frame is None:
        return True
    return again.inliers >= settings.focal_share * alone.inliers and \
        again.agreement >= alone.agreement - settings.shared_focal_slack


def _estimated_focal_groups(localisations: list[Localisation]) -> dict[tuple, list[int]]:
    """The localisations of photos without an EXIF focal length, by image size (long side,
    short side)."""
    groups: dict[tuple, list[int]] = {}
    for index, entry in enumerate(localisations):
        if entry.photo.focal_pixels() is None:
            size = (max(entry.photo.width, entry.photo.height),
                    min(entry.photo.width, entry.photo.height))
            groups.setdefault(size, []).append(index)
    return groups


def reference_features(frames: list[Frame], settings: LocalisationSettings
                       ) -> list[ReferenceFeatures]:
    """The features of every frame with depth, lifted to world points by its depth map."""
    return parallel_map(lambda frame: _frame_features(frame, settings),
                        [frame for frame in frames if frame.depth is not None])


def _sift(settings: LocalisationSettings):
    return cv2.SIFT_create(nfeatures=settings.features,
                           contrastThreshold=settings.contrast_threshold)


def _frame_features(frame: Frame, settings: LocalisationSettings) -> ReferenceFeatures:
    reduction = _reduction(max(frame.image_size), settings)
    grey = _read_grey(frame.image_path, reduction)
    if grey is None:
        return ReferenceFeatures(frame.name, np.zeros((0, 3)), np.zeros((0, 128), np.float32),
                                 np.zeros((0, 3)), np.zeros(0), np.zeros(0))
    keypoints, descriptors = _sift(settings).detectAndCompute(grey, None)
    pixels = (_keypoint_pixels(keypoints) + 0.5) * reduction - 0.5
    points, valid = lifted(frame, pixels)
    if descriptors is None:
        descriptors = np.zeros((0, 128), np.float32)
    halvings = max(0, round(np.log2(max(grey.shape) / settings.comparison_long_side)))
    surface, surface_grey, footprint = _surface_samples(frame, grey, reduction, halvings)
    return ReferenceFeatures(frame.name, points[valid], descriptors[valid], surface,
                             surface_grey, footprint)


def _surface_samples(frame: Frame, grey: np.ndarray, reduction: int, halvings: int,
                     step: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every `step`-th depth pixel of the frame as a world point, with the grey level there of
    its decoded image halved `halvings` times and the metres one pixel of that image spans at
    its depth."""
    depth, camera, colour = frame.load_depth(), frame.depth_camera(), frame.intrinsics
    rows, columns = np.mgrid[0:camera.height:step, 0:camera.width:step]
    z = depth[rows, columns].astype(np.float64).ravel()
    valid = np.isfinite(z) & (z > 0)
    pixels = np.stack([(columns.ravel() + 0.5) * colour.width / camera.width - 0.5,
                       (rows.ravel() + 0.5) * colour.height / camera.height - 0.5], axis=-1)
    pixels, z = pixels[valid], z[valid]
    pyramid = _pyramid(grey, halvings + 1)
    reduction *= 2 ** (len(pyramid) - 1)
    levels = sample_bilinear(pyramid[-1][..., None], (pixels[:, 0] + 0.5) / reduction - 0.5,
                             (pixels[:, 1] + 0.5) / reduction - 0.5)[:, 0]
    points = to_world(frame.camera_to_world, unproject(colour, pixels, z))
    return points, levels, z * reduction / colour.fx


def _keypoint_pixels(keypoints) -> np.ndarray:
    """The pixels (N, 2) of OpenCV SIFT keypoints, pixel centres at integers: SIFT reports
    a point SIFT_OFFSET_PX right of and below where it lies (measured on blobs of known
    centres, the same at every scale)."""
    return np.array([k.pt for k in keypoints], dtype=float).reshape(-1, 2) - SIFT_OFFSET_PX


def lifted(frame: Frame, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points of colour-image `pixels` (N, 2) by the frame's depth map (nearest depth
    pixel), and which have depth."""
    depth, camera, colour = frame.load_depth(), frame.depth_camera(), frame.intrinsics
    column = np.rint((pixels[:, 0] + 0.5) * camera.width / colour.width - 0.5).astype(int)
    row = np.rint((pixels[:, 1] + 0.5) * camera.height / colour.height - 0.5).astype(int)
    inside = (column >= 0) & (column < camera.width) & (row >= 0) & (row < camera.height)
    z = np.zeros(len(pixels))
    z[inside] = _smooth_depth(depth)[row[inside], column[inside]]
    return to_world(frame.camera_to_world, unproject(colour, pixels, z)), z > 0


def _smooth_depth(depth: np.ndarray, spread: float = 0.03) -> np.ndarray:
    """The depth map with 0 wherever its 3x3 neighbourhood spans more than `spread` of the
    depth: a feature on an edge would be lifted onto the wrong surface."""
    valid = np.where(depth > 0, depth, np.nan).astype(np.float32)
    near = cv2.erode(np.nan_to_num(valid, nan=np.inf), np.ones((3, 3), np.uint8))
    far = cv2.dilate(np.nan_to_num(valid, nan=0.0), np.ones((3, 3), np.uint8))
    return np.where(np.isfinite(near) & (far - near <= spread * near), depth, 0.0)


def localise_photo(photo: PlainPhoto, references: list[ReferenceFeatures],
                   settings: LocalisationSettings = LocalisationSettings(),
                   focal: tuple[float, str] | None = None) -> Localisation:
    """One photo's pose (and focal length) from its matches to the references' features,
    checked against their pictures. `focal` (pixels, and where it comes from) is taken
    instead of EXIF's, and held as loosely as an estimate."""
    reduction = _reduction(max(photo.width, photo.height), settings)
    known_focal = focal or photo.focal_pixels()
    focal_source = known_focal[1] if known_focal else "estimated"
    if cut_short(photo.image_path):
        return Localisation(photo, None, 0, 0, focal_source,
                            "its file is cut short (copy it again)")
    grey = _read_grey(photo.image_path, reduction)
    if grey is None:
        return Localisation(photo, None, 0, 0, focal_source, "image is missing or unreadable")
    first = _localised(photo, grey, reduction, known_focal, references, settings)
    retry = settings.retry()
    if first.frame is not None or retry is None:
        return first
    return _localised(photo, grey, reduction, known_focal, references, retry)


def _localised(photo: PlainPhoto, grey: np.ndarray, reduction: int,
               known_focal: tuple[float, str] | None, references: list[ReferenceFeatures],
               settings: LocalisationSettings) -> Localisation:
    """The photo (decoded `reduction` times smaller as `grey`) placed with these settings,
    or left out with the reason."""
    focal_source = known_focal[1] if known_focal else "estimated"
    pixels, descriptors = _photo_features(grey, settings)
    if len(pixels) < settings.min_inliers:
        return Localisation(photo, None, 0, 0, focal_source,
                            "too few features (a blank or blurred image)")
    pixels = (pixels + 0.5) * reduction - 0.5
    groups = _correspondences(pixels, descriptors, references, settings)
    total = sum(len(group[0]) for group in groups)
    if not groups:
        return Localisation(photo, None, 0, 0, focal_source,
                            "its features match no scan frame's")
    threshold = settings.reprojection_px * reduction
    focals = [known_focal[0]] if known_focal else _tried_focals(photo, settings)
    tried = _candidate_poses(photo, groups, focals, threshold, settings)
    count = tried[0][0][0].count if tried else 0
    if count < settings.min_inliers:
        return Localisation(photo, None, count, total, focal_source,
                            f"only {count} of {total} matches agree with one pose "
                            f"({settings.min_inliers} needed)")
    image = PhotoImage(_pyramid(grey), reduction)
    candidates, camera, first_agreement = _best_focal(tried, image, references, settings)
    chosen, agreement, reason = _pictured(candidates, camera, image, references, settings,
                                          first_agreement)
    if chosen is None:
        return Localisation(photo, None, count, total, focal_source, reason, agreement)
    sigma = settings.exif_focal_sigma if photo.focal_pixels() else \
        settings.estimated_focal_sigma
    points = np.concatenate([group[0] for group in groups])
    matched = np.concatenate([group[1] for group in groups])
    camera, pose = _focal_refined(photo, points, matched, camera, chosen, sigma, threshold)
    frame = Frame(photo.name, photo.image_path, camera, pose.camera_to_world(), 0.0,
                  focal_uncertainty=sigma, camera_id=photo.camera_id())
    return Localisation(photo, frame, pose.count, total, focal_source, agreement=agreement)


def _photo_features(grey: np.ndarray, settings: LocalisationSettings
                    ) -> tuple[np.ndarray, np.ndarray]:
    """SIFT features of the decoded photo and of its `photo_halvings` halvings: their pixels
    (N, 2) in the decoded image and their descriptors (N, 128)."""
    sift, image = _sift(settings), grey
    pixels, descriptors = [np.zeros((0, 2))], [np.zeros((0, 128), np.float32)]
    for halving in range(settings.photo_halvings + 1):
        if halving:
            image = cv2.pyrDown(image)
        keypoints, found = sift.detectAndCompute(image, None)
        if found is not None:  # pyrDown keeps every other pixel: its pixel i is pixel 2i
            pixels.append(_keypoint_pixels(keypoints) * 2 ** halving)
            descriptors.append(found)
    return np.concatenate(pixels), np.concatenate(descriptors)


def photometric_agreement(image: PhotoImage, camera: Intrinsics, camera_to_world: np.ndarray,
                          references: list[ReferenceFeatures],
                          settings: LocalisationSettings = LocalisationSettings()
                          ) -> float | None:
    """How well the photo at this pose looks like the scan frames where it sees what they
    saw: each frame's depth samples are projected into the photo, whose grey levels there
    (from the pyramid level of the frame's footprint) are correlated with the frame's own.
    Samples hidden from the photo behind nearer ones are left out. The correlations' mean
    weighted by overlap, or None where no frame overlaps."""
    projected = [project(camera, camera_to_world, reference.surface) for reference in references]
    seen = _visible(projected, camera)
    correlations, weights = [], []
    for reference, (pixels, depth), visible in zip(references, projected, seen):
        if visible.sum() < settings.min_overlap_samples:
            continue
        levels = _photo_levels(image, camera, pixels[visible], depth[visible],
                               reference.surface_footprint[visible])
        correlations.append(_correlation(reference.surface_grey[visible], levels))
        weights.append(visible.sum())
    return float(np.average(correlations, weights=weights)) if weights else None


def _visible(projected: list[tuple[np.ndarray, np.ndarray]], camera: Intrinsics,
             cell_px: float = 16.0, tolerance: float = 0.05) -> list[np.ndarray]:
    """Per reference, which of its projected samples the photo sees: inside the image and no
    more than `tolerance` (a share of the depth, plus 2 cm) behind the nearest sample of any
    reference in the same cell of a coarse depth buffer."""
    columns = int(np.ceil(camera.width / cell_px))
    nearest = np.full(columns * int(np.ceil(camera.height / cell_px)), np.inf)
    cells = []
    for pixels, depth in projected:
        inside = (depth > NEAR_M) & (pixels[:, 0] >= 0) & (pixels[:, 1] >= 0) \
            & (pixels[:, 0] <= camera.width - 1) & (pixels[:, 1] <= camera.height - 1)
        cell = np.full(len(depth), -1)
        cell[inside] = (pixels[inside, 1] // cell_px).astype(int) * columns \
            + (pixels[inside, 0] // cell_px).astype(int)
        np.minimum.at(nearest, cell[inside], depth[inside])
        cells.append(cell)
    return [(cell >= 0) & (depth <= nearest[np.maximum(cell, 0)] * (1 + tolerance) + 0.02)
            for cell, (_, depth) in zip(cells, projected)]


def _pyramid(grey: np.ndarray, levels: int = 5) -> list[np.ndarray]:
    """Halvings of the image, each high-passed (HIGH_PASS_SIGMA_PX): what correlates is
    where edges and details lie, not the large bright and dark areas that a sideways slip
    along a wall keeps in place."""
    halvings = [grey.astype(np.float32)]
    while len(halvings) < levels and min(halvings[-1].shape) > 16:
        halvings.append(cv2.pyrDown(halvings[-1]))
    return [level - cv2.GaussianBlur(level, (0, 0), HIGH_PASS_SIGMA_PX) for level in halvings]


def _photo_levels(image: PhotoImage, camera: Intrinsics, pixels: np.ndarray,
                  depth: np.ndarray, footprint: np.ndarray) -> np.ndarray:
    """The photo's grey levels at full-resolution `pixels`, from the pyramid level whose
    pixels span about the reference's `footprint` (metres) at these depths."""
    ratio = np.median(footprint / (depth * image.reduction / camera.fx))
    level = int(np.clip(np.rint(np.log2(max(ratio, 1.0))), 0, len(image.pyramid) - 1))
    scale = image.reduction * 2 ** level
    return sample_bilinear(image.pyramid[level][..., None], (pixels[:, 0] + 0.5) / scale - 0.5,
                           (pixels[:, 1] + 0.5) / scale - 0.5)[:, 0]


def _correlation(first: np.ndarray, second: np.ndarray) -> float:
    """Normalised cross-correlation (0 where either is flat)."""
    first, second = first - first.mean(), second - second.mean()
    norm = np.sqrt((first ** 2).sum() * (second ** 2).sum())
    return float((first * second).sum() / norm) if norm > 1e-9 else 0.0


def _pictured(candidates: list[_Pose], camera: Intrinsics, image: PhotoImage,
              references: list[ReferenceFeatures], settings: LocalisationSettings,
              first_agreement: float | None = None) -> tuple[_Pose | None, float | None, str]:
    """Of the best-supported pose and its far-apart rivals, the one whose picture agrees with
    the scan's, its agreement, and why none is taken when none is ("" when one is). The
    first candidate's agreement is measured unless given (`_best_focal` measured it)."""
    scores = [first_agreement if index == 0 and first_agreement is not None else
              photometric_agreement(image, camera, pose.camera_to_world(), references, settings)
              for index, pose in enumerate(candidates)]
    scores = [-1.0 if score is None else score for score in scores]
    best = int(np.argmax(scores))
    if scores[best] < settings.min_agreement:
        return None, scores[best], (f"its placement does not look like the scan there "
                                    f"(correlation {max(scores[best], 0.0):.2f}, "
                                    f"{settings.min_agreement:.2f} needed)")
    for index, score in enumerate(scores):
        if index != best and score >= settings.min_agreement \
                and scores[best] - score < settings.agreement_margin:
            distance, angle = pose_change(candidates[best].camera_to_world(),
                                          candidates[index].camera_to_world())
            return None, scores[best], (
                f"ambiguous: poses {distance:.2f} m and {angle:.0f} degrees apart agree with "
                f"{candidates[best].count} and {candidates[index].count} matches and look "
                f"alike (correlation {scores[best]:.2f} and {score:.2f}; a repeated pattern?)")
    return candidates[best], scores[best], ""


def _reduction(long_side: int, settings: LocalisationSettings) -> int:
    """The largest decoder reduction that keeps `decoded_long_side` pixels."""
    for reduction in (8, 4, 2):
        if long_side / reduction >= settings.decoded_long_side:
            return reduction
    return 1


def _camera(photo: PlainPhoto, focal: float) -> Intrinsics:
    return Intrinsics(focal, focal, (photo.width - 1) / 2, (photo.height - 1) / 2,
                      photo.width, photo.height)


def _correspondences(pixels: np.ndarray, descriptors: np.ndarray,
                     references: list[ReferenceFeatures], settings: LocalisationSettings
                     ) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per reference with enough matches: (world points (N, 3), photo pixels (N, 2))."""
    matcher = cv2.BFMatcher(cv2.NORM_L2)
    groups = []
    for reference in references:
        if len(reference.descriptors) < 2:
            continue
        pairs = matcher.knnMatch(descriptors, reference.descriptors, k=2)
        good = [first for first, second in (pair for pair in pairs if len(pair) == 2)
                if first.distance < settings.ratio * second.distance]
        if len(good) >= 12:
            groups.append((reference.points[[m.trainIdx for m in good]],
                           pixels[[m.queryIdx for m in good]]))
    return groups


def _agreeing(points: np.ndarray, pixels: np.ndarray, camera: Intrinsics,
              rotation: np.ndarray, translation: np.ndarray, threshold: float) -> np.ndarray:
    """Which correspondences the pose projects within `threshold` pixels, in front of it."""
    matrix = cv2.Rodrigues(rotation)[0]
    local = points @ matrix.T + translation.ravel()
    projected, _ = cv2.projectPoints(points, rotation, translation, camera.matrix, None)
    return (np.linalg.norm(projected[:, 0] - pixels, axis=1) < threshold) & (local[:, 2] > 0)


def _refined(points: np.ndarray, pixels: np.ndarray, camera: Intrinsics, rotation, translation,
             threshold: float) -> _Pose:
    """The pose refined (LM) on its inliers, three times over as they change."""
    for _ in range(3):
        inliers = _agreeing(points, pixels, camera, rotation, translation, threshold)
        if inliers.sum() < 6:
            break
        rotation, translation = cv2.solvePnPRefineLM(points[inliers], pixels[inliers],
                                                     camera.matrix, None, rotation, translation)
    return _Pose(rotation, translation,
                 _agreeing(points, pixels, camera, rotation, translation, threshold))


def _best_poses(groups, camera: Intrinsics, threshold: float, settings: LocalisationSettings
                ) -> list[_Pose]:
    """The best pose over every group's hypothesis, then its distinct rivals that other
    correspondences support about as well: a planar wall lets near poses share inliers, a
    repeated pattern does not."""
    points = np.concatenate([group[0] for group in groups])
    pixels = np.concatenate([group[1] for group in groups])
    hypotheses = []
    for group_points, group_pixels in groups:
        found, rotation, translation, inliers = cv2.solvePnPRansac(
            group_points, group_pixels, camera.matrix, None, reprojectionError=threshold,
            iterationsCount=settings.ransac_iterations, flags=getattr(cv2, settings.ransac_solver))
        if found and inliers is not None and len(inliers) >= 8:
            hypotheses.append((len(inliers), rotation, translation))
    hypotheses.sort(key=lambda hypothesis: -hypothesis[0])
    poses = [_refined(points, pixels, camera, rotation, translation, threshold)
             for _, rotation, translation in hypotheses[:settings.hypotheses]]
    poses.sort(key=lambda pose: -pose.count)
    return poses[:1] + _rivals(poses, settings) if poses else []


def _rivals(poses: list[_Pose], settings: LocalisationSettings) -> list[_Pose]:
    """The poses after the best that stand apart from it and from each other, each with
    its own inliers (not the best's) at least `ambiguous_share` of the best's."""
    kept = poses[:1]
    for pose in poses[1:]:
        own = int((pose.inliers & ~poses[0].inliers).sum())
        if own > settings.ambiguous_share * poses[0].count and \
                all(_distinct(pose, other, settings) for other in kept):
            kept.append(pose)
    return kept[1:]


def _distinct(pose: _Pose, other: _Pose, settings: LocalisationSettings) -> bool:
    """Whether two poses are far apart (`distinct_m` or `distinct_deg`)."""
    distance, angle = pose_change(pose.camera_to_world(), other.camera_to_world())
    return distance > settings.distinct_m or angle > settings.distinct_deg


def _tried_focals(photo: PlainPhoto, settings: LocalisationSettings) -> list[float]:
    """Focal lengths (pixels) of the fields of view tried when EXIF gives none."""
    long_side = max(photo.width, photo.height)
    return [long_side / 2 / np.tan(np.radians(field) / 2)
            for field in settings.fields_of_view_deg]


def _candidate_poses(photo: PlainPhoto, groups, focals: list[float], threshold: float,
                     settings: LocalisationSettings) -> list[tuple[list[_Pose], Intrinsics]]:
    """Per focal length tried (EXIF's, or a few fields of view) whose best pose has nearly
    the most inliers (`focal_share`): the best pose and its rivals, and that camera; the most
    inliers first."""
    cv2.setRNGSeed(0)  # RANSAC draws from the thread's generator: the same photo, the same pose
    tried = []
    for focal in focals:
        camera = _camera(photo, focal)
        poses = _best_poses(groups, camera, threshold, settings)
        if poses:
            tried.append((poses, camera))
    tried.sort(key=lambda entry: -entry[0][0].count)
    return [entry for entry in tried
            if entry[0][0].count >= settings.focal_share * tried[0][0][0].count]


def _best_focal(tried: list[tuple[list[_Pose], Intrinsics]], image: PhotoImage,
                references: list[ReferenceFeatures], settings: LocalisationSettings
                ) -> tuple[list[_Pose], Intrinsics, float | None]:
    """Of the focal lengths tried, the one whose best pose looks most like the scan (on a
    wall seen face-on a wrong focal length and distance gather nearly as many inliers): its
    poses, its camera and that best pose's agreement (None when only one was tried, so none
    was measured)."""
    if len(tried) == 1:
        return (*tried[0], None)
    scores = [photometric_agreement(image, camera, poses[0].camera_to_world(), references,
                                    settings) for poses, camera in tried]
    best = int(np.argmax([-1.0 if score is None else score for score in scores]))
    return (*tried[best], scores[best])


def _focal_refined(photo: PlainPhoto, points: np.ndarray, pixels: np.ndarray,
                   camera: Intrinsics, pose: _Pose, sigma: float, threshold: float
                   ) -> tuple[Intrinsics, _Pose]:
    """The focal length refined jointly with the pose on its inliers (robust least squares),
    held near the tried one by a prior of relative width `sigma`."""
    inliers = pose.inliers
    start_focal = np.log(camera.fx)
    # The prior weighs as much as all the inliers would at a typical residual.
    prior_weight = np.sqrt(inliers.sum()) * threshold / 2 / sigma

    def residuals(parameters: np.ndarray) -> np.ndarray:
        trial = _camera(photo, float(np.exp(parameters[6])))
        projected, _ = cv2.projectPoints(points[inliers], parameters[:3], parameters[3:6],
                                         trial.matrix, None)
        prior = prior_weight * (parameters[6] - start_focal)
        return np.append((projected[:, 0] - pixels[inliers]).ravel(), prior)

    start = np.concatenate([pose.rotation.ravel(), pose.translation.ravel(), [start_focal]])
    solution = optimize.least_squares(residuals, start, loss="soft_l1", f_scale=threshold / 2).x
    camera = _camera(photo, float(np.exp(solution[6])))
    return camera, _refined(points, pixels, camera, solution[:3].reshape(3, 1),
                            solution[3:6].reshape(3, 1), threshold)
