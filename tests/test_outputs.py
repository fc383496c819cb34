"""Output files as written by `render_job`, read back with OpenImageIO: EXR channels,
types, compression and metadata; PNG encoding; the manifest (fingerprint, hashes,
timings, merging of --frames runs); no temporary files; determinism."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from tsuya.io.color import srgb_encode
from tsuya.io.frames import CHANNELS
from tsuya.io.images import read_pixels_raw, write_exr, write_png
from tsuya.rendering.batch import render_job
from tsuya.rendering.engine import Engine
from tsuya.spec import parse_spec

# Linear colours that half floats hold exactly (the shading targets are half float).
LIT = (0.5, 0.25, 0.125)
FRAME_FILE = r"^frame\.\d{4}\.(exr|png)$"


def write_obj(path: Path, mesh: trimesh.Trimesh) -> None:
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(mesh.vertices, np.float64).tolist()]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in np.asarray(mesh.faces).tolist()]
    path.write_text("\n".join(lines) + "\n")


def assets(d: Path) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    write_obj(d / "sphere.obj", trimesh.creation.icosphere(subdivisions=3))
    # a flat square facing +Z, 2 x 2
    plane = trimesh.Trimesh(
        vertices=[[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]],
        faces=[[0, 1, 2], [0, 2, 3]],
        process=False,
    )
    write_obj(d / "plane.obj", plane)
    disc = np.zeros((16, 16, 4), np.uint8)
    yy, xx = np.mgrid[0:16, 0:16]
    disc[np.hypot(xx - 7.5, yy - 7.5) < 7] = 255
    write_png(d / "disc.png", disc)
    return d


def sphere_spec(**over) -> dict:
    d = {
        "name": "out_test",
        "mesh": {"path": "sphere.obj"},
        "resolution": [64, 48],
        "highlights": [{"texture": "disc.png", "footprint": [0.3, 0.3], "gamma": 0.7}],
        "sequence": {
            "kind": "turntable",
            "frames": 3,
            "start": -30,
            "degrees": 60,
            "endpoint": True,
        },
        "env": {"mode": "cube", "face_size": 64},  # the paper's cube (auto may pick direct)
        "aa": {"mode": "msaa", "samples": 4},
        "outputs": {"exr": {"aovs": ["Z", "N", "diffuse", "Nb", "highlight"]}, "png": {"bits": 8}},
    }
    d.update(over)
    return d


def flat_spec(bits: int) -> dict:
    """The plane seen head-on, lit straight on: one flat colour LIT in the middle."""
    return {
        "name": f"flat{bits}",
        "mesh": {"path": "plane.obj"},
        "resolution": [48, 48],
        "camera": {"rx": 0, "ry": 0},
        "light": {"rx": 0, "ry": 0},
        "cel": {"lit": list(LIT), "shade": [0.0, 0.0, 0.0], "base": "color", "color": [1, 1, 1]},
        "outputs": {"exr": {"aovs": []}, "png": {"bits": bits}},
    }


def run(engine, base: Path, d: dict, out: Path, frames=None) -> dict:
    return render_job(parse_spec(d, base), frames=frames, out_dir=out, engine=engine)


@pytest.fixture(scope="module")
def rendered(tmp_path_factory, engine):
    """One 3-frame turntable with every AOV, rendered once for the module."""
    base = assets(tmp_path_factory.mktemp("outputs"))
    out = base / "out"
    manifest = run(engine, base, sphere_spec(), out)
    return base, out, manifest


# ------------------------------------------------------------------ EXR


def test_exr_channels_types_compression(rendered):
    _, out, _ = rendered
    px, info = read_pixels_raw(out / "frame.0001.exr")
    # OpenEXR keeps channels sorted by name in the file: the order tsuya writes
    # (R G B A diffuse.* highlight.* N.* Nb.* Z) is not what a reader gets back. OIIO
    # gives R G B A (and Z) first, then the rest by name.
    assert info["channels"] == [
        "R",
        "G",
        "B",
        "A",
        "Z",
        "N.X",
        "N.Y",
        "N.Z",
        "Nb.X",
        "Nb.Y",
        "Nb.Z",
        "diffuse.R",
        "diffuse.G",
        "diffuse.B",
        "diffuse.A",
        "highlight.R",
        "highlight.G",
        "highlight.B",
        "highlight.A",
    ]
    written = [c for n in ("beauty", "diffuse", "highlight", "N", "Nb", "Z") for c in CHANNELS[n]]
    assert sorted(info["channels"]) == sorted(written)
    fmt = dict(zip(info["channels"], info["formats"]))
    for c in info["channels"]:
        want = "float" if c.split(".")[0] in ("N", "Nb", "Z") else "half"
        assert (c, fmt[c]) == (c, want)
    assert info["attributes"]["compression"] == "zip"
    assert (info["width"], info["height"]) == (64, 48)
    assert px.shape == (48, 64, 19)
    assert int(np.count_nonzero(~np.isfinite(px))) == 0


def test_exr_and_png_metadata(rendered, engine):
    _, out, manifest = rendered
    _, info = read_pixels_raw(out / "frame.0002.exr")
    attrs = info["attributes"]
    assert attrs["tsuya:renderer"] == engine.fingerprint == manifest["fingerprint"]
    job = json.loads(attrs["tsuya:job"])
    assert job == manifest["job"]
    assert job["mesh"]["path"] == "sphere.obj" and job["resolution"] == [64, 48]
    assert attrs["tsuya:frame"] == 2
    assert json.loads(attrs["tsuya:view"]) == pytest.approx([0.0, 0.0])
    _, pinfo = read_pixels_raw(out / "frame.0002.png")
    assert pinfo["attributes"]["tsuya:renderer"] == engine.fingerprint
    assert "tsuya:job" not in pinfo["attributes"]
    assert pinfo["formats"] == ["uint8"] * 4


@pytest.mark.parametrize("compression", ["piz", "none"])
def test_exr_other_compressions(engine, tmp_path, compression):
    base = assets(tmp_path)
    d = sphere_spec(
        sequence={"kind": "still"},
        outputs={"exr": {"aovs": ["Z"], "compression": compression}, "png": None},
    )
    run(engine, base, d, tmp_path / "o")
    _, info = read_pixels_raw(tmp_path / "o" / "frame.0001.exr")
    assert info["attributes"]["compression"] == compression


def test_exr_values_are_sane(rendered):
    _, out, _ = rendered
    px, info = read_pixels_raw(out / "frame.0001.exr")
    ch = {c: px[..., i] for i, c in enumerate(info["channels"])}
    assert 0.13 < float((ch["A"] > 0.5).mean()) < 0.17  # measured 0.149
    # data AOVs take MSAA sample 0 (no averaging): use pixels all samples cover
    cover = ch["A"] == 1.0
    n = np.stack([ch["N.X"], ch["N.Y"], ch["N.Z"]], -1)[cover]
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-3)
    z = ch["Z"][cover]
    # unit sphere, auto-fit camera: the fit radius is half the bbox diagonal (sqrt 3), so
    # dist = 1.1 sqrt(3) / sin(15 deg) = 7.36 and the sphere's depths lie in [dist - 1, dist]
    dist = 1.1 * np.sqrt(3.0) / np.sin(np.radians(15.0))
    assert float(z.min()) == pytest.approx(dist - 1.0, abs=0.01)
    assert float(z.max()) <= dist


# ------------------------------------------------------------------ PNG


@pytest.mark.parametrize("bits", [8, 16])
def test_png_is_srgb_encoded(engine, tmp_path, bits):
    base = assets(tmp_path)
    m = run(engine, base, flat_spec(bits), tmp_path / "o")
    png, info = read_pixels_raw(tmp_path / "o" / "frame.0001.png")
    assert info["formats"] == [f"uint{bits}"] * 4
    scale = 2**bits - 1
    got = np.round(png[16:32, 16:32] * scale)
    want = np.round(srgb_encode(np.array(LIT)) * scale)
    assert float(np.abs(got[..., :3] - want).max()) <= 1.0
    np.testing.assert_array_equal(got[..., 3], scale)
    exr, _ = read_pixels_raw(tmp_path / "o" / "frame.0001.exr")
    np.testing.assert_array_equal(exr[16:32, 16:32, :3], np.broadcast_to(LIT, (16, 16, 3)))
    # background: transparent black in both
    np.testing.assert_array_equal(png[0, 0], 0.0)
    np.testing.assert_array_equal(exr[0, 0], 0.0)
    # the pixel hashes of the manifest are those of the stored pixels
    rec = m["frames"][0]
    dt = np.uint8 if bits == 8 else np.uint16
    stored = np.round(png * scale).astype(dt)
    assert rec["pixel_sha256"]["png"] == hashlib.sha256(stored.tobytes()).hexdigest()
    assert (
        rec["pixel_sha256"]["exr"] == hashlib.sha256(exr.astype(np.float16).tobytes()).hexdigest()
    )


def test_png16_of_a_general_colour_within_one_step(engine, tmp_path):
    base = assets(tmp_path)
    d = flat_spec(16)
    d["cel"]["lit"] = [0.2, 0.7, 0.33]
    run(engine, base, d, tmp_path / "o")
    png, _ = read_pixels_raw(tmp_path / "o" / "frame.0001.png")
    got = np.round(png[16:32, 16:32, :3] * 65535.0)
    assert (
        float(np.abs(got - np.round(srgb_encode(np.array([0.2, 0.7, 0.33])) * 65535.0)).max())
        <= 1.0
    )


@pytest.mark.parametrize("lit", [(0.2, 0.7, 0.33), (0.01, 0.9, 0.45)])
def test_png8_of_a_general_colour_within_one_step(engine, tmp_path, lit):
    base = assets(tmp_path)
    d = flat_spec(8)
    d["cel"]["lit"] = list(lit)
    run(engine, base, d, tmp_path / "o")
    png, _ = read_pixels_raw(tmp_path / "o" / "frame.0001.png")
    got = np.round(png[16:32, 16:32, :3] * 255.0)
    assert float(np.abs(got - np.round(srgb_encode(np.array(lit)) * 255.0)).max()) <= 1.0


# ------------------------------------------------------------------ manifest


def exr_hash(path: Path) -> str:
    """sha256 of an EXR's pixels in the order and type the batch hashes them: channel
    groups in CHANNELS order (beauty, diffuse, highlight, N, Nb, Z), float32 when any
    channel is float, else float16."""
    px, info = read_pixels_raw(path)
    order = [c for n in CHANNELS.values() for c in n if c in info["channels"]]
    arr = np.stack([px[..., info["channels"].index(c)] for c in order], axis=-1)
    dt = np.float32 if "float" in info["formats"] else np.float16
    return hashlib.sha256(np.ascontiguousarray(arr.astype(dt)).tobytes()).hexdigest()


def test_manifest_content_and_hashes(rendered, engine):
    _, out, m = rendered
    on_disk = json.loads((out / "manifest.json").read_text())
    assert on_disk == m
    assert m["fingerprint"] == engine.fingerprint
    assert m["renderer"]["GL_RENDERER"] == engine.info["GL_RENDERER"]
    assert [r["frame"] for r in m["frames"]] == [1, 2, 3]
    assert [r["view"][1] for r in m["frames"]] == pytest.approx([-30.0, 0.0, 30.0])
    assert m["last_run"]["frames"] == 3
    for r in m["frames"]:
        assert set(r["timings_ms"]) == {"env", "draw", "readback", "encode"}
        assert all(np.isfinite(v) and v >= 0.0 for v in r["timings_ms"].values())
        assert r["timings_ms"]["draw"] > 0.0
        assert r["files"] == {
            "exr": f"frame.{r['frame']:04d}.exr",
            "png": f"frame.{r['frame']:04d}.png",
        }
        assert r["pixel_sha256"]["exr"] == exr_hash(out / r["files"]["exr"])
        png, _ = read_pixels_raw(out / r["files"]["png"])
        assert (
            r["pixel_sha256"]["png"]
            == hashlib.sha256(np.round(png * 255).astype(np.uint8).tobytes()).hexdigest()
        )
    # frames differ (the camera moves), so do their hashes
    assert len({r["pixel_sha256"]["exr"] for r in m["frames"]}) == 3
    # only one cube rebuild: the layer has no keys, its environment never changes
    assert m["last_run"]["cube_rebuilds"] == 1


def test_hash_of_clamped_half_pixels_matches_the_file(engine, tmp_path):
    """A highlight above the half range: the file holds 65504, the hash must be of that."""
    base = assets(tmp_path)
    write_exr(
        base / "hot.exr",
        np.full((4, 4, 4), [1e6, 1e6, 1e6, 1.0], np.float32),
        ["R", "G", "B", "A"],
        ["float"] * 4,
    )
    for aovs in ([], ["Z"]):
        d = sphere_spec(
            sequence={"kind": "still"},
            highlights=[
                {
                    "texture": "hot.exr",
                    "footprint": [1.0, 1.0],
                    "lookup": "normal",
                    "intensity": 2.0,
                }
            ],  # 131008: beyond the half range
            outputs={"exr": {"aovs": aovs}, "png": None},
        )
        out = tmp_path / f"o{len(aovs)}"
        m = run(engine, base, d, out)
        px, _ = read_pixels_raw(out / "frame.0001.exr")
        assert float(px[..., 0].max()) == 65504.0
        assert m["frames"][0]["pixel_sha256"]["exr"] == exr_hash(out / "frame.0001.exr")


def test_no_temporary_files_left(rendered):
    _, out, _ = rendered
    names = sorted(p.name for p in out.iterdir())
    assert names == [
        "frame.0001.exr",
        "frame.0001.png",
        "frame.0002.exr",
        "frame.0002.png",
        "frame.0003.exr",
        "frame.0003.png",
        "manifest.json",
    ]


def test_deterministic_with_fresh_renderers(tmp_path):
    base = assets(tmp_path)
    d = sphere_spec(sequence={"kind": "still"})
    results = []
    for k in range(2):
        r = Engine()  # a context of its own, made and released here
        try:
            m = run(r, base, d, tmp_path / f"o{k}")
        finally:
            r.close()
        exr, _ = read_pixels_raw(tmp_path / f"o{k}" / "frame.0001.exr")
        png, _ = read_pixels_raw(tmp_path / f"o{k}" / "frame.0001.png")
        results.append((m["frames"][0]["pixel_sha256"], exr, png))
    assert results[0][0] == results[1][0]
    np.testing.assert_array_equal(results[0][1], results[1][1])
    np.testing.assert_array_equal(results[0][2], results[1][2])


def test_frames_subset_then_merge(engine, tmp_path, rendered):
    base = assets(tmp_path)
    out = tmp_path / "o"
    m1 = run(engine, base, sphere_spec(), out, frames=[1, 3])
    assert [r["frame"] for r in m1["frames"]] == [1, 3]
    assert sorted(p.name for p in out.glob("frame.*")) == [
        "frame.0001.exr",
        "frame.0001.png",
        "frame.0003.exr",
        "frame.0003.png",
    ]
    m2 = run(engine, base, sphere_spec(), out, frames=[2])
    assert m2["last_run"]["frames"] == 1
    assert [r["frame"] for r in m2["frames"]] == [1, 2, 3]
    assert json.loads((out / "manifest.json").read_text())["frames"] == m2["frames"]
    # the merged manifest equals the one of a full run, frame by frame (minus timings)
    strip = lambda rs: [
        {k: v for k, v in r.items() if k not in ("timings_ms", "cube_rebuilds")} for r in rs
    ]
    assert strip(m2["frames"]) == strip(rendered[2]["frames"])
    # a different job in the same folder starts a new manifest
    m3 = run(engine, base, sphere_spec(resolution=[32, 32]), out, frames=[2])
    assert [r["frame"] for r in m3["frames"]] == [2]


def test_no_aa_with_aovs_and_png(engine, tmp_path):
    base = assets(tmp_path)
    d = sphere_spec(
        sequence={"kind": "still"},
        aa={"mode": "none"},
        outputs={"exr": {"aovs": ["N"]}, "png": {"bits": 8}},
    )
    run(engine, base, d, tmp_path / "o")
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == [
        "frame.0001.exr",
        "frame.0001.png",
        "manifest.json",
    ]
