"""Texture-quality metrics of the paper's section 4: PSNR, SSIM, Crete blur, ST-LPIPS; and
whether a filled image reads as its material: the chi-square distance of local binary
pattern histograms.

Images are float arrays in 0..1, (H, W, 3) or (H, W). Every metric takes an optional mask
(True = compare this pixel). Lower blur is sharper. ST-LPIPS needs torch and the
stlpips-pytorch weights; without them it is reported as "unavailable".
"""

from __future__ import annotations

import numpy as np

UNAVAILABLE = "unavailable"
#: skimage's default SSIM window.
SSIM_WINDOW = 7


def _as_float(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    return image.astype(np.float64) / 255.0 if image.dtype == np.uint8 else image.astype(np.float64)


def _grey(image: np.ndarray) -> np.ndarray:
    image = _as_float(image)
    return image if image.ndim == 2 else image[..., :3] @ np.array([0.2125, 0.7154, 0.0721])


#: Local binary patterns are compared at these radii (pixels of the image at LBP_PIXELS_PER_METRE).
LBP_RADII = (1, 3, 8)
LBP_PIXELS_PER_METRE = 125.0


def lbp_chi_square(image: np.ndarray, truth: np.ndarray, mask: np.ndarray,
                   pixels_per_metre: float) -> float:
    """How unlike its material an image reads: the chi-square distance (0 alike, 1 disjoint)
    between the uniform local-binary-pattern histograms (8 neighbours) of the image and of the
    truth over the mask, averaged over LBP_RADII, both at LBP_PIXELS_PER_METRE. Pixel
    positions do not matter, only the local structure: a floor tiled from a crop of itself
    scores near 0, a smear or a flat colour near 0.6-0.8."""
    return lbp_histogram_distance(lbp_histograms(image, mask, pixels_per_metre),
                                  lbp_histograms(truth, mask, pixels_per_metre))


def lbp_histograms(image: np.ndarray, mask: np.ndarray, pixels_per_metre: float
                   ) -> np.ndarray:
    """(len(LBP_RADII), 10) counts of the uniform LBP codes of the masked pixels, at
    LBP_PIXELS_PER_METRE. Counts of several images add up, so that regions of several planes
    can be compared as one (`lbp_histogram_distance`)."""
    import cv2
    from skimage.feature import local_binary_pattern

    scale = LBP_PIXELS_PER_METRE / pixels_per_metre
    size = (max(1, round(image.shape[1] * scale)), max(1, round(image.shape[0] * scale)))
    kept = cv2.resize(np.asarray(mask, np.uint8), size, interpolation=cv2.INTER_NEAREST) > 0
    grey = cv2.resize(_grey(image).astype(np.float32), size, interpolation=cv2.INTER_AREA)
    quantised = np.rint(grey * 255).astype(np.uint8)
    return np.array([np.bincount(local_binary_pattern(quantised, 8, radius, "uniform")[kept]
                                 .astype(int), minlength=10)[:10] for radius in LBP_RADII],
                    float)


def lbp_histogram_distance(first: np.ndarray, second: np.ndarray) -> float:
    """The chi-square distance of two `lbp_histograms` (each normalised per radius), averaged
    over the radii."""
    distances = []
    for one, other in zip(first, second):
        one, other = one / max(one.sum(), 1.0), other / max(other.sum(), 1.0)
        total = one + other
        distances.append(0.5 * float(np.sum(np.where(total > 0, (one - other) ** 2
                                                     / np.maximum(total, 1e-12), 0.0))))
    return float(np.mean(distances))


def psnr(prediction: np.ndarray, truth: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Peak signal-to-noise ratio in dB over the masked pixels (inf when identical)."""
    prediction, truth = _as_float(prediction), _as_float(truth)
    error = prediction - truth if mask is None else (prediction - truth)[np.asarray(mask, bool)]
    mse = float(np.mean(error ** 2)) if error.size else float("nan")
    return float("inf") if mse == 0 else float(10 * np.log10(1.0 / mse))


def ssim(prediction: np.ndarray, truth: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Structural similarity (skimage, 7x7 windows), averaged over the masked pixels.

    Like skimage, the 3-pixel border where a window does not fit is left out.
    """
    from skimage.metrics import structural_similarity

    prediction, truth = _as_float(prediction), _as_float(truth)
    channel_axis = None if prediction.ndim == 2 else 2
    value, per_pixel = structural_similarity(truth, prediction, data_range=1.0,
                                             channel_axis=channel_axis, full=True)
    if mask is None:
        return float(value)
    if per_pixel.ndim == 3:
        per_pixel = per_pixel.mean(axis=2)
    pad = (SSIM_WINDOW - 1) // 2
    inner = np.zeros(per_pixel.shape, bool)
    inner[pad:-pad, pad:-pad] = True
    selected = per_pixel[np.asarray(mask, bool) & inner]
    return float(selected.mean()) if selected.size else float("nan")


def blur(image: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Crete et al.'s blur (crete_blur) of the grey image, 0 sharp .. 1 blurry.

    With a mask, the metric runs on the mask's bounding box with the other pixels set to the
    masked mean, so that they add no edges of their own.
    """
    grey = _grey(image)
    if mask is not None:
        mask = np.asarray(mask, bool)
        if not mask.any():
            return float("nan")
        rows, columns = np.nonzero(mask)
        window = (slice(rows.min(), rows.max() + 1), slice(columns.min(), columns.max() + 1))
        grey, mask = grey[window].copy(), mask[window]
        grey[~mask] = grey[mask].mean()
    return crete_blur(grey)


#: Crete et al.'s re-blurring filter: a box this many pixels long, along each axis in turn.
CRETE_FILTER_PX = 11


def crete_blur(grey: np.ndarray) -> float:
    """Crete et al.'s no-reference blur (0 sharp .. 1 blurry) of a grey image (0..1 floats
    or 8-bit), as skimage.measure.blur_effect defines it: per axis, how much of the image's
    gradient a box blur along that axis removes, the worse axis counting. Computed with
    OpenCV in float32 (agreeing with skimage within 1e-6), five times faster."""
    import cv2

    image = np.asarray(grey, np.float32)
    if grey.dtype == np.uint8:
        image = image * np.float32(1.0 / 255.0)
    inner = (slice(2, image.shape[0] - 1), slice(2, image.shape[1] - 1))
    scores = []
    for along_rows in (True, False):
        box = (1, CRETE_FILTER_PX) if along_rows else (CRETE_FILTER_PX, 1)
        dx, dy = (0, 1) if along_rows else (1, 0)
        reblurred = cv2.blur(image, box, borderType=cv2.BORDER_REFLECT)
        sharp = np.abs(cv2.Sobel(image, cv2.CV_32F, dx, dy, ksize=3,
                                 borderType=cv2.BORDER_REFLECT)[inner])
        soft = np.abs(cv2.Sobel(reblurred, cv2.CV_32F, dx, dy, ksize=3,
                                borderType=cv2.BORDER_REFLECT)[inner])
        total = float(sharp.sum(dtype=np.float64))
        kept = float(np.maximum(sharp - soft, 0.0).sum(dtype=np.float64))
        scores.append(abs(total - kept) / total if total > 0 else 1.0)
    return max(scores)


def st_lpips(prediction: np.ndarray, truth: np.ndarray, mask: np.ndarray | None = None):
    """Shift-tolerant LPIPS (AlexNet), or "unavailable" when torch/stlpips are not installed."""
    try:
        import torch
        from stlpips_pytorch import stlpips
    except ImportError:
        return UNAVAILABLE
    model = _stlpips_model(stlpips)

    def tensor(image):
        image = _as_float(image)[..., :3]
        if mask is not None:
            image = image * np.asarray(mask, bool)[..., None]
        return torch.from_numpy(image.transpose(2, 0, 1)[None].astype(np.float32) * 2 - 1)

    with torch.no_grad():
        return float(model(tensor(prediction), tensor(truth)).item())


_MODEL = {}


def _stlpips_model(stlpips):
    if "alex" not in _MODEL:
        _MODEL["alex"] = stlpips.LPIPS(net="alex", variant="shift_tolerant", verbose=False).eval()
    return _MODEL["alex"]


def image_metrics(prediction: np.ndarray, truth: np.ndarray,
                  mask: np.ndarray | None = None) -> dict:
    """All four metrics of a predicted image against its ground truth."""
    return {"psnr": psnr(prediction, truth, mask), "ssim": ssim(prediction, truth, mask),
            "blur": blur(prediction, mask), "st_lpips": st_lpips(prediction, truth, mask)}
