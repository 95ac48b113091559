"""Exemplar-based filling of a plane image's holes, as structure plus texture (after
"Simultaneous structure and texture image inpainting", Bertalmio, Vese, Sapiro and Osher,
2003): the image is split into a smooth structure layer (shade and light) and a detail layer
(grout, seams, grain, the mottling of paint). The structure is filled by membrane
interpolation from the holes' borders; the detail is copied from photographed pixels one of a
few dominant translations away, so tiles, planks, bricks and skirting lines continue across the
hole instead of smearing. The result is their sum.

The split matters for PSNR: a copy of raw pixels brings the shade of where it came from, and
on a plain wall that shade is the larger part of the error; the interpolated structure instead
carries the border's shade and light inwards, and the copied detail keeps the material's look.
Telea continues the few pixels right along the hole, so a soft shadow or a bled edge there
runs into the hole; the structure's low-pass looks further out. Beside a clean border Telea's
smooth fill is as near the truth as the structure, and the copied detail, uncorrelated with
what the hole hid, costs a little PSNR (on the simulated rooms, one of the six walls with
furniture: 0.5 dB) for a fill that reads as paint rather than a smear.

The translations come from the image itself. A Plane2Image image is fronto-parallel at a known
scale, so a repeating material repeats under translations of the image: the peaks of the
photographed pixels' autocorrelation. A periodic pattern's peaks form a lattice whose two
shortest vectors are its tile size and angle (`find_lattice`); a material without a period
(paint, gravel, carpet) still has translations that keep its look, and the strongest
autocorrelation peaks away from the origin are used (`repetitions`). The detail of the holes
is filled from their borders inwards, one translation at a time (the most repetitive first),
each copying from photographed or already filled pixels (after "Statistics of patch offsets
for image completion", He and Sun, 2012, without its graph cut); hole pixels that no
translation reaches keep the structure alone. Photographed pixels are never changed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..pipeline.lazy_import import lazy_module

cv2 = lazy_module("cv2", "opencv-python-headless")
ndimage = lazy_module("scipy.ndimage", "scipy")
scipy_fft = lazy_module("scipy.fft", "scipy")
sparse = lazy_module("scipy.sparse", "scipy")
sparse_linalg = lazy_module("scipy.sparse.linalg", "scipy")

#: The autocorrelation is computed on the image reduced to this resolution (pixels per metre).
ANALYSIS_PIXELS_PER_METRE = 125.0
#: What repeats is looked for in the detail finer than this (analysis pixels): grout, seams
#: and edges, not the shade that varies from one tile or plank to the next.
DETAIL_SIGMA_PX = 3.0
#: Translations shorter than this are not repetitions but the texture's own smoothness (m).
MIN_OFFSET_M = 0.05
#: The structure layer is the image low-passed by a Gaussian of this sigma (m): shade and
#: light vary over more than this, grout, grain and paint's fine mottling over less.
#: Measured on the simulated rooms' walls with furniture: 0.02 m lowers their PSNR by up to
#: 1.7 dB (shade left in the copied detail), 0.1 m by up to 0.6 dB on four of the six.
STRUCTURE_SIGMA_M = 0.05
#: Resolution the structure is computed and interpolated at (pixels per metre): 2.5 pixels
#: per STRUCTURE_SIGMA_M, enough for a low-pass, and the membrane's sparse solve stays small.
STRUCTURE_PIXELS_PER_METRE = 50.0
#: A reduced pixel counts as photographed when at least this share of it is.
KNOWN_SHARE = 0.99
#: The longest period looked for (m).
MAX_PERIOD_M = 1.5
#: A lattice's repetition must correlate at least this well to count as a period.
PERIODIC_STRENGTH = 0.35
#: ... and hold over at least this share of the photographed pixels: a door's planks or a
#: picture on a plain wall repeat strongly, but only where they are.
PERIODIC_SUPPORT = 0.5
#: The neighbourhood (m, a Gaussian's sigma) over which a repetition must hold locally.
SUPPORT_SIGMA_M = 0.15
#: A neighbourhood repeats when it correlates at least this well with itself one period on.
SUPPORT_CORRELATION = 0.3


@dataclass(frozen=True)
class Lattice:
    """A periodic pattern's two shortest translations in image pixels, (x right, y down), and
    how well the photographed pixels correlate with themselves under the first (0..1).
    `second` is None for a pattern that repeats in one direction only (planks of random
    length repeat across their rows)."""

    first: np.ndarray
    second: np.ndarray | None
    strength: float

    def sample_settings(self, pixels_per_metre: float) -> dict:
        """The SampleMode parameters of this lattice: a sample's size (m) and its angle
        (degrees, counter-clockwise as the image is shown)."""
        first = self.first / pixels_per_metre
        second = first if self.second is None else self.second / pixels_per_metre
        return {"width_m": round(float(np.linalg.norm(first)), 4),
                "height_m": round(float(np.linalg.norm(second)), 4),
                "angle_deg": round(float(np.degrees(np.arctan2(-first[1], first[0]))), 2),
                "periodic_directions": 1 if self.second is None else 2,
                "strength": round(self.strength, 3)}


def masked_autocorrelation(grey: np.ndarray, known: np.ndarray, max_shift: int
                           ) -> np.ndarray:
    """(2 max_shift + 1)^2 normalised autocorrelation of the known pixels of a grey image:
    entry [max_shift + dy, max_shift + dx] correlates each known pixel with the known pixel
    (dx, dy) away, over the pairs both known (Pearson, 0 where too few pairs)."""
    height, width = grey.shape
    shape = (scipy_fft.next_fast_len(height + max_shift, real=True),
             scipy_fft.next_fast_len(width + max_shift, real=True))
    weight = known.astype(np.float64)
    mean = (grey * weight).sum() / max(weight.sum(), 1.0)
    values = (grey - mean) * weight
    spectrum = {name: scipy_fft.rfft2(array, shape, workers=-1) for name, array in
                (("v", values), ("w", weight), ("q", values ** 2))}

    def correlate(first: str, second: str) -> np.ndarray:
        full = scipy_fft.irfft2(np.conj(spectrum[first]) * spectrum[second], shape, workers=-1)
        return np.fft.fftshift(full)[shape[0] // 2 - max_shift:shape[0] // 2 + max_shift + 1,
                                     shape[1] // 2 - max_shift:shape[1] // 2 + max_shift + 1]

    products, pairs = correlate("v", "v"), correlate("w", "w")
    energy_first, energy_second = correlate("q", "w"), correlate("w", "q")
    norm = np.sqrt(np.maximum(energy_first * energy_second, 1e-12))
    enough = pairs > 0.1 * weight.sum()
    return np.where(enough, products / norm, 0.0)


def find_lattice(grey: np.ndarray, known: np.ndarray, pixels_per_metre: float
                 ) -> Lattice | None:
    """The lattice of a periodic pattern in the known pixels, or None when nothing repeats
    well enough (PERIODIC_STRENGTH)."""
    return repetitions(grey, known, pixels_per_metre)[0]


def repetitions(grey: np.ndarray, known: np.ndarray, pixels_per_metre: float,
                max_period_m: float = MAX_PERIOD_M, count: int = 16
                ) -> tuple[Lattice | None, list[np.ndarray]]:
    """From one autocorrelation of the known pixels: the lattice of their periodic pattern
    (None when nothing repeats well enough, PERIODIC_STRENGTH, or over too little of them,
    PERIODIC_SUPPORT), and the translations to copy along: the `count` strongest (both
    signs) under which they look most like themselves, or those of a lattice that holds
    only in part."""
    scale = min(1.0, ANALYSIS_PIXELS_PER_METRE / pixels_per_metre)
    small, small_known = _reduced(grey, known, scale)
    max_shift = int(min(2.2 * max_period_m * pixels_per_metre * scale,
                        0.45 * max(small.shape)))
    correlation = masked_autocorrelation(small, small_known, max_shift)
    peaks = _peaks(correlation, max_shift, MIN_OFFSET_M * pixels_per_metre * scale)
    offsets = [offset / scale * sign for _, offset in peaks[:count // 2] for sign in (1, -1)]
    lattice = _lattice(correlation, peaks, max_shift, max_period_m * pixels_per_metre * scale,
                       scale)
    if lattice is not None and repeating_share(small, small_known, lattice.first * scale,
                                               SUPPORT_SIGMA_M * pixels_per_metre * scale
                                               ) < PERIODIC_SUPPORT:
        # Something on the plane repeats (a door's planks), not the plane's material: no
        # tile for SampleMode, but its short translations still carry detail into holes.
        offsets, lattice = lattice_offsets(lattice), None
    return lattice, offsets


def repeating_share(detail: np.ndarray, known: np.ndarray, offset: np.ndarray, sigma: float
                    ) -> float:
    """The share of the known pixels whose neighbourhood (a Gaussian of `sigma` pixels)
    correlates with itself `offset` (x, y) away at least SUPPORT_CORRELATION: where a
    repetition actually holds, so that a door's planks do not make a paint wall periodic."""
    step = tuple(int(round(value)) for value in offset)
    height, width = detail.shape
    shifted, shifted_known = _shifted(detail, step), _shifted(known, step)
    both = (known & shifted_known).astype(np.float32)
    if not both.any():
        return 0.0
    # The neighbourhoods are wide: their sums are taken on a grid `step` times coarser.
    step = max(1, int(sigma / 3))
    coarse = (max(1, width // step), max(1, height // step))

    def local(values: np.ndarray) -> np.ndarray:
        summed = cv2.resize((values * both).astype(np.float32), coarse,
                            interpolation=cv2.INTER_AREA)
        return cv2.GaussianBlur(summed, (0, 0), sigma / step)

    products = local(detail * shifted)
    energy = np.sqrt(np.maximum(local(detail ** 2) * local(shifted ** 2), 1e-18))
    repeats = products / energy >= SUPPORT_CORRELATION
    weight = cv2.resize(both, coarse, interpolation=cv2.INTER_AREA)
    return float((repeats * weight).sum() / max(float(weight.sum()), 1e-12))


def _lattice(correlation: np.ndarray, peaks: list, max_shift: int, max_period: float,
             scale: float) -> Lattice | None:
    """The two shortest independent strong peaks (within 75 % of the strongest) as a lattice
    in full-resolution pixels."""
    if not peaks or peaks[0][0] < PERIODIC_STRENGTH:
        return None
    strong = [(value, offset) for value, offset in peaks if value >= 0.75 * peaks[0][0]
              and np.linalg.norm(offset) <= max_period * 1.05]
    if not strong:
        return None
    strong.sort(key=lambda peak: np.linalg.norm(peak[1]))
    strength, first = strong[0]
    first = _canonical(_refined(correlation, first, max_shift))
    second = next((_canonical(_refined(correlation, offset, max_shift))
                   for _, offset in strong if _independent(first, offset)), None)
    if second is not None and _tilt(second) < _tilt(first):
        first, second = second, first  # the side nearer the image's rows comes first
    to_full = 1.0 / scale
    return Lattice(first * to_full, None if second is None else second * to_full,
                   float(strength))


def _tilt(offset: np.ndarray) -> float:
    """Degrees between an offset and the image's rows (0-90)."""
    return float(np.degrees(np.arctan2(abs(offset[1]), abs(offset[0]))))


def lattice_offsets(lattice: Lattice) -> list[np.ndarray]:
    """The lattice's translations a hole is filled along: its vectors both ways, then their
    sums and differences (corners of the cell)."""
    vectors = [lattice.first] + ([] if lattice.second is None else [lattice.second])
    offsets = [sign * vector for vector in vectors for sign in (1, -1)]
    if lattice.second is not None:
        offsets += [sign * (lattice.first + other) for other in (lattice.second,
                                                                 -lattice.second)
                    for sign in (1, -1)]
    return offsets


def exemplar_fill(image: np.ndarray, fill: np.ndarray, offsets: list[np.ndarray]
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The image with the `fill` pixels copied, each from a pixel one of the `offsets` (in
    order of preference, pixels (x, y)) away that is photographed or filled already, and
    which fill pixels no offset could reach. Each offset in turn floods what it can reach
    (copies of copies), then the next; rounds repeat while any pixel is filled. Every other
    pixel is kept exactly."""
    height, width = fill.shape
    result = np.array(image, copy=True).reshape(height * width, -1)
    done = ~fill.ravel()
    steps = [tuple(int(v) for v in np.rint(offset)) for offset in offsets]
    steps = [step for step in dict.fromkeys(steps) if step != (0, 0)]
    changed = True
    while changed and not done.all():
        changed = False
        for step in steps:
            ready = _shifted(done.reshape(height, width), step) & ~done.reshape(height, width)
            changed |= _flood(result, done, np.flatnonzero(ready), step, width, height)
    return result.reshape(image.shape), ~done.reshape(height, width)


def _shifted(values: np.ndarray, step: tuple[int, int]) -> np.ndarray:
    """Per pixel, the value `step` (dx, dy) pixels away, or zero (False) beyond the image."""
    dx, dy = step
    height, width = values.shape
    result = np.zeros_like(values)
    if abs(dx) < width and abs(dy) < height:
        result[max(0, -dy):height - max(0, dy), max(0, -dx):width - max(0, dx)] = \
            values[max(0, dy):height + min(0, dy), max(0, dx):width + min(0, dx)]
    return result


def _flood(result: np.ndarray, done: np.ndarray, candidates: np.ndarray,
           step: tuple[int, int], width: int, height: int) -> bool:
    """Copy along one offset into every candidate whose source is done, then into the pixels
    that those copies make reachable, until none is (flat pixel indices); whether any was."""
    dx, dy = step
    any_filled = False
    while len(candidates):
        rows, columns = np.divmod(candidates, width)
        inside = (rows + dy >= 0) & (rows + dy < height) & (columns + dx >= 0) \
            & (columns + dx < width)
        targets = candidates[inside]
        sources = targets + dy * width + dx
        ready = done[sources]
        targets, sources = targets[ready], sources[ready]
        if not len(targets):
            break
        result[targets] = result[sources]
        done[targets] = True
        any_filled = True
        following = targets - (dy * width + dx)  # pixels whose source was just filled
        rows, columns = np.divmod(targets, width)
        inside = (rows - dy >= 0) & (rows - dy < height) & (columns - dx >= 0) \
            & (columns - dx < width)
        following = following[inside]
        candidates = following[~done[following]]
    return any_filled


def _reduced(grey: np.ndarray, known: np.ndarray, scale: float
             ) -> tuple[np.ndarray, np.ndarray]:
    """The grey image and its known mask at `scale` (area-averaged; a reduced pixel is known
    when almost all of it was)."""
    size = (max(1, round(grey.shape[1] * scale)), max(1, round(grey.shape[0] * scale)))
    weight = cv2.resize(known.astype(np.float32), size, interpolation=cv2.INTER_AREA)
    small = cv2.resize((grey * known).astype(np.float32), size, interpolation=cv2.INTER_AREA)
    small = np.where(weight > 0, small / np.maximum(weight, 1e-6), 0.0)
    blurred = cv2.GaussianBlur(small * (weight > 0), (0, 0), DETAIL_SIGMA_PX)
    coverage = cv2.GaussianBlur((weight > 0).astype(np.float32), (0, 0), DETAIL_SIGMA_PX)
    detail = small - blurred / np.maximum(coverage, 1e-6)
    small_known = weight > KNOWN_SHARE
    return np.where(small_known, detail, 0.0).astype(np.float64), small_known


def _peaks(correlation: np.ndarray, max_shift: int, min_offset: float
           ) -> list[tuple[float, np.ndarray]]:
    """Local maxima of the autocorrelation at least `min_offset` from the origin, in one
    half-plane (a peak at d has its twin at -d), strongest first: (value, (dx, dy))."""
    local = ndimage.maximum_filter(correlation, size=5, mode="constant", cval=-np.inf)
    rows, columns = np.nonzero((correlation == local) & (correlation > 0.05))
    offsets = np.stack([columns - max_shift, rows - max_shift], axis=-1).astype(float)
    keep = (np.linalg.norm(offsets, axis=1) >= min_offset) & (
        (offsets[:, 1] > 0) | ((offsets[:, 1] == 0) & (offsets[:, 0] > 0)))
    found = sorted(zip(correlation[rows[keep], columns[keep]], offsets[keep]),
                   key=lambda peak: -peak[0])
    return [(float(value), offset) for value, offset in found]


def _refined(correlation: np.ndarray, offset: np.ndarray, max_shift: int) -> np.ndarray:
    """A peak's offset to a fraction of a pixel: a parabola through it and its neighbours
    along each axis, then the peaks at its multiples fitted as one line through the origin."""
    estimates, multiples = [], []
    current = np.asarray(offset, float)
    for multiple in range(1, 8):
        guess = np.rint(current * multiple).astype(int)
        column, row = guess[0] + max_shift, guess[1] + max_shift
        if not (1 <= row < correlation.shape[0] - 1 and 1 <= column < correlation.shape[1] - 1):
            break
        window = correlation[row - 1:row + 2, column - 1:column + 2]
        best_row, best_column = np.unravel_index(np.argmax(window), window.shape)
        row, column = row + best_row - 1, column + best_column - 1
        if not (1 <= row < correlation.shape[0] - 1 and 1 <= column < correlation.shape[1] - 1):
            break
        estimates.append(np.array([column + _vertex(correlation[row, column - 1:column + 2]),
                                   row + _vertex(correlation[row - 1:row + 2, column])])
                         - max_shift)
        multiples.append(multiple)
        weights = np.array(multiples, float)
        current = (np.array(estimates) * weights[:, None]).sum(axis=0) / (weights ** 2).sum()
    return current


def _vertex(values: np.ndarray) -> float:
    """Where a parabola through three equally spaced values peaks, from the middle one."""
    curvature = values[0] - 2 * values[1] + values[2]
    return float(np.clip(0.5 * (values[0] - values[2]) / curvature, -0.5, 0.5)) \
        if curvature < 0 else 0.0


def _canonical(offset: np.ndarray) -> np.ndarray:
    """The offset or its opposite, whichever points right (or down when vertical)."""
    return -offset if offset[0] < 0 or (offset[0] == 0 and offset[1] < 0) else offset


def _independent(first: np.ndarray, second: np.ndarray, min_sine: float = 0.34) -> bool:
    """Whether two offsets are at least 20 degrees from parallel."""
    cross = abs(first[0] * second[1] - first[1] * second[0])
    return cross > min_sine * np.linalg.norm(first) * np.linalg.norm(second)


def fill_plane(rgb: np.ndarray, fill: np.ndarray, pixels_per_metre: float
               ) -> tuple[np.ndarray, dict]:
    """A plane image's `fill` pixels filled from its photographed ones: the structure layer
    interpolated from the holes' borders, plus the detail layer copied along the material's
    lattice when it repeats, else along its dominant offsets (pixels no offset reaches keep
    the structure alone: smooth_px). Returns the RGB image and what was done (the lattice's
    SampleMode parameters, pixel counts) for the report."""
    grey = rgb[..., :3] @ np.array([0.2125, 0.7154, 0.0721], np.float32)
    lattice, offsets = repetitions(grey, ~fill, pixels_per_metre)
    if lattice is not None:
        offsets = lattice_offsets(lattice)
        details = {"pattern": "periodic", **lattice.sample_settings(pixels_per_metre)}
    else:
        details = {"pattern": "aperiodic", "offsets": len(offsets)}
    rgb = np.ascontiguousarray(rgb[..., :3], np.float32)
    structure = structure_layer(rgb, fill, pixels_per_metre)
    detail = np.zeros_like(rgb)
    cv2.subtract(rgb, structure, dst=detail, mask=(~fill).astype(np.uint8))
    copied, unreached = exemplar_fill(detail, fill, offsets)
    filled = np.clip(cv2.add(structure, copied, dst=structure), 0.0, 1.0, out=structure)
    cv2.copyTo(rgb, (~fill).astype(np.uint8), filled)  # exactly, not structure + detail
    details.update(filled_px=int(fill.sum() - unreached.sum()), smooth_px=int(unreached.sum()))
    return filled, details


def structure_layer(rgb: np.ndarray, fill: np.ndarray, pixels_per_metre: float
                    ) -> np.ndarray:
    """The image's smooth structure, (H, W, 3) float32: its photographed pixels low-passed
    (a Gaussian of STRUCTURE_SIGMA_M, normalised over them), and in the holes the membrane
    interpolation of that low-pass from their borders, which carries the border's shade
    inwards without the photographed noise that Telea on raw pixels smears along."""
    height, width = fill.shape
    scale = min(1.0, STRUCTURE_PIXELS_PER_METRE / pixels_per_metre)
    size = (max(1, round(width * scale)), max(1, round(height * scale)))
    known_full = (~fill).astype(np.uint8)
    share = cv2.resize(known_full.astype(np.float32), size, interpolation=cv2.INTER_AREA)
    summed = cv2.resize(cv2.copyTo(rgb, known_full), size,
                        interpolation=cv2.INTER_AREA).reshape(size[1], size[0], 3)
    known = share > KNOWN_SHARE
    if not known.any():  # photographed pixels too scattered: their mean colour
        mean = summed.reshape(-1, 3).sum(axis=0) / max(float(share.sum()), 1e-6)
        return np.broadcast_to(mean.astype(np.float32), (height, width, 3)).copy()
    weight = known.astype(np.float32)
    sigma = STRUCTURE_SIGMA_M * pixels_per_metre * scale
    low = cv2.GaussianBlur(summed / np.maximum(share, 1e-6)[..., None] * weight[..., None],
                           (0, 0), sigma)
    low /= np.maximum(cv2.GaussianBlur(weight, (0, 0), sigma), 1e-6)[..., None]
    low = membrane_fill(low, ~known)
    return cv2.resize(low, (width, height),
                      interpolation=cv2.INTER_LINEAR).reshape(height, width, 3)


def membrane_fill(values: np.ndarray, unknown: np.ndarray) -> np.ndarray:
    """(H, W, C) values with the `unknown` pixels replaced by the harmonic interpolation of the
    known ones: the discrete Laplace equation over the unknown pixels, the known pixels as
    its boundary values, and nothing flowing across the image's edges. Every unknown region
    must touch a known pixel."""
    if not unknown.any():
        return values
    height, width = unknown.shape
    rows, columns = np.nonzero(unknown)
    index = np.full(unknown.shape, -1, np.int64)
    index[rows, columns] = np.arange(len(rows))
    neighbours = np.zeros(len(rows))
    right_hand = np.zeros((len(rows), values.shape[2]))
    links = []
    for dy, dx in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        inside = np.flatnonzero((rows + dy >= 0) & (rows + dy < height)
                                & (columns + dx >= 0) & (columns + dx < width))
        other = index[rows[inside] + dy, columns[inside] + dx]
        neighbours[inside] += 1
        links.append((inside[other >= 0], other[other >= 0]))
        boundary = inside[other < 0]
        np.add.at(right_hand, boundary, values[rows[boundary] + dy, columns[boundary] + dx])
    first = np.concatenate([pair[0] for pair in links] + [np.arange(len(rows))])
    second = np.concatenate([pair[1] for pair in links] + [np.arange(len(rows))])
    weights = np.concatenate([-np.ones(len(pair[0])) for pair in links] + [neighbours])
    laplacian = sparse.csc_matrix((weights, (first, second)), shape=(len(rows),) * 2)
    result = np.array(values, np.float32, copy=True)
    result[rows, columns] = sparse_linalg.spsolve(laplacian, right_hand).reshape(
        len(rows), -1)
    return result
