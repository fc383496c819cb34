"""Camera conventions cross-checked against an independent renderer (pyrender).

A tsuya camera at angles (rx, ry) is, in pyrender terms, the pose
[[rotation(rx, ry), target + distance * dir(rx, ry)], [0, 0, 0, 1]] (camera looking down
its -Z, +Y up) with PerspectiveCamera(yfov = radians(fov), aspectRatio = W / H, znear,
zfar) or OrthographicCamera(xmag, ymag) = half the view's width and height. The same
mesh rendered by both must cover the same pixels (mask IoU) at the same view depth
(tsuya's Z AOV against pyrender's depth) for several angles and both projections.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from tests.support.paths import SHARED_ASSETS
from tsuya.bench import pyrender_peer
from tsuya.io.images import read_pixels_raw, write_png
from tsuya.io.meshes import load_mesh
from tsuya.method.angles import direction, rotation
from tsuya.rendering.batch import render_job
from tsuya.rendering.frame import frame_inputs
from tsuya.scene import build_scene
from tsuya.sequence import frames as job_frames
from tsuya.spec import parse_spec

if pyrender_peer.path() is None:  # `make setup` installs it beside the venv
    pytest.skip("the pyrender peer is not installed (make setup)", allow_module_level=True)

W, H = 128, 96
SUZANNE = SHARED_ASSETS / "suzanne" / "suzanne.obj"

# Measured on llvmpipe, every case below, both meshes: IoU = 1.0 (identical masks) and
# interior depth error <= 1.2e-6 of the camera distance. Asserted with margin:
IOU_MIN = 0.99
DEPTH_RTOL = 1e-5  # of the camera distance


def asymmetric_mesh() -> trimesh.Trimesh:
    """A lumpy body with a nose (+Z), a horn (+Y, leaning to +X) and a tail (-X): no mirror
    or rotation of the view maps it onto itself."""
    body = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    body.vertices *= [1.2, 0.8, 0.9]
    nose = trimesh.creation.cone(radius=0.3, height=0.8)
    nose.apply_translation([0.3, 0.1, 0.75])
    horn = trimesh.creation.cylinder(radius=0.12, height=1.0)
    horn.apply_transform(trimesh.transformations.rotation_matrix(0.5, [0, 0, 1]))
    horn.apply_translation([0.4, 0.9, 0.0])
    tail = trimesh.creation.box([0.9, 0.15, 0.3])
    tail.apply_translation([-1.4, -0.2, -0.3])
    return trimesh.util.concatenate([body, nose, horn, tail])


def write_obj(path: Path, m: trimesh.Trimesh) -> None:
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(m.vertices, np.float64).tolist()]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in np.asarray(m.faces).tolist()]
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("pyrender")
    write_obj(d / "blob.obj", asymmetric_mesh())
    write_png(d / "h.png", np.full((4, 4, 4), 255, np.uint8))
    return d


# pyrender runs in a child process: its EGL platform shares the process's default EGL
# display with tsuya's context, and OffscreenRenderer.delete() terminates that display
# (later tsuya renders in the same process then fail with GL_INVALID_OPERATION).
PYRENDER_CHILD = r"""
import json, os, sys
os.environ["PYOPENGL_PLATFORM"] = "egl"
import numpy as np, pyrender, trimesh
mesh_file, cams_file, out_file = sys.argv[1:4]
m = np.load(mesh_file)
cams = json.loads(open(cams_file).read())
W, H = cams[0]["width"], cams[0]["height"]
pr = pyrender.OffscreenRenderer(W, H)
depths = []
for c in cams:
    scene = pyrender.Scene(bg_color=[0, 0, 0, 0])
    tm = trimesh.Trimesh(vertices=m["positions"], faces=m["faces"], process=False)
    node = scene.add(pyrender.Mesh.from_trimesh(tm, smooth=False))
    if c["projection"] == "perspective":
        pc = pyrender.PerspectiveCamera(yfov=np.radians(c["fov"]), aspectRatio=W / H,
                                        znear=c["near"], zfar=c["far"])
    else:
        half = c["ortho_height"] / 2.0
        pc = pyrender.OrthographicCamera(xmag=half * W / H, ymag=half, znear=c["near"], zfar=c["far"])
    scene.add(pc, pose=np.array(c["pose"]))
    # SEG turns GL_MULTISAMPLE off, so every sample is taken at the pixel centre as in
    # tsuya (pyrender renders into a 4x multisample buffer and blits one sample of depth)
    flags = pyrender.RenderFlags.DEPTH_ONLY | pyrender.RenderFlags.SEG
    depths.append(pr.render(scene, flags=flags, seg_node_map={node: (255, 255, 255)}))
