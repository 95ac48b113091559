"""Benchmarks: quality against ground truth and speed against the paper's figures.

    python batch/benchmark.py planes --scan DIR --pred DIR [--json FILE] [--include-hidden]
    python batch/benchmark.py simulate [--runs 3] [--room sample]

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
from cli_common import script_arguments  # noqa: E402

SIMULATE_TARGET_S = 90.0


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
    from roomrecon_addon.core.plane_evaluation import evaluate_planes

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
        bpy.ops.wm.read_factory_settings(use_empty=True)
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


def main(argv: list[str]) -> int:
    args = parse_args(argv)
    from roomrecon_addon.core.errors import RoomReconError

    try:
        return {"planes": run_planes, "simulate": run_simulate}[args.command](args)
    except RoomReconError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
