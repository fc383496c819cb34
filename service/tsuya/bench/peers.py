"""The two peers: pyrender (its own shading, PNG out) and the floor (the same mesh drawn
with a trivial shader, read back and encoded exactly as Tsuya encodes: half EXR ZIP beauty
+ 8-bit PNG through `io.frames.write_frame`, in a writer thread with two slots). Both
follow Tsuya's camera path: the frame step's cameras (rendering.frame).

pyrender runs in a child process: its EGL platform shares the process's default EGL
display with tsuya, and OffscreenRenderer.delete() terminates that display.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any, cast

import moderngl
import numpy as np

from ..gl.context import finisher
from ..io.frames import FrameArrays, write_frame
from ..method.angles import rotation
from ..rendering.engine import Engine
from ..rendering.frame import frame_inputs
from ..scene import build_scene
from ..sequence import frames as job_frames
from ..spec import parse_spec
from . import pyrender_peer

FLOOR_VS = """#version 450 core
in vec3 in_pos;
uniform mat4 u_mvp;
void main() { gl_Position = u_mvp * vec4(in_pos, 1.0); }
"""
FLOOR_FS = """#version 450 core
layout(location = 0) out vec4 o_half;
layout(location = 1) out vec4 o_png;
void main() { o_half = vec4(0.8, 0.7, 0.6, 1.0); o_png = o_half; }
"""


def floor_run(engine: Engine, folder: Path, spec: dict) -> dict:
    """The floor on the job's mesh, resolution and camera path. Returns ms per frame."""
    job = parse_spec(spec, folder)
    scene = build_scene(job)
    with engine.current() as ctx:
        return _floor(ctx, job, scene, folder)


def _floor(ctx: moderngl.Context, job, scene, folder: Path) -> dict:
    sp, mesh, target = job.spec, scene.mesh, scene.fit.target
    w, h = sp.resolution
    prog = ctx.program(vertex_shader=FLOOR_VS, fragment_shader=FLOOR_FS)
    pos = (mesh.positions - target).astype(np.float32)
    vbo = ctx.buffer(pos.tobytes())
    ibo = ctx.buffer(np.asarray(mesh.faces, np.uint32).tobytes())
    vao = ctx.vertex_array(prog, [(vbo, "3f", "in_pos")], ibo, index_element_size=4)
    t_half = ctx.texture((w, h), 4, dtype="f2")
    t_png = ctx.texture((w, h), 4, dtype="f1")
    depth = ctx.depth_renderbuffer((w, h))
    fbo = ctx.framebuffer([t_half, t_png], depth)
    out = folder / "floor"
    out.mkdir(exist_ok=True)
    pool = [
        FrameArrays({"beauty": np.empty((h, w, 4), np.float16)}, np.empty((h, w, 4), np.uint8))
        for _ in range(2)
    ]
    inflight: list[Future[dict[str, Any]] | None] = [None, None]
    stamps: list[float] = []
    draw: list[float] = []
    enc: list[float] = []
    finish = finisher(ctx)

    def write(arrays, base):
        t = time.perf_counter()
        r = write_frame(
            arrays, ["beauty"], base, {"Software": "tsuya bench floor"}, True, "zip", png_pool
        )
        enc.append((time.perf_counter() - t) * 1e3)
        return r

    try:
        with (
            ThreadPoolExecutor(max_workers=1) as writer,
            ThreadPoolExecutor(max_workers=1) as png_pool,
        ):
            for k, f in enumerate(job_frames(sp)):
                slot = k % 2
                pending = inflight[slot]
                if pending is not None:
                    pending.result()
                cam = frame_inputs(job, scene, f).camera
                mvp = cam.projection_matrix(flip_y=True) @ cam.view_matrix(target)
                t0 = time.perf_counter()
                cast(moderngl.Uniform, prog["u_mvp"]).write(mvp.T.astype(np.float32).tobytes())
                fbo.use()
                ctx.viewport = (0, 0, w, h)
                ctx.enable(moderngl.DEPTH_TEST)
                fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
                vao.render(moderngl.TRIANGLES)
                finish()  # as the renderer waits: without the GIL, so the writer runs
                fbo.read_into(pool[slot].exr["beauty"], attachment=0, components=4, dtype="f2")
                fbo.read_into(pool[slot].png, attachment=1, components=4, dtype="f1")
                draw.append((time.perf_counter() - t0) * 1e3)
                inflight[slot] = writer.submit(write, pool[slot], out / f"floor.{k + 1:04d}")
                stamps.append(time.perf_counter())
            for fut in inflight:
                if fut is not None:
                    fut.result()
    finally:
        ctx.detect_framebuffer(0).use()
        for o in (vao, fbo, depth, t_half, t_png, vbo, ibo, prog):
            o.release()
    n = len(stamps)
    return {
        "frame_ms": (stamps[-1] - stamps[0]) / (n - 1) * 1e3 if n > 1 else draw[0] + enc[0],
        "draw_ms": float(np.median(draw[1:] or draw)),
        "encode_ms": float(np.median(enc[1:] or enc)),
        "frames": n,
    }


