"""Tests of the float64 reference renderer (tsuya.method.reference)."""

from __future__ import annotations

import time
import tracemalloc
from dataclasses import replace

import numpy as np
import pytest
import trimesh

from tsuya.method import reference as ref
from tsuya.method.frame import Camera, Cel, Frame, Layer
from tsuya.method.latlong import Environment, to_latlong
from tsuya.method.normals import reflect
from tsuya.method.reference import Sphere, render_mesh, render_sphere, shade

# --- helpers ----------------------------------------------------------------------------


def disc_texture(n: int = 16) -> np.ndarray:
    """(n, n, 4) premultiplied white disc, opaque inside radius n/2 - 1, transparent outside."""
    yy, xx = np.mgrid[0:n, 0:n]
    r = np.hypot(xx + 0.5 - n / 2, yy + 0.5 - n / 2)
    a = (r < n / 2 - 1).astype(np.float64)
    return np.stack([a, a, a, a], axis=-1)


def gradient_background(h: int = 8, w: int = 16) -> np.ndarray:
    """A small smooth, asymmetric lat-long RGBA image (premultiplied, alpha 0.5)."""
    v, u = np.mgrid[0:h, 0:w]
    r = 0.5 * (u + 0.5) / w
    g = 0.5 * (v + 0.5) / h
    b = 0.25 + 0.1 * np.sin(2 * np.pi * (u + 0.5) / w)
    return np.stack([r, g, b, np.full_like(r, 0.5)], axis=-1)


def env(position=(0.5, 0.5), footprint=(0.2, 0.2), background=None) -> Environment:
    bg = np.zeros(4) if background is None else background
    return Environment(disc_texture(), footprint, position, bg)


def camera(
    w=65,
    h=65,
    projection="perspective",
    rx=0.0,
    ry=0.0,
    target=(0, 0, 0),
    distance=5.0,
    fov=30.0,
    ortho_height=2.0,
) -> Camera:
    return Camera(
        rx,
        ry,
        np.asarray(target, dtype=np.float64),
        distance,
        w,
        h,
        projection=projection,
        fov=fov,
        ortho_height=ortho_height,
    )


def frame(cam, layers=(), light=None, cel=None, base=(1.0, 1.0, 1.0)) -> Frame:
    L = cam.view_vector if light is None else np.asarray(light, dtype=np.float64)
    return Frame(cam, L, cel or Cel(), base_color=base, layers=list(layers))


UNIT = Sphere(np.zeros(3), 1.0)


# --- analytic single-direction checks -----------------------------------------------------


def test_centre_reflects_to_plus_z_and_samples_env_centre():
    cam = camera()
    p = np.array([[0.0, 0.0, 1.0]])
    n = p.copy()
    d = np.array([[0.0, 0.0, -1.0]])
    on = frame(cam, [Layer(env((0.5, 0.5)), np.zeros(3), gamma=1.0)])
    off = frame(cam, [Layer(env((0.0, 0.5)), np.zeros(3), gamma=1.0)])
    s_on = shade(on, p, n, None, d, None, 1.0)
    s_off = shade(off, p, n, None, d, None, 1.0)
    assert np.array_equal(s_on["R"][0], [0.0, 0.0, 1.0])  # exactly +Z
    u, v = to_latlong(s_on["R"][0])
    assert (float(u), float(v)) == (0.5, 0.5)
    assert s_on["highlight"][0, 3] == pytest.approx(1.0, abs=1e-12)
    assert s_off["highlight"][0, 3] == 0.0
    # The same through the renderer: the centre pixel of a 65x65 image (ss=1).
    r_on, r_off = render_sphere(on, UNIT, ss=1), render_sphere(off, UNIT, ss=1)
    assert np.allclose(r_on["Nb"][32, 32], [0, 0, 1], atol=1e-15)
    assert r_on["highlight"][32, 32, 3] == pytest.approx(1.0, abs=1e-12)
    assert r_off["highlight"][32, 32, 3] == 0.0
    assert r_on["Z"][32, 32] == pytest.approx(4.0, abs=1e-12)
    assert r_on["face_id"][32, 32] == -1


