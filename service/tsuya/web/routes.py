"""The key editor's routes: GET /ui (the page) and a small JSON API under /ui/api/.

Conventions are the service's (tsuya.server mounts this router beside the API's): bearer
auth when tokens are configured (`deps.OwnerDep`; a scene is visible only to the token
that made it), domain errors (`SpecError`, `MeshError`, ... from the renderer's own
loaders) mapped by the app's handler to `{"detail": "FIELD: REASON", "field", "reason"}`
with 4xx codes. The routes only read the request and answer: the work is the editor's
(`editor.Editor`, reached as `deps.EditorDep`), its frames drawn on the API process's one
GL engine.

  GET  /ui                                   the editor page (static HTML + JS + CSS)
  GET  /ui/static/{name}                     its script and style sheet
  GET  /ui/api/info                          auth on?, can jobs be submitted?
  POST /ui/api/scenes/demo?which=            a scene of the demo assets (head, avatar_vrm1/0)
  POST /ui/api/scenes                        multipart mesh[, texture][, keys][, background]
  GET  /ui/api/scenes/{id}                   a scene: files, mesh info (parts, materials,
                                             pieces, bones, VRM meta), the layers' starts
  POST /ui/api/scenes/{id}/layers            one more layer: multipart texture, or ?stock=
  GET  /ui/api/scenes/{id}/images/{name}     a layer's texture or background, as PNG
  POST /ui/api/scenes/{id}/render            one frame of the page's state -> PNG
  POST /ui/api/scenes/{id}/pick              the piece under a pixel of that frame
  POST /ui/api/scenes/{id}/aim               the (u, v) that puts a layer's highlight there
  POST /ui/api/scenes/{id}/map               the frame's pieces, faces, mask and (u, v), coarse
  POST /ui/api/scenes/{id}/region            the piece region under a pixel (crease/uv/color)
  POST /ui/api/scenes/{id}/curves            a layer's key curves, aimed keys and pins solved
  POST /ui/api/scenes/{id}/textures          one more texture (a layer's, swapped in place)
  POST /ui/api/curves                        u(dry), v(drx) sampled by the renderer's code
  POST /ui/api/keyfile                       the validated, versioned key file (download)
  POST /ui/api/scenes/{id}/save              the whole scene: job + key files + assets (zip)
  POST /ui/api/scenes/{id}/jobspec           the job spec for POST /v1/jobs (assets stored)
"""

from __future__ import annotations

import json
import re
from enum import Enum
from pathlib import Path
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse, JSONResponse, Response
from pydantic import BaseModel, Field
from starlette.concurrency import run_in_threadpool

from ..constants import REGION_ANGLE, REGION_TOLERANCE
from ..errors import SpecError
from .deps import EditorDep, OwnerDep, ServicesDep

STATIC = Path(__file__).resolve().parent / "static"
STATIC_TYPES = {
    ".js": "text/javascript; charset=utf-8",
    ".css": "text/css; charset=utf-8",
    ".html": "text/html; charset=utf-8",
    ".svg": "image/svg+xml",
    ".png": "image/png",
}


class AnglesIn(BaseModel):
    rx: float = Field(0.0, allow_inf_nan=False, description="degrees; rx > 0 tilts toward -Y")
    ry: float = Field(0.0, allow_inf_nan=False, description="degrees")


Finite = Annotated[float, Field(allow_inf_nan=False)]
Point = tuple[Finite, Finite, Finite]


class ExcludeState(BaseModel):
    """Regions taken out of the mask's pieces (spec.PieceRegion entries)."""

    regions: list[dict[str, Any]] = Field(default_factory=list, max_length=1000)


