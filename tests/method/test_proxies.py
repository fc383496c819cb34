"""Tests of tsuya.method.proxies: the proxies' pseudo-normal vectors on analytic shapes, the
PCA fits (volumes and nearly flat regions), and the hard cases (p at the centre or on the
axis, degenerate masks, one face, one vertex, bones)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import Delaunay

from tsuya.constants import PROXY_FLAT_CURVE, PROXY_FLAT_RATIO
from tsuya.errors import SpecError
from tsuya.method.angles import rotation
from tsuya.method.normals import blend
from tsuya.method.proxies import (
    CapsuleProxy,
    EllipsoidProxy,
    SphereProxy,
    fit_proxy,
    gl_capsule,
    gl_offsets,
    region,
)

SEED = 1601
ROT = rotation(25.0, -40.0) @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float)  # any turn
FAR = np.array([3e5, -1e5, 2e5])  # far from the origin: precision must hold


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def angle_deg(a, b):
    return np.degrees(np.arccos(np.clip(np.sum(unit(a) * unit(b), axis=-1), -1.0, 1.0)))


def transformed(mesh: trimesh.Trimesh, scale=(1.0, 1.0, 1.0), rot=ROT, shift=FAR):
    """(positions, normals, faces) of a mesh scaled per axis, turned by rot, moved by shift."""
    p = np.asarray(mesh.vertices, float) * scale
    n = unit(np.asarray(mesh.vertex_normals, float) / scale)  # normals transform by S^-1
    return p @ rot.T + shift, n @ rot.T, np.asarray(mesh.faces)


def disc(n_ring=24, rings=3, radius=1.0, uneven=False):
    """(positions, normals, faces): a flat disc in z = 0 wound and facing +z, Delaunay
    triangulated from rings of points (uneven: many more points on its right half)."""
    a = [np.linspace(0, 2 * np.pi, n_ring * r, endpoint=False) for r in range(1, rings + 1)]
    xy = [np.zeros((1, 2))] + [
        np.c_[np.cos(t), np.sin(t)] * radius * r / rings for r, t in enumerate(a, start=1)
    ]
    P = np.vstack(xy)
    if uneven:
        extra = np.random.default_rng(SEED).uniform(-1, 1, (600, 2)) * radius
        P = np.vstack([P, extra[(np.hypot(*extra.T) < 0.95 * radius) & (extra[:, 0] > 0.05)]])
    tri = Delaunay(P).simplices
    d1, d2 = P[tri[:, 1]] - P[tri[:, 0]], P[tri[:, 2]] - P[tri[:, 0]]
    tri = np.where((d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0] < 0)[:, None], tri[:, ::-1], tri)
    P = np.c_[P, np.zeros(len(P))]
    return P, np.tile([0.0, 0.0, 1.0], (len(P), 1)), tri


# ---------------------------------------------------------------- analytic vectors


def test_sphere_vector_is_p_minus_o_relative_to_an_origin():
    rng = np.random.default_rng(SEED)
    O = FAR + [0.1, 0.2, 0.3]
    s = SphereProxy(O)
    p = rng.normal(size=(100, 3))
    np.testing.assert_allclose(s.vector(p, origin=FAR), p - [0.1, 0.2, 0.3], atol=1e-10)
    np.testing.assert_array_equal(s.vector(p + FAR), (p + FAR) - O)


def test_ellipsoid_vector_is_the_surface_normal_and_linear_in_p():
    rng = np.random.default_rng(SEED + 1)
    radii = np.array([0.7, 0.3, 0.12])
    e = EllipsoidProxy(FAR, radii, ROT.T)  # rows: the turned x, y, z axes
    # points on the ellipsoid and the two tangents of its (theta, phi) parametrisation
    th, ph = rng.uniform(0.2, np.pi - 0.2, 200), rng.uniform(0, 2 * np.pi, 200)

    st, ct, sp, cp = np.sin(th), np.cos(th), np.sin(ph), np.cos(ph)
    p = (np.stack([st * cp, st * sp, ct], -1) * radii) @ ROT.T + FAR
    g = e.vector(p)
    d_th = np.stack([ct * cp, ct * sp, -st], -1)  # the parametrisation's tangents
    d_ph = np.stack([-st * sp, st * cp, np.zeros_like(th)], -1)
    for dt in (d_th, d_ph):
        np.testing.assert_allclose(np.sum(unit(g) * unit((dt * radii) @ ROT.T), -1), 0, atol=1e-9)
    assert np.all(np.sum(g * (p - FAR), -1) > 0)  # outward
    # linear (affine) in p: per-vertex interpolation across a triangle is exact
    a, b, c = p[:3]
    w = rng.dirichlet([1, 1, 1], 50)
    inside = w @ np.stack([a, b, c])
    np.testing.assert_allclose(e.vector(inside), w @ e.vector(np.stack([a, b, c])), atol=1e-9)
    # equal radii: the sphere's direction
    es = EllipsoidProxy(FAR, np.full(3, 0.4), ROT.T)
    np.testing.assert_allclose(unit(es.vector(p)), unit(p - FAR), atol=1e-12)


def test_capsule_vector_is_the_surface_normal_on_cylinder_and_caps():
    a, b, r = FAR + [0, 0, 0], FAR + [0, 2.0, 0], 0.3
    c = CapsuleProxy(a, b, r)
    # cylinder: normal radial; caps: normal from the end point
    phi = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    ring = np.stack([np.cos(phi), np.zeros(16), np.sin(phi)], -1)
    for y in (0.0, 0.7, 2.0):
        p = a + [0, y, 0] + r * ring
        np.testing.assert_allclose(unit(c.vector(p)), ring, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(c.vector(p), axis=-1), r, rtol=1e-9)
    top = b + r * unit(np.array([[0.3, 1.0, -0.2]]))
    np.testing.assert_allclose(unit(c.vector(top)), unit(top - b), atol=1e-9)
    bottom = a + r * unit(np.array([[0.1, -1.0, 0.4]]))
    np.testing.assert_allclose(unit(c.vector(bottom)), unit(bottom - a), atol=1e-9)
    # a zero-length segment is a sphere about its end
    np.testing.assert_allclose(CapsuleProxy(a, a, r).vector(top), top - a, atol=1e-9)


def test_gl_offsets_and_capsule_uniform_give_the_vector():
    """The GL attribute (per vertex) plus the shader's clamp (per fragment) reproduce the
    float64 vector: the capsule's clamp done here in numpy as shaders/shade.frag does it."""
    rng = np.random.default_rng(SEED + 2)
    p = rng.normal(size=(300, 3)) * 2.0 + FAR
    scale = 1.7
    c = CapsuleProxy(FAR + [0.2, -1, 0], FAR + [0.1, 1.5, 0.3], 0.4)
    po = gl_offsets(c, p, scale).astype(np.float64)
    ax, L = np.array(gl_capsule(c, scale)[:3]), gl_capsule(c, scale)[3]
    po -= np.clip(po @ ax, 0.0, L)[:, None] * ax
    np.testing.assert_allclose(po, c.vector(p) / scale, atol=1e-6)
    for prox in (SphereProxy(FAR), EllipsoidProxy(FAR, np.array([1.0, 0.5, 0.2]), ROT)):
        np.testing.assert_allclose(gl_offsets(prox, p, scale), prox.vector(p) / scale, rtol=1e-6)


