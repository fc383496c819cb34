"""A resolved scene on the GPU: `upload(scene, engine)` chooses the scene's render
settings (its spec's; where it says `auto`, measured by the pilot, rendering.pilot, or for
a draft, a preview's, the error model's choice, quality.auto) and builds the
`gl.shade.FrameRenderer` that draws its frames, on the engine's context. Release it
(`.release()`) inside a turn of that engine.
"""

from __future__ import annotations

from ..gl.envmap import LayerEnv
from ..gl.shade import FrameRenderer
from ..quality.auto import RenderSettings, choose_settings
from ..scene import Scene
from . import pilot
from .engine import Engine
from .frame import model_frames


def upload(
    scene: Scene, engine: Engine, settings: RenderSettings | None = None, draft: bool = False
) -> FrameRenderer:
    """The GPU scene of `scene` (mesh, textures, the shader variant, targets), drawn under
    `settings` (default: the pilot's, `rendering.pilot.choose`; with `draft`, a preview's:
    `quality.auto.choose_settings(..., draft=True)`)."""
    envs: dict[int, LayerEnv] = {}  # the pilot's uploads, taken over by the renderer
    with engine.current() as ctx:
        try:
            if settings is None and draft:
                settings = choose_settings(scene, model_frames(scene.job, scene), draft=True)
            elif settings is None:
                settings = pilot.choose(scene, engine, envs)
            assert engine.programs is not None
            return FrameRenderer(ctx, engine.programs, scene, settings, envs, own_envs=True)
        except BaseException:
            for env in envs.values():
                env.release()
            raise