pr.delete()
np.save(out_file, np.stack(depths).astype(np.float64))
"""


def pyrender_depths(mesh, cams, tmp_path: Path) -> np.ndarray:
    """(k, H, W) view depth from pyrender for each tsuya camera, 0 where nothing is hit."""
    np.savez(tmp_path / "mesh.npz", positions=mesh.positions, faces=mesh.faces.astype(np.int64))
    spec = []
    for cam in cams:
        pose = np.eye(4)
        pose[:3, :3] = rotation(cam.rx, cam.ry)
        pose[:3, 3] = np.asarray(cam.target, np.float64) + cam.distance * direction(cam.rx, cam.ry)
        spec.append(
            {
                "width": cam.width,
                "height": cam.height,
                "projection": cam.projection,
                "fov": cam.fov,
                "ortho_height": cam.ortho_height,
                "near": cam.near,
                "far": cam.far,
                "pose": pose.tolist(),
            }
        )
    (tmp_path / "cams.json").write_text(json.dumps(spec))
    r = subprocess.run(
        [
            sys.executable,
            "-c",
            PYRENDER_CHILD,
            str(tmp_path / "mesh.npz"),
            str(tmp_path / "cams.json"),
            str(tmp_path / "depth.npy"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env=pyrender_peer.env(),
    )
    if r.returncode != 0 and ("ImportError" in r.stderr or "ModuleNotFoundError" in r.stderr):
        pytest.skip(f"pyrender cannot be imported: {r.stderr.splitlines()[-1]}")
    assert (r.returncode, r.stderr[-2000:]) == (0, r.stderr[-2000:])
    depth = np.load(tmp_path / "depth.npy")
    for k, cam in enumerate(cams):
        if cam.projection == "orthographic":
            # pyrender 0.1.45 linearises every depth buffer with the perspective formula;
            # undo it and apply the orthographic one: D = 2nf / (f + n - z_ndc (f - n)).
            n, f, d = cam.near, cam.far, depth[k]
            hit = d > 0
            z_ndc = (f + n - 2.0 * n * f / np.where(hit, d, 1.0)) / (f - n)
            depth[k] = np.where(hit, ((f - n) * z_ndc + (f + n)) / 2.0, 0.0)
    return depth


def interior(mask: np.ndarray) -> np.ndarray:
    """Pixels whose 8 neighbours are also in the mask."""
    m = mask.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            m &= np.roll(np.roll(mask, dy, 0), dx, 1)
    m[[0, -1], :] = False
    m[:, [0, -1]] = False
    return m


CASES = [
    ("perspective", 0.0, 0.0),
    ("perspective", 60.0, 0.0),
    ("perspective", 0.0, 135.0),
    ("perspective", 60.0, 135.0),
    ("perspective", -35.0, -70.0),
    ("orthographic", 0.0, 0.0),
    ("orthographic", 60.0, 135.0),
    ("orthographic", -20.0, 250.0),
]


@pytest.mark.parametrize("mesh_name", ["blob", "suzanne"])
def test_mask_and_depth_match_pyrender(engine, scene_dir, mesh_name, tmp_path):
    if mesh_name == "suzanne":
        if not SUZANNE.is_file():
            pytest.skip(f"shared asset missing: {SUZANNE}")
        # used in place: the job folder is the asset's folder, the preview its texture
        base, mesh_path, texture = SUZANNE.parent, "suzanne.obj", "suzanne_preview.png"
    else:
        base, mesh_path, texture = scene_dir, "blob.obj", "h.png"
    mesh = load_mesh(base / mesh_path)
    frames = {
        "kind": "frames",
        "frames": [
            {"view": {"rx": rx, "ry": ry}, "light": {"rx": -30, "ry": 30}} for _, rx, ry in CASES
        ],
    }
    results = []
    for proj in ("perspective", "orthographic"):
        d = {
            "mesh": {"path": mesh_path},
            "resolution": [W, H],
            "sequence": frames,
            "camera": {"projection": proj, "fov": 40.0},
            "aa": {"mode": "none"},  # depth at pixel centres, as pyrender's
            "highlights": [{"texture": texture}],
            "outputs": {"exr": {"aovs": ["Z"]}, "png": None},
        }
        job = parse_spec(d, base)
        fl = job_frames(job.spec)
        idx = [i for i, c in enumerate(CASES) if c[0] == proj]
        scene = build_scene(job, mesh)  # the cameras of the frame step, as the batch draws
        cams = [frame_inputs(job, scene, fl[i]).camera for i in idx]
        out = tmp_path / proj
        out.mkdir()
        depths = pyrender_depths(mesh, cams, out)
        m = render_job(job, frames=[i + 1 for i in idx], out_dir=out, engine=engine)
        for rec, i, dp, cam in zip(m["frames"], idx, depths, cams):
            px, info = read_pixels_raw(out / rec["files"]["exr"])
            a = px[..., info["channels"].index("A")]
            z = px[..., info["channels"].index("Z")].astype(np.float64)
            results.append((CASES[i], a, z, dp, cam.distance))
    assert len(results) == len(CASES)
    for case, a, z, dp, dist in results:
        ours, theirs = a > 0.5, dp > 0
        iou = (ours & theirs).sum() / (ours | theirs).sum()
        assert (case, float(iou) > IOU_MIN) == (case, True)
        assert 0.03 < float(ours.mean()) < 0.6
        inner = interior(ours) & interior(theirs)
        assert inner.sum() > 200
        err = float(np.abs(z[inner] - dp[inner]).max())
        assert (case, err <= DEPTH_RTOL * dist) == (case, True)
        if mesh_name == "blob":
            # the blob is not symmetric: a mirrored camera would not pass
            mirrored = ours[:, ::-1]
            assert float((mirrored & theirs).sum() / (mirrored | theirs).sum()) < IOU_MIN
