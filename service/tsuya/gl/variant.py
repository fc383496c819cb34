"""The shader variant of a GPU scene: what a frame writes (`Targets`) and what the frame
pass compiles (the defines of shaders/shade.* and shaders/outline.*), as pure functions of
the resolved scene, its render settings and its targets. No GL: tests/gl/test_variant.py
checks them on scenes.

Each job compiles only what it needs: no AOV target that was not asked for, no cube pass
in direct mode, no pseudo-normal attribute for a layer with gamma = 0, no alpha test,
blending, MToon ramp or outline pass that no material uses, no capsule, footprint-shape
or lookup-AOV code unless a layer uses it.

Per-layer lookup AOVs (`<layer>.u`, `<layer>.v`, `<layer>.mask`, float) are packed four
to a float RGBA target (`lookup0`, `lookup1`, ...), in layer order, then u, v, mask.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import SpecError
from ..method.proxies import CapsuleProxy, as_proxy
from ..quality.auto import RenderSettings
from ..scene import Scene
from ..spec import JobSpec

COLOR_AOVS = ("diffuse", "highlight")
AOV_COMPONENTS = {"beauty": 4, "diffuse": 4, "highlight": 4, "N": 4, "Nb": 4, "Z": 1}
FRAME_AOVS = ("diffuse", "highlight", "N", "Nb", "Z")  # in target order after beauty
LAYER_AOVS = ("u", "v", "mask")  # `<layer>.u` ...: the lat-long lookup of R and the mask
_LOOKUP_COMPONENT = {"u": "x", "v": "y", "mask": "z"}  # in the shader's lk[i]
# what the outline pass shares with the frame pass, besides the targets
_OUTLINE_DEFINES = (
    "NUM_TARGETS",
    "MAT_TEXTURE",
    "BASE_VERTEX",
    "CEL_LINEAR",
    "SHADE_TEXTURE",
    "ALPHA_MASK",
)


@dataclass(frozen=True)
class Targets:
    """What a frame produces: resolution, anti-aliasing, AOVs, PNG bit depth (or None)."""

    width: int
    height: int
    aa: str = "none"  # "none" | "msaa" | "ssaa"
    samples: int = 1
    aovs: tuple[str, ...] = ()
    exr: bool = True
    png_bits: int | None = 8


def targets(spec: JobSpec, settings: RenderSettings) -> Targets:
    """The targets of a job's frames under its settings (anti-aliasing as chosen)."""
    out = spec.outputs
    return Targets(
        width=spec.resolution[0],
        height=spec.resolution[1],
        aa=settings.aa,
        samples=settings.samples,
        aovs=tuple(out.exr.aovs) if out.exr else (),
        exr=out.exr is not None,
        png_bits=out.png.bits if out.png else None,
    )


@dataclass(frozen=True)
class Variant:
    """The frame pass's defines; the outline pass's (None: no outlined material); each
    layer's pseudo-normal attribute slot (-1: gamma 0, none); the frame pass's targets in
    attachment order; the EXR's AOVs in channel order; each layer AOV's packed target and
    channel; whether the frame pass writes the PNG itself (no resolve pass); whether a
    layer's keys turn or fade its footprint."""

    defines: dict[str, object]
    outline_defines: dict[str, object] | None
    pslot: tuple[int, ...]
    target_names: tuple[str, ...]
    exr_names: tuple[str, ...]
    lookup_slots: dict[str, tuple[str, int]]
    png_in_shade: bool
    shaped: bool


def bool_array(xs) -> str:
    """A GLSL bool array literal."""
    return "bool[](" + ",".join("true" if x else "false" for x in xs) + ")"


def int_array(xs) -> str:
    """A GLSL int array literal."""
    return "int[](" + ",".join(str(int(x)) for x in xs) + ")"


