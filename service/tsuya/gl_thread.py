"""The API process's one GL context: a thread of its own owns it (a context is current on
one thread), with a warm `runner.Renderer` and a `live.LiveRenderer` made there. Previews
and the key editor both run their frames through `call`, so one API process holds one
context however many features draw."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

from .errors import RenderError, TsuyaError


class GLThread:
    def __init__(self, max_triangles: int, max_scenes: int = 8):
        self.pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="tsuya-gl")
        self.renderer = None
        self.live = None
        self.error: str | None = None
        self._max = (max_triangles, max_scenes)
        self.pool.submit(self._start).result()

    def _start(self):
        from .live import LiveRenderer
        from .runner import Renderer

        try:
            self.renderer = Renderer()
            self.live = LiveRenderer(
                self.renderer, max_scenes=self._max[1], max_triangles=self._max[0]
            )
        except TsuyaError as e:
            self.error = str(e)

    @property
    def ready(self) -> bool:
        return self.live is not None

    def call(self, fn, *args):
        """Run `fn(live, *args)` on the GL thread and return its result."""
        if self.live is None:
            raise RenderError("renderer", f"no GL context: {self.error}")
        return self.pool.submit(lambda: fn(self.live, *args)).result()

    def close(self) -> None:
        def _release():
            if self.live is not None:
                self.live.release()
            if self.renderer is not None:
                self.renderer.release()
            self.live = self.renderer = None

        try:
            self.pool.submit(_release).result(timeout=10)
        finally:
            self.pool.shutdown(wait=False)
