"""The sections each pipeline step adds to report.json, from its result."""

from __future__ import annotations

from ..mesh_processing.layout_estimation import ESTIMATED_SOURCE
from ..mesh_processing.plane_agreement import plane_agreement


def scan_summary(scan) -> dict:
    """The report's "scan" section."""
    layout = scan.layout
    return {"path": str(scan.root.resolve()), "format": scan.format,
            "frames": len(scan.frames), "walls": len(layout.walls) if layout else 0,
            "closed": bool(layout and layout.closed),
            "floor_height": layout.floor_height if layout else None,
            "ceiling_height": layout.ceiling_height if layout else None,
            "openings": len(layout.openings()) if layout else 0,
            "warnings": list(scan.warnings)}


def mesh_summary(result, layout) -> dict:
    """The report's "mesh" section: how well M_original agrees with each plane of the layout
    mesh processing used (fitted, unless fitting was off) and of the given `layout`, and
    what fitting did to each plane. An estimated layout (the scan had none, or the settings
    asked) is described by its walls and whether they close."""
    estimated = result.layout.source == ESTIMATED_SOURCE
    fitted = result.layout is not layout and layout is not None and not estimated
    return {"original_faces": result.original.face_count, "filtering": result.filter_counts,
            "layout_source": "estimated" if estimated else "given",
            "layout_walls": len(result.layout.walls),
            "plane_agreement": plane_agreement(result.original, result.layout),
            "plane_agreement_before_fit": plane_agreement(result.original, layout)
            if fitted else None,
            "layout_fit": {name: fit.to_report() for name, fit in result.layout_fits.items()},
            "layout_faces": result.layout_mesh.face_count,
            "combined_faces": result.combined.face_count, "closed": result.loop.closed,
            "mbb": {"center": result.mbb.center.tolist(), "width": result.mbb.width,
                    "height": result.mbb.height, "align": result.mbb.align.tolist()},
            "warnings": result.warnings}


def capture_summary(result, frame_count: int, blur_ms: float) -> dict:
    """The report's "capture" section: plan, C_sampled, C_recaptured and coverage."""
    flags: dict[str, int] = {}
    for subplane in result.plan.subplanes:
        for flag in subplane.flags:
            flags[flag] = flags.get(flag, 0) + 1

    def mean(values) -> float | None:
        return float(sum(values) / len(values)) if values else None

    summary = {"subplanes": len(result.plan.subplanes), "flags": flags,
            "walk_length_m": result.plan.walk_length_m, "source": result.source,
            "sampled": len(result.sampled), "recaptured": len(result.recaptured),
            "blur": {"original_mean": mean(result.blurriness),
                     "sampled_mean": mean([result.blurriness[i] for i in result.sampled]),
                     "recaptured_mean": mean(result.recaptured_blurriness)},
            "blur_ms_per_frame": blur_ms / frame_count if frame_count else None,
            "coverage": result.coverage}
    if result.localisations:
        summary["localisation"] = result.localisation_summary()
    return summary
