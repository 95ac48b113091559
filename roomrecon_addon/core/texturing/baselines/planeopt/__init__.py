"""planeopt: plane-based optimisation of texture and camera poses after Wang and Guo (2018).

Colours live in 3-D texels on a regular grid over each layout plane, one atlas image per plane
laid out like its Plane2Image image (walls upright). The photos' poses are optimised jointly with
the texel colours: rounds alternate a weighted mean of every photo's colour per texel with a few
Levenberg-Marquardt steps on each photo's 6-DoF pose. A pose's energy is the paper's two terms:
the photometric one (the photo's grey at its strongest-gradient texels against the other photos'
texel colours) and the geometric one (its depth points' distance from the planes they lie on).
Photos with depth are first fitted to the planes by the geometric term alone, so that the
photometric rounds do not lock in the drift that overlapping photos share. Object faces
(labels < 0) get per-vertex colours at the final poses, baked by colormapopt's vertex-colour
atlas into one extra image.

Left out from the paper: refining the planes themselves (the layout planes stay fixed), its
per-photo colour correction, and occlusion tests for photos without depth.

Modules: texels (the grids), visibility (what each photo sees of them, the colour pass), poses
(the pose steps), texel_atlas (the images and UVs), texture (the rounds); photos and settings
serve them.
"""

from .settings import PlaneOptSettings
from .texture import plane_texel_texture

__all__ = ["PlaneOptSettings", "plane_texel_texture"]
