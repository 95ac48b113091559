"""Depth map files: decode to float32 metres, and write them for exporters."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import ScanFormatError
from .images import read_image


def read_depth(source) -> np.ndarray:
    """Decode a `DepthSource` into a float32 (height, width) array in metres, 0 = no depth."""
    path = Path(source.path)
    if not path.is_file():
        raise ScanFormatError(path, "depth file is missing")
    if source.encoding == "float32_raw":
        raw = np.fromfile(path, dtype="<f4")
        if raw.size != source.width * source.height:
            raise ScanFormatError(path, f"depth holds {raw.size} floats, expected "
                                        f"{source.width}x{source.height}")
        depth = raw.reshape(source.height, source.width) * np.float32(source.scale)
    elif source.encoding in ("uint16_png", "uint16_png_max_invalid"):
        import cv2

        image = read_image(path, cv2.IMREAD_UNCHANGED)
        if image is None or image.ndim != 2:
            raise ScanFormatError(path, "depth is not a single-channel 16-bit PNG")
        depth = image.astype(np.float32) * np.float32(source.scale)
        if source.encoding == "uint16_png_max_invalid":
            # 7-Scenes marks missing depth with 65535 instead of 0.
            depth[image == 65535] = 0.0
    elif source.encoding == "npy":
        try:
            depth = np.load(path, allow_pickle=False).astype(np.float32) * np.float32(source.scale)
        except Exception as exc:  # noqa: BLE001 - np.load's header parsing raises any kind
            raise ScanFormatError(path, f"depth is not a readable .npy array ({exc})") from None
    else:
        raise ScanFormatError(path, f"unknown depth encoding {source.encoding!r}")
    if depth.shape != (source.height, source.width):
        raise ScanFormatError(path, f"depth is {depth.shape[1]}x{depth.shape[0]}, expected "
                                    f"{source.width}x{source.height}")
    depth[~np.isfinite(depth) | (depth < 0)] = 0.0
    return depth


def write_uint16_png(path: Path, depth_m: np.ndarray, scale: float = 0.001) -> None:
    """Write metres as a 16-bit PNG of integer units of `scale` metres (0 = no depth)."""
    import cv2

    units = np.nan_to_num(np.asarray(depth_m, dtype=np.float64) / scale, nan=0.0, posinf=0.0)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), np.clip(np.round(units), 0, 65535).astype(np.uint16)):
        raise OSError(f"{path}: could not write the depth PNG")


def depth_encoding_for(path: Path) -> str:
    """Guess a depth file's encoding from its suffix."""
    suffix = path.suffix.lower()
    if suffix == ".png":
        return "uint16_png"
    if suffix == ".npy":
        return "npy"
    if suffix in (".depth", ".raw", ".bin", ".f32"):
        return "float32_raw"
    raise ScanFormatError(path, f"unsupported depth file type {suffix!r} "
                                "(use 16-bit .png, .npy or raw float32 .depth)")
