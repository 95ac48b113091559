"""The texture benchmark: each method's texturing time on the simulated rooms (medians after
a warm-up run), the walls' PSNR against the ground truth, and the refined photo poses."""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

from benchmark_rooms import cached_sample_scan, recaptured_folder, texturing_inputs

#: The paper's texturing times (s) on its 12-core desktop.
PAPER_TEXTURING_S = {"colormapopt": 78.50, "planeopt": 273.79, "mvstex": 8.48,
                     "seamlesstex": 32.62, "ours-mvstex": 3.23, "ours-seamlesstex": 4.44}
OURS_MVSTEX_TARGET_S = 3.2
SPEEDUP_TARGET = 2.5
#: Pose refinement of the recaptured photos, from the default drift and placement noise.
POSE_TARGET_MM, POSE_TARGET_DEG = 3.0, 0.05


def wall_psnr(scan, result, photos_only: bool = False, pooled: bool = False) -> float:
    """Mean PSNR of the textured walls against gt/planes (atlas lookup, hidden parts masked);
    with `photos_only`, of the faces textured from the photos alone (not the scan frames
    that fill their gaps); `pooled`, the PSNR of all walls' pixels together (a plain wall
    reproduced at 55 dB does not then outweigh a patterned one at 30 dB)."""
    import cv2
    import numpy as np

    from roomrecon_addon.core.evaluation.metrics import psnr
    from roomrecon_addon.core.plane_frames import layout_plane_frames
    from roomrecon_addon.core.texturing.plane_lookup import plane_image

    scores = []
    for index, frame in enumerate(layout_plane_frames(scan.layout)[:len(scan.layout.walls)]):
        on_wall = result.mesh.labels == index
        if photos_only and result.photo_count is not None:
            on_wall &= (result.selection.labels > 0) & \
                (result.selection.labels <= result.photo_count)
        faces = np.nonzero(on_wall)[0]
        image, seen = plane_image(frame, result.mesh, result.atlas, faces)
        planes = scan.root / "gt" / "planes"
        truth = cv2.cvtColor(cv2.imread(str(planes / f"{frame.name}.png")), cv2.COLOR_BGR2RGB)
        hidden = cv2.imread(str(planes / f"{frame.name}_mask.png"), cv2.IMREAD_GRAYSCALE) > 0
        compared = seen & ~hidden
        if pooled:
            scores.append((np.sum((image[compared] - truth[compared] / 255.0) ** 2),
                           3 * np.count_nonzero(compared)))
        else:
            scores.append(psnr(image, truth / 255.0, compared))
    if pooled:
        return float(10 * np.log10(sum(c for _, c in scores) / sum(e for e, _ in scores)))
    return statistics.mean(scores)


def photos_at_true_poses_psnr(scan, result, true_poses: list) -> float:
    """wall_psnr(photos_only=True) of the photos themselves: each wall pixel the result
    textures from a photo resampled (bicubic) straight from that photo at its true pose
    (`true_poses`, camera-to-world, in the photos' order). What the photos hold, before
    registration, atlas and leveling."""
    import cv2
    import numpy as np

    from roomrecon_addon.core.camera import project
    from roomrecon_addon.core.evaluation.metrics import psnr
    from roomrecon_addon.core.plane_frames import layout_plane_frames
    from roomrecon_addon.core.texturing.plane_lookup import face_index_image, plane_image
    from roomrecon_addon.core.texturing.views import read_rgb8

    labels = result.selection.labels
    from_photo = (labels > 0) & (labels <= result.photo_count)
    scores, decoded = [], {}
    for index, frame in enumerate(layout_plane_frames(scan.layout)[:len(scan.layout.walls)]):
        planes = scan.root / "gt" / "planes"
        truth = cv2.cvtColor(cv2.imread(str(planes / f"{frame.name}.png")), cv2.COLOR_BGR2RGB)
        hidden = cv2.imread(str(planes / f"{frame.name}_mask.png"), cv2.IMREAD_GRAYSCALE) > 0
        faces = np.nonzero((result.mesh.labels == index) & from_photo)[0]
        compared = plane_image(frame, result.mesh, result.atlas, faces)[1] & ~hidden
        if not compared.any():
            continue
        owner = face_index_image(frame, result.mesh, faces)
        pixel_label = np.where(owner >= 0, labels[np.maximum(owner, 0)], 0)
        image, grid = np.zeros(truth.shape, np.float32), frame.pixel_grid()
        for label in np.unique(pixel_label[compared]):
            seen = compared & (pixel_label == label)
            rows, columns = np.nonzero(seen)
            box = np.s_[rows.min():rows.max() + 1, columns.min():columns.max() + 1]
            photo = result.photos[label - 1]
            pixels, _ = project(photo.intrinsics, np.asarray(true_poses[label - 1]), grid[box])
            if label not in decoded:
                decoded[label] = read_rgb8(photo)
            colours = cv2.remap(decoded[label], *(pixels[..., k].astype(np.float32)
                                                  for k in (0, 1)), cv2.INTER_CUBIC,
                                borderMode=cv2.BORDER_REPLICATE)
            image[box][seen[box]] = colours[seen[box]] / 255.0
        scores.append(psnr(image, truth / 255.0, compared))
    return statistics.mean(scores)


