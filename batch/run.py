"""RoomRecon's headless pipeline: the same steps as the operators, through the same code.

    python batch/run.py --scan DIR --out DIR [--method M] [--recaptured DIR] [--layout FILE]
                        [--config settings.json] [--save-blend]
    python batch/run.py --scans DIR DIR ... --out DIR [--jobs N | --cluster tcp://HOST:8786]
                        [same options]
    blender -b -P batch/run.py -- --scan DIR --out DIR

Writes OUT/report.json (and refined_transforms.json: the texture photos' refined poses, in
nerfstudio's format). The scan folder is only read. Exit code 0 on success, 2 on bad
input (a one-line error naming the file), 1 on an unexpected failure.
"""

from __future__ import annotations

import argparse
import signal
import sys
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # Blender's -P does not add it
from cli_common import empty_scene, script_arguments  # noqa: E402  (repository on sys.path)
from scan_workers import INTERRUPTED  # noqa: E402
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
    parser.add_argument("--cluster", metavar="ADDRESS",
                        help="run --scans on a Dask distributed cluster, one task per scan: "
                             "its scheduler's address, e.g. tcp://10.0.0.5:8786")
    parser.add_argument("--save-blend", action="store_true",
                        help="also keep the Blender scene as OUT/room.blend")
    parser.add_argument("--out", required=True, type=Path, help="output folder")
    parser.add_argument("--config", type=Path, help="settings.json (any subset of the settings)")
    parser.add_argument("--recaptured", type=Path,
                        help="sharp photos of the room: a scan folder of any format, or a "
                             "folder of plain images without poses (localised against the scan)")
    parser.add_argument("--layout", type=Path,
                        help="take the layout from this file (RoomPlan JSON/USDZ, layout.json)")
    parser.add_argument("--method", choices=TEXTURING_METHODS,
                        help="texturing method (default: the settings', ours-mvstex)")
    parser.add_argument("--stop-after", choices=("capture_plan", "texturing", "export"),
                        default="export",
                        help="end the run after this step, e.g. capture_plan to take photos "
                             "along the plan before texturing (default: run every step)")
    parser.add_argument("--debug", action="store_true", help="print tracebacks of failures")
    args = parser.parse_args(argv)
    if args.cluster and not args.scans:
        parser.error("--cluster runs the scans of --scans")
    return args


def write_json_atomically(path: Path, document: dict) -> None:
    """Write JSON whole or not at all (core.formats.jsondoc.write_json)."""
    from roomrecon_addon.core.formats.jsondoc import write_json

    write_json(path, document)


def progress_line(name: str, milliseconds: float | None, part: str | None = None) -> None:
    """Print one line when a timed part of a step starts and one when it ends."""
    from roomrecon_addon.core.pipeline.steps import TIMINGS

    number = f"[{TIMINGS.index(name) + 1}/{len(TIMINGS)}]" if name in TIMINGS else "[-]"
    label = f"{name}: {part}" if part else name
    if milliseconds is None:
        print(f"{number} {label} ...", flush=True)
    else:
        print(f"{number} {label} done in {milliseconds:.0f} ms", flush=True)


#: Where --stop-after ends the run: after that step of core.pipeline.steps.PIPELINE.
STOP_AFTER = {"capture_plan": "capture", "texturing": "texturing", "export": "export"}


def ground_truth_metrics(scan: Path, out: Path, pixels_per_metre: float) -> dict:
    """Plane2Image's images against a simulated scan's gt/planes (global plane-to-plane:
    where textured and not hidden by furniture), and the final images (inpainted) too, with
    whether each reads as its material over the whole plane (LBP)."""
    from roomrecon_addon.core.evaluation.plane_evaluation import evaluate_planes

    return {"plane2image": evaluate_planes(scan, out / "plane2image"),
            "final": evaluate_planes(scan, out / "planes",
                                     material_pixels_per_metre=pixels_per_metre)}


def refuse_output_inside_inputs(out: Path, scan: Path, photos: Path | None) -> None:
    """ValueError when OUT is, lies inside, or holds a folder the run reads: the scan's
    folder (a file given as the scan, metadata.json or a RoomPlan Room.json, is read with the
    folder around it) or the photos' folder. A run replaces OUT's contents, so an input inside
    it would be deleted. Paths are compared resolved (links followed)."""
    out = out.resolve()
    inputs = [(scan.resolve().parent if scan.is_file() else scan.resolve(), "the scan folder")]
    if photos is not None:
        inputs.append((photos.resolve(), "the photos folder"))
    for folder, what in inputs:
        if out == folder or folder in out.parents:
            raise ValueError(f"{out}: the output folder must lie outside {what} {folder}")
        if out in folder.parents:
            raise ValueError(f"{out}: the output folder must not hold {what} {folder}")


