"""RoomRecon's headless pipeline: the same steps as the operators, through the same code.

    python batch/run.py --scan DIR --out DIR [--method M] [--recaptured DIR] [--layout FILE]
                        [--config settings.json] [--save-blend]
    python batch/run.py --scans DIR DIR ... --out DIR [--jobs N] [same options]
    blender -b -P batch/run.py -- --scan DIR --out DIR

Writes OUT/report.json. The scan folder is only read. Exit code 0 on success, 2 on bad
input (a one-line error naming the file), 1 on an unexpected failure.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # Blender's -P does not add it
from cli_common import empty_scene, script_arguments  # noqa: E402  (repository on sys.path)
from roomrecon_addon.core.settings import TEXTURING_METHODS  # noqa: E402


def parse_args(argv: list[str]) -> argparse.Namespace:
    """Parse the arguments after Blender's own (those after `--`), or all of them."""
    argv = script_arguments(argv)
    parser = argparse.ArgumentParser(
        prog="batch/run.py", description="Run the RoomRecon pipeline on a scan, headless.",
        allow_abbrev=False)
    scans = parser.add_mutually_exclusive_group(required=True)
    scans.add_argument("--scan", type=Path,
                       help="scan folder, or a RoomPlan .json/.usdz layout file")
    scans.add_argument("--scans", type=Path, nargs="+",
                       help="several scans, each in its own worker process; results go to "
                            "OUT/<scan name>/")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes for --scans")
    parser.add_argument("--save-blend", action="store_true",
                        help="also keep the Blender scene as OUT/room.blend")
    parser.add_argument("--out", required=True, type=Path, help="output folder")
    parser.add_argument("--config", type=Path, help="settings.json (any subset of the settings)")
    parser.add_argument("--recaptured", type=Path,
                        help="photos taken along the capture plan (a scan folder of any format)")
    parser.add_argument("--layout", type=Path,
                        help="take the layout from this file (RoomPlan JSON/USDZ, layout.json)")
    parser.add_argument("--method", choices=TEXTURING_METHODS,
                        help="texturing method (default: the settings', ours-mvstex)")
    parser.add_argument("--stop-after", choices=("capture_plan", "texturing", "export"),
                        default="export",
                        help="end the run after this step, e.g. capture_plan to take photos "
                             "along the plan before texturing (default: run every step)")
    parser.add_argument("--debug", action="store_true", help="print tracebacks of failures")
    return parser.parse_args(argv)


def write_json_atomically(path: Path, document: dict) -> None:
    """Write JSON whole or not at all: to a temporary file, then rename over `path`."""
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    with os.fdopen(handle, "w") as stream:
        json.dump(document, stream, indent=1)
    os.replace(temporary, path)


#: The pipeline's steps in order, named as in the paper's timing table.
STEPS = ["import", "capture", "layout_parsing", "loop_check", "form_floor_ceiling",
         "mesh_processing", "blur", "capture_plan", "texturing", "plane2image",
         "post_texturing", "export"]


