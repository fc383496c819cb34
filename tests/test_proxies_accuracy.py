"""Proxies, shaped footprints and lookup AOVs in the GL pass, measured against the float64
reference (tsuya.method.reference), never against GL's own earlier output.

Run with `pytest tests/test_proxies_accuracy.py -s` to see the measured errors. Bounds are
the llvmpipe measurements (Mesa 22.3.6, LLVM 15, EGL) with a margin of about 1.5x; the
measured values are written next to each bound.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
import pytest
import trimesh
from scipy.ndimage import binary_dilation, binary_erosion, label

from tests.support.paths import SHARED_ASSETS
from tests.support.sphere import (
    CEL,
    LIGHT,
    camera,
    errors,
    gl_render,
    icosphere,
    interior,
    ref_frame,
)
from tests.test_accuracy import BG, HL, letter_f
from tsuya.demo import sparkle_texture
from tsuya.errors import SpecError
from tsuya.io.meshes import MeshData, load_mesh
from tsuya.method.angles import direction
from tsuya.method.frame import Camera, Cel
from tsuya.method.keys import HighlightPath, Placement
from tsuya.method.latlong import to_latlong
from tsuya.method.normals import reflect
from tsuya.method.proxies import CapsuleProxy, EllipsoidProxy, SphereProxy, fit_proxy, region
from tsuya.method.reference import Sphere, render_mesh, render_sphere

SS = 3  # reference sub-samples per pixel side
CLEAR = np.zeros(4, np.float32)


# --- plumbing: one description of a layer for both renderers ---------------------------


def gl_frame(
    engine,
    mesh: MeshData,
    layers: list[dict],
    cam: Camera,
    mode: str,
    face_size: int = 256,
    aovs=(),
    cel: Cel = CEL,
    light=LIGHT,
    base: str = "color",
    aa: str = "none",
):
    """One GL frame (support.sphere.gl_render: the scene through the product path) of
    `mesh`: the FrameArrays.exr images as float64 and the GPU scene's defines."""
    return gl_render(
        engine, layers, cam, mode, face_size, aa, cel, mesh, aovs, light, base=base, defines=True
    )


def check(name, got, want, mask, bound, failure_dir):
    """RMSE and p99.9 of |got - want| over mask within bound, or diff images and a failure."""
    rmse, p999, mx = errors(got, want, mask)
    print(f"{name:<28} rmse {rmse:.5f} p99.9 {p999:.5f} max {mx:.5f}  (bound {bound})")
    if rmse > bound[0] or p999 > bound[1]:
        failure_dir.save_diff(name, want * mask[..., None], got * mask[..., None])
    assert rmse <= bound[0] and p999 <= bound[1], (name, rmse, p999)
    return rmse, p999


# --- 1. ellipsoid and capsule proxies on a mesh --------------------------------------------

# An ellipsoid and a capsule that are not the sphere they are drawn on, so their normals
# differ from the mesh's everywhere and the highlight is bent by them.
TURN = np.array([[0.8, 0.6, 0.0], [-0.6, 0.8, 0.0], [0.0, 0.0, 1.0]])
ELLIPSOID = EllipsoidProxy(np.array([0.1, -0.05, 0.0]), np.array([1.3, 0.7, 0.45]), TURN)
CAPSULE = CapsuleProxy(np.array([-0.1, -0.35, -0.2]), np.array([0.15, 0.4, -0.1]), 0.6)
# (RMSE, p99.9) bounds, 96^2 icosphere(3), aa none; measured (cube 256 / direct):
#   ellipsoid 0.0029 / 0.038, 0.0020 / 0.025; capsule 0.0023 / 0.028, 0.0022 / 0.026
PROXY_BOUND = {"cube": (0.0045, 0.060), "direct": (0.0035, 0.040)}


