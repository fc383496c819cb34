"""Aimed keys and pinned highlights, against a job's resolved scene.

An aimed key (`spec.Aim`) names a pixel of its view or a point of the mesh instead of
(u, v); a pin (`spec.Pin`) names a point at every frame. Here they become surface points
(`Target`: a face and barycentrics), are checked (on the layer's mask, seen from the
view), and are solved into (u, v) by method/aim.py with the layer's own lookup (proxy,
gamma, lookup, space) at the key's camera, or each frame's.

- **Pixel**: the pixel's ray (`Camera.rays`) through the mesh with the frame pass's rules
  (`SurfaceCaster`: alpha-cut texels and back faces of single-sided materials let it
  through); the first surface it meets on the layer's mask, passing blended surfaces off
  the mask (eyelashes over an iris), as the frame pass shows the mask's highlight under
  them. An opaque surface off the mask first is an error.
- **Point**: the closest point of the surface meant (a piece, the piece nearest a bone,
  else the whole mesh), which must be on the mask and, for a key, seen at its view.
- **Seen**: the first drawn surface on the eye's ray to the point, blended surfaces off
  the mask aside, is the point's own (within SEEN_REL of the mesh radius), and the
  point's face is drawn from that side.

Aimed keys' (u, v) enter the key curves as if written (u unwrapped to the previous key's
turn in dry order, so the curve takes the short way). A solved v outside the keys'
`v_range` would be clamped off the point, so it is refused. A pinned layer's path is its
keys' offsets (spec.KeyFile.path, pinned): each frame's placement is the pin's solve at
that frame's camera plus the keyed offset, `u = (u_pin + du) mod 1`, `v = v_pin + dv`
(clamped to [0, 1]), with the keyed shape and its opacity times the pin's fade: 0
where the pin is not seen, and falling to 0 as its surface turns edge-on (PIN_FADE).
An aimed key in a pinned layer gives the offset from the pin to its point at its view.

`aim_at` is the one entry for a single aim (the editor's click or drag, `tsuya keys
aim`); `resolve` solves a job's layers when its scene is built; `pinned` and
`placements_for_frame` are the per-frame step.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .camera import make_camera
from .constants import PIN_FADE, SEEN_REL, VALUE_EPS
from .errors import SpecError
from .method import aim as solver
from .method.angles import relative, wrap
from .method.frame import Camera
from .method.keys import HighlightPath, Placement
from .method.material import Texture, sample
from .method.proxies import bone_position
from .sequence import FrameAngles
from .spec import Aim, Job, Key, SurfacePoint, key_path, needs_mesh


@dataclass(frozen=True)
class Target:
    """A surface point: face index, barycentrics (3,), p (3,) world (the mesh after its
    turn), n (3,) unit model normal, ng (3,) unit face normal, piece id."""

    face: int
    bary: np.ndarray
    p: np.ndarray
    n: np.ndarray
    ng: np.ndarray
    piece: int

    def record(self) -> dict:
        return {
            "point": [round(float(x), 9) for x in self.p],
            "piece": self.piece,
            "face": self.face,
        }


def _target(scene, face: int, bary) -> Target:
    m = scene.mesh
    p, n, ng = solver.surface_point(m.positions, m.normals, m.faces, [face], [bary])
    piece = int(m.pieces.face_piece[face])
    return Target(int(face), np.asarray(bary, np.float64), p[0], n[0], ng[0], piece)


def _where(scene, face: int) -> str:
    pc = scene.mesh.pieces.pieces[int(scene.mesh.pieces.face_piece[face])]
    return f"piece {pc.id} ({pc.part or 'mesh'}, material {pc.material})"


def mask_at(scene, layer: int, face, bary) -> np.ndarray:
    """(k,) float64: layer `layer`'s mask at surface points (faces (k,), barycentrics
    (k, 3)): its face mask times its mask texture there (1 without either)."""
    sl = scene.layers[layer]
    face = np.asarray(face, np.int64).reshape(-1)
    out = np.ones(len(face))
    if sl.face_mask is not None:
        out *= sl.face_mask[face]
    if sl.mask_image is not None:
        m = scene.mesh
        uv = np.einsum("ki,kij->kj", np.asarray(bary, np.float64).reshape(-1, 3),
                       np.asarray(m.uv0, np.float64)[np.asarray(m.faces, np.int64)[face]])  # fmt: skip
        out *= sample(Texture(sl.mask_image, ("repeat", "repeat")), uv)[:, 0]
    return out


# ---------------------------------------------------------------- surface points


def target_at_pixel(scene, layer: int, camera: Camera, x: float, y: float, field: str) -> Target:
    """The surface point of layer `layer`'s mask that pixel (x, y) of `camera` shows
    (see the module docstring); SpecError(field) where it shows none."""
    if not (0.0 <= x <= camera.width and 0.0 <= y <= camera.height):
        raise SpecError(
            field, f"[{x:g}, {y:g}] is outside the {camera.width}x{camera.height} frame"
        )
    o, d = camera.rays(np.array([x]), np.array([y]))
    h = scene.caster_for(camera).hits(o, d)
    on = (mask_at(scene, layer, h.face, h.bary) > 0.0) & ~h.outline
    for j in range(len(h.face)):
        if on[j]:
            return _target(scene, int(h.face[j]), h.bary[j])
        if not h.blended[j]:
            what = "the outline of " if h.outline[j] else ""
            raise SpecError(
                field,
                f"pixel [{x:g}, {y:g}] shows {what}{_where(scene, int(h.face[j]))}, which is "
                "not on the layer's mask",
            )
    what = "only blended surfaces off the layer's mask" if len(h.face) else "no surface"
    raise SpecError(field, f"pixel [{x:g}, {y:g}] shows {what}")


def target_near(scene, layer: int, sp: SurfacePoint, field: str) -> Target:
    """The closest point to `sp.point` of the surface it means (its piece, the piece
    nearest its bone, else the whole mesh), on layer `layer`'s mask; SpecError(field)
    otherwise."""
    mesh = scene.mesh
    q = np.asarray(sp.point, np.float64)
    n_p = len(mesh.pieces.pieces)
    faces = None  # the whole mesh
    if sp.piece is not None:
        if sp.piece >= n_p:
            raise SpecError(
                f"{field}.piece",
                f"no piece {sp.piece}: the mesh has pieces 0..{n_p - 1} (see `tsuya inspect`)",
            )
        faces = np.flatnonzero(mesh.pieces.face_piece == sp.piece)
    elif sp.bone is not None:
        b = bone_position(sp.bone, mesh.bones, f"{field}.bone")
        near, _ = solver.closest_face(mesh.positions, mesh.faces, b)
        faces = np.flatnonzero(mesh.pieces.face_piece == mesh.pieces.face_piece[near])
    face, bary = solver.closest_face(mesh.positions, mesh.faces, q, faces)
    if not mask_at(scene, layer, [face], [bary])[0] > 0.0:
        raise SpecError(
            field,
            f"the surface point nearest [{', '.join(f'{x:g}' for x in q)}] is on "
            f"{_where(scene, face)}, which is not on the layer's mask",
        )
    return _target(scene, face, bary)


def seen(scene, layer: int, camera: Camera, t: Target) -> bool:
    """Whether `camera` sees the surface point `t` (see the module docstring)."""
    p = t.p[None]
    d = solver.eye_directions(camera, p)
    if camera.projection == "perspective":
        o = camera.position[None]
    else:
        o = p - d * float((camera.position - t.p) @ camera.view_vector)
    t_p = float(np.linalg.norm(p - o))
    if camera.projection == "orthographic" and float((t.p - camera.position) @ d[0]) < 0:
        return False  # behind the camera's plane
    h = scene.caster_for(camera).hits(o, d)
    tol = SEEN_REL * float(scene.fit.bound)
    on = (mask_at(scene, layer, h.face, h.bary) > 0.0) & ~h.outline
    for j in range(len(h.face)):
        if h.blended[j] and not on[j]:
            continue  # seen through, as the frame pass shows what is under it
        return bool(abs(float(h.t[j]) - t_p) <= tol and not h.outline[j])
    return False


# ---------------------------------------------------------------- solving


def solve(scene, layer: int, camera: Camera, t: Target) -> tuple[float, float]:
    """(u, v) that puts layer `layer`'s highlight centre on `t` at `camera`."""
    sl = scene.layers[layer]
    h = sl.spec
    u, v = solver.solve(
        camera, t.p, t.n, t.ng, sl.proxy, h.gamma, h.lookup, h.space, float(scene.fit.bound)
    )
    return float(u[0]), float(v[0])


