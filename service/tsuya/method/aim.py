"""The aim solver: the (u, v) that puts a highlight texture's centre on a surface point.

A highlight at (u, v) has its texture's centre in the environment direction whose
lat-long coordinates are (u, v) (METHOD.md: `u' = 0.5 + atan2(d.x, d.z) / 2pi`,
`v' = acos(d.y) / pi`). A surface point p shows the environment in its own lookup
direction d(p): the layer's blend `Nb = normalize(gamma N* + (1 - gamma) N)` of the
proxy's pseudo normal N* and the model normal N interpolated there, then
`R = reflect(I, Nb)` (`reflect`, I the eye direction: perspective or orthographic) or
`R = Nb` (`normal`), in view or world space. So the solve is closed-form, no iteration:
`(u, v) = latlong(d(p))`, the reference's formulas (`normals.lookup`) at p itself. The
footprint's size, rotation and opacity (the keys' shape) turn and scale it about its
centre, so they do not change the solve.

What the solve does not promise:

- Poles. Where d(p) points straight up or down (v' = 0 or 1) the lat-long has no u':
  the formula gives the pole itself u' = 0.5 (atan2(0, 0) = 0), so the solve does too,
  and that is the only (u, v) whose texture centre the pole's lookup meets. Near a pole
  u' turns fast around it: a small move of p swings the solved u (a pinned highlight's
  u can swing between frames while its centre stays on p), and the footprint, a box in
  (u', v'), wraps around the pole, so the texture's shape there turns and smears with u.
- Clamping. A layer's keys clamp an interpolated v to their `v_range`; a solved v
  outside it would be held at the range's edge, off the point. The caller
  (tsuya.aim) refuses such a key.

`closest_face` finds the surface point a point given in mesh coordinates is taken to
(the closest point of the mesh's triangles, `closest_points`).

Everything is float64 numpy; points are world coordinates (the mesh after its turn).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from ..constants import NORMAL_MIN, TRIANGLE_FLAT
from .frame import Camera
from .latlong import to_latlong
from .normals import lookup
from .proxies import Proxy, as_proxy
from .vectors import BoolArray, FloatArray, normalize

FACE_CHUNK = 1 << 18  # faces searched for a closest point at a time (bounds the memory)


def surface_point(
    positions: npt.ArrayLike,
    normals: npt.ArrayLike,
    faces: npt.ArrayLike,
    face: npt.ArrayLike,
    bary: npt.ArrayLike,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Points on a triangle mesh: positions (n, 3), vertex normals (n, 3), faces (m, 3);
    face (k,) int and bary (k, 3) barycentrics. Returns p (k, 3) world points, n (k, 3)
    unit interpolated model normals (the face normal where they cancel, as the
    reference does) and ng (k, 3) unit face normals in the faces' winding."""
    pos = np.asarray(positions, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)[np.asarray(face, dtype=np.int64).reshape(-1)]
    b = np.asarray(bary, dtype=np.float64).reshape(-1, 3)
    tri = pos[f]
    p = np.einsum("ki,kij->kj", b, tri)
    ng = normalize(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]))
    n = np.einsum("ki,kij->kj", b, np.asarray(normals, dtype=np.float64)[f])
    nl = np.linalg.norm(n, axis=-1)
    n = np.where((nl > NORMAL_MIN)[:, None], n, ng)
    return p, normalize(n), ng


def eye_directions(camera: Camera, p: npt.ArrayLike) -> FloatArray:
    """(k, 3) unit world directions from the eye to world points p (k, 3): toward each
    point from the camera's position (perspective) or -V (orthographic)."""
    pts = np.asarray(p, dtype=np.float64).reshape(-1, 3)
    if camera.projection == "perspective":
        return normalize(pts - camera.position)
    out: FloatArray = np.broadcast_to(-camera.view_vector, pts.shape).copy()
    return out


def directions(
    camera: Camera,
    p: npt.ArrayLike,
    n: npt.ArrayLike,
    ng: npt.ArrayLike,
    proxy: Proxy | npt.ArrayLike,
    gamma: float,
    mode: str = "reflect",
    space: str = "view",
    radius_scale: float = 1.0,
) -> FloatArray:
    """(k, 3) unit lookup directions, in the environment's space, of a layer at surface
    points p (k, 3) world with unit model normals n (k, 3) and face normals ng (k, 3)
    (any orientation: meshes are two-sided, N is turned to the viewer's side as the
    reference turns it), seen by `camera`. proxy: a method.proxies Proxy or a centre
    point (3,) (a sphere); gamma, mode ("reflect" | "normal"), space ("view" |
    "world"): the layer's; radius_scale: what g(p) is divided by (the mesh radius, as
    the frame pass and the reference divide it; it matters only near PSEUDO_MIN)."""
    pts = np.asarray(p, dtype=np.float64).reshape(-1, 3)
    nm = normalize(np.asarray(n, dtype=np.float64).reshape(-1, 3))
    fn = np.asarray(ng, dtype=np.float64).reshape(-1, 3)
    d = eye_directions(camera, pts)
    fn = np.where((np.sum(fn * d, axis=-1) > 0)[:, None], -fn, fn)  # toward the viewer
    nm = np.where((np.sum(nm * fn, axis=-1) < 0)[:, None], -nm, nm)
    rot = camera.rot
    if camera.projection == "perspective":
        i = normalize(d @ rot)
    else:
        i = np.broadcast_to(np.array([0.0, 0.0, -1.0]), pts.shape).copy()
    g = as_proxy(proxy).vector(pts) / float(radius_scale)
    _, r = lookup(nm @ rot, i, g @ rot, gamma, mode, space, rot)
    return normalize(r)


