"""The job spec and key file (pydantic): the one place input is checked.

A job is JSON (see jobs/*.json and docs/job.schema.json, written by
`tsuya schema`). Relative paths resolve against the spec's folder. A job read from a file
by the CLI or Python (`load_job`) may name files anywhere (absolute paths, `..`: an
avatar in an asset library); `parse_spec`, which the service uses, keeps them inside the
job's folder unless told otherwise (`sandbox=False`). Every error names the field (a
dotted path such as `highlights[0].footprint`) and the reason.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Annotated, Any, Final, Literal, NoReturn

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StrictBool,
    ValidationError,
    field_validator,
    model_serializer,
    model_validator,
)
from pydantic_core import ErrorDetails
from pydantic_core.core_schema import SerializerFunctionWrapHandler
from typing_extensions import Self

from .constants import (
    KEY_SCALE_RANGE,
    REGION_ANGLE,
    REGION_TOLERANCE,
    TOLERANCE,
    TOLERANCE_CAP,
)
from .errors import SpecError
from .io.jsondoc import loads
from .method.angles import relative
from .method.humanoid import PARENT
from .method.keys import MODES, HighlightPath, KeyConflict, ShapeKeys

SPEC_VERSION: Final = 1
KEYS_VERSION: Final = 1
NAME_MAX = 100  # characters of a job, output or layer name (file names are built from them)

Finite = Annotated[float, Field(allow_inf_nan=False)]
Unit = Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]
Color3 = tuple[Finite, Finite, Finite]
Color4 = tuple[Finite, Finite, Finite, Finite]
KeyScale = Annotated[
    float, Field(ge=KEY_SCALE_RANGE[0], le=KEY_SCALE_RANGE[1], allow_inf_nan=False)
]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Additions(Strict):
    """A model with fields added after its format's version 1: left at their defaults they
    are left out of dumps, so version-1 files, manifests and goldens round-trip unchanged."""

    _added: tuple[str, ...] = ()

    @model_serializer(mode="wrap")
    def _without_unused_additions(self, handler: SerializerFunctionWrapHandler) -> Any:
        d = handler(self)
        for name in self._added:
            default = type(self).model_fields[name].get_default(call_default_factory=True)
            if name in d and getattr(self, name) == default:
                del d[name]
        return d


# ---------------------------------------------------------------- key file


class Angles(Strict):
    """A direction as the paper's angles: start at +Z, rotate about X (rx), then Y (ry).
    rx > 0 tilts toward -Y. Degrees."""

    rx: Finite = 0.0
    ry: Finite = 0.0


Point = tuple[Finite, Finite, Finite]
BoneName = Annotated[str, Field(min_length=1, max_length=200, description="a humanoid bone")]
PieceId = Annotated[int, Field(ge=0)]


class SurfacePoint(Strict):
    """A point on the mesh: `point` in mesh coordinates (after the file's turn), taken to
    the closest point of the surface meant: the piece `piece` (an id from `tsuya
    inspect`), the piece nearest the humanoid bone `bone` (its rest position: `leftEye`
    names the eyeball it sits in), or, with neither, the whole mesh."""

    point: Point
    piece: PieceId | None = None
    bone: BoneName | None = None

    @model_validator(mode="after")
    def _one_surface(self) -> Self:
        if self.piece is not None and self.bone is not None:
            raise ValueError("give piece or bone (the surface the point is on), not both")
        return self


class Pin(SurfacePoint):
    """A pinned highlight: its centre solved onto this surface point at every frame (the
    layer's own lookup there: proxy, gamma, lookup, space; tsuya.aim), so it stays on one
    spot of the mesh as the camera and light move. The layer's keys then give an
    `offset` from the pinned position (or only a shape). Where the point is hidden at a
    frame (behind another drawn surface, or on the back face of a single-sided
    material) the layer fades out there: its opacity is 0 at that frame; it also fades
    as the surface there turns edge-on to the camera (constants.PIN_FADE)."""


class Aim(Strict):
    """Where a key puts the highlight's centre instead of (u, v): `pixel` [x, y] of the
    key's view at the job's resolution (x right, y down from the top-left corner, pixel
    centres at i + 0.5; the surface point is the first one the pixel's ray meets on the
    layer's mask, through blended surfaces off it), or `point` (a `SurfacePoint`: with
    `piece` or `bone`). The (u, v) is solved when the scene is built (tsuya.aim); `tsuya
    keys` and the manifest show it. The point must be on the layer's mask and seen at
    the key's view."""

    pixel: tuple[Finite, Finite] | None = None
    point: Point | None = None
    piece: PieceId | None = None
    bone: BoneName | None = None

    @model_validator(mode="after")
    def _pixel_or_point(self) -> Self:
        if (self.pixel is None) == (self.point is None):
            raise ValueError("give pixel [x, y] or point [x, y, z] (one of them)")
        if self.pixel is not None and (self.piece is not None or self.bone is not None):
            raise ValueError("piece and bone say which surface a point is on: not with pixel")
        if self.piece is not None and self.bone is not None:
            raise ValueError("give piece or bone (the surface the point is on), not both")
        return self


class Key(Additions):
    """One key as the user recorded it: what they saw and where they put the highlight:
    (u, v), or `aim` (a pixel or point it solves to), or, in a pinned layer, an `offset`
    from the pin (or no position: a shape alone)."""

    _added = ("u", "v", "aim", "offset", "scale", "rotation", "opacity")

    view: Angles
    light: Angles
    u: Finite | None = Field(
        None, description="highlight centre, lat-long x (may pass 1 to cross the edge)"
    )
    v: Finite | None = Field(None, description="highlight centre, lat-long y (0 top)")
    aim: Aim | None = Field(
        None, description="instead of u, v: the pixel or surface point the centre goes to"
    )
    offset: tuple[Finite, Finite] | None = Field(
        None,
        description="a pinned layer's keys: (du, dv) in lat-long units added to the pin's "
        "solved (u, v), interpolated as u and v are (du over dry, dv over drx); default "
        "[0, 0]",
    )
    # Footprint shape: each is optional; a channel is interpolated over the keys that set
    # it (none: the default). See KeyFile.shape_by for the angle they follow.
    scale: tuple[KeyScale, KeyScale] | None = Field(
        None, description="footprint [w, h] factors (clamped to KEY_SCALE_RANGE); default [1, 1]"
    )
    rotation: Finite | None = Field(
        None,
        description="footprint rotation, degrees, counter-clockwise as the lat-long image "
        "is displayed (periodic, like u); default 0",
    )
    opacity: Unit | None = Field(None, description="highlight opacity in [0, 1]; default 1")

    @model_validator(mode="after")
    def _one_position(self) -> Self:
        if (self.u is None) != (self.v is None):
            raise ValueError("give u and v together")
        if self.aim is not None and self.u is not None:
            raise ValueError("give u, v or aim, not both")
        if self.offset is not None and (self.u is not None or self.aim is not None):
            raise ValueError("offset is a pinned layer's position: not with u, v or aim")
        return self


class KeyFile(Additions):
    """A key file: keys plus how to interpolate them. Versioned JSON."""

    _added = ("shape_by",)

    version: Literal[1] = KEYS_VERSION
    interpolation: Literal["step", "linear", "smooth"] = "smooth"
    v_range: tuple[Unit, Unit] = (0.0, 1.0)
    shape_by: Literal["dry", "drx"] = Field(
        "dry",
        description="the relative rotation that the keys' scale, rotation and opacity "
        "follow: dry (as u does; a turntable or a light going round) or drx (as v does)",
    )
    keys: list[Key] = Field(default_factory=list, max_length=100_000)

    @field_validator("v_range")
    @classmethod
    def _ordered(cls, v: tuple[float, float]) -> tuple[float, float]:
        if v[0] > v[1]:
            raise ValueError(f"v_range must be [low, high], got {list(v)}")
        return v

    def _shape(
        self,
    ) -> tuple[list[tuple[float, float]], list[str], dict[str, ShapeKeys | None]]:
        """The keys' relative rotations (drx, dry), their labels and the shape channels
        (scale, rotation, opacity: None or (angles, values, labels) over the keys that
        set them, the angles being the `shape_by` rotation)."""
        rel = [relative((k.view.rx, k.view.ry), (k.light.rx, k.light.ry)) for k in self.keys]
        labels = [f"keys[{i}]" for i in range(len(self.keys))]
        by = 1 if self.shape_by == "dry" else 0

        def channel(name: str) -> ShapeKeys | None:
            ks = [i for i, k in enumerate(self.keys) if getattr(k, name) is not None]
            if not ks:
                return None
            vals = [getattr(self.keys[i], name) for i in ks]
            return [rel[i][by] for i in ks], vals, [labels[i] for i in ks]

        return rel, labels, {c: channel(c) for c in ("scale", "rotation", "opacity")}

    def path(
        self,
        fixed: tuple[float, float],
        solved: dict[int, tuple[float, float]] | None = None,
        pinned: bool = False,
    ) -> HighlightPath:
        """The interpolated highlight path; raises ValueError on conflicting keys, and
        SpecError (field `keys[k]`) for a key without a position.

        solved: key index -> (u, v) of its `aim` (tsuya.aim solves them; in a pinned
        layer, the offset it makes from the pin). pinned: the path of a pinned layer's
        offsets (each key's `offset`, its solved aim, or [0, 0]), not clamped to
        v_range, with the pin's fade (`HighlightPath.fades`)."""
        solved = solved or {}
        rel, labels, shape = self._shape()

        def position(i: int, k: Key) -> tuple[float, float]:
            if i in solved:
                return solved[i]
            if pinned:
                return k.offset if k.offset is not None else (0.0, 0.0)
            if k.u is None or k.v is None:  # both or neither (Key._one_position)
                why = "its aim is solved against the mesh (tsuya.aim)" if k.aim else NO_POSITION
                raise SpecError(labels[i], why)
            return (k.u, k.v)

        pos = [position(i, k) for i, k in enumerate(self.keys)]
        return HighlightPath(
            dry=[r[1] for r in rel],
            u=[p[0] for p in pos],
            drx=[r[0] for r in rel],
            v=[p[1] for p in pos],
            mode=self.interpolation,
            v_range=PIN_V_RANGE if pinned else self.v_range,
            fixed=(0.0, 0.0) if pinned else fixed,
            labels=labels,
            shape_by=self.shape_by,
            fades=pinned,
            scale=shape["scale"],
            rotation=shape["rotation"],
            opacity=shape["opacity"],
        )

    def shape_path(self, pinned: bool = False) -> HighlightPath:
        """The keys' footprint shape alone (scale, rotation, opacity, and a pin's fade; no
        positions): what a layer's GPU build depends on (`turns`, `min_scale`), known
        before aimed keys are solved."""
        _, _, shape = self._shape()
        return HighlightPath(
            [],
            [],
            [],
            [],
            self.interpolation,
            shape_by=self.shape_by,
            fades=pinned,
            scale=shape["scale"],
            rotation=shape["rotation"],
            opacity=shape["opacity"],
        )


# A pinned layer's offsets dv are not clamped (the pin sets v): only kept within a turn.
PIN_V_RANGE = (-1.0, 1.0)
NO_POSITION = "give u and v, or aim (only a pinned layer's keys may leave both out)"

assert set(MODES) == {"step", "linear", "smooth"}


# ---------------------------------------------------------------- job spec


class MeshSpec(Strict):
    path: str = Field(description="mesh file: OBJ, PLY, STL, OFF, glTF, GLB, VRM")
    normals: Literal["auto", "recompute"] = "auto"
    turn: Literal["auto"] | Finite = Field(
        "auto",
        description="degrees about +Y that turn the mesh's face toward +Z (where the camera "
        "at ry = 0 stands); auto: 180 for VRM 0.x, which faces -Z, else 0",
    )


FaceRange = tuple[Annotated[int, Field(ge=0)], Annotated[int, Field(ge=0)]]


class PieceRegion(Additions):
    """Part of one connected piece, where a piece holds several things (a hair cap and its
    bangs): the piece cut into regions `by` crease (neighbouring faces join where their
    normals differ by at most `angle` degrees), uv (UV islands: neighbours join where
    they share their edge's texture coordinates) or color (the material's colour:
    neighbours join where their base colours, factor times texture at the face, differ
    by at most `tolerance` in every linear channel, as an image editor's magic wand).
    The region is chosen by its number (`region`, one or a list, as `tsuya inspect
    --split` lists and draws them) or by a point on it (`seed`: the region holding the
    piece's face nearest that point, mesh coordinates after the turn: a region grown from
    a click). See io/pieces.py."""

    _added = ("angle", "tolerance", "region", "seed")

    piece: Annotated[int, Field(ge=0)]
    by: Literal["crease", "uv", "color"] = "crease"
    angle: Annotated[float, Field(gt=0.0, le=180.0, allow_inf_nan=False)] = Field(
        REGION_ANGLE, description="by crease: the largest angle between neighbours' normals"
    )
    tolerance: Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)] = Field(
        REGION_TOLERANCE, description="by color: the largest difference in a linear channel"
    )
    region: Annotated[int, Field(ge=0)] | list[Annotated[int, Field(ge=0)]] | None = None
    seed: Point | None = None

    @model_validator(mode="after")
    def _one_choice(self) -> Self:
        if (self.region is None) == (self.seed is None):
            raise ValueError("give region (its number) or seed (a point on it), one of them")
        if "angle" in self.model_fields_set and self.by != "crease":
            raise ValueError(f"angle is for by 'crease', not {self.by!r}")
        if "tolerance" in self.model_fields_set and self.by != "color":
            raise ValueError(f"tolerance is for by 'color', not {self.by!r}")
        return self


