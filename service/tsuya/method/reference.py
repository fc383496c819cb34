"""The float64 ground truth: a CPU ray-traced evaluation of METHOD.md's shading.

Everything here is float64 and vectorised numpy, processed in bounded chunks of
sub-samples (`CHUNK` rays at a time), so memory stays near a few hundred MB whatever
the image size or sampling rate (the output images themselves excepted).

Sampling: each pixel gets `ss * ss` stratified sub-samples (``ss`` = sub-samples per
pixel SIDE) on the regular grid ``(px + (i + 0.5) / ss, py + (j + 0.5) / ss)``, pixel
coordinates x right, y down from the top-left, pixel centres at +0.5; rays come from
`Camera.rays`. A sample that misses contributes (0, 0, 0, 0); the pixel is the mean over
all ``ss * ss`` samples, so the alpha is the coverage.

Per hit sample (see `shade`):

- N: unit model normal in view space (`R_wc = camera.rot.T`). Meshes are two-sided: with
  ng the geometric normal turned toward the viewer, N is negated where dot(N, ng) < 0.
- I: eye-to-point direction in view space (perspective: the ray direction; orthographic:
  (0, 0, -1)).
- Cel diffuse: `t = dot(N, R_wc L)`, `s = cel.weight(t)`,
  `diffuse = (shade + (lit - shade) s) base`, alpha 1.
- Each layer, in list order, each composited OVER the ones before:
  `Nb = normals.blend(N, R_wc g(p) / radius_scale, gamma)`, g(p) the layer's proxy vector
  (method.proxies, exact at the hit point; `p - O` when `layer.center` is a point O);
  `Rv = reflect(I, Nb)` ("reflect") or `Nb` ("normal"); `d = Rv` ("view") or
  `camera.rot Rv` ("world"); `h = env.at(d) * mask * intensity` with its alpha clamped to
  at most 1; `hl = h over hl` from hl = 0.
- `beauty = hl over diffuse` (premultiplied).

Precision: geometry is handled relative to an `origin` (the sphere centre, the mesh's
bounding-box centre) and the camera relative to its target, so a scene 1e6 units from
the world origin renders like one at the origin. The ray-sphere root uses the stable
quadratic with the discriminant formed from the perpendicular distance (no cancellation
when the camera is far). Meshes: trimesh's embree intersector (float32 inside) only picks
the first triangle hit; the hit distance, point and barycentrics are then recomputed in
float64 against that triangle.

Not modelled: near/far clipping (every hit in front of the eye counts).

Materials (`render_mesh(..., surface=Surface(...))`, method/material.py): each face's
material gives its base colour (factor, texture, vertex colour), alpha and cel diffuse.
A ray walks ALL its hits front to back (trimesh's embree `multiple_hits`, each hit
recomputed in float64): the back face of a single-sided material and a MASK texel with
alpha < cutoff let it through; a BLEND hit is composited with its alpha (every target its
own premultiplied "over", as the frame pass's blending does) and the ray goes on; the
first OPAQUE or MASK hit ends it and gives the data AOVs (N, Nb, Z, face_id). Outlines:
the hull of method/outline.py for this camera is traced with the mesh; only its back faces
count, coloured `outline.color * mix(1, cel diffuse, lighting_mix)`. This is the exact,
order-independent answer; the frame pass sorts blended parts back to front, which agrees
with it wherever blended parts do not interleave in depth.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from functools import partial
from typing import TYPE_CHECKING, Protocol, TypedDict

import numpy as np
import numpy.typing as npt
import trimesh
from trimesh.ray.ray_triangle import RayMeshIntersector as TriangleIntersector
from trimesh.triangles import points_to_barycentric

from ..constants import NORMAL_MIN
from . import material as _material
from . import normals as _normals
from .frame import Camera, Frame
from .latlong import over, to_latlong
from .material import MaterialShade
from .outline import hull as _hull
from .proxies import as_proxy
from .vectors import BoolArray, FloatArray, IntArray, normalize

if TYPE_CHECKING:
    from trimesh.ray.ray_pyembree import RayMeshIntersector as EmbreeIntersector

# Sub-samples (rays) traced and shaded at a time; bounds the working memory
# (roughly 1.5 kB per sample at the peak, so ~100 MB).
CHUNK = 1 << 16
# Data taken from the pixel-centre ray only (never averaged).
CENTRE_KEYS = ("N", "Nb", "Z", "face_id", "uv", "mask")


@dataclass
class Sphere:
    """An analytic sphere: centre (3,) float64 world, radius."""

    center: np.ndarray
    radius: float


def shade(
    frame: Frame,
    p_world: npt.ArrayLike,
    n_world: npt.ArrayLike,
    ng_world: npt.ArrayLike | None,
    ray_dir: npt.ArrayLike,
    face_id: npt.ArrayLike | None,
    radius_scale: float,
    origin: npt.ArrayLike | None = None,
    diffuse_fn: Callable[[FloatArray], FloatArray] | None = None,
) -> dict[str, FloatArray]:
    """Shade k hit samples; the per-sample formulas shared by both renderers.

    p_world (k, 3): hit points in world space, or their offsets from `origin` when it is
    given (world point = origin + p; pass an origin near the geometry for precision far
    from the world origin). n_world (k, 3): model normals (normalised here). ng_world
    (k, 3) or None: geometric (face) normals of any orientation, for the two-sided rule;
    None: no flip (the sphere). ray_dir (k, 3): world ray directions (normalised here).
    face_id (k,) int or None: the face hit, for layer face masks (None or a negative id:
    mask 1). radius_scale: the length that (p - O) is divided by. diffuse_fn: None (the
    frame's cel and base colour) or a function of the (k,) dot(N, L) giving the (k, 3) cel
    diffuse (a material's, method/material.py).

    Returns per-sample arrays: "beauty", "diffuse", "highlight" (k, 4) premultiplied
    RGBA; "N" (k, 3) view-space model normal after the two-sided flip; "Nb" (k, 3) layer
    0's blended normal (N without layers); "I" (k, 3) view-space eye-to-point direction;
    "R" (k, 3) layer 0's environment lookup direction in the environment's space
    (zeros without layers); "uv" (k, L, 2) each layer's lat-long lookup (u', v') of its R;
    "mask" (k, L) each layer's face mask (1 without one).
    """
    cam = frame.camera
    rot = cam.rot  # camera-to-world; R_wc = rot.T
    p = np.asarray(p_world, dtype=np.float64).reshape(-1, 3)
    n = normalize(np.asarray(n_world, dtype=np.float64).reshape(-1, 3))
    d = normalize(np.asarray(ray_dir, dtype=np.float64).reshape(-1, 3))
    k = p.shape[0]
    o = np.zeros(3) if origin is None else np.asarray(origin, dtype=np.float64)

    if ng_world is not None:
        ng = np.asarray(ng_world, dtype=np.float64).reshape(-1, 3)
        # Orient ng toward the viewer, then put N on ng's side.
        ng = np.where((np.sum(ng * d, axis=-1) > 0)[:, None], -ng, ng)
        n = np.where((np.sum(n * ng, axis=-1) < 0)[:, None], -n, n)

    N = n @ rot  # (R_wc n^T)^T
    if cam.projection == "perspective":
        I = normalize(d @ rot)
    else:
        I = np.broadcast_to(np.array([0.0, 0.0, -1.0]), (k, 3)).copy()

    L = rot.T @ np.asarray(frame.light, dtype=np.float64)
    diffuse = np.empty((k, 4))
    if diffuse_fn is None:
        s = frame.cel.weight(N @ L)[:, None]
        lit = np.asarray(frame.cel.lit, dtype=np.float64)
        shd = np.asarray(frame.cel.shade, dtype=np.float64)
        base = np.asarray(frame.base_color, dtype=np.float64)
        diffuse[:, :3] = (shd + (lit - shd) * s) * base
    else:
        diffuse[:, :3] = diffuse_fn(N @ L)
    diffuse[:, 3] = 1.0

    hl = np.zeros((k, 4))
    Nb0, R0 = N, np.zeros((k, 3))
    uv = np.zeros((k, len(frame.layers), 2))
    masks = np.ones((k, len(frame.layers)))
    fid = None if face_id is None else np.asarray(face_id, dtype=np.int64).reshape(-1)
    for li, layer in enumerate(frame.layers):
        po = as_proxy(layer.center).vector(p, o) / float(radius_scale)
        Nb, dv = _normals.lookup(N, I, po @ rot, layer.gamma, layer.lookup, layer.space, rot)
        uv[:, li, 0], uv[:, li, 1] = to_latlong(dv)
        h = layer.env.at(dv) * float(layer.intensity)
        if layer.face_mask is not None and fid is not None:
            mask = np.asarray(layer.face_mask, dtype=bool).reshape(-1)
            m = np.where(fid >= 0, mask[np.clip(fid, 0, len(mask) - 1)], True)
            h = h * m[:, None]
            masks[:, li] = m
        h[:, 3] = np.minimum(h[:, 3], 1.0)
        hl = over(h, hl)
        if li == 0:
            Nb0, R0 = Nb, dv
    beauty = over(hl, diffuse)
    return {
        "beauty": beauty,
        "diffuse": diffuse,
        "highlight": hl,
        "N": N,
        "Nb": Nb0,
        "I": I,
        "R": R0,
        "uv": uv,
        "mask": masks,
    }


# --- hit functions: (o_rel (k,3), d (k,3)) -> dict(hit, t, p, n, ng, face_id) ------------


class _Hit(TypedDict):
    """The first hit of k rays: hit (k,) bool; t (k,) distance; p, n (k, 3) point and unit
    model normal; ng (k, 3) face normals and face_id (k,) int64, or None (a sphere)."""

    hit: BoolArray
    t: FloatArray
    p: FloatArray
    n: FloatArray
    ng: FloatArray | None
    face_id: IntArray | None


HitFn = Callable[[FloatArray, FloatArray], _Hit]


def _sphere_hits(radius: float) -> HitFn:
    r = float(radius)

    def hits(oc: FloatArray, d: FloatArray) -> _Hit:
        b = np.sum(oc * d, axis=-1)
        perp = oc - b[:, None] * d
        disc = r * r - np.sum(perp * perp, axis=-1)  # = b^2 - c, without cancellation
        c = np.sum(oc * oc, axis=-1) - r * r
        sq = np.sqrt(np.maximum(disc, 0.0))
        q = -(b + np.copysign(sq, b))  # roots of t^2 + 2bt + c: q, c/q
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = q
            t2 = np.where(q != 0.0, c / np.where(q != 0.0, q, 1.0), 0.0)
        ta, tb = np.minimum(t1, t2), np.maximum(t1, t2)
        t = np.where(ta > 0.0, ta, tb)
        hit = (disc >= 0.0) & (t > 0.0) & np.isfinite(t)
        t = np.where(hit, t, 0.0)
        p = oc + t[:, None] * d
        return {"hit": hit, "t": t, "p": p, "n": normalize(p), "ng": None, "face_id": None}

    return hits


def _mesh_hits(vertices: FloatArray, vnormals: FloatArray, faces: IntArray) -> HitFn:
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False, validate=False)
    inter = _intersector(mesh)
    tri_all = vertices[faces]  # (m, 3, 3) float64
    ng_all = np.cross(tri_all[:, 1] - tri_all[:, 0], tri_all[:, 2] - tri_all[:, 0])

    def hits(o: FloatArray, d: FloatArray) -> _Hit:
        k = o.shape[0]
        fid = np.full(k, -1, dtype=np.int64)
        t = np.zeros(k)
        p = np.zeros((k, 3))
        n = np.zeros((k, 3))
        ng = np.zeros((k, 3))
        if k:
            first = np.asarray(inter.intersects_first(o, d), dtype=np.int64)
            idx = np.flatnonzero(first >= 0)
            if idx.size:
                f = first[idx]
                tri = tri_all[f]
                g = ng_all[f]
                denom = np.sum(d[idx] * g, axis=-1)
                with np.errstate(divide="ignore", invalid="ignore"):
                    tt = np.sum((tri[:, 0] - o[idx]) * g, axis=-1) / denom
                ok = np.isfinite(tt) & (tt > 0.0)
                idx, f, tri, g, tt = idx[ok], f[ok], tri[ok], g[ok], tt[ok]
                ph = o[idx] + tt[:, None] * d[idx]
                bary = points_to_barycentric(tri, ph)
                nn = np.einsum("ki,kij->kj", bary, vnormals[faces[f]])
                nlen = np.linalg.norm(nn, axis=-1)
                nn = np.where(
                    (nlen > NORMAL_MIN)[:, None], nn, g
                )  # degenerate normals: face normal
                fid[idx], t[idx], p[idx], n[idx], ng[idx] = f, tt, ph, normalize(nn), g
        return {"hit": fid >= 0, "t": t, "p": p, "n": n, "ng": ng, "face_id": fid}

    return hits


# --- the driver -------------------------------------------------------------------------


def _trace(
    frame: Frame,
    x: FloatArray,
    y: FloatArray,
    hit_fn: HitFn | _SurfaceTracer,
    origin: FloatArray,
    radius_scale: float,
) -> dict[str, np.ndarray]:
    """Trace and shade flat pixel coordinates x, y (k,), in CHUNK slices."""
    cam = frame.camera
    cam0 = replace(cam, target=np.zeros(3))  # rays relative to the target: exact offsets
    shift = np.asarray(cam.target, dtype=np.float64) - origin
    R_wc = cam.rot.T
    k = x.shape[0]
    nl = len(frame.layers)
    out = {
        "uv": np.zeros((k, nl, 2)),
        "mask": np.zeros((k, nl)),
        "beauty": np.zeros((k, 4)),
        "diffuse": np.zeros((k, 4)),
        "highlight": np.zeros((k, 4)),
        "N": np.zeros((k, 3)),
        "Nb": np.zeros((k, 3)),
        "Z": np.zeros(k),
        "face_id": np.full(k, -1, dtype=np.int64),
        "hit": np.zeros(k, dtype=bool),
    }
    for a in range(0, k, CHUNK):
        b = min(k, a + CHUNK)
        o0, d = cam0.rays(x[a:b], y[a:b])
        o = o0 + shift
        if isinstance(hit_fn, _SurfaceTracer):
            for key, v in hit_fn.trace(frame, o, d, o0, cam0, origin, radius_scale).items():
                out[key][a:b] = v
            continue
        hr = hit_fn(o, d)
        hit = hr["hit"]
        ng, face = hr["ng"], hr["face_id"]
        idx = np.flatnonzero(hit)
        out["hit"][a:b] = hit
        if idx.size == 0:
            continue
        sh = shade(
            frame,
            hr["p"][idx],
            hr["n"][idx],
            None if ng is None else ng[idx],
            d[idx],
            None if face is None else face[idx],
            radius_scale,
            origin=origin,
        )
        gi = a + idx
        for key in ("beauty", "diffuse", "highlight", "N", "Nb", "uv", "mask"):
            out[key][gi] = sh[key]
        # View depth: eye-relative point, (o0 - eye0) is exactly 0 in perspective.
        rel = (o0[idx] - cam0.position) + hr["t"][idx, None] * d[idx]
        out["Z"][gi] = -(rel @ R_wc.T)[:, 2]
        if face is not None:
            out["face_id"][gi] = face[idx]
    return out


def _render(
    frame: Frame,
    ss: int,
    hit_fn: HitFn | _SurfaceTracer,
    origin: npt.ArrayLike,
    radius_scale: float,
) -> dict[str, np.ndarray]:
    ss = int(ss)
    if ss < 1:
        raise ValueError(f"ss (sub-samples per pixel side) must be >= 1, got {ss}")
    cam = frame.camera
    W, H = int(cam.width), int(cam.height)
    o0 = np.asarray(origin, dtype=np.float64)
    res = {
        "beauty": np.zeros((H, W, 4)),
        "diffuse": np.zeros((H, W, 4)),
        "highlight": np.zeros((H, W, 4)),
        "coverage": np.zeros((H, W)),
        "N": np.zeros((H, W, 3)),
        "Nb": np.zeros((H, W, 3)),
        "Z": np.zeros((H, W)),
        "face_id": np.full((H, W), -1, dtype=np.int64),
        "uv": np.zeros((H, W, len(frame.layers), 2)),
        "mask": np.zeros((H, W, len(frame.layers))),
    }
    offs = (np.arange(ss) + 0.5) / ss
    gy, gx = np.meshgrid(offs, offs, indexing="ij")
    ox, oy = gx.reshape(-1), gy.reshape(-1)  # (ss*ss,), row-major sub-grid
    n_sub = ss * ss
    centre_sub = (ss // 2) * ss + ss // 2 if ss % 2 == 1 else None
    rows = max(1, CHUNK // max(1, W * n_sub))
    px = np.arange(W, dtype=np.float64)
    for y0 in range(0, H, rows):
        y1 = min(H, y0 + rows)
        py = np.arange(y0, y1, dtype=np.float64)
        X = (px[None, :, None] + ox[None, None, :]) + np.zeros((y1 - y0, 1, 1))
        Y = (py[:, None, None] + oy[None, None, :]) + np.zeros((1, W, 1))
        o = _trace(frame, X.reshape(-1), Y.reshape(-1), hit_fn, o0, radius_scale)
        shp = (y1 - y0, W, n_sub)
        for key in ("beauty", "diffuse", "highlight"):
            res[key][y0:y1] = o[key].reshape(shp + (4,)).mean(axis=2)
        res["coverage"][y0:y1] = o["hit"].reshape(shp).mean(axis=2)
        if centre_sub is not None:
            c = {
                key: o[key].reshape(shp + o[key].shape[1:])[:, :, centre_sub] for key in CENTRE_KEYS
            }
        else:
            Xc = np.broadcast_to(px[None, :] + 0.5, (y1 - y0, W))
            Yc = np.broadcast_to(py[:, None] + 0.5, (y1 - y0, W))
            oc = _trace(frame, Xc.reshape(-1), Yc.reshape(-1), hit_fn, o0, radius_scale)
            c = {key: oc[key].reshape((y1 - y0, W) + oc[key].shape[1:]) for key in CENTRE_KEYS}
        for key, v in c.items():
            res[key][y0:y1] = v
    return res


def render_sphere(frame: Frame, sphere: Sphere, ss: int = 2) -> dict[str, np.ndarray]:
    """Reference render of an analytic sphere.

    ss: sub-samples per pixel SIDE (ss * ss stratified samples per pixel).
    Returns "beauty", "diffuse", "highlight" (H, W, 4) premultiplied RGBA means over all
    ss*ss samples (misses count as 0, so their alpha is the coverage); "coverage" (H, W);
    and, from the pixel-centre ray only: "N", "Nb" (H, W, 3) view space (0 where missed),
    "Z" (H, W) positive view depth (0 where missed), "face_id" (H, W) int64 (-1: the
    sphere has no faces), "uv" (H, W, L, 2) each layer's lat-long lookup (u', v') of R
    and "mask" (H, W, L) its face mask (0 where missed). Pseudo normals use
    radius_scale = sphere.radius.
    """
    c = np.asarray(sphere.center, dtype=np.float64)
    return _render(frame, ss, _sphere_hits(sphere.radius), c, float(sphere.radius))


@dataclass
class Surface:
    """A mesh's materials for the reference: materials (MaterialShade each),
    face_material (m,) int, uvs (n, 2) OpenGL UVs or None, colors (n, 4) linear vertex
    colours or None."""

    materials: list[MaterialShade]
    face_material: np.ndarray
    uvs: np.ndarray | None = None
    colors: np.ndarray | None = None


def _intersector(mesh: trimesh.Trimesh) -> TriangleIntersector | EmbreeIntersector:
    """trimesh's ray intersector of `mesh`: embree's where embreex is installed."""
    try:
        import embreex  # noqa: F401  (trimesh's embree wrapper needs it)
        from trimesh.ray.ray_pyembree import RayMeshIntersector as Embree
    except ImportError:  # pragma: no cover - embree is a test dependency
        return TriangleIntersector(mesh)
    return Embree(mesh)


class _SurfaceTracer:
    """Rays through a mesh with materials and outlines (see the module docstring).
    Geometry is relative to `origin`; the hulls are built for `camera` (None: no hulls).
    source (f,): the mesh face each traced face is (a hull face: the face it pushes out)."""

    def __init__(
        self,
        vertices: FloatArray,
        vnormals: FloatArray,
        faces: IntArray,
        surface: Surface,
        camera: Camera | None,
        origin: FloatArray,
    ) -> None:
        self.mats = surface.materials
        fm = np.asarray(surface.face_material, dtype=np.int64).reshape(-1)
        self.uvs = None if surface.uvs is None else np.asarray(surface.uvs, np.float64)
        self.colors = None if surface.colors is None else np.asarray(surface.colors, np.float64)
        self.n_faces, self.n_vertices = len(faces), len(vertices)
        verts, fcs, nrm = [vertices], [faces], [vnormals]
        face_mat, is_hull = [fm], [np.zeros(len(faces), bool)]
        source = [np.arange(len(faces))]
        n = len(vertices)
        for mi, m in enumerate(self.mats):
            if m.outline is None or camera is None or m.alpha_mode == "BLEND":
                continue
            sel = np.flatnonzero(fm == mi)
            if not len(sel):
                continue
            source.append(sel)
            hv = _hull(vertices + origin, vnormals, m.outline, camera) - origin
            verts.append(hv)
            nrm.append(vnormals)
            fcs.append(faces[sel] + n)
            face_mat.append(np.full(len(sel), mi))
            is_hull.append(np.ones(len(sel), bool))
            n += len(vertices)
        self.vertices = np.concatenate(verts)
        self.vnormals = np.concatenate(nrm)
        self.faces = np.concatenate(fcs)
        self.face_mat = np.concatenate(face_mat)
        self.is_hull = np.concatenate(is_hull)
        self.source = np.concatenate(source)
        self.mesh = trimesh.Trimesh(self.vertices, self.faces, process=False, validate=False)
        self.inter = _intersector(self.mesh)
        tri = self.vertices[self.faces]
        self.tri = tri
        self.ng = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])

    def _all_hits(
        self, o: FloatArray, d: FloatArray
    ) -> tuple[IntArray, IntArray, FloatArray, FloatArray]:
        """Every hit, float64: (ray, face, t, bary (h, 3)), sorted by ray then t."""
        if len(o) == 0:
            return (np.zeros(0, np.int64),) * 2 + (np.zeros(0), np.zeros((0, 3)))
        f, r = self.inter.intersects_id(o, d, multiple_hits=True, max_hits=64)
        f, r = np.asarray(f, np.int64), np.asarray(r, np.int64)
        g = self.ng[f]
        denom = np.sum(d[r] * g, axis=-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.sum((self.tri[f, 0] - o[r]) * g, axis=-1) / denom
        ok = np.isfinite(t) & (t > 0.0)
        f, r, t = f[ok], r[ok], t[ok]
        order = np.lexsort((t, r))
        f, r, t = f[order], r[order], t[order]
        # a face hit twice on one ray (embree's offset steps): keep the first
        keep = np.ones(len(f), bool)
        keep[1:] = ~((r[1:] == r[:-1]) & (f[1:] == f[:-1]))
        f, r, t = f[keep], r[keep], t[keep]
        p = o[r] + t[:, None] * d[r]
        bary = points_to_barycentric(self.tri[f], p) if len(f) else np.zeros((0, 3))
        return r, f, t, bary

    def _classify(
        self, r: IntArray, f: IntArray, bary: FloatArray, d: FloatArray
    ) -> tuple[npt.NDArray[np.int8], FloatArray, FloatArray | None, FloatArray | None]:
        """Per hit: 0 skipped, 1 blended, 2 opaque; its alpha; uv and colour."""
        src = self.faces[f] % self.n_vertices  # a hull vertex is its mesh vertex, pushed
        uv = None if self.uvs is None else np.einsum("hi,hij->hj", bary, self.uvs[src])
        col = None if self.colors is None else np.einsum("hi,hij->hj", bary, self.colors[src])
        facing = np.sum(self.ng[f] * d[r], axis=-1)  # > 0: a back face (seen from behind)
        kind = np.zeros(len(f), np.int8)
        alpha = np.ones(len(f))
        mat = self.face_mat[f]
        for mi, m in enumerate(self.mats):
            sel = np.flatnonzero(mat == mi)
            if not len(sel):
                continue
            _, a = _material.base_and_alpha(
                m, None if uv is None else uv[sel], None if col is None else col[sel]
            )
            hull = self.is_hull[f[sel]]
            vis = np.where(hull, facing[sel] > 0, m.double_sided | (facing[sel] <= 0))
            if m.alpha_mode == "MASK":
                vis &= a >= m.alpha_cutoff
            alpha[sel] = np.clip(a, 0.0, 1.0) if m.alpha_mode == "BLEND" else 1.0
            kind[sel] = np.where(vis, 1 if m.alpha_mode == "BLEND" else 2, 0)
        return kind, alpha, uv, col

    def trace(
        self,
        frame: Frame,
        o: FloatArray,
        d: FloatArray,
        o0: FloatArray,
        cam0: Camera,
        origin: FloatArray,
        radius_scale: float,
    ) -> dict[str, np.ndarray]:
        k = len(o)
        r, f, t, bary = self._all_hits(o, d)
        kind, alpha, uv, col = self._classify(r, f, bary, d)
        # contributing hits: visible ones up to and including each ray's first opaque
        vis = kind > 0
        r, f, t, bary, kind, alpha = r[vis], f[vis], t[vis], bary[vis], kind[vis], alpha[vis]
        uv = None if uv is None else uv[vis]
        col = None if col is None else col[vis]
        opaque_rank = np.where(kind == 2, np.arange(len(r)), len(r) + 1)
        first_opaque = np.full(k, len(r) + 1)
        np.minimum.at(first_opaque, r, opaque_rank)
        keep = np.arange(len(r)) <= first_opaque[r]
        r, f, t, bary, kind, alpha = r[keep], f[keep], t[keep], bary[keep], kind[keep], alpha[keep]
        uv = None if uv is None else uv[keep]
        col = None if col is None else col[keep]
        p = o[r] + t[:, None] * d[r]
        n = np.einsum("hi,hij->hj", bary, self.vnormals[self.faces[f]])
        nl = np.linalg.norm(n, axis=-1)
        n = np.where((nl > NORMAL_MIN)[:, None], n, self.ng[f])
        shaded = {key: np.zeros((len(r), 4)) for key in ("beauty", "diffuse", "highlight")}
        nv = np.zeros((len(r), 3))
        nb = np.zeros((len(r), 3))
        nl_ = len(frame.layers)
        luv, lmask = np.zeros((len(r), nl_, 2)), np.zeros((len(r), nl_))
        mat = self.face_mat[f]
        hull = self.is_hull[f]
        R_wc = frame.camera.rot.T
        L = R_wc @ np.asarray(frame.light, dtype=np.float64)
        for mi, m in enumerate(self.mats):
            for is_h in (False, True):
                sel = np.flatnonzero((mat == mi) & (hull == is_h))
                if not len(sel):
                    continue
                u_s = None if uv is None else uv[sel]
                base, _ = _material.base_and_alpha(m, u_s, None if col is None else col[sel])
                if is_h:
                    nn = normalize(n[sel]) @ R_wc.T
                    dif = _material.diffuse(m, nn @ L, base, u_s)
                    ol = m.outline
                    assert ol is not None  # hull faces are only made for outlined materials
                    c = np.asarray(ol.color, np.float64) * (1.0 + (dif - 1.0) * ol.lighting_mix)
                    rgba = np.concatenate([c, np.ones((len(sel), 1))], axis=1)
                    shaded["beauty"][sel] = rgba
                    shaded["diffuse"][sel] = rgba
                    nv[sel] = nb[sel] = nn
                    continue
                fn = partial(_material.diffuse, m, base=base, uv=u_s)
                sh = shade(
                    frame, p[sel], n[sel], self.ng[f[sel]], d[r[sel]],
                    np.where(f[sel] < self.n_faces, f[sel], -1),
                    radius_scale, origin=origin, diffuse_fn=fn,
                )  # fmt: skip
                for key in ("beauty", "diffuse", "highlight"):
                    shaded[key][sel] = sh[key]
                nv[sel], nb[sel] = sh["N"], sh["Nb"]
                luv[sel], lmask[sel] = sh["uv"], sh["mask"]
        out = {key: np.zeros((k, 4)) for key in ("beauty", "diffuse", "highlight")}
        # front to back, each target its own premultiplied "over"
        rank = np.arange(len(r)) - np.searchsorted(r, r)
        for level in range(int(rank.max()) + 1 if len(rank) else 0):
            sel = np.flatnonzero(rank == level)
            rr = r[sel]
            for key in out:
                c = shaded[key][sel] * alpha[sel, None]
                out[key][rr] += (1.0 - out[key][rr, 3:4]) * c
        res = {**out, "hit": np.zeros(k, bool)}
        res["hit"][r] = True
        last = kind == 2
        rr = r[last]
        res["N"], res["Nb"] = np.zeros((k, 3)), np.zeros((k, 3))
        res["N"][rr], res["Nb"][rr] = nv[last], nb[last]
        res["uv"], res["mask"] = np.zeros((k, nl_, 2)), np.zeros((k, nl_))
        res["uv"][rr], res["mask"][rr] = luv[last], lmask[last]
        res["face_id"] = np.full(k, -1, np.int64)
        res["face_id"][rr] = np.where(f[last] < self.n_faces, f[last], -1)
        z = np.zeros(k)
        rel = (o0[rr] - cam0.position) + t[last, None] * d[rr]
        z[rr] = -(rel @ R_wc.T)[:, 2]
        res["Z"] = z
        return res


class MeshLike(Protocol):
    """What the caster reads of a mesh (io.meshes.MeshData): positions (n, 3), normals
    (n, 3), faces (m, 3), uv0 (n, 2) or None, colors (n, 4) or None, and its material
    table (materials, (m,) face material)."""

    positions: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    uv0: np.ndarray | None
    colors: np.ndarray | None

    def material_table(self) -> tuple[Sequence[object], np.ndarray]: ...


@dataclass
class Hits:
    """Every surface a set of rays meets where the frame pass would draw it, front to
    back (see `SurfaceCaster.hits`): ray (h,) int64, sorted, then by t; face (h,) int64;
    t (h,) float64 distance along the ray (directions are unit); bary (h, 3) float64
    barycentrics; blended (h,) bool: a BLEND surface (the rest stop a ray in the frame
    pass: opaque and alpha-cut ones that are drawn there); outline (h,) bool: an outline
    hull's face (`face` is then the mesh face it pushes out)."""

    ray: np.ndarray
    face: np.ndarray
    t: np.ndarray
    bary: np.ndarray
    blended: np.ndarray
    outline: np.ndarray

    def first(self, k: int) -> np.ndarray:
        """(k,) int64 index into these hits of each ray's first hit, -1 where none."""
        out = np.full(k, -1, np.int64)
        first = np.ones(len(self.ray), bool)
        first[1:] = self.ray[1:] != self.ray[:-1]
        out[self.ray[first]] = np.flatnonzero(first)
        return out


class SurfaceCaster:
    """Rays through a MeshData with the frame pass's rules, for picking and aiming: the
    back faces of single-sided materials and alpha-cut texels let a ray through; with a
    `camera`, the materials' outline hulls for it are there too (what the frame pass
    draws over a silhouette). Build once per mesh, shading and camera (the intersector is
    the costly part)."""

    def __init__(
        self, mesh: MeshLike, shading: list[MaterialShade], camera: Camera | None = None
    ) -> None:
        pos = np.asarray(mesh.positions, dtype=np.float64)
        lo, hi = pos.min(axis=0), pos.max(axis=0)
        self.origin = 0.5 * (lo + hi)
        _, face_mat = mesh.material_table()
        surface = Surface(shading, face_mat, mesh.uv0, mesh.colors)
        self._tracer = _SurfaceTracer(
            pos - self.origin,
            mesh.normals.astype(np.float64),
            mesh.faces.astype(np.int64),
            surface,
            camera,
            self.origin,
        )

    def hits(self, o: npt.ArrayLike, d: npt.ArrayLike) -> Hits:
        """The visible hits of rays with world origins o and directions d, (k, 3) each
        (normalised here), front to back."""
        orel = np.asarray(o, np.float64).reshape(-1, 3) - self.origin
        dn = normalize(np.asarray(d, np.float64).reshape(-1, 3))
        tr = self._tracer
        r, f, t, bary = tr._all_hits(orel, dn)
        kind, _, _, _ = tr._classify(r, f, bary, dn)
        vis = kind > 0
        f = f[vis]
        return Hits(r[vis], tr.source[f], t[vis], bary[vis], kind[vis] == 1, tr.is_hull[f])

    def first(self, o: npt.ArrayLike, d: npt.ArrayLike) -> IntArray:
        """(k,) int64: the face each ray meets first (a blended surface stops it), -1
        where none."""
        h = self.hits(o, d)
        i = h.first(len(np.asarray(o).reshape(-1, 3)))
        out = np.full(len(i), -1, np.int64)
        out[i >= 0] = h.face[i[i >= 0]]
        return out


def first_surface(
    mesh: MeshLike, shading: list[MaterialShade], o: npt.ArrayLike, d: npt.ArrayLike
) -> IntArray:
    """(k,) int64: the face of a MeshData each ray (world origins o, directions d, (k, 3))
    meets first where the frame pass would draw it (alpha-cut texels and the back faces
    of single-sided materials let the ray through; a blended surface stops it), -1 where
    none. For picking (scene.Scene.piece_at); `SurfaceCaster` keeps the intersector."""
    return SurfaceCaster(mesh, shading).first(o, d)


def render_mesh(
    frame: Frame,
    positions: npt.ArrayLike,
    normals: npt.ArrayLike,
    faces: npt.ArrayLike,
    ss: int = 2,
    radius_scale: float | None = None,
    surface: Surface | None = None,
) -> dict[str, np.ndarray]:
    """Reference render of a triangle mesh with vertex normals (two-sided).

    positions (n, 3) world, normals (n, 3) vertex normals, faces (m, 3) int.
    ss: sub-samples per pixel SIDE (ss * ss stratified samples per pixel).
    radius_scale: what p - O is divided by; default half the bounding-box diagonal.
    surface: the faces' materials (see the module docstring); None: the frame's cel and
    base colour everywhere, two-sided, opaque.
    Returns the same dict as `render_sphere`; "face_id" is the face under the pixel
    centre (-1 where missed). Layer face masks, (m,) bool, apply per face.
    """
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    nrm = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    fcs = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    lo, hi = pos.min(axis=0), pos.max(axis=0)
    if radius_scale is None:
        radius_scale = 0.5 * float(np.linalg.norm(hi - lo))
    for layer in frame.layers:
        if layer.face_mask is not None and np.size(layer.face_mask) != len(fcs):
            raise ValueError(
                f"a layer's face_mask has {np.size(layer.face_mask)} entries "
                f"but the mesh has {len(fcs)} faces"
            )
    origin = 0.5 * (lo + hi)
    hit_fn: HitFn | _SurfaceTracer
    if surface is not None:
        hit_fn = _SurfaceTracer(pos - origin, nrm, fcs, surface, frame.camera, origin)
    else:
        hit_fn = _mesh_hits(pos - origin, nrm, fcs)
    return _render(frame, ss, hit_fn, origin, float(radius_scale))