PYRENDER_CHILD = r"""
import json, os, sys, time
os.environ["PYOPENGL_PLATFORM"] = "egl"
import numpy as np, pyrender, trimesh
from tsuya.io.images import write_png
args = json.loads(open(sys.argv[1]).read())
scene = pyrender.Scene(ambient_light=[0.2, 0.2, 0.2])
if args["mesh"].endswith(".npz"):  # the mesh as Tsuya loaded it
    m = np.load(args["mesh"])
    tm = trimesh.Trimesh(m["v"], m["f"], vertex_normals=m["n"], process=False)
    scene.add(pyrender.Mesh.from_trimesh(tm, smooth=True))
else:  # the file through trimesh's loader (textures, materials), turned as Tsuya turns it
    tm = trimesh.load(args["mesh"], file_type="glb", force="scene")
    turn = np.array(args["turn"])
    for node in tm.graph.nodes_geometry:
        pose, geom = tm.graph[node]
        scene.add(pyrender.Mesh.from_trimesh(tm.geometry[geom], smooth=True), pose=turn @ pose)
w, h = args["res"]
cam = pyrender.PerspectiveCamera(yfov=np.radians(args["fov"]), aspectRatio=w / h,
                                 znear=args["near"], zfar=args["far"])
cam_node = scene.add(cam, pose=np.eye(4))
scene.add(pyrender.DirectionalLight(color=np.ones(3), intensity=3.0), pose=np.array(args["light_pose"]))
r = pyrender.OffscreenRenderer(w, h)
stamps, render_ms, enc_ms = [], [], []
for k, pose in enumerate(args["poses"]):
    scene.set_pose(cam_node, np.array(pose))
    t0 = time.perf_counter()
    color, depth = r.render(scene)
    t1 = time.perf_counter()
    write_png(os.path.join(args["out"], f"pyrender.{k + 1:04d}.png"), color)
    t2 = time.perf_counter()
    render_ms.append((t1 - t0) * 1e3); enc_ms.append((t2 - t1) * 1e3); stamps.append(t2)
r.delete()
n = len(stamps)
print(json.dumps({"frame_ms": (stamps[-1] - stamps[0]) / (n - 1) * 1e3,
                  "draw_ms": float(np.median(render_ms[1:])), "encode_ms": float(np.median(enc_ms[1:])),
                  "frames": n}))
"""


def pyrender_run(folder: Path, spec: dict, timeout: float = 300.0) -> dict | None:
    """pyrender on the job's mesh, resolution and camera path (PNG out), in a child process.
    None where pyrender is not installed or fails (the report says so)."""
    if pyrender_peer.path() is None:
        return None

    job = parse_spec(spec, folder)
    sp = job.spec
    scene = build_scene(job)
    mesh = scene.mesh
    poses = []
    cam = None
    for f in job_frames(sp):
        cam = frame_inputs(job, scene, f).camera
        pose = np.eye(4)
        pose[:3, :3] = cam.rot
        pose[:3, 3] = cam.position
        poses.append(pose.tolist())
    assert cam is not None  # a job has frames
    lf = job_frames(sp)[0].light
    # pyrender's directional light shines down its node's -Z: put +Z on L
    light_pose = np.eye(4)
    light_pose[:3, :3] = rotation(*lf)
    out = folder / "pyrender"
    out.mkdir(exist_ok=True)
    np.savez(folder / "pyrender_mesh.npz", v=mesh.positions, f=mesh.faces, n=mesh.normals)
    args = {
        "mesh": str(folder / "pyrender_mesh.npz"),
        "res": list(sp.resolution),
        "fov": sp.camera.fov,
        "near": cam.near,
        "far": cam.far,
        "poses": poses,
        "light_pose": light_pose.tolist(),
        "out": str(out),
    }
    return run_child(folder, args, timeout)


def run_child(folder: Path, args: dict, timeout: float) -> dict | None:
    """PYRENDER_CHILD with `args` (mesh: an .npz of Tsuya's arrays or a mesh file with its
    `turn`; res, fov, near, far, poses, light_pose, out) in the peer's environment: its
    timings, or None where it fails or times out."""
    (folder / "pyrender_args.json").write_text(json.dumps(args))
    (folder / "pyrender_child.py").write_text(PYRENDER_CHILD)
    try:
        p = subprocess.run(
            [sys.executable, str(folder / "pyrender_child.py"), str(folder / "pyrender_args.json")],
            capture_output=True,
            text=True,
            timeout=timeout,
            env=pyrender_peer.env(),
        )
    except subprocess.TimeoutExpired:
        return None
    if p.returncode != 0:
        sys.stderr.write("pyrender peer failed: " + p.stderr[-2000:] + "\n")
        return None
    return json.loads(p.stdout.strip().splitlines()[-1])
