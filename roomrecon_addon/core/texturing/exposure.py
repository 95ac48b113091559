"""Exposure and white-balance compensation across views.

A phone scan is auto-exposed: each frame has its own exposure and white balance, so the same
wall reads brighter in one view than in the next, and a texture stitched from several views
shows patches of different brightness that seam leveling can only partly hide. Each view v
gets a gain per channel, g_v, with the colour it sees of face f modelled as g_v * a_f (a_f
the face's own colour). In logarithms that is a sum, fitted by alternating weighted least
squares over every face that several views see, with a Cauchy weight that discounts what one
view sees differently (an occluder the mesh lacks, a highlight, a misregistration). The
gains are anchored to a weighted geometric mean of 1, so the room's overall colour stays that
of the photos, as panorama stitching's gain compensation does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..pipeline.lazy_import import lazy_module
from .views import Candidates

cv2 = lazy_module("cv2", "opencv-python-headless")

#: Colours darker or brighter than this (0..1) are clipped or noise-bound in some channel
#: and tell nothing about the gain.
DARKEST, BRIGHTEST = 0.03, 0.97


@dataclass(frozen=True)
class ExposureSettings:
    """How the gains are fitted and how far they may go."""

    iterations: int = 30
    #: The Cauchy scale of a log-colour residual: 0.1 is a 10 % disagreement.
    robust_scale: float = 0.1
    #: Weight of the prior that pulls a view's log gain to 0, against one face's evidence;
    #: it only matters for a view that shares almost nothing with the others.
    prior_weight: float = 1.0
    #: Gains stay within this factor of 1 either way.
    max_gain: float = 2.0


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


def estimate_gains(candidates: Candidates, view_count: int,
                   settings: ExposureSettings = ExposureSettings()) -> ExposureGains:
    """Each view's RGB gain from the colours the candidate (face, view) pairs see, over the
    faces that at least two views see (unsaturated)."""
    usable = np.all((candidates.colours > DARKEST) & (candidates.colours < BRIGHTEST), axis=1)
    faces, views = candidates.faces[usable], candidates.views[usable]
    counts = np.bincount(faces, minlength=faces.max(initial=-1) + 1)
    shared = counts[faces] >= 2
    faces, views = faces[shared], views[shared]
    logs = np.log(candidates.colours[usable][shared])
    shared_faces = np.bincount(views, minlength=view_count)
    if not len(faces):
        return ExposureGains(np.ones((view_count, 3)), shared_faces)
    _, face_index = np.unique(faces, return_inverse=True)
    log_gains = np.column_stack([_fit_channel(logs[:, c], face_index, views, view_count,
                                              settings) for c in range(3)])
    limit = np.log(settings.max_gain)
    return ExposureGains(np.exp(np.clip(log_gains, -limit, limit)), shared_faces)


def _fit_channel(logs: np.ndarray, faces: np.ndarray, views: np.ndarray, view_count: int,
                 settings: ExposureSettings) -> np.ndarray:
    """Log gains of one channel: alternate the faces' log colours and the views' log gains,
    reweighting by a Cauchy function of the residuals, then anchor their weighted mean."""
    face_count = faces.max() + 1
    log_gain = np.zeros(view_count)
    weights = np.ones(len(logs))
    for _ in range(settings.iterations):
        albedo = (np.bincount(faces, weights=weights * (logs - log_gain[views]),
                              minlength=face_count)
                  / np.maximum(np.bincount(faces, weights=weights, minlength=face_count),
                               1e-12))
        residual_sum = np.bincount(views, weights=weights * (logs - albedo[faces]),
                                   minlength=view_count)
        log_gain = residual_sum / (np.bincount(views, weights=weights, minlength=view_count)
                                   + settings.prior_weight)
        residual = logs - albedo[faces] - log_gain[views]
        weights = 1.0 / (1.0 + (residual / settings.robust_scale) ** 2)
    usage = np.bincount(views, minlength=view_count).astype(float)
    return log_gain - (usage * log_gain).sum() / max(usage.sum(), 1.0)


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
