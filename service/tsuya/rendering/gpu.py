"""A resolved scene on the GPU: `upload(scene, engine)` chooses the scene's render
settings (quality.auto: its spec's, and the error model's where it says `auto`, over the
frame step's sample of its frames) and builds the `gl.shade.FrameRenderer` that draws its
frames, on the engine's context. Release it (`.release()`) inside a turn of that engine.
"""

from __future__ import annotations

from ..gl.shade import FrameRenderer
from ..quality.auto import RenderSettings, choose_settings
from ..scene import Scene
from .engine import Engine
from .frame import model_frames


def upload(scene: Scene, engine: Engine, settings: RenderSettings | None = None) -> FrameRenderer:
    """The GPU scene of `scene` (mesh, textures, the shader variant, targets), drawn under
    `settings` (default: `quality.auto.choose_settings`)."""
    if settings is None:
        settings = choose_settings(scene, model_frames(scene.job, scene))
    with engine.current() as ctx:
        assert engine.programs is not None
        return FrameRenderer(ctx, engine.programs, scene, settings)
