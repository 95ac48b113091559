"""Combine rooms scanned in one world frame (the paper's multi-room extension, A.3) into one
glTF file: each room's batch output (its report.json and planes/) goes in as it is placed.

    python batch/combine_rooms.py --rooms OUT_A OUT_B ... --out DIR [--format GLB|GLTF_SEPARATE]
    blender -b -P batch/combine_rooms.py -- --rooms ... --out DIR

Rooms are not moved; two rooms whose floors overlap are reported, because that means a scan
is not in the shared frame. Exit code 0 on success, 2 on bad input (one line naming the file).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # Blender's -P does not add it
from cli_common import empty_scene, script_arguments  # noqa: E402  (repository on sys.path)


def parse_args(argv: list[str]) -> argparse.Namespace:
    """Parse the arguments after Blender's own (those after `--`), or all of them."""
    parser = argparse.ArgumentParser(prog="batch/combine_rooms.py",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("--rooms", required=True, nargs="+", type=Path,
                        help="output folders of batch/run.py, one per room")
    parser.add_argument("--out", required=True, type=Path, help="folder for the combined room")
    parser.add_argument("--format", default="GLB", choices=("GLB", "GLTF_SEPARATE"))
    parser.add_argument("--image-format", default="PNG", choices=("PNG", "JPEG"))
    return parser.parse_args(script_arguments(argv))


def room_planes(folder: Path):
    """One room's layout (from the scan its report names), its plane image files and their
    resolution."""
    from roomrecon_addon.core.errors import ScanFormatError
    from roomrecon_addon.core.formats import load_scan
    from roomrecon_addon.core.formats.jsondoc import load_json
    from roomrecon_addon.core.plane_frames import PIXELS_PER_METRE

    report = load_json(folder / "report.json")
    if not isinstance(report, dict) or not report.get("scan", {}).get("path"):
        raise ScanFormatError(folder / "report.json", "names no scan: it is not a report of "
                                                      "batch/run.py; run batch/run.py on this "
                                                      "room again")
    planes = report.get("outputs", {}).get("planes")
    if not planes:
        raise ScanFormatError(folder / "report.json", "names no plane images: run the whole "
                                                      "pipeline on this room first")
    layout = load_scan(Path(report["scan"]["path"])).layout
    density = report.get("settings", {}).get("plane2image", {}).get("pixels_per_metre",
                                                                     PIXELS_PER_METRE)
    return layout, {name: Path(path) for name, path in planes.items()}, float(density)


def combine(rooms: list[Path], out: Path, file_format: str, image_format: str):
    """Revert every room's planes with its images and export them together."""
    import bpy

    from roomrecon_addon.blender.export import export_rooms
    from roomrecon_addon.blender.revert import RoomPlanes, load_plane_images

    empty_scene(bpy)
    planes = []
    for number, folder in enumerate(rooms):
        layout, files, density = room_planes(folder)
        print(f"[{number + 1}/{len(rooms)}] {folder}: {len(files)} planes", flush=True)
        planes.append(RoomPlanes(layout, None, load_plane_images(files, density)))
    return export_rooms(bpy.context.scene, planes, out, file_format, image_format)


def main(argv: list[str]) -> int:
    """Entry point; returns the process exit code."""
    args = parse_args(argv)
    from roomrecon_addon.core.errors import RoomReconError

    try:
        result = combine(args.rooms, args.out, args.format, args.image_format)
    except (RoomReconError, OSError) as error:
        print(f"error: {error}", file=sys.stderr, flush=True)
        return 2
    for warning in result.warnings:
        print(f"warning: {warning}", flush=True)
    print(f"combined room: {result.path}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
