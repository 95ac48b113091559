"""Pictures of a finished room for the README: its room.glb seen from a corner, and one wall's
final image side by side with its Plane2Image render.

    python batch/render_demo.py --out-dir out/demo --images docs/images [--wall wall_01]

Reads OUT/report.json (for the scan's layout) and OUT/room.glb; writes demo_room.jpg and
demo_wall.jpg. Workbench, flat light, texture colours, so the picture shows the textures as
they are.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # Blender's -P does not add it
from cli_common import empty_scene, script_arguments  # noqa: E402  (repository on sys.path)

VIEW_WIDTH, VIEW_HEIGHT = 960, 600


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="batch/render_demo.py",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("--out-dir", type=Path, default=Path("out/demo"))
    parser.add_argument("--images", type=Path, default=Path("docs/images"))
    parser.add_argument("--wall", default="wall_01")
    return parser.parse_args(script_arguments(argv))


def corner_view(layout):
    """A camera in the room's first corner, at eye height, looking across the room."""
    import numpy as np

    from roomrecon_addon.core.layout_geometry import floor_outline
    from roomrecon_addon.core.simulation.capture import base_intrinsics
    from roomrecon_addon.core.simulation.trajectory import looking_at

    outline = floor_outline(layout)
    centre = outline.mean(axis=0)
    corner = outline[0] + 0.12 * (centre - outline[0])
    eye = np.array([*corner, layout.floor_height + 1.6])
    target = np.array([*centre, layout.floor_height + 1.0])
    return base_intrinsics(VIEW_WIDTH, VIEW_HEIGHT, 95.0), looking_at(eye, target)


def render_room(glb: Path, layout, path: Path) -> None:
    """Workbench render of the exported room from a corner."""
    import bpy

    from roomrecon_addon.blender.simulation import quiet_stdout, set_camera

    empty_scene(bpy)
    bpy.ops.import_scene.gltf(filepath=str(glb))
    scene = bpy.context.scene
    scene.camera = bpy.data.objects.new("View", bpy.data.cameras.new("View"))
    scene.collection.objects.link(scene.camera)
    set_camera(scene, *corner_view(layout))
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.display.shading.light = "FLAT"
    scene.display.shading.color_type = "TEXTURE"
    scene.view_settings.view_transform = "Standard"
    scene.render.image_settings.file_format = "JPEG"
    scene.render.filepath = str(path)
    with quiet_stdout():
        bpy.ops.render.render(write_still=True)


def wall_pair(out_dir: Path, wall: str, path: Path) -> None:
    """The wall's final image (post-texturing) above its Plane2Image render (alpha: grey)."""
    import cv2
    import numpy as np

    final = cv2.imread(str(out_dir / "planes" / f"{wall}.png"))
    raw = cv2.imread(str(out_dir / "plane2image" / f"{wall}.png"), cv2.IMREAD_UNCHANGED)
    untextured = raw[..., 3:] == 0
    raw = np.where(untextured, 128, raw[..., :3]).astype(np.uint8)
    pair = np.vstack([raw, final])
    scale = 900 / pair.shape[1]
    cv2.imwrite(str(path), cv2.resize(pair, None, fx=scale, fy=scale,
                                      interpolation=cv2.INTER_AREA),
                [cv2.IMWRITE_JPEG_QUALITY, 85])


def main(argv: list[str]) -> int:
    args = parse_args(argv)
    from roomrecon_addon.core.formats import load_scan
    from roomrecon_addon.core.formats.jsondoc import load_json

    report = load_json(args.out_dir / "report.json")
    layout = load_scan(Path(report["scan"]["path"])).layout
    args.images.mkdir(parents=True, exist_ok=True)
    render_room(args.out_dir / "room.glb", layout, args.images.resolve() / "demo_room.jpg")
    wall_pair(args.out_dir, args.wall, args.images / "demo_wall.jpg")
    print(f"wrote {args.images / 'demo_room.jpg'} and {args.images / 'demo_wall.jpg'}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
