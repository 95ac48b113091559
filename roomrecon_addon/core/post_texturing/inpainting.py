"""ImageMode inpainting: fill a plane image's untextured pixels.

The default, exemplar, fills a hole as structure plus texture (exemplar.py): the plane's
smooth shade interpolated from the hole's border, plus its fine detail copied from
photographed pixels along the translations its material repeats under, so tiles, planks and
bricks continue across the hole.
OpenCV's Telea (fast marching) and Navier-Stokes methods are built in too. A learned model runs
through onnxruntime when the user supplies a LaMa-style ONNX file: inputs `image`
(1, 3, H, W) float32 in 0..1 and `mask` (1, 1, H, W) float32, 1 = fill; output (1, 3, H, W).
The masked pixels are zeroed before the model sees them, as LaMa does. Models with free H
and W get the image padded to a multiple of 8 (what LaMa exports need); models with a fixed
input size get it resized to that size and back. The paper uses ZIT; any model with this
interface can stand in. Pixels outside the mask are always kept exactly.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import MissingDependencyError, RoomReconError
from ..pipeline.lazy_import import lazy_module
from ..plane_frames import PIXELS_PER_METRE

cv2 = lazy_module("cv2", "opencv-python-headless")

INPAINT_METHODS = ("exemplar", "telea", "ns", "onnx")
#: LaMa exports downsample by 8, so free input sizes are padded to a multiple of this.
_MODEL_MULTIPLE = 8
#: Holes larger than this many pixels are inpainted coarse to fine.
_COARSE_PIXELS = 250_000
#: Width of the band along the known pixels that the fine pass inpaints again (pixels).
_BAND_PX = 12


def untextured_mask(image: np.ndarray) -> np.ndarray:
    """The pixels of an RGBA plane image that no view textured (alpha below one half)."""
    if image.ndim != 3 or image.shape[2] != 4:
        raise RoomReconError(f"an RGBA image is needed to find untextured pixels, got shape "
                             f"{image.shape}")
    return image[..., 3] < 0.5


def inpaint(image: np.ndarray, mask: np.ndarray | None = None, method: str = "telea",
            model_path: str | Path | None = None, radius: float = 3.0,
            pixels_per_metre: float = PIXELS_PER_METRE) -> np.ndarray:
    """Fill the masked pixels of an RGB or RGBA image (0..1), keeping every other pixel.

    Without a mask, an RGBA image's untextured pixels (alpha < 0.5) are filled. The result
    has the input's channels; its alpha is 1 on the filled pixels.
    """
    return inpaint_with_details(image, mask, method, model_path, radius, pixels_per_metre)[0]


def inpaint_with_details(image: np.ndarray, mask: np.ndarray | None = None,
                         method: str = "telea", model_path: str | Path | None = None,
                         radius: float = 3.0, pixels_per_metre: float = PIXELS_PER_METRE
                         ) -> tuple[np.ndarray, dict]:
    """inpaint, and what it did: the exemplar method's pattern (its lattice's SampleMode
    parameters when the material repeats) and pixel counts; the pixel count otherwise."""
    image = np.asarray(image, np.float32)
    if image.ndim != 3 or image.shape[2] not in (3, 4):
        raise RoomReconError(f"inpainting needs an (H, W, 3) or (H, W, 4) image, got "
                             f"{image.shape}")
    fill = untextured_mask(image) if mask is None else np.asarray(mask, bool)
    if fill.shape != image.shape[:2]:
        raise RoomReconError(f"the mask is {fill.shape[::-1]} pixels but the image is "
                             f"{image.shape[1::-1]}")
    colour, details = inpainted_colour(image, fill, method, model_path, radius,
                                       pixels_per_metre)
    return _with_alpha(image, colour, fill), details


def inpainted_colour(image: np.ndarray, fill: np.ndarray, method: str = "telea",
                     model_path: str | Path | None = None, radius: float = 3.0,
                     pixels_per_metre: float = PIXELS_PER_METRE) -> tuple[np.ndarray, dict]:
    """The (H, W, 3) colour of an RGB(A) image (0..1) with its `fill` pixels inpainted and
    every other pixel exactly as it was, and what was done (see inpaint_with_details); for
    callers that make the alpha themselves (inpainted_alpha)."""
    _check_method(method)
    if fill.all():
        raise RoomReconError("the whole image is masked: there is nothing to inpaint from")
    rgb = cv2.cvtColor(image, cv2.COLOR_RGBA2RGB) if image.shape[2] == 4 else image
    details = {"filled_px": int(fill.sum())}
    if not details["filled_px"]:
        return rgb.copy(), details
    if method == "exemplar":
        from .exemplar import fill_plane

        return fill_plane(rgb, fill, pixels_per_metre)  # exact outside `fill`
    if method == "onnx":
        filled = _model_inpaint(rgb, fill, model_path)
    else:
        filled = _opencv_inpaint(rgb, fill, method, radius)
    return _kept_where_known(rgb, filled, fill), details


def inpainted_alpha(image: np.ndarray, fill: np.ndarray) -> np.ndarray:
    """An RGBA image's alpha after inpainting its `fill` pixels: made opaque there."""
    return cv2.max(np.ascontiguousarray(image[..., 3]), fill.astype(np.float32))


