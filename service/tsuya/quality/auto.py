"""A resolved scene's render settings: what its spec fixed, and where it said `auto`
(env.mode, env.face_size, aa.mode) the cheapest setting whose predicted highlight error
is within env.tolerance, with geometry edges and cel terminators at `aa: auto`'s own
pixel filter (quality.choose.EDGE_SSAA; docs/accuracy.md says what is bounded and what not).

The error model reads the scene (`scene.build_scene`) over a sample of its frames as the
frame step makes them (`rendering.frame.model_frames`: cameras, light directions and keyed
placements), so the model sees the frames that are drawn: `model_inputs` (the highlight
layers and the view, quality.inputs) and `cel_inputs` (the cel terminators,
quality.cel); `choose_settings` weighs the candidates (quality.choose) and returns the
`RenderSettings` the GPU scene is built with.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from ..method.keys import Placement
from ..scene import Scene
from ..spec import JobSpec
from . import cel as quality_cel
from . import choose as quality_choose
from . import inputs as quality_inputs
from .cel import CelInput
from .model import LayerInput, ViewInput

if TYPE_CHECKING:  # the frames come from the frame step, which imports this module's caller
    from ..rendering.frame import FrameInputs


@dataclass(frozen=True)
class RenderSettings:
    """How a scene is rendered: env mode ("cube" | "direct"), cube face size (None in
    direct mode), whether the cube is mipmapped, anti-aliasing ("none" | "msaa" | "ssaa")
    and its samples; auto: the error model's record of the choice (None where nothing was
    automatic), kept in the manifest."""

    mode: str
    face_size: int | None
    mipmaps: bool
    aa: str
    samples: int
    auto: dict | None = None


def is_automatic(spec: JobSpec) -> bool:
    """Whether a job spec leaves any of env.mode, env.face_size (cube) or aa.mode `auto`."""
    env = spec.env
    return (
        env.mode == "auto"
        or spec.aa.mode == "auto"
        or (env.mode != "direct" and env.face_size == "auto")
    )


def model_inputs(
    scene: Scene, frames: Sequence[FrameInputs]
) -> tuple[list[LayerInput], ViewInput, bool]:
    """What the error model reads of a scene over `frames` (the sample the model looks
    at): its layers (textures, footprints at their keys' smallest scale, lookups, the
    curvature of the lookup normal under each, keyed positions), the view, and whether the
    highlights move (the cube rebuilt each frame)."""
    mesh = scene.mesh
    layers = []
    for i, sl in enumerate(scene.layers):
        h = sl.spec
        kappa = quality_inputs.lookup_curvature(
            mesh.positions, mesh.normals, mesh.faces, sl.center, h.gamma, sl.face_mask, sl.proxy
        )
        bg = None if sl.background is None else sl.background * np.float32(h.background.intensity)
        k = scene.paths[i].min_scale()  # scale keys shrink the footprint: the sharpest it gets
        footprint = Placement(0.0, 0.0, (k, k)).footprint(h.footprint)
        positions = [f.placements[i].position for f in frames]
        layers.append(
            quality_inputs.layer_input(
                h.name,
                sl.highlight,
                bg,
                footprint,
                h.intensity,
                h.lookup,
                h.space,
                kappa,
                positions,
            )
        )
    view = quality_inputs.view_input([f.camera for f in frames], scene.fit.radius)
    moving = len(frames) > 1 and any(np.ptp(lay.positions, axis=0).max() > 0 for lay in layers)
    return layers, view, moving


def cel_inputs(scene: Scene, frames: Sequence[FrameInputs]) -> CelInput | None:
    """The cel terminators the error model reads of a scene over `frames`, or None where
    no material's lit and shade differ."""
    mesh = scene.mesh
    _, face_material = mesh.material_table()
    cameras = [f.camera for f in frames]
    radius_px = quality_inputs.view_input(cameras[:1], scene.fit.radius).radius_px
    visible = 1.0  # what the layers' environments leave of the diffuse wherever it is
    for sl in scene.layers:
        if sl.face_mask is None and sl.mask_image is None:
            bg = sl.spec.background
            a = float(sl.background[..., 3].min()) if sl.background is not None else bg.color[3]
            visible *= 1.0 - min(1.0, a * bg.intensity * sl.spec.intensity)
    return quality_cel.cel_input(
        mesh.positions,
        mesh.normals,
        mesh.faces,
        face_material,
        scene.shading,
        cameras,
        np.array([f.light for f in frames]),
        radius_px,
        closed=mesh.closed,
        visible=visible,
    )


