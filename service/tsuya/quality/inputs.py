"""What the error model reads of a job: each layer's texture detail, footprint, lookup
and keyed positions, the mesh's lookup curvature, and the camera of every frame."""

from __future__ import annotations

import numpy as np

from ..method.normals import blend
from ..method.vectors import normalize
from .model import LayerInput, ViewInput
from .sharpness import detail

MAX_FRAMES = 48  # frames looked at, evenly spread over the sequence (first and last kept)


def frame_sample(n: int) -> np.ndarray:
    """Indices of the frames the model looks at, of n."""
    if n <= MAX_FRAMES:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, MAX_FRAMES)).astype(int))


def lookup_curvature(
    positions, normals, faces, center, gamma: float, face_mask=None, proxy=None
) -> float:
    """Radians the blended lookup normal turns per world unit along the surface: the 99th
    percentile over the edges of the faces that carry the layer. A sphere around O with
    gamma 1 (or its own normals) gives 1 / radius. proxy: the layer's pseudo-normal proxy
    (method.proxies; its `vector` is p - O), else the pseudo normals point from center."""
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if face_mask is not None:
        f = f[np.asarray(face_mask, dtype=bool)]
    if len(f) == 0:
        return 0.0
    e = np.unique(np.sort(f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0)
    p = np.asarray(positions, dtype=np.float64)
    n = np.asarray(normals, dtype=np.float64)
    n = normalize(n)
    used = np.unique(e)
    nb = np.zeros_like(p)
    offsets = (
        proxy.vector(p[used]) if proxy is not None else p[used] - np.asarray(center, np.float64)
    )
    nb[used] = blend(n[used], offsets, gamma)
    dp = np.linalg.norm(p[e[:, 0]] - p[e[:, 1]], axis=1)
    chord = np.linalg.norm(nb[e[:, 0]] - nb[e[:, 1]], axis=1)
    angle = 2.0 * np.arcsin(np.clip(chord / 2.0, 0.0, 1.0))
    # edges shorter than this share of the mesh's extent (welded seams) give no curvature
    ok = dp > 1e-9 * max(float(np.ptp(p[used], axis=0).max()), 1e-30)
    return float(np.percentile(angle[ok] / dp[ok], 99)) if ok.any() else 0.0


def layer_input(
    name: str,
    highlight: np.ndarray,
    background: np.ndarray | None,
    footprint,
    intensity: float,
    lookup: str,
    space: str,
    kappa: float,
    positions,
) -> LayerInput:
    """A layer for the model. highlight (h, w, 4) and background (H, W, 4) or None:
    linear premultiplied as uploaded (the background times its intensity)."""
    w, h = (float(x) for x in footprint)
    return LayerInput(
        name=name,
        detail=detail(highlight, "highlight", whole_turn=w >= 1.0),
        background=None if background is None else detail(background, "background"),
        footprint=(w, h),
        intensity=float(intensity),
        lookup=lookup,
        space=space,
        kappa=float(kappa),
        positions=np.asarray(positions, dtype=np.float64).reshape(-1, 2),
    )


def view_input(cameras, radius: float) -> ViewInput:
    """The camera side from the frames' cameras (method.frame.Camera) and the mesh's
    bounding radius (world units)."""
    c0 = cameras[0]
    if c0.projection == "perspective":
        world_per_px = 2.0 * c0.distance * np.tan(np.radians(c0.fov) / 2.0) / c0.height
        ray_per_px = 2.0 * np.tan(np.radians(c0.fov) / 2.0) / c0.height
    else:
        world_per_px = c0.ortho_height / c0.height
        ray_per_px = 0.0
    return ViewInput(
        rotations=np.stack([c.rot for c in cameras]),
        world_per_px=float(world_per_px),
        radius_px=float(radius / world_per_px),
        ray_per_px=float(ray_per_px),
        short=int(min(c0.width, c0.height)),
    )