def steps_for(scan, stop_after: str) -> list[str]:
    """The steps after import that this scan can go through, up to --stop-after."""
    from roomrecon_addon.core.pipeline.steps import PIPELINE

    names = [step.name for step in PIPELINE]
    names = names[1:names.index(STOP_AFTER[stop_after]) + 1]
    if scan.layout is None and (scan.frames or scan.mesh_path):
        print("the scan has no layout: mesh processing estimates one", flush=True)
    if not (scan.frames or scan.mesh_path):
        print("mesh processing skipped: the scan has no depth frames or mesh", flush=True)
        return []
    return names if scan.frames else [name for name in names if name in ("mesh", "capture")]


def run(args: argparse.Namespace, out: Path) -> dict:
    """Run every step on a fresh scene, writing into the folder `out`, and return the report."""
    import bpy

    from roomrecon_addon.blender.pipeline import PipelineState, RunOptions, run_steps
    from roomrecon_addon.core.capture_plan.plan import write_plan
    from roomrecon_addon.core.formats.layout_file import write_layout_file
    from roomrecon_addon.core.capture_plan.photo_assignment import uncovered_lines
    from roomrecon_addon.core.capture_plan.photo_localisation import localisation_lines
    from roomrecon_addon.core.settings import load_settings
    from roomrecon_addon.core.texturing.texture_sources import source_lines
    from roomrecon_addon.core.pipeline.timing import StepClock

    settings = load_settings(args.config)
    if args.method:
        settings.texturing.method = args.method
    if args.layout:
        settings.import_.layout_path = str(args.layout)
    empty_scene(bpy)
    clock, state = StepClock(progress_line), PipelineState()
    options = RunOptions(args.scan, args.recaptured, out)
    run_steps(["import"], bpy.context.scene, state, settings, clock, options)
    state.report["settings"] = settings.to_document()
    for warning in state.scan.warnings:
        print(f"warning: {warning}", file=sys.stderr, flush=True)
    steps = steps_for(state.scan, args.stop_after)
    planning = [name for name in steps if name in ("mesh", "capture")]
    run_steps(planning, bpy.context.scene, state, settings, clock, options)
    outputs = state.report.setdefault("outputs", {})
    if state.mesh is not None:  # the layout the room is built on, and the plan, come first
        write_layout_file(state.layout, out / "layout.json")
        outputs["layout"] = str(out / "layout.json")
    if state.acquisition is not None:
        write_plan(state.acquisition.plan, out / "capture_plan.json")
        outputs["capture_plan"] = str(out / "capture_plan.json")
    run_steps([name for name in steps if name not in planning], bpy.context.scene, state,
              settings, clock, options)
    for warning in state.exported.warnings if state.exported else []:
        print(f"warning: {warning}", file=sys.stderr, flush=True)
    report = state.report
    if state.acquisition is not None and args.recaptured:
        for line in localisation_lines(state.acquisition.localisations):
            print(f"photos: {line}", flush=True)
        for line in uncovered_lines(state.acquisition.coverage):
            print(f"capture plan: {line}", flush=True)
    if state.textured is not None:
        for line in source_lines(state.textured.sources):
            print(f"texture sources: {line}", flush=True)
        write_json_atomically(out / "refined_transforms.json",
                              state.textured.registration())
        outputs["refined_transforms"] = str(out / "refined_transforms.json")
    if state.exported and (state.scan.root / "gt" / "planes").is_dir():
        report["metrics"] = ground_truth_metrics(state.scan.root, out,
                                                 settings.plane2image.pixels_per_metre)
    report["counts"] = {"frames": len(state.scan.frames),
                        "sampled": report.get("capture", {}).get("sampled", 0),
                        "recaptured": report.get("capture", {}).get("recaptured", 0),
                        "faces": report.get("mesh", {}).get("combined_faces", 0)}
    report["timings_ms"] = dict(clock.timings_ms, total=round(sum(clock.timings_ms.values()), 3))
    if args.save_blend:
        blend = out / "room.blend"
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
        skip = argument.split("=", 1)[0] in ("--scans", "--out", "--jobs", "--cluster")
        if not skip:
            own.append(argument)
    bpy = sys.modules.get("bpy")  # preloaded when Blender runs this script, never imported here
    blender = bpy.app.binary_path if bpy is not None else ""
    runner = [blender, "-b", "-P", __file__, "--"] if blender else [sys.executable, __file__]
    return runner + ["--scan", str(scan), "--out", str(out)] + own


