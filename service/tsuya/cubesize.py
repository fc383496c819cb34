"""Automatic cube face size from the error model that `tsuya bench` fits.

The model predicts the 99.9th percentile of |GL - float64 reference| over interior
pixels (linear RGBA) of a cube-mapped highlight layer:

    err(S, n, w) = sqrt((a / n) ** 2 + (b * S ** -alpha * w ** -beta) ** 2)

S: cube face size (texels); n: shading resolution along the short side of the image
(pixels, times the supersampling factor); w: the layer's smaller footprint side in
lat-long units. The first term is the floor of any lookup at this resolution without
anti-aliasing (point-sampled edges: no face size removes it), the second the cube's own
discretisation. The coefficients live in cube_model.json next to this file, written by
`tsuya bench --fit-model` (docs/benchmarks.md shows the fit).

The model and the choice cover faces no larger than the shading resolution, the ones
sampled without mipmaps (`needs_mipmaps`): a larger face is minified, and its mip chain
blurs more than the finer texels gain (measured), so it is never the better choice.
`choose_face_size` returns the smallest power of two in [MIN_FACE, min(MAX_FACE, n)]
whose prediction meets the tolerance; where the floor alone exceeds the tolerance (no
size can meet it), the smallest size whose discretisation term alone is within it (a
larger face would cost time and buy little), at most that largest size.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from pathlib import Path

from .constants import FOOTPRINT_MIN

MODEL_FILE = Path(__file__).with_name("cube_model.json")
MIN_FACE, MAX_FACE = 32, 2048
SIZES = tuple(1 << k for k in range(5, 12))  # 32 .. 2048


@dataclass(frozen=True)
class CubeModel:
    a: float
    b: float
    alpha: float
    beta: float
    fitted_on: str = ""

    def predict(self, face: float, n: float, footprint: float) -> float:
        floor = self.a / max(float(n), 1.0)
        disc = (
            self.b * float(face) ** -self.alpha * max(float(footprint), FOOTPRINT_MIN) ** -self.beta
        )
        return float((floor * floor + disc * disc) ** 0.5)

    def discretisation(self, face: float, footprint: float) -> float:
        return (
            self.b * float(face) ** -self.alpha * max(float(footprint), FOOTPRINT_MIN) ** -self.beta
        )

    def floor(self, n: float) -> float:
        return self.a / max(float(n), 1.0)


@cache
def load_model(path: str | None = None) -> CubeModel:
    data = json.loads(Path(path or MODEL_FILE).read_text())
    c = data["coefficients"]
    return CubeModel(
        float(c["a"]),
        float(c["b"]),
        float(c["alpha"]),
        float(c["beta"]),
        str(data.get("fitted_on", "")),
    )


def needs_mipmaps(face_size: int, n: int) -> bool:
    """Whether a cube of `face_size` needs its mip chain at shading resolution `n` (short
    side, pixels). A face no larger than the frame is looked up at about a texel per pixel
    or coarser, and its texels already hold Env filtered over their own footprint
    (cube_face.frag): box mips on top blur what the reference filters per pixel (the bench
    measured p99.9 0.031 with mips, 0.004 without, cube 256 at 512², and no worse on a
    sharp checkered highlight). A larger face is minified and aliases without them."""
    return int(face_size) > int(n)


def choose_face_size(
    n: int, footprints: list[float], tolerance: float, model: CubeModel | None = None
) -> dict:
    """The face size for shading resolution `n` (short side, pixels) and the layers'
    smaller footprint sides. Returns {"face_size", "predicted_p999", "floor", "tolerance",
    "met"}: met is False where no size reaches the tolerance (the floor is above it)."""
    m = model or load_model()
    w = min(footprints) if footprints else 1.0
    sizes = [s for s in SIZES if s <= n] or [MIN_FACE]
    pick, met = None, True
    for s in sizes:
        if m.predict(s, n, w) <= tolerance:
            pick = s
            break
    if pick is None:
        # the floor alone is above the tolerance: hold the cube's own term to it
        met = False
        pick = next((s for s in sizes if m.discretisation(s, w) <= tolerance), sizes[-1])
    return {
        "face_size": int(pick),
        "predicted_p999": round(m.predict(pick, n, w), 6),
        "floor": round(m.floor(n), 6),
        "tolerance": float(tolerance),
        "met": met,
        "shading_resolution": int(n),
        "footprint": float(w),
    }
