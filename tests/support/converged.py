"""The renderer's own converged highlight: a job's highlight AOV at a setting and at
direct SSAA 8 (8 x 8 samples a pixel, past anything `auto` takes), compared on the
interior pixels of `quality.measured` (away from geometry edges, lookup seams and mask
borders, which `env.tolerance` does not bound: docs/accuracy.md)."""

from __future__ import annotations

import numpy as np

CONVERGED = 8  # SSAA factor per side of the converged render


def aovs(engine, scene, settings, frame) -> dict[str, np.ndarray]:
    """The EXR arrays (float64) of one frame (rendering.frame.FrameInputs) of `scene`
    drawn under `settings` (quality.auto.RenderSettings)."""
    from tsuya.rendering.gpu_arrays import frame_arrays

    return frame_arrays(scene, engine, settings, [frame])[0]