# ---------------------------------------------------------------- fits: volumes


def test_sphere_auto_on_a_volume_is_the_bbox_centre_of_the_masked_faces():
    ico = trimesh.creation.icosphere(3)
    p, n, f = transformed(ico, scale=(1.0, 0.8, 0.6))
    mask = p[f].mean(axis=1)[:, 1] > FAR[1]  # half of it, still a volume (spread ratio ~0.5)
    s = fit_proxy(p, f, mask, {"kind": "sphere", "center": "auto"}, normals=n)
    pts = p[np.unique(f[mask])]
    np.testing.assert_array_equal(s.center, (pts.min(0) + pts.max(0)) / 2.0)
    assert s.fit == "bbox" and s.record()["radius"] is None
    whole = fit_proxy(p, f, None, {"kind": "sphere"}, normals=n)
    np.testing.assert_array_equal(whole.center, (p.min(0) + p.max(0)) / 2.0)


def test_ellipsoid_auto_fits_an_ellipsoid_mesh():
    radii = np.array([0.9, 0.5, 0.3])
    p, n, f = transformed(trimesh.creation.icosphere(5), scale=radii)
    e = fit_proxy(p, f, None, {"kind": "ellipsoid"}, normals=n)
    assert e.fit == "pca"
    np.testing.assert_allclose(e.center, FAR, atol=2e-3)
    np.testing.assert_allclose(e.radii, radii, rtol=0.01)
    # axes by decreasing radius: the turned x, y, z (each up to sign)
    np.testing.assert_allclose(np.abs(np.sum(e.axes * ROT.T, axis=1)), 1.0, atol=1e-4)
    # its normals are the mesh's own (smooth) normals, to a fraction of a degree
    assert np.percentile(angle_deg(e.vector(p), n), 99) < 0.6