#: The texture benchmark's rooms (cache folder, frame size, keyframe files): the sample room
#: as the simulator scans it by default, and the same room scanned as the real iPhone capture
#: records it (../shared/realdata: 1920x1440 JPEG keyframes), the paper's C_sampled frames.



TEXTURE_ROOMS = {"sample": ("sample-room", 640, 480, "png"),
                 "sample-phone": ("sample-room-1920-jpg", 1920, 1440, "jpg")}


def run_texture(args: argparse.Namespace) -> int:
    """Texturing time of each method on the sample room (ray caster, view selection, chart
    alignment, atlas, seam leveling, pose refinement where the method has it)."""
    for room in args.rooms.split(","):
        if room not in TEXTURE_ROOMS:
            raise SystemExit(f"unknown room {room!r}: choose from {', '.join(TEXTURE_ROOMS)}")
        _texture_room(room, args.methods.split(","), args.runs)
    return 0


def _texture_room(room: str, methods: list[str], runs: int) -> None:
    """The texture benchmark on one room: each method's median, then the targets."""
    from roomrecon_addon.core.settings import TexturingSettings
    from roomrecon_addon.core.texturing.pipeline import method_photos, texture_mesh
    from roomrecon_addon.core.texturing.views import open3d_ray_blocker

    name, width, height, image_format = TEXTURE_ROOMS[room]
    scan, combined, sampled, recaptured = texturing_inputs(
        cached_sample_scan(name, 120, width, height, image_format))
    references = [scan.frames[i] for i in sampled]
    print(f"{room} ({width}x{height} {image_format.upper()} scan frames): "
          f"{combined.face_count} faces, C_sampled "
          f"{len(sampled)} frames, C_recaptured {len(recaptured)} photos; median of {runs} "
          "runs per method after a warm-up run", flush=True)
    medians = {}
    variants = [(m, TexturingSettings(method=m)) for m in methods]
    if "ours-mvstex" in methods:
        variants.append(("ours-mvstex, no pose refinement",
                         TexturingSettings(method="ours-mvstex", pose_refinement="off")))
    for method, settings in variants:
        photos = method_photos(settings, scan.frames, sampled, recaptured)
        durations = []
        for _ in range(runs + 1):
            start = time.perf_counter()
            result = texture_mesh(combined, photos, settings, scan.layout,
                                  open3d_ray_blocker(combined), references,
                                  scan_frames=scan.frames)
            durations.append(time.perf_counter() - start)
        # The first run is a warm-up: on these VMs memory a process touches for the first
        # time costs up to 10 us a page, which made first runs up to 3x slower.
        medians[method] = statistics.median(durations[1:])
        steps = ", ".join(f"{k} {v / 1000:.2f}" for k, v in result.timings_ms.items())
        print(f"  {method:32s} {len(photos):3d} photos  median {medians[method]:6.2f} s "
              f"(paper {PAPER_TEXTURING_S.get(method, float('nan')):5.2f} s)  walls "
              f"{wall_psnr(scan, result):5.2f} dB  [{steps}]", flush=True)
        if settings.refines_poses and photos is recaptured:
            print_pose_errors(scan.root, result.frames)
    for ours_name in ("ours-mvstex", "ours-mvstex, no pose refinement"):
        if ours_name not in medians:
            continue
        ours = medians[ours_name]
        print(f"{room}: {ours_name}: {ours:.2f} s; target <= {OURS_MVSTEX_TARGET_S} s "
              f"({'meets' if ours <= OURS_MVSTEX_TARGET_S else 'MISSES'})")
        if "mvstex" in medians:
            ratio = medians["mvstex"] / ours
            print(f"  mvstex / {ours_name}: {ratio:.2f}x; target >= {SPEEDUP_TARGET}x "
                  f"({'meets' if ratio >= SPEEDUP_TARGET else 'MISSES'}); paper 2.63x")


