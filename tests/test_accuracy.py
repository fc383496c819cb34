"""GL frame pass (gl.shade.FrameRenderer) measured against the float64 reference
(tsuya.method.reference), never against GL's own earlier output.

Run with `pytest tests/test_accuracy.py -s` to see the measured error table.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from scipy.ndimage import binary_dilation

from tests.support.sphere import (
    camera,
    errors,
    gl_render,
    icosphere,
    interior,
    ref_frame,
)
from tsuya.bench import accuracy as bench_accuracy
from tsuya.bench import workloads as bench_workloads
from tsuya.constants import TOLERANCE
from tsuya.method.frame import Cel
from tsuya.method.latlong import from_latlong, to_latlong
from tsuya.method.reference import Sphere, render_mesh, render_sphere
from tsuya.quality.choose import EDGE_SSAA

# Tolerances on |GL - reference| over interior pixels, all RGBA channels (linear,
# premultiplied). Measured on llvmpipe (Mesa 22.3.6, LLVM 15, EGL): the sphere scenes at
# 128^2 vs render_sphere ss=4, worst scene (RMSE / p99.9 / max):
#   cube 128 none (no mips)          0.0017 / 0.024 / 0.047
#   cube 256/512 none (mips: S > n)  0.0036 / 0.047 / 0.087
#   cube 128/256 ssaa2 (no mips)     0.0006 / 0.0061 / 0.017
#   cube 512 ssaa2 (mips)            0.0015 / 0.025 / 0.055
#   direct           none   0.0024 / 0.028 / 0.113   (gamma0.5: one pixel on the seam)
#   direct           ssaa2  0.0006 / 0.008 / 0.018
#   lookup (test 3)  cube512 0.0026 / 0.020,  direct 0.0004 / 0.005
#   world  (test 4, 96^2)    0.0047 / 0.063   (cel terminator in view at ry 50)
#   mesh   (test 5, 96^2)    cube 0.0058 / 0.060,  direct 0.0021 / 0.018
# The bounds below are these with a margin of ~1.3-2x (the mipmapped rows set them). The
# cube path's larger error where the face exceeds the shading resolution is its mip chain:
# box mips of an already magnified highlight blur its soft edge more than the reference's
# box filter, which is why mips are used only there (quality.choose.needs_mipmaps).
# aa none: the cel terminator, the highlight edge and the background seam are point sampled.
TOLERANCES = {
    # (mode, aa): (rmse, p99.9)
    ("cube", "none"): (0.0045, 0.060),
    ("cube", "ssaa"): (0.0025, 0.038),
    ("direct", "none"): (0.0035, 0.040),
    ("direct", "ssaa"): (0.0012, 0.014),
    # cube texels vs Environment.at at the exact lookup directions (test 3), RGBA
    "lookup_cube": (0.004, 0.05),
    "lookup_direct": (0.001, 0.01),
    # world-space layer under an orbiting camera (test 4), direct + cube 256, aa none
    "world": (0.007, 0.090),
    # two layers with a face mask on the icosphere mesh vs render_mesh (test 5), aa none
    "mesh_layers": (0.008, 0.090),
}

W = 128  # sphere scene resolution (square)
SS = 4  # reference sub-samples per pixel side
TABLE: list[tuple] = []  # (scene, mode, face size, aa, rmse, p99.9, max)


# --- synthetic images -------------------------------------------------------------------


def ellipse_texture(h: int = 32, w: int = 48) -> np.ndarray:
    """The bench's soft ellipse (asymmetric notch top-left), smaller."""
    return bench_workloads.ellipse_texture(h, w)


def letter_f(scale: int = 2) -> np.ndarray:
    """A white letter "F" (premultiplied RGBA): stem on the left, bars at top and middle."""
    m = np.zeros((10, 7))
    m[1:9, 1:3] = 1  # stem
    m[1:3, 1:6] = 1  # top bar, full width
    m[4:6, 1:5] = 1  # middle bar, shorter
    m = np.kron(m, np.ones((scale, scale)))
    return np.repeat(m[..., None], 4, -1).astype(np.float32)