@pytest.mark.parametrize("mode", ["cube", "direct"])
@pytest.mark.parametrize("proxy", [ELLIPSOID, CAPSULE], ids=["ellipsoid", "capsule"])
def test_proxy_normals_match_the_reference(engine, failure_dir, mode, proxy):
    mesh = icosphere(3)
    spec = [dict(hl=HL, bg=BG, footprint=(0.3, 0.3), place=(0.47, 0.52), center=proxy)]
    cam = camera(-10.0, 15.0, w=96)
    ref = render_mesh(
        ref_frame(spec, cam), mesh.positions, mesh.normals, mesh.faces, ss=SS, radius_scale=1.0
    )
    got, _ = gl_frame(engine, mesh, spec, cam, mode)
    m = interior(ref["coverage"])
    check(f"{proxy.kind}_{mode}", got["beauty"], ref["beauty"], m, PROXY_BOUND[mode], failure_dir)
    # the proxy matters: the sphere the mesh is (its own normals) gives another picture
    other = render_mesh(
        ref_frame([{**spec[0], "center": SphereProxy(np.zeros(3))}], cam),
        mesh.positions,
        mesh.normals,
        mesh.faces,
        ss=1,
        radius_scale=1.0,
    )
    assert np.abs(other["beauty"] - ref["beauty"])[m].max() > 0.2


@dataclass(frozen=True)
class _PerVertexCapsule(SphereProxy):
    """The capsule's exact vector at each vertex, interpolated across the triangles (what
    a per-vertex GL evaluation gives): only for measuring the alternative."""

    capsule: CapsuleProxy | None = None

    def vector(self, p, origin=None):
        return self.capsule.vector(p, origin)


def test_capsule_per_fragment_beats_per_vertex(engine, failure_dir):
    """Why the capsule's closest point is taken per fragment (shaders/shade.frag): per
    vertex, the triangles that straddle a cap's boundary interpolate across the kink of
    `p - q(p)` and bend the highlight there. Coarse mesh (icosphere(2)), short segment
    (its caps begin at y = +-0.25, inside the visible surface), 96^2, direct mode.
    Measured RMSE / p99.9: per fragment 0.0039 / 0.031, per vertex 0.0233 / 0.263 (six
    and eight times worse; the per-fragment cost is one dot product and a clamp)."""
    mesh = icosphere(2)
    cap = CapsuleProxy(np.array([0.0, -0.25, 0.0]), np.array([0.0, 0.25, 0.0]), 0.8)
    spec = [dict(hl=letter_f(3), bg=BG, footprint=(0.35, 0.5), place=(0.5, 0.5), center=cap)]
    cam = camera(0.0, 10.0, w=96)
    ref = render_mesh(
        ref_frame(spec, cam), mesh.positions, mesh.normals, mesh.faces, ss=SS, radius_scale=1.0
    )
    m = interior(ref["coverage"])
    frag, d = gl_frame(engine, mesh, spec, cam, "direct")
    assert d["PROXY_CAPSULE"]
    vert, dv = gl_frame(
        engine, mesh, [{**spec[0], "center": _PerVertexCapsule(np.zeros(3), capsule=cap)}],
        cam, "direct",
    )  # fmt: skip
    assert not dv["PROXY_CAPSULE"]
    rf, pf = check("capsule_per_fragment", frag["beauty"], ref["beauty"], m, (0.006, 0.05),
                   failure_dir)  # fmt: skip
    rv, pv, _ = errors(vert["beauty"], ref["beauty"], m)
    print(f"capsule_per_vertex           rmse {rv:.5f} p99.9 {pv:.5f}")
    assert rv > 3.0 * rf and pv > 3.0 * pf, (rf, pf, rv, pv)


# --- 2. shaped footprints (keys' scale, rotation, opacity) ----------------------------------

