"""One resolved scene: what every frame of a job shares, built once, in one place.

`build_scene` loads (or takes) the mesh and resolves everything the job says about it:
the framing, the base colour source, the shading of each material (`cel.source`,
`outline`), and each highlight layer's textures, mask and pseudo-normal centre. Every
check that can reject the input runs here, before anything reaches the GPU, and errors
name the field. Aimed keys and pins are solved here too (tsuya.aim.resolve: `Scene.paths`,
the layers' key paths to render from). The batch and the previews and editor
(`tsuya.rendering`), the bench and `tsuya inspect` use it; the GPU side (rendering.gpu,
gl/shade.py) only uploads what it holds.

Masks (`spec.Mask`): the union of the faces selected by materials, parts (`groups` is the
old name), pieces and regions of pieces (io/pieces.py) and face ranges, less `exclude`,
times the mask texture where one is given (sampled with the mesh's own UVs,
`MeshData.uv0`).

Picking: `Scene.piece_at` answers which piece a pixel shows by casting the pixel's ray
(the camera math of method/frame.py) through the mesh on the CPU, with the frame pass's
rules: alpha-cut texels and the back faces of single-sided materials let the ray through.
A ray cast needs no GL context and no extra render target, and the service can answer
a click from any thread.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Literal

import numpy as np

from .aim import Target
from .aim import resolve as resolve_aims
from .camera import make_camera
from .errors import SpecError
from .framing import Fit
from .framing import fit as frame_fit
from .io.images import read_image
from .io.materials import Material, TextureData
from .io.meshes import MeshData, load_mesh
from .io.pieces import region_at, split_piece
from .io.references import References
from .method.aim import closest_face
from .method.frame import Camera, Cel, Frame, Layer
from .method.keys import HighlightPath, Placement
from .method.latlong import Environment
from .method.material import MaterialShade, Outline, Texture
from .method.proxies import Proxy, fit_proxy
from .method.reference import SurfaceCaster
from .posing import pose_mesh, request
from .sequence import frames
from .spec import CelSpec, FaceSelect, HighlightLayer, Job, Mask, OutlineSpec, PieceRegion


@dataclass
class SceneLayer:
    """A highlight layer resolved against the mesh. highlight, background: (H, W, 4)
    float32 linear premultiplied images (background None: the constant colour);
    face_mask (m,) bool or None (every face); mask_image (H, W, 1) float32 or None;
    proxy: its pseudo-normal proxy (method/proxies.py, `auto` parts fitted to the masked
    faces); center (3,) float64: the proxy's centre (a capsule's segment midpoint), and
    what it came from ("auto", "point", "bone:<name>")."""

    spec: HighlightLayer
    field: str
    highlight: np.ndarray
    background: np.ndarray | None
    face_mask: np.ndarray | None
    mask_image: np.ndarray | None
    center: np.ndarray
    center_from: str
    proxy: Proxy | None = None


@dataclass
class Scene:
    """A job resolved against its mesh (see the module docstring). shading: one
    `MaterialShade` per mesh material (the index is the material's); cel_source:
    "material" or "job"; base: the resolved `cel.base`."""

    job: Job
    mesh: MeshData
    fit: Fit
    base: str
    cel_source: str
    shading: list[MaterialShade]
    layers: list[SceneLayer]
    materials: list[Material] = field(default_factory=list)
    # the layers' key paths with aimed keys solved and pins found (tsuya.aim.resolve):
    # render from these, not job.paths; pins: a Target per pinned layer (else None);
    # aims: what was solved, per layer (None where nothing was), for the manifest
    paths: list[HighlightPath] = field(default_factory=list)
    pins: list[Target | None] = field(default_factory=list)
    aims: list[dict[str, Any] | None] = field(default_factory=list)
    _seen_by: tuple[tuple[object, ...], SurfaceCaster] | None = field(
        default=None, repr=False, compare=False
    )

    @cached_property
    def caster(self) -> SurfaceCaster:
        """The mesh's `SurfaceCaster` (method/reference.py) under this scene's shading,
        built once: what picking and aiming cast rays through."""
        return SurfaceCaster(self.mesh, self.shading)

    def caster_for(self, camera: Camera) -> SurfaceCaster:
        """The `SurfaceCaster` of what `camera` sees: `caster` plus the outline hulls
        for that camera where materials have outlines (the last camera's is kept)."""
        if not self.has_outlines:
            return self.caster
        key = (camera.rx, camera.ry, tuple(np.asarray(camera.target, np.float64)),
               camera.distance, camera.width, camera.height, camera.projection, camera.fov,
               camera.ortho_height)  # fmt: skip
        if self._seen_by is None or self._seen_by[0] != key:
            self._seen_by = (key, SurfaceCaster(self.mesh, self.shading, camera))
        return self._seen_by[1]

    @property
    def bones(self) -> dict[str, np.ndarray]:
        """Humanoid bone name -> (3,) float64 position (after the mesh's turn; posed
        when the job poses the avatar)."""
        return self.mesh.bones

    @property
    def has_outlines(self) -> bool:
        return any(s.outline is not None for s in self.shading)

    def record(self) -> dict[str, Any]:
        """The manifest's `mesh` entry: the file, its size, the turn, the VRM version and
        meta, the framing and the cel source."""
        m = self.mesh
        rec: dict[str, Any] = {
            "path": str(self.job.mesh_path),
            "vertices": len(m.positions),
            "faces": len(m.faces),
            "turn": {
                "degrees": m.turn,
                "axis": "+Y",
                "why": _turn_reason(m, self.job.spec.mesh.turn),
            },
            "framing": self.fit.record(),
            "cel_source": self.cel_source,
            "outlines": sorted(
                {self.materials[i].name for i, s in enumerate(self.shading) if s.outline}
            ),
        }
        if m.vrm is not None:
            rec["vrm"] = {"version": m.vrm.version, "meta": m.vrm.meta}
        if m.posed is not None:
            rec["pose"] = m.posed
        return rec

    def reference_layers(self, places: list[Placement]) -> list[Layer]:
        """The float64 reference's layers (method.frame.Layer) at `places` (one Placement
        per layer), as the GPU scene uploads them: the highlight, the background image
        times its intensity (or its colour), the footprint scaled by the keys, their
        rotation and opacity, the proxy and the face mask."""
        out = []
        for sl, pl in zip(self.layers, places):
            h = sl.spec
            bg = (
                np.asarray(sl.background, np.float64) * h.background.intensity
                if sl.background is not None
                else np.asarray(h.background.color, np.float64)
            )
            env = Environment(
                np.asarray(sl.highlight, np.float64),
                pl.footprint(h.footprint),
                pl.position,
                bg,
                rotation=pl.rotation,
                opacity=pl.opacity,
            )
            center = sl.proxy if sl.proxy is not None else sl.center
            out.append(Layer(env, center, h.gamma, h.intensity, h.lookup, h.space, sl.face_mask))
        return out

    def reference_frame(self, camera: Camera, light: np.ndarray, places: list[Placement]) -> Frame:
        """The float64 reference's Frame of one frame (a frame step's camera, light and
        placements): the first material's cel and base factor (what `render_sphere` and a
        `render_mesh` without a `Surface` shade every face with) and `reference_layers`."""
        sh = self.shading[0]
        base = (float(sh.factor[0]), float(sh.factor[1]), float(sh.factor[2]))
        return Frame(camera, light, sh.cel, base_color=base, layers=self.reference_layers(places))

    def piece_at(self, camera: Camera, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Piece ids (int64, -1 where nothing) under pixel coordinates x, y (x right, y
        down from the top-left, pixel centres at +0.5) for `camera`."""
        o, d = camera.rays(np.asarray(x, np.float64), np.asarray(y, np.float64))
        shape = np.shape(o)[:-1]
        face = self.caster.first(o.reshape(-1, 3), d.reshape(-1, 3))
        ids = np.where(face >= 0, self.mesh.pieces.face_piece[np.maximum(face, 0)], -1)
        return ids.reshape(shape).astype(np.int64)


def _turn_reason(mesh: MeshData, asked: str | float) -> str:
    if asked != "auto":
        return "mesh.turn"
    if mesh.vrm is not None:
        return "VRM 0.x faces -Z" if mesh.vrm.version == "0.x" else "VRM 1.0 faces +Z"
    if Path(mesh.source).suffix.lower() in (".gltf", ".glb"):
        return "glTF faces +Z"
    return "as stored"


class Images:
    """Images read once per scene, by path."""

    def __init__(self) -> None:
        self._cache: dict[Path, np.ndarray] = {}

    def get(self, path: Path, field: str) -> np.ndarray:
        if path not in self._cache:
            self._cache[path] = read_image(path, field=field)
        return self._cache[path]


# ---------------------------------------------------------------- masks


def _names_or_none(names: Iterable[str]) -> str:
    return ", ".join(sorted(names)) or "none"


def select_faces(sel: FaceSelect, mesh: MeshData, field: str) -> np.ndarray:
    """(m,) bool: the union of the faces `sel` names; unknown names and ids are errors
    that list the valid ones."""
    m = np.zeros(len(mesh.faces), dtype=bool)
    materials, face_mat = mesh.material_table()
    names = [mt.name for mt in materials]
    for j, n in enumerate(sel.materials):
        hit = [i for i, mn in enumerate(names) if mn == n]
        if not hit:
            raise SpecError(
                f"{field}.materials[{j}]",
                f"no material {n!r} in the mesh; it has: {_names_or_none(set(names))}",
            )
        m |= np.isin(face_mat, hit)
    for key, values in (("parts", sel.parts), ("groups", sel.groups)):
        for j, g in enumerate(values):
            if g not in mesh.groups:
                raise SpecError(
                    f"{field}.{key}" if key == "groups" else f"{field}.{key}[{j}]",
                    f"no part {g!r} in the mesh; it has: {_names_or_none(mesh.groups)}",
                )
            m[mesh.groups[g]] = True
    if sel.pieces:
        n_p = len(mesh.pieces.pieces)
        for j, p in enumerate(sel.pieces):
            if p >= n_p:
                raise SpecError(
                    f"{field}.pieces[{j}]",
                    f"no piece {p}: the mesh has pieces 0..{n_p - 1} (see `tsuya inspect`)",
                )
        m |= mesh.pieces.faces_of(sel.pieces)
    for j, r in enumerate(sel.regions):
        m |= region_faces(mesh, r, f"{field}.regions[{j}]")
    for j, (a, b) in enumerate(sel.ranges):
        if not a < b <= len(mesh.faces):
            raise SpecError(
                f"{field}.ranges[{j}]",
                f"[{a}, {b}) is not a range of the mesh's {len(mesh.faces)} faces",
            )
        m[a:b] = True
    return m


def region_faces(mesh: MeshData, r: PieceRegion, field: str) -> np.ndarray:
    """(m,) bool: the faces of a mask's piece region (spec.PieceRegion, io/pieces.py);
    an unknown piece or region is an error that lists the valid ones."""
    split = split_piece(mesh, r.piece, r.by, r.angle, r.tolerance, f"{field}.piece")
    if r.seed is not None:
        return split.faces_of(region_at(split, mesh, r.seed), len(mesh.faces))
    n = len(split.regions)
    out = np.zeros(len(mesh.faces), bool)
    for k in [r.region] if isinstance(r.region, int) else r.region or []:
        if k >= n:
            raise SpecError(
                f"{field}.region",
                f"no region {k}: piece {r.piece} split by {r.by} has regions 0..{n - 1} "
                "(see `tsuya inspect --split`)",
            )
        out |= split.faces_of(k, len(mesh.faces))
    return out


def grown_region(
    mesh: MeshData, point: np.ndarray, by: Literal["crease", "uv", "color"] = "crease",
    angle: float | None = None, tolerance: float | None = None,
) -> tuple[dict[str, Any], np.ndarray]:  # fmt: skip
    """The region grown from a click: the piece region (spec.PieceRegion, as a mask's
    `regions` entry) holding the face nearest `point` (3,) (mesh coordinates after the
    turn; the editor gets it from tsuya.aim.target_at_pixel or `Scene.piece_at`'s ray),
    and its faces, (m,) bool. What the editor calls to let a mask take part of a piece
    (the bangs of a hair cap)."""
    face, _ = closest_face(mesh.positions, mesh.faces, point)
    piece = int(mesh.pieces.face_piece[face])
    extra = {"angle": angle} if angle is not None else {}
    extra |= {"tolerance": tolerance} if tolerance is not None else {}
    seed = [float(x) for x in point]
    r = PieceRegion.model_validate({"piece": piece, "by": by, "seed": seed, **extra})
    return r.model_dump(mode="json"), region_faces(mesh, r, "region")


def layer_face_mask(mask: Mask, mesh: MeshData, field: str) -> np.ndarray | None:
    """(m,) bool faces carrying the layer, or None when only a texture masks it."""
    if not mask.selects_faces() and mask.exclude is None:
        return None
    m = select_faces(mask, mesh, field) if mask.selects_faces() else np.ones(len(mesh.faces), bool)
    if mask.exclude is not None:
        m &= ~select_faces(mask.exclude, mesh, f"{field}.exclude")
    if not m.any():
        raise SpecError(field, "the mask selects no faces")
    return m


def mask_image(mask: Mask, path: Path, field: str, mesh: MeshData) -> np.ndarray:
    """(H, W, 1) float32 in [0, 1]: the mask texture's chosen channel."""
    if mesh.uv0 is None:
        raise SpecError(field, f"a texture mask needs UVs, and {mesh.source} has none")
    img = read_image(path, field=f"{field}.texture", colorspace="linear")
    ch = {
        "alpha": img[..., 3],
        "r": img[..., 0],
        "g": img[..., 1],
        "b": img[..., 2],
        "luminance": img[..., :3] @ np.array([0.2126, 0.7152, 0.0722], np.float32),
    }[mask.channel]
    out: np.ndarray = np.clip(ch, 0.0, 1.0)[..., None].astype(np.float32)
    return out


def _center_from(proxy_spec: dict[str, Any]) -> str:
    """What a layer's centre came from: "auto", "point", "bone:<name>" (a capsule's given
    segment: "segment")."""
    given = proxy_spec.get("center", proxy_spec.get("segment", "auto"))
    if given == "auto":
        return "auto"
    if isinstance(given, str):
        return f"bone:{given}"
    return "segment" if "segment" in proxy_spec else "point"


# ---------------------------------------------------------------- materials


def _texture(textures: list[TextureData], i: int | None) -> Texture | None:
    if i is None:
        return None
    t = textures[i]
    return Texture(t.pixels, t.wrap, t.nearest, t.mipmaps)


def _base_mode(want: str, mesh: MeshData) -> str:
    has_tex = mesh.uv0 is not None and any(m.base_texture is not None for m in mesh.materials)
    if want == "texture" and not has_tex:
        raise SpecError(
            "cel.base", f"'texture' asked for, but {mesh.source} has no base texture with UVs"
        )
    if want == "vertex" and mesh.colors is None:
        raise SpecError("cel.base", f"'vertex' asked for, but {mesh.source} has no vertex colours")
    return want


def material_shading(
    mat: Material,
    mesh: MeshData,
    cel: CelSpec,
    base: str,
    source: str,
    outline: OutlineSpec | str,
) -> MaterialShade:
    """A material's `MaterialShade` under the job's cel, base source and outline."""
    has_uv = mesh.uv0 is not None
    tex = _texture(mesh.textures, mat.base_texture) if has_uv else None
    f = mat.base_factor
    factor = (f[0], f[1], f[2], f[3])
    if base == "color":
        factor = (*cel.color, factor[3])
    use_texture = tex is not None and base in ("auto", "texture")
    use_vertex = mesh.colors is not None and (
        base == "vertex" or (base == "auto" and mat.mtoon is None)
    )
    job_cel = Cel(cel.threshold, cel.softness, cel.lit, cel.shade)
    shade_from, shade_tex = "base", None
    if source == "material" and mat.mtoon is not None:
        lo, hi = mat.mtoon.ramp
        c = Cel((lo + hi) / 2.0, hi - lo, (1.0, 1.0, 1.0), mat.mtoon.shade_color, "linear")
        shade_tex = _texture(mesh.textures, mat.mtoon.shade_texture) if has_uv else None
        shade_from = "texture" if shade_tex is not None else "flat"
    elif mat.unlit:
        c = Cel(0.0, 0.0, (1.0, 1.0, 1.0), (1.0, 1.0, 1.0))
    else:
        c = job_cel
    ol = None
    if isinstance(outline, OutlineSpec):
        if mat.alpha_mode != "BLEND":
            rule = "world" if outline.mode == "world" else "1.0"
            ol = Outline(outline.mode, rule, outline.width, outline.color, outline.lighting_mix)
    elif outline == "file" and mat.mtoon is not None:
        mt = mat.mtoon
        if mt.outline_mode != "none" and mt.outline_width > 0:
            rule = "world" if mt.outline_mode == "world" else mt.outline_rule
            ol = Outline(
                mt.outline_mode,
                rule,
                mt.outline_width,
                mt.outline_color,
                mt.outline_lighting_mix,
                mt.outline_max_distance,
            )
    return MaterialShade(
        cel=c,
        factor=factor,
        use_texture=use_texture,
        use_vertex=use_vertex,
        texture=tex,
        shade_from=shade_from,
        shade_texture=shade_tex,
        alpha_mode=mat.alpha_mode,
        alpha_cutoff=mat.alpha_cutoff,
        double_sided=mat.double_sided,
        outline=ol,
        z_write=mat.z_write,
        render_order=mat.render_order,
    )


# ---------------------------------------------------------------- the scene


def load_job_mesh(job: Job, max_triangles: int = 5_000_000) -> MeshData:
    """The job's mesh as its spec asks (normals, turn), posed when the job asks for a
    pose, expressions or a gaze (tsuya.posing; an unposed job runs none of it). A sandboxed
    job (the service's) reads the files its mesh names only inside the job's folder."""
    m = job.spec.mesh
    refs = References(job.mesh_path, root=job.base, field="mesh.path") if job.sandbox else None
    mesh = load_mesh(
        job.mesh_path,
        field="mesh.path",
        normals=m.normals,
        max_triangles=max_triangles,
        turn=m.turn,
        refs=refs,
    )
    if not job.spec.is_posed():
        return mesh
    return pose_mesh(mesh, request(job.spec, job.vrma_path, _first_camera(job)), refs)


def mesh_key(job: Job) -> tuple[str, str, str | float, str, str, str | None]:
    """What `load_job_mesh` depends on (a cache key): the file, normals, turn and pose
    (with `look_at: "camera"`, the first frame's camera it looks at: `gaze_key`)."""
    sp = job.spec
    pose = sp.model_dump(mode="json", include={"pose", "expressions", "look_at"})
    return (
        str(job.mesh_path),
        sp.mesh.normals,
        sp.mesh.turn,
        str(job.vrma_path),
        json.dumps(pose, sort_keys=True),
        gaze_key(job),
    )


def gaze_key(job: Job) -> str | None:
    """With `look_at: "camera"`, what the gaze depends on beyond the pose: the view of
    the job's first frame and the camera spec (a cache key part; None otherwise)."""
    if job.spec.look_at != "camera":
        return None
    first = frames(job.spec)[0]
    cam = job.spec.camera.model_dump(mode="json")
    return json.dumps([list(first.view), cam, list(job.spec.resolution)], sort_keys=True)


def _first_camera(job: Job) -> Callable[[MeshData], np.ndarray]:
    """For `look_at: "camera"`: the position of the job's first camera, framed on a mesh."""

    def position(mesh: MeshData) -> np.ndarray:
        return make_camera(
            job, frames(job.spec)[0], frame_fit(mesh, job.spec.camera.frame)
        ).position

    return position


def build_scene(job: Job, mesh: MeshData | None = None, images: Images | None = None) -> Scene:
    """Resolve `job` against its mesh (loaded here unless given). Raises SpecError /
    MeshError / ImageError naming the field; touches no GPU state."""
    sp = job.spec
    mesh = mesh or load_job_mesh(job)
    images = images or Images()
    fitted = frame_fit(mesh, sp.camera.frame)
    base = _base_mode(sp.cel.base, mesh)
    materials, _ = mesh.material_table()
    has_mtoon = any(m.mtoon is not None for m in materials)
    source = sp.cel.source if sp.cel.source != "auto" else ("material" if has_mtoon else "job")
    shading = [material_shading(m, mesh, sp.cel, base, source, sp.outline) for m in materials]
    layers = []
    for i, h in enumerate(sp.highlights):
        f = f"highlights[{i}]"
        hl_img = images.get(job.textures[i], f"{f}.texture")
        bg = job.backgrounds[i]
        bg_img = images.get(bg, f"{f}.background.image") if bg else None
        face_mask = layer_face_mask(h.mask, mesh, f"{f}.mask") if h.mask is not None else None
        m_tex = job.mask_textures[i]  # None unless the mask has a texture
        m_img = mask_image(h.mask, m_tex, f"{f}.mask", mesh) if h.mask and m_tex else None
        spec, sub = h.proxy_spec()
        proxy = fit_proxy(
            mesh.positions, mesh.faces, face_mask, spec, mesh.bones, mesh.normals,
            f"{f}.{sub}" if sub else f,
        )  # fmt: skip
        center = proxy.center if hasattr(proxy, "center") else (proxy.a + proxy.b) / 2.0
        layers.append(
            SceneLayer(h, f, hl_img, bg_img, face_mask, m_img, center, _center_from(spec), proxy)
        )
    scene = Scene(job, mesh, fitted, base, source, shading, layers, list(materials))
    r = resolve_aims(scene)
    scene.paths, scene.pins, scene.aims = r.paths, r.pins, r.records
    return scene
