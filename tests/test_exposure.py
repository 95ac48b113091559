"""Exposure compensation: views of one wall taken with different gains and white balance
are brought back to one exposure, anchored to the views' mean."""

from __future__ import annotations

import numpy as np
import pytest

from roomrecon_addon.core.texturing.exposure import (ExposureGains, compensated_candidates,
                                                     compensated_images, estimate_gains)
from roomrecon_addon.core.texturing.views import Candidates, view_candidates
from roomrecon_addon.core.triangle_mesh import TriangleMesh
from test_seam_leveling import photo, wall

#: Per view, the RGB gain it was taken with (an auto-exposure and white balance).
GAINS = np.array([[0.75, 0.78, 0.72], [1.0, 1.02, 0.97], [1.25, 1.2, 1.3], [0.95, 0.9, 1.05]])


def facing_wall(cells: int = 16) -> TriangleMesh:
    """The seam-leveling tests' wall, its faces turned to face the cameras (+x)."""
    mesh = wall(cells)
    return TriangleMesh(mesh.vertices, mesh.faces[:, ::-1].copy())


def views_with_gains() -> tuple[list, list[np.ndarray]]:
    frames, images = [], []
    for eye, gain in zip([(2.2, 0.6, 1.0), (2.2, 0.9, 1.1), (2.2, 1.2, 0.9), (2.0, 1.4, 1.0)],
                         GAINS):
        frame, colour = photo(eye)
        frames.append(frame)
        images.append(np.clip(np.round(colour * gain * 255), 0, 255).astype(np.uint8))
    return frames, images


def test_the_gains_of_views_of_one_wall_are_found_relative_to_their_mean():
    mesh = facing_wall()
    frames, images = views_with_gains()
    candidates = view_candidates(mesh, frames, None, images=images)
    gains = estimate_gains(candidates, len(frames))
    expected = GAINS / np.exp(np.log(GAINS).mean(axis=0))
    np.testing.assert_allclose(gains.gains, expected, rtol=0.01)
    assert (gains.shared_faces > 0).all()
    fixed = compensated_candidates(candidates, gains)
    spread = [np.ptp(fixed.colours[fixed.faces == face], axis=0).max()
              for face in np.unique(fixed.faces)]
    assert np.median(spread) < 0.01


def test_an_occluder_in_one_view_does_not_bias_its_gain():
    """A dark object that the mesh lacks covers a third of one view's faces."""
    mesh = facing_wall()
    frames, images = views_with_gains()
    candidates = view_candidates(mesh, frames, None, images=images)
    hidden = (candidates.views == 1) & (candidates.faces % 3 == 0)
    candidates.colours[hidden] = 0.08
    gains = estimate_gains(candidates, len(frames))
    expected = GAINS / np.exp(np.log(GAINS).mean(axis=0))
    np.testing.assert_allclose(gains.gains, expected, rtol=0.02)


def test_views_that_share_nothing_keep_a_gain_of_one():
    candidates = Candidates(np.array([0, 1]), np.array([0, 1]), np.ones(2),
                            np.full((2, 3), 0.5))
    np.testing.assert_array_equal(estimate_gains(candidates, 2).gains, np.ones((2, 3)))


def test_compensated_images_divide_each_channel_by_its_gain():
    image = np.full((2, 2, 3), 200, np.uint8)
    gains = ExposureGains(np.array([[2.0, 1.0, 0.8]]), np.zeros(1))
    result = compensated_images([image], gains)[0]
    assert result[0, 0].tolist() == [100, 200, 250]
    assert compensated_images([image], ExposureGains(np.ones((1, 3)), np.zeros(1)))[0] is image


def test_the_report_names_each_photos_gains():
    gains = ExposureGains(GAINS, np.zeros(4))
    report = gains.to_report(["a", "b", "c", "d"])
    assert report["gains"]["c"] == pytest.approx([1.25, 1.2, 1.3])
    assert report["max"] == pytest.approx(GAINS.max(axis=0).tolist())


def test_photos_that_share_no_face_are_linked_through_the_scan_frames():
    """Two photos of two halves of a wall (taken with gains 0.8 and 1.25) and two scan
    frames that see both halves: the photos' gains come out relative to the frames' (their
    mean exposure is the anchor)."""
    rng = np.random.default_rng(1)
    albedo = rng.uniform(0.2, 0.7, (100, 3))
    faces = np.arange(100)

    def seen(view: int, which: np.ndarray, gain: float) -> Candidates:
        return Candidates(which, np.full(len(which), view), np.ones(len(which)),
                          albedo[which] * gain)

    photos = [seen(0, faces[:50], 0.8), seen(1, faces[50:], 1.25)]
    candidates = Candidates(*(np.concatenate([getattr(c, n) for c in photos])
                              for n in ("faces", "views", "quality", "colours")))
    frames = [seen(0, faces, 1.0), seen(1, faces[20:90], 1.0)]
    references = Candidates(*(np.concatenate([getattr(c, n) for c in frames])
                              for n in ("faces", "views", "quality", "colours")))
    np.testing.assert_allclose(estimate_gains(candidates, 2).gains, 1.0)
    linked = estimate_gains(candidates, 2, references=references)
    np.testing.assert_allclose(linked.gains, [[0.8] * 3, [1.25] * 3], rtol=0.01)
