"""A small glTF 2.0 binary (GLB) writer: what the demo avatar and the tests need to write
files the way avatar tools do (primitives with their own materials, embedded PNG
textures, samplers, a node tree, extensions), which trimesh's exporter does not.

Positions, normals and UVs are float32 accessors (POSITION with min/max, as the spec
requires); indices uint32. UVs are given in the OpenGL convention (v = 0 at the bottom of
the image) and written in glTF's (v = 0 at the top).
"""

from __future__ import annotations

import io

import numpy as np

from ..io.atomic import write_bytes
from ..io.gltf import join_glb


class GlbBuilder:
    """Accumulates a glTF document and its binary buffer; `write(path)` saves the GLB."""

    def __init__(self, generator: str = "tsuya demo"):
        self.doc: dict = {
            "asset": {"version": "2.0", "generator": generator},
            "scene": 0,
            "scenes": [{"nodes": []}],
            "nodes": [],
            "meshes": [],
            "materials": [],
            "accessors": [],
            "bufferViews": [],
            "buffers": [{"byteLength": 0}],
        }
        self._bin = bytearray()

    def _view(self, data: bytes, target: int | None = None) -> int:
        while len(self._bin) % 4:
            self._bin.append(0)
        v = {"buffer": 0, "byteOffset": len(self._bin), "byteLength": len(data)}
        if target is not None:
            v["target"] = target
        self._bin += data
        self.doc["bufferViews"].append(v)
        return len(self.doc["bufferViews"]) - 1

    def _accessor(self, arr: np.ndarray, kind: str, component: int, target: int | None) -> int:
        view = self._view(np.ascontiguousarray(arr).tobytes(), target)
        acc = {"bufferView": view, "componentType": component, "count": len(arr), "type": kind}
        if kind == "VEC3":
            acc["min"] = arr.min(axis=0).tolist()
            acc["max"] = arr.max(axis=0).tolist()
        self.doc["accessors"].append(acc)
        return len(self.doc["accessors"]) - 1

    def primitive(
        self, positions, normals, faces, material: int, uvs=None, skin=None, targets=()
    ) -> dict:
        """A triangle primitive dict (accessors written); uvs in the OpenGL convention;
        skin: ((n, 4) joint indices, (n, 4) weights) as JOINTS_0 (uint16) / WEIGHTS_0;
        targets: morph targets, each (n, 3) position deltas."""
        attrs = {
            "POSITION": self._accessor(np.asarray(positions, np.float32), "VEC3", 5126, 34962),
            "NORMAL": self._accessor(np.asarray(normals, np.float32), "VEC3", 5126, 34962),
        }
        if uvs is not None:
            uv = np.asarray(uvs, np.float32).copy()
            uv[:, 1] = 1.0 - uv[:, 1]
            attrs["TEXCOORD_0"] = self._accessor(uv, "VEC2", 5126, 34962)
        if skin is not None:
            joints, weights = skin
            attrs["JOINTS_0"] = self._accessor(np.asarray(joints, "<u2"), "VEC4", 5123, 34962)
            attrs["WEIGHTS_0"] = self._accessor(
                np.asarray(weights, np.float32), "VEC4", 5126, 34962
            )
        idx = self._accessor(np.asarray(faces, np.uint32).reshape(-1), "SCALAR", 5125, 34963)
        prim = {"attributes": attrs, "indices": idx, "material": material, "mode": 4}
        if len(targets):
            prim["targets"] = [
                {"POSITION": self._accessor(np.asarray(d, np.float32), "VEC3", 5126, 34962)}
                for d in targets
            ]
        return prim

    def floats(self, arr, kind: str) -> int:
        """A float32 accessor of `arr` (SCALAR, VEC2-4, MAT4 flattened column-major) that is
        not a vertex attribute (animation keys, matrices)."""
        return self._accessor(np.asarray(arr, np.float32).reshape(len(arr), -1), kind, 5126, None)

    def skin(self, joints: list[int], inverse_bind: np.ndarray) -> int:
        """A skin of `joints` (node indices) with (J, 4, 4) row-major inverse bind matrices."""
        ibm = self.floats(np.asarray(inverse_bind).transpose(0, 2, 1).reshape(-1, 16), "MAT4")
        self.doc.setdefault("skins", []).append(
            {"joints": list(joints), "inverseBindMatrices": ibm}
        )
        return len(self.doc["skins"]) - 1

    def mesh(self, name: str, primitives: list[dict], target_names=()) -> int:
        m: dict[str, object] = {"name": name, "primitives": primitives}
        if target_names:
            m["extras"] = {"targetNames": list(target_names)}
        self.doc["meshes"].append(m)
        return len(self.doc["meshes"]) - 1

    def node(
        self,
        name: str,
        translation=(0.0, 0.0, 0.0),
        mesh: int | None = None,
        parent: int | None = None,
        skin: int | None = None,
    ) -> int:
        n: dict[str, object] = {"name": name, "translation": [float(x) for x in translation]}
        if mesh is not None:
            n["mesh"] = mesh
        if skin is not None:
            n["skin"] = skin
        self.doc["nodes"].append(n)
        i = len(self.doc["nodes"]) - 1
        if parent is None:
            self.doc["scenes"][0]["nodes"].append(i)
        else:
            self.doc["nodes"][parent].setdefault("children", []).append(i)
        return i

    def material(self, m: dict) -> int:
        self.doc["materials"].append(m)
        return len(self.doc["materials"]) - 1

    def texture(self, rgba8: np.ndarray, name: str, nearest: bool = False) -> int:
        """An embedded PNG texture of (H, W, 4) uint8 sRGB pixels (row 0 = top)."""
        from PIL import Image

        buf = io.BytesIO()
        Image.fromarray(np.asarray(rgba8, np.uint8), "RGBA").save(buf, format="PNG")
        view = self._view(buf.getvalue())
        d = self.doc
        d.setdefault("images", []).append(
            {"name": name, "bufferView": view, "mimeType": "image/png"}
        )
        d.setdefault("samplers", []).append(
            {
                "magFilter": 9728 if nearest else 9729,
                "minFilter": 9987,
                "wrapS": 10497,
                "wrapT": 10497,
            }
        )
        d.setdefault("textures", []).append(
            {"source": len(d["images"]) - 1, "sampler": len(d["samplers"]) - 1}
        )
        return len(d["textures"]) - 1

    def uses(self, *extensions: str) -> None:
        used = self.doc.setdefault("extensionsUsed", [])
        used += [e for e in extensions if e not in used]

    def to_bytes(self) -> bytes:
        self.doc["buffers"][0]["byteLength"] = len(self._bin)
        return join_glb(self.doc, bytes(self._bin))

    def write(self, path) -> None:
        """Write the GLB atomically (a temporary file beside it, then renamed)."""

        write_bytes(path, self.to_bytes())
