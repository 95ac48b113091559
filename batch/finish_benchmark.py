"""`benchmark.py finish`: post-texturing of simulated rooms against their ground truth.

Each room runs through the pipeline up to Plane2Image as `make demo` runs it (its recaptured
photos along the plan), then every plane image's holes are filled with each inpainting
method. Printed per plane: whether the finished image reads as its material (LBP chi-square
against gt/planes over the plane, and over the hidden-by-furniture pixels of the walls), the
PSNR there, how much of the hidden part photos textured with the furniture's colour
(bleeding; also as it would be if view selection's per-face decision alone kept furniture
off the planes, without the per-texel occlusion), and the whole room's post-texturing time,
each beside its target. Per room, the walls' hidden pixels are also judged as one region
(the issue's "on the room's walls, in the pixels the mask marks hidden"): each method's
PSNR and LBP there, and whether the first method beats the others on both.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from benchmark_rooms import cached_room_scan, recaptured_folder, texturing_inputs
from cli_common import empty_scene

#: Issue 6/9's targets.
FLOOR_CEILING_LBP_TARGET = 0.05
BLEEDING_TARGET = 0.01
POST_TEXTURING_TARGET_S = 2.0
#: CIE Delta E (1976) beyond which a hidden pixel shows something else than its wall.
BLEEDING_DELTA_E = 20.0


def run_finish(args: argparse.Namespace) -> int:
    """The finish benchmark over `args.rooms` and `args.methods`."""
    for room in args.rooms.split(","):
        scan_dir = cached_room_scan(room)
        pending, layout = _plane_images(scan_dir)
        per_face = _per_face_plane_images(pending, layout)
        truth = scan_dir / "gt" / "planes"
        for name, plane in pending.items():
            print(f"{room} {name}: {_bleeding(plane.pixels, per_face[name], truth, name)}",
                  flush=True)
        pooled = {}
        for method in args.methods.split(","):
            start = time.perf_counter()
            filled = _filled(pending, method)
            seconds = time.perf_counter() - start
            for name, pixels in filled.items():
                print(f"{room} {name:8s} {method:8s} {_scores(pixels, pending[name], truth, name)}",
                      flush=True)
            pooled[method] = _walls_hidden(filled, pending, truth)
            print(f"{room}: post-texturing with {method} {seconds:.2f} s for {len(filled)} "
                  f"planes; target <= {POST_TEXTURING_TARGET_S} s "
                  f"({'meets' if seconds <= POST_TEXTURING_TARGET_S else 'MISSES'})", flush=True)
        print(f"{room}: {_pooled_verdict(pooled)}", flush=True)
    return 0


@dataclass
class HiddenRegion:
    """The walls' hidden-by-furniture pixels of one room, pooled: squared error summed over
    their colour values, how many pixels and walls, and the LBP histograms (summed over the
    walls) of the filled images and of the truth."""

    squared_error: float = 0.0
    pixels: int = 0
    walls: int = 0
    filled_lbp: list = field(default_factory=list)
    truth_lbp: list = field(default_factory=list)

    def add(self, filled: np.ndarray, rgb: np.ndarray, hidden: np.ndarray,
            pixels_per_metre: float) -> None:
        from roomrecon_addon.core.evaluation.metrics import lbp_histograms

        self.squared_error += float(np.sum((filled[..., :3][hidden] - rgb[hidden]) ** 2))
        self.pixels += int(hidden.sum())
        self.walls += 1
        self.filled_lbp.append(lbp_histograms(filled, hidden, pixels_per_metre))
        self.truth_lbp.append(lbp_histograms(rgb, hidden, pixels_per_metre))

    def psnr(self) -> float:
        return float(10 * np.log10(3 * self.pixels / max(self.squared_error, 1e-12)))

    def lbp(self) -> float:
        from roomrecon_addon.core.evaluation.metrics import lbp_histogram_distance

        return lbp_histogram_distance(sum(self.filled_lbp), sum(self.truth_lbp))


def _walls_hidden(filled: dict, pending: dict, truth: Path) -> HiddenRegion:
    """The walls' hidden pixels of the filled plane images as one region."""
    region = HiddenRegion()
    for name, pixels in filled.items():
        rgb, inside, hidden = _truth(truth, name)
        if name not in ("floor", "ceiling") and (hidden & inside).any():
            region.add(pixels, rgb, hidden & inside, pending[name].pixels_per_metre)
    return region


def _pooled_verdict(pooled: dict[str, HiddenRegion]) -> str:
    """Each method's PSNR and LBP over the walls' hidden pixels, and whether the first beats
    every other on both."""
    if not pooled or not next(iter(pooled.values())).walls:
        return "no wall pixel hidden by furniture"
    (first, ours), *others = pooled.items()
    figures = ", ".join(f"{method} PSNR {region.psnr():.2f} dB, LBP {region.lbp():.3f}"
                        for method, region in pooled.items())
    beats = all(ours.psnr() > region.psnr() and ours.lbp() < region.lbp()
                for _, region in others)
    return (f"walls' hidden pixels ({ours.walls} walls, {ours.pixels} px): {figures}; "
            f"{first} beats {'/'.join(m for m, _ in others) or 'nothing'} on both: "
            f"{'yes' if beats else 'NO'}")