def print_pose_errors(scan_dir: Path, refined: list) -> None:
    """The refined photo poses against the simulator's true ones (gt/recaptured.json), walls
    apart from floor and ceiling, with the target (3 mm and 0.05 degrees)."""
    import numpy as np

    from roomrecon_addon.core.texturing.pose_refinement import pose_change

    truth_file = recaptured_folder(scan_dir) / "gt" / "recaptured.json"
    truth = json.loads(truth_file.read_text())["true_camera_to_world"]
    groups: dict[str, list[tuple[float, float]]] = {"walls": [], "floor/ceiling": []}
    for photo, true_pose in zip(refined, truth):
        looks_up_or_down = abs(photo.camera_to_world[2, 2]) > 0.7
        groups["floor/ceiling" if looks_up_or_down else "walls"].append(
            pose_change(np.array(true_pose), photo.camera_to_world))
    for name, errors in groups.items():
        if errors:
            metres, degrees = (max(e[i] for e in errors) for i in (0, 1))
            met = metres * 1000 <= POSE_TARGET_MM and degrees <= POSE_TARGET_DEG
            print(f"    pose error of the {len(errors)} {name} photos: at most "
                  f"{metres * 1000:.2f} mm, {degrees:.3f} deg; target <= {POSE_TARGET_MM} "
                  f"mm, {POSE_TARGET_DEG} deg ({'meets' if met else 'MISSES'})", flush=True)


#: Photos off the plan (issue 5/9): each this far sideways from its planned spot and turned
#: this much back towards it; their walls may lose at most OFF_PLAN_LOSS_TARGET_DB.
OFF_PLAN_M, OFF_PLAN_DEG, OFF_PLAN_LOSS_TARGET_DB = 1.5, 40.0, 1.0


def run_off_plan(args: argparse.Namespace) -> int:
    """ours-mvstex's walls from photos taken along the plan and from photos taken 1.5 m and
    40 degrees off it (every photo a candidate, scan frames filling what they miss), with
    how many photos textured and the share of the walls textured from photos."""
    from benchmark_rooms import cached_room_scan

    from roomrecon_addon.core.settings import TexturingSettings
    from roomrecon_addon.core.simulation.capture import RecaptureSettings
    from roomrecon_addon.core.texturing.pipeline import texture_mesh
    from roomrecon_addon.core.texturing.views import open3d_ray_blocker

    off_plan = RecaptureSettings(off_plan_m=OFF_PLAN_M, off_plan_deg=OFF_PLAN_DEG)
    settings = TexturingSettings(method="ours-mvstex")
    for room in args.rooms.split(","):
        scores, ceilings = {}, {}
        for name, recapture, suffix in (("on the plan", None, ""),
                                        ("off the plan", off_plan, "-offplan")):
            scan, combined, sampled, photos = texturing_inputs(cached_room_scan(room),
                                                               recapture, suffix)
            result = texture_mesh(combined, photos, settings, scan.layout,
                                  open3d_ray_blocker(combined),
                                  [scan.frames[i] for i in sampled], scan_frames=scan.frames)
            summary = result.summary()
            walls = [shares for plane, shares in summary["sources"].items()
                     if plane.startswith("wall_")]
            scores[name] = wall_psnr(scan, result, photos_only=True)
            truth_file = recaptured_folder(scan.root, suffix) / "gt" / "recaptured.json"
            ceilings[name] = photos_at_true_poses_psnr(
                scan, result, json.loads(truth_file.read_text())["true_camera_to_world"])
            used = sum(entry["used"] for entry in summary["photo_usage"])
            print(f"{room} {name}: walls {scores[name]:5.2f} dB where the photos texture "
                  f"them (mean of walls; all walls' pixels pooled "
                  f"{wall_psnr(scan, result, photos_only=True, pooled=True):5.2f} dB), "
                  f"{wall_psnr(scan, result, pooled=True):5.2f} dB on all textured pixels; "
                  f"{used} of {len(photos)} "
                  f"photos used, walls {100 * statistics.mean(w['photo'] for w in walls):.1f}"
                  f" % from photos, {100 * statistics.mean(w['scan'] for w in walls):.1f} % "
                  f"from {len(summary['fill_frames'])} scan frames", flush=True)
        loss = scores["on the plan"] - scores["off the plan"]
        print(f"{room}: off-plan loss {loss:+.2f} dB where the photos texture; target <= "
              f"{OFF_PLAN_LOSS_TARGET_DB} dB "
              f"({'meets' if loss <= OFF_PLAN_LOSS_TARGET_DB else 'MISSES'})", flush=True)
        print(f"  the photos themselves on those pixels (each resampled from its true pose): "
              f"on the plan {ceilings['on the plan']:5.2f} dB, off it "
              f"{ceilings['off the plan']:5.2f} dB, "
              f"{ceilings['on the plan'] - ceilings['off the plan']:+.2f} dB apart", flush=True)
    return 0


