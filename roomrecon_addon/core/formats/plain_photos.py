"""Plain photos: a folder of images from a camera app, without poses or depth.

They are what most designers have: JPEGs (or PNGs) with at best an EXIF focal length. They are
not a scan; `capture_plan.photo_localisation` finds where each was taken.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..errors import ScanFormatError
from .exif import ExifCamera, read_exif_camera
from .images import IMAGE_SUFFIXES, image_size
from .plausibility import check_image_side


@dataclass(frozen=True)
class PlainPhoto:
    """One image file: its size as shown (EXIF orientation applied, as OpenCV decodes it) and
    its EXIF camera facts."""

    name: str
    image_path: Path
    width: int
    height: int
    exif: ExifCamera

    def focal_pixels(self) -> tuple[float, str] | None:
        """EXIF's focal length in pixels of this image, and which tags gave it."""
        return self.exif.focal_pixels(self.width, self.height)

    def camera_id(self) -> str:
        """What names this photo's camera and zoom: its image size (long by short side, so a
        turned photo is the same camera) and EXIF's focal tags; "" without an EXIF focal
        length, as then nothing says two photos share one."""
        if self.focal_pixels() is None:
            return ""
        exif = self.exif
        return (f"{max(self.width, self.height)}x{min(self.width, self.height)} px, focal "
                f"{exif.focal_mm} mm, 35 mm equivalent {exif.focal_35mm}, focal plane "
                f"{exif.focal_plane_px_per_mm} px/mm")


def image_files(folder: Path) -> list[Path]:
    """The image files directly in `folder`, sorted by name."""
    return sorted(path for path in folder.iterdir()
                  if path.is_file() and path.suffix.lower() in IMAGE_SUFFIXES)


def is_plain_photo_folder(path: Path) -> bool:
    """Whether `path` is a folder of images and nothing a scan reader would take."""
    from . import detect_format

    if not path.is_dir() or not image_files(path):
        return False
    try:
        detect_format(path)
    except ScanFormatError:
        return True
    return False


def read_plain_photos(folder: Path) -> list[PlainPhoto]:
    """Every image directly in `folder`, with its size and EXIF camera facts."""
    photos = []
    for path in image_files(folder):
        exif = read_exif_camera(path)
        width, height = image_size(path)
        check_image_side(path, width, height)
        if exif.swaps_axes:
            width, height = height, width
        photos.append(PlainPhoto(path.stem, path, width, height, exif))
    if not photos:
        raise ScanFormatError(folder, "holds no .jpg or .png photos")
    return photos
