"""POST /v1/preview: one frame of a job spec, rendered at once on the API process's GL
engine (`jobs.previews`: cached per owner, identical previews in flight share one render).
`frame` is a frame number, as the job's files are numbered."""

from __future__ import annotations

import time

from fastapi import APIRouter, Depends, Request
from fastapi.responses import Response

from .deps import MetricsDep, Owner, PreviewsDep, auth, json_body
from .schemas import ERRORS, PreviewRequest

router = APIRouter(prefix="/v1/preview", tags=["preview"], dependencies=[Depends(auth)])


@router.post(
    "",
    response_class=Response,
    dependencies=[Depends(json_body)],
    responses={
        200: {"content": {"image/png": {}, "image/webp": {}}},
        304: {"description": "not modified"},
        **ERRORS,
    },
)
def preview(
    req: PreviewRequest, request: Request, owner: Owner, previews: PreviewsDep, metrics: MetricsDep
) -> Response:
    """The frame as PNG or WebP, with an ETag (send it back as If-None-Match for a 304) and
    `X-Tsuya-Cache`: hit, miss (rendered for this request) or shared (rendered once for
    identical requests in flight together)."""
    t0 = time.perf_counter()
    p = previews.get(owner, req.spec, req.frame, req.format, request.headers.get("if-none-match"))
    metrics.preview(time.perf_counter() - t0, p.cache)
    etag = f'"{p.key}"'
    if p.data is None:
        return Response(status_code=304, headers={"ETag": etag})
    return Response(
        p.data,
        media_type=f"image/{p.format}",
        headers={
            "ETag": etag,
            "Cache-Control": "private, max-age=0, must-revalidate",
            "X-Tsuya-Cache": p.cache,
        },
    )