@dataclass(frozen=True)
class Aimed:
    """One solved aim: (u, v) the centre's position; offset: (du, dv) from the layer's
    pin at the same camera (a pinned layer; else None); target: the surface point;
    pixel: its projection (x, y) at the camera; seen: whether the camera sees it."""

    u: float
    v: float
    target: Target
    pixel: tuple[float, float]
    seen: bool
    offset: tuple[float, float] | None = None

    def record(self) -> dict:
        out = {"u": round(self.u, 9), "v": round(self.v, 9), **self.target.record()}
        if self.offset is not None:
            out["offset"] = [round(self.offset[0], 9), round(self.offset[1], 9)]
        out["pixel"] = [round(self.pixel[0], 4), round(self.pixel[1], 4)]
        return out


def layer_index(scene, layer: int | str) -> int:
    """A layer's index from its index or name; SpecError naming the layers."""
    names = [sl.spec.name for sl in scene.layers]
    if isinstance(layer, str):
        if layer not in names:
            raise SpecError("layer", f"no layer {layer!r}; the job's: {', '.join(names) or 'none'}")
        return names.index(layer)
    if not 0 <= layer < len(names):
        raise SpecError("layer", f"no layer {layer}; the job has {len(names)}")
    return int(layer)


def aim_at(
    scene,
    layer: int | str,
    camera: Camera,
    pixel: tuple[float, float] | None = None,
    point: tuple[float, float, float] | None = None,
    piece: int | None = None,
    bone: str | None = None,
    field: str = "aim",
) -> Aimed:
    """Solve one aim: the (u, v) that puts `layer`'s highlight centre (index or name) on
    `pixel` (x, y) of `camera` or the surface point nearest `point` (on `piece`, or the
    piece nearest `bone`). What the editor calls for a click or drag on the model, and
    `tsuya keys aim`. Raises SpecError(field) where the point is off the layer's mask or
    the pixel shows none of it; a point the camera does not see is solved all the same
    (`seen` says so: a key refuses it). In a pinned layer `offset` is the key's offset
    from the pin (`scene.pins`) at this camera."""
    i = layer_index(scene, layer)
    return _aim(scene, i, camera, pixel, point, piece, bone, field, _pins(scene)[i])


