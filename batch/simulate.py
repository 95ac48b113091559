"""The capture simulator's command line: simulated scans with exact ground truth.

    python batch/simulate.py generate --room sample --out DIR [--seed N] [--frames N]
    python batch/simulate.py recapture --scan DIR --plan capture_plan.json [--out DIR]
        [--off-plan METRES DEGREES]
    blender -b -P batch/simulate.py -- generate --room lshape --out DIR

--room takes a built-in room (sample, lshape, open) or a room JSON file (see
roomrecon_addon/core/simulation/room.py).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # Blender's -P does not add it
from cli_common import empty_scene, script_arguments  # noqa: E402


def parse_args(argv: list[str]) -> argparse.Namespace:
    """Parse the arguments after Blender's own (those after `--`), or all of them."""
    argv = script_arguments(argv)
    parser = argparse.ArgumentParser(prog="batch/simulate.py", description=__doc__.split("\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    generate = commands.add_parser("generate", help="simulate a handheld scan of a room")
    generate.add_argument("--room", default="sample", help="built-in room name or room JSON")
    generate.add_argument("--out", required=True, type=Path, help="scan folder to write")
    generate.add_argument("--seed", type=int, default=0)
    generate.add_argument("--frames", type=int, help="keyframes (default 120)")
    generate.add_argument("--width", type=int, help="frame width in pixels (default 640)")
    generate.add_argument("--height", type=int, help="frame height in pixels (default 480)")
    generate.add_argument("--image-format", choices=("png", "jpg"),
                          help="keyframe files (default png; jpg as a phone writes them)")
    generate.add_argument("--pixels-per-metre", type=float, default=500.0,
                          help="ground-truth plane image resolution")
    generate.add_argument("--phone-exposure", action="store_true",
                          help="a phone's auto-exposure and white balance: each keyframe's "
                               "gain drifts within 30 %% and each channel's within 4 %% "
                               "(recorded in gt/frames.json); its recaptures get their own")
    generate.add_argument("--overwrite", action="store_true", help="replace an existing scan")
    recapture = commands.add_parser("recapture", help="render photos at a capture plan")
    recapture.add_argument("--scan", required=True, type=Path, help="a simulated scan folder")
    recapture.add_argument("--plan", required=True, type=Path, help="capture_plan.json")
    recapture.add_argument("--out", type=Path, help="default: SCAN_recaptured beside the scan")
    recapture.add_argument("--seed", type=int, default=0)
    recapture.add_argument("--off-plan", nargs=2, type=float, metavar=("METRES", "DEGREES"),
                           help="take each photo this far sideways from its planned spot, "
                                "turned this much back towards it (as a user on another "
                                "app's plan)")
    recapture.add_argument("--overwrite", action="store_true")
    return parser.parse_args(argv)


def progress_printer():
    """A progress callback that prints a line whenever the step's text changes kind."""
    start, last = time.perf_counter(), [None]

    def report(fraction: float, text: str) -> None:
        kind = text.split(" ")[0]
        if kind != last[0] or fraction >= 1.0:
            print(f"[{fraction * 100:5.1f}%] {time.perf_counter() - start:6.1f} s  {text}",
                  flush=True)
            last[0] = kind

    return report


def main(argv: list[str]) -> int:
    """Entry point; returns the process exit code."""
    args = parse_args(argv)
    import bpy

    from roomrecon_addon.blender.simulated_scan import generate_scan, recapture
    from roomrecon_addon.core.errors import RoomReconError
    from roomrecon_addon.core.simulation.capture import (PHONE_EXPOSURE, CaptureSettings,
                                                         RecaptureSettings)

    empty_scene(bpy)
    try:
        if args.command == "generate":
            overrides = {key: value for key, value in (("frames", args.frames),
                                                      ("width", args.width),
                                                      ("height", args.height),
                                                      ("image_format", args.image_format))
                         if value}
            if args.phone_exposure:
                overrides.update(PHONE_EXPOSURE)
            out = generate_scan(args.room, args.out, args.seed, CaptureSettings(**overrides),
                                args.pixels_per_metre, args.overwrite, progress_printer())
        else:
            settings = RecaptureSettings(off_plan_m=args.off_plan[0],
                                         off_plan_deg=args.off_plan[1]) \
                if args.off_plan else None
            out = recapture(args.scan, args.plan, args.out, args.seed, settings,
                            overwrite=args.overwrite, progress=progress_printer())
    except (RoomReconError, OSError) as error:
        print(f"error: {error}", file=sys.stderr, flush=True)
        return 2
    print(f"written: {out}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
