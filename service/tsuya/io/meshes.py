"""Mesh loading: any supported file -> one flat, render-ready `MeshData`.

`load_mesh` reads OBJ, PLY, STL, OFF, glTF, GLB and VRM (VRM is glTF binary) with
trimesh, flattens the scene graph with its node transforms into ONE triangle list in
world coordinates, and returns positions (float64), unit normals, uint32 faces, the
file's vertex colours and each part's material.

``colors`` are linear RGBA vertex colours. trimesh stores vertex colours as uint8. For
glTF/GLB, trimesh quantises the (linear) float COLOR_0 accessor to ``round(255*c)``
without any transfer function, so these are only divided by 255. For the other formats
(PLY/OBJ/OFF) 8-bit vertex colours are taken to be sRGB-encoded and decoded with the
exact sRGB EOTF. Each part's material (``materials``, ``face_material``) holds its base-colour factor and
texture, sampled through ``uv0``; nothing is packed into an atlas or baked into
``colors``. Material alpha follows glTF: OPAQUE materials get alpha 1,
MASK materials get alpha thresholded at alphaCutoff (default 0.5), BLEND keeps alpha.
For OBJ materials with a texture map the Kd colour is ignored (trimesh reports 0.4
grey when the file has none); trimesh's 2x2 placeholder image (made when an OBJ has
UVs but no material, e.g. spot.obj which has no ``mtllib``) is not a texture.

Normals: ``normals="auto"`` keeps the file's vertex normals where they are finite and
non-zero (renormalised; e.g. BoxBadNormals.glb stores four zero normals and four of
length 0.1), and replaces the others with computed ones; a stored normal more than
120 degrees away from EVERY non-degenerate face using the vertex is also treated as
invalid (this replaces 2 of Godette's 3109 normals, at a mis-wound triangle).
``normals="recompute"`` always computes. Computed normals are area weighted face
normal sums; when the winding is inconsistent, trimesh's ``fix_winding`` is run on a
copy and each connected component keeps the orientation of the majority (by area) of
its faces, so the normals are coherent. The output faces keep the file's order AND
winding (`groups` index them). Vertices touching only zero-area faces take a
neighbour's normal (or +Z): output normals are always finite unit vectors.

Vertices no face references are dropped (per part, order kept); everything else is
kept as stored (``process=False``: no merging, so UV seams survive).

Beside that flat list, for the frame pass (which draws per material, not from the atlas):

* ``materials`` and ``face_material``: each part's `io.materials.Material` (glTF: the
  primitive's material with its alpha mode, culling, unlit flag and MToon parameters;
  other formats: one two-sided material per part) and each face's index into it;
* ``uv0``: the file's own TEXCOORD_0 (OpenGL convention) with the material's
  KHR_texture_transform applied, which the per-material ``textures`` are sampled with;
* ``turn``, ``bones``, ``vrm``: the degrees about +Y the mesh was turned so that its
  face looks along +Z (VRM 0.x faces -Z; `io.vrm`), the humanoid bones in the rest pose
  (turned likewise) and the VRM version and meta.

For glTF files the glTF document is read beside trimesh (io/gltf.py): each mesh is tagged
in a copy of its JSON (`extras.tsuya_mesh`) before trimesh reads it, so every geometry
trimesh returns is matched to its primitive and material exactly.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from dataclasses import dataclass
from dataclasses import field as dc_field
from functools import cached_property
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from tsuya.constants import AREA_MIN, AREA_REL, NORMAL_MIN, VOLUME_REL
from tsuya.errors import MeshError
from tsuya.io import vrm as vrm_io
from tsuya.io.color import decode_lut
from tsuya.io.gltf import GltfDocument, join_glb, read_document, split_glb
from tsuya.io.materials import (
    GltfMaterials,
    Material,
    TextureData,
    apply_texture_transform,
    pil_to_linear,
)
from tsuya.io.pieces import Pieces, find_pieces, merge_equal
from tsuya.io.references import References
from tsuya.io.rig import PartSource

SUPPORTED_FORMATS = ("obj", "ply", "stl", "off", "gltf", "glb", "vrm")
_FILE_TYPE_ALIASES = {"vrm": "glb"}
_LINEAR_FILE_TYPES = ("gltf", "glb")  # vertex colours stored linear
_WINDING_FIX_MAX_FACES = 1_000_000
# a stored normal more than 120 degrees from EVERY adjacent face is treated as invalid
_OPPOSED_DOT = -0.5


@dataclass
class MeshData:
    """A flat triangle mesh ready for upload.

    positions (n, 3) float64 world coordinates; normals (n, 3) float32 unit;
    faces (m, 3) uint32; colors (n, 4) float32 linear, the file's vertex colours (1 on
    parts without), or None; groups: part name -> (k,) int64 face indices; source: path.

    materials: the parts' materials; face_material (m,) int32 index into them (None: one
    default material); uv0 (n, 2) float32 TEXCOORD_0 with the texture transform (OpenGL
    convention) or None; textures: what materials index; turn: degrees about +Y applied
    at load; bones: humanoid bone -> (3,) float64 rest position (turned); vrm: VrmInfo
    or None; sources: each glTF part's `io.rig.PartSource` (its primitive, node and
    vertices; [] for other formats), what posing reads the skin and morph targets of;
    posed: what `tsuya.posing` applied (the manifest's `mesh.pose`), None as stored.
    """

    positions: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    colors: np.ndarray | None
    groups: dict[str, np.ndarray] = dc_field(default_factory=dict)
    source: str = ""
    materials: list[Material] = dc_field(default_factory=list)
    face_material: np.ndarray | None = None
    uv0: np.ndarray | None = None
    textures: list[TextureData] = dc_field(default_factory=list)
    turn: float = 0.0
    bones: dict[str, np.ndarray] = dc_field(default_factory=dict)
    vrm: vrm_io.VrmInfo | None = None
    sources: list[PartSource] = dc_field(default_factory=list)
    posed: dict | None = None

    def drawn_positions(self, face_mask: np.ndarray | None = None) -> np.ndarray:
        """(k, 3) float64: the vertices that faces with area use (of the faces in
        `face_mask`, (m,) bool, when given). Unused vertices and those only degenerate
        faces use are not drawn, so they do not count; without any face with area, all
        the positions (or the masked faces' vertices)."""
        f = np.asarray(self.faces, dtype=np.int64).reshape(-1, 3)
        if face_mask is not None:
            f = f[np.asarray(face_mask, dtype=bool)]
        p = self.positions[f]  # (k, 3, 3)
        e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
        longest = np.max(np.sum((p - np.roll(p, 1, axis=1)) ** 2, axis=-1), axis=-1)
        area2 = np.linalg.norm(np.cross(e1, e2), axis=-1)
        used = f[area2 > AREA_REL * longest]
        pts = self.positions[np.unique(used)] if len(used) else self.positions[np.unique(f)]
        return pts if len(pts) else self.positions

    def bounds(self, face_mask: np.ndarray | None = None) -> np.ndarray:
        """(2, 3) float64: min and max corner of `drawn_positions(face_mask)`."""
        pts = self.drawn_positions(face_mask)
        return np.stack([pts.min(axis=0), pts.max(axis=0)])

    def material_table(self) -> tuple[list[Material], np.ndarray]:
        """(materials, (m,) int32 face -> material): one two-sided default material for a
        mesh built without any (tests, procedural meshes)."""
        if self.materials and self.face_material is not None:
            return self.materials, self.face_material
        return [Material("(default)")], np.zeros(len(self.faces), np.int32)

    def part_of_face(self) -> np.ndarray:
        """(m,) object array: the part name of every face."""
        out = np.empty(len(self.faces), dtype=object)
        for name, idx in self.groups.items():
            out[idx] = name
        return out

    @cached_property
    def pieces(self) -> Pieces:
        """The connected pieces (`io.pieces.Pieces`), found once per mesh."""
        return find_pieces(self)

    @cached_property
    def closed(self) -> bool:
        """Every piece closed and wound outward (`closed_outward`): back faces may then be
        culled (gl.culling). Found once per mesh."""
        return closed_outward(self.positions, self.faces)


# ----------------------------------------------------------------------------- topology


def closed_outward(positions: np.ndarray, faces: np.ndarray) -> bool:
    """True if every connected piece of the mesh is a closed surface, consistently wound
    and enclosing positive volume (outward normals by the right-hand rule).

    Vertices at the same position are one vertex here (meshes split them at normal and UV
    seams); only exact equality counts, since that is what rasterises without cracks.
    Faces with a repeated vertex have no area and are left out."""
    p = np.asarray(positions, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) == 0 or len(p) == 0:
        return False
    q, inv = merge_equal(p)
    f = inv[f]
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])]
    if len(f) == 0:
        return False
    n = len(q)
    a, b = f.ravel(), f[:, [1, 2, 0]].ravel()
    edges = np.sort(a * n + b)
    # closed and consistently wound: each directed edge once, and its reverse once
    if (np.diff(edges) == 0).any() or not np.array_equal(edges, np.sort(b * n + a)):
        return False
    _, label = connected_components(
        coo_matrix((np.ones(len(a), np.int8), (a, b)), shape=(n, n)), directed=False
    )
    q = q - (q.min(axis=0) + q.max(axis=0)) / 2.0
    v0, v1, v2 = q[f[:, 0]], q[f[:, 1]], q[f[:, 2]]
    vol = np.einsum("ij,ij->i", v0, np.cross(v1, v2)) / 6.0
    piece = label[f[:, 0]]
    per_piece = np.bincount(piece, weights=vol)[np.unique(piece)]  # pieces that have faces
    scale = float(np.ptp(q, axis=0).max()) ** 3
    return bool((per_piece > VOLUME_REL * scale).all())


