"""The editor's FastAPI dependencies: the process's services and its editor as typed
aliases, and the caller's owner id by the service's own bearer-token check
(`jobs.owners`; web does not import api)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request

from ..errors import Unavailable
from ..jobs.owners import owner_for
from ..jobs.services import Services
from .editor import Editor


def get_services(request: Request) -> Services:
    return request.app.state.services


ServicesDep = Annotated[Services, Depends(get_services)]


def get_editor(s: ServicesDep) -> Editor:
    if s.editor is None:
        raise Unavailable("editor", "the editor is not running on this server")
    return s.editor


def owner(request: Request, s: ServicesDep) -> str:
    """The caller's owner id (a scene is visible only to the token that made it)."""
    return owner_for(s.settings.tokens, request.headers.get("authorization"))


EditorDep = Annotated[Editor, Depends(get_editor)]
OwnerDep = Annotated[str, Depends(owner)]
