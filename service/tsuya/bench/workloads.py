"""The bench's workloads, written as ordinary job folders (meshes, textures, key files)
and their job specs:

- sphere: a unit icosphere (tessellation level L: 20 * 4**L triangles, vertices and
  normals exactly on the unit sphere) at the origin, the analytic sphere its reference;
- head: the demo's head with its bumpy hair cap as one mesh (about 28k triangles at
  level 5), its reference ray cast (method.reference.render_mesh).

One highlight layer (a soft ellipse with a notch, float EXR) over a lat-long gradient
background (float EXR); inline keys move it with Δry, so the dynamic cube is rebuilt
every frame of a turntable, as in the full method.
"""

from __future__ import annotations

from pathlib import Path
from typing import cast

import numpy as np
import trimesh

from ..demo import head_scene
from ..io.images import write_exr

CAMERA_DISTANCE = 5.0  # the sphere covers about half the frame at fov 30
FOV = 30.0


def ellipse_texture(h: int = 64, w: int = 96) -> np.ndarray:
    """Soft-edged warm ellipse, premultiplied, with an asymmetric green notch top-left."""
    yy, xx = np.mgrid[0:h, 0:w]
    r = np.hypot((xx + 0.5 - w / 2) / (w / 2), (yy + 0.5 - h / 2) / (h / 2))
    a = np.clip((1.0 - r) / 0.35, 0.0, 1.0)
    a = a * a * (3.0 - 2.0 * a)
    rgb = np.stack([np.ones_like(a), np.full_like(a, 0.85), np.full_like(a, 0.55)], -1)
    rgb[: h // 3, : w // 3] = (0.6, 1.0, 0.6)
    return np.concatenate([rgb * a[..., None], a[..., None]], -1).astype(np.float32)


def gradient_background(h: int = 64, w: int = 128) -> np.ndarray:
    """Smooth lat-long gradient, premultiplied alpha 0.4 (it jumps at u = 0/1)."""
    v, u = np.mgrid[0:h, 0:w]
    r = 0.3 * (u + 0.5) / w
    g = 0.3 * (v + 0.5) / h
    b = 0.15 + 0.1 * np.sin(2 * np.pi * (u + 0.5) / w)
    return np.stack([r, g, b, np.full_like(r, 0.4)], -1).astype(np.float32)


def write_obj(path: Path, v: np.ndarray, f: np.ndarray, vn: np.ndarray) -> Path:
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(v, np.float64).tolist()]
    lines += [f"vn {x!r} {y!r} {z!r}" for x, y, z in np.asarray(vn, np.float64).tolist()]
    lines += [
        f"f {a + 1}//{a + 1} {b + 1}//{b + 1} {c + 1}//{c + 1}"
        for a, b, c in np.asarray(f).tolist()
    ]
    path.write_text("\n".join(lines) + "\n")
    return path


def sphere_mesh(level: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ico = trimesh.creation.icosphere(subdivisions=level)
    v = np.asarray(ico.vertices, np.float64)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return v, np.asarray(ico.faces), v


def head_mesh() -> tuple[np.ndarray, np.ndarray, np.ndarray]:

    m = cast(trimesh.Trimesh, trimesh.util.concatenate(list(head_scene().geometry.values())))
    return (
        np.asarray(m.vertices, np.float64),
        np.asarray(m.faces),
        np.asarray(m.vertex_normals, np.float64),
    )


def write_assets(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    if not (folder / "hl.exr").exists():
        write_exr(folder / "hl.exr", ellipse_texture(), list("RGBA"), ["float"] * 4)
        write_exr(folder / "bg.exr", gradient_background(), list("RGBA"), ["float"] * 4)
    return folder


def mesh_file(folder: Path, scene: str, level: int = 6) -> str:
    name = f"sphere{level}.obj" if scene == "sphere" else "head.obj"
    p = folder / name
    if not p.exists():
        write_obj(p, *(sphere_mesh(level) if scene == "sphere" else head_mesh()))
    return name


def keys(footprint_u: float = 0.3) -> dict:
    """u follows Δry (a quarter turn of u per half turn of Δry), v a little with Δrx."""
    ks = []
    for dry in (-180.0, -90.0, 0.0, 90.0):
        ks.append(
            {
                "view": {"rx": 0.0, "ry": 0.0},
                "light": {"rx": 0.0, "ry": dry},
                "u": 0.5 + dry / 720.0,
                "v": 0.5,
            }
        )
    return {"interpolation": "linear", "v_range": [0.3, 0.7], "keys": ks}


def job_spec(
    folder: Path,
    scene: str,
    res: int,
    env: dict,
    aa: dict,
    frames: int,
    level: int = 6,
    footprint=(0.3, 0.3),
    degrees_per_frame: float = 3.0,
    exr: bool = True,
    png: bool = True,
    gamma: float | None = None,
) -> dict:
    """The bench job: a turntable of `frames` frames, `degrees_per_frame` apart."""
    write_assets(folder)
    mesh = mesh_file(folder, scene, level)
    cam = {"rx": -10.0, "ry": 20.0, "fov": FOV}
    if scene == "sphere":
        cam["distance"] = CAMERA_DISTANCE
    return {
        "name": "bench",
        "mesh": {"path": mesh},
        "resolution": [res, res],
        "camera": cam,
        "light": {"rx": -10.0, "ry": 80.0},
        "sequence": {
            "kind": "turntable",
            "frames": frames,
            "start": 20.0,
            "degrees": degrees_per_frame * frames,
        },
        "cel": {"threshold": 0.0, "softness": 0.05, "base": "color", "color": [1.0, 1.0, 1.0]},
        "highlights": [
            {
                "texture": "hl.exr",
                "footprint": list(footprint),
                "keys": keys(),
                "gamma": (1.0 if scene == "sphere" else 0.9) if gamma is None else gamma,
                "background": {"image": "bg.exr"},
            }
        ],
        "env": env,
        "aa": aa,
        "outputs": {
            "dir": "out",
            "name": "f",
            "exr": {"aovs": []} if exr else None,
            "png": {"bits": 8} if png else None,
        },
    }