# ----------------------------------------------------------------------------- colour


_SRGB_LUT = decode_lut(256)


def _rgba_uint8_to_linear(rgba: np.ndarray, srgb: bool) -> np.ndarray:
    """(..., 4) uint8 -> (..., 4) float32; RGB sRGB-decoded when `srgb`, alpha / 255."""
    rgba = np.asarray(rgba)
    out = np.empty(rgba.shape, dtype=np.float32)
    if srgb:
        out[..., :3] = _SRGB_LUT[rgba[..., :3]]
    else:
        out[..., :3] = rgba[..., :3].astype(np.float32) / 255.0
    out[..., 3] = rgba[..., 3].astype(np.float32) / 255.0
    return out


def _to_rgba_uint8(colors: np.ndarray) -> np.ndarray:
    """(n, 3|4) uint8 -> (n, 4) uint8 (alpha 255 when missing)."""
    colors = np.asarray(colors)
    if colors.shape[1] == 3:
        colors = np.concatenate([colors, np.full((len(colors), 1), 255, colors.dtype)], 1)
    return colors[:, :4]


def _is_placeholder_image(image) -> bool:
    """True for trimesh's `empty_material()` 2x2 RGBA (100, 100, 100, 255) image."""
    if image.size != (2, 2) or image.mode != "RGBA":
        return False
    arr = np.asarray(image)
    return bool((arr == np.array([100, 100, 100, 255], np.uint8)).all())