def variant(scene: Scene, settings: RenderSettings, t: Targets, max_targets: int = 8) -> Variant:
    """The variant of `scene` drawn under `settings` into targets `t`. Raises SpecError
    (outputs.exr.aovs) where it needs more render targets than `max_targets` (the GPU's
    GL_MAX_DRAW_BUFFERS)."""
    layers, sh = scene.layers, scene.shading
    gamma = [sl.spec.gamma for sl in layers]
    pslot, n_pseudo = [], 0
    for g in gamma:
        pslot.append(n_pseudo if g > 0.0 else -1)
        n_pseudo += g > 0.0
    names = ["beauty"] + [n for n in FRAME_AOVS if t.exr and n in t.aovs]
    index = {n: i for i, n in enumerate(names)}  # target -> attachment
    lookups, lookup_slots = _lookup_targets(scene, t)
    for tname in lookups:
        index[tname] = len(names)
        names.append(tname)
    exr_names = [n for n in names if not n.startswith("lookup")] + list(lookup_slots)
    shaped = any(p.turns for p in scene.paths)
    capsule = [
        isinstance(as_proxy(_proxy(sl)), CapsuleProxy) and g > 0.0 for sl, g in zip(layers, gamma)
    ]
    has_blend = any(m.alpha_mode == "BLEND" for m in sh)
    # Without anti-aliasing (and blending) the frame pass encodes the PNG itself.
    png_in_shade = t.aa == "none" and bool(t.png_bits) and not has_blend
    n_targets = len(names) + png_in_shade
    d: dict[str, object] = {
        "NUM_LAYERS": len(layers),
        "NUM_PSEUDO": n_pseudo,
        "NUM_TARGETS": n_targets,
        "TARGET_PNG": len(names) if png_in_shade else None,
        "ENV_CUBE": settings.mode == "cube",
        # a cube drawn in its highlight's frame, turned and faded at lookup (gl/envmap.py)
        "CUBE_TURN": settings.mode == "cube" and any(turnable(sl) for sl in layers),
        "ENV_DIRECT": settings.mode == "direct",
        "PERSPECTIVE": scene.job.spec.camera.projection == "perspective",
        "MAT_TEXTURE": any(
            m.texture is not None and (m.use_texture or m.alpha_mode != "OPAQUE") for m in sh
        ),
        "BASE_VERTEX": any(m.use_vertex for m in sh) and scene.mesh.colors is not None,
        "CEL_LINEAR": any(m.cel.ramp == "linear" for m in sh),
        "SHADE_TEXTURE": any(m.shade_from == "texture" and m.shade_texture is not None for m in sh),
        "ALPHA_MASK": any(m.alpha_mode == "MASK" for m in sh),
        "ALPHA_BLEND": has_blend,
        "MASK_FACES": any(sl.face_mask is not None for sl in layers),
        "MASK_TEXTURE": any(sl.mask_image is not None for sl in layers),
        "PROXY_CAPSULE": any(capsule),
        "FOOTPRINT_SHAPE": shaped and settings.mode == "direct",
        "LOOKUP_AOVS": bool(lookups),
    }
    if layers:
        d["LAYER_REFLECT"] = bool_array(sl.spec.lookup == "reflect" for sl in layers)
        d["LAYER_WORLD"] = bool_array(sl.spec.space == "world" for sl in layers)
        d["LAYER_PSLOT"] = "int[](" + ",".join(str(s) for s in pslot) + ")"
        if any(capsule):
            d["LAYER_CAPSULE"] = bool_array(capsule)
    for name, idx in index.items():
        if name.startswith("lookup"):
            k = name.removeprefix("lookup")
            d["TARGET_LOOKUP_" + k] = idx
            d["LOOKUP_" + k] = lookups[name]
        elif name != "beauty":
            d["TARGET_" + name.upper()] = idx
    if n_targets > max_targets:
        raise SpecError(
            "outputs.exr.aovs",
            f"{n_targets} render targets needed (beauty, AOVs, layer AOVs packed "
            f"four to a target{', PNG' if png_in_shade else ''}), but this GPU "
            f"draws to at most {max_targets}: ask for fewer AOVs",
        )
    outline = None
    if any(m.outline is not None for m in sh):
        outline = {k: v for k, v in d.items() if k.startswith("TARGET_") or k in _OUTLINE_DEFINES}
    return Variant(
        d,
        outline,
        tuple(pslot),
        tuple(names),
        tuple(exr_names),
        lookup_slots,
        png_in_shade,
        shaped,
    )


def layers_on(defines: dict[str, object], bits: int) -> dict[str, object]:
    """The frame pass's defines for draws whose faces carry the layers of `bits` (bit i:
    layer i; a face-mask class, gl/draws.py): LAYER_ON, the layers whose lookup is
    compiled (the others add nothing on those faces: their face mask is 0 there)."""
    n = defines["NUM_LAYERS"]
    assert isinstance(n, int)
    return {**defines, "LAYER_ON": bool_array(bool(bits >> i & 1) for i in range(n))}


def turnable(sl) -> bool:
    """Whether a scene layer's environment turns and fades with its highlight (a constant
    background, or none shown): `gl.envmap.LayerEnv.turnable` of its upload."""
    return sl.background is None or sl.spec.background.intensity == 0.0


def _proxy(sl):
    """A scene layer's pseudo-normal proxy (or its centre, a point)."""
    return sl.proxy if sl.proxy is not None else sl.center


def _lookup_targets(scene: Scene, t: Targets) -> tuple[dict[str, str], dict[str, tuple[str, int]]]:
    """The layer AOVs asked for, packed four to a target: each target's GLSL vec4 of lk[]
    components, and each AOV's (target, channel)."""
    want = [
        (f"{sl.spec.name}.{w}", i, w)
        for i, sl in enumerate(scene.layers)
        for w in LAYER_AOVS
        if t.exr and f"{sl.spec.name}.{w}" in t.aovs
    ]
    out, slots = {}, {}
    for k in range(0, len(want), 4):
        tname = f"lookup{k // 4}"
        parts = [f"lk[{i}].{_LOOKUP_COMPONENT[w]}" for _, i, w in want[k : k + 4]]
        out[tname] = "vec4(" + ",".join(parts + ["0.0"] * (4 - len(parts))) + ")"
        for c, (n, _, _) in enumerate(want[k : k + 4]):
            slots[n] = (tname, c)
    return out, slots
