"""RoomRecon's headless pipeline: the same steps as the operators, through the same code.

    python batch/run.py --scan DIR --out DIR [--config settings.json]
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
import time
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # Blender's -P does not add it
from cli_common import script_arguments  # noqa: E402


def parse_args(argv: list[str]) -> argparse.Namespace:
    """Parse the arguments after Blender's own (those after `--`), or all of them."""
    argv = script_arguments(argv)
    parser = argparse.ArgumentParser(
        prog="batch/run.py", description="Run the RoomRecon pipeline on a scan, headless.")
    parser.add_argument("--scan", required=True, type=Path,
                        help="scan folder, or a RoomPlan .json/.usdz layout file")
    parser.add_argument("--out", required=True, type=Path, help="output folder")
    parser.add_argument("--config", type=Path, help="settings.json (any subset of the settings)")
    parser.add_argument("--debug", action="store_true", help="print tracebacks of failures")
    return parser.parse_args(argv)


def write_json_atomically(path: Path, document: dict) -> None:
    """Write JSON whole or not at all: to a temporary file, then rename over `path`."""
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    with os.fdopen(handle, "w") as stream:
        json.dump(document, stream, indent=1)
    os.replace(temporary, path)


class StepTimer:
    """Print one progress line per step and collect its duration in milliseconds."""

    def __init__(self, steps: list[str]):
        self.steps = steps
        self.timings_ms: dict[str, float] = {}

    def run(self, name: str, function, *args):
        """Run one step, print its progress line, and return its result."""
        number = self.steps.index(name) + 1
        print(f"[{number}/{len(self.steps)}] {name} ...", flush=True)
        start = time.perf_counter()
        result = function(*args)
        self.timings_ms[name] = round((time.perf_counter() - start) * 1000.0, 3)
        print(f"[{number}/{len(self.steps)}] {name} done in {self.timings_ms[name]:.0f} ms",
              flush=True)
        return result


def scan_summary(scan) -> dict:
    """The report's "scan" section."""
    layout = scan.layout
    return {"path": str(scan.root), "format": scan.format, "frames": len(scan.frames),
            "walls": len(layout.walls) if layout else 0,
            "closed": bool(layout and layout.closed),
            "floor_height": layout.floor_height if layout else None,
            "ceiling_height": layout.ceiling_height if layout else None,
            "openings": len(layout.openings()) if layout else 0,
            "warnings": list(scan.warnings)}


def run(args: argparse.Namespace) -> dict:
    """Run every step on a fresh scene and return the report."""
    import bpy

    from roomrecon_addon.blender.scan_import import import_scan
    from roomrecon_addon.core.settings import load_settings

    if args.out.resolve() == args.scan.resolve() or args.scan.resolve() in args.out.resolve().parents:
        raise ValueError(f"{args.out}: the output folder must lie outside the scan folder")
    settings = load_settings(args.config)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    timer = StepTimer(["import"])
    result = timer.run("import", import_scan, bpy.context.scene, args.scan, settings.import_)
    timer.timings_ms["total"] = round(sum(timer.timings_ms.values()), 3)
    return {"scan": scan_summary(result.scan), "settings": settings.to_document(),
            "timings_ms": timer.timings_ms}


def main(argv: list[str]) -> int:
    """Entry point; returns the process exit code."""
    args = parse_args(argv)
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
