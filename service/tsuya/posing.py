"""Posing an avatar where its mesh is loaded: the job's `pose`, `expressions` and
`look_at` applied to the file's own skin, morph targets and lookAt.

`scene.load_job_mesh` calls `pose_mesh` when the job asks for any of them
(`JobSpec.is_posed`); otherwise none of this runs and the mesh is drawn as stored. The
posed `MeshData` has the posed positions, normals and humanoid bones, so everything after
it (pieces and masks, proxies and their `center: "head"`, the framing, outlines, the
editor's pick, `tsuya inspect --sheet --pose`, the float64 reference) sees the posed
avatar. What stays as it was: the faces and their order, the parts, the pieces' ids (the
rest pose's, so a mask names the same faces posed or not; their bounds are the posed
ones) and whether the mesh is closed.

The steps (each in its module):

1. the asked normalised bone rotations (method/humanoid.py): the preset, or the .vrma at
   its time (io/vrma.py), with `pose.bones` on top; onto the file's bones by its VRM
   version's convention, a missing optional bone's rotation carried to its children;
2. the node tree posed (method/skinning.py `world_matrices`);
3. the gaze: yaw and pitch from `look_at` (a target, the first frame's camera, or given),
   else from the .vrma's lookAt; through the file's lookAt: the eye bones (then the tree
   again) or the look expressions;
4. the expressions (io/expressions.py, method/expressions.py): the job's weights over the
   .vrma's, the override rules, then the morph weights and material values;
5. each part's vertices read again from the file (io/rig.py), morphed, skinned (or moved
   with their node, when not skinned), turned as the mesh was.

The bind normals are the loaded mesh's (the file's where valid, else computed: see
io/meshes.py) taken back through the part's node; morph normal deltas are added to them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from .errors import SpecError
from .io import accessors
from .io import vrm as vrm_io
from .io.expressions import Avatar, LookAt, read_avatar
from .io.gltf import GltfDocument, read_document
from .io.materials import apply_texture_transform
from .io.meshes import MeshData
from .io.references import References
from .io.rig import PartData, PartSource, Rig, part_data, read_rig
from .io.vrma import VrmaPose, read_vrma
from .method import expressions as ex
from .method import humanoid as hu
from .method.rotation import fixed_xyz, quat_matrix, rotation_part
from .method.skinning import (
    blend,
    joint_matrices,
    morph,
    normalized_weights,
    transform_normals,
    unit,
    world_matrices,
)
from .spec import JobSpec, LookAtSpec, PoseSpec


@dataclass(frozen=True)
class PoseRequest:
    """What to pose: the job's pose, expressions and look_at, the .vrma's path, and for
    `look_at: "camera"` a function giving the camera position for a (posed) mesh."""

    pose: PoseSpec
    expressions: dict[str, float]
    look_at: LookAtSpec | Literal["camera"] | None = None
    vrma: Path | None = None
    camera: Callable[[MeshData], np.ndarray] | None = None


def request(
    spec: JobSpec, vrma: Path | None, camera: Callable[[MeshData], np.ndarray] | None = None
) -> PoseRequest:
    """The PoseRequest of a job spec."""
    return PoseRequest(spec.pose_spec(), dict(spec.expressions), spec.look_at, vrma, camera)


def _file_type(path: Path) -> str:
    return "gltf" if path.suffix.lower() == ".gltf" else "glb"


def _turn(p: np.ndarray, deg: float) -> np.ndarray:
    return vrm_io.turn_y(p, deg)


class _Posing:
    """One pose_mesh call's state: the document, its rig and the avatar's face."""

    def __init__(self, mesh: MeshData, req: PoseRequest, refs: References | None = None):
        self.mesh, self.req = mesh, req
        root = refs.root if refs is not None else None
        self.vrma_refs = (
            References(req.vrma, root=root, field="pose.vrma") if root and req.vrma else None
        )
        self.name = Path(mesh.source).name
        if not mesh.sources or mesh.vrm is None:
            what = (
                "pose"
                if not req.pose.is_rest()
                else "expressions"
                if req.expressions
                else "look_at"
            )
            raise SpecError(what, f"{self.name} is not a VRM: posing needs its humanoid bones")
        self.version = mesh.vrm.version
        src = Path(mesh.source)
        self.doc: GltfDocument = read_document(src, _file_type(src), refs=refs)
        self.rig: Rig = read_rig(self.doc)
        self.avatar: Avatar = read_avatar(self.doc, self.version)
        self.file_bones = vrm_io.bone_nodes(self.doc, self.version)  # file names -> node
        self.bones = hu.v1_names(self.file_bones, self.version)  # VRM 1.0 names -> node
        self.record: dict[str, Any] = {}
        self._parts: dict[tuple[int, int, int, int], PartData] = {}

    # ------------------------------------------------------------ 1. rotations
    def rotations(self) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray], VrmaPose | None]:
        """(node -> local rotation, node -> local translation, vrma pose or None)."""
        pose = self.req.pose
        asked: dict[str, np.ndarray] = dict(hu.PRESETS[pose.preset])
        source = dict.fromkeys(asked, "pose.preset")
        vp = None
        if pose.vrma is not None:
            vp = read_vrma(self._vrma(), pose.time, refs=self.vrma_refs)
            asked = dict(vp.rotations)
            source = dict.fromkeys(asked, "pose.vrma")
        for b, turn in pose.bones.items():
            asked[b] = (
                quat_matrix(turn.quaternion)
                if turn.quaternion
                else fixed_xyz(turn.x, turn.y, turn.z)
            )
            source[b] = f"pose.bones.{b}"
        if self.req.look_at is not None:
            for b in hu.EYES:
                if b in pose.bones:
                    raise SpecError("look_at", f"pose.bones.{b} already turns that eye: give one")
        onto, lost = hu.carried(asked, self.bones)
        for b in lost:
            if np.abs(asked[b] - np.eye(3)).max() > 1e-9:  # a rotation, not float noise
                raise SpecError(
                    source[b],
                    f"{self.name} has no {b} bone (nor one below it) to turn: "
                    + (f"{self._vrma().name} " if source[b] == "pose.vrma" else "")
                    + f"needs bones it lacks ({b})",
                )
        rig = self.rig
        rot: dict[int, np.ndarray] = {}
        for b, n in onto.items():
            node = self.bones[b]
            p = (
                rotation_part(rig.world[rig.parent[node]][:3, :3])
                if rig.parent[node] >= 0
                else np.eye(3)
            )
            rot[node] = hu.raw_local(hu.to_file(n, self.version), p, rig.rotation[node])
        trans: dict[int, np.ndarray] = {}
        if vp is not None and vp.hips is not None and "hips" in self.bones:
            node = self.bones["hips"]
            rest_y = rig.world[node][1, 3]
            # hips at the floor (a file's rest of 0) cannot scale the hips' motion
            scale = rest_y / vp.rest_hips_y if abs(vp.rest_hips_y) > 1e-6 else 1.0
            pw = hu.to_file_point(vp.hips * scale, self.version)
            par = rig.world[rig.parent[node]] if rig.parent[node] >= 0 else np.eye(4)
            trans[node] = (np.linalg.inv(par) @ np.append(pw, 1.0))[:3]
        self.record["pose"] = (
            {"vrma": self._vrma().name, "time": pose.time} if pose.vrma is not None else pose.preset
        )
        if pose.bones:
            self.record["bones"] = sorted(pose.bones)
        return rot, trans, vp

    def _vrma(self) -> Path:
        """The .vrma file `pose.vrma` names (the job resolves it)."""
        if self.req.vrma is None:
            raise SpecError("pose.vrma", "no .vrma file was resolved for this pose")
        return self.req.vrma

    # ------------------------------------------------------------ 3. gaze
    def gaze(self, world: np.ndarray, vp: VrmaPose | None) -> tuple[float, float] | None:
        """(yaw, pitch) degrees the eyes turn by, or None (no gaze asked)."""
        la = self.req.look_at
        if la is None:
            return vp.look_at if vp is not None else None
        if isinstance(la, LookAtSpec) and la.target is None:
            return float(la.yaw or 0.0), float(la.pitch or 0.0)
        if isinstance(la, str):  # "camera"
            if self.req.camera is None:
                raise SpecError("look_at", "camera needs a job's camera (not available here)")
            target = np.asarray(self.req.camera(self._deformed(world, {})), dtype=np.float64)
        else:
            target = np.asarray(la.target, dtype=np.float64)
        return self.yaw_pitch(world, _turn(target[None], -self.mesh.turn)[0])

    def yaw_pitch(self, world: np.ndarray, target: np.ndarray) -> tuple[float, float]:
        """Yaw and pitch toward a file-frame `target` in the lookAt space (lookAt.md: the
        head, offset by offsetFromHeadBone, with its rest world rotation taken out)."""
        look = self._look_at("look_at")
        head = self.bones["head"]
        h = world[head]
        origin = (h @ np.append(look.offset, 1.0))[:3]
        space = rotation_part(h[:3, :3]) @ rotation_part(self.rig.world[head][:3, :3]).T
        d = space.T @ (target - origin)
        return hu.yaw_pitch_toward(hu.to_file_point(d, self.version))

    def _look_at(self, field: str) -> LookAt:
        look = self.avatar.look_at
        if look is None:
            raise SpecError(field, f"{self.name} has no lookAt (no eye gaze to turn)")
        return look

    # ------------------------------------------------------------ 4. expressions
    def weights(self, vp: VrmaPose | None, look_weights: dict[str, float]) -> dict[str, float]:
        """Applied weight of every expression of the file."""
        exprs = self.avatar.expressions
        values: dict[str, float] = {}
        if vp is not None:
            values.update({n: w for n, w in vp.expressions.items() if n in exprs})
            ignored = sorted(n for n in vp.expressions if n not in exprs)
            if ignored:
                self.record["vrma_expressions_ignored"] = ignored
        for name, w in self.req.expressions.items():
            n = ex.preset_name(name)
            field = f"expressions.{name}"
            if n not in exprs:
                have = ", ".join(sorted(exprs)) or "none"
                raise SpecError(field, f"{self.name} has no expression {name!r}; it has: {have}")
            if n in look_weights:
                raise SpecError(field, f"set by look_at on {self.name} (its lookAt is expressions)")
            if n in self.avatar.problems and w > 0:
                raise SpecError(field, f"{self.name}: {self.avatar.problems[n]}")
            values[n] = float(w)
        values.update(look_weights)
        for n, problem in self.avatar.problems.items():
            if values.get(n, 0.0) > 0:
                raise SpecError("expressions", f"{self.name}: {problem}")
        applied = ex.applied(exprs, values)
        shown = {n: round(w, 6) for n, w in applied.items() if w > 0}
        if shown or self.req.expressions:
            self.record["expressions"] = shown
        return applied

    # ------------------------------------------------------------ 5. vertices
    def _deformed(self, world: np.ndarray, morph_w: dict[tuple[int, int], float]) -> MeshData:
        """The mesh with every part's vertices morphed and moved by `world` (positions,
        normals, bones; the rest as loaded)."""
        mesh, rig = self.mesh, self.rig
        pos = mesh.positions.copy()
        nrm = mesh.normals.astype(np.float64)
        rest_n = _turn(nrm, -mesh.turn)
        mats: dict[int, np.ndarray] = {}
        for src in mesh.sources:
            data = self._data(src)
            sl = slice(src.start, src.start + len(src.vertices))
            n_t = len(data.position_deltas)
            w = np.zeros(n_t)
            for (node, idx), v in morph_w.items():
                if node == src.node and idx < n_t:
                    w[idx] += v
            p = morph(data.positions, data.position_deltas, w)
            n_bind = unit(rest_n[sl] @ rig.world[src.node][:3, :3], rest_n[sl])
            if data.normal_deltas is not None and w.any():
                n_bind = unit(morph(n_bind, data.normal_deltas, w), n_bind)
            if data.skin >= 0:
                if data.skin not in mats:
                    sk = rig.skins[data.skin]
                    mats[data.skin] = joint_matrices(world, sk.joints, sk.inverse_bind)
                wn, empty = normalized_weights(data.weights)
                p2, n2 = blend(p, n_bind, data.joints, wn, mats[data.skin])
                if empty.any():  # weights summing to 0: they follow their node
                    m = world[src.node]
                    p2[empty] = p[empty] @ m[:3, :3].T + m[:3, 3]
                    n2[empty] = transform_normals(
                        np.broadcast_to(m[:3, :3], (int(empty.sum()), 3, 3)), n_bind[empty]
                    )
            else:
                m = world[src.node]
                p2 = p @ m[:3, :3].T + m[:3, 3]
                n2 = transform_normals(np.broadcast_to(m[:3, :3], (len(p), 3, 3)), n_bind)
            pos[sl] = _turn(p2, mesh.turn)
            nrm[sl] = _turn(n2, mesh.turn)
        if not np.isfinite(pos).all():
            raise SpecError("pose", f"posing {self.name} gives non-finite positions")
        bones = {
            b: _turn(world[node][:3, 3][None], mesh.turn)[0] for b, node in self.file_bones.items()
        }
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        return replace(
            mesh, positions=np.ascontiguousarray(pos), normals=nrm.astype(np.float32), bones=bones
        )

    def _data(self, src: PartSource) -> PartData:
        key = (src.mesh, src.primitive, src.node, src.start)
        if key not in self._parts:
            self._parts[key] = part_data(self.doc, src, self.rig)
        return self._parts[key]

    # ------------------------------------------------------------ materials
    def materials(self, posed: MeshData, applied: dict[str, float]) -> MeshData:
        """Material colour and texture transform binds applied (copies of the materials)."""
        exprs = self.avatar.expressions
        if not any((e.colors or e.uvs) and applied.get(n, 0) > 0 for n, e in exprs.items()):
            return posed
        ours = self._material_map()
        mats = list(posed.materials)

        def base(m: int, kind: str) -> tuple[float, ...]:
            mt = mats[ours[m]] if m in ours else None
            if mt is None:
                return (0.0, 0.0, 0.0, 1.0)
            if kind == "color":
                return mt.base_factor
            if kind in ("shadeColor", "outlineColor") and mt.mtoon is not None:
                c = mt.mtoon.shade_color if kind == "shadeColor" else mt.mtoon.outline_color
                return (*c, 1.0)
            return (0.0, 0.0, 0.0, 1.0)

        ignored: set[str] = set()
        for (m, kind), v in ex.material_colors(exprs, applied, base).items():
            if m not in ours:
                continue
            i = ours[m]
            mt = mats[i]
            if kind == "color":
                mats[i] = replace(
                    mt, base_factor=(float(v[0]), float(v[1]), float(v[2]), float(v[3]))
                )
            elif kind in ("shadeColor", "outlineColor") and mt.mtoon is not None:
                c3 = (float(v[0]), float(v[1]), float(v[2]))
                mtoon = (
                    replace(mt.mtoon, shade_color=c3)
                    if kind == "shadeColor"
                    else replace(mt.mtoon, outline_color=c3)
                )
                mats[i] = replace(mt, mtoon=mtoon)
            else:
                ignored.add(kind)
        if ignored:
            self.record["material_binds_ignored"] = sorted(ignored)

        def uv_base(m: int) -> tuple[npt.ArrayLike, npt.ArrayLike]:
            tt = mats[ours[m]].texture_transform if m in ours else None
            tt = tt or {"scale": (1.0, 1.0), "offset": (0.0, 0.0)}
            return tt["scale"], tt["offset"]

        uv0 = posed.uv0
        moved = ex.uv_transforms(exprs, applied, uv_base)
        if moved and uv0 is not None:
            uv0 = uv0.copy()
            for src in self.mesh.sources:
                prim = self.doc.list("meshes")[src.mesh]["primitives"][src.primitive]
                if prim.get("material") not in moved or "TEXCOORD_0" not in prim.get(
                    "attributes", {}
                ):
                    continue
                raw = accessors.read(self.doc, prim["attributes"]["TEXCOORD_0"])[src.vertices, :2]
                gl = np.stack([raw[:, 0], 1.0 - raw[:, 1]], axis=1)
                s, o = moved[prim["material"]]
                old = mats[ours[prim["material"]]].texture_transform or {}
                tt = {"scale": tuple(s), "offset": tuple(o), "rotation": old.get("rotation", 0.0)}
                sl = slice(src.start, src.start + len(src.vertices))
                uv0[sl] = apply_texture_transform(gl, tt).astype(np.float32)
        return replace(posed, materials=mats, uv0=uv0)

    def _material_map(self) -> dict[int, int]:
        """glTF material index -> index into the mesh's materials."""
        meshes = self.doc.list("meshes")
        out: dict[int, int] = {}
        for src in self.mesh.sources:
            m = meshes[src.mesh]["primitives"][src.primitive].get("material")
            if isinstance(m, int):
                out[m] = src.material
        return out


