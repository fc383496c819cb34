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
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..constants import NORMAL_MIN
from . import normals as _normals
from .frame import Frame
from .latlong import over, to_latlong
from .proxies import as_proxy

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


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def shade(
    frame: Frame, p_world, n_world, ng_world, ray_dir, face_id, radius_scale: float, origin=None
) -> dict[str, np.ndarray]:
    """Shade k hit samples; the per-sample formulas shared by both renderers.

    p_world (k, 3): hit points in world space, or their offsets from `origin` when it is
    given (world point = origin + p; pass an origin near the geometry for precision far
    from the world origin). n_world (k, 3): model normals (normalised here). ng_world
    (k, 3) or None: geometric (face) normals of any orientation, for the two-sided rule;
    None: no flip (the sphere). ray_dir (k, 3): world ray directions (normalised here).
    face_id (k,) int or None: the face hit, for layer face masks (None or a negative id:
    mask 1). radius_scale: the length that (p - O) is divided by.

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
    n = _unit(np.asarray(n_world, dtype=np.float64).reshape(-1, 3))
    d = _unit(np.asarray(ray_dir, dtype=np.float64).reshape(-1, 3))
    k = p.shape[0]
    origin = np.zeros(3) if origin is None else np.asarray(origin, dtype=np.float64)

    if ng_world is not None:
        ng = np.asarray(ng_world, dtype=np.float64).reshape(-1, 3)
        # Orient ng toward the viewer, then put N on ng's side.
        ng = np.where((np.sum(ng * d, axis=-1) > 0)[:, None], -ng, ng)
        n = np.where((np.sum(n * ng, axis=-1) < 0)[:, None], -n, n)

    N = n @ rot  # (R_wc n^T)^T
    if cam.projection == "perspective":
        I = _unit(d @ rot)
    else:
        I = np.broadcast_to(np.array([0.0, 0.0, -1.0]), (k, 3)).copy()

    L = rot.T @ np.asarray(frame.light, dtype=np.float64)
    s = frame.cel.weight(N @ L)[:, None]
    lit = np.asarray(frame.cel.lit, dtype=np.float64)
    shd = np.asarray(frame.cel.shade, dtype=np.float64)
    base = np.asarray(frame.base_color, dtype=np.float64)
    diffuse = np.empty((k, 4))
    diffuse[:, :3] = (shd + (lit - shd) * s) * base
    diffuse[:, 3] = 1.0

    hl = np.zeros((k, 4))
    Nb0, R0 = N, np.zeros((k, 3))
    uv = np.zeros((k, len(frame.layers), 2))
    masks = np.ones((k, len(frame.layers)))
    fid = None if face_id is None else np.asarray(face_id, dtype=np.int64).reshape(-1)
    for li, layer in enumerate(frame.layers):
        po = as_proxy(layer.center).vector(p, origin) / float(radius_scale)
        Nb = _normals.blend(N, po @ rot, layer.gamma)
        if layer.lookup == "reflect":
            Rv = _normals.reflect(I, Nb)
        elif layer.lookup == "normal":
            Rv = Nb
        else:
            raise ValueError(f"layer lookup must be 'reflect' or 'normal', not {layer.lookup!r}")
        if layer.space == "view":
            dv = Rv
        elif layer.space == "world":
            dv = Rv @ rot.T  # (rot Rv^T)^T
        else:
            raise ValueError(f"layer space must be 'view' or 'world', not {layer.space!r}")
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


def _sphere_hits(radius: float):
    r = float(radius)

    def hits(oc, d):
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
        return {"hit": hit, "t": t, "p": p, "n": _unit(p), "ng": None, "face_id": None}

    return hits


def _mesh_hits(vertices: np.ndarray, vnormals: np.ndarray, faces: np.ndarray):
    import trimesh
    from trimesh.triangles import points_to_barycentric

    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False, validate=False)
    try:
        import embreex  # noqa: F401  (trimesh's embree wrapper needs it)
        from trimesh.ray.ray_pyembree import RayMeshIntersector
    except ImportError:  # pragma: no cover - embree is a test dependency
        from trimesh.ray.ray_triangle import RayMeshIntersector
    inter = RayMeshIntersector(mesh)
    tri_all = vertices[faces]  # (m, 3, 3) float64
    ng_all = np.cross(tri_all[:, 1] - tri_all[:, 0], tri_all[:, 2] - tri_all[:, 0])

    def hits(o, d):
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
                fid[idx], t[idx], p[idx], n[idx], ng[idx] = f, tt, ph, _unit(nn), g
        return {"hit": fid >= 0, "t": t, "p": p, "n": n, "ng": ng, "face_id": fid}

    return hits


# --- the driver -------------------------------------------------------------------------


def _trace(frame: Frame, x, y, hit_fn, origin, radius_scale):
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
        hr = hit_fn(o, d)
        hit = hr["hit"]
        idx = np.flatnonzero(hit)
        out["hit"][a:b] = hit
        if idx.size == 0:
            continue
        sh = shade(
            frame,
            hr["p"][idx],
            hr["n"][idx],
            None if hr["ng"] is None else hr["ng"][idx],
            d[idx],
            None if hr["face_id"] is None else hr["face_id"][idx],
            radius_scale,
            origin=origin,
        )
        gi = a + idx
        for key in ("beauty", "diffuse", "highlight", "N", "Nb", "uv", "mask"):
            out[key][gi] = sh[key]
        # View depth: eye-relative point, (o0 - eye0) is exactly 0 in perspective.
        rel = (o0[idx] - cam0.position) + hr["t"][idx, None] * d[idx]
        out["Z"][gi] = -(rel @ R_wc.T)[:, 2]
        if hr["face_id"] is not None:
            out["face_id"][gi] = hr["face_id"][idx]
    return out


def _render(frame: Frame, ss: int, hit_fn, origin, radius_scale) -> dict[str, np.ndarray]:
    ss = int(ss)
    if ss < 1:
        raise ValueError(f"ss (sub-samples per pixel side) must be >= 1, got {ss}")
    cam = frame.camera
    W, H = int(cam.width), int(cam.height)
    origin = np.asarray(origin, dtype=np.float64)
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
    oy, ox = np.meshgrid(offs, offs, indexing="ij")
    ox, oy = ox.reshape(-1), oy.reshape(-1)  # (ss*ss,), row-major sub-grid
    n_sub = ss * ss
    centre_sub = (ss // 2) * ss + ss // 2 if ss % 2 == 1 else None
    rows = max(1, CHUNK // max(1, W * n_sub))
    px = np.arange(W, dtype=np.float64)
    for y0 in range(0, H, rows):
        y1 = min(H, y0 + rows)
        py = np.arange(y0, y1, dtype=np.float64)
        X = (px[None, :, None] + ox[None, None, :]) + np.zeros((y1 - y0, 1, 1))
        Y = (py[:, None, None] + oy[None, None, :]) + np.zeros((1, W, 1))
        o = _trace(frame, X.reshape(-1), Y.reshape(-1), hit_fn, origin, radius_scale)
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
            oc = _trace(frame, Xc.reshape(-1), Yc.reshape(-1), hit_fn, origin, radius_scale)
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


def render_mesh(
    frame: Frame, positions, normals, faces, ss: int = 2, radius_scale: float | None = None
) -> dict[str, np.ndarray]:
    """Reference render of a triangle mesh with vertex normals (two-sided).

    positions (n, 3) world, normals (n, 3) vertex normals, faces (m, 3) int.
    ss: sub-samples per pixel SIDE (ss * ss stratified samples per pixel).
    radius_scale: what p - O is divided by; default half the bounding-box diagonal.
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
    hit_fn = _mesh_hits(pos - origin, nrm, fcs)
    return _render(frame, ss, hit_fn, origin, float(radius_scale))
