"""A glTF's node tree, skins and per-vertex skin and morph data, as posing needs them.

trimesh gives the triangles of every primitive, transformed by their node, and nothing of
the skin. `io.meshes.load_mesh` records, for every part it keeps, where its vertices came
from (`PartSource`: the glTF mesh, primitive and node, and which of the primitive's
vertices it kept, in order: trimesh keeps the accessors' order and `load_mesh` drops only
unreferenced vertices). Here those vertices are read again from the accessors: the bind
positions (POSITION), the joints and weights (every JOINTS_n / WEIGHTS_n set) and the
morph target deltas (POSITION, NORMAL) of the same vertices, in the same order.

Checks (MeshError, naming the file and the JSON path): a skin's joints and inverse bind
matrices, JOINTS values within the skin's joint list ("a skin with missing joints"), and
finite, non-negative weights.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import MeshError
from ..method.rotation import quat_matrix, rotation_part
from . import accessors
from .gltf import GltfDocument


@dataclass(frozen=True)
class PartSource:
    """Where a part of a MeshData came from: glTF `mesh`, its `primitive` (index in
    meshes[mesh].primitives), the `node` that draws it, the part's first vertex in the
    MeshData (`start`), the primitive's vertex indices it kept, in order (`vertices`),
    and its material (index into MeshData.materials)."""

    mesh: int
    primitive: int
    node: int
    start: int
    vertices: np.ndarray
    material: int = 0


@dataclass
class Skin:
    """joints (J,) node indices; inverse_bind (J, 4, 4) float64."""

    joints: np.ndarray
    inverse_bind: np.ndarray


@dataclass
class Rig:
    """A node tree split for posing: each node's rest translation (n, 3), rotation (n, 3,
    3) and the rest of its linear part, `stretch` (n, 3, 3) (the scale; a `matrix` node's
    polar factor), so that local = T . R . stretch; parent (n,) (-1: a root); the rest
    world matrices (n, 4, 4); node_mesh, node_skin (n,) (-1: none); the skins."""

    translation: np.ndarray
    rotation: np.ndarray
    stretch: np.ndarray
    parent: np.ndarray
    world: np.ndarray
    node_mesh: np.ndarray
    node_skin: np.ndarray
    skins: list[Skin]

    def local(self, rotation: dict[int, np.ndarray], translation: dict[int, np.ndarray]):
        """(n, 4, 4) local matrices with some nodes' rotations and translations replaced."""
        n = len(self.parent)
        r = self.rotation.copy()
        t = self.translation.copy()
        for i, m in rotation.items():
            r[i] = m
        for i, v in translation.items():
            t[i] = v
        out = np.zeros((n, 4, 4))
        out[:, :3, :3] = r @ self.stretch
        out[:, :3, 3] = t
        out[:, 3, 3] = 1.0
        return out


def _fail(doc: GltfDocument, reason: str) -> MeshError:
    return MeshError(doc.field, f"{doc.path.name}: {reason}")


def read_rig(doc: GltfDocument) -> Rig:
    """The document's node tree and skins (glTF 2.0 "Nodes and Hierarchy", "Skins")."""
    nodes = doc.list("nodes")
    world = np.asarray(doc.node_world(), dtype=np.float64).reshape(-1, 4, 4)  # checks the tree
    n = len(nodes)
    parent = np.full(n, -1, np.int64)
    for i, nd in enumerate(nodes):
        for c in nd.get("children", []) or []:
            parent[c] = i
    t = np.zeros((n, 3))
    r = np.tile(np.eye(3), (n, 1, 1))
    st = np.tile(np.eye(3), (n, 1, 1))
    for i, nd in enumerate(nodes):
        if "matrix" in nd:
            m = np.asarray(nd["matrix"], dtype=np.float64).reshape(4, 4).T
            t[i] = m[:3, 3]
            r[i] = rotation_part(m[:3, :3])
            st[i] = r[i].T @ m[:3, :3]
        else:
            t[i] = nd.get("translation", (0.0, 0.0, 0.0))
            r[i] = quat_matrix(nd.get("rotation", (0.0, 0.0, 0.0, 1.0)))
            st[i] = np.diag(np.asarray(nd.get("scale", (1.0, 1.0, 1.0)), dtype=np.float64))
    node_mesh = np.array([nd.get("mesh", -1) for nd in nodes], np.int64).reshape(n)
    node_skin = np.array([nd.get("skin", -1) for nd in nodes], np.int64).reshape(n)
    skins = []
    for k, sk in enumerate(doc.list("skins")):
        where = f"skins[{k}]"
        joints = np.asarray(sk.get("joints", []), dtype=np.int64).reshape(-1)
        bad = joints[(joints < 0) | (joints >= n)]
        if len(joints) == 0 or len(bad):
            what = f"names nodes {bad.tolist()[:5]}" if len(bad) else "has no joints"
            raise _fail(doc, f"{where}.joints {what}; the file has nodes 0..{n - 1}")
        if "inverseBindMatrices" in sk:
            ibm = accessors.matrices(doc, sk["inverseBindMatrices"], f"{where}.inverseBindMatrices")
            if len(ibm) < len(joints):
                raise _fail(
                    doc, f"{where}: {len(ibm)} inverse bind matrices for {len(joints)} joints"
                )
            ibm = ibm[: len(joints)]
            if not np.isfinite(ibm).all():
                raise _fail(doc, f"{where}.inverseBindMatrices are not finite")
        else:
            ibm = np.tile(np.eye(4), (len(joints), 1, 1))
        skins.append(Skin(joints, ibm))
    for j in np.flatnonzero(node_skin >= 0):
        if node_skin[j] >= len(skins):
            raise _fail(doc, f"nodes[{j}].skin names skin {int(node_skin[j])}, which is not there")
    return Rig(t, r, st, parent, world, node_mesh, node_skin, skins)