#: ours-mvstex's walls on a room scanned with a phone's auto-exposure may lose at most this
#: much against the same room scanned with one exposure.
EXPOSURE_LOSS_TARGET_DB = 0.5


def run_exposure(args: argparse.Namespace) -> int:
    """The walls' PSNR of each room scanned with one exposure and with a phone's
    auto-exposure and white balance (scan frames and photos), texturing with and without
    exposure compensation; the loss against the one-exposure room beside its target."""
    from benchmark_rooms import cached_room_scan

    from roomrecon_addon.core.settings import TexturingSettings
    from roomrecon_addon.core.texturing.pipeline import method_photos, texture_mesh
    from roomrecon_addon.core.texturing.views import open3d_ray_blocker

    for room in args.rooms.split(","):
        scores = {}
        for exposed in (False, True):
            scan, combined, sampled, recaptured = texturing_inputs(
                cached_room_scan(room, phone_exposure=exposed))
            references = [scan.frames[i] for i in sampled]
            for method in args.methods.split(","):
                for compensation in (True, False):
                    settings = TexturingSettings(method=method,
                                                 exposure_compensation=compensation)
                    photos = method_photos(settings, scan.frames, sampled, recaptured)
                    result = texture_mesh(combined, photos, settings, scan.layout,
                                          open3d_ray_blocker(combined), references,
                                          scan_frames=scan.frames)
                    scores[exposed, method, compensation] = (
                        wall_psnr(scan, result, pooled=True), wall_psnr(scan, result))
        for method in args.methods.split(","):
            _print_exposure_loss(room, method, scores)
    return 0


def _print_exposure_loss(room: str, method: str, scores: dict) -> None:
    """One room and method: the walls' PSNR with one exposure and with a phone's, the loss
    beside its target. The verdict is on the walls' pixels pooled; the mean of the walls'
    own PSNRs is printed beside it, since a plain wall reproduced at 59 dB (a quarter of a
    grey level) loses 5 dB to the 8-bit rounding of a gain applied and divided out again."""
    one, one_raw = scores[False, method, True], scores[False, method, False]
    compensated, raw = scores[True, method, True], scores[True, method, False]
    loss, mean_loss = one[0] - compensated[0], one[1] - compensated[1]
    verdict = "meets" if loss <= EXPOSURE_LOSS_TARGET_DB else "MISSES"
    print(f"{room} {method}: walls {one[0]:5.2f} dB pooled with one exposure "
          f"({one_raw[0]:5.2f} without compensation); phone exposure {compensated[0]:5.2f} dB "
          f"compensated, {raw[0]:5.2f} dB without: loss {loss:+.2f} dB (without compensation "
          f"{one[0] - raw[0]:+.2f} dB); target <= {EXPOSURE_LOSS_TARGET_DB} dB ({verdict}); "
          f"mean of the walls' PSNRs {one[1]:5.2f} -> {compensated[1]:5.2f} dB, loss "
          f"{mean_loss:+.2f} dB", flush=True)


