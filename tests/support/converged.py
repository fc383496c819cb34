"""The renderer's own converged highlight: a job's highlight AOV at a setting and at
direct SSAA 8 (8 x 8 samples a pixel, past anything `auto` takes), and the interior
pixels they are compared on (away from geometry edges, lookup seams and mask borders,
which `env.tolerance` does not bound: docs/accuracy.md)."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import binary_erosion

CONVERGED = 8  # SSAA factor per side of the converged render
Z_REL = 1e-3  # an occlusion edge: the depth's second difference over this of the depth
N_JUMP = 0.15  # a crease or a lookup seam: N or Nb stepping this much to a neighbour


def aovs(engine, scene, settings, frame) -> dict[str, np.ndarray]:
    """The EXR arrays (float64) of one frame (rendering.frame.FrameInputs) of `scene`
    drawn under `settings` (quality.auto.RenderSettings)."""
    from tsuya.rendering.gpu import upload

    with engine.current():
        fr = upload(scene, engine, settings)
        try:
            a = fr.new_arrays()
            fr.render(frame.camera, frame.light, frame.placements, a)
            return {k: np.array(v, np.float64) for k, v in a.exr.items()}
        finally:
            fr.release()


def interior(ref: dict[str, np.ndarray], layers) -> np.ndarray:
    """(H, W) bool: covered pixels inside some layer's mask (eroded by one), with no
    occlusion edge (Z), crease or lookup seam (N, Nb) at them or their neighbours, where
    the highlight shows (alpha over 1e-4). ref needs Z, N, Nb and <layer>.mask."""
    z = ref["Z"][..., 0]
    cov = np.isfinite(z) & (z != 0) & (np.abs(z) < 1e30)
    zz = np.where(cov, z, 0.0)
    edge = ~cov
    for ax in (0, 1):
        d2 = np.abs(np.diff(zz, 2, axis=ax))
        pad = [(1, 1) if q == ax else (0, 0) for q in (0, 1)]
        edge |= np.pad(d2, pad) > Z_REL * np.maximum(np.abs(zz), 1e-6)
    for name in ("N", "Nb"):
        n = ref[name][..., :3]
        for ax in (0, 1):
            jump = np.linalg.norm(np.diff(n, axis=ax), axis=-1) > N_JUMP
            pad = [(0, 1) if q == ax else (0, 0) for q in (0, 1)]
            edge |= np.pad(jump, pad) | np.pad(jump, [(p[1], p[0]) for p in pad])
    inside = np.zeros(z.shape, bool)
    for name in layers:
        inside |= binary_erosion(ref[f"{name}.mask"][..., 0] > 0.999, iterations=1)
    return binary_erosion(~edge, iterations=1) & inside & (ref["highlight"][..., 3] > 1e-4)


def highlight_p999(got: dict, ref: dict, layers) -> tuple[float, int]:
    """p99.9 of |got - ref| over the highlight AOV's channels at `interior` (/255), and
    how many pixels that is."""
    m = interior(ref, layers)
    e = np.abs(got["highlight"] - ref["highlight"]).max(axis=-1)[m] * 255.0
    return (float(np.percentile(e, 99.9)) if e.size else 0.0), int(m.sum())