class FaceSelect(Additions):
    """Faces by material name, part name (mesh/primitive, as `tsuya inspect` lists them),
    piece id (connected pieces, from `tsuya inspect`), region of a piece (`regions`) and
    face index range [a, b): the union of all that is given."""

    _added = ("regions",)

    materials: list[str] = Field(default_factory=list)
    parts: list[str] = Field(default_factory=list)
    groups: list[str] = Field(default_factory=list, description="the old name of parts")
    pieces: list[Annotated[int, Field(ge=0)]] = Field(default_factory=list)
    regions: list[PieceRegion] = Field(default_factory=list, max_length=1000)
    ranges: list[FaceRange] = Field(default_factory=list)

    def selects_faces(self) -> bool:
        return bool(
            self.materials or self.parts or self.groups or self.pieces or self.regions
            or self.ranges
        )  # fmt: skip


class Mask(FaceSelect):
    """Which part of the mesh carries the highlight: the union of the faces selected by
    materials, parts, pieces, regions and ranges, less the faces `exclude` selects, times
    a mask texture (sampled with the mesh's own UVs; its luminance or a channel gates the
    highlight) where one is given. A texture alone masks the whole mesh; `exclude` alone
    removes its faces from the whole mesh."""

    texture: str | None = None
    channel: Literal["luminance", "alpha", "r", "g", "b"] = "luminance"
    exclude: FaceSelect | None = None

    @model_validator(mode="after")
    def _selects_something(self) -> Self:
        if not (self.selects_faces() or self.texture or self.exclude):
            raise ValueError(
                "the mask selects nothing: give materials, parts, pieces, regions, "
                "ranges, texture or exclude"
            )
        return self


