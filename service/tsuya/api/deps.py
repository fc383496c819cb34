"""FastAPI dependencies, declared once: the process's services as typed aliases (`StoreDep`,
`AssetsDep`, `QueueDep`, `EngineDep`, `PreviewsDep`, ...; FastAPI's full-stack template's
`Annotated[..., Depends(...)]` style), bearer-token auth (routers declare `auth` once,
routes read `Owner`), and the few checks a route declares rather than codes (a JSON body,
an id of the right shape)."""

from __future__ import annotations

import hmac
from typing import Annotated, Any

from fastapi import Depends, Path, Request
from fastapi.security import HTTPBearer

from ..errors import Unauthorized, Unavailable, Unsupported
from ..jobs.assets import Assets
from ..jobs.feed import Feed
from ..jobs.owners import bearer as _bearer
from ..jobs.owners import owner_for
from ..jobs.previews import Previews
from ..jobs.services import Services
from ..jobs.store import Store
from ..rendering.engine import Engine
from ..settings import Settings
from .fairness import TokenLimits
from .metrics import Metrics

bearer = HTTPBearer(auto_error=False, description="required once the service has tokens configured")

JOB_ID = r"^[0-9a-f]{32}$"
SHA = r"^(sha256:)?[0-9a-f]{64}$"


def get_services(request: Request) -> Services:
    services: Services = request.app.state.services  # app.state is untyped
    return services


ServicesDep = Annotated[Services, Depends(get_services)]


def get_settings(s: ServicesDep) -> Settings:
    return s.settings


def get_store(s: ServicesDep) -> Store:
    return s.store


def get_assets(s: ServicesDep) -> Assets:
    return s.assets


def get_queue(s: ServicesDep) -> Any:
    return s.queue


def get_engine(s: ServicesDep) -> Engine | None:
    """The process's GL engine (None until the lifespan made it, or where there is none)."""
    return s.engine


def get_previews(s: ServicesDep) -> Previews:
    if s.previews is None:
        raise Unavailable("renderer", "previews are not running on this server")
    return s.previews


def get_feed(s: ServicesDep) -> Feed:
    if s.feed is None:
        raise Unavailable("events", "the change feed is not running")
    return s.feed


def get_metrics(request: Request) -> Metrics:
    metrics: Metrics = request.app.state.metrics  # app.state is untyped
    return metrics


def get_limits(request: Request) -> TokenLimits:
    limits: TokenLimits = request.app.state.limits  # app.state is untyped
    return limits


SettingsDep = Annotated[Settings, Depends(get_settings)]
StoreDep = Annotated[Store, Depends(get_store)]
AssetsDep = Annotated[Assets, Depends(get_assets)]
QueueDep = Annotated[Any, Depends(get_queue)]
EngineDep = Annotated[Engine | None, Depends(get_engine)]
PreviewsDep = Annotated[Previews, Depends(get_previews)]
FeedDep = Annotated[Feed, Depends(get_feed)]
MetricsDep = Annotated[Metrics, Depends(get_metrics)]
LimitsDep = Annotated[TokenLimits, Depends(get_limits)]


def auth(request: Request, settings: SettingsDep, _doc: object = Depends(bearer)) -> str:
    """Routers declare this once; routes read the result with `Owner`."""
    owner = owner_for(settings.tokens, request.headers.get("authorization"))
    request.state.owner = owner
    return owner


def _owner(request: Request) -> str:
    owner: str = request.state.owner  # set by `auth`
    return owner


Owner = Annotated[str, Depends(_owner)]
JobId = Annotated[str, Path(pattern=JOB_ID, description="a job id (32 hex digits)")]
Sha = Annotated[str, Path(pattern=SHA, description="sha256:HEX or HEX")]


def metrics_auth(request: Request, settings: SettingsDep) -> None:
    """GET /metrics: the metrics token when one is set."""
    want = settings.metrics_token
    if want is None:
        return
    cred = _bearer(request.headers.get("authorization"))
    if cred is None or not hmac.compare_digest(cred.encode(), want.encode()):
        raise Unauthorized("Authorization", "the metrics token is required")


def _ctype(request: Request) -> str:
    return request.headers.get("content-type", "").split(";")[0].strip().lower()


def json_body(request: Request) -> None:
    """A route that takes only JSON: 415 for any other body."""
    ctype = _ctype(request)
    if ctype != "application/json":
        raise Unsupported(
            "Content-Type", f"send the body as application/json, not {ctype or 'no type'}"
        )


def multipart_body(request: Request) -> None:
    """A route that takes only files: 415 for any other body."""
    ctype = _ctype(request)
    if ctype != "multipart/form-data":
        raise Unsupported(
            "Content-Type", f"send the file as multipart/form-data, not {ctype or 'no type'}"
        )
