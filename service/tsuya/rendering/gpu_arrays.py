"""A few frames of a scene drawn straight into arrays, no files: what the pilot measures
(rendering.pilot), the bench's oracle sweep and the tests' converged renders read."""

from __future__ import annotations

from collections.abc import Generator, Sequence

import numpy as np

from ..gl.envmap import CubeBuilder, LayerEnv
from ..gl.shade import CubeKey, FrameRenderer
from ..quality.auto import RenderSettings
from ..scene import Scene
from .engine import Engine
from .frame import FrameInputs

Region = tuple[int, int, int, int]  # x, y, w, h in output pixels (y: the array's row)


def frame_arrays(
    scene: Scene,
    engine: Engine,
    settings: RenderSettings,
    frames: Sequence[FrameInputs],
    regions: Sequence[Region | None] | None = None,
    envs: dict[int, LayerEnv] | None = None,
    cubes: dict[CubeKey, CubeBuilder] | None = None,
) -> list[dict[str, np.ndarray]]:
    """The EXR arrays (AOV name -> (H, W, C) float32: the readback's values exactly) of
    `frames` of `scene` drawn under `settings`, each inside its region and cropped to it
    (regions None: whole frames; a frame whose region is None is not drawn: {}), on the
    layers' environments in `envs` where given (uploaded once for several settings,
    FrameRenderer's `envs`), with the cubes in `cubes` (FrameRenderer's `cubes`)."""
    return list(each_frame(scene, engine, settings, frames, regions, envs, cubes))


def each_frame(
    scene: Scene,
    engine: Engine,
    settings: RenderSettings,
    frames: Sequence[FrameInputs],
    regions: Sequence[Region | None] | None = None,
    envs: dict[int, LayerEnv] | None = None,
    cubes: dict[CubeKey, CubeBuilder] | None = None,
) -> Generator[dict[str, np.ndarray], None, None]:
    """frame_arrays one frame at a time, drawn as it is asked for: a caller that has seen
    enough stops drawing (the renderer is released when the iterator is closed)."""
    with engine.current() as ctx:
        assert engine.programs is not None
        fr = FrameRenderer(ctx, engine.programs, scene, settings, envs, cubes=cubes)
        try:
            a = fr.new_arrays()
            for i, f in enumerate(frames):
                reg = None if regions is None else regions[i]
                if regions is not None and reg is None:
                    yield {}
                    continue
                fr.region = reg
                fr.render(f.camera, f.light, f.placements, a)
                rows, cols = _crop(reg)
                yield {k: np.array(v[rows, cols], np.float32) for k, v in a.exr.items()}
        finally:
            fr.release()


def _crop(reg: Region | None) -> tuple[slice, slice]:
    """The rows and columns of a readback array inside `reg` (None: all)."""
    if reg is None:
        return slice(None), slice(None)
    x, y, w, h = reg
    return slice(y, y + h), slice(x, x + w)