def run_many(args: argparse.Namespace, argv: list[str]) -> int:
    """Process every scan of --scans in its own process, on this machine or on a Dask
    cluster; a line per finished scan, OUT/summary.json (also when interrupted: the scans
    that finished, the others marked interrupted), and a non-zero exit code when any scan
    failed."""
    from contextlib import closing

    from scan_workers import scan_workers

    names = [scan.resolve().name for scan in args.scans]
    if len(set(names)) != len(names):
        print("error: --scans needs scans with distinct folder names", file=sys.stderr)
        return 2
    try:
        workers = scan_workers(args.cluster, args.jobs)
    except OSError as error:
        print(f"error: --cluster {args.cluster}: cannot reach the scheduler ({one_line(error)})",
              file=sys.stderr)
        return 2
    commands = [worker_command(argv, scan, args.out / name)
                for scan, name in zip(args.scans, names)]
    results: dict[int, dict] = {}
    try:
        with closing(workers.completed(commands)) as completed:
            for index, exit_code, stderr in completed:
                results[index] = scan_result(args.scans[index], args.out / names[index],
                                             exit_code, stderr)
                print(f"{names[index]}: " + (f"FAILED: {results[index]['error']}"
                                             if exit_code else "done"), flush=True)
    except KeyboardInterrupt:
        write_summary(args, names, results)
        raise
    failed = write_summary(args, names, results)
    print(f"{len(results) - len(failed)} of {len(results)} scans done; "
          f"summary: {args.out / 'summary.json'}", flush=True)
    return max((r["exit_code"] for r in failed), default=0)


def scan_result(scan: Path, out: Path, exit_code: int, stderr: str) -> dict:
    """One scan's line of summary.json: its last stderr line is its error."""
    lines = stderr.strip().splitlines()
    error = ((lines[-1] if lines else f"exit code {exit_code}, nothing on stderr")
             if exit_code else "")
    return {"scan": str(scan), "out": str(out), "exit_code": exit_code, "error": error}


def write_summary(args: argparse.Namespace, names: list[str], results: dict[int, dict]) -> list:
    """OUT/summary.json in the order of --scans, a scan that did not finish marked
    interrupted; returns the failed scans' lines."""
    lines = [results.get(index) or {"scan": str(scan), "out": str(args.out / name),
                                    "exit_code": INTERRUPTED, "error": "interrupted"}
             for index, (scan, name) in enumerate(zip(args.scans, names))]
    args.out.mkdir(parents=True, exist_ok=True)
    write_json_atomically(args.out / "summary.json", {"scans": lines})
    return [line for line in lines if line["exit_code"]]


class _Interruption:
    """Whether Ctrl-C or SIGTERM has arrived. The signal raises KeyboardInterrupt where the
    program happens to be, and a library may wrap it (an operator's exception becomes
    RuntimeError in bpy): the run then still ends as interrupted."""

    received = False

    @classmethod
    def handle(cls, signal_number, frame) -> None:
        cls.received = True
        raise KeyboardInterrupt


def main(argv: list[str]) -> int:
    """Entry point; returns the process exit code."""
    args = parse_args(argv)
    signal.signal(signal.SIGINT, _Interruption.handle)
    signal.signal(signal.SIGTERM, _Interruption.handle)
    try:
        return run_many(args, argv) if args.scans else run_one(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr, flush=True)
        return INTERRUPTED


def run_one(args: argparse.Namespace) -> int:
    """One scan: the run, its report, and the exit code (2 for bad input, 1 for a bug). The
    run is written beside OUT and replaces OUT's contents only when it succeeds."""
    from roomrecon_addon.core.errors import RoomReconError
    from roomrecon_addon.core.output_folder import publish, relocated, staged

    try:
        refuse_output_inside_inputs(args.out, args.scan, args.recaptured)
        with staged(args.out) as staging:
            report = relocated(run(args, staging), staging, args.out)
            write_json_atomically(staging / "report.json", report)
            publish(staging, args.out)
    except Exception as error:  # noqa: BLE001 - batch must end with one line and a code
        if _Interruption.received:
            raise KeyboardInterrupt from error
        if args.debug:
            traceback.print_exc()
        if isinstance(error, (RoomReconError, ValueError, OSError)):
            print(f"error: {one_line(error)}", file=sys.stderr, flush=True)
            return 2
        print(f"error: unexpected {type(error).__name__}: {one_line(error)}", file=sys.stderr,
              flush=True)
        return 1
    print(f"report: {args.out / 'report.json'}", flush=True)
    return 0


def one_line(error: BaseException) -> str:
    """An error's message on one line (a library's may span several), as --scans records it;
    an OSError that names its file in its message loses the "[Errno N]" before it."""
    text = str(error)
    if isinstance(error, OSError) and error.filename is None and error.strerror:
        text = error.strerror
    return "; ".join(line.strip() for line in text.splitlines() if line.strip())


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