def choose_settings(
    scene: Scene, frames: Sequence[FrameInputs], draft: bool = False
) -> RenderSettings:
    """The scene's settings: as its spec gives them, and where it says `auto` the cheapest
    whose predicted highlight error (from the layers' textures, footprints, lookups, the
    mesh's curvature and the cameras and keyed positions of `frames`) is within
    `env.tolerance`, supersampled at least EDGE_SSAA under `aa: auto` for the edges.
    draft: a preview's settings: no supersampling under `aa: auto` (DRAFT_SSAA) and the
    env for DRAFT_TOLERANCE or the job's, the looser."""
    sp = scene.job.spec
    env, aa = sp.env, sp.aa
    w, hgt = sp.resolution
    if not is_automatic(sp):
        face = int(env.face_size) if env.mode == "cube" else None
        return _settings(sp, env.mode, face, aa.mode, _fixed_samples(sp))
    layers, view, moving = model_inputs(scene, frames)
    options = quality_choose.candidates(
        env.mode, env.face_size, aa.mode, aa.samples, min(w, hgt), draft
    )
    tolerance = max(env.tolerance, quality_choose.DRAFT_TOLERANCE) if draft else env.tolerance
    if not scene.layers:  # no highlight: the environment is never looked up
        mode = "direct" if env.mode == "auto" else env.mode
        face = quality_choose.MIN_FACE if env.face_size == "auto" else env.face_size
        face = None if mode == "direct" else int(face)
        options = list(dict.fromkeys(replace(o, mode=mode, face_size=face) for o in options))
    s, record = quality_choose.choose(
        layers, view, options, tolerance, w, hgt, moving, diffuse=cel_inputs(scene, frames)
    )
    record["draft"] = draft
    record["auto"] = auto_fields(sp)
    st = settings_for(sp, s, record)
    record["edges"] = edges_record(sp, st, record["edges"]["cel_predicted_p999"], draft)
    return st


def auto_fields(sp: JobSpec) -> list[str]:
    """The settings a job leaves to `auto` (env.mode, env.face_size, aa.mode)."""
    env = sp.env
    fields = (
        ("env.mode", env.mode == "auto"),
        ("env.face_size", env.mode != "direct" and env.face_size == "auto"),
        ("aa.mode", sp.aa.mode == "auto"),
    )
    return [k for k, on in fields if on]


def edges_record(sp: JobSpec, st: RenderSettings, cel: float, draft: bool = False) -> dict:
    """The manifest's `env.auto.edges`: the anti-aliasing geometry edges and cel
    terminators get, the pixel filter `aa: auto` promises them (None: aa fixed, or a
    draft), and what the cel model predicts of the terminators there (not bounded)."""
    return {
        "aa": {"mode": st.aa, "samples": st.samples},
        "default": {"mode": "ssaa", "samples": quality_choose.EDGE_SSAA}
        if sp.aa.mode == "auto" and not draft
        else None,
        "bounded": False,  # geometry edges and cel terminators: the pixel filter, no bound
        "cel_predicted_p999": round(float(cel), 6),
    }


def settings_for(sp: JobSpec, c: quality_choose.Candidate, record=None) -> RenderSettings:
    """The RenderSettings of candidate `c` for a job: its env mode and face, its
    supersampling where `aa` is auto (SSAA c.ssaa, none at 1), else the spec's aa."""
    aa = sp.aa
    if aa.mode == "auto":
        aa_mode, samples = ("ssaa", c.ssaa) if c.ssaa > 1 else ("none", 1)
    else:
        aa_mode, samples = aa.mode, _fixed_samples(sp)
    return _settings(sp, c.mode, c.face_size, aa_mode, samples, record)


def _fixed_samples(sp: JobSpec) -> int:
    """The samples of an `aa` the job fixes (its own, else MSAA 4, SSAA 2, none 1)."""
    aa = sp.aa
    return aa.samples or (4 if aa.mode == "msaa" else 2 if aa.mode == "ssaa" else 1)


def _settings(sp: JobSpec, mode, face_size, aa_mode, samples, record=None) -> RenderSettings:
    """RenderSettings with the cube's mipmaps resolved (`env.mipmaps`; auto: where the
    face is larger than the shading resolution, quality.choose.needs_mipmaps)."""
    mipmaps = False
    if mode == "cube":
        face_size = face_size or quality_choose.MIN_FACE
        if sp.env.mipmaps == "auto":
            k = samples if aa_mode == "ssaa" else 1
            mipmaps = quality_choose.needs_mipmaps(face_size, min(sp.resolution) * k)
        else:
            mipmaps = bool(sp.env.mipmaps)
    return RenderSettings(mode, face_size, mipmaps, aa_mode, samples, record)