# the names the mask kinds had before they were one model
FaceMask = TextureMask = Mask


class Background(Strict):
    """The environment behind the highlight: a lat-long image or a constant colour."""

    image: str | None = None
    color: Color4 = (0.0, 0.0, 0.0, 0.0)
    intensity: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = 1.0


Positive = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]


class SphereProxy(Strict):
    """The paper's pseudo normals N* = normalize(p - O). center `auto`: the bounding-box
    centre of the masked faces, or, for a nearly flat region (an iris, a decal), an
    eyeball behind it (tsuya.method.proxies)."""

    kind: Literal["sphere"]
    center: Literal["auto"] | Point | BoneName = "auto"


class EllipsoidProxy(Strict):
    """N* is the ellipsoid's normal (the gradient of its quadric). Parts left `auto` are
    fitted by PCA of the masked faces (axes by decreasing extent; radii the half extents)."""

    kind: Literal["ellipsoid"]
    center: Literal["auto"] | Point | BoneName = "auto"
    radii: tuple[Positive, Positive, Positive] | Literal["auto"] = "auto"
    axes: Literal["auto"] | tuple[Point, Point, Point] = Field(
        "auto", description="three perpendicular directions, radius i along axis i"
    )


class CapsuleProxy(Strict):
    """N* = p minus its closest point on the segment (ponytails, twin tails, strands).
    segment `auto`: along the masked faces' longest PCA axis (behind a flat hair card)."""

    kind: Literal["capsule"]
    segment: Literal["auto"] | tuple[Point | BoneName, Point | BoneName] = "auto"
    radius: Positive | Literal["auto"] = Field(
        "auto", description="with segment auto: where the caps begin (flat: the curvature)"
    )