def _image_key(image) -> str:
    h = hashlib.sha1(image.tobytes())
    h.update(f"{image.mode}{image.size}".encode())
    return h.hexdigest()


# ----------------------------------------------------------------------------- parts


@dataclass
class _Part:
    name: str
    positions: np.ndarray  # (n, 3) float64 world
    faces: np.ndarray  # (m, 3) int64 local
    normals: np.ndarray | None  # (n, 3) float64 world, stored (not validated)
    uv: np.ndarray | None  # (n, 2) float64
    image: object | None  # PIL image
    alpha_mode: str | None  # glTF alphaMode; None for non-PBR
    alpha_cutoff: float
    factor: np.ndarray | None  # (4,) float32 linear
    colors: np.ndarray | None  # (n, 4) float32 linear
    material: int = 0  # index into the mesh's materials
    source: tuple[int, int, int, np.ndarray] | None = (
        None  # glTF (mesh, primitive, node, kept vertex indices)
    )


def _material_info(visual, n: int):
    """-> (uv, image, alpha_mode, alpha_cutoff, factor) of a trimesh visual."""
    from trimesh.visual.material import PBRMaterial, SimpleMaterial

    uv = image = factor = alpha_mode = None
    cutoff = 0.5
    mat = getattr(visual, "material", None)
    raw_uv = getattr(visual, "uv", None)
    if raw_uv is not None and len(raw_uv) == n:
        uv = np.asarray(raw_uv, dtype=np.float64).reshape(n, -1)[:, :2]
    if isinstance(mat, PBRMaterial):
        image = mat.baseColorTexture
        if mat.baseColorFactor is not None:
            f = _to_rgba_uint8(np.asarray(mat.baseColorFactor).reshape(1, -1))[0]
            factor = _rgba_uint8_to_linear(f, srgb=False)  # glTF factor is linear
        alpha_mode = (mat.alphaMode or "OPAQUE").upper()
        if mat.alphaCutoff is not None:
            cutoff = float(mat.alphaCutoff)
    elif isinstance(mat, SimpleMaterial):
        image = mat.image
        if image is not None and _is_placeholder_image(image):
            image = None
        elif image is None and mat.diffuse is not None:
            f = _to_rgba_uint8(np.asarray(mat.diffuse).reshape(1, -1))[0]
            factor = _rgba_uint8_to_linear(f, srgb=True)  # MTL Kd: sRGB convention
    if image is not None and uv is None:
        image = None  # a texture nobody can sample
    return uv, image, alpha_mode, cutoff, factor


