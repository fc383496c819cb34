"""The aim solver (tsuya.method.aim) against the float64 reference: the solved (u, v) is
the reference's own lookup at the point, to rounding, for every proxy, gamma, lookup,
space and projection; a gaussian highlight placed there peaks on the point's projection
in a reference render (within 1 px; measured well under it)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from tests.support.highlights import gaussian, peak
from tsuya.method import aim as solver
from tsuya.method.frame import Camera, Cel, Frame, Layer
from tsuya.method.latlong import Environment
from tsuya.method.proxies import CapsuleProxy, EllipsoidProxy, SphereProxy
from tsuya.method.reference import Sphere, render_sphere, shade

PROXIES = {
    "sphere": SphereProxy(np.array([0.1, -0.2, -0.3])),
    "ellipsoid": EllipsoidProxy(np.array([0.0, 0.1, -0.2]), np.array([1.5, 1.0, 0.6]), np.eye(3)),
    "capsule": CapsuleProxy(np.array([0.0, -1.0, -0.2]), np.array([0.0, 1.0, -0.2]), 0.8),
}


def camera(projection="perspective", rx=10.0, ry=-25.0, size=129) -> Camera:
    return Camera(rx, ry, np.zeros(3), 5.0, size, size, projection, fov=30.0, ortho_height=2.4)


@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
@pytest.mark.parametrize("proxy", sorted(PROXIES))
@pytest.mark.parametrize("gamma", [0.0, 0.6, 1.0])
def test_solve_is_the_references_lookup_at_the_point(projection, proxy, gamma):
    """At 200 points of a bumpy surface (normals tilted off the sphere's, some facing
    away so the two-sided turn applies), for both lookups and spaces, the solve equals the
    (u', v') the reference shades there, to 1e-12."""
    rng = np.random.default_rng(7)
    cam = camera(projection)
    p = rng.normal(size=(200, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    n = p + 0.4 * rng.normal(size=p.shape)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    ng = np.where(rng.random((200, 1)) < 0.3, -p, p)  # windings of either side
    d = solver.eye_directions(cam, p)
    for mode in ("reflect", "normal"):
        for space in ("view", "world"):
            layer = Layer(
                Environment(gaussian(), (0.1, 0.1), (0.5, 0.5), np.zeros(4)),
                PROXIES[proxy], gamma, 1.0, mode, space,
            )  # fmt: skip
            ref = shade(Frame(cam, cam.view_vector, Cel(), layers=[layer]), p, n, ng, d, None, 1.7)
            u, v = solver.solve(cam, p, n, ng, PROXIES[proxy], gamma, mode, space, 1.7)
            du = (u - ref["uv"][:, 0, 0] + 0.5) % 1.0 - 0.5
            assert np.abs(du).max() < 1e-12 and np.abs(v - ref["uv"][:, 0, 1]).max() < 1e-12


@pytest.mark.parametrize(
    "projection,mode,space",
    [
        ("perspective", "reflect", "view"),
        ("perspective", "normal", "world"),
        ("orthographic", "reflect", "world"),
        ("orthographic", "normal", "view"),
    ],
)
def test_a_gaussian_placed_by_the_solve_peaks_on_the_point(projection, mode, space):
    """A reference render of the unit sphere (one sample per pixel centre) with the
    gaussian at the solved (u, v) of a point: its peak is within 1 px of the point's
    projection (measured: at most 0.03 px; a point whose lookup lies within a footprint
    of a pole is not among them: the footprint wraps round the pole there)."""
    cam = camera(projection)
    proxy = SphereProxy(np.array([0.0, 0.0, -0.4]))
    worst = 0.0
    for q in ([0.3, 0.4, 0.8], [-0.5, -0.2, 0.7], [0.15, 0.45, 0.75]):
        p = np.asarray(q, np.float64)[None] @ camera(projection).rot.T
        p /= np.linalg.norm(p)
        u, v = solver.solve(cam, p, p, p, proxy, 0.5, mode, space)
        env = Environment(gaussian(), (0.2, 0.2), (float(u[0]), float(v[0])), np.zeros(4))
        layer = Layer(env, proxy, 0.5, 1.0, mode, space)
        out = render_sphere(
            Frame(cam, cam.view_vector, Cel(), layers=[layer]), Sphere(np.zeros(3), 1.0), ss=1
        )
        xy, _ = cam.project(p[0])
        err = float(np.hypot(*(peak(out["highlight"][..., 3]) - xy)))
        worst = max(worst, err)
        assert err < 1.0, (q, err)
    print(f"{projection} {mode} {space}: worst peak error {worst:.3f} px")


@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
def test_project_inverts_the_pixel_rays(projection):
    cam = Camera(-20.0, 140.0, np.array([1.0, 2.0, 3.0]), 4.0, 320, 200, projection, fov=40.0)
    rng = np.random.default_rng(3)
    x, y = rng.uniform(0, 320, 50), rng.uniform(0, 200, 50)
    o, d = cam.rays(x, y)
    t = rng.uniform(0.5, 6.0, (50, 1))
    xy, depth = cam.project(o + t * d)
    assert np.allclose(xy, np.stack([x, y], -1), atol=1e-9)
    assert np.all(depth > 0)


def test_closest_points_match_trimesh():
    rng = np.random.default_rng(5)
    tri = rng.normal(size=(300, 3, 3))
    tri[:5, 1] = tri[:5, 0]  # degenerate: a segment
    tri[5:8, 1:] = tri[5:8, :1]  # degenerate: one point
    for q in rng.normal(size=(20, 3)) * 2.0:
        bary, d2 = solver.closest_points(q, tri)
        p = np.einsum("ki,kij->kj", bary, tri)
        want = trimesh.triangles.closest_point(tri, np.broadcast_to(q, (300, 3)))
        # trimesh 4.12 (the floor) gives NaN on a degenerate triangle, 5.x its closest point:
        # there the closest point of the segment (or the point) is worked out here
        bad = ~np.isfinite(want).all(axis=1)
        assert not bad[8:].any()
        a, b = tri[bad, 0], tri[bad, 2]
        ab = b - a
        t = np.clip(np.sum((q - a) * ab, 1) / np.maximum(np.sum(ab * ab, 1), 1e-300), 0, 1)
        want[bad] = a + t[:, None] * ab
        assert np.allclose(d2, np.sum((want - q) ** 2, axis=1), atol=1e-12)
        assert np.allclose(p, want, atol=1e-9)
        assert np.all(bary >= -1e-12) and np.allclose(bary.sum(axis=1), 1.0)


def test_the_pole_solves_to_u_one_half_the_only_centre_there():
    """A lookup straight up (the `normal` lookup of a point whose normal is view-space +Y)
    solves to v 0 and u 0.5: the lat-long's one u' of the pole, so the texture's centre
    meets the pole's lookup only there."""
    cam = camera(rx=0.0, ry=0.0)
    p = np.array([[0.0, 1.0, 0.0]])
    u, v = solver.solve(cam, p, p, p, SphereProxy(np.zeros(3)), 1.0, "normal", "view")
    assert (float(u[0]), float(v[0])) == (0.5, 0.0)
    env = Environment(gaussian(), (0.1, 0.1), (0.5, 0.0), np.zeros(4))
    assert env.at(np.array([0.0, 1.0, 0.0]))[3] == pytest.approx(gaussian()[32, 32, 3], abs=0.01)
    off = Environment(gaussian(), (0.1, 0.1), (0.3, 0.0), np.zeros(4))
    assert off.at(np.array([0.0, 1.0, 0.0]))[3] < 1e-6
