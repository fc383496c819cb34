"""glTF accessors as numpy arrays: the vertex attributes, skins, morph targets and
animation samplers that trimesh does not keep (glTF 2.0, "Accessors").

`read` handles the component types, `normalized` integers (the spec's conversions:
`c / 255`, `c / 65535`, `max(c / 127, -1)`, `max(c / 32767, -1)`), interleaved buffer
views (`byteStride`), accessors without a buffer view (zeros) and sparse accessors.
Matrices (MAT2/3/4) come as (count, columns, rows) flattened column-major, as stored;
`matrices` gives (count, 4, 4) row-major float64. Every failure is a MeshError naming
the accessor.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import MeshError
from .gltf import GltfDocument

COMPONENTS: dict[int, np.dtype[Any]] = {
    5120: np.dtype("<i1"),
    5121: np.dtype("<u1"),
    5122: np.dtype("<i2"),
    5123: np.dtype("<u2"),
    5125: np.dtype("<u4"),
    5126: np.dtype("<f4"),
}
WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_NORM = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}


def _fail(doc: GltfDocument, where: str, reason: str) -> MeshError:
    return MeshError(doc.field, f"{doc.path.name}: {where} {reason}")


def _strided(doc, view_index, offset, count, dtype, width, where) -> np.ndarray:
    data = doc.buffer_view(view_index)
    view = doc.list("bufferViews")[view_index]
    item = dtype.itemsize * width
    stride = int(view.get("byteStride") or item)
    if count == 0:
        return np.zeros((0, width), dtype)
    end = offset + stride * (count - 1) + item
    if offset < 0 or stride < item or end > len(data):
        raise _fail(doc, where, f"reads past its buffer view ({end} > {len(data)} bytes)")
    if stride == item:
        return np.frombuffer(data, dtype, count * width, offset).reshape(count, width)
    rows = np.frombuffer(data, np.uint8, end - offset, offset)
    rows = np.lib.stride_tricks.as_strided(rows, (count, item), (stride, 1))
    return np.ascontiguousarray(rows).view(dtype).reshape(count, width)


def read(doc: GltfDocument, index, where: str | None = None, floats: bool = True) -> np.ndarray:
    """(count, width) values of `accessors[index]`: float64 when `floats` (normalized
    integers converted), else the stored integers as int64."""
    accessors = doc.list("accessors")
    where = where or f"accessors[{index}]"
    if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < len(accessors):
        raise _fail(doc, where, f"names accessor {index!r}, which the file does not have")
    a = accessors[index]
    ct, kind, count = a.get("componentType"), a.get("type"), a.get("count")
    if ct not in COMPONENTS or kind not in WIDTH:
        raise _fail(doc, where, f"has componentType {ct!r} / type {kind!r}, not a glTF one")
    if isinstance(count, bool) or not isinstance(count, int) or count < 0:
        raise _fail(doc, where, f"has count {count!r}")
    dtype, width = COMPONENTS[ct], WIDTH[kind]
    if "bufferView" in a:
        raw = _strided(
            doc, a["bufferView"], int(a.get("byteOffset", 0)), count, dtype, width, where
        ).copy()
    else:
        raw = np.zeros((count, width), dtype)
    sparse = a.get("sparse")
    if isinstance(sparse, dict):
        n = int(sparse.get("count", 0))
        ix, vals = sparse.get("indices", {}), sparse.get("values", {})
        idx_type = COMPONENTS.get(ix.get("componentType"))
        if idx_type is None or idx_type.kind != "u":
            raise _fail(doc, where, "has sparse indices that are not unsigned integers")
        idx = _strided(
            doc, ix.get("bufferView"), int(ix.get("byteOffset", 0)), n, idx_type, 1, where
        )
        val = _strided(
            doc, vals.get("bufferView"), int(vals.get("byteOffset", 0)), n, dtype, width, where
        )
        idx = idx[:, 0].astype(np.int64)
        if len(idx) and (idx.max() >= count):
            raise _fail(doc, where, f"has a sparse index past its {count} elements")
        raw[idx] = val
    if not floats:
        return raw.astype(np.int64)
    out = raw.astype(np.float64)
    if a.get("normalized") and ct in _NORM:
        out = out / _NORM[ct]
        if dtype.kind == "i":
            out = np.maximum(out, -1.0)
    return out


def matrices(doc: GltfDocument, index, where: str | None = None) -> np.ndarray:
    """(count, 4, 4) float64 row-major matrices of a MAT4 accessor (stored column-major)."""
    m = read(doc, index, where)
    if m.shape[1] != 16:
        raise _fail(doc, where or f"accessors[{index}]", "is not a MAT4 accessor")
    return m.reshape(-1, 4, 4).transpose(0, 2, 1)