SHAPED = {
    # name: view (rx, ry), placement
    "turned": ((10.0, 20.0), Placement(0.5, 0.5, (1.3, 0.7), 35.0, 0.6)),
    # centred on u = 0/1 behind the sphere, turned: both halves at the rim
    "seam": ((0.0, 0.0), Placement(0.0, 0.5, (1.2, 0.8), 50.0, 1.0)),
    # near the north pole (seen at the top of the sphere from rx = 0), turned
    "pole": ((0.0, 30.0), Placement(0.37, 0.07, (1.0, 0.7), -60.0, 0.8)),
}
# (RMSE, p99.9) bounds, 128^2 icosphere(5) vs the analytic sphere, aa none; measured
# (cube 256 / direct): turned 0.0029 / 0.040, 0.0013 / 0.017; seam 0.0039 / 0.054,
# 0.0016 / 0.020; pole 0.0036 / 0.045, 0.0023 / 0.031 (the plain scenes of
# tests/test_accuracy.py: up to 0.0036 / 0.047 in cube 256 mode)
SHAPED_BOUND = {"cube": (0.006, 0.080), "direct": (0.0035, 0.050)}


@cache
def _shaped_reference(name):
    view, pl = SHAPED[name]
    spec = [dict(hl=HL, bg=BG, footprint=(0.3, 0.3), place=pl)]
    return render_sphere(ref_frame(spec, camera(*view)), Sphere(np.zeros(3), 1.0), ss=4)


@pytest.mark.parametrize("mode", ["cube", "direct"])
@pytest.mark.parametrize("name", sorted(SHAPED))
def test_shaped_footprint_matches_the_reference(engine, failure_dir, mode, name):
    view, pl = SHAPED[name]
    spec = [dict(hl=HL, bg=BG, footprint=(0.3, 0.3), place=pl)]
    ref = _shaped_reference(name)
    got, d = gl_frame(engine, icosphere(5), spec, camera(*view), mode)
    assert d["FOOTPRINT_SHAPE"] == (mode == "direct")  # the cube pass has its own variant
    m = interior(ref["coverage"])
    check(f"shaped_{name}_{mode}", got["beauty"], ref["beauty"], m, SHAPED_BOUND[mode], failure_dir)
    # the shape is visible: the unshaped footprint gives another picture
    plain = render_sphere(
        ref_frame([{**spec[0], "place": pl.position}], camera(*view)), Sphere(np.zeros(3), 1.0)
    )
    assert np.abs(plain["beauty"] - ref["beauty"])[m].max() > 0.15
    if name == "seam":  # the turned highlight shows on both sides of the rim
        a = ref["highlight"][..., 3] * m
        assert a[:, :64].sum() > 5 and a[:, 64:].sum() > 5


# --- 3. lookup AOVs -------------------------------------------------------------------------

# |GL - reference| of the u/v AOVs at interior pixels away from the seam (u' within 0.02
# of 0/1) and the poles (v' within 0.03 of 0/1); measured max 1.4e-6 (u) and 5.0e-5 (v,
# acos near its steep ends), float32 normals and interpolation against float64 ray hits.
LOOKUP_TOL = 1e-4


