"""The glTF document behind a mesh: JSON, binary buffers, images and the node tree.

trimesh reads the triangles (io/meshes.py). This module reads what trimesh does not keep
and the avatar path needs: the material extensions (KHR_texture_transform,
KHR_materials_unlit, VRMC_materials_mtoon), the VRM extensions (`VRM` for 0.x,
`VRMC_vrm` for 1.0), the node tree with its transforms (humanoid bones are nodes) and
the images a material names by index (MToon's shade texture).

GLB (and VRM, which is GLB) is split into its JSON and BIN chunks (glTF 2.0 spec,
"GLB File Format Specification"); a .gltf file is JSON whose buffers are data URIs or
files beside it. Every failure is a MeshError naming the field and the JSON path.
"""

from __future__ import annotations

import builtins
import io
import json
import struct
from dataclasses import dataclass
from dataclasses import field as dc_field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import MeshError
from .jsondoc import loads
from .references import References

GLB_MAGIC = b"glTF"
_CHUNK_JSON = 0x4E4F534A
_CHUNK_BIN = 0x004E4942


@dataclass
class GltfDocument:
    """A parsed glTF: `json` (the document), `buffers` (bytes per `buffers[i]`), `path`."""

    json: dict
    buffers: list[bytes]
    path: Path
    field: str = "mesh.path"
    refs: References | None = None  # how its files are read (None: beside it, anywhere)
    _images: dict = dc_field(default_factory=dict, repr=False)

    def list(self, key: str) -> list:
        """The top-level array `key` (materials, nodes, ...), [] when absent."""
        v = self.json.get(key, [])
        if not isinstance(v, list):
            raise MeshError(self.field, f"{self.path.name}: `{key}` is not an array")
        return v

    def extension(self, name: str):
        """The document-level extension `name` (a dict) or None."""
        ext = self.json.get("extensions") or {}
        return ext.get(name) if isinstance(ext, dict) else None

    def uses(self, name: str) -> bool:
        return name in (self.json.get("extensionsUsed") or [])

    def buffer_view(self, index: int) -> bytes:
        """The bytes of `bufferViews[index]`."""
        views = self.list("bufferViews")
        where = f"bufferViews[{index}]"
        if not isinstance(index, int) or not 0 <= index < len(views):
            raise MeshError(self.field, f"{self.path.name}: no {where}")
        v = views[index]
        b = v.get("buffer")
        if not isinstance(b, int) or not 0 <= b < len(self.buffers):
            raise MeshError(self.field, f"{self.path.name}: {where}.buffer {b!r} is not a buffer")
        start = int(v.get("byteOffset", 0))
        end = start + int(v.get("byteLength", 0))
        data = self.buffers[b]
        if start < 0 or end > len(data):
            raise MeshError(
                self.field,
                f"{self.path.name}: {where} [{start}, {end}) lies outside buffer {b} "
                f"({len(data)} bytes)",
            )
        return data[start:end]

    def image(self, index: int):
        """`images[index]` decoded as a PIL image (cached)."""
        if index in self._images:
            return self._images[index]
        from PIL import Image

        images = self.list("images")
        where = f"images[{index}]"
        if not isinstance(index, int) or not 0 <= index < len(images):
            raise MeshError(self.field, f"{self.path.name}: no {where}")
        im = images[index]
        if "bufferView" in im:
            data = self.buffer_view(im["bufferView"])
        elif "uri" in im:
            data = _read_uri(im["uri"], self.path, self.field, where, self.refs)
        else:
            raise MeshError(self.field, f"{self.path.name}: {where} has neither uri nor bufferView")
        try:
            img = Image.open(io.BytesIO(data))
            img.load()
        except Exception as exc:
            from PIL import UnidentifiedImageError

            kind = "an unknown format" if isinstance(exc, UnidentifiedImageError) else "damaged"
            raise MeshError(
                self.field, f"{self.path.name}: {where} is not a readable image ({kind})"
            ) from None
        self._images[index] = img
        return img

    def texture_image(self, texture: int):
        """The image of `textures[texture]` (its `source`)."""
        textures = self.list("textures")
        if not isinstance(texture, int) or not 0 <= texture < len(textures):
            raise MeshError(self.field, f"{self.path.name}: no textures[{texture}]")
        src = textures[texture].get("source")
        if src is None:
            raise MeshError(self.field, f"{self.path.name}: textures[{texture}] has no source")
        return self.image(src)

    def node_world(self) -> builtins.list[np.ndarray]:  # `list` is a method here
        """(4, 4) float64 world matrix of every node, from the node tree's TRS/matrix
        transforms (glTF 2.0 "Transformations": M = T * R * S, parents first)."""
        nodes = self.list("nodes")
        parent = [-1] * len(nodes)
        for i, n in enumerate(nodes):
            for c in n.get("children", []) or []:
                if not isinstance(c, int) or not 0 <= c < len(nodes):
                    raise MeshError(
                        self.field, f"{self.path.name}: nodes[{i}].children names node {c!r}"
                    )
                if parent[c] != -1:
                    raise MeshError(
                        self.field, f"{self.path.name}: node {c} has two parents ({parent[c]}, {i})"
                    )
                parent[c] = i
        local = [node_matrix(n) for n in nodes]
        world: list[np.ndarray | None] = [None] * len(nodes)
        for i in range(len(nodes)):
            chain, j = [], i
            while j != -1 and world[j] is None:
                if j in chain:
                    raise MeshError(
                        self.field, f"{self.path.name}: the node tree has a cycle at {j}"
                    )
                chain.append(j)
                j = parent[j]
            m = np.eye(4) if j == -1 else world[j]
            for k in reversed(chain):
                m = m @ local[k]
                world[k] = m
        return world  # type: ignore[return-value]


