"""Seam leveling of texture atlases (Waechter et al. 2014, "Let there be color!", section 4).

Global leveling (after Lempitsky and Ivanov) adds one RGB correction g per (vertex, patch). At
every seam vertex it closes the jump f_a + g_a - f_b - g_b, where f is the patch's colour along
the vertex's incident seam edges (samples weighted towards the vertex), while
lambda * (g_i - g_j)^2 over the edges inside each patch keeps the correction smooth. Each face's
three corner corrections are interpolated over its triangle in the atlas (and carried into the
padding around it).

Local leveling then Poisson-edits a strip along each patch's seams: the border texels move by
half the jump to the other side's colour at the same point of the seam (so both sides meet at
their mean), the strip keeps the patch's own gradients and its inner edge keeps its value.
Borders against untextured faces or the mesh boundary keep their own colour. The edit is solved
as the change of the texture, which is harmonic in the strip: the same system as the guided
Poisson equation.

Only patches on a seam are touched; every step is vectorised per patch. Edges between two
semantic parts of M_combined (a wall and the floor, two walls, a plane and an object) are real
colour edges, not seams: they are left alone.

The seams are found in seam_edges, their patches rasterised in patch_texels; global_leveling
and local_leveling hold the two steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..pipeline.parallel import parallel_map
from ..triangle_mesh import TriangleMesh
from .atlas import TextureAtlas, uv_texels
from .global_leveling import SMOOTHNESS, level_globally
from .local_leveling import LOCAL_SAMPLE_SPACING_PX, STRIP_PX, level_locally
from .patch_texels import patch_texels
from .seam_edges import Seams, edge_samples


@dataclass(frozen=True)
class SeamLevelingReport:
    """How much seam leveling solved: mesh edges and vertices on seams, the (vertex, patch)
    unknowns of the global step (three channels each) and the texels of the local strips."""

    seam_edges: int = 0
    seam_vertices: int = 0
    global_unknowns: int = 0
    local_unknowns: int = 0


def level_seams(mesh: TriangleMesh, atlas: TextureAtlas, global_leveling: bool = True,
                local_leveling: bool = True, strip_px: int = STRIP_PX,
                smoothness: float = SMOOTHNESS, in_place: bool = False
                ) -> tuple[TextureAtlas, SeamLevelingReport]:
    """Global then local seam leveling; a new atlas, whose images are the input's edited in
    place when `in_place` (an atlas is up to 200 MB: the pipeline has no use for the
    unleveled one), else copies (the input is left unchanged)."""
    seams = Seams.of(mesh, atlas)
    texels = patch_texels(atlas, seams)
    images = atlas.images if in_place else [image.copy() for image in atlas.images]
    global_unknowns = local_unknowns = 0
    if global_leveling and len(seams.pairs):
        global_unknowns = level_globally(mesh, seams, texels, images, smoothness)
    if local_leveling and len(seams.pairs):
        local_unknowns = level_locally(seams, texels, images, strip_px)
    parallel_map(lambda patch: _clip_in_place(patch.region(images[patch.atlas])),
                 list(texels.values()))
    report = SeamLevelingReport(len(seams.pairs), _seam_vertex_count(mesh, seams),
                                global_unknowns, local_unknowns)
    leveled = TextureAtlas(images, atlas.face_atlas.copy(), atlas.uvs.copy(), list(atlas.patches),
                           list(atlas.hidden))
    return leveled, report


def _clip_in_place(region: np.ndarray) -> None:
    """Clip the region to 0..1 in place (np.minimum and np.maximum: a third faster than
    np.clip, and they release the GIL, so the patches are clipped side by side)."""
    np.minimum(region, 1.0, out=region)
    np.maximum(region, 0.0, out=region)


def global_seam_leveling(mesh: TriangleMesh, atlas: TextureAtlas,
                         smoothness: float = SMOOTHNESS) -> tuple[TextureAtlas, SeamLevelingReport]:
    """Only the global step: smooth per-(vertex, patch) corrections that close the seams."""
    return level_seams(mesh, atlas, local_leveling=False, smoothness=smoothness)


def local_seam_leveling(mesh: TriangleMesh, atlas: TextureAtlas,
                        strip_px: int = STRIP_PX) -> tuple[TextureAtlas, SeamLevelingReport]:
    """Only the local step: Poisson editing in a strip along every seam."""
    return level_seams(mesh, atlas, global_leveling=False, strip_px=strip_px)


def seam_colour_jump(mesh: TriangleMesh, atlas: TextureAtlas) -> float:
    """Mean absolute colour difference (0..1) between the two sides of all seams, sampled at
    the same points along each seam edge in both patches."""
    seams = Seams.of(mesh, atlas)
    if not len(seams.pairs):
        return 0.0
    edges, t = edge_samples(np.maximum(seams.length_px(seams.pairs[:, 0]),
                                       seams.length_px(seams.pairs[:, 1]))
                            / LOCAL_SAMPLE_SPACING_PX)
    own, other = (seams.colours(atlas.images, seams.pairs[edges, side], t) for side in (0, 1))
    return float(np.abs(own - other).mean())


#: Barycentric points per face at which part_mean_colours samples the atlas.
_MEAN_SAMPLES = np.array([[1 / 3, 1 / 3, 1 / 3], [2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6],
                          [1 / 6, 1 / 6, 2 / 3]])


def part_mean_colours(mesh: TriangleMesh, atlas: TextureAtlas) -> dict[int, np.ndarray]:
    """Per semantic label of the mesh (one part, -1, without labels), the area-weighted mean
    RGB (0..1) of its textured faces in the atlas, from four points per face: what leveling
    must keep (it evens out seams, not the colour of a plane)."""
    from .image_sampling import sample_bilinear

    labels = mesh.labels if mesh.labels is not None else np.full(mesh.face_count, -1)
    textured = np.nonzero(~atlas.untextured)[0]
    colours = np.zeros((len(textured), 3))
    for index, image in enumerate(atlas.images):
        chosen = atlas.face_atlas[textured] == index
        if not chosen.any():
            continue
        uv = np.einsum("sk,fkd->fsd", _MEAN_SAMPLES, atlas.uvs[textured[chosen]])
        colours[chosen] = sample_bilinear(image, *uv_texels(uv, image))[..., :3].mean(axis=1)
    areas = mesh.face_areas()[textured]
    means = {}
    for label in np.unique(labels[textured]):
        part = labels[textured] == label
        means[int(label)] = (colours[part] * areas[part, None]).sum(axis=0) / areas[part].sum()
    return means


def _seam_vertex_count(mesh: TriangleMesh, seams: Seams) -> int:
    """How many mesh vertices lie on a seam."""
    half = seams.pairs[:, 0]
    corners = np.concatenate([seams.start[half], seams.end[half]])
    return len(np.unique(mesh.faces[np.tile(seams.face[half], 2), corners]))
