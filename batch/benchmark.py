"""Benchmarks: quality against ground truth and speed against the paper's figures.

    python batch/benchmark.py planes --scan DIR --pred DIR [--json FILE] [--include-hidden]
    python batch/benchmark.py simulate [--runs 3] [--room sample]
    python batch/benchmark.py mesh [--runs 5] [--fusion-frames 300]
    python batch/benchmark.py capture [--runs 50]
    python batch/benchmark.py texture [--runs 3] [--methods ours-mvstex,mvstex,...]
                                      [--rooms sample,sample-phone]
    python batch/benchmark.py exposure [--rooms sample,lshape] [--methods ours-mvstex,mvstex]
    python batch/benchmark.py poseless [--rooms sample]
    python batch/benchmark.py offplan [--rooms sample,lshape]
    python batch/benchmark.py finish [--rooms sample,lshape] [--methods exemplar,telea]
    python batch/benchmark.py plane2image [--runs 3] [--engines DIRECT,WORKBENCH,CYCLES_BAKE]
    python batch/benchmark.py export [--runs 3]
    python batch/benchmark.py pipeline [--runs 3]
    python batch/benchmark.py scale [--frames 1000]
    python batch/benchmark.py paper [--rooms sample,lshape,open] [--real] [--json FILE]

Speed figures are medians of several runs, printed beside their targets.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # Blender's -P does not add it
from cli_common import REPO, empty_scene, script_arguments  # noqa: E402
from benchmark_rooms import cached_room_scan, cached_sample_scan, texturing_inputs  # noqa: E402
from finish_benchmark import run_finish  # noqa: E402
from pipeline_benchmark import run_pipeline  # noqa: E402
from scale_benchmark import run_scale  # noqa: E402
from texture_benchmark import (PAPER_TEXTURING_S, TEXTURE_ROOMS, run_exposure,  # noqa: E402
                               run_off_plan, run_poseless, run_texture)

SIMULATE_TARGET_S = 90.0
MESH_PROCESSING_TARGET_S = 0.25
#: Layout fitting plus estimation on the real scan (issue 3/9).
LAYOUT_TARGET_S = 1.0
FUSION_TARGET_S = 10.0
#: Paper, supplementary table (iPhone 12 Pro, ms): layout parsing, loop check, form
#: floor/ceiling, mesh processing.
PAPER_MESH_MS = {"layout_parsing": 3.701, "loop_check": 0.036, "form_floor_ceiling": 2.081,
                 "mesh_processing": 229.234}
MESH_COLUMNS = ("layout_parsing", "loop_check", "form_floor_ceiling", "mesh_processing")
DIVIDE_TARGET_MS = 5.0
PAPER_BLUR_S_PER_600_FRAMES = 4.85
#: Issue 9/9 (the paper's iPhone: 3.93 s).
PLANE2IMAGE_TARGET_S = 2.0
EXPORT_TARGET_S = 1.0


def parse_args(argv: list[str]) -> argparse.Namespace:
    argv = script_arguments(argv)
    parser = argparse.ArgumentParser(prog="batch/benchmark.py", description=__doc__.split("\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    planes = commands.add_parser("planes", help="predicted plane images against gt/planes")
    planes.add_argument("--scan", required=True, type=Path, help="a simulated scan (with gt/)")
    planes.add_argument("--pred", required=True, type=Path, help="folder of <plane>.png")
    planes.add_argument("--json", type=Path, help="also write the results here")
    planes.add_argument("--include-hidden", action="store_true",
                        help="also score pixels that furniture hides")
    mesh = commands.add_parser("mesh", help="time the mesh processing steps and TSDF fusion")
    mesh.add_argument("--runs", type=int, default=5)
    mesh.add_argument("--fusion-frames", type=int, default=300)
    capture = commands.add_parser("capture", help="blur sampling, the divide step, recapture")
    capture.add_argument("--runs", type=int, default=50)
    texture = commands.add_parser("texture", help="time every texturing method on the sample room")
    texture.add_argument("--runs", type=int, default=3)
    texture.add_argument("--methods", default=",".join(PAPER_TEXTURING_S),
                         help="comma-separated methods (default: all)")
    texture.add_argument("--rooms", default=",".join(TEXTURE_ROOMS),
                         help="sample (640x480 PNG scan frames), sample-phone (1920x1440 "
                              "JPEG, as an iPhone records them); default both")
    exposure = commands.add_parser("exposure", help="walls PSNR of rooms scanned with a "
                                   "phone's auto-exposure, with and without compensation")
    exposure.add_argument("--rooms", default="sample,lshape")
    exposure.add_argument("--methods", default="ours-mvstex,mvstex")
    off_plan = commands.add_parser("offplan", help="walls PSNR from photos taken 1.5 m and 40 "
                                   "degrees off the capture plan, against photos on it")
    off_plan.add_argument("--rooms", default="sample,lshape")
    poseless = commands.add_parser("poseless", help="photos without poses: placement, pose "
                                   "errors and walls PSNR against the posed photos")
    poseless.add_argument("--rooms", default="sample")
    finish = commands.add_parser("finish", help="post-texturing against the truth: LBP of the "
                                 "filled floors, ceilings and hidden wall parts, bleeding, time")
    finish.add_argument("--rooms", default="sample,lshape")
    finish.add_argument("--methods", default="exemplar,telea")
    plane2image = commands.add_parser("plane2image", help="time Plane2Image of the sample room")
    plane2image.add_argument("--runs", type=int, default=3)
    plane2image.add_argument("--engines", default="DIRECT,WORKBENCH,CYCLES_BAKE",
                             help="the first is compared with each of the others")
    export = commands.add_parser("export", help="time the glTF export of the sample room")
    export.add_argument("--runs", type=int, default=3)
    pipeline = commands.add_parser("pipeline", help="the demo's run of the sample room per "
                                   "step, cold (a fresh process) and warm, with the targets")
    pipeline.add_argument("--runs", type=int, default=3)
    scale = commands.add_parser("scale", help="a 1000-frame 1920x1440 phone scan end to end: "
                                "time per step beside the real scan's, peak memory")
    scale.add_argument("--frames", type=int, default=1000)
    paper = commands.add_parser("paper", help="the paper's Table 1 and texturing times")
    paper.add_argument("--rooms", default="sample,lshape,open")
    paper.add_argument("--methods", default=",".join(PAPER_TEXTURING_S))
    paper.add_argument("--real", action="store_true",
                       help="also the real scan, with every tenth frame held out")
    paper.add_argument("--json", type=Path, default=REPO / "out" / "benchmark" / "paper.json")
    simulate = commands.add_parser("simulate", help="time the generation of a simulated scan")
    simulate.add_argument("--room", default="sample")
    simulate.add_argument("--runs", type=int, default=3)
    return parser.parse_args(argv)


def _cell(value) -> str:
    return f"{value:8.3f}" if isinstance(value, float) else f"{str(value):>8}"


def print_plane_table(results: dict) -> None:
    """The paper's global plane-to-plane table: one row per plane, then walls mean ± std."""
    header = f"{'plane':<10} {'PSNR[dB]':>8} {'SSIM':>8} {'blur':>8} {'ST-LPIPS':>8}"
    print(header)
    print("-" * len(header))
    for name, row in results["planes"].items():
        print(f"{name:<10} " + " ".join(_cell(row[m]) for m in ("psnr", "ssim", "blur", "st_lpips")))
    print("-" * len(header))
    mean, std = results["mean"], results["std"]
    cells = []
    for metric in ("psnr", "ssim", "blur", "st_lpips"):
        if isinstance(mean[metric], float):
            cells.append(f"{mean[metric]:.3f}±{std[metric]:.3f}")
        else:
            cells.append(str(mean[metric]))
    print(f"{'walls':<10} " + " ".join(f"{c:>8}" for c in cells))