def as_object(v: object) -> dict[str, Any]:
    """`v` when it is a JSON object, else {} (an absent or malformed optional object)."""
    return v if isinstance(v, dict) else {}


def node_matrix(node: dict) -> np.ndarray:
    """(4, 4) float64 local transform of a glTF node: `matrix` (column-major) or T * R * S."""
    if "matrix" in node:
        return np.asarray(node["matrix"], dtype=np.float64).reshape(4, 4).T
    m = np.eye(4)
    t = np.asarray(node.get("translation", (0.0, 0.0, 0.0)), dtype=np.float64)
    x, y, z, w = np.asarray(node.get("rotation", (0.0, 0.0, 0.0, 1.0)), dtype=np.float64)
    s = np.asarray(node.get("scale", (1.0, 1.0, 1.0)), dtype=np.float64)
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    m[:3, :3] = r * s[None, :]
    m[:3, 3] = t
    return m


def _read_uri(uri, path: Path, field: str, where: str, refs: References | None) -> bytes:
    if not isinstance(uri, str):
        raise MeshError(field, f"{path.name}: {where}.uri is not a string")
    return (refs or References(path, field=field)).read(uri)


def split_glb(data: bytes, name: str, field: str) -> tuple[dict, bytes]:
    """(JSON dict, BIN chunk bytes or b'') of a GLB file's bytes."""
    if len(data) < 20 or data[:4] != GLB_MAGIC:
        raise MeshError(field, f"cannot read {name} as glb: not a GLB file (no glTF header)")
    _, version, length = struct.unpack_from("<4sII", data, 0)
    if version != 2:
        raise MeshError(field, f"{name} is GLB version {version}; only glTF 2.0 is supported")
    off, doc, bin_chunk = 12, None, b""
    end = min(length, len(data))
    while off + 8 <= end:
        clen, ctype = struct.unpack_from("<II", data, off)
        chunk = data[off + 8 : off + 8 + clen]
        if ctype == _CHUNK_JSON and doc is None:
            doc = _parse_json(chunk, name, field)
        elif ctype == _CHUNK_BIN and not bin_chunk:
            bin_chunk = bytes(chunk)
        off += 8 + clen
    if doc is None:
        raise MeshError(field, f"{name}: the GLB has no JSON chunk")
    return doc, bin_chunk


def _parse_json(raw: bytes, name: str, field: str) -> dict:
    doc = loads(raw, field, name, MeshError)
    if not isinstance(doc, dict):
        raise MeshError(field, f"{name}: the glTF JSON is not an object")
    return doc


def join_glb(doc: dict, bin_chunk: bytes) -> bytes:
    """A GLB file's bytes from a JSON dict and a BIN chunk (both padded to 4 bytes)."""
    js = json.dumps(doc, separators=(",", ":")).encode("utf-8")
    js += b" " * (-len(js) % 4)
    chunks = struct.pack("<II", len(js), _CHUNK_JSON) + js
    if bin_chunk:
        b = bytes(bin_chunk) + b"\0" * (-len(bin_chunk) % 4)
        chunks += struct.pack("<II", len(b), _CHUNK_BIN) + b
    return struct.pack("<4sII", GLB_MAGIC, 2, 12 + len(chunks)) + chunks


def read_document(
    path: Path, file_type: str, field: str = "mesh.path", refs: References | None = None
) -> GltfDocument:
    """Parse a .gltf / .glb / .vrm file's document and buffers (not the geometry); the files
    it names are read through `refs` (default: beside it, anywhere)."""
    data = path.read_bytes()
    if file_type == "glb":
        doc, bin_chunk = split_glb(data, path.name, field)
    else:
        doc, bin_chunk = _parse_json(data, path.name, field), b""
    buffers = []
    for i, b in enumerate(doc.get("buffers", []) or []):
        if not isinstance(b, dict):
            raise MeshError(field, f"{path.name}: buffers[{i}] is not an object")
        if "uri" in b:
            buffers.append(_read_uri(b["uri"], path, field, f"buffers[{i}]", refs))
        elif i == 0:
            buffers.append(bin_chunk)  # the GLB-stored buffer
        else:
            raise MeshError(field, f"{path.name}: buffers[{i}] has no uri")
    return GltfDocument(doc, buffers, path, field, refs)