def _plane_images(scan_dir: Path) -> tuple[dict, object]:
    """The room's plane images after Plane2Image, by plane name, as PendingPlane, and the
    layout they were made for."""
    import bpy

    from roomrecon_addon.blender.pipeline import PipelineState, RunOptions, run_steps
    from roomrecon_addon.blender.post_texturing import planes_to_inpaint
    from roomrecon_addon.core.pipeline.timing import StepClock
    from roomrecon_addon.core.settings import Settings

    photos = recaptured_folder(scan_dir)
    if not (photos / "scan.json").is_file():
        texturing_inputs(scan_dir)  # the photos along the plan, simulated once and cached
    empty_scene(bpy)
    state = run_steps(["import", "mesh", "capture", "texturing", "plane2image"],
                      bpy.context.scene, PipelineState(), Settings(), StepClock(),
                      RunOptions(scan_dir, photos=photos))
    pending, _ = planes_to_inpaint()
    return {str(bpy.data.images[name].get("rr_plane", name)): plane
            for name, plane in pending.items()}, state.layout


def _per_face_plane_images(pending: dict, layout) -> dict[str, np.ndarray]:
    """The same plane images with the texels their view did not see put back (the atlases'
    alpha ignored): what view selection's per-face decision alone gives, for comparison."""
    from roomrecon_addon.blender.plane2image import TexturedFaces, textured_object
    from roomrecon_addon.core.plane2image.atlas_lookup import plane_lookup, sampled_image
    from roomrecon_addon.core.plane2image.cameras import plane_labels
    from roomrecon_addon.core.plane_frames import layout_plane_frames

    faces = TexturedFaces.read(textured_object())
    frames = layout_plane_frames(layout)
    labels, sizes = plane_labels(frames), faces.atlas_sizes()
    atlases = faces.atlases()[0]
    return {frame.name: sampled_image(plane_lookup(frame, faces.triangles(labels[frame.name]),
                                                   sizes, pending[frame.name].pixels_per_metre),
                                      atlases)
            for frame in frames if frame.name in pending}


def _filled(pending: dict, method: str) -> dict:
    """The planes inpainted as the pipeline's post-texturing step does (in parallel)."""
    from roomrecon_addon.blender.post_texturing import inpaint_planes

    return {name: plane.pixels
            for name, plane in inpaint_planes(pending, method, None, 3.0).items()}


def _truth(truth: Path, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The plane's true RGB, its plane mask and its hidden-by-furniture mask."""
    import cv2

    image = cv2.imread(str(truth / f"{name}.png"), cv2.IMREAD_UNCHANGED).astype(np.float32) / 255
    hidden = cv2.imread(str(truth / f"{name}_mask.png"), cv2.IMREAD_GRAYSCALE) > 127
    return image[..., 2::-1], image[..., 3] > 0.5, hidden


def _scores(filled: np.ndarray, plane, truth: Path, name: str) -> str:
    from roomrecon_addon.core.evaluation.metrics import lbp_chi_square, psnr

    rgb, inside, hidden = _truth(truth, name)
    holes = plane.pixels[..., 3] < 0.5
    ppm = plane.pixels_per_metre
    parts = [f"LBP plane {lbp_chi_square(filled, rgb, inside, ppm):.3f}"]
    if name in ("floor", "ceiling"):
        parts.append(f"(target <= {FLOOR_CEILING_LBP_TARGET})")
    parts.append(f"holes: LBP {lbp_chi_square(filled, rgb, inside & holes, ppm):.3f}, "
                 f"PSNR {psnr(filled[..., :3], rgb, inside & holes):.2f} dB")
    if hidden.any():
        parts.append(f"hidden: LBP {lbp_chi_square(filled, rgb, hidden, ppm):.3f}, "
                     f"PSNR {psnr(filled[..., :3], rgb, hidden):.2f} dB")
    return "; ".join(parts)


def _bleeding(pixels: np.ndarray, per_face: np.ndarray, truth: Path, name: str) -> str:
    """The share of the pixels furniture hides that are textured and differ from the truth by
    more than BLEEDING_DELTA_E (the furniture painted onto the plane), with the target, and
    the same share in the `per_face` image (view selection's decision alone)."""
    rgb, inside, hidden = _truth(truth, name)
    hidden &= inside
    if not hidden.any():
        return "no pixel hidden by furniture"
    covered = float((hidden & (pixels[..., 3] >= 0.5)).sum() / hidden.sum())
    return (f"{hidden.mean():.1%} hidden by furniture, {covered:.1%} of it textured, "
            f"bleeding {_bled_share(pixels, rgb, hidden):.2%} (target < {BLEEDING_TARGET:.0%}); "
            f"deciding per face only, bleeding {_bled_share(per_face, rgb, hidden):.2%}")


def _bled_share(pixels: np.ndarray, rgb: np.ndarray, hidden: np.ndarray) -> float:
    """Of the `hidden` pixels, the share textured and more than BLEEDING_DELTA_E from the
    true `rgb`."""
    import cv2

    def lab(image: np.ndarray) -> np.ndarray:
        return cv2.cvtColor(np.ascontiguousarray(image[..., :3], np.float32), cv2.COLOR_RGB2Lab)

    delta = np.linalg.norm(lab(pixels) - lab(rgb), axis=-1)
    return float((hidden & (pixels[..., 3] >= 0.5) & (delta > BLEEDING_DELTA_E)).sum()
                 / hidden.sum())