def run_poseless(args: argparse.Namespace) -> int:
    """Each room's recaptured photos written as a camera app leaves them (JPEGs with a
    phone's EXIF: FocalLength and the rounded 35 mm equivalent; no pose, no depth): how
    many are placed in the scan, their pose error before and after refinement, and
    ours-mvstex's walls from them beside the walls from the posed photos."""
    import tempfile

    from benchmark_rooms import cached_room_scan

    from roomrecon_addon.core.capture_plan.photo_localisation import localise_photos
    from roomrecon_addon.core.formats.plain_photos import read_plain_photos

    for room in args.rooms.split(","):
        scan_dir = cached_room_scan(room)
        scan, combined, sampled, photos = texturing_inputs(scan_dir)
        truth = json.loads((recaptured_folder(scan_dir) / "gt" / "recaptured.json")
                           .read_text())["true_camera_to_world"]
        references = [scan.frames[i] for i in sampled]
        with tempfile.TemporaryDirectory() as folder:
            start = time.perf_counter()
            placed = localise_photos(read_plain_photos(_plain_copies(photos, Path(folder))),
                                     references)
            seconds = time.perf_counter() - start
            frames = [entry.frame for entry in placed if entry.frame is not None]
            truths = {photo.name: truth[index] for index, photo in enumerate(photos)}
            print(f"{room}: {len(frames)} of {len(photos)} photos placed in {seconds:.1f} s; "
                  f"before refinement {_pose_errors(frames, truths)}", flush=True)
            for entry in placed:
                if entry.frame is None:
                    print(f"  {entry.photo.name} left out: {entry.reason}", flush=True)
            plain = _ours_mvstex(scan, combined, frames, references)
            posed = _ours_mvstex(scan, combined, photos, references)
        print(f"{room}: after refinement {_pose_errors(plain.photos, truths)}; focal length "
              f"off by {_focal_errors(plain.photos, photos)}", flush=True)
        print(f"{room}: ours-mvstex walls from the plain photos {wall_psnr(scan, plain):5.2f} dB "
              f"(pooled {wall_psnr(scan, plain, pooled=True):5.2f} dB), from the posed photos "
              f"{wall_psnr(scan, posed):5.2f} dB (pooled "
              f"{wall_psnr(scan, posed, pooled=True):5.2f} dB); target within 0.5 dB",
              flush=True)
    return 0


def _plain_copies(photos, folder: Path) -> Path:
    """The photos' images alone, as JPEGs with a phone's EXIF focal length."""
    import cv2
    import numpy as np

    from roomrecon_addon.core.formats.exif import FILM_DIAGONAL_MM, exif_segment, with_exif

    for photo in photos:
        image = cv2.imread(str(photo.image_path))
        encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes()
        equivalent = round(photo.intrinsics.fx * FILM_DIAGONAL_MM / np.hypot(*photo.image_size))
        (folder / f"{photo.name}.jpg").write_bytes(
            with_exif(encoded, exif_segment(5.1, equivalent)))
    return folder


def _ours_mvstex(scan, combined, photos, references):
    from roomrecon_addon.core.settings import TexturingSettings
    from roomrecon_addon.core.texturing.pipeline import texture_mesh
    from roomrecon_addon.core.texturing.views import open3d_ray_blocker

    return texture_mesh(combined, photos, TexturingSettings(method="ours-mvstex"), scan.layout,
                        open3d_ray_blocker(combined), references, scan_frames=scan.frames)


def _pose_errors(frames, truths: dict) -> str:
    """The range of the frames' position (mm) and rotation (degrees) errors."""
    import numpy as np

    from roomrecon_addon.core.camera import pose_change

    if not frames:
        return "no photo"
    errors = np.array([pose_change(np.array(truths[frame.name]), frame.camera_to_world)
                       for frame in frames])
    return (f"{1000 * errors[:, 0].min():.1f}-{1000 * errors[:, 0].max():.1f} mm, "
            f"{errors[:, 1].min():.3f}-{errors[:, 1].max():.3f} degrees")


def _focal_errors(frames, photos) -> str:
    true_focal = {photo.name: photo.intrinsics.fx for photo in photos}
    errors = [100 * abs(frame.intrinsics.fx / true_focal[frame.name] - 1) for frame in frames]
    return f"{min(errors):.2f}-{max(errors):.2f} %" if errors else "no photo"