def test_lookup_aovs_equal_the_reference_lookup_and_mask(engine, failure_dir):
    mesh = icosphere(4)
    uv = np.zeros((len(mesh.positions), 2), np.float32)  # a texture mask needs UVs
    mesh = MeshData(mesh.positions, mesh.normals, mesh.faces, None, uv0=uv)
    upper = mesh.positions[mesh.faces].mean(axis=1)[:, 1] > 0.1
    quarter = np.full((2, 2, 1), 0.25, np.float32)  # a texture mask of 0.25 everywhere
    spec = [
        dict(hl=HL, bg=BG, footprint=(0.3, 0.3), place=(0.5, 0.5), center=ELLIPSOID,
             face_mask=upper, name="a"),
        dict(hl=HL, footprint=(0.2, 0.2), place=(0.6, 0.4), gamma=0.0, lookup="normal",
             mask_image=quarter, name="b"),
    ]  # fmt: skip
    cam = camera(-15.0, 40.0, w=96)
    aovs = ("a.u", "a.v", "a.mask", "b.u", "b.v", "b.mask")
    got, d = gl_frame(engine, mesh, spec, cam, "cube", aovs=aovs)
    assert d["LOOKUP_AOVS"] and d["TARGET_LOOKUP_0"] == 1 and d["TARGET_LOOKUP_1"] == 2
    ref = render_mesh(
        ref_frame(spec, cam), mesh.positions, mesh.normals, mesh.faces, ss=1, radius_scale=1.0
    )
    fid = ref["face_id"]
    m = interior(ref["coverage"])
    for i, layer in enumerate("ab"):
        u, v = ref["uv"][..., i, 0], ref["uv"][..., i, 1]
        ok = m & (np.minimum(u, 1 - u) > 0.02) & (v > 0.03) & (v < 0.97)
        assert ok.sum() > 3000
        for j, what in enumerate("uv"):
            err = np.abs(got[f"{layer}.{what}"][..., 0] - ref["uv"][..., i, j])[ok]
            print(f"lookup {layer}.{what}: max {err.max():.2e}, mean {err.mean():.2e}")
            if err.max() > LOOKUP_TOL:
                failure_dir.save(f"{layer}_{what}_diff", np.abs(got[f"{layer}.{what}"][..., 0]
                                 - ref["uv"][..., i, j]) * ok * 100)  # fmt: skip
            assert err.max() <= LOOKUP_TOL, (layer, what, err.max())
    # the mask AOVs: layer a's face mask (away from its border), layer b's texture (0.25)
    face_up = np.where(fid >= 0, upper[np.clip(fid, 0, None)], False)
    border = binary_dilation(face_up, np.ones((3, 3))) & ~binary_erosion(face_up, np.ones((3, 3)))
    keep = m & ~border
    np.testing.assert_array_equal(got["a.mask"][..., 0][keep], face_up[keep].astype(float))
    np.testing.assert_array_equal(ref["mask"][..., 0][keep], face_up[keep].astype(float))
    np.testing.assert_array_equal(got["b.mask"][..., 0][m], 0.25)
    # nothing where there is no surface
    assert np.all(got["a.u"][ref["coverage"] == 0] == 0.0)


def test_a_compositor_replaces_the_highlight_from_the_aovs(engine, failure_dir):
    """The README's recipe: h = Env'(u, v) * mask * intensity from the layer's passes,
    over `diffuse`, gives the beauty a re-render with the highlight moved (and turned)
    gives. Differences: the recipe samples Env' bilinearly at one point per pixel where GL
    filters it over the pixel's footprint (mip level from the derivatives). Measured RMSE
    / p99.9 0.0023 / 0.034: the size of GL's own error against the reference at aa none
    (tests/test_accuracy.py, direct: 0.0024 / 0.028)."""
    mesh = icosphere(4)
    upper = mesh.positions[mesh.faces].mean(axis=1)[:, 1] > -0.2
    layer = dict(hl=HL, footprint=(0.3, 0.3), place=(0.48, 0.5), face_mask=upper, name="a")
    cam = camera(-5.0, 10.0, w=96)
    aovs = ("diffuse", "a.u", "a.v", "a.mask")
    first, _ = gl_frame(engine, mesh, [layer], cam, "direct", aovs=aovs)
    moved = Placement(0.53, 0.46, (1.0, 1.0), 30.0, 1.0)
    again, _ = gl_frame(engine, mesh, [{**layer, "place": moved}], cam, "direct", aovs=aovs)
    env = ref_frame([{**layer, "place": moved}], cam).layers[0].env
    u, v, mask = (first[f"a.{c}"][..., 0] for c in ("u", "v", "mask"))
    h = env.at_latlong(u, v) * mask[..., None]
    h[..., 3] = np.minimum(h[..., 3], 1.0)
    beauty = h + (1.0 - h[..., 3:4]) * first["diffuse"]
    m = interior(first["beauty"][..., 3]) & (np.minimum(u, 1 - u) > 0.02)
    assert np.abs(again["beauty"] - first["beauty"])[m].max() > 0.3  # it did move
    check("recomposited", beauty, again["beauty"], m, (0.0035, 0.05), failure_dir)