def test_capsule_auto_fits_a_capsule_mesh():
    length, r = 1.6, 0.25
    p, n, f = transformed(trimesh.creation.capsule(height=length, radius=r, count=[32, 32]))
    c = fit_proxy(p, f, None, {"kind": "capsule"}, normals=n)
    assert c.fit == "pca"
    assert c.radius == pytest.approx(r, rel=0.01)
    ends = np.stack([FAR - ROT[:, 2] * length / 2, FAR + ROT[:, 2] * length / 2])
    got = np.stack([c.a, c.b])
    if np.linalg.norm(got[0] - ends[0]) > np.linalg.norm(got[0] - ends[1]):
        got = got[::-1]
    np.testing.assert_allclose(got, ends, atol=0.01 * length)
    assert np.percentile(angle_deg(c.vector(p), n), 99) < 2.0


def test_fit_is_area_weighted_not_vertex_weighted():
    """A disc cut four times finer on one half has the same centre and eyeball."""
    even = fit_proxy(*_disc_args(disc()), {"kind": "sphere"})
    uneven = fit_proxy(*_disc_args(disc(uneven=True)), {"kind": "sphere"})
    np.testing.assert_allclose(uneven.center, even.center, atol=0.02)
    vp, _, vf = disc(uneven=True)
    assert vp[np.unique(vf)].mean(axis=0)[0] > 0.1  # the vertices alone would lean right


def _disc_args(d):
    return d[0], d[2], None


# ---------------------------------------------------------------- fits: flat regions


@pytest.mark.parametrize("tilt", [0.0, 35.0])
def test_flat_region_gets_an_eyeball_behind_it(tilt):
    p, n, f = disc(radius=0.02)
    R = rotation(tilt, 20.0)
    p, n = p @ R.T + FAR, n @ R.T
    s = fit_proxy(p, f, None, {"kind": "sphere"}, normals=n)
    normal = R @ [0.0, 0.0, 1.0]
    assert s.fit == "flat"
    # the half extent along the PCA axis: the rim polygon's, within 1e-3 of the radius
    assert s.radius == pytest.approx(PROXY_FLAT_CURVE * 0.02, rel=1e-3)
    np.testing.assert_allclose(s.center, FAR - s.radius * normal, atol=1e-7)
    # the centre's pseudo normal is the surface normal; the rim tilts by atan(1 / CURVE)
    g = s.vector(p)
    np.testing.assert_allclose(unit(g[0]), normal, atol=1e-9)
    rim = np.linalg.norm(p - FAR, axis=1) > 0.0199
    np.testing.assert_allclose(
        angle_deg(g[rim], n[rim]), np.degrees(np.arctan(1 / PROXY_FLAT_CURVE)), atol=0.02
    )


def test_flat_region_faces_its_vertex_normals_not_its_winding():
    p, n, f = disc(radius=0.5)
    # normals toward -z, winding toward +z: the eyeball goes to +z (behind the shading side)
    s = fit_proxy(p, f, None, {"kind": "sphere"}, normals=-n)
    assert s.center[2] == pytest.approx(PROXY_FLAT_CURVE * 0.5)
    # no normals: the winding decides
    s = fit_proxy(p, f, None, {"kind": "sphere"})
    assert s.center[2] == pytest.approx(-PROXY_FLAT_CURVE * 0.5)