ProxySpec = Annotated[SphereProxy | EllipsoidProxy | CapsuleProxy, Field(discriminator="kind")]


class HighlightLayer(Additions):
    """One painted highlight: its texture, footprint, keys, pseudo-normal proxy and mask."""

    _added = ("proxy", "pin")

    name: str = Field(default="highlight", pattern=r"^[A-Za-z_][A-Za-z0-9_]*$", max_length=NAME_MAX)
    texture: str = Field(description="highlight shape, RGBA image (PNG/EXR/...)")
    footprint: tuple[
        Annotated[float, Field(gt=0.0, le=1.0, allow_inf_nan=False)],
        Annotated[float, Field(gt=0.0, le=1.0, allow_inf_nan=False)],
    ] = (0.15, 0.1)
    position: tuple[Finite, Finite] = Field(
        (0.5, 0.5), description="(u, v) used when there are no keys"
    )
    keys: str | KeyFile | None = Field(None, description="key file path, or the key file inline")
    center: Literal["auto"] | Point | BoneName = Field(
        "auto",
        description="pseudo-normal centre O: a point in mesh coordinates (after the mesh's "
        "turn), a humanoid bone name (its rest position, e.g. 'head'), or auto = bbox "
        "centre of the masked faces (an eyeball behind a flat region); short for "
        'proxy {"kind": "sphere", "center": ...}',
    )
    proxy: ProxySpec | None = Field(None, description="pseudo-normal proxy shape")
    gamma: Unit = 1.0
    intensity: Annotated[float, Field(ge=0.0, le=1e4, allow_inf_nan=False)] = 1.0
    lookup: Literal["reflect", "normal"] = "reflect"
    space: Literal["view", "world"] = "view"
    mask: Mask | None = None
    background: Background = Background()
    pin: Pin | None = Field(
        None,
        description="pin the highlight's centre to a point of the mesh at every frame "
        "(its keys then give an offset from it, or only a shape); it fades out (opacity "
        "0) at frames where the point is hidden",
    )

    @model_validator(mode="after")
    def _one_centre(self) -> Self:
        if self.proxy is not None and self.center != "auto":
            raise ValueError("give the centre in proxy (center is short for a sphere proxy)")
        return self

    def proxy_spec(self) -> tuple[dict[str, Any], str]:
        """The proxy as a mapping for method.proxies.fit_proxy, and the field its parts
        are named under ("proxy", or "" when `center` stands for a sphere)."""
        if self.proxy is None:
            return {"kind": "sphere", "center": self.center}, ""
        return self.proxy.model_dump(), "proxy"


# ---------------------------------------------------------------- the avatar's pose


class BoneTurn(Strict):
    """A humanoid bone's rotation in the normalised rig (tsuya.method.humanoid): the
    avatar in its T-pose facing +Z, +Y up, +X its left; relative to the bone's humanoid
    parent (it turns with it). Degrees about the fixed X, then Y, then Z axes, or a
    quaternion [x, y, z, w] as glTF and VRM Animation store them."""

    x: Finite = 0.0
    y: Finite = 0.0
    z: Finite = 0.0
    quaternion: tuple[Finite, Finite, Finite, Finite] | None = None

    @model_validator(mode="after")
    def _one_form(self) -> Self:
        if self.quaternion is not None:
            if (self.x, self.y, self.z) != (0.0, 0.0, 0.0):
                raise ValueError("give degrees (x, y, z) or a quaternion, not both")
            if sum(c * c for c in self.quaternion) < 1e-12:  # no rotation to normalise
                raise ValueError("the quaternion is zero: it has no rotation")
        return self


POSE_PRESETS = ("rest", "a", "relaxed")


class PoseSpec(Strict):
    """The avatar's pose: a preset or a VRM Animation (.vrma) at a time, with per-bone
    rotations on top (a bone given here replaces what the preset or animation gives it).
    Needs a file with a skin or humanoid bones; `rest` with no bones leaves it as stored."""

    preset: Literal["rest", "a", "relaxed"] = Field(
        "rest",
        description="rest: as stored (the T-pose); a: upper arms 60 degrees down; relaxed: "
        "upper arms 72 degrees down, elbows 15 degrees forward, hands twisted 10 degrees",
    )
    vrma: str | None = Field(None, description="a VRM Animation file (.vrma), posed at `time`")
    time: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = Field(
        0.0, description="seconds into the .vrma's first animation"
    )
    bones: dict[str, BoneTurn] = Field(
        default_factory=dict,
        max_length=64,
        description="VRM 1.0 humanoid bone name -> rotation in the normalised rig",
    )

    @field_validator("bones")
    @classmethod
    def _known_bones(cls, bones: dict[str, BoneTurn]) -> dict[str, BoneTurn]:
        for b in bones:
            if b not in PARENT:
                raise ValueError(
                    f"{b!r} is not a VRM 1.0 humanoid bone (e.g. hips, spine, chest, neck, "
                    "head, leftUpperArm, leftLowerArm, leftHand, leftUpperLeg)"
                )
        return bones

    @model_validator(mode="after")
    def _preset_or_vrma(self) -> Self:
        if self.vrma is not None and self.preset != "rest":
            raise ValueError("give a preset or a vrma, not both")
        if self.vrma is None and self.time != 0.0:
            raise ValueError("time is for a vrma: give the vrma")
        return self

    def is_rest(self) -> bool:
        return self.preset == "rest" and self.vrma is None and not self.bones


