"""What a service process holds, built once by `tsuya.server.create_app` and handed to the
routes as typed dependencies (`api.deps`, `web.deps`): the settings, the job table, the
queue, the assets, the GL engine and what runs on it (previews, the key editor), the change
feed and the background loop."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from ..settings import Settings
from .assets import Assets
from .store import Store

if TYPE_CHECKING:
    from ..rendering.engine import Engine
    from ..rendering.live import LiveRenderer
    from .feed import Feed
    from .loop import Loop
    from .previews import Previews


@dataclass
class Services:
    settings: Settings
    store: Store
    queue: Any  # the Huey instance (`queue.make_queue`)
    assets: Assets
    engine: Engine | None = None  # the process's GL context (opened in the app's lifespan)
    live: LiveRenderer | None = None  # its warm previewer, shared by previews and the editor
    previews: Previews | None = None
    editor: Any = None  # the key editor's engine (`web.editor.Editor`: web is above jobs)
    feed: Feed | None = None
    loop: Loop | None = None
    jobs_enabled: bool = True  # POST /v1/jobs is served (the editor offers to submit)

    def wake(self) -> None:
        """Dispatch now (a job was just written)."""
        if self.loop is not None:
            self.loop.wake.set()
