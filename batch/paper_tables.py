"""The paper's Table 1 and texturing-time table on simulated rooms (and a hold-out evaluation
on the real scan), for `batch/benchmark.py paper`.

Global: each method's Plane2Image (Workbench) of every wall against gt/planes, where the
texture is and no furniture stands in front. Local: M_textured rendered (by ray casting) at
the simulator's curated gt/local poses against the sharp photos taken there, where the
photo sees a layout plane and the model has texture. Real scan: every tenth frame is held
out of the whole pipeline, and the model rendered at its pose is compared with it where the
model has texture and the frame's depth agrees with the rendered depth.
"""

from __future__ import annotations

import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from cli_common import empty_scene

#: The paper's Table 1 (global and local means) and its texturing times (s).
PAPER = {
    "colormapopt": {"global": {"psnr": 16.09, "ssim": 0.77, "st_lpips": 0.25, "blur": 0.44},
                    "local": {"psnr": 20.19, "ssim": 0.84, "st_lpips": 0.17, "blur": 0.25},
                    "texturing_s": 78.50},
    "planeopt": {"global": {"psnr": 16.49, "ssim": 0.77, "st_lpips": 0.25, "blur": 0.41},
                 "local": {"psnr": 20.13, "ssim": 0.84, "st_lpips": 0.17, "blur": 0.22},
                 "texturing_s": 273.79},
    "mvstex": {"global": {"psnr": 17.09, "ssim": 0.80, "st_lpips": 0.19, "blur": 0.33},
               "local": {"psnr": 20.87, "ssim": 0.86, "st_lpips": 0.10, "blur": 0.22},
               "texturing_s": 8.48},
    "seamlesstex": {"global": {"psnr": 17.61, "ssim": 0.81, "st_lpips": 0.18, "blur": 0.34},
                    "local": {"psnr": 21.32, "ssim": 0.87, "st_lpips": 0.09, "blur": 0.23},
                    "texturing_s": 32.62},
    "ours-mvstex": {"global": {"psnr": 20.35, "ssim": 0.91, "st_lpips": 0.11, "blur": 0.29},
                    "local": {"psnr": 21.35, "ssim": 0.86, "st_lpips": 0.09, "blur": 0.20},
                    "texturing_s": 3.23},
    "ours-seamlesstex": {"global": {"psnr": 20.80, "ssim": 0.92, "st_lpips": 0.10,
                                    "blur": 0.29},
                         "local": {"psnr": 21.33, "ssim": 0.86, "st_lpips": 0.09, "blur": 0.20},
                         "texturing_s": 4.44}}
METRICS = ("psnr", "ssim", "st_lpips", "blur")


def textured_planes(scan, result, folder: Path) -> tuple[dict, dict]:
    """Plane2Image (Workbench) of a texturing result, and the final images after
    post-texturing (the walls inpainted as the pipeline does), scored against gt/planes: the
    first on the pixels textured, the second on every pixel of the wall."""
    import bpy

    from roomrecon_addon.blender.plane2image import render_plane_images, write_plane_pngs
    from roomrecon_addon.blender.scene_building import new_collection
    from roomrecon_addon.blender.texturing import TEXTURED_COLLECTION, textured_objects
    from roomrecon_addon.core.evaluation.plane_evaluation import evaluate_planes
    from roomrecon_addon.core.plane_frames import layout_plane_frames

    empty_scene(bpy)
    obj = textured_objects(result.mesh, result.atlas,
                          new_collection(bpy.context.scene, TEXTURED_COLLECTION),
                          len(scan.layout.walls))[0]
    images = {name: image for name, image in
              render_plane_images(obj, layout_plane_frames(scan.layout)).items()
              if name.startswith("wall_")}
    write_plane_pngs(images, folder / "plane2image")
    write_plane_pngs({name: finished_wall(image) for name, image in images.items()},
                     folder / "final")
    return tuple(evaluate_planes(scan.root, folder / kind)["planes"]
                 for kind in ("plane2image", "final"))


def finished_wall(image: np.ndarray) -> np.ndarray:
    """A wall's Plane2Image after post-texturing: its untextured pixels inpainted (Telea, the
    default), every pixel then counted as textured; a wall no view textured stays empty."""
    from roomrecon_addon.core.post_texturing.inpainting import inpaint, untextured_mask

    if untextured_mask(image).all():
        return image
    finished = inpaint(image)
    finished[..., 3] = 1.0
    return finished