def gradient_background(h: int = 16, w: int = 32) -> np.ndarray:
    """The bench's smooth lat-long gradient (it jumps at u = 0/1), smaller."""
    return bench_workloads.gradient_background(h, w)


def quadrant_background(h: int = 16, w: int = 32) -> np.ndarray:
    """Grey lat-long image whose top-left quadrant (u < 0.5, v < 0.5) is red."""
    img = np.full((h, w, 4), 0.2, np.float32)
    img[..., 3] = 1.0
    img[: h // 2, : w // 2] = (1.0, 0.0, 0.0, 1.0)
    return img


# --- 1. the sphere scene ------------------------------------------------------------------

HL = ellipse_texture()
BG = gradient_background()
SCENES = {
    # head-on-ish: highlight in the middle of the view-space environment
    "centre": dict(view=(10.0, 20.0), position=(0.5, 0.5), gamma=1.0, center=(0, 0, 0)),
    # highlight centred on u = 0/1 (it straddles the lat-long seam), i.e. behind the
    # sphere: seen in the reflections at the rim
    "seam": dict(view=(0.0, 0.0), position=(0.0, 0.5), gamma=1.0, center=(0, 0, 0)),
    # highlight centred on direction (1, 1, 1): a cube corner (three faces meet)
    "corner": dict(
        view=(-5.0, -10.0),
        position=tuple(float(x[0]) for x in to_latlong(np.array([[1.0, 1.0, 1.0]]))),
        gamma=1.0,
        center=(0, 0, 0),
    ),
    # pseudo normals blended half and half, O off the sphere's centre
    "gamma0.5": dict(view=(-15.0, 40.0), position=(0.45, 0.55), gamma=0.5, center=(0.3, 0.2, -0.2)),
}


def scene_layer(name):
    s = SCENES[name]
    return dict(
        hl=HL,
        bg=BG,
        footprint=(0.3, 0.3),
        position=s["position"],
        center=s["center"],
        gamma=s["gamma"],
        lookup="reflect",
        space="view",
    )


@cache
def sphere_reference(name):
    s = SCENES[name]
    return render_sphere(
        ref_frame([scene_layer(name)], camera(*s["view"])), Sphere(np.zeros(3), 1.0), ss=SS
    )


def test_scene_directions_are_what_they_claim():
    # corner scene: the highlight centre is the direction (1, 1, 1)
    d = from_latlong(*SCENES["corner"]["position"])
    np.testing.assert_allclose(d, np.ones(3) / np.sqrt(3), atol=1e-12)
    # seam scene: the highlight centre faces -Z and its footprint covers both u < 0.1 and u > 0.9
    np.testing.assert_allclose(from_latlong(*SCENES["seam"]["position"]), [0, 0, -1], atol=1e-12)
    # and the reference does show both halves of the highlight on the sphere's rim
    ref = sphere_reference("seam")
    hl_a = ref["highlight"][..., 3] * interior(ref["coverage"])
    assert hl_a[:, : W // 2].sum() > 5 and hl_a[:, W // 2 :].sum() > 5


CASES = [("cube", 128), ("cube", 256), ("cube", 512), ("direct", 0)]


@pytest.fixture(scope="module", autouse=True)
def _print_table():
    yield
    if TABLE:
        print(
            "\n\nGL vs float64 reference, interior pixels, RGBA linear premultiplied "
            f"(sphere scenes {W}x{W}, world/mesh 96x96; reference ss={SS}x{SS}; "
            "lookup: vs Environment.at at GL's own Nb)"
        )
        print(f"{'scene':<9} {'mode':<6} {'face':>4} {'AA':<6} {'RMSE':>8} {'p99.9':>8} {'max':>8}")
        for sc, mode, fs, aa, r, p, m in TABLE:
            print(f"{sc:<9} {mode:<6} {fs if fs else '-':>4} {aa:<6} {r:8.5f} {p:8.5f} {m:8.5f}")


@pytest.mark.parametrize("aa", ["none", "ssaa"])
@pytest.mark.parametrize("mode,face_size", CASES, ids=[f"{m}{f or ''}" for m, f in CASES])
def test_sphere_scene_accuracy(engine, failure_dir, mode, face_size, aa):
    tol_rmse, tol_p = TOLERANCES[(mode, aa)]
    failed = []
    for name, s in SCENES.items():
        ref = sphere_reference(name)
        got = gl_render(
            engine, [scene_layer(name)], camera(*s["view"]), mode, face_size or 256, aa
        )["beauty"]
        mask = interior(ref["coverage"])
        rmse, p999, mx = errors(got, ref["beauty"], mask)
        TABLE.append((name, mode, face_size, aa + ("2" if aa == "ssaa" else ""), rmse, p999, mx))
        print(
            f"{name:<9} {mode:<6} {face_size or '-':>4} {aa:<5} rmse {rmse:.5f} "
            f"p99.9 {p999:.5f} max {mx:.5f}"
        )
        if rmse > tol_rmse or p999 > tol_p:
            failed.append(
                f"{name}: rmse {rmse:.5f} (tol {tol_rmse}), p99.9 {p999:.5f} (tol {tol_p})"
            )
            failure_dir.save_diff(name, ref["beauty"] * mask[..., None], got * mask[..., None])
    assert not failed, "; ".join(failed) + f" -> diff images in {failure_dir.path}"


# --- 2. orientation ---------------------------------------------------------------------


def _matcap(hl, bg, footprint=(0.4, 0.4), position=(0.5, 0.5)):
    return dict(
        hl=hl,
        bg=bg,
        footprint=footprint,
        position=position,
        gamma=1.0,
        lookup="normal",
        space="view",
    )


BLACK = Cel(softness=0.05, lit=(0.0, 0.0, 0.0), shade=(0.0, 0.0, 0.0))


def _profiles(alpha):
    """Row and column sums of a highlight alpha image."""
    return alpha.sum(axis=1), alpha.sum(axis=0)


@pytest.mark.parametrize("mode", ["cube", "direct"])
def test_letter_f_upright_not_mirrored(engine, failure_dir, mode):
    spec = [_matcap(letter_f(), np.zeros(4, np.float32), footprint=(0.15, 0.25))]
    cam = camera(0.0, 0.0, w=96, projection="orthographic")
    ref = render_sphere(ref_frame(spec, cam, cel=BLACK), Sphere(np.zeros(3), 1.0), ss=3)
    got = gl_render(engine, spec, cam, mode, 256, cel=BLACK, aovs=("highlight",))["highlight"]
    a_ref, a_gl = ref["highlight"][..., 3], got[..., 3]
    try:
        # The F is where the reference puts it: its ink is in the same pixels.
        assert np.abs(a_gl - a_ref).mean() < 0.02
        corr = lambda a, b: float(np.corrcoef(a.ravel(), b.ravel())[0, 1])
        c = corr(a_gl, a_ref)
        assert c > 0.9, c
        assert c > corr(a_gl[:, ::-1], a_ref) + 0.2  # not mirrored left-right
        assert c > corr(a_gl[::-1, :], a_ref) + 0.2  # not upside down
        # Bars in pixel space: the row and column ink profiles match the reference's (the
        # top bar where the reference has it, the stem on the same side) ...
        rows_r, cols_r = _profiles(a_ref)
        rows_g, cols_g = _profiles(a_gl)
        assert corr(rows_g, rows_r) > 0.97 and corr(cols_g, cols_r) > 0.97
        # ... and, read straight off the GL image: within the F's bounding box the stem puts
        # more ink on the left than the right, the bars more in the top half than the bottom.
        ys, xs = np.nonzero(a_gl > 0.5)
        y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
        box = a_gl[y0:y1, x0:x1]
        hh, hw = box.shape[0] // 2, box.shape[1] // 2
        assert box[:, :hw].sum() > 1.3 * box[:, -hw:].sum()
        assert box[:hh].sum() > 1.2 * box[-hh:].sum()
        assert y1 - y0 > 20 and x1 - x0 > 12  # the F lies inside the disc
    except AssertionError:
        failure_dir.save_diff("letter_f", a_ref, a_gl, scale=1.0)
        raise


@pytest.mark.parametrize("mode", ["cube", "direct"])
def test_background_top_left_quadrant(engine, failure_dir, mode):
    spec = [_matcap(np.zeros((4, 4, 4), np.float32), quadrant_background())]
    cam = camera(0.0, 0.0, w=96, projection="orthographic")
    ref = render_sphere(ref_frame(spec, cam, cel=BLACK), Sphere(np.zeros(3), 1.0), ss=2)
    got = gl_render(engine, spec, cam, mode, 256, cel=BLACK)["beauty"]
    m = interior(ref["coverage"])
    redness = lambda img: (img[..., 0] - img[..., 1]) * m
    try:
        for img in (ref["beauty"], got):
            r = redness(img)
            q = [r[:48, :48].sum(), r[:48, 48:].sum(), r[48:, :48].sum(), r[48:, 48:].sum()]
            assert q[0] > 0.9 * sum(q), q  # red: the image's top-left
        assert np.abs(redness(got) - redness(ref["beauty"])).mean() < 0.02
    except AssertionError:
        failure_dir.save_diff("background", ref["beauty"], got, scale=1.0)
        raise


# --- 3. cube vs direct vs method, at the exact lookup directions --------------------------


@pytest.mark.parametrize("mode", ["cube", "direct"])
def test_env_lookup_matches_method(engine, failure_dir, mode):
    """lookup normal, gamma 0, orthographic: the Nb AOV is each pixel's lookup direction;
    the highlight AOV must equal Environment.at of exactly that direction."""
    spec = [
        dict(
            hl=HL,
            bg=BG,
            footprint=(0.3, 0.3),
            position=(0.55, 0.45),
            gamma=0.0,
            lookup="normal",
            space="view",
        )
    ]
    cam = camera(20.0, -30.0, w=128, projection="orthographic")
    out = gl_render(engine, spec, cam, mode, 512, aovs=("highlight", "Nb"))
    nb, hl = out["Nb"][..., :3], out["highlight"]
    hit = np.linalg.norm(nb, axis=-1) > 0.5
    # not the pixels at the silhouette (their mip level is chosen across it)
    hit &= ~binary_dilation(~hit, np.ones((5, 5), bool))
    env = ref_frame(spec, cam).layers[0].env
    want = env.at(nb[hit])
    d = np.abs(hl[hit] - want)
    rmse, p999 = float(np.sqrt(np.mean(d**2))), float(np.percentile(d, 99.9))
    TABLE.append(("lookup", mode, 512 if mode == "cube" else 0, "none", rmse, p999, float(d.max())))
    print(f"lookup {mode}: rmse {rmse:.5f} p99.9 {p999:.5f} max {d.max():.5f}")
    tol_rmse, tol_p = TOLERANCES["lookup_" + mode]
    if rmse > tol_rmse or p999 > tol_p:
        img = np.zeros_like(hl)
        img[hit] = want
        failure_dir.save_diff("lookup", img, hl * hit[..., None])
    assert rmse <= tol_rmse and p999 <= tol_p, (rmse, p999)


# --- 4. world-space environment ------------------------------------------------------------


@pytest.mark.parametrize("mode", ["cube", "direct"])
def test_world_space_highlight_follows_world(engine, failure_dir, mode):
    spec = [
        dict(
            hl=HL,
            bg=np.zeros(4, np.float32),
            footprint=(0.3, 0.3),
            position=(0.6, 0.45),
            gamma=1.0,
            lookup="normal",
            space="world",
        )
    ]
    tol_rmse, tol_p = TOLERANCES["world"]
    centroids = []
    for ry in (0.0, 25.0, 50.0):
        cam = camera(10.0, ry, w=96)
        ref = render_sphere(ref_frame(spec, cam), Sphere(np.zeros(3), 1.0), ss=SS)
        got = gl_render(engine, spec, cam, mode, 256)["beauty"]
        mask = interior(ref["coverage"])
        rmse, p999, mx = errors(got, ref["beauty"], mask)
        TABLE.append((f"world{ry:g}", mode, 256 if mode == "cube" else 0, "none", rmse, p999, mx))
        if rmse > tol_rmse or p999 > tol_p:
            failure_dir.save_diff(
                f"ry{ry:g}", ref["beauty"] * mask[..., None], got * mask[..., None]
            )
        assert rmse <= tol_rmse and p999 <= tol_p, (ry, rmse, p999)
        a = ref["highlight"][..., 3]
        assert a.sum() > 20, "the world-space highlight must be in view"
        centroids.append((a * np.arange(96)[None, :]).sum() / a.sum())
    # fixed in the world: as the camera orbits to +ry the highlight moves left on screen
    assert centroids[0] > centroids[1] + 3 > centroids[2] + 6, centroids


# --- 5. two layers, one with a face mask, on a mesh ---------------------------------------


@pytest.mark.parametrize("mode", ["cube", "direct"])
def test_two_layers_face_mask_vs_render_mesh(engine, failure_dir, mode):
    mesh = icosphere(3)
    centroids = mesh.positions[mesh.faces].mean(axis=1)
    upper = centroids[:, 1] > 0.0
    spec = [
        dict(hl=HL, bg=BG, footprint=(0.3, 0.3), position=(0.45, 0.5), gamma=1.0, lookup="reflect"),
        dict(
            hl=letter_f(),
            bg=np.zeros(4, np.float32),
            footprint=(0.35, 0.35),
            position=(0.55, 0.5),
            gamma=0.7,
            center=(0.0, -0.2, 0.1),
            lookup="normal",
            face_mask=upper,
        ),
    ]
    cam = camera(-10.0, 15.0, w=96)
    ref = render_mesh(
        ref_frame(spec, cam), mesh.positions, mesh.normals, mesh.faces, ss=SS, radius_scale=1.0
    )
    got = gl_render(engine, spec, cam, mode, 256, mesh=mesh)["beauty"]
    # interior pixels, not at the mask boundary (faces at the equator): per-face masks are
    # point sampled in GL and box filtered in the reference
    fid = ref["face_id"]
    face_up = np.where(fid >= 0, upper[np.clip(fid, 0, None)], False)
    edge = binary_dilation(face_up, np.ones((3, 3), bool)) & ~face_up
    mask = interior(ref["coverage"]) & ~binary_dilation(edge, np.ones((3, 3), bool))
    rmse, p999, mx = errors(got, ref["beauty"], mask)
    TABLE.append(("mesh2lay", mode, 256 if mode == "cube" else 0, "none", rmse, p999, mx))
    tol_rmse, tol_p = TOLERANCES["mesh_layers"]
    if rmse > tol_rmse or p999 > tol_p:
        failure_dir.save_diff("mesh", ref["beauty"] * mask[..., None], got * mask[..., None])
    assert rmse <= tol_rmse and p999 <= tol_p, (rmse, p999)
    # the masked layer is really masked: where its F would be on the lower faces, GL
    # shows what the masked reference shows, not the F
    lower = (~face_up) & mask & (fid >= 0)
    ref_no_mask = render_mesh(
        ref_frame([spec[0], {**spec[1], "face_mask": None}], cam),
        mesh.positions,
        mesh.normals,
        mesh.faces,
        ss=1,
        radius_scale=1.0,
    )
    diff_lower = np.abs(ref_no_mask["beauty"] - ref["beauty"])[lower].max()
    assert diff_lower > 0.2, "the scene must put layer 1's F where the mask hides it"
    assert np.abs(got - ref["beauty"])[lower].max() < 0.1


# --- 6. the defaults on held-out highlights (bench.accuracy.VERIFY_CASES) ------------------

GOAL_RMSE, GOAL_MAX = 0.5, 4.0  # /255, linear, interior pixels: what the defaults promise


@pytest.mark.parametrize("case", bench_accuracy.VERIFY_CASES, ids=lambda c: c.name)
def test_defaults_meet_the_tolerance_on_held_out_highlights(engine, tmp_path, case):
    """The error model never saw these textures and scenes (a glyph, a checker, a
    one-pixel line, a 0.0035-wide sparkle, a full-width band, both poles, the seam, a
    smooth bump at 256 and 512 px; reflect and normal, view and world, both projections).
    At the defaults (env and AA auto, tolerance 3/255) the highlight's p99.9 must be within
    the tolerance, and every interior pixel within RMSE 0.5/255 and max 4/255 of the
    float64 reference. The smooth bump needs no supersampling of its own: it gets the cube
    at the edges' pixel filter (SSAA EDGE_SSAA), no more."""
    r = bench_accuracy.measure_case(engine, tmp_path, case, {"mode": "auto"}, {"mode": "auto"})
    TABLE.append(
        (
            case.name,
            r["mode"],
            r["face_size"] or 0,
            f"ssaa{r['ssaa']}",
            r["rmse_int"] / 255,
            r["p999_hl"] / 255,
            r["max_int"] / 255,
        )
    )
    print(
        f"{case.name}: {r['mode']} {r['face_size'] or '-'} ssaa {r['ssaa']}: predicted "
        f"{r['predicted']:.2f}, measured p99.9 {r['p999_hl']:.2f}, max {r['max_int']:.2f}, "
        f"rmse {r['rmse_int']:.3f} (/255; decided by {r['deciding']})"
    )
    assert r["tolerance"] == pytest.approx(TOLERANCE * 255, abs=1e-3)
    assert r["hl_px"] > 0
    assert r["p999_hl"] <= r["tolerance"], r
    assert r["rmse_int"] <= GOAL_RMSE and r["max_int"] <= GOAL_MAX, r
    if case.texture == "bump":
        assert (r["mode"], r["ssaa"]) == ("cube", EDGE_SSAA), r


TIGHT = 1.5 / 255  # the report's tight tolerance
HARD = ("south_pole", "north_pole_ortho", "seam_world", "seam_reflect")


@pytest.mark.parametrize("name", HARD)
def test_auto_meets_a_tight_tolerance_on_the_poles_and_the_seam(engine, tmp_path, name):
    """At env.tolerance 1.5/255, where the error model is loosest (a glyph on each pole,
    a checker and a glyph on the u' = 0/1 seam), `auto` still measures within it: the
    direct lookup's pole parts (latlong.glsl env_eval_parts) and v' by atan2 (not Mesa's
    acos) took these rows from 1.61 and 1.74/255 to under 1/255 at direct SSAA 4."""
    case = next(c for c in bench_accuracy.VERIFY_CASES if c.name == name)
    r = bench_accuracy.measure_case(
        engine, tmp_path, case, {"mode": "auto"}, {"mode": "auto"}, tolerance=TIGHT
    )
    print(
        f"{name} at 1.5/255: {r['mode']} ssaa {r['ssaa']}: predicted {r['predicted']:.2f}, "
        f"measured p99.9 {r['p999_hl']:.2f}, max {r['max_hl']:.2f} (/255)"
    )
    assert r["tolerance"] == pytest.approx(1.5, abs=1e-3)
    assert r["hl_px"] > 0
    assert r["p999_hl"] <= r["tolerance"], r


# --- 7. the cel terminator under `aa: auto` (quality.cel) ---------------------------------


@pytest.mark.parametrize("softness", [0.004, 0.02], ids=["narrow", "ramp"])
def test_auto_antialiases_a_sharp_cel_terminator(engine, tmp_path, softness):
    """A sphere lit from the side with a ramp under a pixel (0.004) or about one (0.02)
    wide on screen, no highlight (bench.cel_fit's scene, at 256 px, which the fit does
    not use for these widths): `aa: auto` gives the terminator the edges' pixel filter
    (SSAA EDGE_SSAA; env.tolerance bounds highlights only), and the interior measures
    within what the record's cel model says of it there, against 16 x 16 reference
    samples. Without SSAA the same scene is over the default tolerance."""
    from tsuya.bench import cel_fit
    from tsuya.bench import measure as bench_measure

    case = cel_fit.CelCase("cel", softness, 256)
    for aa in ({"mode": "auto"}, {"mode": "none"}):
        folder = tmp_path / aa["mode"]
        spec = cel_fit.cel_spec(folder, case, aa)
        run = bench_measure.run_job(engine, folder, spec)
        e = bench_measure.errors(folder, run, "sphere", case.ss)
        env = run["manifest"]["env"]
        print(
            f"softness {softness} aa {aa['mode']}: {env['aa']}, p99.9 {e['p999_int'] * 255:.2f}/255"
        )
        if aa["mode"] == "auto":
            auto = env["auto"]
            assert env["aa"] == {"mode": "ssaa", "samples": EDGE_SSAA} and auto["met"]
            assert auto["predicted_p999"] == 0.0 and not auto["edges"]["bounded"]
            assert e["p999_int"] <= auto["edges"]["cel_predicted_p999"]
        else:
            assert e["p999_int"] > TOLERANCE


# --- 8. the promise on the sample characters, checked against the converged renderer ----


@pytest.mark.parametrize(
    "name, frames",
    [
        ("turntable", (0, 13)),
        ("avatar_turntable", (0, 3)),
        ("light_sweep", (0, 7)),
        ("godette_turntable", (0, 13)),
        ("godette_posed_turntable", (4, 20)),
    ],
)
def test_the_defaults_meet_the_tolerance_on_the_sample_characters(
    engine, tmp_path_factory, name, frames
):
    """A sample job at the defaults (its env and aa taken out, at its own resolution): the pilot's record says
    `met`, and an independent check agrees: the highlight AOV at the pilot's choice against
    the renderer converged at 8 x 8 samples (rendering.pilot.CONVERGED) on frames the
    pilot did not all measure, on the interior pixels the highlight touches (away from
    geometry edges, lookup seams and mask borders, which the tolerance does not bound,
    docs/accuracy.md), pooled over those frames, is within the tolerance."""
    import json

    from tests.support.avatars import demo_folder, godette
    from tests.support.paths import JOBS
    from tsuya.quality.auto import RenderSettings
    from tsuya.quality.measured import aov_names, highlight_errors, interior, p999
    from tsuya.rendering import pilot
    from tsuya.rendering.frame import frame_inputs
    from tsuya.rendering.gpu_arrays import frame_arrays
    from tsuya.scene import build_scene
    from tsuya.sequence import frames as job_frames
    from tsuya.spec import parse_spec

    d = json.loads((JOBS / f"{name}.json").read_text())
    if "godette" in name:
        godette()
    demo = demo_folder(tmp_path_factory)
    if d["mesh"]["path"].startswith("assets/"):
        d["mesh"]["path"] = str(demo / d["mesh"]["path"].removeprefix("assets/"))
    for h in d["highlights"]:
        h["texture"] = str(demo / h["texture"].removeprefix("assets/"))
    d.pop("env", None)
    d.pop("aa", None)
    names = [h["name"] for h in d["highlights"]]
    d["outputs"] = {"dir": "out", "exr": {"aovs": aov_names(names)}, "png": None}
    job = parse_spec(d, JOBS, sandbox=False)
    scene = build_scene(job)
    st = pilot.choose(scene, engine)
    auto = st.auto
    assert auto is not None and auto["by"] == "pilot"
    assert set(frames) - set(auto["pilot"]["frames"])  # a frame the pilot did not measure
    conv = RenderSettings("direct", None, False, "ssaa", pilot.CONVERGED)
    fis = [frame_inputs(job, scene, job_frames(job.spec)[f]) for f in frames]
    errs, px = [], 0
    for ref, got in zip(
        frame_arrays(scene, engine, conv, fis), frame_arrays(scene, engine, st, fis)
    ):
        m = interior(ref, names)
        errs.append(highlight_errors(got, ref, m))
        px += int(m.sum())
    measured = p999(errs)
    print(
        f"{name} {d['resolution'][0]}² frames {frames}: {st.mode} {st.face_size or '-'} "
        f"{st.aa} {st.samples}: measured p99.9 {measured:.2f}/255 on {px} px, pilot "
        f"{auto['predicted_p999'] * 255:.2f} on frames {auto['pilot']['frames']}, "
        f"met {auto['met']}"
    )
    assert px > 50
    assert auto["met"], auto["pilot"]["tried"]
    assert measured <= auto["tolerance"] * 255.0