def pose_mesh(mesh: MeshData, req: PoseRequest, refs: References | None = None) -> MeshData:
    """`mesh` posed as `req` asks (see the module docstring); the file's buffers are read
    again through `refs` (the load's: confined in the service). Raises SpecError naming
    the job field (pose, pose.vrma, pose.time, pose.bones.X, expressions.X, look_at) or
    MeshError for a broken skin."""
    ps = _Posing(mesh, req, refs)
    rot, trans, vp = ps.rotations()
    world = world_matrices(ps.rig.local(rot, trans), ps.rig.parent)
    look_w: dict[str, float] = {}
    gaze = ps.gaze(world, vp)
    if gaze is not None:
        look = ps._look_at("look_at" if req.look_at is not None else "pose.vrma")
        yaw, pitch = gaze
        ps.record["look_at"] = {"type": look.kind, "yaw": round(yaw, 6), "pitch": round(pitch, 6)}
        if look.kind == "bone":
            missing = [b for b in hu.EYES if b not in ps.bones]
            if missing:
                raise SpecError("look_at", f"{ps.name} has no {' or '.join(missing)} bone")
            for b, n in hu.eye_rotations(yaw, pitch, look.maps).items():
                node = ps.bones[b]
                par = ps.rig.parent[node]
                # a local rotation: it turns with the (posed) head, as three-vrm's
                # VRMLookAtBoneApplier sets it from the rest parent's world rotation
                p = rotation_part(ps.rig.world[par][:3, :3]) if par >= 0 else np.eye(3)
                rot[node] = hu.raw_local(hu.to_file(n, ps.version), p, ps.rig.rotation[node])
            world = world_matrices(ps.rig.local(rot, trans), ps.rig.parent)
        else:
            look_w = {
                n: min(max(w, 0.0), 1.0)
                for n, w in hu.look_expressions(yaw, pitch, look.maps).items()
            }
    applied = ps.weights(vp, look_w)
    posed = ps._deformed(world, ex.morph_weights(ps.avatar.expressions, applied))
    posed = ps.materials(posed, applied)
    rest_pieces = mesh.pieces
    posed.pieces = rest_pieces.moved(posed.positions, posed.faces)
    posed.closed = mesh.closed
    posed.posed = ps.record
    return posed