class LookAtSpec(Strict):
    """Where the eyes look: a point in mesh coordinates (after the mesh's turn), or yaw and
    pitch in degrees in the head's frame (yaw > 0 toward the avatar's left, pitch > 0
    down), through the file's own lookAt (eye bones or expressions, and its range maps)."""

    target: Point | None = None
    yaw: Finite | None = None
    pitch: Finite | None = None

    @model_validator(mode="after")
    def _target_or_angles(self) -> Self:
        angles = self.yaw is not None or self.pitch is not None
        if (self.target is not None) == angles:
            raise ValueError("give a target point or yaw and pitch")
        return self


ExpressionName = Annotated[str, Field(min_length=1, max_length=200)]


class CelSpec(Strict):
    threshold: Annotated[float, Field(ge=-1.0, le=1.0, allow_inf_nan=False)] = 0.0
    softness: Annotated[float, Field(ge=0.0, le=2.0, allow_inf_nan=False)] = 0.02
    lit: Color3 = (1.0, 1.0, 1.0)
    shade: Color3 = (0.55, 0.55, 0.7)
    base: Literal["auto", "color", "vertex", "texture"] = Field(
        "auto",
        description="base colour source; auto = each material's colour and texture (and "
        "the vertex colours, as glTF multiplies them), texture / vertex = only those, "
        "color = `color`",
    )
    color: Color3 = (1.0, 1.0, 1.0)
    source: Literal["auto", "material", "job"] = Field(
        "auto",
        description="where the cel parameters come from: material = each MToon "
        "material's lit and shade colours and its shading shift and toony (materials "
        "without MToon use this job's), job = this job's threshold, softness, lit and "
        "shade for every material; auto = material for a mesh with MToon materials (VRM)",
    )


class OutlineSpec(Strict):
    """An inverted-hull outline on every opaque and alpha-cut material (in place of the
    file's MToon outlines): the hull is the mesh pushed out along its normals."""

    width: Annotated[float, Field(gt=0.0, le=1.0, allow_inf_nan=False)] = Field(
        description="screen: a fraction of half the view height (MToon 1.0's "
        "screenCoordinates); world: mesh units"
    )
    mode: Literal["screen", "world"] = "screen"
    color: Color3 = (0.0, 0.0, 0.0)
    lighting_mix: Unit = Field(
        0.0, description="0: the flat colour; 1: the colour times the material's cel diffuse"
    )


class CameraSpec(Strict):
    """Angles, distance and target. `frame` says what the automatic target and distance
    frame: from the humanoid bones where the mesh has them, else from its bounds."""

    frame: Literal["auto", "full", "bust", "head"] = Field(
        "auto",
        description="full = the whole mesh; bust = head and shoulders; head = the head; "
        "auto = bust for a humanoid (VRM), full otherwise",
    )
    rx: Finite = 0.0
    ry: Finite = 0.0
    vector: tuple[Finite, Finite, Finite] | None = Field(
        None, description="view vector V (target toward camera) instead of rx, ry"
    )
    distance: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] | Literal["auto"] = "auto"
    target: Literal["auto"] | tuple[Finite, Finite, Finite] = "auto"
    projection: Literal["perspective", "orthographic"] = "perspective"
    fov: Annotated[float, Field(gt=0.5, lt=170.0)] = 30.0
    ortho_height: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] | Literal["auto"] = "auto"
    fit_margin: Annotated[float, Field(ge=1.0, le=10.0)] = 1.1


class LightSpec(Strict):
    rx: Finite = -30.0
    ry: Finite = 30.0
    vector: tuple[Finite, Finite, Finite] | None = Field(
        None, description="light vector L (toward the light) instead of rx, ry"
    )


class Still(Strict):
    kind: Literal["still"] = "still"


class Turntable(Strict):
    """The camera orbits the target about +Y: ry from start over `degrees` in `frames`."""

    kind: Literal["turntable"]
    frames: Annotated[int, Field(ge=1, le=100_000)] = 36
    start: Finite = 0.0
    degrees: Finite = 360.0
    endpoint: bool = Field(False, description="include the end angle (False for a loop)")


class LightSweep(Strict):
    """The camera fixed, the light swept: rx or ry from start over `degrees`."""

    kind: Literal["light_sweep"]
    frames: Annotated[int, Field(ge=1, le=100_000)] = 36
    axis: Literal["rx", "ry"] = "ry"
    start: Finite = -180.0
    degrees: Finite = 360.0
    endpoint: bool = False


class FrameEntry(Strict):
    """One frame of a `frames` sequence: its view and light (angles, or vectors)."""

    view: Angles | tuple[Finite, Finite, Finite]
    light: Angles | tuple[Finite, Finite, Finite]


class FrameList(Strict):
    """Explicit per-frame view and light (angles, or vectors as [x, y, z])."""

    kind: Literal["frames"]
    frames: list[FrameEntry] = Field(min_length=1, max_length=100_000)


Sequence = Annotated[Still | Turntable | LightSweep | FrameList, Field(discriminator="kind")]