def _aim(scene, i, camera, pixel, point, piece, bone, field, pin: Target | None) -> Aimed:
    if (pixel is None) == (point is None):
        raise SpecError(field, "give a pixel or a point (one of them)")
    if pixel is not None:
        t = target_at_pixel(scene, i, camera, float(pixel[0]), float(pixel[1]), field)
    else:
        t = target_near(scene, i, SurfacePoint(point=point, piece=piece, bone=bone), field)
    u, v = solve(scene, i, camera, t)
    xy, _ = camera.project(t.p)
    offset = None
    if pin is not None:
        u0, v0 = solve(scene, i, camera, pin)
        offset = (float(wrap((u - u0) * 360.0)) / 360.0, v - v0)
    return Aimed(u, v, t, (float(xy[0]), float(xy[1])), seen(scene, i, camera, t), offset)


def key_camera(scene, job: Job, key: Key) -> Camera:
    """The camera of a key's view: the job's camera (resolution, distance, target,
    projection) at the key's view angles."""
    f = FrameAngles(0, (key.view.rx, key.view.ry), (key.light.rx, key.light.ry))
    return make_camera(job, f, scene.fit)


def _aim_key(scene, job: Job, layer: int, key: Key, field: str, pin: Target | None) -> Aimed:
    a: Aim | None = key.aim
    assert a is not None  # _solve_keys aims the aimed keys only
    cam = key_camera(scene, job, key)
    got = _aim(scene, layer, cam, a.pixel, a.point, a.piece, a.bone, field, pin)
    if not got.seen:
        v = key.view
        raise SpecError(
            field,
            f"the point is hidden at the key's view (rx {v.rx:g}, ry {v.ry:g}): another "
            "surface is in front of it, or it is on a back face",
        )
    return got