@dataclass
class PartData:
    """The glTF attributes of a part's vertices (k of them): bind positions (k, 3);
    skin: index into Rig.skins (-1: not skinned); joints (k, s) indices into that skin's
    joints and weights (k, s) as stored (s = 0: not skinned); morph deltas of positions
    and normals (t, k, 3) (normals None where no target has them)."""

    positions: np.ndarray
    skin: int
    joints: np.ndarray
    weights: np.ndarray
    position_deltas: np.ndarray
    normal_deltas: np.ndarray | None


def part_data(doc: GltfDocument, src: PartSource, rig: Rig) -> PartData:
    """Read the accessors of `src`'s vertices (see the module docstring)."""
    prim = doc.list("meshes")[src.mesh]["primitives"][src.primitive]
    where = f"meshes[{src.mesh}].primitives[{src.primitive}]"
    attrs = prim.get("attributes", {})
    v = src.vertices
    pos = accessors.read(doc, attrs.get("POSITION"), f"{where}.attributes.POSITION")
    n_all = len(pos)
    if len(v) and v.max() >= n_all:
        raise _fail(doc, f"{where}: POSITION has {n_all} vertices, fewer than trimesh read")
    joints, weights = np.zeros((len(v), 0), np.int64), np.zeros((len(v), 0))
    skin = int(rig.node_skin[src.node])
    sets = sorted(int(k[7:]) for k in attrs if k.startswith("JOINTS_") and k[7:].isdigit())
    if skin >= 0 and sets:
        sk = rig.skins[skin]
        js, ws = [], []
        for s in sets:
            jw = f"{where}.attributes.JOINTS_{s}"
            ww = f"{where}.attributes.WEIGHTS_{s}"
            if f"WEIGHTS_{s}" not in attrs:
                raise _fail(doc, f"{where} has JOINTS_{s} but no WEIGHTS_{s}")
            j = accessors.read(doc, attrs[f"JOINTS_{s}"], jw, floats=False)
            w = accessors.read(doc, attrs[f"WEIGHTS_{s}"], ww)
            if len(j) != n_all or len(w) != n_all or j.shape != w.shape:
                raise _fail(doc, f"{where}: JOINTS_{s} and WEIGHTS_{s} do not match POSITION")
            j, w = j[v], w[v]
            bad_w = ~np.isfinite(w) | (w < 0)
            if bad_w.any():
                raise _fail(
                    doc,
                    f"{ww} has {int(bad_w.any(axis=1).sum())} vertices with NaN, infinite or "
                    "negative skin weights",
                )
            missing = (j < 0) | (j >= len(sk.joints))
            missing &= w > 0
            if missing.any():
                k = int(j[missing].max())
                raise _fail(
                    doc,
                    f"{jw} names joint {k}, but skins[{skin}] has only {len(sk.joints)} joints "
                    f"(a skin with missing joints: {int(missing.any(axis=1).sum())} vertices)",
                )
            js.append(np.where(w > 0, j, 0))
            ws.append(w)
        joints, weights = np.concatenate(js, axis=1), np.concatenate(ws, axis=1)
    targets = prim.get("targets", []) or []
    dp = np.zeros((len(targets), len(v), 3))
    dn = None
    for t, tg in enumerate(targets):
        tw = f"{where}.targets[{t}]"
        if "POSITION" in tg:
            d = accessors.read(doc, tg["POSITION"], f"{tw}.POSITION")
            if len(d) != n_all:
                raise _fail(doc, f"{tw}.POSITION has {len(d)} deltas for {n_all} vertices")
            dp[t] = d[v]
        if "NORMAL" in tg:
            d = accessors.read(doc, tg["NORMAL"], f"{tw}.NORMAL")
            if len(d) != n_all:
                raise _fail(doc, f"{tw}.NORMAL has {len(d)} deltas for {n_all} vertices")
            dn = np.zeros((len(targets), len(v), 3)) if dn is None else dn
            dn[t] = d[v]
    if not (np.isfinite(dp).all() and (dn is None or np.isfinite(dn).all())):
        raise _fail(doc, f"{where}: a morph target has non-finite deltas")
    return PartData(pos[v], skin if weights.shape[1] else -1, joints, weights, dp, dn)


def morph_count(doc: GltfDocument, mesh: int) -> int:
    """How many morph targets mesh `mesh` has (its first primitive's)."""
    prims = doc.list("meshes")[mesh].get("primitives", []) or [{}]
    return len(prims[0].get("targets", []) or [])