class MaskState(BaseModel):
    """The faces a layer covers: the union of these, less `exclude` (all empty: the whole
    mesh). regions: spec.PieceRegion entries (a piece's region, as the page's region
    pick gives them), checked by the spec."""

    materials: list[str] = Field(default_factory=list, max_length=1000)
    parts: list[str] = Field(default_factory=list, max_length=1000)
    pieces: list[Annotated[int, Field(ge=0)]] = Field(default_factory=list, max_length=100_000)
    regions: list[dict[str, Any]] = Field(default_factory=list, max_length=1000)
    exclude: ExcludeState | None = None


class LayerState(BaseModel):
    name: str | None = Field(None, description="the scene layer this is (None: by position)")
    texture: str | None = Field(
        None, description="one of the scene's textures (None: the scene layer's own)"
    )
    pin: dict[str, Any] | None = Field(
        None, description="spec.Pin: {point, piece | bone}: the highlight pinned there"
    )
    gamma: float = Field(1.0, allow_inf_nan=False)
    center: Literal["auto"] | Point | Annotated[str, Field(min_length=1, max_length=200)] = "auto"
    proxy: Literal["auto", "sphere", "ellipsoid", "capsule"] = "auto"
    footprint: tuple[float, float] = (0.15, 0.1)
    intensity: float = Field(1.0, allow_inf_nan=False)
    interpolation: str = "smooth"
    v_range: tuple[float, float] = (0.0, 1.0)
    shape_by: Literal["dry", "drx"] = "dry"
    keys: list[dict[str, Any]] = Field(default_factory=list, max_length=10_000)
    position: tuple[float, float] = (0.5, 0.5)
    mask: MaskState | None = None


class Override(BaseModel):
    """A dragged position (and shape) of one layer, not yet keyed. pixel: dragged on the
    model: the position is solved there (tsuya.aim.aim_at; u, v are kept where the
    pixel shows none of the layer's mask). offset: a pinned layer's, from its pin
    (solved from u, v where not given)."""

    layer: int = 0
    u: float = Field(0.5, allow_inf_nan=False)
    v: float = Field(0.5, allow_inf_nan=False)
    offset: tuple[Finite, Finite] | None = None
    pixel: tuple[Finite, Finite] | None = None
    scale: tuple[Finite, Finite] | None = None
    rotation: Finite | None = None
    opacity: Finite | None = None


class CameraIn(BaseModel):
    frame: Literal["auto", "full", "bust", "head"] = "auto"
    distance: Literal["auto"] | Annotated[float, Field(gt=0, allow_inf_nan=False)] = "auto"
    target: Literal["auto"] | Point = "auto"
    fov: float = Field(30.0, gt=0.5, lt=170.0)


class EditorState(BaseModel):
    view: AnglesIn = AnglesIn()
    light: AnglesIn = AnglesIn(rx=-30, ry=30)
    camera: CameraIn = CameraIn()
    turn: Literal["auto"] | Finite = "auto"
    resolution: int = Field(384, ge=16, le=1024)
    aa: Literal["none", "msaa", "ssaa"] = "none"
    env: Literal["cube", "direct"] = "cube"
    layers: list[LayerState] = Field(default_factory=list, max_length=4)
    override: Override | None = None
    overrides: list[Override] = Field(default_factory=list, max_length=4)
    pose: Any = Field("rest", description="the job's `pose` (spec.PoseSpec or a preset name)")
    expressions: dict[str, Finite] = Field(default_factory=dict, max_length=200)
    look_at: Any = Field(
        None, description='the job\'s `look_at`: "camera", {target} or {yaw, pitch}'
    )
    sequence: dict[str, Any] | None = Field(
        None, description='the page\'s sequence (look_at "camera" looks at its first frame)'
    )

    def as_state(self) -> dict:
        d = self.model_dump(mode="json")
        d["env"] = {"mode": self.env, "face_size": "auto"}
        return d


class CurvesRequest(BaseModel):
    layer: LayerState
    samples: int = Field(361, ge=2, le=4001)


class JobSpecRequest(BaseModel):
    state: EditorState
    sequence: dict[str, Any] = Field(default_factory=lambda: {"kind": "still"})
    name: str = Field("editor", pattern=r"^[A-Za-z0-9_.-]{1,64}$")
    exr: bool = False


