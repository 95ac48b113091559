"""The metrics match scikit-image's reference values, and the planes benchmark behaves."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest
import skimage.data
from skimage.filters import gaussian
from skimage.measure import blur_effect
from skimage.metrics import peak_signal_noise_ratio, structural_similarity

from conftest import REPO
from roomrecon_addon.core.evaluation import metrics
from roomrecon_addon.core.evaluation.plane_evaluation import evaluate_planes


@pytest.fixture(scope="module")
def pair():
    truth = skimage.data.astronaut().astype(np.float64) / 255
    noisy = np.clip(truth + np.random.default_rng(0).normal(0, 0.05, truth.shape), 0, 1)
    return noisy, truth


def test_psnr_and_ssim_equal_skimage(pair):
    noisy, truth = pair
    assert metrics.psnr(noisy, truth) == pytest.approx(
        peak_signal_noise_ratio(truth, noisy, data_range=1.0))
    assert metrics.ssim(noisy, truth) == pytest.approx(
        structural_similarity(truth, noisy, data_range=1.0, channel_axis=2))


def test_a_full_mask_changes_nothing(pair):
    noisy, truth = pair
    everything = np.ones(truth.shape[:2], bool)
    assert metrics.psnr(noisy, truth, everything) == pytest.approx(metrics.psnr(noisy, truth))
    assert metrics.ssim(noisy, truth, everything) == pytest.approx(metrics.ssim(noisy, truth),
                                                                    abs=1e-12)
    assert metrics.blur(truth, everything) == pytest.approx(metrics.blur(truth))


def test_masked_psnr_scores_only_the_masked_pixels(pair):
    noisy, truth = pair
    half = np.zeros(truth.shape[:2], bool)
    half[:, :256] = True
    damaged = noisy.copy()
    damaged[:, 256:] = 0
    assert metrics.psnr(damaged, truth, half) == pytest.approx(
        peak_signal_noise_ratio(truth[:, :256], noisy[:, :256], data_range=1.0))


def test_blur_is_cretes_metric_and_grows_with_blur():
    camera = skimage.data.camera().astype(np.float64) / 255
    assert metrics.blur(camera) == pytest.approx(blur_effect(camera))
    assert metrics.blur(gaussian(camera, 2)) > metrics.blur(camera) + 0.1


def test_st_lpips_is_unavailable_without_its_packages(pair):
    import importlib.util

    installed = all(importlib.util.find_spec(name) for name in ("torch", "torchvision",
                                                                "stlpips_pytorch"))
    value = metrics.st_lpips(*pair)
    if installed:
        assert 0 <= value < 1 and metrics.st_lpips(pair[1], pair[1]) == pytest.approx(0)
    else:
        assert value == metrics.UNAVAILABLE


def _fake_scan(folder, rng):
    planes = folder / "gt" / "planes"
    planes.mkdir(parents=True)
    for name in ("wall_00", "wall_01", "floor"):
        image = (rng.random((60, 90, 3)) * 255).astype(np.uint8)
        image = cv2.GaussianBlur(image, (5, 5), 1.0)
        cv2.imwrite(str(planes / f"{name}.png"), np.dstack([image, np.full((60, 90), 255, np.uint8)]))
        cv2.imwrite(str(planes / f"{name}_mask.png"), np.zeros((60, 90), np.uint8))
    return folder


def test_ground_truth_against_itself_is_perfect(tmp_path):
    scan = _fake_scan(tmp_path / "scan", np.random.default_rng(1))
    results = evaluate_planes(scan, scan / "gt" / "planes")
    assert set(results["planes"]) == {"wall_00", "wall_01", "floor"}
    assert results["mean"]["psnr"] == float("inf") and results["mean"]["ssim"] == 1.0


def test_benchmark_planes_prints_the_table_and_writes_json(tmp_path):
    scan = _fake_scan(tmp_path / "scan", np.random.default_rng(2))
    prediction = tmp_path / "pred"
    prediction.mkdir()
    for name in ("wall_00", "wall_01", "floor"):
        truth = cv2.imread(str(scan / "gt" / "planes" / f"{name}.png"), cv2.IMREAD_UNCHANGED)
        cv2.imwrite(str(prediction / f"{name}.png"), cv2.GaussianBlur(truth, (9, 9), 3.0))
    result = subprocess.run([sys.executable, str(REPO / "batch" / "benchmark.py"), "planes",
                             "--scan", str(scan), "--pred", str(prediction),
                             "--json", str(tmp_path / "out.json")],
                            capture_output=True, text=True, cwd=REPO)
    assert result.returncode == 0, result.stderr
    assert "PSNR" in result.stdout and "walls" in result.stdout
    document = json.loads((tmp_path / "out.json").read_text())
    assert set(document) == {"planes", "mean", "std"}
    wall = document["planes"]["wall_00"]
    assert set(wall) == {"psnr", "ssim", "blur", "st_lpips"}
    assert 10 < wall["psnr"] < 40 and wall["ssim"] < 1
    truth_blur = metrics.blur(cv2.imread(str(scan / "gt" / "planes" / "wall_00.png")))
    assert wall["blur"] > truth_blur, "a blurred prediction scores a higher blur"


@pytest.mark.parametrize("sigma", [0.0, 1.0, 2.5, 6.0])
def test_crete_blur_is_skimages_blur_effect(sigma):
    """The OpenCV computation gives skimage's blur_effect (the paper's metric) on sharp to
    very blurred images, 8-bit and float alike."""
    import cv2
    from skimage.measure import blur_effect

    from roomrecon_addon.core.evaluation.metrics import crete_blur

    rng = np.random.default_rng(3)
    grey = (rng.random((240, 320)) * 255).astype(np.uint8)
    if sigma:
        grey = cv2.GaussianBlur(grey, (0, 0), sigma)
    expected = blur_effect(grey.astype(np.float64) / 255.0)
    assert crete_blur(grey) == pytest.approx(expected, abs=1e-6)
    assert crete_blur(grey.astype(np.float32) / 255.0) == pytest.approx(expected, abs=1e-6)
