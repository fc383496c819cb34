"""Automatic settings: the cheapest env mode, cube face size and supersampling whose
predicted highlight error (quality.model) is within the job's tolerance.

What the tolerance bounds and what it does not (docs/accuracy.md): `env.tolerance` bounds the
highlight layers, the p99.9 of the highlight AOV's error against the float64 reference
over the interior pixels a highlight touches: what the env mode, the cube's face size and
mips and the supersampling do to the highlight term. Geometry edges (silhouettes,
occlusion, a mask's border) and the cel terminators are not in it: no supersampling up to
4 x 4 gets a cel step or an occlusion edge within a few 255ths (a step's p99.9 is about
contrast / 2k at k x k samples), so a bound there would always fail and always buy the
most expensive setting. They get a stated default instead, as a farm renderer's pixel
filter: with `aa: auto` every frame is supersampled at least EDGE_SSAA x EDGE_SSAA (a box
filter of 4 samples per pixel); the highlight may ask for more. SSAA 2 and not MSAA 4:
MSAA shades once per pixel (nothing for a terminator or a highlight's detail) and on
llvmpipe it measured dearer than SSAA 2 on every sample job (cube 256: 262 against 169
ms a frame on the head turntable, 371 against 231 on Godette). The cel model (quality.cel)
still says, in the record, what the terminators measure at the chosen setting.

Each setting the job leaves `auto` is chosen; the others are taken as given. Face sizes
run from a quarter of the short side (`min_face`, at least 32) to the shading resolution
(the short side times the SSAA factor; `auto_faces`): a larger face is minified and needs
its mip chain, which blurs more than its texels gain (`needs_mipmaps`). Supersampling is
1, 2 or 4 per side (MSAA shades once per pixel: it does nothing for a highlight's
interior). Where nothing meets the tolerance, the direct lookup with the smallest
predicted error is taken wherever the job allows the direct lookup (else the most
accurate of what it allows; the cheaper of equals), and `met` and `fallback` say so: the
model is loosest where it has nothing to offer (a highlight on a pole, a sparkle smaller
than a cube texel), and there the direct lookup with supersampling converges where a
cube of any size keeps its texels' blur.

Costs are the frame time a setting adds on this machine (model.json "cost", fitted to the
bench's sweeps by `tsuya bench --fit-cost`, bench/cost_fit.py): shaded samples, each
layer's lookup per sample, the direct lookup's further boxes (quality.boxes), the cube's
texels rebuilt each frame the highlight moves.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from .cel import CelInput, cel_error
from .model import (
    CAP,
    MODEL_FILE,
    Candidate,
    Coefficients,
    LayerInput,
    ViewInput,
    direct_taps,
    footprints,
    load,
    predict,
)

SIZES = tuple(1 << k for k in range(5, 12))  # 32 .. 2048
SSAA = (1, 2, 4)
MIN_FACE = SIZES[0]
EDGE_SSAA = 2  # `aa: auto`'s pixel filter for geometry edges and cel terminators (per side)
DRAFT_SSAA = 1  # previews' and the editor's supersampling under `aa: auto` (a draft)
DRAFT_TOLERANCE = CAP  # the highlight tolerance a draft is chosen for (docs/accuracy.md)
BOUNDS = "highlight"  # what env.tolerance bounds: the highlight AOV (not edges, terminators)


def min_face(short: int) -> int:
    """The smallest face `auto` takes for a frame whose short side is `short` pixels: a
    quarter of it (a power of two, at least MIN_FACE). Below that a cube texel spans
    several pixels, its blur is the whole error and the model is no bound there (a 32
    face on a smooth 512 px frame measured above its prediction); the rebuild it saves is
    under a millisecond."""
    return next((s for s in SIZES if s >= short / 4), SIZES[-1])


def auto_faces(short: int, ssaa: int) -> list[int]:
    """The face sizes `auto` weighs at SSAA `ssaa` on a frame of short side `short`."""
    return [s for s in SIZES if min_face(short) <= s <= ssaa * short] or [MIN_FACE]


def needs_mipmaps(face_size: int, n: int) -> bool:
    """Whether a cube of `face_size` needs its mip chain at shading resolution `n` (short
    side, pixels). A face no larger than the frame is looked up at about a texel per pixel
    or coarser, and its texels already hold Env filtered over their own footprint
    (cube_face.frag): box mips on top blur what the reference filters per pixel. A larger
    face is minified and aliases without them."""
    return int(face_size) > int(n)


@dataclass(frozen=True)
class Cost:
    """Frame time per setting: ns per shaded pixel, ns more per pixel and layer for the
    direct lookup (for the cube lookup), ns per further box a direct lookup splits into,
    ns per cube texel rebuilt, ms per rebuild."""

    px_ns: float
    direct_px_ns: float
    cube_px_ns: float
    tap_ns: float
    texel_ns: float
    rebuild_ms: float

    def ms(
        self,
        s: Candidate,
        width: int,
        height: int,
        layers: int,
        moving: bool,
        taps: float = 0.0,
        shown: float | None = None,
    ) -> float:
        """taps: the direct lookup's further boxes per pixel, summed over the layers;
        shown: the layers' shares of the frame's pixels, summed (default: each layer
        everywhere, `layers`): a layer is looked up only where its mask lets it."""
        px = width * height * s.ssaa * s.ssaa
        per_px = layers if shown is None else shown
        if s.mode == "direct":
            t = px * (self.px_ns + per_px * self.direct_px_ns + taps * self.tap_ns)
        else:
            t = px * (self.px_ns + per_px * self.cube_px_ns)
            if moving:
                assert s.face_size is not None  # a cube has a face size
                t += layers * (6 * s.face_size**2 * self.texel_ns + self.rebuild_ms * 1e6)
        return t * 1e-6  # ns to ms


def load_cost(path=None) -> Cost:
    return Cost(**json.loads((path or MODEL_FILE).read_text())["cost"])


def candidates(
    mode: str, face_size, aa_mode: str, aa_samples, short: int, draft: bool = False
) -> list[Candidate]:
    """Every setting the job allows: `auto` fields range, fixed ones stay (`aa: auto`
    from the edges' EDGE_SSAA up; a draft, DRAFT_SSAA and under `env.mode: auto` the
    cube, one lookup a pixel where the direct lookup's boxes follow the footprint: 44 ms
    against 8 a frame on the bench's head at 256²)."""
    modes = ("cube", "direct") if mode == "auto" else (mode,)
    if draft and mode == "auto":
        modes = ("cube",)
    ks: tuple[int, ...]
    if aa_mode == "auto" and draft:
        ks = (DRAFT_SSAA,)
    elif aa_mode == "auto":
        ks = tuple(k for k in SSAA if k >= EDGE_SSAA)  # the edges' pixel filter at least
    elif aa_mode == "ssaa":
        ks = (aa_samples or 2,)
    else:
        ks = (1,)  # none, or MSAA (one shading sample per pixel)
    out = []
    for m in modes:
        for k in ks:
            if m == "direct":
                out.append(Candidate("direct", None, k))
            elif face_size != "auto":
                out.append(Candidate("cube", int(face_size), k))
            else:
                out += [Candidate("cube", s, k) for s in auto_faces(short, k)]
    return out


def choose(
    layers: list[LayerInput],
    view: ViewInput,
    options: list[Candidate],
    tolerance: float,
    width: int,
    height: int,
    moving: bool,
    coef: Coefficients | None = None,
    cost: Cost | None = None,
    diffuse: CelInput | None = None,
) -> tuple[Candidate, dict]:
    """The cheapest of `options` whose predicted highlight error is within `tolerance`
    for every layer (or the most accurate). Returns it and the record the manifest keeps:
    what the tolerance bounds (BOUNDS), the predicted error, the term and layer that
    decided it, the estimated frame time, how many settings were weighed, and `edges`:
    the cel terminators' predicted p99.9 at the chosen supersampling (`diffuse`,
    quality.cel), which the tolerance does not bound. A tolerance above the model's CAP
    is taken as CAP."""
    coef = coef or load()
    cost = cost or load_cost()
    fps = [footprints(lay, view) for lay in layers]
    rows = []
    for s in options:
        preds = [(lay.name, predict(lay, view, s, coef, fp)) for lay, fp in zip(layers, fps)]
        worst = max(preds, key=lambda p: p[1].error, default=(None, None))
        err = worst[1].error if worst[1] is not None else 0.0
        taps = 0.0
        if s.mode == "direct":
            taps = sum(direct_taps(lay, view, fp, s.ssaa) for lay, fp in zip(layers, fps))
        rows.append((s, err, worst, cost.ms(s, width, height, len(layers), moving, taps)))
    ok = [r for r in rows if r[1] <= min(tolerance, CAP)]  # above CAP the model bounds nothing
    pool = ok or [r for r in rows if r[0].mode == "direct"] or rows
    if ok:
        pick = min(pool, key=lambda r: r[3])
    else:
        # above CAP a prediction says only that it is over: there more samples and larger
        # faces are what lowers the error (a hard band: cube 128 measured 38.6/255 where
        # the 64 that the model ranked first measured 64.9)
        pick = min(
            pool,
            key=lambda r: (
                round(min(r[1], CAP), 6),
                -(r[0].face_size or 1 << 30),
                -r[0].ssaa,
                r[3],
            ),
        )
    s, err, (name, pred), ms = pick
    record: dict[str, Any] = {
        "bounds": BOUNDS,
        "mode": s.mode,
        "face_size": s.face_size,
        "ssaa": s.ssaa,
        "predicted_p999": round(err, 6),
        "tolerance": float(tolerance),
        "met": bool(ok),
        "fallback": None if ok else ("direct" if s.mode == "direct" else "most accurate"),
        "estimated_ms": round(ms, 2),
        "candidates": len(rows),
    }
    if pred is not None:
        record["deciding"] = {
            "layer": name,
            "term": pred.deciding,
            "frame_sample": pred.frame,
            "terms": {k: round(v, 6) for k, v in pred.terms.items()},
        }
    cel, _ = cel_error(diffuse, s.ssaa, coef.a_cel)
    record["edges"] = {"cel_predicted_p999": round(cel, 6)}
    return s, record