def test_flat_hair_card_gets_a_cylinder_behind_it():
    w, L = 0.04, 0.5
    x = np.linspace(-w / 2, w / 2, 3)
    y = np.linspace(0, L, 12)
    X, Y = np.meshgrid(x, y)
    p = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], -1) + FAR
    idx = np.arange(X.size).reshape(X.shape)
    q = np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], -1).reshape(-1, 4)
    f = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])
    n = np.tile([0.0, 0.0, 1.0], (len(p), 1))
    c = fit_proxy(p, f, None, {"kind": "capsule"}, normals=n)
    assert c.fit == "flat" and c.radius == pytest.approx(PROXY_FLAT_CURVE * w / 2)
    np.testing.assert_allclose(np.abs(c.axis), [0, 1, 0], atol=1e-9)
    # across the card the normals tilt like a strand's; along it they do not
    g = unit(c.vector(p))
    np.testing.assert_allclose(g[:, 1], 0.0, atol=1e-9)
    edge = np.isclose(np.abs(p[:, 0] - FAR[0]), w / 2)
    np.testing.assert_allclose(
        angle_deg(g[edge], n[edge]), np.degrees(np.arctan(1 / PROXY_FLAT_CURVE)), atol=1e-6
    )
    # a given radius sets the curvature
    c2 = fit_proxy(p, f, None, {"kind": "capsule", "radius": 1.0}, normals=n)
    assert c2.radius == 1.0 and c2.a[2] == pytest.approx(FAR[2] - 1.0)


@pytest.mark.parametrize("half_angle,flat", [(10.0, True), (15.0, True), (30.0, False)])
def test_flatness_criterion_on_spherical_caps(half_angle, flat):
    """Stated criterion: smallest spread <= PROXY_FLAT_RATIO x middle spread; a spherical
    cap crosses it near 20 degrees (a hemisphere is 0.5, a disc 0)."""
    ico = trimesh.creation.icosphere(5)
    p, n, f = np.asarray(ico.vertices), np.asarray(ico.vertex_normals), np.asarray(ico.faces)
    cap = (p[f][:, :, 2] > np.cos(np.radians(half_angle))).all(axis=1)
    reg = region(p, f, cap, n, "f")
    ratio = reg.spread[2] / reg.spread[1]
    assert reg.flat == flat and (ratio <= PROXY_FLAT_RATIO) == flat, ratio
    assert abs(reg.normal @ [0, 0, 1]) == pytest.approx(1.0)


# ---------------------------------------------------------------- hard cases


def test_p_at_the_centre_or_on_the_axis_falls_back_to_the_model_normal():
    N = unit(np.array([[0.2, 0.1, 1.0], [0.0, -1.0, 0.3]]))
    s = SphereProxy(np.array([1.0, 2.0, 3.0]))
    c = CapsuleProxy(np.zeros(3), np.array([0.0, 1.0, 0.0]), 0.2)
    e = EllipsoidProxy(np.array([1.0, 2.0, 3.0]), np.array([1.0, 0.4, 0.1]), np.eye(3))
    pts = {
        "sphere centre": (s, np.array([[1.0, 2.0, 3.0]] * 2)),
        "ellipsoid centre": (e, np.array([[1.0, 2.0, 3.0]] * 2)),
        "capsule axis": (c, np.array([[0.0, 0.5, 0.0], [0.0, 1.0, 0.0]])),
        "capsule end": (c, np.array([[0.0, 0.0, 0.0]] * 2)),
    }
    for name, (prox, p) in pts.items():
        g = prox.vector(p)
        np.testing.assert_array_equal(g, 0.0, err_msg=name)
        for gamma in (0.5, 1.0):
            nb = blend(N, g, gamma)
            assert np.all(np.isfinite(nb)), name
            np.testing.assert_allclose(nb, N, atol=1e-15, err_msg=name)


def test_one_face_mask():
    p, n, f = disc(radius=1.0)
    mask = np.zeros(len(f), bool)
    mask[5] = True
    tri = p[f[5]]
    s = fit_proxy(p, f, mask, {"kind": "sphere"}, normals=n)
    assert s.fit == "flat" and s.center[2] < 0  # behind the face (normals +z)
    assert np.all(angle_deg(s.vector(tri), n[f[5]]) < np.degrees(np.arctan(1 / 1.5)))
    c = fit_proxy(p, f, mask, {"kind": "capsule"}, normals=n)
    assert c.fit == "flat" and c.a[2] < 0 and np.all(np.isfinite(c.vector(tri)))
    with pytest.raises(SpecError) as e:
        fit_proxy(p, f, mask, {"kind": "ellipsoid"}, normals=n, field="highlights[1].proxy")
    assert e.value.field == "highlights[1].proxy" and "nearly flat" in e.value.reason