def _vertex_colors(geom, file_type: str) -> np.ndarray | None:
    """(n, 4) float32 linear vertex colours of a trimesh geometry, or None."""
    visual = geom.visual
    n = len(geom.vertices)
    linear = file_type in _LINEAR_FILE_TYPES
    attr = getattr(visual, "vertex_attributes", None)
    if getattr(visual, "kind", None) in ("vertex", "face"):
        vc = _to_rgba_uint8(np.asarray(visual.vertex_colors))
        if len(vc) == n:
            return _rgba_uint8_to_linear(vc, srgb=not linear)
    if attr is not None and "color" in attr:  # glTF COLOR_0 next to a texture
        c = np.asarray(attr["color"])
        if c.ndim == 2 and len(c) == n and c.shape[1] in (3, 4):
            if c.dtype.kind == "f":
                c = c.astype(np.float32)
                if c.shape[1] == 3:
                    c = np.concatenate([c, np.ones((n, 1), np.float32)], 1)
                return np.clip(c, 0.0, 1.0)
            scale = 65535.0 if c.dtype.itemsize == 2 else 255.0
            out = c.astype(np.float32) / scale
            if out.shape[1] == 3:
                out = np.concatenate([out, np.ones((n, 1), np.float32)], 1)
            return out
    return None


class _FileMaterials:
    """One two-sided material per part of a mesh that is not glTF (OBJ, PLY, ...)."""

    def __init__(self):
        self.materials: list[Material] = []
        self.textures: list[TextureData] = []
        self._tex: dict[str, int] = {}

    def for_part(self, name: str, geom, uv, image, factor) -> int:
        tex = None
        if image is not None:
            key = _image_key(image)
            if key not in self._tex:
                self._tex[key] = len(self.textures)
                self.textures.append(TextureData(pil_to_linear(image), name=name))
            tex = self._tex[key]
        mat_name = getattr(getattr(geom.visual, "material", None), "name", None) or name
        f = (1.0, 1.0, 1.0, 1.0)
        if factor is not None:  # (4,) linear RGBA (_material_info)
            f = (float(factor[0]), float(factor[1]), float(factor[2]), float(factor[3]))
        self.materials.append(Material(str(mat_name), base_factor=f, base_texture=tex))
        return len(self.materials) - 1

    def transform(self, index: int):
        return None

    def source(self, gname: str, transform: np.ndarray, kept: np.ndarray):
        return None