# ---------------------------------------------------------------- a job's layers


@dataclass
class Resolved:
    """A job's layers resolved against its scene: paths (a HighlightPath each: positions,
    or a pinned layer's offsets), pins (a Target each, None where not pinned) and
    records (what the manifest and `tsuya keys` show: per layer, None or {"pin": ...,
    "keys": [...]}, each aimed key's index, its aim and its solve)."""

    paths: list[HighlightPath]
    pins: list[Target | None]
    records: list[dict[str, Any] | None]


def resolve(scene, job: Job | None = None) -> Resolved:
    """Solve the aimed keys and pins of `job` (default: the scene's own; the editor
    passes a job whose keys changed) against `scene`. Errors name the key
    (`highlights[i].keys.keys[k].aim`) or the pin (`highlights[i].pin`)."""
    job = job or scene.job
    paths: list[HighlightPath] = []
    pins: list[Target | None] = []
    records: list[dict[str, Any] | None] = []
    for i, h in enumerate(job.spec.highlights):
        f = f"highlights[{i}]"
        kf = job.keys[i]
        if not needs_mesh(h, kf):
            path = job.paths[i]
            assert path is not None  # no pin, no aimed key: spec.Job made its path
            paths.append(path)
            pins.append(None)
            records.append(None)
            continue
        pin = target_near(scene, i, h.pin, f"{f}.pin") if h.pin is not None else None
        pins.append(pin)
        solved, rec = _solve_keys(scene, job, i, kf, f, pin)
        paths.append(key_path(h, kf, f, solved))
        records.append({"pin": pin.record() if pin is not None else None, "keys": rec})
    return Resolved(paths, pins, records)


def _solve_keys(scene, job: Job, i: int, kf, f: str, pin: Target | None) -> tuple[dict, list]:
    """The solved positions (offsets in a pinned layer) of a layer's aimed keys, by key
    index, u unwrapped in dry order; and their records."""
    pinned = pin is not None
    aimed: dict[int, Aimed] = {}
    for k, key in enumerate(kf.keys if kf is not None else []):
        if key.aim is not None:
            aimed[k] = _aim_key(scene, job, i, key, f"{f}.keys.keys[{k}].aim", pin)
    if not aimed:
        return {}, []
    # a pinned layer's aims carry their offset from the pin (_aim), the others none
    solved = {k: a.offset if a.offset is not None else (a.u, a.v) for k, a in aimed.items()}
    if not pinned:
        lo, hi = kf.v_range
        for k, a in aimed.items():
            if not lo - VALUE_EPS <= a.v <= hi + VALUE_EPS:
                raise SpecError(
                    f"{f}.keys.keys[{k}].aim",
                    f"it solves to v {a.v:.6g}, outside the keys' v_range [{lo:g}, {hi:g}] "
                    "(v would be held at its edge, off the point): widen v_range or aim "
                    "inside it",
                )
        # unwrap u to the previous key's turn in dry order: the curve goes the short way
        dry = [relative((k.view.rx, k.view.ry), (k.light.rx, k.light.ry))[1] for k in kf.keys]
        prev = None
        for k in sorted(range(len(kf.keys)), key=lambda j: dry[j]):
            if k in solved and prev is not None:
                u, v = solved[k]
                solved[k] = (u + round(prev - u), v)
            prev = solved[k][0] if k in solved else kf.keys[k].u
    rec = []
    for k, a in aimed.items():
        r = {
            "key": k,
            "aim": kf.keys[k].aim.model_dump(mode="json", exclude_none=True),
            **a.record(),
        }
        if not pinned:
            r["u"] = round(solved[k][0], 9)
        rec.append(r)
    return solved, rec


