"""What a capture plan is made of: its settings, its targets (sub-planes with their cameras)
and the plan in walking order."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

#: (camera position (3,), target points (N, 3)) -> share of the sight lines that are blocked.
LineOfSight = Callable[[np.ndarray, np.ndarray], float]


@dataclass(frozen=True)
class PlanSettings:
    """Divide-and-conquer parameters; the paper's 5 m limit and mid-wall camera height."""

    margin: float = 0.1
    max_distance: float = 5.0
    min_subplane_m: float = 0.3
    wall_clearance_m: float = 0.2
    eye_height_m: float = 1.5
    full_floor_ceiling: bool = False
    max_blocked: float = 0.1


@dataclass
class SubPlane:
    """One target: a rectangle of a plane and the camera that photographs it."""

    plane: str
    extent: tuple[float, float, float, float]
    corners: np.ndarray
    position: np.ndarray
    view_direction: np.ndarray
    up: np.ndarray
    distance: float
    fov_deg: tuple[float, float]
    flags: list[str] = field(default_factory=list)
    #: For a sample photo: the whole plane's rectangle, anywhere in which it may be taken.
    region: np.ndarray | None = None

    @property
    def center(self) -> np.ndarray:
        return self.corners.mean(axis=0)

    @property
    def size(self) -> tuple[float, float]:
        s0, s1, t0, t1 = self.extent
        return s1 - s0, t1 - t0


@dataclass
class CapturePlan:
    """Sub-planes in walking order, and the portrait field of view they were planned with."""

    subplanes: list[SubPlane]
    fov_deg: tuple[float, float]
    walk_length_m: float = 0.0