def test_lookup_aovs_only_when_asked_and_the_plain_variant_is_unchanged(engine):
    """A job that uses no proxy, shape or lookup AOV compiles the same program as before
    (none of the new defines), and an ellipsoid proxy uses the sphere's program."""
    mesh = icosphere(2)
    cam = camera(0.0, 0.0, w=16)
    plain = dict(hl=HL, footprint=(0.3, 0.3), place=(0.5, 0.5), center=np.zeros(3))
    _, d = gl_frame(engine, mesh, [plain], cam, "direct")
    assert not any(d[k] for k in ("PROXY_CAPSULE", "FOOTPRINT_SHAPE", "LOOKUP_AOVS"))
    assert not any(k.startswith(("TARGET_LOOKUP", "LAYER_CAPSULE")) for k in d)
    _, de = gl_frame(engine, mesh, [{**plain, "center": ELLIPSOID}], cam, "direct")
    assert de == d
    # a scale key alone only resizes the footprint: same program
    _, ds = gl_frame(engine, mesh, [{**plain, "place": Placement(0.5, 0.5, (2.0, 0.5))}], cam,
                     "direct")  # fmt: skip
    assert ds == d


def test_too_many_targets_is_a_spec_error(engine):
    mesh = icosphere(1)
    layers = [dict(hl=HL, footprint=(0.3, 0.3), place=(0.5, 0.5), name=f"l{i}") for i in range(4)]
    aovs = ("diffuse", "highlight", "N", "Nb", "Z") + tuple(
        f"l{i}.{w}" for i in range(4) for w in ("u", "v", "mask")
    )
    with pytest.raises(SpecError) as e:
        gl_frame(engine, mesh, layers, camera(0.0, 0.0, w=8), "cube", face_size=16, aovs=aovs)
    assert e.value.field == "outputs.exr.aovs" and "at most 8" in e.value.reason


# --- 4. Godette's eyes: a shaped sparkle on eyeball proxies ---------------------------------

GODETTE = SHARED_ASSETS / "godette_vrm" / "Godette_vrm_v4.vrm"
# Each eye (iris, pupil and its painted light) is one connected, flat piece of FaceMesh
# (101 faces; found by connected components of FaceMesh's faces with vertices merged by
# position, and checked below). Face index ranges [a, b) in the loaded mesh, as a job's
# `mask.ranges` gives them.
EYES = {"left": [(3132, 3159), (3186, 3260)], "right": [(3159, 3186), (3260, 3334)]}
SPARKLE = sparkle_texture()
SPARKLE_FP = (0.14, 0.18)
# Highlight RGBA over each eye's interior pixels against the reference's 3x3 samples per
# pixel, worst eye, measured RMSE / p99.9: aa none direct 0.017 / 0.26, cube 256 0.019 /
# 0.23 (the star's arms are a pixel or two wide: one sample per pixel aliases them);
# ssaa 2x2 direct 0.0038 / 0.051, cube 0.0013 / 0.023.
EYE_BOUND = {"none": (0.032, 0.45), "ssaa": (0.006, 0.07)}


@cache
def godette():
    """The mesh, each eye's face mask, and a camera that faces her eyes (from their mean
    normal, whichever way the loader turns her), with the light above and to one side."""
    if not GODETTE.is_file():
        pytest.skip(f"shared asset missing: {GODETTE}")
    m = load_mesh(GODETTE, field="mesh.path")
    masks = {}
    for k, ranges in EYES.items():
        mk = np.zeros(len(m.faces), bool)
        for a, b in ranges:
            mk[a:b] = True
        masks[k] = mk
    regions = [region(m.positions, m.faces, mk, m.normals, k) for k, mk in masks.items()]
    facing = sum(r.normal for r in regions)
    ry = float(np.degrees(np.arctan2(facing[0], facing[2])))
    target = sum(r.centroid for r in regions) / 2.0
    cam = Camera(0.0, ry, target, 0.3, 384, 192, near=0.05, far=5.0)
    return m, masks, cam, direction(-20.0, ry - 30.0)