# ---------------------------------------------------------------- per frame


@dataclass(frozen=True)
class PinnedAt:
    """A pin at one frame: its solved (u, v); whether the camera sees it (`seen`); how
    much of the layer shows there (`fade`, in [0, 1]: 0 where not seen, less as its
    surface turns edge-on, PIN_FADE); its projection (x, y) in pixels."""

    u: float
    v: float
    seen: bool
    fade: float
    pixel: tuple[float, float]

    def record(self) -> dict:
        return {
            "u": round(self.u, 9),
            "v": round(self.v, 9),
            "seen": self.seen,
            "fade": round(self.fade, 6),
            "pixel": [round(self.pixel[0], 4), round(self.pixel[1], 4)],
        }


def facing_fade(camera: Camera, t: Target) -> float:
    """The fade of a point by how edge-on its surface is to `camera` (PIN_FADE)."""
    c = abs(float(solver.eye_directions(camera, t.p[None])[0] @ t.n))
    lo, hi = PIN_FADE
    x = min(max((c - lo) / (hi - lo), 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


def _pins(scene) -> list:
    """The scene's pins, one per layer (none before `resolve` has run)."""
    return scene.pins if scene.pins else [None] * len(scene.layers)


def pinned(scene, camera: Camera) -> list[PinnedAt | None]:
    """Each layer's pin at `camera` (None where the layer is not pinned)."""
    out: list[PinnedAt | None] = []
    for i, t in enumerate(_pins(scene)):
        if t is None:
            out.append(None)
            continue
        u, v = solve(scene, i, camera, t)
        xy, _ = camera.project(t.p)
        s = seen(scene, i, camera, t)
        fade = facing_fade(camera, t) if s else 0.0
        out.append(PinnedAt(u, v, s, fade, (float(xy[0]), float(xy[1]))))
    return out


def placements_for_frame(
    scene, camera: Camera, keyed: list[Placement], pins: list[PinnedAt | None] | None = None
) -> list[Placement]:
    """The frame's placements from the keyed ones (`path.placement(drx, dry)` of
    `scene.paths`): a pinned layer's keyed offset moved onto its pin at `camera` (see the
    module docstring); the others as keyed. pins: `pinned(scene, camera)`, when the caller
    has it already."""
    pins = pinned(scene, camera) if pins is None else pins
    out = []
    for pl, pin in zip(keyed, pins):
        if pin is None:
            out.append(pl)
            continue
        u = (pin.u + pl.u) % 1.0
        out.append(
            replace(
                pl,
                u=0.0 if u >= 1.0 else u,
                v=float(np.clip(pin.v + pl.v, 0.0, 1.0)),
                opacity=pl.opacity * pin.fade,
            )
        )
    return out


def frame_placements(scene, camera: Camera, drx: float, dry: float) -> list[Placement]:
    """Each layer's placement at a frame of relative rotation (drx, dry) seen by
    `camera`: the keyed placement of `scene.paths`, pins solved at the camera."""
    return placements_for_frame(scene, camera, [p.placement(drx, dry) for p in scene.paths])