def run_planes(args: argparse.Namespace) -> int:
    from roomrecon_addon.core.evaluation.plane_evaluation import evaluate_planes

    results = evaluate_planes(args.scan, args.pred, args.include_hidden)
    print_plane_table(results)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=1))
    return 0


def run_simulate(args: argparse.Namespace) -> int:
    import bpy

    from roomrecon_addon.blender.simulated_scan import generate_scan

    durations = []
    for run in range(args.runs):
        empty_scene(bpy)
        with tempfile.TemporaryDirectory() as folder:
            start = time.perf_counter()
            generate_scan(args.room, Path(folder) / "scan", seed=run)
            durations.append(time.perf_counter() - start)
        print(f"run {run + 1}/{args.runs}: {durations[-1]:.1f} s", flush=True)
    median = statistics.median(durations)
    verdict = "meets" if median <= SIMULATE_TARGET_S else "MISSES"
    print(f"generate {args.room} (defaults): median {median:.1f} s over {args.runs} runs; "
          f"target <= {SIMULATE_TARGET_S:.0f} s ({verdict})")
    return 0


def _median_mesh_timings(layout, original, settings, runs: int, cameras=None) -> dict:
    """Median milliseconds per mesh-processing timing over `runs` runs (layout None: the
    layout estimated from `original` and the camera positions)."""
    from roomrecon_addon.blender.mesh_processing import mathutils_cdt
    from roomrecon_addon.core.mesh_processing.process import process_mesh
    from roomrecon_addon.core.pipeline.timing import StepClock

    samples = []
    for _ in range(runs):
        clock = StepClock()
        process_mesh(layout, original, settings, mathutils_cdt, clock, cameras)
        samples.append(clock.timings_ms)
    return {column: statistics.median(s.get(column, 0.0) for s in samples)
            for column in MESH_COLUMNS + ("layout_estimation", "layout_fitting")}


