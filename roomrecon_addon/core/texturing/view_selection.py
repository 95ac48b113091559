"""View selection for every face of M_combined: candidates, data costs and the MRF."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..scan import Frame
from ..triangle_mesh import TriangleMesh, face_adjacency
from .exposure import ExposureGains, compensated_candidates
from .mrf import NONE, LabelProblem, energy, select_views
from .views import (Candidates, RayBlocked, ViewSettings, remove_photometric_outliers,
                    view_candidates)


@dataclass(frozen=True)
class SelectionSettings:
    """MVS-Texturing's Potts weight on label changes, and the outlier test."""

    smoothness: float = 0.3
    outlier_removal: bool = False
    iterations: int = 40


@dataclass
class ViewSelection:
    """Per face, the chosen frame index plus one (NONE = 0: untextured), and its energy."""

    labels: np.ndarray
    candidates: Candidates
    problem: LabelProblem
    energy: float
    #: Each view's exposure gains, when they were compensated.
    gains: ExposureGains | None = None

    @property
    def textured_share(self) -> float:
        return float(np.mean(self.labels != NONE)) if len(self.labels) else 0.0


def label_problem(mesh: TriangleMesh, candidates: Candidates, smoothness: float) -> LabelProblem:
    """The MRF of a mesh's candidates: labels are frame index + 1."""
    return LabelProblem.build(mesh.face_count, candidates.faces, candidates.views + 1,
                              candidates.costs, face_adjacency(mesh.faces), smoothness)


def select_face_views(mesh: TriangleMesh, frames: list[Frame], blocked: RayBlocked | None,
                      view_settings: ViewSettings = ViewSettings(),
                      settings: SelectionSettings = SelectionSettings(),
                      progress: Callable[[float, str], None] = lambda f, t: None,
                      images: list[np.ndarray] | None = None,
                      gains: ExposureGains | None = None) -> ViewSelection:
    """Candidates per face, compensated for the views' exposure `gains` when given, and
    optional photometric outlier removal, then LBP + ICM."""
    candidates = view_candidates(mesh, frames, blocked, view_settings, progress, images)
    return select_among(mesh, candidates, settings, progress, gains)


def select_among(mesh: TriangleMesh, candidates: Candidates,
                 settings: SelectionSettings = SelectionSettings(),
                 progress: Callable[[float, str], None] = lambda f, t: None,
                 gains: ExposureGains | None = None) -> ViewSelection:
    """The views chosen among given candidates (compensated for `gains` when given, outliers
    removed when asked), by LBP + ICM."""
    if gains is not None:
        candidates = compensated_candidates(candidates, gains)
    if settings.outlier_removal:
        candidates = remove_photometric_outliers(candidates)
    progress(0.9, "Selecting views")
    problem = label_problem(mesh, candidates, settings.smoothness)
    labels = select_views(problem, settings.iterations)
    return ViewSelection(labels, candidates, problem, energy(problem, labels), gains)
