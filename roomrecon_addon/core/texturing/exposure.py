"""Exposure and white-balance compensation across views.

A phone scan is auto-exposed: each frame has its own exposure and white balance, so the same
wall reads brighter in one view than in the next, and a texture stitched from several views
shows patches of different brightness that seam leveling can only partly hide. Each view v
gets a gain per channel, g_v, with the colour it sees of face f modelled as g_v * a_f (a_f
the face's own colour). In logarithms that is a sum, fitted by weighted least squares over
every face that several views see, with a Cauchy weight that discounts what one
view sees differently (an occluder the mesh lacks, a highlight, a misregistration). The
gains are anchored to a weighted geometric mean of 1, so the room's overall colour stays that
of the photos, as panorama stitching's gain compensation does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import NEAR_M, project_points
from ..pipeline.lazy_import import lazy_module
from ..pipeline.parallel import parallel_map
from ..scan import Frame
from ..triangle_mesh import TriangleMesh
from .image_sampling import sample_bilinear
from .views import Candidates, ViewSettings, depth_consistent, read_rgb8

cv2 = lazy_module("cv2", "opencv-python-headless")
sparse = lazy_module("scipy.sparse", "scipy")

#: Colours darker or brighter than this (0..1) are clipped or noise-bound in some channel
#: and tell nothing about the gain.
DARKEST, BRIGHTEST = 0.03, 0.97
#: An 8-bit level this high may be clipped: a reduced image's colour is not used where any
#: of its pixels reached it (a bright view's clipped highlights would pull its gain down).
SATURATED_LEVEL = 250


@dataclass(frozen=True)
class ExposureSettings:
    """How the gains are fitted and how far they may go."""

    #: Rounds of robust reweighting.
    iterations: int = 6
    #: The Cauchy scale of a log-colour residual: 0.03 is a 3 % disagreement.
    robust_scale: float = 0.03
    #: Weight of the prior that pulls a view's log gain to 0, against one point's evidence:
    #: only enough to fix the gains of views that share nothing. (Any more shrinks the slow
    #: drift of an auto-exposure along a walk, the weakest mode of a chain of views: a
    #: weight of 1 took 10 % off the simulated drift.)
    prior_weight: float = 1e-6
    #: Gains stay within this factor of 1 either way.
    max_gain: float = 2.0
    #: Points spread over the mesh surface (by area) whose colours the views compare.
    samples: int = 20000
    #: A view sees a point within this angle of its surface normal (colours of a matte
    #: surface hardly depend on the angle; views of texturing keep to 45 degrees).
    max_angle_deg: float = 60.0
    #: Images are compared reduced to this focal length (px): every view then averages
    #: about the same patch of surface into a colour (a sharp photo and a video frame would
    #: average textured surface differently), and a few pixels of misregistration change
    #: a colour little.
    focal_px: float = 80.0


@dataclass(frozen=True)
class ExposureGains:
    """Per view, the gain per RGB channel that its colours were taken with (1: as the
    room's mean), and how many faces it shares with other views."""

    gains: np.ndarray
    shared_faces: np.ndarray

    def to_report(self, names: list[str]) -> dict:
        """The gains by photo name, and their spread, for report.json."""
        return {"gains": {name: [round(float(g), 4) for g in gain]
                          for name, gain in zip(names, self.gains)},
                "min": [round(float(g), 4) for g in self.gains.min(axis=0)],
                "max": [round(float(g), 4) for g in self.gains.max(axis=0)]}


def view_gains(mesh: TriangleMesh, frames: list[Frame], images: list[np.ndarray],
               settings: ExposureSettings = ExposureSettings(),
               references: list[Frame] = (), reference_images: list[np.ndarray] = ()
               ) -> ExposureGains:
    """Each frame's RGB gain from what it and the other frames (and the `references`, say
    the scan's frames for a handful of photos) see of points spread over the mesh."""
    points, normals = surface_points(mesh, settings.samples)
    seen = surface_colours(points, normals, list(frames), list(images), settings)
    linked = surface_colours(points, normals, list(references), list(reference_images),
                             settings) if len(references) else None
    return estimate_gains(seen, len(frames), settings, linked)


def reduced_rgb(frame: Frame, focal_px: float) -> np.ndarray:
    """A frame's image as 8-bit RGB, decoded at the largest reduction (1/2, 1/4, 1/8) that
    keeps its focal length at least twice `focal_px` (a JPEG decodes that much faster)."""
    reduction = max(r for r in (1, 2, 4, 8) if frame.intrinsics.fx / r >= 2 * focal_px
                    or r == 1)
    return read_rgb8(frame, reduction)


def surface_points(mesh: TriangleMesh, count: int, seed: int = 0
                   ) -> tuple[np.ndarray, np.ndarray]:
    """`count` points spread uniformly over the mesh surface (by area; the same every run)
    and their faces' unit normals."""
    areas = mesh.face_areas()
    if mesh.face_count == 0 or areas.sum() <= 0:
        return np.zeros((0, 3)), np.zeros((0, 3))
    rng = np.random.default_rng(seed)
    faces = rng.choice(mesh.face_count, size=count, p=areas / areas.sum())
    u, v = rng.random(count), rng.random(count)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    corners = mesh.vertices[mesh.faces[faces]]
    points = corners[:, 0] + u[:, None] * (corners[:, 1] - corners[:, 0]) \
        + v[:, None] * (corners[:, 2] - corners[:, 0])
    return points, mesh.face_normals()[faces]


def surface_colours(points: np.ndarray, normals: np.ndarray, frames: list[Frame],
                    images: list[np.ndarray], settings: ExposureSettings) -> Candidates:
    """(point, view) pairs where a view sees a point (in the image, facing it, and where the
    frame's depth agrees), with the colour there in the view's reduced image (0..1 RGB)."""
    def seen_by(index: int) -> tuple[np.ndarray, ...]:
        frame, image = frames[index], images[index]
        k = frame.intrinsics
        pixels, depths = project_points(frame, points)
        to_camera = frame.camera_center - points
        facing = np.einsum("ij,ij->i", normals, to_camera) >= (
            np.cos(np.radians(settings.max_angle_deg)) * np.linalg.norm(to_camera, axis=1))
        inside = ((depths > NEAR_M) & facing & (pixels[:, 0] >= 0) & (pixels[:, 1] >= 0)
                  & (pixels[:, 0] <= k.width - 1) & (pixels[:, 1] <= k.height - 1))
        chosen = np.nonzero(inside)[0]
        if len(chosen) and frame.depth is not None:
            chosen = chosen[depth_consistent(frame, points[chosen], ViewSettings())]
        reduction = k.width / image.shape[1]  # the image may be decoded reduced
        scale = min(1.0, settings.focal_px * reduction / k.fx)
        small = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        below = cv2.inRange(image, (0, 0, 0), (SATURATED_LEVEL - 1,) * 3)
        whole = cv2.resize(below, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        x = (pixels[chosen, 0] + 0.5) / reduction * scale - 0.5
        y = (pixels[chosen, 1] + 0.5) / reduction * scale - 0.5
        unclipped = sample_bilinear(whole[..., None].astype(np.float32), x, y)[:, 0] >= 254.5
        colours = sample_bilinear(small, x[unclipped], y[unclipped])[:, :3] / 255.0
        chosen = chosen[unclipped]
        return chosen, np.full(len(chosen), index), colours

    parts = parallel_map(seen_by, range(len(frames)))
    if not parts:
        return Candidates(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0),
                          np.zeros((0, 3)))
    chosen, views, colours = (np.concatenate([part[i] for part in parts]) for i in range(3))
    return Candidates(chosen, views, np.ones(len(chosen)), colours)


def estimate_gains(candidates: Candidates, view_count: int,
                   settings: ExposureSettings = ExposureSettings(),
                   references: Candidates | None = None) -> ExposureGains:
    """Each view's RGB gain from the colours the (point, view) pairs see, over the points
    that at least two views see unclipped, anchored to a geometric mean of 1 over the views.
    `references` are what other views (the scan's frames) see of the same points: they link
    photos that share nothing with each other and are the anchor instead (the scan's
    average exposure); only the `view_count` views' gains are returned. A view that shares
    nothing keeps a gain of 1."""
    joint, total, anchor = candidates, view_count, np.arange(view_count)
    if references is not None and len(references.faces):
        total = view_count + int(references.views.max()) + 1
        joint = Candidates(np.concatenate([candidates.faces, references.faces]),
                           np.concatenate([candidates.views, references.views + view_count]),
                           np.concatenate([candidates.quality, references.quality]),
                           np.concatenate([candidates.colours, references.colours]))
        anchor = np.arange(view_count, total)
    log_gains, shared_faces = _log_gains(joint, total, settings)
    linked = shared_faces > 0
    if linked[anchor].any():
        log_gains -= log_gains[anchor[linked[anchor]]].mean(axis=0)
    log_gains[~linked] = 0.0
    limit = np.log(settings.max_gain)
    return ExposureGains(np.exp(np.clip(log_gains[:view_count], -limit, limit)),
                         shared_faces[:view_count])


def _log_gains(candidates: Candidates, view_count: int, settings: ExposureSettings
               ) -> tuple[np.ndarray, np.ndarray]:
    """The views' log gains (V, 3), up to a common constant, and how many shared points
    each view has."""
    usable = np.all((candidates.colours > DARKEST) & (candidates.colours < BRIGHTEST), axis=1)
    faces, views = candidates.faces[usable], candidates.views[usable]
    counts = np.bincount(faces, minlength=faces.max(initial=-1) + 1)
    shared = counts[faces] >= 2
    faces, views = faces[shared], views[shared]
    logs = np.log(candidates.colours[usable][shared])
    shared_faces = np.bincount(views, minlength=view_count)
    if not len(faces):
        return np.zeros((view_count, 3)), shared_faces
    _, face_index = np.unique(faces, return_inverse=True)
    return _fit_log_gains(logs, face_index, views, view_count, settings), shared_faces


def _fit_log_gains(logs: np.ndarray, faces: np.ndarray, views: np.ndarray, view_count: int,
                   settings: ExposureSettings) -> np.ndarray:
    """Log gains (V, 3): log colour = log gain of the view + log colour of the point, solved
    exactly by weighted least squares (the points eliminated, leaving a small system over
    the views, one right-hand side per channel), reweighted by a Cauchy function of each
    sample's residual. (Alternating between points and views converges far too slowly
    where views overlap only their neighbours along a walk.)"""
    face_count = faces.max() + 1
    pattern = sparse.csr_matrix((np.arange(1, len(logs) + 1, dtype=float), (views, faces)),
                                shape=(view_count, face_count))
    order = pattern.data.astype(np.int64) - 1
    weights = np.ones(len(logs))
    log_gain = np.zeros((view_count, 3))
    for _ in range(settings.iterations):
        per_face = np.bincount(faces, weights=weights, minlength=face_count)
        links, scaled = pattern.copy(), pattern.copy()
        links.data = weights[order]
        scaled.data = links.data / per_face[pattern.indices]
        system = (np.diag(np.bincount(views, weights=weights, minlength=view_count)
                          + settings.prior_weight) - (scaled @ links.T).toarray())
        face_sums = np.column_stack([np.bincount(faces, weights=weights * logs[:, c],
                                                 minlength=face_count) for c in range(3)])
        right = np.column_stack([np.bincount(views, weights=weights * logs[:, c],
                                             minlength=view_count) for c in range(3)]) \
            - scaled @ face_sums
        log_gain = np.linalg.solve(system, right)
        albedo = (face_sums - links.T @ log_gain) / per_face[:, None]
        residual = np.linalg.norm(logs - albedo[faces] - log_gain[views], axis=1) / np.sqrt(3)
        weights = 1.0 / (1.0 + (residual / settings.robust_scale) ** 2)
    return log_gain


def compensated_candidates(candidates: Candidates, gains: ExposureGains) -> Candidates:
    """The candidates as if every view had the room's mean exposure: colours divided by
    their view's gain, and the data quality (gradient times area) by its mean gain."""
    per_view = gains.gains[candidates.views]
    return Candidates(candidates.faces, candidates.views,
                      candidates.quality / per_view.mean(axis=1), candidates.colours / per_view)


def compensated_images(images: list[np.ndarray], gains: ExposureGains) -> list[np.ndarray]:
    """8-bit RGB images with each view's gain divided out (a lookup table per channel)."""
    levels = np.arange(256, dtype=np.float64)
    result = []
    for image, gain in zip(images, gains.gains):
        if np.allclose(gain, 1.0):
            result.append(image)
            continue
        table = np.clip(np.round(levels[:, None] / gain[None, :]), 0, 255).astype(np.uint8)
        result.append(cv2.LUT(image, table.reshape(1, 256, 3)))
    return result