def local_views(scan_dir: Path, result) -> list[dict]:
    """The model at each gt/local pose against the photo there, on the layout planes."""
    from roomrecon_addon.core.formats import load_scan
    from roomrecon_addon.core.formats.jsondoc import load_json
    from roomrecon_addon.core.evaluation.metrics import image_metrics
    from roomrecon_addon.core.simulation.capture import pixel_rays
    from roomrecon_addon.core.simulation.geometry import room_geometry
    from roomrecon_addon.core.simulation.room import room_from_document
    from roomrecon_addon.core.texturing.view_rendering import render_view
    from roomrecon_addon.core.texturing.views import load_rgb

    geometry = room_geometry(room_from_document(load_json(scan_dir / "gt" / "room.json")))
    rows = []
    for frame in load_scan(scan_dir / "gt" / "local").frames:
        k = frame.intrinsics
        grid_rows, grid_columns = np.mgrid[0:k.height, 0:k.width]
        origins, directions, _ = pixel_rays(k, frame.camera_to_world, grid_columns, grid_rows)
        _, ids = geometry.cast(origins, directions)
        on_plane = ((ids >= 0) & (ids < geometry.first_box_id)).reshape(k.height, k.width)
        view = render_view(result.mesh, result.atlas, frame)
        layout_face = result.mesh.labels[np.maximum(view.faces, 0)] >= 0
        mask = on_plane & view.textured(result.atlas) & layout_face
        if mask.mean() > 0.05:
            rows.append(image_metrics(view.image, load_rgb(frame), mask))
    return rows


def held_out_renders(frames, result) -> list[tuple]:
    """(frame, rendered view, mask) of the real held-out frames the score uses: the model
    rendered at each frame's pose, the mask where the model has texture and the frame's own
    depth lies on a large flat surface of the room (a wall, the floor or the ceiling:
    permanent_surface), so it does not depend on the layout being judged; frames whose mask
    covers 5 % or less are left out."""
    from roomrecon_addon.core.texturing.view_rendering import render_view

    renders = []
    for frame in frames:
        if frame.depth is None:
            continue
        view = render_view(result.mesh, result.atlas, frame)
        mask = view.textured(result.atlas) & permanent_surface(frame)
        if mask.mean() > 0.05:
            renders.append((frame, view, mask))
    return renders


def held_out_views(renders: list[tuple]) -> list[dict]:
    """The model at real held-out frames' poses against those photos (held_out_renders)."""
    from roomrecon_addon.core.evaluation.metrics import psnr, ssim
    from roomrecon_addon.core.texturing.views import load_rgb

    rows = []
    for frame, view, mask in renders:
        photo = load_rgb(frame)
        rows.append({"psnr": psnr(view.image, photo, mask),
                     "ssim": ssim(view.image, photo, mask),
                     "psnr_exposure_matched": psnr(exposure_matched(view.image, photo, mask),
                                                   photo, mask)})
    return rows


def nearest_frame_views(renders: list[tuple], training) -> list[dict]:
    """A reference for the real hold-out: each held-out photo predicted by its nearest
    training frame (the same moment of the scan, so the same exposure and tracking drift)
    reprojected through the model's surfaces, on held_out_views' mask where that frame sees.
    A texture made for all frames knows no single frame's exposure: this is what the
    hold-out can reward beyond the texture's consistency."""
    from roomrecon_addon.core.camera import project, world_rays
    from roomrecon_addon.core.evaluation.metrics import psnr
    from roomrecon_addon.core.texturing.image_sampling import sample_bilinear
    from roomrecon_addon.core.texturing.views import load_rgb

    rows = []
    for frame, view, mask in renders:
        nearest = min(training, key=lambda other: _pose_distance(frame, other))
        pixel_rows, columns = np.nonzero(mask)
        rays = world_rays(frame.intrinsics, frame.camera_to_world,
                          np.stack([columns, pixel_rows], axis=-1).astype(float))
        points = frame.camera_center + rays * view.depth[pixel_rows, columns][:, None]
        pixels, depth = project(nearest.intrinsics, nearest.camera_to_world, points)
        k = nearest.intrinsics
        seen = (depth > 0.05) & (pixels[:, 0] >= 0) & (pixels[:, 1] >= 0) \
            & (pixels[:, 0] <= k.width - 1) & (pixels[:, 1] <= k.height - 1)
        prediction = np.zeros((*mask.shape, 3), np.float32)
        prediction[pixel_rows[seen], columns[seen]] = sample_bilinear(
            load_rgb(nearest), pixels[seen, 0], pixels[seen, 1])
        scored = np.zeros_like(mask)
        scored[pixel_rows[seen], columns[seen]] = True
        photo = load_rgb(frame)
        rows.append({"psnr": psnr(prediction, photo, scored),
                     "psnr_exposure_matched": psnr(exposure_matched(prediction, photo, scored),
                                                   photo, scored)})
    return rows


def _pose_distance(frame, other) -> float:
    """Metres between the cameras plus half the cosine distance of their view directions."""
    directions = frame.camera_to_world[:3, 2] @ other.camera_to_world[:3, 2]
    return float(np.linalg.norm(frame.camera_center - other.camera_center)
                 + 0.5 * (1.0 - directions))