def test_degenerate_pca_plane_and_line():
    p, n, f = disc()
    # a plane: sphere and capsule fit behind it; an ellipsoid cannot
    assert fit_proxy(p, f, None, {"kind": "sphere"}, normals=n).fit == "flat"
    assert fit_proxy(p, f, None, {"kind": "capsule"}, normals=n).fit == "flat"
    with pytest.raises(SpecError, match="nearly flat"):
        fit_proxy(p, f, None, {"kind": "ellipsoid"}, normals=n)
    # ... unless all of it is given
    e = fit_proxy(p, f, None, {"kind": "ellipsoid", "center": [0, 0, -1], "radii": [1, 1, 1],
                               "axes": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]})  # fmt: skip
    assert e.fit == "given"
    # a line: every face has zero area
    line = np.c_[np.linspace(0, 1, 5), np.zeros(5), np.zeros(5)]
    lf = np.array([[0, 1, 2], [1, 2, 3], [2, 3, 4]])
    for kind in ("sphere", "ellipsoid", "capsule"):
        with pytest.raises(SpecError) as e:
            fit_proxy(line, lf, None, {"kind": kind}, field="highlights[0].proxy")
        assert e.value.field == "highlights[0].proxy"
        assert "no area" in e.value.reason and "5 points on a line" in e.value.reason


def test_fit_on_one_vertex_is_a_clear_error_never_nan():
    p = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    f = np.array([[0, 1, 2], [1, 1, 1]])  # face 1: one vertex three times
    mask = np.array([False, True])
    for kind in ("sphere", "ellipsoid", "capsule"):
        with pytest.raises(SpecError) as e:
            fit_proxy(p, f, mask, {"kind": kind}, field="highlights[2].proxy")
        assert e.value.field == "highlights[2].proxy" and "one point" in e.value.reason
    # with the centre given there is nothing to fit
    s = fit_proxy(p, f, mask, {"kind": "sphere", "center": [0, 0, -1]})
    assert s.fit == "given" and np.all(np.isfinite(s.vector(p)))
    # a given capsule segment: its radius is only described, from the vertex itself
    c = fit_proxy(p, f, mask, {"kind": "capsule", "segment": [[0, 0, 0], [0, 0, 1]]})
    assert c.radius == pytest.approx(1.0) and np.isfinite(c.radius)


def test_bones_name_centres_and_segment_ends():
    p, _, f = disc()
    bones = {"head": np.array([0.0, 1.5, 0.1]), "neck": np.array([0.0, 1.3, 0.0])}
    s = fit_proxy(p, f, None, {"kind": "sphere", "center": "head"}, bones)
    np.testing.assert_array_equal(s.center, bones["head"])
    c = fit_proxy(p, f, None, {"kind": "capsule", "segment": ["neck", [0, 2, 0]], "radius": 0.1},
                  bones)  # fmt: skip
    np.testing.assert_array_equal(c.a, bones["neck"])
    with pytest.raises(SpecError) as e:
        fit_proxy(p, f, None, {"kind": "ellipsoid", "center": "Head"}, bones, field="h.proxy")
    assert e.value.field == "h.proxy.center"
    assert "no bone 'Head'" in e.value.reason and "head, neck" in e.value.reason
    with pytest.raises(SpecError) as e:
        fit_proxy(p, f, None, {"kind": "capsule", "segment": ["neck", "hips"]}, bones, field="x")
    assert e.value.field == "x.segment[1]"
    with pytest.raises(SpecError) as e:
        fit_proxy(p, f, None, {"kind": "sphere", "center": "head"}, None, field="x")
    assert e.value.field == "x.center" and "not a humanoid" in e.value.reason


def test_given_axes_must_be_perpendicular():
    p, _, f = disc()
    spec = {"kind": "ellipsoid", "center": [0, 0, 0], "radii": [1, 1, 1]}
    with pytest.raises(SpecError) as e:
        fit_proxy(p, f, None, {**spec, "axes": [[1, 0, 0], [0.1, 1, 0], [0, 0, 1]]}, field="x")
    assert e.value.field == "x.axes" and "not perpendicular" in e.value.reason
    with pytest.raises(SpecError, match="zero"):
        fit_proxy(p, f, None, {**spec, "axes": [[1, 0, 0], [0, 0, 0], [0, 0, 1]]})
    e2 = fit_proxy(p, f, None, {**spec, "axes": [[2, 0, 0], [0, 3, 0], [0, 0, 0.5]]})
    np.testing.assert_allclose(e2.axes, np.eye(3))  # normalised