class _PrimitiveMaterials:
    """glTF: each trimesh geometry's primitive (from the `extras.tsuya_mesh` tag) and its
    material, read through `io.materials.GltfMaterials`."""

    _MODES = (0, 1, 4, 5)  # POINTS, LINES, TRIANGLES, TRIANGLE_STRIP: what trimesh keeps

    def __init__(self, doc: GltfDocument, scene, gm: GltfMaterials):
        self.gm = gm
        self.doc = doc
        self.materials, self.textures = gm.materials, gm.textures
        meshes = doc.list("meshes")
        seen: dict[int, int] = {}
        self.prim: dict[str, dict] = {}
        self.where: dict[str, tuple[int, int]] = {}  # geometry -> (mesh, primitive index)
        for gname, geom in scene.geometry.items():
            i = (getattr(geom, "metadata", None) or {}).get("tsuya_mesh")
            if not isinstance(i, int) or not 0 <= i < len(meshes):
                raise MeshError(
                    doc.field, f"{doc.path.name}: geometry {gname!r} matches no glTF mesh"
                )
            prims = [
                (j, p)
                for j, p in enumerate(meshes[i].get("primitives", []))
                if p.get("mode", 4) in self._MODES
            ]
            k = seen.get(i, 0)
            seen[i] = k + 1
            if k >= len(prims):
                raise MeshError(
                    doc.field, f"{doc.path.name}: mesh {i} has fewer primitives than trimesh read"
                )
            self.where[gname] = (i, prims[k][0])
            self.prim[gname] = prims[k][1]
        self._world: list[np.ndarray] | None = None
        self._used: set[tuple[int, int]] = set()

    def for_part(self, gname: str, geom, uv, image, factor) -> int:
        return self.gm.index(self.prim[gname].get("material"))

    def transform(self, index: int):
        return self.materials[index].texture_transform

    def source(self, gname: str, transform: np.ndarray, kept: np.ndarray):
        """(mesh, primitive, node, kept) of a part: the node is the one drawing the mesh
        (the first, in order, whose world matrix is trimesh's transform, where several
        nodes instance it)."""
        mesh, prim = self.where[gname]
        nodes = [i for i, n in enumerate(self.doc.list("nodes")) if n.get("mesh") == mesh]
        if len(nodes) > 1:
            if self._world is None:
                self._world = self.doc.node_world()
            # the node placed there (its matrix as trimesh multiplied it, to rounding)
            same = [i for i in nodes if np.allclose(self._world[i], transform, atol=1e-9)]
            nodes = [i for i in same if (i, prim) not in self._used] or same or nodes
        node = nodes[0] if nodes else -1
        self._used.add((node, prim))
        return mesh, prim, node, kept