def _print_mesh_row(label: str, faces: int, timings: dict) -> None:
    print(f"{label:<28} {faces:>8} " + " ".join(f"{timings[c]:>12.3f}" for c in MESH_COLUMNS))


def run_mesh(args: argparse.Namespace) -> int:
    """The paper's mesh columns for the sample room and the real scan, the 100k-face target,
    and TSDF fusion of 300 frames."""
    import numpy as np

    from roomrecon_addon.core.formats import load_scan
    from roomrecon_addon.core.mesh_processing.fusion import fused_mesh, simplify
    from roomrecon_addon.core.settings import MeshSettings

    settings = MeshSettings().processing()
    scans = {"sample room (simulated)": cached_sample_scan("sample-room", 120)}
    real = REPO.parent / "shared" / "realdata" / "roomscanalpha"
    if real.is_dir():
        scans["real scan (roomscanalpha)"] = real
    print(f"{'scan':<28} {'faces':>8} " + " ".join(f"{c:>12}" for c in MESH_COLUMNS) + "  [ms]")
    _print_mesh_row("paper (iPhone 12 Pro)", 0, PAPER_MESH_MS)
    originals = {}
    fitting = {}
    for label, folder in scans.items():
        scan = load_scan(folder)
        originals[label] = (scan, fused_mesh(scan.frames, settings.fusion))
        timings = _median_mesh_timings(scan.layout, originals[label][1], settings, args.runs)
        _print_mesh_row(label, originals[label][1].face_count, timings)
        cameras = np.array([frame.camera_to_world[:3, 3] for frame in scan.frames])
        estimated = _median_mesh_timings(None, originals[label][1], settings, args.runs,
                                         cameras)
        fitting[label] = (timings["layout_fitting"] / 1000,
                          estimated["layout_estimation"] / 1000,
                          estimated["layout_fitting"] / 1000)
    for label, (given_fit, estimation, estimated_fit) in fitting.items():
        seconds = estimation + estimated_fit
        print(f"layout, {label}: fitting the given layout {given_fit:.3f} s; estimating one "
              f"{estimation:.3f} s and fitting it {estimated_fit:.3f} s, together "
              f"{seconds:.3f} s (medians of {args.runs}); target <= {LAYOUT_TARGET_S:.0f} s "
              f"({'meets' if seconds <= LAYOUT_TARGET_S else 'MISSES'})")
    scan, original = originals["real scan (roomscanalpha)" if real.is_dir()
                               else "sample room (simulated)"]
    hundred_k = simplify(original, 100_000 / original.face_count)
    timings = _median_mesh_timings(scan.layout, hundred_k, settings, args.runs)
    total_s = (timings["form_floor_ceiling"] + timings["mesh_processing"]) / 1000
    print(f"mesh processing of {hundred_k.face_count} faces (filter + remesh + combine): "
          f"median {total_s:.3f} s of {args.runs}; target <= {MESH_PROCESSING_TARGET_S} s "
          f"({'meets' if total_s <= MESH_PROCESSING_TARGET_S else 'MISSES'}); paper 0.23 s")
    fusion_scan = load_scan(cached_sample_scan(f"sample-room-{args.fusion_frames}",
                                               args.fusion_frames, 160, 120))
    durations = []
    for _ in range(max(1, args.runs // 2)):
        start = time.perf_counter()
        fused_mesh(fusion_scan.frames, settings.fusion)
        durations.append(time.perf_counter() - start)
    fusion_s = statistics.median(durations)
    print(f"TSDF fusion + QEM of {len(fusion_scan.frames)} frames at 256x192: median "
          f"{fusion_s:.2f} s of {len(durations)}; target <= {FUSION_TARGET_S:.0f} s "
          f"({'meets' if fusion_s <= FUSION_TARGET_S else 'MISSES'})")
    return 0


def run_capture(args: argparse.Namespace) -> int:
    """Blur time per frame, the divide step per room, and recaptured against sampled blur."""
    from roomrecon_addon.blender.simulated_scan import recapture
    from roomrecon_addon.core.capture_plan.plan import plan_capture, write_plan
    from roomrecon_addon.core.formats import load_scan
    from roomrecon_addon.core.capture_plan.frame_sampling import (frame_blurriness,
                                                                  sample_sharp_frames)
    from roomrecon_addon.core.simulation.capture import base_intrinsics
    from roomrecon_addon.core.simulation.room import load_room

    sample = load_scan(cached_sample_scan("sample-room", 120))
    real = REPO.parent / "shared" / "realdata" / "roomscanalpha"
    scans = {"sample room": sample} | ({"real scan": load_scan(real)} if real.is_dir() else {})
    print("blurriness (Crete, on a grey image 320 px across):")
    for label, scan in scans.items():
        durations = []
        for frame in scan.frames:
            start = time.perf_counter()
            frame_blurriness(frame)
            durations.append((time.perf_counter() - start) * 1000)
        width, height = scan.frames[0].image_size
        print(f"  {label} ({width}x{height}): median {statistics.median(durations):.1f} ms per "
              f"frame; paper {PAPER_BLUR_S_PER_600_FRAMES / 600 * 1000:.1f} ms (iPhone, 600 frames)")
    phone = base_intrinsics(640, 480, 64.0)
    layouts = {name: (load_room(name).layout(), phone) for name in ("sample", "lshape", "open")}
    if real.is_dir():
        layouts["real scan"] = (scans["real scan"].layout, scans["real scan"].k_average())
    print("divide step (plan_capture, no line of sight):")
    for label, (layout, k) in layouts.items():
        durations = []
        for _ in range(args.runs):
            start = time.perf_counter()
            plan = plan_capture(layout, k)
            durations.append((time.perf_counter() - start) * 1000)
        median = statistics.median(durations)
        print(f"  {label}: {len(plan.subplanes)} sub-planes, median {median:.2f} ms of "
              f"{args.runs}; target < {DIVIDE_TARGET_MS:.0f} ms "
              f"({'meets' if median < DIVIDE_TARGET_MS else 'MISSES'}); paper 0.23 ms")
    blur = [frame_blurriness(f) for f in sample.frames]
    sampled = sample_sharp_frames(sample.frames, blur)
    plan = plan_capture(sample.layout, sample.k_average())
    with tempfile.TemporaryDirectory() as folder:
        write_plan(plan, Path(folder) / "capture_plan.json")
        photos = load_scan(recapture(sample.root, Path(folder) / "capture_plan.json",
                                     Path(folder) / "photos"))
        photo_blur = [frame_blurriness(f) for f in photos.frames]
    print(f"sample room blur: C_original {statistics.mean(blur):.3f} ({len(blur)} frames), "
          f"C_sampled {statistics.mean(blur[i] for i in sampled):.3f} ({len(sampled)}), "
          f"C_recaptured {statistics.mean(photo_blur):.3f} ({len(photo_blur)}); "
          f"paper 0.41 / 0.37 / 0.25")
    return 0


def run_paper(args: argparse.Namespace) -> int:
    """Every method on the simulated rooms (and the real scan): the paper's tables."""
    import paper_tables

    rooms = [room for room in args.rooms.split(",") if room]  # --rooms "": the real scan only
    methods = args.methods.split(",")
    scans = {room: cached_room_scan(room) for room in rooms}
    results = paper_tables.simulated_tables(rooms, methods, scans) if rooms else {}
    real = None
    real_scan = REPO.parent / "shared" / "realdata" / "roomscanalpha"
    if args.real:
        if not real_scan.is_dir():
            print(f"--real skipped: {real_scan} is absent")
        else:
            real = paper_tables.real_tables(real_scan, methods)
    paper_tables.print_tables(results)
    paper_tables.write_results(args.json, results, real)
    print(f"\nwritten to {args.json}")
    return 0


def _verdict(value: float, target: float) -> str:
    return f"target <= {target} s ({'meets' if value <= target else 'MISSES'})"


def run_plane2image(args: argparse.Namespace) -> int:
    """Plane2Image of the sample room's M_textured (ours-mvstex) with each engine, and how
    closely the engines agree."""
    import bpy

    from roomrecon_addon.blender.plane2image import render_plane_images
    from roomrecon_addon.blender.scene_building import new_collection
    from roomrecon_addon.blender.texturing import TEXTURED_COLLECTION, ray_blocker, textured_objects
    from roomrecon_addon.core.evaluation.metrics import psnr
    from roomrecon_addon.core.plane_frames import layout_plane_frames
    from roomrecon_addon.core.settings import TexturingSettings
    from roomrecon_addon.core.texturing.pipeline import texture_mesh

    scan, combined, sampled, recaptured = texturing_inputs(cached_sample_scan("sample-room", 120))
    textured = texture_mesh(combined, recaptured, TexturingSettings(pose_refinement="off"),
                            scan.layout, ray_blocker(combined))
    empty_scene(bpy)
    obj = textured_objects(textured.mesh, textured.atlas,
                          new_collection(bpy.context.scene, TEXTURED_COLLECTION),
                          len(scan.layout.walls))[0]
    frames = layout_plane_frames(scan.layout)
    results = {}
    for engine in args.engines.split(","):
        durations = []
        for _ in range(args.runs if engine != "EEVEE" else 1):
            start = time.perf_counter()
            results[engine] = render_plane_images(obj, frames, engine)
            durations.append(time.perf_counter() - start)
        median = statistics.median(durations)
        print(f"  {engine:12s} 6 planes at 500 px/m: median {median:.2f} s of {len(durations)}; "
              f"{_verdict(median, PLANE2IMAGE_TARGET_S)}; paper 3.93 s (iPhone)", flush=True)
    first, *others = list(results)
    for second in others:
        scores = [psnr(results[first][name][..., :3], results[second][name][..., :3],
                       (results[first][name][..., 3] > 0.5) & (results[second][name][..., 3] > 0.5))
                  for name in results[first]]
        print(f"  {first} against {second}: min PSNR {min(scores):.1f} dB over the planes "
              f"(target >= 40 dB)")
    return 0


def run_export(args: argparse.Namespace) -> int:
    """Revert and glTF export of the sample room with its 500 px/m plane images (packed, as
    Plane2Image and post-texturing leave them)."""
    import bpy

    from roomrecon_addon.blender.export import export_room
    from roomrecon_addon.blender.revert import load_plane_images, revert_layout
    from roomrecon_addon.core.formats import load_scan

    root = cached_sample_scan("sample-room", 120)
    scan = load_scan(root)
    files = {p.stem: p for p in sorted((root / "gt" / "planes").glob("*.png"))
             if not p.stem.endswith(("_mask", "_shadow"))}
    empty_scene(bpy)
    images = load_plane_images(files, 500.0)
    for image in images.values():
        image.pack()
    objects = revert_layout(bpy.context.scene, scan.layout, None, images)
    durations = []
    with tempfile.TemporaryDirectory() as folder:
        for run in range(args.runs):
            start = time.perf_counter()
            result = export_room(bpy.context.scene, objects, Path(folder) / f"run{run}")
            durations.append(time.perf_counter() - start)
        size_mb = result.path.stat().st_size / 1e6
    median = statistics.median(durations)
    print(f"export of {len(objects)} planes ({size_mb:.1f} MB room.glb): median {median:.3f} s "
          f"of {args.runs}; {_verdict(median, EXPORT_TARGET_S)}")
    return 0


def main(argv: list[str]) -> int:
    args = parse_args(argv)
    from roomrecon_addon.core.errors import RoomReconError

    try:
        return {"planes": run_planes, "simulate": run_simulate, "mesh": run_mesh,
                "capture": run_capture, "texture": run_texture, "exposure": run_exposure,
                "offplan": run_off_plan, "poseless": run_poseless, "finish": run_finish,
                "plane2image": run_plane2image, "export": run_export,
                "pipeline": run_pipeline, "scale": run_scale,
                "paper": run_paper}[args.command](args)
    except RoomReconError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
