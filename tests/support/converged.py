"""The renderer's own converged highlight: a job's highlight AOV at a setting and at
direct SSAA 8 (8 x 8 samples a pixel, past anything `auto` takes), compared on the
interior pixels of `quality.measured` (away from geometry edges, lookup seams and mask
borders, which `env.tolerance` does not bound: docs/accuracy.md)."""

from __future__ import annotations

import numpy as np

from tsuya.quality.measured import highlight_p999, interior

__all__ = ["CONVERGED", "aovs", "highlight_p999", "interior"]

CONVERGED = 8  # SSAA factor per side of the converged render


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