def solve(
    camera: Camera,
    p: npt.ArrayLike,
    n: npt.ArrayLike,
    ng: npt.ArrayLike,
    proxy: Proxy | npt.ArrayLike,
    gamma: float,
    mode: str = "reflect",
    space: str = "view",
    radius_scale: float = 1.0,
) -> tuple[FloatArray, FloatArray]:
    """(u (k,), v (k,)): the highlight centres that land on surface points p (k, 3),
    u in [0, 1), v in [0, 1]; the arguments are `directions`'s."""
    u, v = to_latlong(directions(camera, p, n, ng, proxy, gamma, mode, space, radius_scale))
    u = np.mod(u, 1.0)
    return np.where(u >= 1.0, 0.0, u), v


def closest_points(q: npt.ArrayLike, tri: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """The closest point of each triangle to the point q (3,): tri (m, 3, 3) float64
    corners. Returns barycentrics (m, 3) and squared distances (m,) (Ericson, Real-Time
    Collision Detection 5.1.5: by the region of the triangle's plane q projects to).
    A degenerate triangle gives its nearest corner or edge point all the same."""
    qa = np.asarray(q, dtype=np.float64).reshape(3)
    t = np.asarray(tri, dtype=np.float64).reshape(-1, 3, 3)
    a, b, c = t[:, 0], t[:, 1], t[:, 2]
    ab, ac, ap = b - a, c - a, qa - a
    d1, d2 = np.sum(ab * ap, -1), np.sum(ac * ap, -1)
    bp, cp = qa - b, qa - c
    d3, d4 = np.sum(ab * bp, -1), np.sum(ac * bp, -1)
    d5, d6 = np.sum(ab * cp, -1), np.sum(ac * cp, -1)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    m = len(t)
    bary = np.zeros((m, 3))
    done = np.zeros(m, bool)

    def put(sel: BoolArray, w: FloatArray) -> None:  # w: (m, 3) candidate barycentrics
        take = sel & ~done
        bary[take] = w[take]
        done[take] = True

    one = np.ones(m)
    zero = np.zeros(m)
    with np.errstate(divide="ignore", invalid="ignore"):
        put((d1 <= 0) & (d2 <= 0), np.stack([one, zero, zero], -1))  # corner a
        put((d3 >= 0) & (d4 <= d3), np.stack([zero, one, zero], -1))  # corner b
        put((d6 >= 0) & (d5 <= d6), np.stack([zero, zero, one], -1))  # corner c
        s = d1 / (d1 - d3)
        put((vc <= 0) & (d1 >= 0) & (d3 <= 0), np.stack([1 - s, s, zero], -1))  # edge ab
        s = d2 / (d2 - d6)
        put((vb <= 0) & (d2 >= 0) & (d6 <= 0), np.stack([1 - s, zero, s], -1))  # edge ac
        s = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        put((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), np.stack([zero, 1 - s, s], -1))  # bc
        den = va + vb + vc
        v, w = vb / den, vc / den
        put(np.isfinite(v) & np.isfinite(w), np.stack([1 - v - w, v, w], -1))  # inside
    cross = np.cross(ab, ac)
    flat = np.sum(cross * cross, -1) <= TRIANGLE_FLAT * np.sum(ab * ab, -1) * np.sum(ac * ac, -1)
    bad = ~done | ~np.all(np.isfinite(bary), axis=-1) | flat
    if bad.any():  # no area: the nearest point of its three edges
        bary[bad] = _closest_on_edges(qa, t[bad])
    p = np.einsum("ki,kij->kj", bary, t)
    return bary, np.sum((p - qa) ** 2, axis=-1)


def closest_face(
    positions: npt.ArrayLike,
    faces: npt.ArrayLike,
    q: npt.ArrayLike,
    among: npt.ArrayLike | None = None,
) -> tuple[int, FloatArray | None]:
    """The face of a mesh (positions (n, 3), faces (m, 3); among `among` (k,) face
    indices, default all) with the closest point to q (3,), and that point's
    barycentrics (3,); (-1, None) where there is no face. Searched FACE_CHUNK faces at a
    time."""
    qa = np.asarray(q, np.float64)
    pos = np.asarray(positions, np.float64)
    fcs = np.asarray(faces, np.int64)
    ids = np.arange(len(fcs), dtype=np.int64) if among is None else np.asarray(among, np.int64)
    best, best_d, best_b = -1, np.inf, None
    for a in range(0, len(ids), FACE_CHUNK):
        f = ids[a : a + FACE_CHUNK]
        bary, d2 = closest_points(qa, pos[fcs[f]])
        j = int(np.argmin(d2))
        if d2[j] < best_d:
            best, best_d, best_b = int(f[j]), float(d2[j]), bary[j]
    return best, best_b


def _closest_on_edges(q: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(k, 3) barycentrics of the nearest point to q (3,) on the edges of triangles
    t (k, 3, 3) (those without area)."""
    best = np.full(len(t), np.inf)
    out = np.zeros((len(t), 3))
    for i, j in ((0, 1), (1, 2), (2, 0)):
        a, e = t[:, i], t[:, j] - t[:, i]
        ee = np.sum(e * e, -1)
        s = np.clip(np.sum((q - a) * e, -1) / np.where(ee > 0, ee, 1.0), 0.0, 1.0)
        d2 = np.sum((a + s[:, None] * e - q) ** 2, -1)
        take = d2 < best
        best = np.where(take, d2, best)
        w = np.zeros((len(t), 3))
        w[:, i], w[:, j] = 1.0 - s, s
        out[take] = w[take]
    return out
