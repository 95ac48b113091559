"""Read back an exported .glb or .gltf without Blender: its meshes, primitives and images.

Enough of glTF 2.0 to check an export (the Khronos validator does the full check): the GLB
header and chunks, external buffers and images beside a .gltf, and image sizes decoded
with OpenCV.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import unquote

import numpy as np

from ..errors import ScanFormatError
from ..pipeline.lazy_import import lazy_module

cv2 = lazy_module("cv2", "opencv-python-headless")

GLB_MAGIC = b"glTF"
JSON_CHUNK = 0x4E4F534A
BIN_CHUNK = 0x004E4942
MIME_TYPES = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg"}


@dataclass(frozen=True)
class GltfImage:
    """One image of an exported file: its name, size (columns, rows) and MIME type."""

    name: str
    size: tuple[int, int]
    mime_type: str


@dataclass(frozen=True)
class GltfSummary:
    """What an exported file holds: node names, primitives per mesh and its images."""

    nodes: list[str]
    primitives_per_mesh: list[int]
    images: list[GltfImage]

    @property
    def mesh_count(self) -> int:
        return len(self.primitives_per_mesh)


def read_glb(path: Path) -> tuple[dict, bytes]:
    """The JSON document and the binary chunk of a GLB file."""
    data = Path(path).read_bytes()
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    if magic != GLB_MAGIC or version != 2 or length != len(data):
        raise ScanFormatError(path, "not a glTF 2.0 binary (bad header)")
    chunks, offset = {}, 12
    while offset < length:
        size, kind = struct.unpack_from("<II", data, offset)
        chunks[kind] = data[offset + 8:offset + 8 + size]
        offset += 8 + size
    if JSON_CHUNK not in chunks:
        raise ScanFormatError(path, "GLB file without a JSON chunk")
    return json.loads(chunks[JSON_CHUNK]), chunks.get(BIN_CHUNK, b"")


def read_document(path: Path) -> tuple[dict, list[bytes]]:
    """The JSON document and the bytes of every buffer, for a .glb or a .gltf file."""
    path = Path(path)
    if path.suffix.lower() == ".glb":
        document, binary = read_glb(path)
        return document, [binary]
    document = json.loads(path.read_text())
    return document, [_resource(path, buffer["uri"]) for buffer in document.get("buffers", [])]


def _resource(gltf_path: Path, uri: str) -> bytes:
    if uri.startswith("data:"):
        raise ScanFormatError(gltf_path, "embedded data URIs are not expected in an export")
    return (gltf_path.parent / unquote(uri)).read_bytes()


def image_bytes(path: Path, document: dict, buffers: list[bytes], image: dict) -> bytes:
    """The encoded bytes of one glTF image (from a buffer view or a file beside the .gltf)."""
    if "uri" in image:
        return _resource(Path(path), image["uri"])
    view = document["bufferViews"][image["bufferView"]]
    start = view.get("byteOffset", 0)
    return buffers[view["buffer"]][start:start + view["byteLength"]]


def summarize(path: Path) -> GltfSummary:
    """Node names, primitives per mesh and decoded image sizes of an exported file."""
    document, buffers = read_document(path)
    images = []
    for index, image in enumerate(document.get("images", [])):
        encoded = np.frombuffer(image_bytes(path, document, buffers, image), np.uint8)
        decoded = cv2.imdecode(encoded, cv2.IMREAD_UNCHANGED)
        if decoded is None:
            raise ScanFormatError(path, f"image {index} does not decode")
        mime = image.get("mimeType") or MIME_TYPES.get(Path(unquote(image.get("uri", ""))).suffix)
        images.append(GltfImage(image.get("name", str(index)),
                                (decoded.shape[1], decoded.shape[0]), mime or ""))
    meshes = document.get("meshes", [])
    return GltfSummary(nodes=[node.get("name", "") for node in document.get("nodes", [])],
                       primitives_per_mesh=[len(mesh["primitives"]) for mesh in meshes],
                       images=images)