@pytest.mark.parametrize("rx,ry", [(0.0, 0.0), (20.0, 30.0), (-60.0, 135.0)])
def test_orthographic_reflection_matches_latlong_of_exact_vector(rx, ry):
    cam = camera(projection="orthographic", rx=rx, ry=ry)
    bg = gradient_background()
    fr = frame(cam, [Layer(env((0.6, 0.45), (0.3, 0.3), bg), np.zeros(3), gamma=1.0)])
    rng = np.random.default_rng(1)
    n_view = rng.normal(size=(50, 3))
    n_view[:, 2] = np.abs(n_view[:, 2]) + 0.05  # facing the camera
    n_view /= np.linalg.norm(n_view, axis=1, keepdims=True)
    n_world = n_view @ cam.rot.T
    p = n_world * 1.0
    d = np.broadcast_to(-cam.view_vector, p.shape)
    s = shade(fr, p, n_world, None, d, None, 1.0)
    expect = reflect(np.array([0.0, 0.0, -1.0]), n_view)
    assert np.allclose(s["N"], n_view, atol=1e-14)
    assert np.allclose(s["R"], expect, atol=1e-14)
    u, v = to_latlong(s["R"])
    ue, ve = to_latlong(expect)
    assert np.allclose(u, ue, atol=1e-12) and np.allclose(v, ve, atol=1e-12)
    assert np.allclose(s["highlight"], fr.layers[0].env.at_latlong(ue, ve), atol=1e-12)


def test_orthographic_45_degree_normal_reflects_to_plus_x():
    cam = camera(projection="orthographic")
    fr = frame(cam, [Layer(env(), np.zeros(3))])
    c = np.sqrt(0.5)
    s = shade(fr, [[c, 0, c]], [[c, 0, c]], None, [[0, 0, -1]], None, 1.0)
    assert np.allclose(s["R"][0], [1, 0, 0], atol=1e-15)
    u, v = to_latlong(s["R"][0])
    assert float(u) == pytest.approx(0.75, abs=1e-15) and float(v) == pytest.approx(0.5, abs=1e-15)


def test_world_space_lookup_rotates_by_camera():
    cam = camera(ry=90.0)  # camera on +X
    fr = frame(cam, [Layer(env(), np.zeros(3), space="world")])
    V = cam.view_vector
    s = shade(fr, V[None], V[None], None, -V[None], None, 1.0)
    assert np.allclose(s["R"][0], [1, 0, 0], atol=1e-15)  # rot @ (0,0,1) = V
    frv = frame(cam, [Layer(env(), np.zeros(3), space="view")])
    assert np.allclose(
        shade(frv, V[None], V[None], None, -V[None], None, 1.0)["R"][0], [0, 0, 1], atol=1e-15
    )


def test_layers_composite_in_order_and_alpha_clamps():
    cam = camera()
    red = Environment(np.zeros((2, 2, 4)), (0.1, 0.1), (0.5, 0.5), np.array([1.0, 0, 0, 1.0]))
    blue = Environment(np.zeros((2, 2, 4)), (0.1, 0.1), (0.5, 0.5), np.array([0, 0, 0.5, 0.5]))
    args = ([[0, 0, 1.0]], [[0, 0, 1.0]], None, [[0, 0, -1.0]], None, 1.0)
    s = shade(frame(cam, [Layer(red, np.zeros(3)), Layer(blue, np.zeros(3))]), *args)
    assert np.allclose(s["highlight"][0], [0.5, 0, 0.5, 1.0], atol=1e-15)  # blue over red
    s = shade(frame(cam, [Layer(blue, np.zeros(3)), Layer(red, np.zeros(3))]), *args)
    assert np.allclose(s["highlight"][0], [1.0, 0, 0, 1.0], atol=1e-15)  # red covers blue
    s = shade(frame(cam, [Layer(blue, np.zeros(3), intensity=3.0)]), *args)
    assert np.allclose(s["highlight"][0], [0, 0, 1.5, 1.0], atol=1e-15)  # rgb free, alpha <= 1
    # beauty = highlight over diffuse
    assert np.allclose(s["beauty"], s["highlight"] + (1 - s["highlight"][:, 3:]) * s["diffuse"])


# --- cel ---------------------------------------------------------------------------------


