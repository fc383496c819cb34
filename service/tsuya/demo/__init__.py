"""The project's own demo assets, made by code: a character head with a hair cap and
eyes, a hair-band highlight (the anime "angel ring"), an eye sparkle, and a small
VRoid-like avatar in VRM 0.x and 1.0 (demo/avatar.py).

`tsuya demo` writes them to jobs/assets/, where the sample jobs find them; `tsuya demo
--jobs DIR` writes the assets into DIR/assets, then the key files, the OpenJD template and
the sample jobs that can render there (installed with the package as `tsuya.demo.jobs`)
into DIR, so an installed wheel has everything the README runs. Nothing here depends on
files from outside the project.
"""

from __future__ import annotations

import json
from importlib.resources import files
from pathlib import Path
from typing import cast

import numpy as np
import trimesh

from ..errors import SpecError
from ..io.atomic import write_bytes
from ..io.color import srgb_encode
from ..io.images import write_png
from ..spec import parse_spec
from .avatar import make_avatar_assets

SKIN = (0.93, 0.62, 0.50)
HAIR = (0.10, 0.07, 0.22)
EYE = (0.05, 0.10, 0.35)


def _colored(mesh: trimesh.Trimesh, rgb) -> trimesh.Trimesh:
    # glTF COLOR_0 is linear; trimesh stores it as uint8 (value * 255).
    c = np.tile(
        np.append(np.round(np.asarray(rgb) * 255), 255).astype(np.uint8), (len(mesh.vertices), 1)
    )
    mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=c)
    return mesh


def head_scene(subdivisions: int = 5) -> trimesh.Scene:
    """Head (unit sphere, slightly long), a bumpy hair cap and two eyes, as named parts."""
    head = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    head.vertices *= [0.95, 1.05, 0.98]

    cap = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.09)
    v = cap.vertices / np.linalg.norm(cap.vertices, axis=1, keepdims=True)
    az = np.arctan2(v[:, 0], v[:, 2])
    # Strands: ridges running down from the crown, so model normals scatter a highlight.
    bump = 0.025 * np.sin(az * 24.0) * np.clip(1.2 - v[:, 1], 0, 1)
    cap.vertices = v * (1.09 + bump)[:, None] * [0.97, 1.07, 1.0]
    # Keep the cap above a hairline: high over the face (+Z), low at the back.
    hairline = 0.42 * np.clip(v[:, 2], 0, 1) - 0.35 * np.clip(-v[:, 2], 0, 1) + 0.05
    keep = (v[:, 1] > hairline)[cap.faces].all(axis=1)
    cap.update_faces(keep)
    cap.remove_unreferenced_vertices()

    balls = []
    for x in (-0.34, 0.34):
        e = trimesh.creation.icosphere(subdivisions=3, radius=0.16)
        e.vertices *= [1.0, 1.3, 0.45]
        e.apply_translation([x, 0.05, 0.93])
        balls.append(e)
    eyes = cast(trimesh.Trimesh, trimesh.util.concatenate(balls))  # typed as Geometry

    scene = trimesh.Scene()
    scene.add_geometry(_colored(head, SKIN), geom_name="head", node_name="head")
    scene.add_geometry(_colored(cap, HAIR), geom_name="hair", node_name="hair")
    scene.add_geometry(_colored(eyes, EYE), geom_name="eyes", node_name="eyes")
    return scene


def band_texture(w: int = 512, h: int = 96) -> np.ndarray:
    """The hair band: a bright strip with a saw-tooth lower edge, soft alpha. (h, w, 4)
    linear premultiplied."""
    x = (np.arange(w) + 0.5) / w
    y = (np.arange(h) + 0.5) / h
    X, Y = np.meshgrid(x, y)
    teeth = 0.62 + 0.28 * np.abs(((X * 9.0) % 1.0) - 0.5) * 2.0
    top = 0.18 + 0.05 * np.sin(X * np.pi * 2.0)
    edge = 1.5 / h
    a = (
        np.clip((Y - top) / edge + 0.5, 0, 1)
        * np.clip((teeth - Y) / edge + 0.5, 0, 1)
        * np.clip(np.sin(np.pi * X) * 3.0, 0, 1)
    )
    rgb = np.array([1.0, 0.95, 1.0])
    return np.concatenate([a[..., None] * rgb, a[..., None]], axis=2).astype(np.float32)


def sparkle_texture(n: int = 96) -> np.ndarray:
    """A four-pointed star. (n, n, 4) linear premultiplied."""
    c = (np.arange(n) + 0.5) / n * 2.0 - 1.0
    X, Y = np.meshgrid(c, c)
    r = np.abs(X) ** 0.5 + np.abs(Y) ** 0.5
    a = np.clip((0.75 - r) * n / 6.0, 0, 1)
    return np.stack([a, a, a, a], axis=2).astype(np.float32)


def _png(path: Path, premul: np.ndarray) -> None:
    a = premul[..., 3:4]
    straight = np.where(a > 0, premul[..., :3] / np.where(a > 0, a, 1), 0)
    rgba = np.concatenate([srgb_encode(straight), a], axis=2)
    write_png(path, np.round(np.clip(rgba, 0, 1) * 255).astype(np.uint8))


def make_demo_assets(out: Path) -> list[Path]:
    """Write head.glb, hair_band.png, sparkle.png and the demo avatar (demo/avatar.py,
    avatar_vrm0.vrm and avatar_vrm1.vrm) into `out`; returns their paths."""

    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "head.glb", out / "hair_band.png", out / "sparkle.png"]
    write_bytes(paths[0], head_scene().export(file_type="glb"))
    _png(paths[1], band_texture())
    _png(paths[2], sparkle_texture())
    return paths + make_avatar_assets(out)


def write_sample_jobs(dest: Path) -> tuple[list[Path], list[str]]:
    """Write the packaged key files, OpenJD template and the sample jobs (`*.json`) that can
    render in `dest` (every file they name is there: write the demo assets first) into
    `dest`. Returns (the paths written, one line per job left out saying why). A file that
    is already the packaged one is left alone."""
    root = files("tsuya.demo.jobs")
    written, skipped = [], []
    for sub, pattern in (("keys", ".json"), ("openjd", ".yaml"), ("", ".json")):
        folder = root.joinpath(sub) if sub else root
        for item in sorted(folder.iterdir(), key=lambda t: t.name):
            if not item.name.endswith(pattern):
                continue
            data = item.read_bytes()
            if not sub:  # a job: only one that renders here
                try:
                    parse_spec(json.loads(data), dest, sandbox=False)
                except SpecError as e:
                    skipped.append(f"{item.name}: not written, it cannot render in {dest} ({e})")
                    continue
            target = dest / sub / item.name
            target.parent.mkdir(parents=True, exist_ok=True)
            if not (target.is_file() and target.read_bytes() == data):
                write_bytes(target, data)
            written.append(target)
    return written, skipped