def _check_method(method: str) -> None:
    if method not in INPAINT_METHODS:
        raise RoomReconError(f"unknown inpainting method {method!r}; known: {INPAINT_METHODS}")


def _kept_where_known(rgb: np.ndarray, filled: np.ndarray, fill: np.ndarray) -> np.ndarray:
    """`rgb` with its `fill` pixels taken from `filled`, every other pixel exactly as it was
    (OpenCV: a masked numpy copy of a floor took 0.1 s)."""
    colour = np.array(rgb, np.float32, copy=True)
    cv2.copyTo(np.ascontiguousarray(filled, np.float32), fill.astype(np.uint8), colour)
    return colour


def _with_alpha(image: np.ndarray, colour: np.ndarray, fill: np.ndarray) -> np.ndarray:
    """The filled colour with the image's alpha, made opaque on the `fill` pixels (or the
    colour alone for an RGB image)."""
    colour = np.ascontiguousarray(colour, np.float32)
    if image.shape[2] == 3:
        return colour
    alpha = inpainted_alpha(image, fill)
    rgba = np.empty(image.shape, np.float32)
    cv2.mixChannels([colour, alpha], [rgba], [0, 0, 1, 1, 2, 2, 3, 3])
    return rgba


def _opencv_inpaint(rgb: np.ndarray, fill: np.ndarray, method: str, radius: float
                    ) -> np.ndarray:
    """Telea or Navier-Stokes. A large hole (a floor no photo saw) is filled coarse to fine:
    inpainted on a smaller copy, scaled up, and only the band along the known pixels is
    inpainted again at full resolution, so the cost stays bounded."""
    scale = np.sqrt(_COARSE_PIXELS / max(1, int(fill.sum())))
    if scale >= 0.5:
        return _opencv_levels(rgb, fill, method, radius)
    height, width = fill.shape
    size = (max(1, round(width * scale)), max(1, round(height * scale)))
    known = (~fill).astype(np.float32)
    share = cv2.resize(known, size, interpolation=cv2.INTER_AREA)
    summed = cv2.resize(rgb * known[..., None], size, interpolation=cv2.INTER_AREA)
    small_fill = share < 0.999
    small = np.where(small_fill[..., None], 0.0, summed / np.maximum(share, 1e-6)[..., None])
    small = _opencv_levels(small.astype(np.float32), small_fill, method, radius)
    coarse = cv2.resize(small, (width, height), interpolation=cv2.INTER_LINEAR)
    composed = np.where(fill[..., None], coarse, rgb)
    distance = cv2.distanceTransform(fill.astype(np.uint8), cv2.DIST_L2, 3)
    band = fill & (distance <= _BAND_PX)
    return _opencv_levels(composed, band, method, radius)


def _opencv_levels(rgb: np.ndarray, fill: np.ndarray, method: str, radius: float
                   ) -> np.ndarray:
    """One OpenCV pass, channel by channel in 16 bits (OpenCV takes 16-bit images one
    channel at a time, and its float32 Telea path returns garbage on smooth gradients)."""
    flag = cv2.INPAINT_TELEA if method == "telea" else cv2.INPAINT_NS
    mask = fill.astype(np.uint8)
    levels = np.round(np.clip(rgb, 0.0, 1.0) * 65535).astype(np.uint16)
    channels = [cv2.inpaint(np.ascontiguousarray(levels[..., c]), mask, float(radius), flag)
                for c in range(3)]
    return np.dstack(channels).astype(np.float32) / 65535


