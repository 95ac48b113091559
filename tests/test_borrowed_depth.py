"""Depth borrowed from the scan for photos without their own, checked against the depth the
simulator rendered for the same photos."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from roomrecon_addon.core.formats import load_scan
from roomrecon_addon.core.texturing.borrowed_depth import REDUCTION, with_borrowed_depth
from test_pose_refinement import recaptured  # noqa: F401  (the shared fixture)


def test_borrowed_depth_matches_the_photos_own(recaptured):  # noqa: F811
    """Measured on the 4 photos: 75-95 % of the cells have depth; the median gap to the
    photo's own (simulated LiDAR) depth is 1.4-4.2 cm, with no bias (median signed gap
    within 1 cm; the nearest of the samples was 3-8 cm short), and 78 % or more of the cells
    are within 10 cm (the rest: edges of furniture, which the borrowed depth draws a cell
    wider, and the photo's 2 cm pose error)."""
    scan, photos, _ = recaptured
    with_own = load_scan(photos[0].image_path.parent.parent).frames
    borrowed = with_borrowed_depth(photos, scan.frames)
    for photo, own in zip(borrowed, with_own):
        assert photo.depth is not None and photo.image_path == own.image_path
        values = photo.load_depth()
        assert values.shape == (own.intrinsics.height // REDUCTION,
                                own.intrinsics.width // REDUCTION)
        truth = own.load_depth()
        rows = np.minimum(((np.arange(values.shape[0]) + 0.5) * truth.shape[0]
                           / values.shape[0]).astype(int), truth.shape[0] - 1)
        columns = np.minimum(((np.arange(values.shape[1]) + 0.5) * truth.shape[1]
                              / values.shape[1]).astype(int), truth.shape[1] - 1)
        sampled = truth[np.ix_(rows, columns)]
        both = (values > 0) & (sampled > 0)
        gap = np.abs(values[both] - sampled[both])
        assert both.mean() > 0.5, (photo.name, both.mean())
        assert np.median(gap) < 0.06 and np.mean(gap < 0.1) > 0.7, (photo.name, gap)
        assert abs(np.median(values[both] - sampled[both])) < 0.02, photo.name


def test_photos_with_depth_keep_theirs_and_a_scan_without_depth_lends_none(
        recaptured):  # noqa: F811
    scan, photos, _ = recaptured
    with_own = load_scan(photos[0].image_path.parent.parent).frames
    assert with_borrowed_depth(with_own, scan.frames) == with_own
    without = [replace(frame, depth=None) for frame in scan.frames]
    assert all(photo.depth is None for photo in with_borrowed_depth(photos, without))


def test_a_depth_map_with_holes_beyond_its_range_has_them_filled_from_the_scan(
        recaptured):  # noqa: F811
    """A photo's own depth cut at its median depth (what a sensor of that range would give):
    the pixels it kept stay exactly, the cut ones take the scan's depth, which agrees with
    the cut values (the photo's 2 cm pose error and furniture edges apart)."""
    from roomrecon_addon.core.texturing.borrowed_depth import HOLE_SHARE, HeldDepth

    scan, photos, _ = recaptured
    own = load_scan(photos[0].image_path.parent.parent).frames[0]
    truth = own.load_depth()
    cut = np.where(truth <= np.median(truth[truth > 0]), truth, 0.0).astype(np.float32)
    assert np.mean(cut <= 0) > HOLE_SHARE
    height, width = cut.shape
    short_range = replace(own, depth=HeldDepth(own.image_path, "held", width, height, 1.0, cut))
    (filled,) = with_borrowed_depth([short_range], scan.frames)
    values = filled.load_depth()
    assert values.shape == cut.shape
    kept, holes = cut > 0, (cut <= 0) & (truth > 0)
    np.testing.assert_array_equal(values[kept], cut[kept])
    restored = holes & (values > 0)
    assert restored.sum() > 0.7 * holes.sum()
    assert np.mean(np.abs(values[restored] - truth[restored]) < 0.1) > 0.7
