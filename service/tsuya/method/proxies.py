"""Proxy shapes for pseudo normals: sphere, ellipsoid, capsule (the paper's future work).

The paper's pseudo normal `N* = normalize(p - O)` is the normal of a sphere about O. Each
proxy here gives an unnormalised pseudo-normal vector `g(p)` whose direction is N*:

- sphere (centre O): `g = p - O`.
- ellipsoid (centre c, unit axes e_i, radii r_i): the gradient of the quadric
  `q(p) = sum_i ((p - c) . e_i)^2 / r_i^2`, halved and scaled by `r_max^2`:
  `g = sum_i e_i ((p - c) . e_i) (r_max / r_i)^2`. It is LINEAR in p, so interpolating it
  per vertex across a flat triangle is exact (before the normalisation), as for the sphere.
- capsule (segment a-b, radius r): `g = p - q(p)`, q the closest point of the segment.
  It is linear in p only piecewise (cylinder, two caps), so the GL pass forms `p - a` per
  vertex (linear, exact) and takes the closest point per fragment (shaders/shade.frag);
  radius r does not change the direction, only where the auto fit puts the caps.

`fit_proxy` resolves a layer's proxy spec (`auto` parts fitted to the masked faces, bone
names looked up) into one of these. The fit is an area-weighted PCA of the masked
triangles (exact second moments, so it does not depend on how finely they are cut):

- a *volume* (not nearly flat): sphere `auto` is the bounding-box centre of the masked
  vertices (as before proxies existed); ellipsoid `auto` is the box in the PCA frame
  (centre, axes, half extents); capsule `auto` runs along the longest PCA axis with the
  mean of the two other half extents as its radius and its caps ending at the extent.
- a *nearly flat* region (smallest spread <= PROXY_FLAT_RATIO x the middle one: an iris,
  a decal, a hair card): sphere `auto` is an eyeball behind it, centre along the region's
  mean normal at a radius PROXY_FLAT_CURVE x its largest half extent; capsule `auto` is a
  cylinder behind it along its long axis, radius PROXY_FLAT_CURVE x its half width (a
  flat hair card gets the normals of a strand); an ellipsoid cannot be fitted (error).
  The mean normal is the area-weighted mean of the vertex normals (the shading normals),
  or of the face windings where those cancel.

Everything is float64 numpy. Points are handled relative to a local origin, so a mesh far
from the world origin loses no precision. Errors are `SpecError`s naming the field.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from ..constants import AXES_ORTHO_TOL, PROXY_AREA_REL, PROXY_FLAT_CURVE, PROXY_FLAT_RATIO
from ..errors import SpecError
from .vectors import FloatArray

KINDS = ("sphere", "ellipsoid", "capsule")


def _rel(p: npt.ArrayLike, origin: npt.ArrayLike | None, point: npt.ArrayLike) -> FloatArray:
    """(k, 3) `p + origin - point`: world offsets of points p given relative to origin."""
    p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
    o = np.zeros(3) if origin is None else np.asarray(origin, dtype=np.float64)
    out: np.ndarray = p + (o - np.asarray(point, dtype=np.float64))
    return out


def _floats(a: npt.ArrayLike) -> list[float]:
    return [float(x) for x in np.asarray(a, dtype=np.float64).reshape(-1)]


@dataclass(frozen=True)
class SphereProxy:
    """Sphere about `center` (3,) float64. radius: the fitted eyeball radius of a flat
    region (None otherwise: a sphere's pseudo normal does not depend on it).
    fit: "given", "bbox" (volume) or "flat" (eyeball behind a flat region)."""

    center: np.ndarray
    radius: float | None = None
    fit: str = "given"
    kind = "sphere"

    def vector(self, p: npt.ArrayLike, origin: npt.ArrayLike | None = None) -> FloatArray:
        """(k, 3) `p - O` for points p (k, 3) given relative to `origin` (3,) (default 0)."""
        return _rel(p, origin, self.center)

    def record(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "fit": self.fit,
            "center": _floats(self.center),
            "radius": None if self.radius is None else float(self.radius),
        }


@dataclass(frozen=True)
class EllipsoidProxy:
    """Ellipsoid: `center` (3,), `radii` (3,) > 0, `axes` (3, 3) unit rows e_i (radius
    r_i along e_i). fit: "given" or "pca" (some part fitted)."""

    center: np.ndarray
    radii: np.ndarray
    axes: np.ndarray
    fit: str = "given"
    kind = "ellipsoid"

    def vector(self, p: npt.ArrayLike, origin: npt.ArrayLike | None = None) -> FloatArray:
        """(k, 3) `sum_i e_i ((p - c) . e_i) (r_max / r_i)^2`, the quadric's gradient."""
        d = _rel(p, origin, self.center)
        r = np.asarray(self.radii, dtype=np.float64)
        w = (r.max() / r) ** 2
        out: np.ndarray = ((d @ self.axes.T) * w) @ self.axes
        return out

    def record(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "fit": self.fit,
            "center": _floats(self.center),
            "radii": _floats(self.radii),
            "axes": [_floats(e) for e in self.axes],
        }


@dataclass(frozen=True)
class CapsuleProxy:
    """Capsule: segment `a`-`b` (3,) each, `radius` > 0. A zero-length segment is a sphere
    about a. fit: "given", "pca" (volume) or "flat" (cylinder behind a flat region)."""

    a: np.ndarray
    b: np.ndarray
    radius: float
    fit: str = "given"
    kind = "capsule"

    @property
    def length(self) -> float:
        return float(np.linalg.norm(np.asarray(self.b, np.float64) - self.a))

    @property
    def axis(self) -> np.ndarray:
        """(3,) unit direction a -> b ((0, 0, 0) for a zero-length segment)."""
        L = self.length
        d = np.asarray(self.b, np.float64) - self.a
        return d / L if L > 0 else np.zeros(3)

    def vector(self, p: npt.ArrayLike, origin: npt.ArrayLike | None = None) -> FloatArray:
        """(k, 3) `p - q(p)`, q(p) the closest point of the segment to p."""
        d = _rel(p, origin, self.a)
        t = np.clip(d @ self.axis, 0.0, self.length)
        out: np.ndarray = d - t[:, None] * self.axis
        return out

    def record(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "fit": self.fit,
            "segment": [_floats(self.a), _floats(self.b)],
            "radius": float(self.radius),
        }


Proxy = SphereProxy | EllipsoidProxy | CapsuleProxy
PROXIES = (SphereProxy, EllipsoidProxy, CapsuleProxy)


def as_proxy(center: Proxy | npt.ArrayLike) -> Proxy:
    """A Proxy as is; a point (3,) as the paper's sphere about it."""
    if isinstance(center, PROXIES):
        return center
    return SphereProxy(np.asarray(center, dtype=np.float64).reshape(3))


def gl_offsets(proxy: Proxy, positions: npt.ArrayLike, scale: float) -> npt.NDArray[np.float32]:
    """(n, 3) float32 per-vertex attribute of the GL pass, formed in float64 then divided
    by `scale` (the mesh radius, to keep it near unit size) before the cast.

    Sphere and ellipsoid: `g(p) / scale` (linear in p: interpolation is exact). Capsule:
    `(p - a) / scale`; the fragment shader subtracts the closest segment point using
    `gl_capsule`."""
    p = np.asarray(positions, dtype=np.float64)
    if isinstance(proxy, CapsuleProxy):
        v = p - np.asarray(proxy.a, dtype=np.float64)
    else:
        v = proxy.vector(p)
    return (v / float(scale)).astype(np.float32)


def gl_capsule(proxy: CapsuleProxy, scale: float) -> tuple[float, float, float, float]:
    """(axis x, y, z, length / scale): the capsule uniform of shaders/shade.frag."""
    ax = proxy.axis
    return (float(ax[0]), float(ax[1]), float(ax[2]), proxy.length / float(scale))


# ---------------------------------------------------------------- the fit


@dataclass
class Region:
    """Area-weighted PCA of a set of triangles (see `region`).

    origin (3,): local origin (bbox centre of the vertices); centroid (3,) world;
    axes (3, 3): unit rows e1, e2, e3 by decreasing spread (e3 = e1 x e2); spread (3,):
    standard deviations along them; lo, hi (3,): extent of the vertices along each axis
    about the centroid; normal (3,): e3 turned to the region's mean normal; vertices
    (k, 3): the distinct vertices relative to origin; flat: see PROXY_FLAT_RATIO."""

    origin: np.ndarray
    centroid: np.ndarray
    axes: np.ndarray
    spread: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    normal: np.ndarray
    vertices: np.ndarray
    flat: bool

    @property
    def half(self) -> np.ndarray:
        """(3,) half extents along the axes."""
        out: np.ndarray = (self.hi - self.lo) / 2.0
        return out

    def box_center(self, axes_used: int = 3) -> np.ndarray:
        """(3,) world centre of the extent along the first `axes_used` axes (the others at
        the centroid)."""
        mid = (self.hi + self.lo) / 2.0
        mid[axes_used:] = 0.0
        out: np.ndarray = self.centroid + mid @ self.axes
        return out


def region(
    positions: npt.ArrayLike,
    faces: npt.ArrayLike,
    face_mask: npt.ArrayLike | None,
    normals: npt.ArrayLike | None,
    field: str,
) -> Region:
    """PCA of the masked triangles. positions (n, 3) float64, faces (m, 3) int,
    face_mask (m,) bool or None (all faces), normals (n, 3) vertex normals or None.
    Raises SpecError(field) when the faces have no area (one point, or all on a line)."""
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    fcs = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if face_mask is not None:
        fcs = fcs[np.asarray(face_mask, dtype=bool).reshape(-1)]
    if len(fcs) == 0:
        raise SpecError(field, "no faces to fit a proxy to")
    vid = np.unique(fcs)
    pts = pos[vid]
    origin = (pts.min(axis=0) + pts.max(axis=0)) / 2.0
    tri = pos[fcs] - origin  # (f, 3, 3)
    cr = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(cr, axis=-1)
    total = float(area.sum())
    extent = float(np.max(pts.max(axis=0) - pts.min(axis=0)))
    distinct = len(np.unique(pts, axis=0))
    if extent == 0.0 or not total > PROXY_AREA_REL * extent * extent:
        what = "one point" if distinct == 1 else f"{distinct} points on a line"
        raise SpecError(
            field,
            f"cannot fit a proxy: the masked faces have no area ({what}); "
            "give the proxy's centre or segment",
        )
    # Exact moments of uniform density on each triangle: mean (a + b + c) / 3,
    # E[x x^T] = (a a^T + b b^T + c c^T + s s^T) / 12 with s = a + b + c.
    s = tri.sum(axis=1)
    centroid = (area @ s) / (3.0 * total)
    second = np.einsum("f,fvi,fvj->ij", area, tri, tri) + np.einsum("f,fi,fj->ij", area, s, s)
    cov = second / (12.0 * total) - np.outer(centroid, centroid)
    w, V = np.linalg.eigh((cov + cov.T) / 2.0)
    e1, e2 = V[:, 2], V[:, 1]
    axes = np.stack([e1, e2, np.cross(e1, e2)])
    spread = np.sqrt(np.maximum(w[::-1], 0.0))
    rel = pts - origin
    proj = (rel - centroid) @ axes.T
    lo, hi = proj.min(axis=0), proj.max(axis=0)
    flat = bool(spread[2] <= PROXY_FLAT_RATIO * spread[1])
    e3 = axes[2]
    side = 0.0
    if normals is not None:
        nrm = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
        side = float((area @ nrm[fcs].sum(axis=1)) @ e3)
    if abs(side) <= 1e-9 * total:  # the normals cancel (a closed or symmetric region): no side
        side = float(cr.sum(axis=0) @ e3)  # the windings, where the normals cancel
    normal = -e3 if side < 0.0 else e3
    return Region(origin, origin + centroid, axes, spread, lo, hi, normal, rel, flat)


def bone_position(name: str, bones: Mapping[str, npt.ArrayLike] | None, field: str) -> FloatArray:
    """(3,) float64 rest position of humanoid bone `name`; SpecError(field) naming the
    bones there are when it is not one."""
    if not bones:
        raise SpecError(
            field, f"no bone {name!r}; the mesh's humanoid bones: none (not a humanoid)"
        )
    if name not in bones:
        have = ", ".join(sorted(bones))
        raise SpecError(field, f"no bone {name!r}; the mesh's humanoid bones: {have}")
    p = np.asarray(bones[name], dtype=np.float64).reshape(-1)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise SpecError(field, f"bone {name!r} has no finite position")
    return p


def _point(
    value: str | npt.ArrayLike, bones: Mapping[str, npt.ArrayLike] | None, field: str
) -> FloatArray | None:
    """A given point (3 numbers) or a bone name -> (3,) float64; "auto" -> None."""
    if isinstance(value, str):
        return None if value == "auto" else bone_position(value, bones, field)
    p = np.asarray(value, dtype=np.float64).reshape(-1)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise SpecError(field, "must be three finite numbers, a bone name or 'auto'")
    return p


def _axes(value: npt.ArrayLike, field: str) -> FloatArray:
    a = np.asarray(value, dtype=np.float64)
    if a.shape != (3, 3) or not np.all(np.isfinite(a)):
        raise SpecError(field, "must be three axes of three finite numbers")
    n = np.linalg.norm(a, axis=1)
    if np.any(n == 0.0):
        raise SpecError(field, f"axis {int(np.argmin(n))} is zero")
    a = a / n[:, None]
    for i, j in ((0, 1), (0, 2), (1, 2)):
        if abs(a[i] @ a[j]) > AXES_ORTHO_TOL:
            raise SpecError(
                field,
                f"axes {i} and {j} are not perpendicular (cos {a[i] @ a[j]:.4g}, "
                f"tolerance {AXES_ORTHO_TOL:g})",
            )
    out: np.ndarray = a
    return out


def _flat_ellipsoid(reg: Region, field: str) -> SpecError:
    ratio = reg.spread[2] / reg.spread[1]
    return SpecError(
        field,
        f"the masked faces are nearly flat (spread ratio {ratio:.3g} <= {PROXY_FLAT_RATIO:g}): "
        "an ellipsoid needs a volume; use kind 'sphere' (its auto fit puts an eyeball "
        "behind a flat region) or 'capsule', or give center, radii and axes",
    )


def fit_proxy(
    positions: np.ndarray,
    faces: np.ndarray,
    face_mask: np.ndarray | None,
    spec: Mapping[str, Any],
    bones: Mapping[str, npt.ArrayLike] | None = None,
    normals: np.ndarray | None = None,
    field: str = "proxy",
) -> Proxy:
    """Resolve a layer's proxy spec into a Proxy.

    positions (n, 3) float64 and faces (m, 3) int: the mesh; face_mask (m,) bool or None:
    the faces the layer covers (its `auto` parts are fitted to them); spec: a mapping
    with "kind" ("sphere", "ellipsoid", "capsule") and that kind's fields, each given or
    "auto" (default): sphere "center"; ellipsoid "center", "radii", "axes"; capsule
    "segment" ([end, end]), "radius". A centre or segment end may be a bone name, looked
    up in `bones` (name -> (3,) float64). normals (n, 3) vertex normals orient a flat
    region (see `region`). field: the spec's dotted path, used in every error (the
    sub-field is appended, e.g. "highlights[0].proxy.center").
    """
    kind = spec.get("kind", "sphere")
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    reg_cache: list[Region] = []

    def reg() -> Region:
        if not reg_cache:
            reg_cache.append(region(pos, faces, face_mask, normals, field))
        return reg_cache[0]

    if kind == "sphere":
        c = _point(spec.get("center", "auto"), bones, f"{field}.center")
        if c is not None:
            return SphereProxy(c)
        r = reg()
        if r.flat:
            R = PROXY_FLAT_CURVE * float(r.half[0])
            return SphereProxy(r.box_center(2) - R * r.normal, R, "flat")
        pts = r.vertices
        return SphereProxy(r.origin + (pts.min(axis=0) + pts.max(axis=0)) / 2.0, None, "bbox")

    if kind == "ellipsoid":
        c = _point(spec.get("center", "auto"), bones, f"{field}.center")
        radii = spec.get("radii", "auto")
        axes = spec.get("axes", "auto")
        if c is not None and not isinstance(radii, str) and not isinstance(axes, str):
            return EllipsoidProxy(c, _radii(radii, f"{field}.radii"), _axes(axes, f"{field}.axes"))
        r = reg()
        if r.flat:
            raise _flat_ellipsoid(r, field)
        A = r.axes if isinstance(axes, str) else _axes(axes, f"{field}.axes")
        if c is None:
            proj = (r.vertices - (r.centroid - r.origin)) @ A.T
            c = r.centroid + ((proj.min(axis=0) + proj.max(axis=0)) / 2.0) @ A
        if isinstance(radii, str):
            rad = np.abs((r.vertices + (r.origin - c)) @ A.T).max(axis=0)
            if not np.all(rad > PROXY_FLAT_RATIO * rad.max()):
                raise _flat_ellipsoid(r, field)
        else:
            rad = _radii(radii, f"{field}.radii")
        return EllipsoidProxy(c, rad, A, "pca")

    if kind == "capsule":
        seg = spec.get("segment", "auto")
        radius = spec.get("radius", "auto")
        if not isinstance(radius, str) and not float(radius) > 0.0:
            raise SpecError(f"{field}.radius", f"must be positive, not {radius}")
        if not isinstance(seg, str):
            if len(seg) != 2:
                raise SpecError(f"{field}.segment", "must be two ends")
            a = _point(seg[0], bones, f"{field}.segment[0]")
            b = _point(seg[1], bones, f"{field}.segment[1]")
            if a is None or b is None:
                raise SpecError(f"{field}.segment", "both ends must be given (or 'auto')")
            if isinstance(radius, str):  # a descriptor only: the mean distance to the segment
                d = CapsuleProxy(a, b, 1.0).vector(_masked_vertices(pos, faces, face_mask))
                rr = float(np.mean(np.linalg.norm(d, axis=-1)))
                radius = rr if rr > 0.0 else 1.0
            return CapsuleProxy(a, b, float(radius))
        r = reg()
        e1 = r.axes[0]
        if r.flat:
            R = PROXY_FLAT_CURVE * float(r.half[1]) if isinstance(radius, str) else float(radius)
            mid = r.box_center(2) - R * r.normal
            h = float(r.half[0])
            return CapsuleProxy(mid - h * e1, mid + h * e1, R, "flat")
        R = float(r.half[1] + r.half[2]) / 2.0 if isinstance(radius, str) else float(radius)
        mid = r.box_center(3)
        h = max(float(r.half[0]) - R, 0.0)
        return CapsuleProxy(mid - h * e1, mid + h * e1, R, "pca")

    raise SpecError(f"{field}.kind", f"must be one of {', '.join(KINDS)}, not {kind!r}")


def _radii(value: npt.ArrayLike, field: str) -> FloatArray:
    r = np.asarray(value, dtype=np.float64).reshape(-1)
    if r.shape != (3,) or not np.all(np.isfinite(r)) or not np.all(r > 0.0):
        raise SpecError(field, "must be three positive numbers")
    return r


def _masked_vertices(
    pos: FloatArray, faces: npt.ArrayLike, face_mask: npt.ArrayLike | None
) -> FloatArray:
    fcs = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if face_mask is not None:
        fcs = fcs[np.asarray(face_mask, dtype=bool).reshape(-1)]
    out: np.ndarray = pos[np.unique(fcs)]
    return out
