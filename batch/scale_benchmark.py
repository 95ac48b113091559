"""`benchmark.py scale`: a phone scan of 1000 frames at 1920x1440, end to end, with its peak
memory and its time per step beside the real scan's own 60 frames.

The long scan is the real iPhone scan's keyframes repeated, each copy with its pose moved
by a few millimetres and a fraction of a degree (a seeded jitter), as a longer walk through
the same room would give: every frame is a real 1920x1440 JPEG with its LiDAR depth. The
files are hard links to the real ones (copies where linking is refused). Both scans run
through `batch/run.py` in a fresh process; the peak resident memory is the child's.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from cli_common import REPO

#: Issue 9/9: a 1000-frame phone scan within this peak memory.
PEAK_MEMORY_TARGET_GB = 8.0
#: The copies' pose jitter: translation (m) and rotation (degrees), one sigma.
JITTER_M, JITTER_DEG = 0.005, 0.3


def run_scale(args: argparse.Namespace) -> int:
    """Run the real scan and its `--frames` long version; print time per step and memory."""
    from roomrecon_addon.core.formats import load_scan

    real = REPO.parent / "shared" / "realdata" / "roomscanalpha"
    if not real.is_dir():
        print(f"error: {real}: the real iPhone scan is not here", file=sys.stderr)
        return 2
    scan = load_scan(real)
    with tempfile.TemporaryDirectory() as scratch:
        long_scan = repeated_scan(scan, args.frames, Path(scratch) / "long")
        runs = {f"{len(scan.frames)} frames": _measured_run(real, Path(scratch) / "out_real"),
                f"{args.frames} frames": _measured_run(long_scan, Path(scratch) / "out_long")}
    _print_runs(runs, args.frames / len(scan.frames))
    return 0


def repeated_scan(scan, frames: int, folder: Path) -> Path:
    """A RoomRecon scan folder of `frames` frames: the scan's frames in turn, each copy's
    pose jittered, its files linked; the scan's layout kept."""
    from roomrecon_addon.core.formats.roomrecon_scan import write_document
    from roomrecon_addon.core.scan import DepthSource, Frame

    rng = np.random.default_rng(0)
    (folder / "images").mkdir(parents=True)
    (folder / "depth").mkdir()
    copies = []
    for number in range(frames):
        source = scan.frames[number % len(scan.frames)]
        name = f"{source.name}_{number // len(scan.frames):02d}"
        image = _linked(source.image_path, folder / "images" / f"{name}{source.image_path.suffix}")
        depth = None
        if source.depth is not None:
            depth_path = _linked(source.depth.path,
                                 folder / "depth" / f"{name}{source.depth.path.suffix}")
            depth = DepthSource(depth_path, source.depth.encoding, source.depth.width,
                                source.depth.height, source.depth.scale)
        copies.append(Frame(name, image, source.intrinsics,
                            _jittered(source.camera_to_world, rng) if number >= len(scan.frames)
                            else source.camera_to_world, float(number) / 30.0, depth,
                            source.depth_intrinsics))
    write_document(copies, folder, scan.layout)
    return folder


def _linked(source: Path, target: Path) -> Path:
    try:
        os.link(source, target)
    except OSError:
        shutil.copyfile(source, target)
    return target


def _jittered(camera_to_world: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The pose moved by JITTER_M and turned by JITTER_DEG (one sigma each)."""
    import cv2

    turn = cv2.Rodrigues(np.radians(rng.normal(0.0, JITTER_DEG, 3)))[0]
    moved = np.array(camera_to_world, dtype=float)
    moved[:3, :3] = turn @ moved[:3, :3]
    moved[:3, 3] += rng.normal(0.0, JITTER_M, 3)
    return moved


def _measured_run(scan: Path, out: Path) -> dict:
    """One batch run in a fresh process: its step timings (s), wall time and peak memory."""
    start = time.perf_counter()
    process = subprocess.Popen([sys.executable, str(REPO / "batch" / "run.py"), "--scan",
                                str(scan), "--out", str(out)], stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True)
    _, stderr = process.communicate()
    wall = time.perf_counter() - start
    peak_gb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024 ** 2
    if process.returncode:
        raise RuntimeError(f"{scan}: the run failed: {stderr.strip()[-400:]}")
    timings = json.loads((out / "report.json").read_text())["timings_ms"]
    return {"steps": {name: value / 1000 for name, value in timings.items() if name != "total"},
            "wall": wall, "peak_gb": peak_gb}


def _print_runs(runs: dict[str, dict], frame_ratio: float) -> None:
    """Seconds per step of each run, the growth beside the frames', and peak memory."""
    (short_name, short), (long_name, long) = runs.items()
    print(f"scale: the real scan ({short_name}) and its repeated version ({long_name}), "
          f"one run each, seconds:")
    print(f"  {'step':20s} {short_name:>10s} {long_name:>11s}  growth (frames x{frame_ratio:.1f})")
    for name in long["steps"]:
        first, second = short["steps"].get(name, 0.0), long["steps"][name]
        growth = f"x{second / first:.1f}" if first > 0.01 else ""
        flag = "  faster than the frames" if first > 0.01 and second / first > frame_ratio * 1.2 \
            else ""
        print(f"  {name:20s} {first:10.2f} {second:11.2f}  {growth}{flag}")
    print(f"  {'wall clock':20s} {short['wall']:10.2f} {long['wall']:11.2f}")
    verdict = "meets" if long["peak_gb"] <= PEAK_MEMORY_TARGET_GB else "MISSES"
    print(f"  {'peak memory (RSS)':20s} {short['peak_gb']:8.2f} GB {long['peak_gb']:8.2f} GB  "
          f"target <= {PEAK_MEMORY_TARGET_GB:g} GB ({verdict})")