class EnvSpec(Strict):
    """How the environment reaches the shading: the paper's dynamic cube map, or direct.

    `auto` (the default for `mode`, `face_size` and `aa.mode`) takes the cheapest
    settings whose highlight error, measured on three of the job's frames against the
    renderer converged (the pilot, tsuya.rendering.pilot; cached per scene), is within
    `tolerance`. The tolerance bounds the highlight layers only; geometry edges and cel
    terminators get `aa: auto`'s pixel filter (docs/accuracy.md). The choice, what is
    bounded, the measured bound, whether it is met, each setting tried and the edges'
    filter are written to the manifest (`env.auto`). Previews draw a draft instead.
    Fixed fields are kept as given."""

    mode: Literal["auto", "cube", "direct"] = Field(
        "auto", description="cube (the paper's dynamic cube map), direct, or auto"
    )
    face_size: Annotated[int, Field(ge=8, le=4096)] | Literal["auto"] = Field(
        "auto", description="cube face size in texels, or auto (from tolerance and the error model)"
    )
    tolerance: Annotated[float, Field(gt=0.0, le=1.0, allow_inf_nan=False)] = Field(
        TOLERANCE,
        description="automatic settings: the largest 99.9th-percentile error of the "
        "highlight layers (the highlight AOV against the float64 reference, over the "
        "interior pixels a highlight touches in the frames: what env mode, face size, mips "
        "and supersampling do to it; measured by the pilot against the renderer converged; "
        "geometry edges and cel terminators are not in it, they get aa auto's pixel filter) "
        f"(linear RGBA units; the default is {TOLERANCE * 255:.0f}/255; a tolerance looser "
        f"than {TOLERANCE_CAP * 255:.0f}/255 is taken as {TOLERANCE_CAP * 255:.0f}/255)",
    )
    mipmaps: StrictBool | Literal["auto"] = Field(
        "auto",
        description="build and sample the cube's mipmaps; auto: only when the face is "
        "larger than the shading resolution (short side), where the lookup "
        "minifies it",
    )


class AASpec(Strict):
    """Anti-aliasing. msaa: `samples` per pixel (default 4); ssaa: `samples` is the factor
    per side (default 2, so 2x2), the frame shaded at that multiple and box-filtered;
    auto (the default): the pixel filter for geometry edges and cel terminators, SSAA 2
    (2x2 samples, box-filtered), or SSAA 4 where the highlights measure it is needed
    (see `env`; docs/accuracy.md); a preview's draft, none."""

    mode: Literal["auto", "none", "msaa", "ssaa"] = "auto"
    samples: Annotated[int, Field(ge=1, le=16)] | None = None

    @model_validator(mode="after")
    def _samples_fit_mode(self) -> Self:
        if self.mode == "auto" and self.samples is not None:
            raise ValueError("samples are chosen with mode auto: leave samples out")
        if self.mode == "msaa" and self.samples not in (None, 2, 4, 8):
            raise ValueError(f"msaa samples must be 2, 4 or 8, not {self.samples}")
        if self.mode == "ssaa" and self.samples is not None and self.samples > 4:
            raise ValueError(f"ssaa samples is the factor per side: at most 4, not {self.samples}")
        return self


AOVS = ("diffuse", "highlight", "N", "Nb", "Z")
LAYER_AOVS = ("u", "v", "mask")  # per layer, named <layer>.u etc. (see gl.shade)


class ExrOut(Strict):
    aovs: list[str] = Field(
        default_factory=list,
        description="extra EXR passes: diffuse, highlight, N, Nb, Z, and per layer "
        "`<layer>.u`, `<layer>.v` (the lat-long lookup of R) and `<layer>.mask` (float)",
    )
    compression: Literal["zip", "piz", "none"] = "zip"

    @field_validator("aovs")
    @classmethod
    def _known(cls, aovs: list[str]) -> list[str]:
        for a in aovs:
            if a not in AOVS and not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*\.(u|v|mask)", a):
                raise ValueError(
                    f"unknown AOV {a!r}: use {', '.join(AOVS)} or <layer>.u, <layer>.v, <layer>.mask"
                )
        return aovs


class PngOut(Strict):
    bits: Literal[8, 16] = 8


class Outputs(Strict):
    dir: str = "out"
    name: str = Field("frame", pattern=r"^[A-Za-z0-9_.-]+$", max_length=NAME_MAX)
    exr: ExrOut | None = ExrOut()
    png: PngOut | None = PngOut()
    first_frame: Annotated[int, Field(ge=0)] = 1


