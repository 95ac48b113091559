"""The simulated rooms the benchmarks measure on, and the photos a user would take along
their capture plans, simulated once and cached in .cache/ (deterministic by seed)."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

from cli_common import REPO, empty_scene

SAMPLE_CACHE = REPO / ".cache"


def cached_sample_scan(name: str, frames: int, width: int = 640, height: int = 480,
                       image_format: str = "png") -> Path:
    """A simulated sample-room scan under .cache/, generated the first time it is needed."""
    from roomrecon_addon.blender.simulated_scan import generate_scan
    from roomrecon_addon.core.simulation.capture import CaptureSettings

    folder = SAMPLE_CACHE / name
    if not (folder / "scan.json").is_file():
        print(f"simulating {folder} ({frames} frames) ...", flush=True)
        generate_scan("sample", folder, 0, CaptureSettings(frames=frames, width=width,
                                                           height=height,
                                                           image_format=image_format),
                      overwrite=True)
    return folder


def cached_room_scan(room: str, phone_exposure: bool = False) -> Path:
    """A built-in room simulated with the default capture (as `make demo` does), or with a
    phone's auto-exposure and white balance (its photos too), cached."""
    if room == "sample" and not phone_exposure:
        return cached_sample_scan("sample-room", 120)
    from roomrecon_addon.blender.simulated_scan import generate_scan
    from roomrecon_addon.core.simulation.capture import PHONE_EXPOSURE, CaptureSettings

    folder = SAMPLE_CACHE / (f"{room}-exposure-room" if phone_exposure else f"{room}-room")
    if not (folder / "scan.json").is_file():
        print(f"simulating {folder} ...", flush=True)
        capture = CaptureSettings(**PHONE_EXPOSURE) if phone_exposure else CaptureSettings()
        generate_scan(room, folder, 0, capture, overwrite=True)
    return folder


def texturing_inputs(scan_dir: Path, recapture_settings=None, photos_suffix: str = ""):
    """M_combined, C_sampled and C_recaptured (default placement and pose noise, or
    `recapture_settings`; cached in .cache/ beside the scan, the folder name ending in
    `photos_suffix`) of a simulated scan: the pipeline's import, mesh and capture steps,
    then the photos a user takes along the plan."""
    import bpy

    from roomrecon_addon.blender.pipeline import PipelineState, RunOptions, run_steps
    from roomrecon_addon.blender.simulated_scan import recapture
    from roomrecon_addon.core.capture_plan.plan import write_plan
    from roomrecon_addon.core.formats import load_scan
    from roomrecon_addon.core.settings import Settings
    from roomrecon_addon.core.pipeline.timing import StepClock

    empty_scene(bpy)
    state = run_steps(["import", "mesh", "capture"], bpy.context.scene, PipelineState(),
                      Settings(), StepClock(), RunOptions(scan_dir))
    from roomrecon_addon.core.simulation.capture import RecaptureSettings

    settings = recapture_settings or RecaptureSettings()
    photos = recaptured_folder(scan_dir, photos_suffix)
    if not _current_recapture(photos, settings):
        with tempfile.TemporaryDirectory() as folder:
            write_plan(state.acquisition.plan, Path(folder) / "capture_plan.json")
            recapture(scan_dir, Path(folder) / "capture_plan.json", photos, settings=settings,
                      overwrite=True)
    return state.scan, state.combined, state.acquisition.sampled, load_scan(photos).frames


def _current_recapture(photos: Path, settings) -> bool:
    """Whether a cached C_recaptured exists and was taken with these settings (a cache from
    older settings, say PNG photos, is taken again)."""
    from dataclasses import asdict

    truth = photos / "gt" / "recaptured.json"
    return (photos / "scan.json").is_file() and truth.is_file() and \
        json.loads(truth.read_text()).get("settings") == asdict(settings)


def recaptured_folder(scan_dir: Path, suffix: str = "") -> Path:
    """Where texturing_inputs caches a simulated scan's C_recaptured photos."""
    return scan_dir.parent / f"{scan_dir.name}-recaptured{suffix}"
