"""planeopt's rounds: texel colours, then each photo's pose; the atlas at the final poses."""

from __future__ import annotations

from dataclasses import replace

from ....layout import Layout
from ....pipeline.progress import Progress, no_progress
from ....scan import Frame
from ....triangle_mesh import TriangleMesh
from ...atlas import TextureAtlas
from .photos import loaded_photos
from .poses import optimised_pose, registered_pose
from .settings import PlaneOptSettings
from .texel_atlas import texel_atlas
from .texels import texel_grids
from .visibility import colour_pass, texel_gradient


def plane_texel_texture(mesh: TriangleMesh, photos: list[Frame], layout: Layout | None,
                        settings: PlaneOptSettings = PlaneOptSettings(),
                        progress: Progress = no_progress
                        ) -> tuple[TriangleMesh, TextureAtlas, list[Frame]]:
    """Texture the mesh's layout planes with optimised texels: the mesh (unchanged), its atlas
    and the photos with their optimised poses (photos without a finite pose are kept as they
    are). With a layout, the planes' axes are the Plane2Image ones; otherwise they are fitted
    to each label's faces."""
    planes = texel_grids(mesh, layout, settings)
    posed = loaded_photos(photos)
    rounds = settings.iterations
    if rounds:
        progress(0.0, "PlaneOpt: fitting the photos' depth to the planes")
        posed = [replace(photo, pose=registered_pose(photo, planes, settings))
                 for photo in posed]
    for number in range(rounds):
        progress(number / (rounds + 1), f"PlaneOpt round {number + 1}: texel colours")
        sums = colour_pass(planes, posed, settings)
        gradients = [texel_gradient(total) for total in sums]
        moved = []
        for index, photo in enumerate(posed):
            progress((number + (index + 1) / (len(posed) + 1)) / (rounds + 1),
                     f"PlaneOpt round {number + 1}: pose of {photo.frame.name}")
            moved.append(replace(photo, pose=optimised_pose(photo, planes, sums, gradients,
                                                            settings)))
        posed = moved
    progress(rounds / (rounds + 1), "PlaneOpt: texel colours at the final poses")
    sums = colour_pass(planes, posed, settings)
    atlas = texel_atlas(mesh, planes, sums, posed, settings)
    poses = {id(photo.frame): photo.pose for photo in posed}
    optimised = [replace(frame, camera_to_world=poses.get(id(frame), frame.camera_to_world).copy())
                 for frame in photos]
    progress(1.0, "PlaneOpt done")
    return mesh, atlas, optimised