class JobSpec(Additions):
    """A render job: mesh, highlight layers, camera, light, sequence, outputs, and an
    avatar's pose, expressions and gaze."""

    _added = ("pose", "expressions", "look_at")

    version: Literal[1] = SPEC_VERSION
    name: str = Field("job", pattern=r"^[A-Za-z0-9_.-]+$", max_length=NAME_MAX)
    mesh: MeshSpec
    resolution: tuple[
        Annotated[int, Field(ge=1, le=8192)], Annotated[int, Field(ge=1, le=8192)]
    ] = (512, 512)
    camera: CameraSpec = CameraSpec()
    light: LightSpec = LightSpec()
    sequence: Sequence = Still()
    cel: CelSpec = CelSpec()
    outline: Literal["file", "none"] | OutlineSpec = Field(
        "file",
        description="file = the outlines the file's MToon materials ask for; none = no "
        "outlines; an outline object = that outline on every material",
    )
    highlights: list[HighlightLayer] = Field(default_factory=list, max_length=4)
    env: EnvSpec = EnvSpec()
    aa: AASpec = AASpec()
    outputs: Outputs = Outputs()
    pose: Literal["rest", "a", "relaxed"] | PoseSpec = Field(
        "rest", description="the avatar's pose: a preset name (short for {preset: ...}) or a pose"
    )
    expressions: dict[ExpressionName, Unit] = Field(
        default_factory=dict,
        max_length=64,
        description="expression name -> weight in [0, 1]: the file's presets (VRM 1.0 or "
        "0.x names: happy or joy, blink, aa or a, ...) and custom expressions",
    )
    look_at: Literal["camera"] | LookAtSpec | None = Field(
        None,
        description="where the eyes look: camera (the first frame's camera), a target "
        "point, or yaw and pitch",
    )

    @model_validator(mode="after")
    def _unique_names(self) -> Self:
        names = [h.name for h in self.highlights]
        # SpecError (not ValueError) so that the field is named: pydantic would report a
        # model-level ValueError with an empty location. It passes through model_validate.
        for i, n in enumerate(names):
            if n in names[:i]:
                raise SpecError(
                    f"highlights[{i}].name",
                    f"{n!r} is used twice (also highlights[{names.index(n)}].name)",
                )
        if self.outputs.exr is None and self.outputs.png is None:
            raise SpecError("outputs", "ask for exr, png or both")
        for i, a in enumerate(self.outputs.exr.aovs if self.outputs.exr else []):
            layer = a.rsplit(".", 1)[0] if "." in a else None
            if layer is not None and layer not in names:
                raise SpecError(
                    f"outputs.exr.aovs[{i}]",
                    f"no highlight layer {layer!r} (layers: {', '.join(names) or 'none'})",
                )
        return self

    def pose_spec(self) -> PoseSpec:
        """`pose` as a PoseSpec (a preset name is short for one)."""
        return PoseSpec(preset=self.pose) if isinstance(self.pose, str) else self.pose

    def is_posed(self) -> bool:
        """The job asks for a pose, expressions or a gaze: the mesh is posed when it loads
        (tsuya.posing); otherwise it is drawn as stored and nothing of posing runs."""
        return not self.pose_spec().is_rest() or bool(self.expressions) or self.look_at is not None

    def frame_count(self) -> int:
        s = self.sequence
        return (
            1 if isinstance(s, Still) else len(s.frames) if isinstance(s, FrameList) else s.frames
        )


# ---------------------------------------------------------------- loading


def _loc(err: ErrorDetails) -> str:
    out, parts = "", list(err["loc"])
    for i, part in enumerate(parts):
        if i > 0 and part in _UNION_TAGS.get(parts[i - 1], ()):
            continue  # the union's discriminator tag is not a field
        if isinstance(part, str) and (
            part[:1].isupper() or "[" in part or "-" in part or part in _TYPE_TAGS
        ):
            continue  # a union member's type name (`str`, `KeyFile`, `tuple[...]`) is not a field
        out += f"[{part}]" if isinstance(part, int) else ("." if out else "") + str(part)
    return out


_UNION_TAGS: dict[str | int, tuple[str, ...]] = {
    "sequence": ("still", "turntable", "light_sweep", "frames"),
    "proxy": ("sphere", "ellipsoid", "capsule"),
}
_TYPE_TAGS = {"str", "int", "float", "bool", "list", "dict", "tuple", "literal", "none"}


def _raise_validation(e: ValidationError, prefix: str = "") -> NoReturn:
    # In a union every member reports; the deepest location is the one the user meant.
    err = max(e.errors(), key=lambda er: len(er["loc"]))
    loc = _loc(err)
    field = f"{prefix}.{loc}" if prefix and loc else (prefix or loc or "job")
    msg = err["msg"].removeprefix("Value error, ")
    more = f" (and {len(e.errors()) - 1} more)" if len(e.errors()) > 1 else ""
    raise SpecError(field, msg + more) from None