def _collect_parts(scene, field: str, file_type: str, mats) -> list[_Part]:
    import trimesh

    parts: list[_Part] = []
    used: set[str] = set()
    n_points = 0
    for node in scene.graph.nodes_geometry:
        transform, gname = scene.graph[node]
        geom = scene.geometry.get(gname)
        if not isinstance(geom, trimesh.Trimesh):
            if geom is not None and hasattr(geom, "vertices"):
                n_points += len(geom.vertices)
            continue
        faces = np.asarray(geom.faces, dtype=np.int64).reshape(-1, 3)
        if len(faces) == 0:
            continue
        stored = geom._cache.cache.get("vertex_normals")  # only present when read from file
        verts = np.asarray(geom.vertices, dtype=np.float64).reshape(-1, 3)
        n = len(verts)
        if faces.min() < 0 or faces.max() >= n:
            bad = int(((faces < 0) | (faces >= n)).any(axis=1).sum())
            raise MeshError(
                field,
                f"part {gname!r}: {bad} faces index vertices out of "
                f"range (the part has {n} vertices)",
            )
        bad_pos = ~np.isfinite(verts).all(axis=1)
        if bad_pos.any():
            raise MeshError(
                field,
                f"part {gname!r}: {int(bad_pos.sum())} of {n} vertices "
                "have non-finite positions (NaN or inf)",
            )
        if stored is not None:
            stored = np.asarray(stored, dtype=np.float64)
            if stored.shape != (n, 3):
                stored = None
        uv, image, alpha_mode, cutoff, factor = _material_info(geom.visual, n)
        colors = _vertex_colors(geom, file_type)
        mat = mats.for_part(gname, geom, uv, image, factor)
        if uv is not None:
            uv = apply_texture_transform(uv, mats.transform(mat))

        # drop unreferenced vertices, keeping order
        ref = np.unique(faces)
        source = mats.source(gname, np.asarray(transform, dtype=np.float64), ref)
        if len(ref) < n:
            remap = np.full(n, -1, np.int64)
            remap[ref] = np.arange(len(ref))
            faces = remap[faces]
            verts = verts[ref]
            stored = stored[ref] if stored is not None else None
            uv = uv[ref] if uv is not None else None
            colors = colors[ref] if colors is not None else None

        transform = np.asarray(transform, dtype=np.float64)
        if not np.allclose(transform, np.eye(4), rtol=0, atol=0):
            lin = transform[:3, :3]
            verts = verts @ lin.T + transform[:3, 3]
            if stored is not None:
                try:
                    stored = stored @ np.linalg.inv(lin)  # inverse transpose, row vectors
                except np.linalg.LinAlgError:
                    stored = None
            if np.linalg.det(lin) < 0:  # mirroring: keep winding consistent with normals
                faces = faces[:, ::-1].copy()
            if not np.isfinite(verts).all():
                raise MeshError(field, f"part {gname!r}: node transform gives non-finite positions")
        name = gname if gname not in used else str(node)
        k = 1
        while name in used:
            name = f"{node}#{k}"
            k += 1
        used.add(name)
        parts.append(
            _Part(
                name, verts, faces, stored, uv, image, alpha_mode, cutoff, factor, colors, mat,
                source,
            )
        )  # fmt: skip
    if not parts:
        what = f"{n_points} points/vertices but no" if n_points else "no"
        raise MeshError(field, f"no triangles: the file holds {what} triangle faces")
    return parts


# ----------------------------------------------------------------------------- normals