class PickRequest(BaseModel):
    state: EditorState
    x: float = Field(allow_inf_nan=False, description="pixel column of the frame, from the left")
    y: float = Field(allow_inf_nan=False, description="pixel row of the frame, from the top")


class AimRequest(PickRequest):
    layer: int = Field(0, ge=0, description="the page's layer (index)")


class LayerRequest(BaseModel):
    state: EditorState
    layer: int = Field(0, ge=0, description="the page's layer (index)")
    samples: int = Field(361, ge=2, le=4001)


class RegionRequest(PickRequest):
    by: Literal["crease", "uv", "color"] = "crease"
    angle: float = Field(REGION_ANGLE, gt=0.0, le=180.0)
    tolerance: float = Field(REGION_TOLERANCE, ge=0.0, le=1.0)


router = APIRouter()
api = "/ui/api"
TAGS: list[str | Enum] = ["editor"]  # FastAPI's type


@router.get("/ui", response_class=HTMLResponse, include_in_schema=False)
def page():
    return HTMLResponse(
        (STATIC / "index.html").read_text(encoding="utf-8"), headers={"Cache-Control": "no-cache"}
    )


@router.get("/ui/static/{name}", include_in_schema=False)
def static(name: str):
    p = STATIC / name
    if (
        not re.fullmatch(r"[A-Za-z0-9_.-]+", name)
        or p.suffix not in STATIC_TYPES
        or not p.is_file()
    ):
        return JSONResponse(
            {
                "detail": f"name: no static file {name!r}",
                "field": "name",
                "reason": f"no static file {name!r}",
            },
            status_code=404,
        )
    return Response(
        p.read_bytes(), media_type=STATIC_TYPES[p.suffix], headers={"Cache-Control": "no-cache"}
    )


@router.get(f"{api}/info", tags=TAGS)
def info(ed: EditorDep, services: ServicesDep):
    return ed.info(services.jobs_enabled)


@router.post(f"{api}/scenes/demo", tags=TAGS, status_code=201)
def demo_scene(
    ed: EditorDep,
    owner: OwnerDep,
    which: Literal["head", "avatar_vrm1", "avatar_vrm0"] = "head",
):
    return JSONResponse(ed.create_demo(owner, which), status_code=201)


async def _files(request: Request, fields: str) -> dict:
    """The multipart form's files: field -> (stream, filename); errors name the field."""
    if not request.headers.get("content-type", "").startswith("multipart/form-data"):
        raise SpecError("body", f"send the files as multipart/form-data: {fields}")
    try:
        form = await request.form(max_files=8, max_fields=8)
    except Exception:  # malformed multipart
        raise SpecError("body", "cannot read the multipart form (malformed)") from None
    files = {}
    for key, v in form.multi_items():
        if isinstance(v, str):
            if v:
                raise SpecError(key, "expected a file, got a text field")
            continue
        if key in files:
            raise SpecError(key, "given twice")
        files[key] = (v.file, v.filename)
    return files


@router.post(
    f"{api}/scenes",
    tags=TAGS,
    status_code=201,
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {
                "multipart/form-data": {
                    "schema": {
                        "type": "object",
                        "required": ["mesh", "texture"],
                        "properties": {
                            f: {"type": "string", "format": "binary"}
                            for f in ("mesh", "texture", "keys", "background")
                        },
                    }
                }
            },
        }
    },
)
async def upload_scene(request: Request, ed: EditorDep, owner: OwnerDep):
    files = await _files(request, "mesh[, texture][, keys][, background]")
    sc = await run_in_threadpool(ed.create_upload, owner, files)
    return JSONResponse(sc, status_code=201)


# a multipart body of one texture file (`texture`), for the OpenAPI document
_TEXTURE_FORM = {
    "requestBody": {
        "content": {
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "properties": {"texture": {"type": "string", "format": "binary"}},
                }
            }
        },
    }
}


