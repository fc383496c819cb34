"""Small mesh files made in the tests, with the external references a test wants: a glTF
triangle whose buffer and texture are data: URIs or any URI given, an OBJ with a material
library, a PLY with a texture file, and zips of them. Nothing here reads ../shared."""

from __future__ import annotations

import base64
import io
import json
import struct
import zipfile

import numpy as np
from PIL import Image

TRIANGLE = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
UV = np.array([[0, 0], [1, 0], [0, 1]], np.float32)


def png_bytes(rgba=(255, 0, 0, 255), size=4) -> bytes:
    buf = io.BytesIO()
    Image.new("RGBA", (size, size), tuple(rgba)).save(buf, "PNG")
    return buf.getvalue()


def data_uri(data: bytes, mime: str = "application/octet-stream") -> str:
    return f"data:{mime};base64," + base64.b64encode(data).decode()


def gltf_triangle(buffer_uri: str | None = None, image_uri: str | None = None) -> bytes:
    """A one-triangle .gltf: its buffer at `buffer_uri` (default: a data: URI of it) and,
    with `image_uri`, a base colour texture read from there."""
    blob = TRIANGLE.tobytes() + UV.tobytes() + struct.pack("<3H", 0, 1, 2) + b"\0\0"
    doc = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "buffers": [{"byteLength": len(blob), "uri": buffer_uri or data_uri(blob)}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 36},
            {"buffer": 0, "byteOffset": 36, "byteLength": 24},
            {"buffer": 0, "byteOffset": 60, "byteLength": 6},
        ],
        "accessors": [
            {
                "bufferView": 0,
                "componentType": 5126,
                "count": 3,
                "type": "VEC3",
                "min": [0, 0, 0],
                "max": [1, 1, 0],
            },
            {"bufferView": 1, "componentType": 5126, "count": 3, "type": "VEC2"},
            {"bufferView": 2, "componentType": 5123, "count": 3, "type": "SCALAR"},
        ],
        "meshes": [
            {"primitives": [{"attributes": {"POSITION": 0, "TEXCOORD_0": 1}, "indices": 2}]}
        ],
    }
    if image_uri is not None:
        doc["images"] = [{"uri": image_uri}]
        doc["textures"] = [{"source": 0}]
        doc["materials"] = [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]
        doc["meshes"][0]["primitives"][0]["material"] = 0
    return json.dumps(doc).encode()


OBJ_BODY = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nusemtl m\nf 1/1 2/2 3/3\n"


def obj_with_mtllib(mtllib: str) -> bytes:
    return f"mtllib {mtllib}\n".encode() + OBJ_BODY


def mtl_with_map(texture: str) -> bytes:
    return f"newmtl m\nKd 1 1 1\nmap_Kd {texture}\n".encode()


def ply_with_texture(texture: str) -> bytes:
    return (
        "ply\nformat ascii 1.0\n"
        f"comment TextureFile {texture}\n"
        "element vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
        "property float s\nproperty float t\n"
        "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
        "0 0 0 0 0\n1 0 0 1 0\n0 1 0 0 1\n3 0 1 2\n"
    ).encode()


def zip_of(files: dict[str, bytes], method=zipfile.ZIP_DEFLATED) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", method) as z:
        for n, d in files.items():
            z.writestr(n, d)
    return buf.getvalue()


def lying_zip(name: str = "m.obj", size: int = 300_000_000) -> bytes:
    """A zip whose one entry is a deflate stream of `size` zero bytes while its headers
    (local and central) say it holds 8: the bytes past 8 are never asked for, so its
    CRC (of all of them) does not match what a reader gets."""
    import zlib

    declared = 8
    comp = zlib.compressobj(9, zlib.DEFLATED, -15)
    body = comp.compress(b"\0" * size) + comp.flush()
    crc = 0  # the CRC of nothing: wrong for the 8 zero bytes a reader gets
    fn = name.encode()
    local = struct.pack(
        "<IHHHHHIIIHH", 0x04034B50, 20, 0, 8, 0, 0, crc, len(body), declared, len(fn), 0
    )
    central = struct.pack(
        "<IHHHHHHIIIHHHHHII",
        0x02014B50,
        20,
        20,
        0,
        8,
        0,
        0,
        crc,
        len(body),
        declared,
        len(fn),
        0,
        0,
        0,
        0,
        0,
        0,
    )
    off = len(local) + len(fn) + len(body)
    cd = central + fn
    end = struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, 1, 1, len(cd), off, 0)
    return local + fn + body + cd + end
