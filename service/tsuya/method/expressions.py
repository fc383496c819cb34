"""VRM expressions: from asked weights to morph target weights and material values
(VRMC_vrm-1.0/expressions.md; three-vrm's VRMExpressionManager).

An expression binds morph targets (node, target index, weight), material colours
(material, kind, target RGBA) and texture transforms (material, scale, offset). Its
value is clamped to [0, 1]; an `is_binary` expression outputs 1 above 0.5, else 0.

**Overrides.** Blink (blink, blinkLeft, blinkRight), lookAt (lookUp, lookDown, lookLeft,
lookRight) and mouth (aa, ih, ou, ee, oh) expressions are procedural: another expression
with `overrideBlink` (or `overrideLookAt`, `overrideMouth`) `block` removes them while
its output is above 0, `blend` attenuates them by its output. The procedural ones are
multiplied by `max(0, 1 - sum of the amounts)` (block: 1 when the output > 0; blend: the
output). The overriding expression's *output* counts, so a binary one below 0.5 does not
override; an overridden binary expression is suppressed entirely by any override; an
expression's override of its own kind is ignored (the spec: "settings for the same kind
are treated as invalid").

**Accumulation** ("Expression update algorithm"): morph weights are summed over the
binds, `sum_e bind.weight * applied_e` (not clamped, as three-vrm); a material value is
`base + sum_e (target - base) * applied_e` (colours) and likewise a texture transform's
scale and offset.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

BLINK = ("blink", "blinkLeft", "blinkRight")
LOOK = ("lookUp", "lookDown", "lookLeft", "lookRight")
MOUTH = ("aa", "ih", "ou", "ee", "oh")
PRESETS = ("happy", "angry", "sad", "relaxed", "surprised", *MOUTH, *BLINK, *LOOK, "neutral")
# three-vrm VRMExpressionLoaderPlugin.v0v1PresetNameMap: VRM 0.x preset -> 1.0 name
V0_PRESETS = {
    "a": "aa",
    "e": "ee",
    "i": "ih",
    "o": "oh",
    "u": "ou",
    "blink": "blink",
    "joy": "happy",
    "angry": "angry",
    "sorrow": "sad",
    "fun": "relaxed",
    "lookup": "lookUp",
    "lookdown": "lookDown",
    "lookleft": "lookLeft",
    "lookright": "lookRight",
    "blink_l": "blinkLeft",
    "blink_r": "blinkRight",
    "neutral": "neutral",
}
OVERRIDES = ("none", "block", "blend")
COLOR_KINDS = ("color", "emissionColor", "shadeColor", "matcapColor", "rimColor", "outlineColor")


@dataclass(frozen=True)
class MorphBind:
    """Morph target `index` of the mesh of glTF node `node`, at `weight` (0..1)."""

    node: int
    index: int
    weight: float


@dataclass(frozen=True)
class ColorBind:
    """Material `material`'s colour `kind` (COLOR_KINDS) toward `target` (linear RGBA)."""

    material: int
    kind: str
    target: tuple[float, float, float, float]


@dataclass(frozen=True)
class UvBind:
    """Material `material`'s texture transform toward `scale`, `offset` (glTF UVs)."""

    material: int
    scale: tuple[float, float]
    offset: tuple[float, float]


@dataclass(frozen=True)
class Expression:
    """One expression of a VRM (preset ones under their 1.0 names)."""

    name: str
    preset: bool = False
    is_binary: bool = False
    override_blink: str = "none"
    override_look_at: str = "none"
    override_mouth: str = "none"
    morphs: tuple[MorphBind, ...] = ()
    colors: tuple[ColorBind, ...] = ()
    uvs: tuple[UvBind, ...] = field(default=())


def preset_name(name: str) -> str:
    """A preset's VRM 1.0 name for a 0.x one (`joy` -> `happy`), else `name`."""
    return V0_PRESETS.get(name, name)


def _output(e: Expression, value: float) -> float:
    v = float(np.clip(value, 0.0, 1.0))
    return (1.0 if v > 0.5 else 0.0) if e.is_binary else v


def applied(expressions: dict[str, Expression], values: dict[str, float]) -> dict[str, float]:
    """Each expression's applied weight (name -> 0..1) for the asked `values` (name ->
    value; names not given are 0), after is_binary and the override rules."""
    out = {n: _output(e, values.get(n, 0.0)) for n, e in expressions.items()}
    groups = (("override_blink", BLINK), ("override_look_at", LOOK), ("override_mouth", MOUTH))
    factor = {}
    for attr, names in groups:
        amount = 0.0
        for n, e in expressions.items():
            mode = getattr(e, attr)
            if n in names or mode == "none" or out[n] <= 0.0:
                continue
            amount += 1.0 if mode == "block" else out[n]
        factor[names] = max(0.0, 1.0 - amount)
    for names, f in factor.items():
        for n in names:
            if n in out and f < 1.0:
                out[n] = 0.0 if expressions[n].is_binary else out[n] * f
    return out


def morph_weights(
    expressions: dict[str, Expression], weights: dict[str, float]
) -> dict[tuple[int, int], float]:
    """(node, target index) -> summed morph weight over every bind of every expression
    (`weights`: the applied weights)."""
    out: dict[tuple[int, int], float] = {}
    for n, e in expressions.items():
        w = weights.get(n, 0.0)
        for b in e.morphs:
            out[(b.node, b.index)] = out.get((b.node, b.index), 0.0) + b.weight * w
    return out


def material_colors(
    expressions: dict[str, Expression],
    weights: dict[str, float],
    base: Callable[[int, str], npt.ArrayLike],
) -> dict[tuple[int, str], np.ndarray]:
    """(material, kind) -> (4,) RGBA `base + sum (target - base) * w` for every bound
    colour; `base(material, kind)` gives the material's own value."""
    out: dict[tuple[int, str], np.ndarray] = {}
    for n, e in expressions.items():
        w = weights.get(n, 0.0)
        for b in e.colors:
            key = (b.material, b.kind)
            b0 = np.asarray(base(b.material, b.kind), dtype=np.float64)
            out[key] = out.get(key, b0) + (np.asarray(b.target, np.float64) - b0) * w
    return out


def uv_transforms(
    expressions: dict[str, Expression],
    weights: dict[str, float],
    base: Callable[[int], tuple[npt.ArrayLike, npt.ArrayLike]],
) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """material -> ((2,) scale, (2,) offset): `base(material)` ((2,), (2,)) moved toward
    each bind's by its weight (three-vrm VRMExpressionTextureTransformBind)."""
    out: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for n, e in expressions.items():
        w = weights.get(n, 0.0)
        for b in e.uvs:
            s0, o0 = (np.asarray(v, np.float64) for v in base(b.material))
            s, o = out.get(b.material, (s0, o0))
            out[b.material] = (
                s + (np.asarray(b.scale) - s0) * w,
                o + (np.asarray(b.offset) - o0) * w,
            )
    return out
