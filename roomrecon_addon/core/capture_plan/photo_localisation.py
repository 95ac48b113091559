"""Where a plain photo was taken: its pose (and focal length) found against the scan.

SIFT features of the photo are matched to those of scan frames with depth; each scan frame's
depth lifts its matched features to 3-D, so the matches are 2-D to 3-D correspondences. Each
frame's correspondences give a pose hypothesis (PnP with RANSAC); the hypotheses are scored on
the correspondences of every frame together, the best refined on its inliers (Levenberg-
Marquardt). Without an EXIF focal length, a few fields of view are tried and the focal length is
then refined with the pose. A photo is left out, with the reason, when too few correspondences
agree with one pose, or when two far-apart poses agree about equally well (a repeated pattern
such as tiles). The result is a coarse pose (centimetres); pose refinement makes it sharp.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import pose_change, to_world, unproject
from ..formats.plain_photos import PlainPhoto
from ..pipeline.lazy_import import lazy_module
from ..pipeline.parallel import parallel_map
from ..pipeline.progress import Progress, no_progress
from ..scan import Frame, Intrinsics

cv2 = lazy_module("cv2", "opencv-python-headless")
optimize = lazy_module("scipy.optimize", "scipy")

#: OpenCV's reduced decoders (flag names), by the reduction they apply.
_REDUCED_GREY = {1: "IMREAD_GRAYSCALE", 2: "IMREAD_REDUCED_GRAYSCALE_2",
                 4: "IMREAD_REDUCED_GRAYSCALE_4", 8: "IMREAD_REDUCED_GRAYSCALE_8"}


def _read_grey(path, reduction: int) -> np.ndarray | None:
    """The image decoded in grey, `reduction` (1, 2, 4 or 8) times smaller; None if unreadable."""
    return cv2.imread(str(path), getattr(cv2, _REDUCED_GREY[reduction]))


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
    #: Per-frame hypotheses scored on every frame's correspondences.
    hypotheses: int = 8
    #: A second pose this far from the best (m, degrees)...
    distinct_m: float = 0.3
    distinct_deg: float = 10.0
    #: ...with this share of the best's inliers makes the photo ambiguous.
    ambiguous_share: float = 0.7
    #: Fields of view (across the long side, degrees) tried without an EXIF focal length.
    fields_of_view_deg: tuple[float, ...] = (45.0, 55.0, 65.0, 75.0, 85.0)
    #: How far the focal length may move from EXIF's (a share, one sigma): the 35 mm
    #: equivalent is rounded to a millimetre. A wall seen face-on confounds focal length with
    #: distance, so the estimate leans on EXIF.
    exif_focal_sigma: float = 0.02
    #: The same without EXIF, from the best field of view tried.
    estimated_focal_sigma: float = 0.15


@dataclass(frozen=True)
class ReferenceFeatures:
    """A scan frame's features that have depth: world points (N, 3) and SIFT descriptors."""

    frame: str
    points: np.ndarray
    descriptors: np.ndarray


@dataclass
class Localisation:
    """One photo's localisation: the posed frame, or None and the reason."""

    photo: PlainPhoto
    frame: Frame | None
    inliers: int
    correspondences: int
    focal_source: str
    reason: str = ""

    def summary(self) -> dict:
        """The report's entry for this photo."""
        entry = {"photo": self.photo.name, "localised": self.frame is not None,
                 "inliers": self.inliers, "correspondences": self.correspondences,
                 "focal_source": self.focal_source}
        if self.frame is not None:
            entry["fx"] = round(self.frame.intrinsics.fx, 2)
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
    """Each photo localised against `references` (scan frames with depth), in parallel."""
    progress(0.0, "Features of the scan frames")
    features = reference_features(references, settings)
    progress(0.3, f"Localising {len(photos)} photos")
    return parallel_map(lambda photo: localise_photo(photo, features, settings), photos)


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
        return ReferenceFeatures(frame.name, np.zeros((0, 3)), np.zeros((0, 128), np.float32))
    keypoints, descriptors = _sift(settings).detectAndCompute(grey, None)
    pixels = (np.array([k.pt for k in keypoints], dtype=float).reshape(-1, 2) + 0.5) \
        * reduction - 0.5
    points, valid = lifted(frame, pixels)
    if descriptors is None:
        descriptors = np.zeros((0, 128), np.float32)
    return ReferenceFeatures(frame.name, points[valid], descriptors[valid])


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
                   settings: LocalisationSettings = LocalisationSettings()) -> Localisation:
    """One photo's pose (and focal length) from its matches to the references' features."""
    reduction = _reduction(max(photo.width, photo.height), settings)
    grey = _read_grey(photo.image_path, reduction)
    exif_focal = photo.focal_pixels()
    focal_source = exif_focal[1] if exif_focal else "estimated"
    if grey is None:
        return Localisation(photo, None, 0, 0, focal_source, "image is missing or unreadable")
    keypoints, descriptors = _sift(settings).detectAndCompute(grey, None)
    if descriptors is None or len(keypoints) < settings.min_inliers:
        return Localisation(photo, None, 0, 0, focal_source,
                            "too few features (a blank or blurred image)")
    pixels = (np.array([k.pt for k in keypoints], dtype=float) + 0.5) * reduction - 0.5
    groups = _correspondences(pixels, descriptors, references, settings)
    total = sum(len(group[0]) for group in groups)
    if not groups:
        return Localisation(photo, None, 0, 0, focal_source,
                            "its features match no scan frame's")
    threshold = settings.reprojection_px * reduction
    focals = [exif_focal[0]] if exif_focal else _tried_focals(photo, settings)
    sigma = settings.exif_focal_sigma if exif_focal else settings.estimated_focal_sigma
    pose, rival, camera = _focal_and_pose(photo, groups, focals, sigma, threshold, settings)
    if pose is None or pose.count < settings.min_inliers:
        count = 0 if pose is None else pose.count
        return Localisation(photo, None, count, total, focal_source,
                            f"only {count} of {total} matches agree with one pose "
                            f"({settings.min_inliers} needed)")
    if rival is not None:
        return Localisation(photo, None, pose.count, total, focal_source,
                            f"ambiguous: poses {rival[0]:.2f} m and {rival[1]:.0f} degrees "
                            f"apart agree with {pose.count} and {rival[2]} other matches "
                            "(a repeated pattern?)")
    frame = Frame(photo.name, photo.image_path, camera, pose.camera_to_world(), 0.0,
                  focal_uncertainty=sigma)
    return Localisation(photo, frame, pose.count, total, focal_source)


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