def _eye_places(m, masks, cam, proxies, du=0.03, dv=0.05):
    """Each eye's sparkle where the user would key it: below and to one side of where the eye's
    centre reflects (the lookup of R at its centroid), as (u, v)."""
    out = []
    for k in EYES:
        c = m.positions[np.unique(m.faces[masks[k]])].mean(axis=0)
        pv = (c - cam.position) @ cam.rot
        nv = proxies[k].vector(c[None])[0] @ cam.rot
        u, v = to_latlong(reflect(pv / np.linalg.norm(pv), nv / np.linalg.norm(nv)))
        out.append((float(u) + du, float(v) + dv))
    return out


def _eye_layers(m, masks, proxies, places):
    return [
        dict(hl=SPARKLE, footprint=SPARKLE_FP, place=places[i], center=proxies[k],
             face_mask=masks[k], name=k)
        for i, k in enumerate(EYES)
    ]  # fmt: skip


def _origin_radius(m):
    lo, hi = m.bounds()
    return (lo + hi) / 2.0, 0.5 * float(np.linalg.norm(hi - lo))


def test_godette_eyes_are_flat_pieces_given_eyeballs():
    m, masks, cam, _ = godette()
    face = m.groups["FaceMesh"]
    for k, mk in masks.items():
        idx = np.flatnonzero(mk)
        assert len(idx) == 101 and np.isin(idx, face).all()
        piece = trimesh.Trimesh(m.positions, m.faces[idx], process=True)  # merges by position
        parts = trimesh.graph.connected_components(
            piece.face_adjacency, nodes=np.arange(len(piece.faces)), engine="scipy"
        )
        assert len(parts) == 1, f"the {k} eye is one piece"
        p = fit_proxy(m.positions, m.faces, mk, {"kind": "sphere"}, None, m.normals, k)
        assert p.fit == "flat"
        # behind the eye as the camera sees it, an eyeball about twice the eye's half height
        c = m.positions[np.unique(m.faces[mk])].mean(axis=0)
        assert (c - p.center) @ cam.view_vector > 0.05 and 0.06 < p.radius < 0.12
    # her left eye is on the camera's right
    lx = (m.positions[m.faces[masks["left"]]].mean(axis=(0, 1)) - cam.target) @ cam.rot[:, 0]
    assert lx > 0.03


@pytest.mark.parametrize("aa", ["none", "ssaa"])
@pytest.mark.parametrize("mode", ["direct", "cube"])
def test_godette_eye_sparkles_are_shaped_stars(engine, failure_dir, mode, aa):
    m, masks, cam, light = godette()
    proxies = _eye_proxies()
    places = _eye_places(m, masks, cam, proxies)
    layers = _eye_layers(m, masks, proxies, places)
    got, _ = gl_frame(engine, m, layers, cam, mode, aovs=("highlight",), base="texture",
                      light=light, aa=aa)  # fmt: skip
    ref = _godette_reference(tuple(places))
    fid = ref["face_id"]
    try:
        _check_stars(got, ref, fid, masks, mode, aa, failure_dir)
    except AssertionError:
        failure_dir.save(f"godette_eyes_{mode}_{aa}", got["beauty"])  # to look at
        raise