def progress_line(name: str, milliseconds: float | None) -> None:
    """Print one line when a step starts and one when it ends."""
    number = f"[{STEPS.index(name) + 1}/{len(STEPS)}]" if name in STEPS else "[-]"
    if milliseconds is None:
        print(f"{number} {name} ...", flush=True)
    else:
        print(f"{number} {name} done in {milliseconds:.0f} ms", flush=True)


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
    """The report's "mesh" section, with how well M_original agrees with each plane."""
    from roomrecon_addon.core.plane_agreement import plane_agreement

    return {"original_faces": result.original.face_count, "filtering": result.filter_counts,
            "plane_agreement": plane_agreement(result.original, layout),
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

    return {"subplanes": len(result.plan.subplanes), "flags": flags,
            "walk_length_m": result.plan.walk_length_m, "source": result.source,
            "sampled": len(result.sampled), "recaptured": len(result.recaptured),
            "blur": {"original_mean": mean(result.blurriness),
                     "sampled_mean": mean([result.blurriness[i] for i in result.sampled]),
                     "recaptured_mean": mean(result.recaptured_blurriness)},
            "blur_ms_per_frame": blur_ms / frame_count if frame_count else None,
            "coverage": result.coverage}


def _reaches(args: argparse.Namespace, step: str) -> bool:
    """Whether the run goes as far as `step` (see --stop-after)."""
    return STEPS.index(step) <= STEPS.index(args.stop_after)


def ground_truth_metrics(scan: Path, out: Path) -> dict:
    """Plane2Image's images against a simulated scan's gt/planes (global plane-to-plane:
    where textured and not hidden by furniture), and the final images (inpainted) too."""
    from roomrecon_addon.core.plane_evaluation import evaluate_planes

    return {"plane2image": evaluate_planes(scan, out / "plane2image"),
            "final": evaluate_planes(scan, out / "planes")}


def finish_room(scene, layout, settings, clock, out: Path) -> tuple[dict, dict]:
    """Plane2Image, post-texturing, revert and export; returns the output paths and what
    post-texturing did to each plane image."""
    from roomrecon_addon.blender.gltf_export import export_room
    from roomrecon_addon.blender.plane2image import run_plane2image
    from roomrecon_addon.blender.post_texturing import post_texture_planes
    from roomrecon_addon.blender.revert import revert_layout, scene_plane_images
    from roomrecon_addon.core.post_texturing.sample_mode import SampleSettings

    run_plane2image(layout, settings.plane2image.engine, settings.plane2image.pixels_per_metre,
                    clock, out_dir=out / "plane2image")
    post = settings.post
    with clock.step("post_texturing"):
        samples = {plane: path for plane, path in (("floor", post.floor_sample),
                                                   ("ceiling", post.ceiling_sample)) if path}
        notes = post_texture_planes(None if post.inpaint_method == "none" else post.inpaint_method,
                            post.onnx_model_path or None, post.inpaint_radius, samples,
                            SampleSettings(post.sample_width_m, post.sample_height_m,
                                           post.sample_offset_m, post.sample_angle_deg))
    objects = revert_layout(scene, layout, None, scene_plane_images(layout))
    with clock.step("export"):
        exported = export_room(scene, objects, out, settings.export.file_format,
                               settings.export.image_format, settings.export.include_objects)
    for warning in exported.warnings:
        print(f"warning: {warning}", flush=True)
    outputs = {"room": str(exported.path), "plane2image": str(out / "plane2image"),
               "planes": {name: str(path) for name, path in exported.plane_images.items()}}
    return outputs, notes


def run(args: argparse.Namespace) -> dict:
    """Run every step on a fresh scene and return the report."""
    import bpy

    from roomrecon_addon.blender.capture_planning import run_acquisition
    from roomrecon_addon.blender.mesh_processing import run_mesh_processing
    from roomrecon_addon.core.capture_plan import write_plan
    from roomrecon_addon.blender.scan_import import import_scan
    from roomrecon_addon.blender.texturing import run_texturing
    from roomrecon_addon.core.settings import load_settings
    from roomrecon_addon.core.timing import StepClock

    if args.out.resolve() == args.scan.resolve() or args.scan.resolve() in args.out.resolve().parents:
        raise ValueError(f"{args.out}: the output folder must lie outside the scan folder")
    settings = load_settings(args.config)
    if args.method:
        settings.texturing.method = args.method
    if args.layout:
        settings.import_.layout_path = str(args.layout)
    args.out.mkdir(parents=True, exist_ok=True)
    empty_scene(bpy)
    clock = StepClock(progress_line)
    with clock.step("import"):
        scan = import_scan(bpy.context.scene, args.scan, settings.import_).scan
    report = {"scan": scan_summary(scan), "settings": settings.to_document()}
    if scan.layout is None:
        print("later steps skipped: the scan has no layout", flush=True)
    elif scan.frames or scan.mesh_path:
        mesh = run_mesh_processing(bpy.context.scene, scan, settings.mesh.processing(), clock,
                                   settings.mesh.separate_objects)
        report["mesh"] = mesh_summary(mesh, scan.layout)
        acquisition = run_acquisition(bpy.context.scene, scan, settings.capture, clock,
                                      mesh.filtered, args.recaptured)
        write_plan(acquisition.plan, args.out / "capture_plan.json")
        report["capture"] = capture_summary(acquisition, len(scan.frames),
                                            clock.timings_ms["blur"])
        report["outputs"] = {"capture_plan": str(args.out / "capture_plan.json")}
        if scan.frames and _reaches(args, "texturing"):
            textured = run_texturing(bpy.context.scene, scan.layout, mesh.combined, scan.frames,
                                     acquisition.sampled, acquisition.recaptured,
                                     settings.texturing, clock)
            report["texturing"] = textured.summary()
            if _reaches(args, "plane2image"):
                outputs, report["post_texturing"] = finish_room(
                    bpy.context.scene, scan.layout, settings, clock, args.out)
                report["outputs"].update(outputs)
                if (scan.root / "gt" / "planes").is_dir():
                    report["metrics"] = ground_truth_metrics(scan.root, args.out)
    else:
        print("mesh processing skipped: the scan has no depth frames or mesh", flush=True)
    report["counts"] = {"frames": len(scan.frames),
                        "sampled": report.get("capture", {}).get("sampled", 0),
                        "recaptured": report.get("capture", {}).get("recaptured", 0),
                        "faces": report.get("mesh", {}).get("combined_faces", 0)}
    report["timings_ms"] = dict(clock.timings_ms, total=round(sum(clock.timings_ms.values()), 3))
    if args.save_blend:
        blend = args.out / "room.blend"
        bpy.ops.wm.save_as_mainfile(filepath=str(blend), copy=True, compress=True)
        report.setdefault("outputs", {})["blend"] = str(blend)
    return report


def worker_command(argv: list[str], scan: Path, out: Path) -> list[str]:
    """The command line that runs one scan of a --scans batch in its own process: the same
    options, with --scan and --out in place of --scans, --out and --jobs."""
    own, skip = [], False
    for argument in script_arguments(argv):
        if skip and not argument.startswith("--"):
            continue
        skip = argument.split("=", 1)[0] in ("--scans", "--out", "--jobs")
        if not skip:
            own.append(argument)
    bpy = sys.modules.get("bpy")  # preloaded when Blender runs this script, never imported here
    blender = bpy.app.binary_path if bpy is not None else ""
    runner = [blender, "-b", "-P", __file__, "--"] if blender else [sys.executable, __file__]
    return runner + ["--scan", str(scan), "--out", str(out)] + own


def run_many(args: argparse.Namespace, argv: list[str]) -> int:
    """Process every scan of --scans in parallel worker processes; a line per finished scan,
    OUT/summary.json, and a non-zero exit code when any scan failed."""
    import subprocess
    from concurrent.futures import ThreadPoolExecutor

    names = [scan.resolve().name for scan in args.scans]
    if len(set(names)) != len(names):
        print("error: --scans needs scans with distinct folder names", file=sys.stderr)
        return 2

    commands = [worker_command(argv, scan, args.out / name)
                for scan, name in zip(args.scans, names)]

    def one(scan: Path, name: str, command: list[str]) -> dict:
        result = subprocess.run(command, capture_output=True, text=True)
        lines = result.stderr.strip().splitlines()
        error = ((lines[-1] if lines else f"exit code {result.returncode}, nothing on stderr")
                 if result.returncode else "")
        print(f"{name}: {'done' if result.returncode == 0 else 'FAILED: ' + error}",
              flush=True)
        return {"scan": str(scan), "out": str(args.out / name), "exit_code": result.returncode,
                "error": error}

    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        results = list(pool.map(one, args.scans, names, commands))
    write_json_atomically(args.out / "summary.json", {"scans": results})
    failed = [r for r in results if r["exit_code"]]
    print(f"{len(results) - len(failed)} of {len(results)} scans done; "
          f"summary: {args.out / 'summary.json'}", flush=True)
    return max((r["exit_code"] for r in failed), default=0)


def main(argv: list[str]) -> int:
    """Entry point; returns the process exit code."""
    args = parse_args(argv)
    if args.scans:
        return run_many(args, argv)
    from roomrecon_addon.core.errors import RoomReconError

    try:
        report = run(args)
    except (RoomReconError, ValueError, OSError) as error:
        if args.debug:
            traceback.print_exc()
        print(f"error: {error}", file=sys.stderr, flush=True)
        return 2
    except Exception as error:  # noqa: BLE001 - batch must end with one line and a code
        if args.debug:
            traceback.print_exc()
        print(f"error: unexpected {type(error).__name__}: {error}", file=sys.stderr, flush=True)
        return 1
    write_json_atomically(args.out / "report.json", report)
    print(f"report: {args.out / 'report.json'}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