def test_cel_lit_and_shade_at_centre():
    cam = camera(rx=10.0, ry=-40.0)
    cel = Cel(threshold=0.0, softness=0.0, lit=(1.0, 0.9, 0.8), shade=(0.3, 0.2, 0.5))
    base = (0.8, 0.6, 0.4)
    lit = render_sphere(frame(cam, light=cam.view_vector, cel=cel, base=base), UNIT, ss=1)
    dark = render_sphere(frame(cam, light=-cam.view_vector, cel=cel, base=base), UNIT, ss=1)
    assert np.allclose(lit["diffuse"][32, 32], [0.8, 0.54, 0.32, 1.0], atol=1e-15)
    assert np.allclose(dark["diffuse"][32, 32], [0.24, 0.12, 0.2, 1.0], atol=1e-15)
    assert np.allclose(lit["beauty"][32, 32], lit["diffuse"][32, 32])  # no layers
    assert lit["beauty"][0, 0, 3] == 0.0  # corner misses


# --- coverage and silhouettes ---------------------------------------------------------------


def test_orthographic_coverage_is_disc_area():
    r, H = 0.8, 128
    cam = camera(w=H, h=H, projection="orthographic", distance=5.0, ortho_height=2.0)
    res = render_sphere(frame(cam), Sphere(np.zeros(3), r), ss=4)
    pixel = 2.0 / H
    expect = np.pi * r * r / pixel**2
    assert abs(res["coverage"].sum() - expect) / expect < 0.005
    assert np.allclose(res["beauty"][..., 3], res["coverage"])
    assert np.allclose(res["diffuse"][..., 3], res["coverage"])


