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
    from ..gl_thread import GLThread
    from .feed import Feed
    from .loop import Loop
    from .previews import Previews


@dataclass
class Services:
    settings: Settings
    store: Store
    queue: Any  # the Huey instance (`queue.make_queue`)
    assets: Assets
    engine: GLThread | None = None  # the process's GL context (made in the app's lifespan)
    previews: Previews | None = None
    editor: Any = None  # the key editor's engine (`web.editor.Editor`: web is above jobs)
    feed: Feed | None = None
    loop: Loop | None = None
    jobs_enabled: bool = True  # POST /v1/jobs is served (the editor offers to submit)

    def wake(self) -> None:
        """Dispatch now (a job was just written)."""
        if self.loop is not None:
            self.loop.wake.set()