def _best_pose(groups, camera: Intrinsics, threshold: float, settings: LocalisationSettings
               ) -> tuple[_Pose | None, tuple[float, float, int] | None]:
    """The best pose over every group's hypothesis, and a distinct rival that other
    correspondences support about as well (distance m, angle degrees, its own inliers), if any:
    a planar wall lets near poses share inliers, a repeated pattern does not."""
    points = np.concatenate([group[0] for group in groups])
    pixels = np.concatenate([group[1] for group in groups])
    hypotheses = []
    for group_points, group_pixels in groups:
        found, rotation, translation, inliers = cv2.solvePnPRansac(
            group_points, group_pixels, camera.matrix, None, reprojectionError=threshold,
            iterationsCount=300, flags=cv2.SOLVEPNP_EPNP)
        if found and inliers is not None and len(inliers) >= 8:
            hypotheses.append((len(inliers), rotation, translation))
    hypotheses.sort(key=lambda hypothesis: -hypothesis[0])
    poses = [_refined(points, pixels, camera, rotation, translation, threshold)
             for _, rotation, translation in hypotheses[:settings.hypotheses]]
    if not poses:
        return None, None
    poses.sort(key=lambda pose: -pose.count)
    return poses[0], _rival(poses, settings)


def _rival(poses: list[_Pose], settings: LocalisationSettings
           ) -> tuple[float, float, int] | None:
    best = poses[0].camera_to_world()
    for pose in poses[1:]:
        distance, angle = pose_change(best, pose.camera_to_world())
        distinct = distance > settings.distinct_m or angle > settings.distinct_deg
        own = int((pose.inliers & ~poses[0].inliers).sum())
        if distinct and own > settings.ambiguous_share * poses[0].count:
            return distance, angle, own
    return None


def _tried_focals(photo: PlainPhoto, settings: LocalisationSettings) -> list[float]:
    """Focal lengths (pixels) of the fields of view tried when EXIF gives none."""
    long_side = max(photo.width, photo.height)
    return [long_side / 2 / np.tan(np.radians(field) / 2)
            for field in settings.fields_of_view_deg]


def _focal_and_pose(photo: PlainPhoto, groups, focals: list[float], sigma: float,
                    threshold: float, settings: LocalisationSettings):
    """The pose of the best focal length tried (EXIF's, or a few fields of view), then the
    focal length refined jointly with the pose on the inliers (robust least squares), held
    near the tried one by a prior of relative width `sigma`."""
    tried = []
    for focal in focals:
        camera = _camera(photo, focal)
        pose, rival = _best_pose(groups, camera, threshold, settings)
        if pose is not None:
            tried.append((pose.count, pose, rival, camera))
    if not tried:
        return None, None, _camera(photo, focals[0])
    _, pose, rival, camera = max(tried, key=lambda entry: entry[0])
    points = np.concatenate([group[0] for group in groups])
    pixels = np.concatenate([group[1] for group in groups])
    camera, pose = _focal_refined(photo, points, pixels, camera, pose, sigma, threshold)
    return pose, rival, camera


def _focal_refined(photo: PlainPhoto, points: np.ndarray, pixels: np.ndarray,
                   camera: Intrinsics, pose: _Pose, sigma: float, threshold: float
                   ) -> tuple[Intrinsics, _Pose]:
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