def _face_normals(pos: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(m, 3) float64 area-weighted (unnormalised, |n| = 2 * area) face normals."""
    a = pos[faces[:, 0]]
    return np.cross(pos[faces[:, 1]] - a, pos[faces[:, 2]] - a)


def _coherent_faces(pos: np.ndarray, faces: np.ndarray, fn: np.ndarray) -> np.ndarray:
    """(m,) +1/-1: orientation signs making face normals coherent per component."""
    import trimesh

    sign = np.ones(len(faces))
    if len(faces) > _WINDING_FIX_MAX_FACES:
        return sign
    tm = trimesh.Trimesh(vertices=pos, faces=faces, process=False, validate=False)
    if tm.is_winding_consistent:
        return sign
    tm_fixed = tm.copy()
    trimesh.repair.fix_winding(tm_fixed)
    flipped = ~(np.asarray(tm_fixed.faces) == faces).all(axis=1)
    area = np.linalg.norm(fn, axis=1)
    comps = trimesh.graph.connected_components(tm.face_adjacency, nodes=np.arange(len(faces)))
    for comp in comps:
        comp = np.asarray(comp, dtype=np.int64)
        f = flipped[comp]
        if area[comp][f].sum() > area[comp][~f].sum():
            f = ~f  # keep the majority's orientation
        sign[comp[f]] = -1.0
    return sign


def _compute_normals(pos: np.ndarray, faces: np.ndarray, fn: np.ndarray) -> np.ndarray:
    """(n, 3) float64 unit vertex normals (area weighted), always finite."""
    n = len(pos)
    sign = _coherent_faces(pos, faces, fn)
    wfn = fn * sign[:, None]
    acc = np.zeros((n, 3))
    for k in range(3):
        np.add.at(acc, faces[:, k], wfn)
    length = np.linalg.norm(acc, axis=1)
    ok = np.isfinite(length) & (length > AREA_MIN)
    acc[ok] /= length[ok][:, None]
    acc[~ok] = 0.0
    # vertices with no usable area: borrow from face neighbours, a few rings
    for _ in range(8):
        if ok.all():
            break
        fok = ok[faces]  # (m, 3)
        donor = np.zeros((n, 3))
        fsum = (acc[faces] * fok[..., None]).sum(axis=1)  # (m, 3)
        for k in range(3):
            np.add.at(donor, faces[:, k], np.where(fok[:, k : k + 1], 0.0, fsum))
        dl = np.linalg.norm(donor, axis=1)
        new = ~ok & (dl > NORMAL_MIN)
        if not new.any():
            break
        acc[new] = donor[new] / dl[new][:, None]
        ok |= new
    acc[~ok] = (0.0, 0.0, 1.0)
    return acc


def _final_normals(part: _Part, mode: str, computed: np.ndarray, fn: np.ndarray) -> np.ndarray:
    if mode == "recompute" or part.normals is None:
        return computed
    stored = part.normals.copy()
    length = np.linalg.norm(stored, axis=1)
    valid = np.isfinite(stored).all(axis=1) & np.isfinite(length) & (length > NORMAL_MIN)
    stored[valid] /= length[valid][:, None]
    # stored normal against every non-degenerate adjacent face -> invalid
    faces = part.faces
    fl = np.linalg.norm(fn, axis=1)
    good_face = fl > AREA_MIN
    fnu = np.zeros_like(fn)
    fnu[good_face] = fn[good_face] / fl[good_face][:, None]
    n = len(stored)
    agree = np.zeros(n, dtype=bool)
    touched = np.zeros(n, dtype=bool)
    for k in range(3):
        idx = faces[good_face, k]
        d = np.einsum("ij,ij->i", np.where(valid[idx][:, None], stored[idx], 0.0), fnu[good_face])
        np.logical_or.at(agree, idx, d > _OPPOSED_DOT)
        touched[idx] = True
    valid &= agree | ~touched
    out = computed.copy()
    out[valid] = stored[valid]
    return out


# ----------------------------------------------------------------------------- loader


def _resolve_type(path: Path, file_type: str | None, field: str) -> str:
    ft = (file_type or path.suffix.lstrip(".")).lower().lstrip(".")
    if ft not in SUPPORTED_FORMATS:
        shown = f".{ft}" if ft else "(no extension)"
        raise MeshError(
            field,
            f"unsupported mesh format {shown} for {path.name}; "
            f"supported: {', '.join(SUPPORTED_FORMATS)}",
        )
    return _FILE_TYPE_ALIASES.get(ft, ft)


def _read_scene(path: Path, ft: str, field: str, refs: References):
    """(trimesh Scene, glTF document or None). glTF files go through trimesh with each
    mesh tagged `extras.tsuya_mesh = index` in a copy of the JSON. Every file the mesh
    names is read through `refs`."""
    import trimesh

    doc = None
    try:
        if ft not in ("gltf", "glb"):
            with open(path, "rb") as fh:
                scene = trimesh.load(
                    fh, file_type=ft, resolver=refs.resolver(), force="scene", process=False
                )
            refs.check()
            return scene, None
        doc = read_document(path, ft, field, refs)
        tagged = json_copy = dict(doc.json)
        json_copy["meshes"] = [
            {
                **m,
                "extras": {
                    **(m.get("extras") if isinstance(m.get("extras"), dict) else {}),
                    "tsuya_mesh": i,
                },
            }
            for i, m in enumerate(doc.list("meshes"))
        ]
        if ft == "glb":
            data = join_glb(tagged, split_glb(path.read_bytes(), path.name, field)[1])
        else:
            data = json.dumps(tagged).encode("utf-8")
        scene = trimesh.load(
            io.BytesIO(data), file_type=ft, resolver=refs.resolver(), force="scene", process=False
        )
        refs.check()
        return scene, doc
    except MeshError:
        raise
    except Exception as exc:  # trimesh raises anything from ValueError to KeyError
        refs.check()  # a refusal it turned into an error of its own
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise MeshError(field, f"cannot read {path.name} as {ft}: {reason[:300]}") from exc


def load_mesh(
    path,
    *,
    field: str = "mesh.path",
    file_type: str | None = None,
    normals: str = "auto",
    max_triangles: int = 5_000_000,
    turn: float | str = "auto",
    refs: References | None = None,
) -> MeshData:
    """Load a mesh file into one flat `MeshData` (see the module docstring).

    path: OBJ/PLY/STL/OFF/glTF/GLB/VRM file; file_type overrides the extension;
    normals: "auto" (file normals where valid) or "recompute"; turn: degrees about +Y,
    or "auto" (180 for VRM 0.x, which faces -Z; 0 otherwise); refs: how the files it
    names are read (default: beside it, anywhere; `References(root=...)` confines them to a
    folder, as the service does for uploads); raises MeshError(field,
    reason) for missing/unreadable files, no triangles, non-finite positions,
    out-of-range faces, more than max_triangles triangles, broken materials (an alpha
    cutoff outside [0, 1], a texture that is not there) and broken humanoid bones.
    """
    if normals not in ("auto", "recompute"):
        raise MeshError("mesh.normals", f"must be 'auto' or 'recompute', got {normals!r}")
    path = Path(os.fspath(path))
    if not path.exists():
        raise MeshError(field, f"file not found: {path}")
    if not path.is_file():
        raise MeshError(field, f"not a file: {path}")
    ft = _resolve_type(path, file_type, field)
    scene, doc = _read_scene(path, ft, field, refs or References(path, field=field))
    vrm_version = vrm_io.version(doc) if doc is not None else None
    mats: _PrimitiveMaterials | _FileMaterials
    if doc is not None:
        mats = _PrimitiveMaterials(doc, scene, GltfMaterials(doc, vrm_version))
    else:
        mats = _FileMaterials()
    parts = _collect_parts(scene, field, ft, mats)
    total = sum(len(p.faces) for p in parts)
    if total > max_triangles:
        raise MeshError(field, f"{total} triangles is more than the limit of {max_triangles}")

    pos_list, nrm_list, face_list, groups, sources = [], [], [], {}, []
    v_off = f_off = 0
    for p in parts:
        if p.source is not None:
            sources.append(PartSource(*p.source[:3], v_off, p.source[3], p.material))
        fn = _face_normals(p.positions, p.faces)
        computed = _compute_normals(p.positions, p.faces, fn)
        nrm_list.append(_final_normals(p, normals, computed, fn))
        pos_list.append(p.positions)
        face_list.append(p.faces + v_off)
        groups[p.name] = np.arange(f_off, f_off + len(p.faces), dtype=np.int64)
        v_off += len(p.positions)
        f_off += len(p.faces)
    deg = vrm_io.facing_turn(vrm_version) if turn == "auto" else float(turn)
    positions = np.ascontiguousarray(vrm_io.turn_y(np.concatenate(pos_list), deg), dtype=np.float64)
    faces = np.concatenate(face_list).astype(np.uint32)
    nrm = vrm_io.turn_y(np.concatenate(nrm_list), deg)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    nrm = nrm.astype(np.float32)
    face_material = np.concatenate([np.full(len(p.faces), p.material, np.int32) for p in parts])
    uv0 = None
    if any(p.uv is not None for p in parts):
        uv0 = np.concatenate(
            [p.uv if p.uv is not None else np.zeros((len(p.positions), 2)) for p in parts]
        ).astype(np.float32)
    bones: dict[str, np.ndarray] = {}
    info = None
    if vrm_version is not None:
        world = doc.node_world()
        bones = {
            b: vrm_io.turn_y(p[None], deg)[0]
            for b, p in vrm_io.bone_positions(doc, vrm_version, world).items()
        }
        meta, raw = vrm_io.meta(doc, vrm_version)
        info = vrm_io.VrmInfo(vrm_version, meta, raw)

    colors = None
    if any(p.colors is not None for p in parts):
        colors = np.concatenate(
            [p.colors if p.colors is not None else np.ones((len(p.positions), 4)) for p in parts]
        ).astype(np.float32)

    return MeshData(
        positions=positions,
        normals=nrm,
        faces=faces,
        colors=colors,
        groups=groups,
        source=str(path),
        materials=list(mats.materials),
        face_material=face_material,
        uv0=uv0,
        textures=list(mats.textures),
        turn=deg,
        bones=bones,
        vrm=info,
        sources=sources,
    )
