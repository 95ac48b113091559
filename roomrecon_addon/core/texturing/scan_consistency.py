"""Photos without depth checked against the scan's colours: what no depth map saw.

A camera app's photo borrows the scan's depth to keep furniture off the walls behind it, but
the scan's depth holds only what its LiDAR saw: a table top seen from above by the photo and
only edge-on by the scan is in neither the mesh nor the borrowed depth, and the photo paints
the table onto the wall. The scan frames that see those wall faces show the wall. So each
face such a photo would texture is compared with the scan frames' colours of it: a face whose
colour departs from the scan's by far more than the photo's usual departure (its exposure)
is something in front of the face that only the photo saw, and the photo is no candidate
there.
"""

from __future__ import annotations

import numpy as np

from ..scan import Frame
from ..triangle_mesh import TriangleMesh, face_adjacency
from .views import Candidates, RayBlocked, ViewSettings, view_candidates

#: A face is checked where at least this many scan frames see it...
MIN_SCAN_VIEWS = 2
#: ...and the photo loses it where a channel's ratio to the scan's median colour is this many
#: times the photo's median ratio (or its inverse): wood on beige plaster is 2-3 times.
MAX_COLOUR_RATIO = 1.6
#: Around a face that departs that much, the faces of the same photo that depart this much
#: are lost too (as hysteresis thresholds an edge): a face the table top covers only in part
#: departs less than the table's own.
MIN_COLOUR_RATIO_AROUND = 1.15
#: ...as far as this many neighbours out: a patterned wall the scan sees a little off must
#: not lose its photo face by face.
GROWTH_RINGS = 2
#: Colours below this (0..1) are too dark to compare by ratio.
DARKEST = 0.03


def scan_consistent(mesh: TriangleMesh, candidates: Candidates, checked_views: np.ndarray,
                    frames: list[Frame], images: list[np.ndarray], blocked: RayBlocked | None,
                    settings: ViewSettings) -> Candidates:
    """The candidates without the (face, view) pairs of the `checked_views` ((V,) bool) whose
    colour the scan `frames` (with their RGB `images`) contradict."""
    checking = checked_views[candidates.views]
    if not checking.any() or not frames:
        return candidates
    consensus, views = _scan_colours(mesh, np.unique(candidates.faces[checking]), frames,
                                     images, blocked, settings)
    index = np.nonzero(checking)[0]
    faces = candidates.faces[index]
    judged = views[faces] >= MIN_SCAN_VIEWS
    index, faces = index[judged], faces[judged]
    log_ratio = np.log(np.maximum(candidates.colours[index], DARKEST)) \
        - np.log(np.maximum(consensus[faces], DARKEST))
    keep = np.ones(len(candidates.faces), bool)
    adjacency = face_adjacency(mesh.faces)
    for view in np.unique(candidates.views[index]):
        own = candidates.views[index] == view
        departure = np.abs(log_ratio[own] - np.median(log_ratio[own], axis=0)).max(axis=1)
        lost = _grown(faces[own], departure > np.log(MAX_COLOUR_RATIO),
                      departure > np.log(MIN_COLOUR_RATIO_AROUND), adjacency, mesh.face_count)
        keep[index[own][lost]] = False
    return candidates.subset(keep)


def _grown(faces: np.ndarray, strong: np.ndarray, weak: np.ndarray, adjacency: np.ndarray,
           face_count: int) -> np.ndarray:
    """Which of the `faces` are strong, or weak within GROWTH_RINGS neighbours (edges
    `adjacency`) of a strong one through weak ones."""
    weak_face, lost = np.zeros(face_count, bool), np.zeros(face_count, bool)
    weak_face[faces[weak | strong]] = True
    lost[faces[strong]] = True
    for _ in range(GROWTH_RINGS):
        touching = adjacency[lost[adjacency[:, 0]] | lost[adjacency[:, 1]]].ravel()
        grown = lost.copy()
        grown[touching] = True
        lost = grown & weak_face
    return lost[faces]


def _scan_colours(mesh: TriangleMesh, faces: np.ndarray, frames: list[Frame],
                  images: list[np.ndarray], blocked: RayBlocked | None, settings: ViewSettings
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Per face of the mesh, the median colour the scan frames see (F, 3) and how many see
    it (F,), found for the `faces` only (the others: none): the candidate test runs on
    those faces alone (the rays still meet the whole mesh)."""
    keep = np.zeros(mesh.face_count, bool)
    keep[faces] = True
    scan = view_candidates(mesh.subset(keep), frames, blocked, settings, images=images)
    median, counts = _median_colours(scan, len(faces))
    whole_median, whole_counts = np.zeros((mesh.face_count, 3)), np.zeros(mesh.face_count, int)
    whole_median[faces], whole_counts[faces] = median, counts
    return whole_median, whole_counts


def _median_colours(scan: Candidates, face_count: int) -> tuple[np.ndarray, np.ndarray]:
    """Per face, the median colour the scan frames see (F, 3) and how many see it (F,)."""
    order = np.argsort(scan.faces, kind="stable")
    faces, colours = scan.faces[order], scan.colours[order]
    starts = np.searchsorted(faces, np.arange(face_count))
    ends = np.searchsorted(faces, np.arange(face_count), side="right")
    counts = ends - starts
    median = np.zeros((face_count, 3))
    for count in np.unique(counts[counts > 0]):
        chosen = np.nonzero(counts == count)[0]
        rows = starts[chosen, None] + np.arange(count)
        median[chosen] = np.median(colours[rows], axis=1)
    return median, counts
