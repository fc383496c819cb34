"""The interactive key editor (the paper's section 3.3) served by the service at /ui.

`router` is a FastAPI APIRouter: the page at GET /ui and its JSON API under /ui/api/
(see `routes`); `editor` renders its frames through the batch path's own renderer.
"""

from .routes import router

__all__ = ["router"]
