"""`benchmark.py pipeline`: the demo's run of the sample room, step by step, cold and warm.

Cold is how a user meets it: a fresh `batch/run.py` process per run (imports, first render,
first use of every library included). Warm is the same run again in one process, after a
first run that is not counted. Each step's median over the runs is printed beside its
target (issues 9/9 and 6/9): fusion, blur, Plane2Image, post-texturing, and the sum of the
steps after fusion.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from benchmark_rooms import cached_room_scan, recaptured_folder, texturing_inputs
from cli_common import REPO

#: Issue 9/9's targets in seconds, (cold, warm), and issue 6/9's for post-texturing.
TARGETS_S = {"fusion": (3.0, 3.0), "blur": (0.5, 0.5), "plane2image": (2.0, 2.0),
             "post_texturing": (2.0, 2.0), "after fusion": (6.0, 4.0)}
#: The timings that come before the steps after fusion (report.json `timings_ms`).
BEFORE_FUSION_ENDS = ("import", "fusion")


def run_pipeline(args: argparse.Namespace) -> int:
    """Print every step's cold and warm median, and each target met or missed."""
    scan = cached_room_scan("sample")
    photos = recaptured_folder(scan)
    if not (photos / "scan.json").is_file():
        texturing_inputs(scan)  # simulates the photos along the plan, as `make demo` does
    options = ["--scan", str(scan), "--recaptured", str(photos)]
    with tempfile.TemporaryDirectory() as scratch:
        cold = [_cold_run(options, Path(scratch) / f"cold{number}")
                for number in range(args.runs)]
        warm = _warm_runs(options, Path(scratch), args.runs)
    print(f"pipeline of the sample room (demo settings), medians of {args.runs} runs, "
          "seconds:")
    print(f"  {'step':22s} {'cold':>7s} {'warm':>7s}  targets (cold / warm)")
    for name in [*cold[0], "after fusion"]:
        figures = [statistics.median(_seconds(run, name) for run in runs)
                   for runs in (cold, warm)]
        print(f"  {name:22s} {figures[0]:7.2f} {figures[1]:7.2f}  {_verdicts(name, figures)}")
    return 0


def _cold_run(options: list[str], out: Path) -> dict[str, float]:
    """One fresh batch run's step timings (ms), as report.json gives them."""
    result = subprocess.run([sys.executable, str(REPO / "batch" / "run.py"), *options,
                             "--out", str(out)], capture_output=True, text=True)
    if result.returncode:
        raise RuntimeError(f"the cold run failed: {result.stderr.strip()[-500:]}")
    timings = json.loads((out / "report.json").read_text())["timings_ms"]
    timings.pop("total", None)
    return timings


def _warm_runs(options: list[str], scratch: Path, runs: int) -> list[dict[str, float]]:
    """`runs` runs in this process after one that warms it up, through batch/run.py's own
    `run` (the same steps and settings as the cold runs)."""
    import run as batch_run

    args = batch_run.parse_args([*options, "--out", str(scratch / "warm")])
    timings = []
    for number in range(runs + 1):
        out = scratch / f"warm{number}"
        out.mkdir()
        with contextlib.redirect_stdout(io.StringIO()):  # its progress lines
            report = batch_run.run(args, out)
        if number:
            timings.append({name: value for name, value in report["timings_ms"].items()
                            if name != "total"})
    return timings


def _seconds(timings: dict[str, float], name: str) -> float:
    """A step's seconds in one run; "after fusion" sums every step after fusion."""
    if name == "after fusion":
        return sum(value for step, value in timings.items()
                   if step not in BEFORE_FUSION_ENDS) / 1000
    return timings.get(name, 0.0) / 1000


def _verdicts(name: str, figures: list[float]) -> str:
    """The targets beside a step's cold and warm figures, met or missed."""
    if name not in TARGETS_S:
        return ""
    return " / ".join(f"<= {target:g} ({'meets' if figure <= target else 'MISSES'})"
                      for target, figure in zip(TARGETS_S[name], figures))