@router.post(
    f"{api}/scenes/{{sid}}/layers",
    tags=TAGS,
    status_code=201,
    openapi_extra=_TEXTURE_FORM,
)
async def add_layer(
    sid: str,
    request: Request,
    ed: EditorDep,
    owner: OwnerDep,
    stock: Literal["hair_band", "sparkle"] | None = None,
):
    """One more highlight layer: a stock texture (?stock=hair_band|sparkle) or an
    uploaded one (multipart `texture`). Returns the scene."""
    upload = None
    if stock is None:
        files = await _files(request, "texture (or ?stock=hair_band|sparkle)")
        unknown = set(files) - {"texture"}
        if unknown:
            raise SpecError(sorted(unknown)[0], "unknown upload field; use texture")
        if "texture" not in files:
            raise SpecError("texture", "no file given (or name a stock texture: ?stock=)")
        upload = files["texture"]
    sc = await run_in_threadpool(ed.add_layer, sid, owner, stock, upload)
    return JSONResponse(sc, status_code=201)


@router.get(f"{api}/scenes/{{sid}}", tags=TAGS)
def get_scene(sid: str, ed: EditorDep, owner: OwnerDep):
    return ed.scene(sid, owner)


@router.get(
    f"{api}/scenes/{{sid}}/images/{{name}}",
    tags=TAGS,
    response_class=Response,
    responses={200: {"content": {"image/png": {}}}},
)
def scene_image(sid: str, name: str, ed: EditorDep, owner: OwnerDep):
    return Response(
        ed.image_png(ed.scene(sid, owner), name),
        media_type="image/png",
        headers={"Cache-Control": "private, max-age=3600"},
    )


@router.post(
    f"{api}/scenes/{{sid}}/render",
    tags=TAGS,
    response_class=Response,
    responses={200: {"content": {"image/png": {}}}},
)
def render(sid: str, req: EditorState, ed: EditorDep, owner: OwnerDep):
    data, inf = ed.render(ed.scene(sid, owner), req.as_state())
    return Response(
        data,
        media_type="image/png",
        headers={
            "Cache-Control": "no-store",
            "X-Tsuya-Frame": json.dumps(inf, separators=(",", ":")),
            "X-Tsuya-Ms": str(inf["total_ms"]),
        },
    )


@router.post(f"{api}/scenes/{{sid}}/pick", tags=TAGS)
def pick(sid: str, req: PickRequest, ed: EditorDep, owner: OwnerDep):
    """The piece the page's frame shows at pixel (x, y): {piece (-1: none), part,
    material, faces}; the page toggles it in the current layer's mask."""
    return ed.pick(ed.scene(sid, owner), req.state.as_state(), req.x, req.y)


@router.post(f"{api}/scenes/{{sid}}/aim", tags=TAGS)
def aim(sid: str, req: AimRequest, ed: EditorDep, owner: OwnerDep):
    """Where a click on the model puts layer `layer`'s highlight: the (u, v) that puts its
    centre on the surface pixel (x, y) shows (tsuya.aim.aim_at), the surface point (and
    its piece), its pixel, whether it is seen and, in a pinned layer, the offset from the
    pin; 422 naming `x` where the pixel shows none of the layer's mask."""
    return ed.aim(ed.scene(sid, owner), req.state.as_state(), req.layer, req.x, req.y)


@router.post(f"{api}/scenes/{{sid}}/map", tags=TAGS)
def frame_map(sid: str, req: LayerRequest, ed: EditorDep, owner: OwnerDep):
    """The frame's map at coarse cells (web.surface.frame_map): pieces, faces, where
    layer `layer`'s mask shows and its (u, v) there, and the mask's centre as seen."""
    return ed.frame_map(ed.scene(sid, owner), req.state.as_state(), req.layer)