def _read_json(path: Path, field: str) -> Any:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SpecError(field, f"file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise SpecError(field, f"cannot read {path}: {e}") from None
    return loads(text, field)


def resolve_path(
    base: Path, rel: str, field: str, must_exist: bool = True, sandbox: bool = True
) -> Path:
    """`rel` against the spec folder `base` (an absolute `rel` stands as it is). With
    `sandbox` the result may not leave `base`."""
    base = base.resolve()
    p = (base / rel).resolve()
    if sandbox and p != base and base not in p.parents:
        raise SpecError(field, f"path {rel!r} escapes the job folder {base}")
    if must_exist and not p.is_file():
        raise SpecError(field, f"file not found: {rel!r} (looked in {base})")
    return p


def load_keys(path: Path, field: str = "keys") -> KeyFile:
    """Read and validate a key file."""
    data = _read_json(path, field)
    try:
        return KeyFile.model_validate(data)
    except ValidationError as e:
        _raise_validation(e, field)


def key_path(
    layer: HighlightLayer,
    keys: KeyFile | None,
    field: str,
    solved: dict[int, tuple[float, float]] | None = None,
) -> HighlightPath:
    """The layer's highlight path from its key file (`solved`: its aimed keys' (u, v), or
    offsets in a pinned layer; see KeyFile.path); conflicts become SpecError."""
    kf = keys if keys is not None else KeyFile()
    try:
        return kf.path(layer.position, solved, pinned=layer.pin is not None)
    except SpecError as e:
        raise SpecError(f"{field}.keys.{e.field}", e.reason) from None
    except KeyConflict as e:
        aimed = [i for i, k in enumerate(kf.keys) if k.aim is not None]
        hint = ""
        if any(f"keys[{i}]" in e.labels for i in aimed):
            hint = (
                " (aimed keys solve u and v at their own views; keys at one relative angle "
                "share one value, so aim one key per angle, or pin the layer to follow a "
                "point through a turn)"
            )
        raise SpecError(f"{field}.keys", str(e) + hint) from None
    except ValueError as e:
        raise SpecError(f"{field}.keys", str(e)) from None


def check_layer_keys(
    layer: HighlightLayer, keys: KeyFile | None, field: str, resolution: tuple[int, int]
) -> None:
    """What a layer's keys may give, by whether it is pinned (Key documents the forms);
    an aimed pixel inside the frame. Errors name the key (`FIELD.keys.keys[k]`)."""
    if keys is None:
        return
    pinned = layer.pin is not None
    if pinned and "v_range" in keys.model_fields_set and keys.v_range != (0.0, 1.0):
        raise SpecError(
            f"{field}.keys.v_range",
            "a pinned layer's v follows its pin: v_range does not apply (leave it out)",
        )
    w, h = resolution
    for k, key in enumerate(keys.keys):
        at = f"{field}.keys.keys[{k}]"
        if pinned and key.u is not None:
            raise SpecError(
                f"{at}.u", "the layer is pinned: its keys give an offset (or aim), not u, v"
            )
        if not pinned and key.offset is not None:
            raise SpecError(f"{at}.offset", "offset is for the keys of a pinned layer (pin)")
        if not pinned and key.u is None and key.aim is None:
            raise SpecError(at, NO_POSITION)
        px = key.aim.pixel if key.aim is not None else None
        if px is not None and not (0.0 <= px[0] <= w and 0.0 <= px[1] <= h):
            raise SpecError(
                f"{at}.aim.pixel",
                f"[{px[0]:g}, {px[1]:g}] is outside the {w}x{h} frame (resolution)",
            )


def needs_mesh(layer: HighlightLayer, keys: KeyFile | None) -> bool:
    """Whether a layer's path is resolved only with the mesh: it is pinned or has aimed
    keys (tsuya.aim, when the scene is built)."""
    return layer.pin is not None or (keys is not None and any(k.aim for k in keys.keys))


class Job:
    """A validated spec with its paths resolved and its key files read.

    paths: each layer's HighlightPath, or None where the layer is pinned or has aimed
    keys: those are resolved against the mesh when the scene is built
    (`scene.Scene.paths`, which every layer has; render from those). shapes: each
    layer's keys' footprint shape alone (KeyFile.shape_path), known without the mesh."""

    def __init__(self, spec: JobSpec, base: Path, sandbox: bool = True):
        self.spec = spec
        self.base = base.resolve()
        self.sandbox = sandbox
        sp = spec

        def resolve(rel: str, field: str, must_exist: bool = True) -> Path:
            return resolve_path(self.base, rel, field, must_exist, sandbox)

        self.mesh_path = resolve(sp.mesh.path, "mesh.path")
        vrma = sp.pose_spec().vrma
        self.vrma_path = resolve(vrma, "pose.vrma") if vrma is not None else None
        self.keys: list[KeyFile | None] = []
        self.paths: list[HighlightPath | None] = []
        self.shapes: list[HighlightPath] = []
        self.textures: list[Path] = []
        for i, h in enumerate(sp.highlights):
            f = f"highlights[{i}]"
            self.textures.append(resolve(h.texture, f"{f}.texture"))
            kf: KeyFile | None
            if isinstance(h.keys, str):
                kf = load_keys(resolve(h.keys, f"{f}.keys"), f"{f}.keys")
            else:
                kf = h.keys
            self.keys.append(kf)
            check_layer_keys(h, kf, f, sp.resolution)
            self.paths.append(None if needs_mesh(h, kf) else key_path(h, kf, f))
            self.shapes.append((kf or KeyFile()).shape_path(pinned=h.pin is not None))
        self.backgrounds = [
            resolve(h.background.image, f"highlights[{i}].background.image")
            if h.background.image
            else None
            for i, h in enumerate(sp.highlights)
        ]
        self.mask_textures = [
            resolve(h.mask.texture, f"highlights[{i}].mask.texture")
            if h.mask is not None and h.mask.texture
            else None
            for i, h in enumerate(sp.highlights)
        ]

    def out_dir(self, override: str | Path | None = None) -> Path:
        """Output folder: the override (CLI --out) or outputs.dir under the spec folder."""
        if override is not None:
            return Path(override).resolve()
        return resolve_path(
            self.base, self.spec.outputs.dir, "outputs.dir", must_exist=False, sandbox=self.sandbox
        )


def parse_spec(data: Any, base: Path, sandbox: bool = True) -> Job:
    """Validate a spec dict (paths relative to `base`). With `sandbox` (the default: the
    service's door) every path must stay inside `base`."""
    if isinstance(data, dict) and "version" in data and data["version"] != SPEC_VERSION:
        raise SpecError(
            "version",
            f"unsupported spec version {data['version']!r} (this Tsuya reads {SPEC_VERSION})",
        )
    try:
        spec = JobSpec.model_validate(data)
    except ValidationError as e:
        _raise_validation(e)
    return Job(spec, base, sandbox)


def load_job(path: str | Path) -> Job:
    """Read, validate and resolve a job file (the CLI's and Python's door: its paths may
    lead anywhere, absolute or relative with `..`)."""
    path = Path(path)
    return parse_spec(_read_json(path, "job"), path.parent, sandbox=False)


def json_schema() -> dict[str, Any]:
    """The JSON Schema of the job spec (written out for users by `tsuya schema`)."""
    return JobSpec.model_json_schema()


def keys_schema() -> dict[str, Any]:
    """The JSON Schema of the key file."""
    return KeyFile.model_json_schema()
