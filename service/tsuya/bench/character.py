"""The bench's character row: a real avatar through the full method, against pyrender
rendering the same file, with what its alpha and outlines cost and how far it is from the
float64 reference.

The avatar is Godette (the shared VRM 0.x file, `../shared/assets/godette_vrm/`, found
beside the checkout or named by `TSUYA_BENCH_CHARACTER`), or the project's demo avatar
where that file is absent. The job is the sample job's scene (jobs/godette_turntable.json:
bust framing, MToon cel per material, the file's outlines, its BLEND logo, a hair band and
a sparkle on each eye's eyeball proxy) as a turntable of a few degrees a frame whose keys
move every layer along u (the layers' backgrounds are constant, so their cubes are turned
at lookup, not redrawn: gl/envmap.py; the eyes share one; the rows' `cube_rebuilds` count
what was redrawn); EXR half ZIP beauty + 8-bit PNG, AA none, cube 256. In interleaved rounds, four renderers of the same frames:

- `tsuya`: that job;
- `tsuya-no-outlines`: the same with `outline: none` (the outline pass's cost);
- `tsuya-blend-opaque`: the same file with its BLEND materials made OPAQUE (what BLEND
  costs: the back-to-front sort of the blended parts, their second pass, and a resolve
  pass, since a frame with blending cannot write its PNG in the frame pass);
- `tsuya-posed`: the same job posed as jobs/godette_posed_turntable.json is (`a`, joy,
  eyes to the camera): skinning and morphs run once, where the mesh loads, so they show
  in the set-up time (load, build, first frame: `setup_s`), not in ms/frame;
- `pyrender`: `OffscreenRenderer` on the same file loaded by trimesh (its textures, its
  own PBR shading, every material blended as pyrender does), the same cameras, PNG out,
  in a child process (see bench/peers.py).

Accuracy: frame 0 of `tsuya` (its EXR) against method/reference.py on the resolved scene
(the materials' `Surface`: MToon cel, MASK/BLEND alpha, outline hulls, the layers' masks
and proxies) through the same pixel centres (one sample per pixel, as GL draws at AA
none): a pixel differs by more than 0.05 only where float32 and float64 put an edge on
different sides; the RMSE of the other pixels is the steady error (half floats, the cube,
mipmapped textures in GL, level 0 in the reference).
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..demo import band_texture, sparkle_texture
from ..demo.avatar import make_avatar_assets
from ..io.gltf import split_glb
from ..io.images import read_pixels_raw, write_exr
from ..method.angles import rotation
from ..method.reference import Surface, render_mesh
from ..rendering.frame import frame_inputs
from ..scene import build_scene
from ..sequence import frames as job_frames
from ..spec import parse_spec
from . import measure, peers, pyrender_peer

GODETTE = Path("godette_vrm") / "Godette_vrm_v4.vrm"
DEGREES_PER_FRAME = 3.0
OFF = 0.05  # a pixel is "off" where some RGBA channel differs from the reference by more

# Each layer: (name, texture, footprint, gamma, intensity, mask per avatar, keys: (u at
# drys 30 and -30, v)); u follows the eyes from the front (view ry 0) to ry 60.
LAYERS = [
    ("hair_band", "band.exr", [0.5, 0.12], 0.85, 0.9, "hair", ((0.50, 0.47), 0.30)),
    ("eye_l", "sparkle.exr", [0.26, 0.32], 0.0, 1.0, "eye_l", ((0.6426, 0.2756), 0.60)),
    ("eye_r", "sparkle.exr", [0.26, 0.32], 0.0, 1.0, "eye_r", ((0.4174, 0.0764), 0.60)),
]
MASKS: dict[str, dict[str, dict[str, Any]]] = {  # from `tsuya inspect` (see the sample jobs)
    "godette": {
        "hair": {"pieces": [2, 34, 35, 36]},
        "eye_l": {"pieces": [41]},
        "eye_r": {"pieces": [42]},
    },
    "demo avatar": {
        "hair": {"materials": ["Hair", "HairCards"]},
        "eye_l": {"pieces": [3]},
        "eye_r": {"pieces": [1]},
    },
}
VARIANTS = {
    "tsuya": "the full method",
    "tsuya-no-outlines": "outline: none",
    "tsuya-blend-opaque": "its BLEND materials made OPAQUE",
    "tsuya-posed": "posed: `a`, joy, eyes to the camera",
    "tsuya-png": "PNG only, as pyrender writes",
}
SMALL = 256  # the second resolution the full bench runs (tsuya, tsuya-png and pyrender)
POSED = {"pose": "a", "expressions": {"joy": 1.0}, "look_at": "camera"}  # the posed sample's


def character_mesh(folder: Path) -> tuple[str, Path]:
    """(name, path) of the bench's avatar: `TSUYA_BENCH_CHARACTER`, else Godette beside
    the checkout, else the demo avatar (VRM 0.x) written into `folder`."""
    named = os.environ.get("TSUYA_BENCH_CHARACTER")
    if named:
        return "godette" if Path(named).name == GODETTE.name else "demo avatar", Path(named)
    for base in (Path.cwd().parent, Path(__file__).resolve().parents[3].parent):
        p = base / "shared" / "assets" / GODETTE
        if p.is_file():
            return "godette", p

    return "demo avatar", make_avatar_assets(folder)[0]


def blend_as_opaque(src: Path, dest: Path) -> Path:
    """Copy the GLB/VRM `src` to `dest` with every BLEND material made OPAQUE (glTF
    `alphaMode`; in VRM 0.x, where Tsuya reads them, MToon's `_ALPHABLEND_ON` keyword and
    the transparent unlit shaders)."""

    doc, bin_chunk = split_glb(src.read_bytes(), src.name, "bench")
    for m in doc.get("materials", []):
        if m.get("alphaMode") == "BLEND":
            m["alphaMode"] = "OPAQUE"
    for p in doc.get("extensions", {}).get("VRM", {}).get("materialProperties", []):
        p.get("keywordMap", {}).pop("_ALPHABLEND_ON", None)
        if str(p.get("shader", "")).startswith("VRM/UnlitTransparent"):
            p["shader"] = "VRM/UnlitTexture"
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    bin_chunk += b"\0" * (-len(bin_chunk) % 4)
    chunks = struct.pack("<II", len(js), 0x4E4F534A) + js
    if bin_chunk:
        chunks += struct.pack("<II", len(bin_chunk), 0x004E4942) + bin_chunk
    dest.write_bytes(struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks)
    return dest


def job_spec(mesh: Path, who: str, res: int, frames: int, outline: str = "file") -> dict:
    """The character job (see the module docstring) for the avatar `who` at `mesh` (a
    file in the job's folder)."""
    highlights = []
    for name, tex, fp, gamma, intensity, mask, ((u0, u1), v) in LAYERS:
        keys = {
            "interpolation": "linear",
            "keys": [
                {"view": {"rx": -5, "ry": ry}, "light": {"rx": -30, "ry": 30}, "u": u, "v": v}
                for ry, u in ((0.0, u0), (60.0, u1))
            ],
        }
        highlights.append(
            {
                "name": name,
                "texture": tex,
                "footprint": fp,
                "gamma": gamma,
                "intensity": intensity,
                "keys": keys,
                "mask": MASKS[who][mask],
            }
        )
    return {
        "name": "character",
        "mesh": {"path": mesh.name},
        "resolution": [res, res],
        "camera": {"frame": "auto", "rx": -5, "fov": 30},
        "light": {"rx": -30, "ry": 30},
        "sequence": {
            "kind": "turntable",
            "frames": frames,
            "start": 0.0,
            "degrees": DEGREES_PER_FRAME * frames,
        },
        "outline": outline,
        "highlights": highlights,
        "env": {"mode": "cube", "face_size": 256},
        "aa": {"mode": "none"},
        "outputs": {"dir": "out", "name": "f", "exr": {"aovs": []}, "png": {"bits": 8}},
    }


def write_textures(folder: Path) -> None:
    """The sample jobs' hair band and sparkle (tsuya demo's), as float EXR."""

    folder.mkdir(parents=True, exist_ok=True)
    for name, img in (("band.exr", band_texture()), ("sparkle.exr", sparkle_texture())):
        if not (folder / name).exists():
            write_exr(folder / name, img, list("RGBA"), ["float"] * 4)


# ------------------------------------------------------------------ pyrender, same file


def pyrender_file_run(folder: Path, spec: dict, timeout: float = 300.0) -> dict | None:
    """pyrender on the job's mesh FILE (trimesh's loader: textures, materials), turned as
    Tsuya turns it, with the job's cameras (its framing), PNG out, in a child process.
    None where pyrender is not installed or fails (the report says so)."""
    if pyrender_peer.path() is None:
        return None
    job = parse_spec(spec, folder)
    scene = build_scene(job)
    poses, cam = [], None
    for f in job_frames(job.spec):
        cam = frame_inputs(job, scene, f).camera
        pose = np.eye(4)
        pose[:3, :3] = cam.rot
        pose[:3, 3] = cam.position
        poses.append(pose.tolist())
    assert cam is not None  # a job has frames
    a = np.radians(scene.mesh.turn)
    turn = np.eye(4)
    turn[[0, 0, 2, 2], [0, 2, 0, 2]] = np.cos(a), np.sin(a), -np.sin(a), np.cos(a)
    light_pose = np.eye(4)  # pyrender's directional light shines down -Z: +Z on L
    light_pose[:3, :3] = rotation(*job_frames(job.spec)[0].light)
    out = folder / "pyrender"
    out.mkdir(exist_ok=True)
    args = {
        "mesh": str(job.mesh_path),
        "turn": turn.tolist(),
        "res": list(job.spec.resolution),
        "fov": job.spec.camera.fov,
        "near": cam.near,
        "far": cam.far,
        "poses": poses,
        "light_pose": light_pose.tolist(),
        "out": str(out),
    }
    return peers.run_child(folder, args, timeout)


# ------------------------------------------------------------------ accuracy


def accuracy(out: Path, result: dict) -> dict:
    """Frame 0's EXR beauty of a `measure.run_job` result (files in `out`) against the
    float64 reference
    through the same pixel centres (see the module docstring): covered pixels, the share
    off by more than OFF, the RMSE of the rest, p99.9 and max over all covered pixels,
    and the reference's time."""
    job = result["job"]
    scene = build_scene(job)
    f = frame_inputs(job, scene, job_frames(job.spec)[0])
    m = scene.mesh
    _, face_mat = m.material_table()
    t = time.perf_counter()
    ref = render_mesh(
        scene.reference_frame(f.camera, f.light, f.placements),
        m.positions,
        m.normals,
        m.faces,
        ss=1,
        radius_scale=scene.fit.bound,
        surface=Surface(scene.shading, face_mat, m.uv0, m.colors),
    )
    ref_s = time.perf_counter() - t
    rec = result["manifest"]["frames"][0]
    px, info = read_pixels_raw(out / rec["files"]["exr"])
    got = np.stack([px[..., info["channels"].index(c)] for c in "RGBA"], -1).astype(np.float64)
    cover = (ref["coverage"] > 0) | (got[..., 3] > 0)
    d = np.abs(got - ref["beauty"])[cover]
    off = d.max(axis=1) > OFF
    rest = d[~off]
    return {
        "covered_px": int(cover.sum()),
        "off_share": float(off.mean()),
        "rmse_rest": float(np.sqrt(np.mean(rest**2))) if rest.size else 0.0,
        "p999": float(np.percentile(d, 99.9)),
        "max": float(d.max()),
        "finite": bool(np.isfinite(got).all()),
        "reference_s": round(ref_s, 1),
    }


# ------------------------------------------------------------------ the row


def run(bench) -> None:
    """The character row into `bench.rows` (group "character"): the variants and
    pyrender in interleaved rounds (3, or 1 when quick), then the accuracy of frame 0.
    Full: 1024², 16 frames; quick: 128², 3 frames."""
    q = bench.quick
    res, nf, rounds = (128, 3, 1) if q else (1024, 16, 3)
    _run(bench, res, nf, rounds, VARIANTS, accuracy_of_frame_0=True)
    if not q:  # thumbnails' size: the fixed per-frame cost, against pyrender's
        _run(bench, SMALL, nf, rounds, ("tsuya", "tsuya-png"), accuracy_of_frame_0=False)


def _run(bench, res: int, nf: int, rounds: int, variants, accuracy_of_frame_0: bool) -> None:
    """The variants and pyrender at `res` in `rounds` interleaved rounds (rows into
    `bench.rows`), and the accuracy of the full method's frame 0 where asked."""
    folder = bench.work / "character"
    write_textures(folder)
    who, found = character_mesh(folder)
    # the jobs name a copy in the bench's temporary folder (the bench's jobs keep to their
    # folder, as the service's do), and the same bytes with BLEND made OPAQUE beside it
    mesh = folder / "character.vrm"
    if found != mesh:
        shutil.copyfile(found, mesh)
    opaque = blend_as_opaque(mesh, folder / "blend_opaque.vrm")
    png_only = job_spec(mesh, who, res, nf)
    png_only["outputs"] = {**png_only["outputs"], "exr": None}
    specs = {
        "tsuya": job_spec(mesh, who, res, nf),
        "tsuya-no-outlines": job_spec(mesh, who, res, nf, outline="none"),
        "tsuya-blend-opaque": job_spec(opaque, who, res, nf),
        "tsuya-posed": job_spec(mesh, who, res, nf) | POSED,
        "tsuya-png": png_only,
    }
    specs = {k: v for k, v in specs.items() if k in variants}
    bench.log(f"character: {who} ({found.name}) at {res}², {nf} frames, {rounds} round(s)")
    base = {"group": "character", "scene": who, "res": res, "aa": "none"}
    first: dict[str, Any] | None = None
    last: dict[str, Any] | None = None
    for k in range(rounds):
        for peer, spec in specs.items():
            shutil.rmtree(folder / f"out-{peer}", ignore_errors=True)
            r = measure.run_job(bench.engine, folder, spec, out=f"out-{peer}")
            m = r["manifest"]
            row = {
                **base,
                "peer": peer,
                "round": k,
                "triangles": m["mesh"]["faces"],
                "env": f"cube{m['env']['face_size']}",
                "face_size": m["env"]["face_size"],
                "frames": r["frames"],
                **{
                    x: round(r[x], 3)
                    for x in ("env_ms", "draw_ms", "readback_ms", "encode_ms", "frame_ms")
                },
                "fps": round(1e3 / r["frame_ms"], 2),
                # what the job paid before its steady frames: load (and pose), build, frame 1
                "setup_s": round(r["total_s"] - (r["frames"] - 1) * r["frame_ms"] / 1e3, 3),
                "cube_rebuilds": r["rebuilds"],
                "outlines": m["mesh"]["outlines"],
            }
            if peer == "tsuya":
                first = first or row
                last = r
            bench.rows.append(row)
            bench.log(f"  {peer:<19} {r['frame_ms']:8.1f} ms/frame")
        pr = pyrender_file_run(folder, specs["tsuya"])
        assert first is not None  # the tsuya row of the first round
        if pr:
            bench.rows.append(
                {
                    **base,
                    "peer": "pyrender",
                    "round": k,
                    "triangles": first["triangles"],
                    "env": "pyrender",
                    "aa": "msaa4",
                    "frames": pr["frames"],
                    **{x: round(pr[x], 3) for x in ("frame_ms", "draw_ms", "encode_ms")},
                    "fps": round(1e3 / pr["frame_ms"], 2),
                }
            )
            bench.log(f"  {'pyrender':<19} {pr['frame_ms']:8.1f} ms/frame")
    # the accuracy of the full method's frame 0, as the last round rendered it
    assert first is not None and last is not None  # a round or more ran
    if not accuracy_of_frame_0:
        return
    acc = accuracy(folder / "out-tsuya", last)
    first["accuracy"] = {k: (round(v, 6) if isinstance(v, float) else v) for k, v in acc.items()}
    bench.log(
        f"  accuracy: {100 * acc['off_share']:.2f} % of pixels off by > {OFF}, "
        f"RMSE of the rest {acc['rmse_rest']:.5f} (reference {acc['reference_s']} s)"
    )


def _median(rows: list[dict]) -> dict | None:
    return sorted(rows, key=lambda r: r["frame_ms"])[(len(rows) - 1) // 2] if rows else None


def markdown(rows: list[dict]) -> list[str]:
    """The report's character section (empty without character rows)."""
    every = [r for r in rows if r["group"] == "character"]
    if not every:
        return []
    main = max(r["res"] for r in every)
    ch = [r for r in every if r["res"] == main]
    med = {p: _median([r for r in ch if r.get("peer") == p]) for p in [*VARIANTS, "pyrender"]}
    t = med["tsuya"]
    assert t is not None  # the character rows hold tsuya's
    acc = next((r["accuracy"] for r in ch if "accuracy" in r), None)
    n_rounds = len({r.get("round", 0) for r in ch})
    L = [
        "## Character: a VRM avatar, the full method against pyrender",
        "",
        f"{t['scene'].capitalize()}, {t['triangles']} triangles, {t['res']}², {t['frames']} frames "
        f"of a turntable ({DEGREES_PER_FRAME:g}° a frame from her front). Tsuya: bust framing, "
        "MToon cel per material, the file's outlines (" + ", ".join(t["outlines"]) + "), "
        "its BLEND materials blended back to front, a hair band and two eye sparkles on "
        f"eyeball proxies (three layers moving along u; {t.get('cube_rebuilds', 0)} cube "
        "redraws in the run: a cube over a constant background turns), AA none, EXR half ZIP "
        "beauty + PNG. pyrender renders the same file as trimesh loads it (textures, its own "
        "PBR shading, 4× MSAA, colour + depth readback), PNG out, in a child process. "
        f"{n_rounds} interleaved round(s); each row is its median round.",
        "",
        "| renderer | ms/frame | fps | env | draw | readback | encode | set-up s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for p in [*VARIANTS, "pyrender"]:
        r = med[p]
        if r is None:
            continue
        label = p if p == "pyrender" else f"{p} ({VARIANTS[p]})"
        L.append(
            f"| {label} | {r['frame_ms']:.1f} | {r['fps']:.2f} | {_fmt(r.get('env_ms'))} | "
            f"{_fmt(r.get('draw_ms'))} | {_fmt(r.get('readback_ms'))} | {_fmt(r.get('encode_ms'))} | "
            f"{_fmt(r.get('setup_s'), 2)} |"
        )
    L.append("")
    for p, what in (("tsuya-no-outlines", "outlines"), ("tsuya-blend-opaque", "BLEND")):
        other = med[p]
        if other:
            d = t["frame_ms"] - other["frame_ms"]
            L.append(
                f"- {what} cost {d:+.1f} ms a frame ({100 * d / other['frame_ms']:+.0f} %), "
                f"draw {t['draw_ms'] - other['draw_ms']:+.1f} ms"
            )
    posed = med["tsuya-posed"]
    if posed and "setup_s" in posed and "setup_s" in t:
        L.append(
            f"- posing (skinning, morphs, gaze, once per job) cost "
            f"{posed['setup_s'] - t['setup_s']:+.2f} s of set-up, "
            f"{posed['frame_ms'] - t['frame_ms']:+.1f} ms a frame"
        )
    pyr = med["pyrender"]
    if pyr:
        L.append(f"- Tsuya fps / pyrender fps: **{t['fps'] / pyr['fps']:.2f}×** (target ≥ 2×)")
        if med["tsuya-png"]:
            L.append(
                f"- like for like (both write one 8-bit PNG a frame, no EXR): "
                f"**{med['tsuya-png']['fps'] / pyr['fps']:.2f}×**"
            )
    else:
        L.append("- pyrender: not installed or failed, no ratio")
    small = [r for r in every if r["res"] != main]
    if small:
        sm = {p: _median([r for r in small if r.get("peer") == p]) for p in VARIANTS}
        sp = _median([r for r in small if r.get("peer") == "pyrender"])
        res = small[0]["res"]
        for p, what in (("tsuya", "the full method"), ("tsuya-png", "PNG only")):
            r = sm.get(p)
            if r and sp:
                L.append(
                    f"- at {res}² (same run, same frames): {what} {r['frame_ms']:.1f} ms a frame "
                    f"against pyrender's {sp['frame_ms']:.1f}: **{r['fps'] / sp['fps']:.2f}×** "
                    "(target ≥ 1×)"
                )
    if acc:
        L += [
            "",
            f"Accuracy of frame 0 against the float64 reference (method/reference.py with the "
            f"materials' Surface, one sample per pixel through the same centres; "
            f"{acc['reference_s']:.0f} s): of {acc['covered_px']} covered pixels "
            f"**{100 * acc['off_share']:.2f} %** differ by more than {OFF} in some RGBA channel "
            "(edges that float32 and float64 put on different sides; at small sizes also texels "
            "that GL's mipmaps filter and the reference samples at level 0), the RMSE of the "
            f"rest is "
            f"**{acc['rmse_rest']:.5f}**; p99.9 {acc['p999']:.4f} and max {acc['max']:.3f} over "
            "all covered pixels.",
        ]
    L.append("")
    return L


def _fmt(v, digits: int = 1) -> str:
    return "–" if v is None else f"{v:.{digits}f}"
