"""Global plane-to-plane evaluation: predicted plane images against a scan's gt/planes.

The paper scores the vertical walls; every plane is reported, and the summary averages
the walls. Pixels count where the ground truth belongs to the plane (its alpha), where the
prediction has texture (its alpha, if any) and, unless asked otherwise, where no furniture
hides the plane.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import ScanFormatError
from ..pipeline.lazy_import import lazy_module
from .metrics import UNAVAILABLE, image_metrics, lbp_chi_square
from ..formats.images import read_image

cv2 = lazy_module("cv2", "opencv-python-headless")

METRICS = ("psnr", "ssim", "blur", "st_lpips")


def read_rgba(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """An image as float RGB 0..1 and its alpha mask (all True when it has none)."""
    image = read_image(path, cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ScanFormatError(path, "image is missing or unreadable")
    if image.ndim == 2:
        image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    alpha = image[..., 3] > 0 if image.shape[2] == 4 else np.ones(image.shape[:2], bool)
    return cv2.cvtColor(image[..., :3], cv2.COLOR_BGR2RGB).astype(np.float64) / 255.0, alpha


def ground_truth_planes(scan: Path) -> list[str]:
    """Names of the planes that have a ground-truth image under gt/planes."""
    folder = scan / "gt" / "planes"
    if not folder.is_dir():
        raise ScanFormatError(folder, "no ground truth: the scan has no gt/planes folder")
    return sorted(p.stem for p in folder.glob("*.png")
                  if not p.stem.endswith(("_mask", "_shadow")))


def evaluate_plane(scan: Path, prediction_dir: Path, name: str,
                   include_hidden: bool = False) -> dict:
    """The four metrics of one predicted plane image."""
    truth, inside = read_rgba(scan / "gt" / "planes" / f"{name}.png")
    prediction, textured = read_rgba(prediction_dir / f"{name}.png")
    if prediction.shape != truth.shape:
        raise ScanFormatError(prediction_dir / f"{name}.png",
                              f"is {prediction.shape[1]}x{prediction.shape[0]}, the ground truth "
                              f"is {truth.shape[1]}x{truth.shape[0]}")
    mask = inside & textured
    hidden_path = scan / "gt" / "planes" / f"{name}_mask.png"
    if not include_hidden and hidden_path.is_file():
        mask &= read_image(hidden_path, cv2.IMREAD_GRAYSCALE) == 0
    return image_metrics(prediction, truth, mask)


def material_distance(scan: Path, prediction_dir: Path, name: str,
                      pixels_per_metre: float) -> float:
    """Whether a finished plane image reads as its material all over the plane, inpainted
    parts included: the LBP chi-square distance to the ground truth over the plane."""
    truth, inside = read_rgba(scan / "gt" / "planes" / f"{name}.png")
    prediction, _ = read_rgba(prediction_dir / f"{name}.png")
    return round(lbp_chi_square(prediction, truth, inside, pixels_per_metre), 4)


def evaluate_planes(scan: Path, prediction_dir: Path, include_hidden: bool = False,
                    material_pixels_per_metre: float | None = None) -> dict:
    """{"planes": {name: metrics}, "mean": ..., "std": ...}; mean and std are over walls.
    With `material_pixels_per_metre` (the images' resolution), each plane also gets its
    "lbp_chi_square" (material_distance)."""
    planes = {}
    for name in ground_truth_planes(scan):
        if (prediction_dir / f"{name}.png").is_file():
            planes[name] = evaluate_plane(scan, prediction_dir, name, include_hidden)
            if material_pixels_per_metre:
                planes[name]["lbp_chi_square"] = material_distance(
                    scan, prediction_dir, name, material_pixels_per_metre)
    if not planes:
        raise ScanFormatError(prediction_dir, "holds none of the plane images "
                                              f"{ground_truth_planes(scan)}")
    walls = [m for n, m in planes.items() if n.startswith("wall_")] or list(planes.values())
    return {"planes": planes, "mean": _summary(walls, np.mean), "std": _summary(walls, np.std)}


def _summary(rows: list[dict], reduce) -> dict:
    """Reduce each metric over rows; identical infinite PSNRs have a spread of 0."""
    summary = {}
    for metric in METRICS:
        values = np.array([row[metric] for row in rows if row[metric] != UNAVAILABLE], float)
        if not values.size:
            summary[metric] = UNAVAILABLE
        elif reduce is np.std and np.isinf(values).all():
            summary[metric] = 0.0
        else:
            summary[metric] = float(reduce(values))
    return summary