def exposure_matched(render: np.ndarray, photo: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The render with the held-out photo's own exposure: a least-squares RGB gain over the
    mask (a phone exposes and white-balances each frame on its own, which no texture made
    for all frames can know)."""
    gain = (photo[mask] * render[mask]).sum(axis=0) / np.maximum(
        (render[mask] ** 2).sum(axis=0), 1e-12)
    return np.clip(render * gain, 0.0, 1.0)


def permanent_surface(frame, planes: int = 5, min_share: float = 0.08) -> np.ndarray:
    """(H, W) bool at the frame's colour resolution: pixels whose own depth lies on one of
    the frame's largest flat surfaces that are vertical or horizontal (walls, floor,
    ceiling), found by RANSAC on its depth points; furniture and clutter are left out."""
    import cv2

    from roomrecon_addon.core.camera import unproject

    k = frame.intrinsics
    depth = frame.load_depth().astype(np.float64)
    scale_x, scale_y = depth.shape[1] / k.width, depth.shape[0] / k.height
    rows, columns = np.nonzero(depth > 0)
    pixels = np.stack([(columns + 0.5) / scale_x - 0.5, (rows + 0.5) / scale_y - 0.5], axis=-1)
    points = unproject(k, pixels, depth[rows, columns]) @ frame.camera_to_world[:3, :3].T
    surface = np.zeros(depth.shape, bool)
    free = np.ones(len(points), bool)
    generator = np.random.default_rng(0)
    for _ in range(planes):
        inliers = _largest_plane(points, free, depth[rows, columns], generator)
        if inliers is None or inliers.sum() < min_share * len(points):
            break
        surface[rows[inliers], columns[inliers]] = True
        free &= ~inliers
    return cv2.resize(surface.astype(np.uint8), (k.width, k.height),
                      interpolation=cv2.INTER_NEAREST).astype(bool)


def _largest_plane(points, free, depth, generator, trials: int = 300):
    """The inliers (N,) of the largest vertical or horizontal plane among the free points
    (within 2 cm + 1 % of the depth), or None."""
    candidates = np.nonzero(free)[0]
    if len(candidates) < 3:
        return None
    best, best_count = None, 0
    tolerance = 0.02 + 0.01 * depth
    for _ in range(trials):
        a, b, c = points[generator.choice(candidates, 3, replace=False)]
        normal = np.cross(b - a, c - a)
        length = np.linalg.norm(normal)
        if length < 1e-9:
            continue
        normal /= length
        if 0.15 < abs(normal[2]) < 0.985:  # neither a wall (normal horizontal) nor level
            continue
        inliers = free & (np.abs((points - a) @ normal) < tolerance)
        count = int(inliers.sum())
        if count > best_count:
            best, best_count = inliers, count
    return best


def spread(rows: list[dict], metrics: tuple[str, ...] = METRICS) -> dict:
    """Mean and standard deviation of each metric over rows ("unavailable" ones skipped)."""
    summary = {}
    for metric in metrics:
        values = [row[metric] for row in rows if isinstance(row.get(metric), float)
                  and np.isfinite(row[metric])]
        summary[metric] = ({"mean": statistics.mean(values),
                            "std": statistics.pstdev(values)} if values else "unavailable")
    return summary


def simulated_tables(rooms: list[str], methods: list[str], scans: dict[str, Path]) -> dict:
    """Every method on every simulated room: global and local metrics, texturing time."""
    from benchmark_rooms import texturing_inputs
    from roomrecon_addon.core.settings import TexturingSettings
    from roomrecon_addon.core.texturing.pipeline import method_photos, texture_mesh
    from roomrecon_addon.core.texturing.views import open3d_ray_blocker

    table = {method: {"global_rows": [], "final_rows": [], "local_rows": [], "times": []}
             for method in methods}
    for room in rooms:
        scan, combined, sampled, recaptured = texturing_inputs(scans[room])
        references = [scan.frames[i] for i in sampled]
        for method in methods:
            settings = TexturingSettings(method=method)
            photos = method_photos(settings, scan.frames, sampled, recaptured)
            start = time.perf_counter()
            result = texture_mesh(combined, photos, settings, scan.layout,
                                  open3d_ray_blocker(combined), references,
                                  scan_frames=scan.frames)
            table[method]["times"].append(time.perf_counter() - start)
            with tempfile.TemporaryDirectory() as folder:
                walls, final = textured_planes(scan, result, Path(folder))
            table[method]["global_rows"] += list(walls.values())
            table[method]["final_rows"] += list(final.values())
            table[method]["local_rows"] += local_views(scans[room], result)
            print(f"  {room:7s} {method:17s} texturing {table[method]['times'][-1]:6.2f} s, "
                  f"walls PSNR {_mean_psnr(walls):5.2f} dB, final images "
                  f"{_mean_psnr(final):5.2f} dB", flush=True)
    return {method: {"global": spread(t["global_rows"]), "final": spread(t["final_rows"]),
                     "local": spread(t["local_rows"]),
                     "texturing_s": statistics.mean(t["times"])}
            for method, t in table.items()}


def _mean_psnr(planes: dict) -> float:
    return statistics.mean(metrics["psnr"] for metrics in planes.values())


def real_tables(scan_dir: Path, methods: list[str]) -> dict:
    """Every method on the real scan, every tenth frame held out: hold-out PSNR and SSIM,
    with the layout as annotated and as fitted to the fused mesh."""
    return {"as annotated": real_table(scan_dir, methods, False),
            "fitted": real_table(scan_dir, methods, True)}


def real_table(scan_dir: Path, methods: list[str], fit: bool) -> dict:
    """real_tables for one layout, fitted or as annotated: the pipeline's mesh and capture
    steps on the scan less its held-out frames (whose nearest frames stand in for photos),
    then its texturing step per method."""
    import bpy

    from roomrecon_addon.blender.pipeline import PipelineState, RunOptions, run_steps
    from roomrecon_addon.core.formats import load_scan
    from roomrecon_addon.core.pipeline.timing import StepClock
    from roomrecon_addon.core.settings import Settings

    empty_scene(bpy)
    scan = load_scan(scan_dir)
    held_out = scan.frames[::10]
    scan.frames = [f for i, f in enumerate(scan.frames) if i % 10]
    settings, state = Settings(), PipelineState(scan=scan)
    settings.mesh.fit_layout = fit
    options, scene = RunOptions(scan_dir), bpy.context.scene
    run_steps(["mesh", "capture"], scene, state, settings, StepClock(), options)
    table = {}
    for method in methods:
        settings.texturing.method = method
        run_steps(["texturing"], scene, state, settings, StepClock(), options)
        renders = held_out_renders(held_out, state.textured)
        rows = held_out_views(renders)
        table[method] = {"local": spread(rows, ("psnr", "ssim", "psnr_exposure_matched")),
                         "views": len(rows)}
        scores = table[method]["local"]
        print(f"  real ({'fitted' if fit else 'as annotated'}) {method:17s} hold-out PSNR "
              f"{_mean(scores['psnr']):5.2f} dB, with each frame's exposure matched "
              f"{_mean(scores['psnr_exposure_matched']):5.2f} dB, over "
              f"{len(rows)} of {len(held_out)} held-out frames", flush=True)
    nearest = spread(nearest_frame_views(renders, scan.frames),  # the last method's model
                     ("psnr", "psnr_exposure_matched"))
    table["nearest scan frame"] = {"local": nearest}
    print(f"  real ({'fitted' if fit else 'as annotated'}) {'nearest scan frame':17s} "
          f"reprojected: {_mean(nearest['psnr']):5.2f} dB, exposure matched "
          f"{_mean(nearest['psnr_exposure_matched']):5.2f} dB (what the hold-out rewards "
          "beyond a consistent texture)", flush=True)
    return table


def _mean(score) -> float:
    """A spread's mean, NaN where the metric was unavailable."""
    return score["mean"] if isinstance(score, dict) else float("nan")


