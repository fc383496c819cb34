"""The avatars the tests use: the project's demo avatar (made on the fly into a session
folder, both VRM versions) and the shared Godette (skipped with a reason when
../shared is absent), plus the GL-against-reference render of a job."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.support.paths import SHARED_ASSETS

GODETTE = SHARED_ASSETS / "godette_vrm" / "Godette_vrm_v4.vrm"
HAIR_BAND = "hair_band.png"


def godette() -> Path:
    if not GODETTE.is_file():
        pytest.skip(f"shared asset missing: {GODETTE} (no ../shared beside the checkout)")
    return GODETTE


def demo_folder(tmp_path_factory) -> Path:
    """A folder with the demo assets (avatar_vrm0.vrm, avatar_vrm1.vrm, hair_band.png, ...)."""
    from tsuya.demo import make_demo_assets

    out = tmp_path_factory.mktemp("demo")
    make_demo_assets(out)
    return out


def gl_and_reference(renderer, job, ss: int = 1, frame: int = 0, mipmaps: bool = False):
    """(GL EXR arrays, reference dict, scene) of one frame of `job`: the frame pass and
    the float64 reference (method/reference.py) on the job's resolved scene. The
    reference samples textures at level 0 (bilinear); GL does too unless `mipmaps`
    (minified textures then differ by their mip filtering, which the reference does not
    model)."""
    from tsuya import runner
    from tsuya.aim import frame_placements
    from tsuya.method.angles import direction, relative
    from tsuya.method.frame import Frame
    from tsuya.method.reference import Surface, render_mesh
    from tsuya.scene import build_scene
    from tsuya.sequence import frames as job_frames

    scene = build_scene(job)
    if not mipmaps:
        for sh in scene.shading:
            for t in (sh.texture, sh.shade_texture):
                if t is not None:
                    t.mipmaps = False
    f = job_frames(job.spec)[frame]
    cam = runner.make_camera(job, f, scene.fit)
    drx, dry = relative(f.view, f.light)
    positions = frame_placements(scene, cam, drx, dry)
    fr = runner.upload(scene, renderer)
    try:
        arrays = fr.new_arrays()
        fr.render(cam, direction(*f.light), positions, arrays)
        gl = {k: v.astype(np.float64) for k, v in arrays.exr.items()}
    finally:
        fr.release()
    layers = scene.reference_layers(positions)
    m = scene.mesh
    _, fm = m.material_table()
    ref = render_mesh(
        Frame(cam, direction(*f.light), scene.shading[0].cel, layers=layers),
        m.positions,
        m.normals,
        m.faces,
        ss=ss,
        radius_scale=scene.fit.bound,
        surface=Surface(scene.shading, fm, m.uv0, m.colors),
    )
    return gl, ref, scene