def _check_stars(got, ref, fid, masks, mode, aa, failure_dir):
    for k, mk in masks.items():
        on = (fid >= 0) & mk[np.clip(fid, 0, None)]
        eye = binary_erosion(on, np.ones((3, 3))) & interior(ref["coverage"])
        check(f"godette_{k}_{mode}_{aa}", got["highlight"], ref["highlight"], eye,
              EYE_BOUND[aa], failure_dir)  # fmt: skip
        a_gl, a_ref = got["highlight"][..., 3] * eye, ref["highlight"][..., 3] * eye
        # a star, not a dot or an arc: a few pixels across both ways, its ink where the
        # reference's is, and filling little of its bounding box (a dot fills ~0.8)
        ink = a_gl > 0.3
        lab, n = label(ink)
        assert n >= 1, f"no sparkle on the {k} eye"
        big = lab == (1 + np.argmax(np.bincount(lab.ravel())[1:]))
        ys, xs = np.nonzero(big)
        h, w = np.ptp(ys) + 1, np.ptp(xs) + 1
        fill = big.sum() / (h * w)
        corr = float(np.corrcoef(a_gl.ravel(), a_ref.ravel())[0, 1])
        print(f"godette {k} {mode} {aa}: star {w}x{h} px, fill {fill:.2f}, corr {corr:.3f}")
        assert h >= 7 and w >= 7 and fill < 0.6 and corr > 0.85, (k, w, h, fill, corr)


@cache
def _eye_proxies():
    """Each eye's `sphere` proxy with its centre `auto` (the eyeball)."""
    m, masks, _, _ = godette()
    return {
        k: fit_proxy(m.positions, m.faces, mk, {"kind": "sphere"}, None, m.normals, k)
        for k, mk in masks.items()
    }


@cache
def _godette_reference(places):
    m, masks, cam, light = godette()
    layers = _eye_layers(m, masks, _eye_proxies(), list(places))
    _, radius = _origin_radius(m)
    frame = ref_frame(layers, cam, light=light)
    return render_mesh(frame, m.positions, m.normals, m.faces, ss=SS, radius_scale=radius)


def test_godette_eye_sparkles_follow_their_keys(engine):
    """Each eye's sparkle keyed at two light angles (u moves by 0.05 with dry): between
    the frames, both sparkles move across their eyes as the reference's do."""
    m, masks, cam, _ = godette()
    proxies = _eye_proxies()
    base = _eye_places(m, masks, cam, proxies)
    paths = [  # keys at dry -50 and -10 (light ry 50 and 10 degrees before the camera's)
        HighlightPath([-50.0, -10.0], [u - 0.025, u + 0.025], [-20.0, -20.0], [v, v], "linear")
        for u, v in base
    ]
    _, radius = _origin_radius(m)
    centroids = []
    for dry in (-45.0, -15.0):
        light = direction(-20.0, cam.ry + dry)
        places = [p.placement(-20.0, dry) for p in paths]
        layers = _eye_layers(m, masks, proxies, places)
        got, _ = gl_frame(engine, m, layers, cam, "direct", aovs=("highlight",),
                          light=light)  # fmt: skip
        ref = render_mesh(ref_frame(layers, cam, light=light), m.positions, m.normals,
                          m.faces, ss=1, radius_scale=radius)  # fmt: skip
        row = []
        for k, mk in masks.items():
            on = (ref["face_id"] >= 0) & mk[np.clip(ref["face_id"], 0, None)]
            for img in (got["highlight"], ref["highlight"]):
                a = img[..., 3] * on
                assert a.sum() > 3, f"no sparkle on the {k} eye at dry {dry}"
                row.append((a * np.arange(a.shape[1])).sum() / a.sum())
        centroids.append(row)
    c0, c1 = np.array(centroids)
    moved = c1 - c0  # per eye: GL, reference
    print("sparkle centroid x moves (left GL, ref, right GL, ref):", np.round(moved, 2))
    assert np.all(np.abs(moved) > 2.0)  # each moves across its eye ...
    assert np.all(np.sign(moved) == np.sign(moved[0]))  # ... the same way, as keyed
    np.testing.assert_allclose(moved[0::2], moved[1::2], atol=1.0)  # GL follows the reference