def cell(value) -> str:
    """mean (±std) of a spread entry."""
    if not isinstance(value, dict):
        return f"{'n/a':>14s}"
    return f"{value['mean']:6.2f} (±{value['std']:4.2f})"


def print_tables(results: dict) -> None:
    """Table 1 (local and global) and the texturing-time table, ours beside the paper's;
    then the final images (after post-texturing), which the paper does not score."""
    for scope in ("global", "local", "final"):
        print(f"\n{scope} texture quality: ours mean (std) [the paper's mean]")
        print(f"{'method':17s} " + " ".join(f"{m:>23s}" for m in METRICS))
        for method, row in results.items():
            paper = PAPER.get(method, {}).get(scope, {})
            cells = [f"{cell(row[scope][m])} [{_paper_cell(paper.get(m))}]" for m in METRICS]
            print(f"{method:17s} " + " ".join(f"{c:>23s}" for c in cells))
    print("\ntexturing time (s): ours on this machine / the paper's 12-core desktop")
    for method, row in results.items():
        paper = PAPER.get(method, {}).get("texturing_s", float("nan"))
        print(f"{method:17s} {row['texturing_s']:7.2f} / {paper:6.2f}")


def _paper_cell(value: float | None) -> str:
    return f"{value:5.2f}" if value is not None else "  -  "


def write_results(path: Path, results: dict, real: dict | None) -> None:
    """The tables as JSON: {"methods": {name: {"global", "local", "texturing_s"}}, "real"}."""
    document = {"methods": results, "paper": PAPER}
    if real is not None:
        document["real"] = real
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(document, indent=1))