# The last case: a camera 1e6 radii away with a narrow lens (disc radius ~40 px).
@pytest.mark.parametrize(
    "D,fov", [(5.0, 30.0), (3.0, 60.0), (1e6, float(np.degrees(2 * np.arctan(64.5e-6 / 40))))]
)
def test_perspective_coverage_is_tangent_cone_disc(D, fov):
    H = 129  # odd: the centre pixel's ray is the optical axis
    cam = camera(w=H, h=H, distance=D, fov=fov)
    res = render_sphere(frame(cam), UNIT, ss=4)
    # Tangent cone half-angle asin(r / D); image-plane radius tan of it.
    rho = (H / 2) * np.tan(np.arcsin(1.0 / D)) / np.tan(np.radians(fov) / 2)
    expect = np.pi * rho**2
    assert abs(res["coverage"].sum() - expect) / expect < 0.01
    assert res["Z"][H // 2, H // 2] == pytest.approx(D - 1.0, rel=1e-12)
    if D > 1e3:
        # Seen from 1e6 radii the view is orthographic to ~1e-6: the normals must agree
        # with an orthographic render to 1e-5 (a naive b^2 - c discriminant, which
        # cancels 12 digits here, is off by ~1e-4).
        ortho = replace(
            cam, projection="orthographic", ortho_height=2 * D * np.tan(np.radians(fov) / 2)
        )
        ro = render_sphere(frame(ortho), UNIT, ss=1)
        rp = render_sphere(frame(cam), UNIT, ss=1)
        use = (ro["N"][..., 2] > 0.1) & (rp["N"][..., 2] > 0.1)
        assert use.sum() > 3000
        assert np.abs(ro["N"][use] - rp["N"][use]).max() < 1e-5


def test_sphere_far_from_origin_matches_origin():
    bg = gradient_background()
    cel = Cel(threshold=0.1, softness=0.2)
    light = np.array([0.6, 0.3, 0.74])
    light /= np.linalg.norm(light)

    def run(C, projection):
        cam = camera(
            w=48,
            h=40,
            projection=projection,
            rx=15.0,
            ry=25.0,
            target=C,
            distance=4.0,
            ortho_height=2.5,
        )
        lay = [
            Layer(env((0.55, 0.4), (0.3, 0.3), bg), C + np.array([0.1, 0.2, -0.1]), gamma=0.7),
            Layer(
                env((0.3, 0.6), (0.4, 0.2)),
                C,
                gamma=0.3,
                lookup="normal",
                space="world",
                intensity=0.8,
            ),
        ]
        return render_sphere(frame(cam, lay, light=light, cel=cel), Sphere(C, 1.0), ss=2)

    far = np.array([1e6, 1e6, 1e6])
    for proj in ("perspective", "orthographic"):
        a, b = run(np.zeros(3), proj), run(far, proj)
        assert np.abs(a["beauty"] - b["beauty"]).max() < 1e-9, proj
        assert np.array_equal(a["coverage"], b["coverage"])
        assert np.abs(a["Z"] - b["Z"]).max() < 1e-9


# --- mesh --------------------------------------------------------------------------------


def mesh_frame(w=96, h=96, face_mask=None):
    cam = camera(w=w, h=h, rx=-10.0, ry=20.0)
    bg = gradient_background()
    lay = [
        Layer(
            env((0.45, 0.4), (0.35, 0.3), bg),
            np.array([0.1, 0.1, 0.0]),
            gamma=0.5,
            face_mask=face_mask,
        )
    ]
    light = np.array([0.7, 0.5, 0.5])
    return frame(cam, lay, light=light / np.linalg.norm(light), cel=Cel(softness=0.3))


ICO = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
ICO_N = np.asarray(ICO.vertex_normals, dtype=np.float64)

# Measured (96x96, ss=2, interior pixels, icosphere subdivisions=4 vs the exact sphere):
# beauty RMSE 6.7e-4 (max |d| 1.5e-2 where the cel terminator or a highlight edge moves),
# worst normal error 0.46 deg. The bounds leave about 3x / 2x margin.
ICO_RMSE = 2e-3
ICO_NORMAL_DEG = 1.0


def test_icosphere_matches_analytic_sphere():
    fr = mesh_frame()
    rs = render_sphere(fr, UNIT, ss=2)
    rm = render_mesh(fr, ICO.vertices, ICO_N, ICO.faces, ss=2, radius_scale=1.0)
    inner = (rs["coverage"] == 1) & (rm["coverage"] == 1)
    assert inner.sum() > 0.6 * rs["coverage"].sum()
    d = rs["beauty"][inner] - rm["beauty"][inner]
    rmse = float(np.sqrt(np.mean(d**2)))
    cosang = np.clip(np.sum(rs["N"][inner] * rm["N"][inner], axis=-1), -1, 1)
    ang = float(np.degrees(np.arccos(cosang)).max())
    print(
        f"icosphere vs sphere: beauty RMSE {rmse:.2e}, max |d| {np.abs(d).max():.2e}, "
        f"max normal error {ang:.3f} deg"
    )
    assert rmse < ICO_RMSE
    assert ang < ICO_NORMAL_DEG
    assert abs(rm["coverage"].sum() - rs["coverage"].sum()) / rs["coverage"].sum() < 0.01
    assert np.all(rm["face_id"][rm["coverage"] == 1] >= 0)
    assert np.all(rm["face_id"][rm["coverage"] == 0] == -1)


def test_two_sided_flip():
    fr = mesh_frame(w=64, h=64)
    a = render_mesh(fr, ICO.vertices, ICO_N, ICO.faces, ss=2)
    b = render_mesh(fr, ICO.vertices, -ICO_N, ICO.faces[:, ::-1], ss=2)  # both inverted
    c = render_mesh(fr, ICO.vertices, -ICO_N, ICO.faces, ss=2)  # normals only
    for other in (b, c):
        assert np.abs(a["beauty"] - other["beauty"]).max() < 1e-9
        assert np.abs(a["N"] - other["N"]).max() < 1e-9
    # The flip is what makes c right: its raw normals face away from the viewer.
    assert np.all(a["N"][a["coverage"] == 1][:, 2] > -1e-9)


def test_face_mask_puts_highlight_on_upper_half():
    verts = ICO.vertices
    upper = np.all(verts[ICO.faces][:, :, 1] > 1e-9, axis=1)
    cam = camera(w=64, h=64)
    white = Environment(np.zeros((2, 2, 4)), (0.1, 0.1), (0.5, 0.5), np.ones(4))
    fr = frame(cam, [Layer(white, np.zeros(3), face_mask=upper)])
    res = render_mesh(fr, verts, ICO_N, ICO.faces, ss=2)
    hl = res["highlight"][..., 3]
    assert hl[32:].max() == 0.0  # below the horizon: nothing
    assert hl[:32].max() == pytest.approx(1.0)  # above: the full highlight
    one = render_mesh(fr, verts, ICO_N, ICO.faces, ss=1)
    fid = one["face_id"]
    hit = fid >= 0
    assert np.all(one["highlight"][..., 3][hit & upper[np.maximum(fid, 0)]] == 1.0)
    assert np.all(one["highlight"][..., 3][hit & ~upper[np.maximum(fid, 0)]] == 0.0)
    with pytest.raises(ValueError):
        render_mesh(
            frame(cam, [Layer(white, np.zeros(3), face_mask=upper[:-1])]),
            verts,
            ICO_N,
            ICO.faces,
            ss=1,
        )


# --- degenerate pseudo normals -----------------------------------------------------------


def test_pseudo_normal_degenerate_cases_fall_back_to_n():
    cam = camera()
    p = np.array([[0.0, 0.0, 1.0]])
    d = np.array([[0.0, 0.0, -1.0]])
    for O, gamma in ((p[0], 1.0), (np.array([0.0, 0.0, 2.0]), 0.5)):
        fr = frame(cam, [Layer(env(), O, gamma=gamma)])
        s = shade(fr, p, p, None, d, None, 1.0)
        assert np.array_equal(s["Nb"][0], s["N"][0])
        res = render_sphere(fr, UNIT, ss=2)
        for k, v in res.items():
            assert np.all(np.isfinite(v)), k
        # centre pixel (ss=1: its one sample hits exactly p = (0, 0, 1))
        one = render_sphere(fr, UNIT, ss=1)
        assert np.array_equal(one["Nb"][32, 32], one["N"][32, 32])
        assert np.allclose(one["N"][32, 32], [0, 0, 1], atol=1e-15)


# --- sampling, chunking, memory ------------------------------------------------------------


def test_centre_aovs_do_not_depend_on_ss_and_chunks_do_not_matter(monkeypatch):
    fr = mesh_frame(w=40, h=30)
    a1 = render_sphere(fr, UNIT, ss=1)
    a2 = render_sphere(fr, UNIT, ss=2)
    a3 = render_sphere(fr, UNIT, ss=3)
    for k in ("N", "Nb", "Z", "face_id"):
        assert np.array_equal(a1[k], a2[k]) and np.array_equal(a1[k], a3[k]), k
    monkeypatch.setattr(ref, "CHUNK", 777)
    b2 = render_sphere(fr, UNIT, ss=2)
    m2 = render_mesh(fr, ICO.vertices, ICO_N, ICO.faces, ss=2)
    monkeypatch.undo()
    m2d = render_mesh(fr, ICO.vertices, ICO_N, ICO.faces, ss=2)
    for k in a2:
        assert np.array_equal(a2[k], b2[k]), k
        assert np.array_equal(m2[k], m2d[k]), k
    with pytest.raises(ValueError):
        render_sphere(fr, UNIT, ss=0)


def test_large_render_is_chunked():
    H = 512
    cam = camera(w=H, h=H, projection="orthographic", ortho_height=2.0)
    fr = frame(cam, [Layer(env(background=gradient_background()), np.zeros(3), gamma=0.6)])
    tracemalloc.start()
    t0 = time.perf_counter()
    res = render_sphere(fr, Sphere(np.zeros(3), 0.8), ss=4)
    dt = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    out_bytes = sum(v.nbytes for v in res.values())
    print(
        f"512x512 ss=4 sphere: {dt:.2f} s, peak traced {peak / 2**20:.0f} MiB "
        f"(outputs {out_bytes / 2**20:.0f} MiB)"
    )
    assert peak - out_bytes < 512 * 2**20
    expect = np.pi * 0.64 / (2.0 / H) ** 2
    assert abs(res["coverage"].sum() - expect) / expect < 0.002


# --- proxies ------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["ellipsoid", "capsule"])
def test_proxy_pseudo_normals_are_exact_at_the_hit_points(kind):
    """gamma 1: each pixel-centre Nb is the proxy's normal at the exact hit point (on the
    unit sphere, p = N in world space), and not the sphere's own."""
    from tsuya.method.proxies import CapsuleProxy, EllipsoidProxy

    proxy = (
        EllipsoidProxy(np.array([0.1, 0.0, -0.1]), np.array([1.5, 0.6, 0.3]), np.eye(3)[[2, 0, 1]])
        if kind == "ellipsoid"
        else CapsuleProxy(np.array([-0.2, -0.3, 0.0]), np.array([0.3, 0.4, 0.1]), 0.5)
    )
    cam = camera(rx=-20.0, ry=35.0)
    out = render_sphere(frame(cam, [Layer(env(), proxy, gamma=1.0)]), UNIT, ss=1)
    hit = out["coverage"] > 0
    n_world = out["N"][hit] @ cam.rot.T
    g = proxy.vector(n_world)
    want = (g / np.linalg.norm(g, axis=-1, keepdims=True)) @ cam.rot
    np.testing.assert_allclose(out["Nb"][hit], want, atol=1e-12)
    assert np.degrees(np.arccos(np.clip(np.sum(want * out["N"][hit], -1), -1, 1))).max() > 20