def _model_inpaint(rgb: np.ndarray, fill: np.ndarray, model_path: str | Path | None
                   ) -> np.ndarray:
    """Run a LaMa-style ONNX model on the image and mask; (H, W, 3) in 0..1."""
    session, path = _model_session(model_path)
    image_input, mask_input = _model_inputs(session, path)
    fixed = _fixed_size(image_input)
    height, width = fill.shape
    image, mask = rgb * ~fill[..., None], fill.astype(np.float32)[..., None]
    if fixed is not None:
        image, mask = _resized(image, fixed), np.round(_resized(mask, fixed))
    else:
        padding = ((0, -height % _MODEL_MULTIPLE), (0, -width % _MODEL_MULTIPLE), (0, 0))
        image, mask = np.pad(image, padding, "symmetric"), np.pad(mask, padding, "symmetric")
    feed = {image_input.name: _nchw(image), mask_input.name: _nchw(mask)}
    try:
        output = session.run(None, feed)[0]
    except Exception as error:  # onnxruntime raises its own, unexported error types
        raise RoomReconError(f"{path}: the inpainting model failed to run ({error})") from None
    output = _model_output(output, image.shape[:2], path)
    if fixed is not None:
        return np.clip(_resized(output, (height, width)), 0.0, 1.0)
    return output[:height, :width]


def _model_session(model_path: str | Path | None):
    """An onnxruntime session of the model file, with errors that name the file."""
    if not model_path:
        raise RoomReconError("ONNX inpainting needs a model file: set its path in the "
                             "RoomRecon add-on preferences (batch mode: "
                             "post.onnx_model_path in settings.json)")
    path = Path(model_path)
    if not path.is_file():
        raise RoomReconError(f"{path}: the ONNX inpainting model file does not exist")
    runtime = _import("onnxruntime", "ONNX inpainting", "onnxruntime")
    try:
        session = runtime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    except Exception as error:  # invalid protobuf, unsupported operators, ...
        raise RoomReconError(f"{path}: not a loadable ONNX model ({error})") from None
    return session, path


def _model_inputs(session, path: Path):
    """The model's image and mask inputs, by name, else by channel count."""
    inputs = session.get_inputs()
    expected = ("LaMa-style inputs: image (1, 3, H, W) and mask (1, 1, H, W) float32")
    found = ", ".join(f"{i.name} {i.shape} {i.type}" for i in inputs)
    if len(inputs) != 2 or any(len(i.shape) != 4 or i.type != "tensor(float)" for i in inputs):
        raise RoomReconError(f"{path}: the model must take {expected}; it takes {found}")
    by_name = {i.name.lower(): i for i in inputs}
    if {"image", "mask"} <= set(by_name):
        return by_name["image"], by_name["mask"]
    by_channels = {i.shape[1]: i for i in inputs}
    if {3, 1} <= set(by_channels):
        return by_channels[3], by_channels[1]
    raise RoomReconError(f"{path}: the model must take {expected}; it takes {found}")


def _fixed_size(model_input) -> tuple[int, int] | None:
    """(height, width) when the model fixes its input size, else None."""
    height, width = model_input.shape[2:]
    if isinstance(height, int) and isinstance(width, int) and height > 0 and width > 0:
        return height, width
    return None


def _model_output(output: np.ndarray, size: tuple[int, int], path: Path) -> np.ndarray:
    """The model's (1, 3, H, W) output as an (H, W, 3) image in 0..1."""
    output = np.asarray(output, np.float32)
    if output.shape != (1, 3, *size):
        raise RoomReconError(f"{path}: the model returned shape {output.shape}, expected "
                             f"(1, 3, {size[0]}, {size[1]})")
    image = output[0].transpose(1, 2, 0)
    if image.max() > 1.5:  # some LaMa exports return 0..255
        image = image / 255.0
    return np.clip(image, 0.0, 1.0)


def _nchw(image: np.ndarray) -> np.ndarray:
    """(H, W, C) to a contiguous float32 (1, C, H, W) batch."""
    return np.ascontiguousarray(image.transpose(2, 0, 1)[None], dtype=np.float32)


def _resized(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """An (H, W, C) image resized to (height, width), bilinearly."""
    resized = cv2.resize(np.ascontiguousarray(image, np.float32), (size[1], size[0]),
                         interpolation=cv2.INTER_LINEAR)
    return resized.reshape(*size, image.shape[2])


def _import(module: str, feature: str, package: str):
    """An optional module, or a MissingDependencyError saying what to install."""
    try:
        return __import__(module)
    except ImportError as error:
        raise MissingDependencyError(f"{feature} needs {module} ({error}); install "
                                     f"{package}") from None