@router.post(f"{api}/scenes/{{sid}}/region", tags=TAGS)
def region(sid: str, req: RegionRequest, ed: EditorDep, owner: OwnerDep):
    """The region of a piece (split by crease, uv island or colour) that pixel (x, y)
    shows: {piece, by, angle | tolerance, region, regions, count, faces}, a mask's
    `regions` entry and its faces."""
    return ed.region(
        ed.scene(sid, owner), req.state.as_state(), req.x, req.y, req.by, req.angle, req.tolerance
    )


@router.post(f"{api}/scenes/{{sid}}/curves", tags=TAGS)
def scene_curves(sid: str, req: LayerRequest, ed: EditorDep, owner: OwnerDep):
    """Layer `layer`'s key curves on the scene: aimed keys solved, a pinned layer's
    offsets; per key its relative angles, its (u, v) or offset and where it puts the
    highlight at its own view (`at`)."""
    return ed.curves(ed.scene(sid, owner), req.state.as_state(), req.layer, req.samples)


@router.post(
    f"{api}/scenes/{{sid}}/textures",
    tags=TAGS,
    status_code=201,
    openapi_extra=_TEXTURE_FORM,
)
async def add_texture(
    sid: str,
    request: Request,
    ed: EditorDep,
    owner: OwnerDep,
    stock: Literal["hair_band", "sparkle"] | None = None,
):
    """One more texture in the scene, for a layer to take in place of its own (the page
    keeps the layer's mask and keys): a stock one (?stock=) or an uploaded one
    (multipart `texture`). Returns {scene, texture: its file name in the scene}."""
    upload = None
    if stock is None:
        files = await _files(request, "texture (or ?stock=hair_band|sparkle)")
        unknown = set(files) - {"texture"}
        if unknown:
            raise SpecError(sorted(unknown)[0], "unknown upload field; use texture")
        if "texture" not in files:
            raise SpecError("texture", "no file given (or name a stock texture: ?stock=)")
        upload = files["texture"]
    sc, name = await run_in_threadpool(ed.add_texture, sid, owner, stock, upload)
    return JSONResponse({"scene": sc, "texture": name}, status_code=201)


@router.post(
    f"{api}/scenes/{{sid}}/save",
    tags=TAGS,
    response_class=Response,
    responses={200: {"content": {"application/zip": {}}}},
)
def save_scene(sid: str, req: JobSpecRequest, ed: EditorDep, owner: OwnerDep):
    """The page's whole scene as a zip: NAME/job.json (every layer's keys inline),
    NAME/keys/LAYER.json, NAME/assets/ (mesh and images); `tsuya render NAME/job.json`."""
    data = ed.package(ed.scene(sid, owner), req.state.as_state(), req.sequence, req.name, req.exr)
    return Response(
        data,
        media_type="application/zip",
        headers={"Content-Disposition": f'attachment; filename="{req.name}.zip"'},
    )


@router.post(f"{api}/curves", tags=TAGS)
def key_curves(req: CurvesRequest, owner: OwnerDep):
    from .jobspec import curves

    return curves(req.layer.model_dump(mode="json"), req.samples)


@router.post(f"{api}/keyfile", tags=TAGS)
async def keyfile(request: Request, ed: EditorDep, owner: OwnerDep, name: str = "keys"):
    """Checks a key file (JSON body) as the renderer reads it and hands it back as a download."""
    text, fname = ed.keyfile(await request.body(), name)
    return Response(
        text,
        media_type="application/json",
        headers={"Content-Disposition": f'attachment; filename="{fname}"'},
    )


@router.post(f"{api}/scenes/{{sid}}/jobspec", tags=TAGS)
def jobspec(sid: str, req: JobSpecRequest, ed: EditorDep, owner: OwnerDep):
    """The page's state as a job spec for POST /v1/jobs: the scene's files are stored as
    service assets (content-addressed) and referenced by `sha256:HEX`, keys inline."""
    return ed.jobspec(ed.scene(sid, owner), req.state.as_state(), req.sequence, req.name, req.exr)
