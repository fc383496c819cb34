"""The page's state -> a job spec, the key curves, the key file check.

The editor keeps no state on the server: every request carries the page's state
(routes.EditorState) and `scene_spec` turns it into the job spec that the batch renderer
would be given, so that every preview, pick and saved job goes through `spec.parse_spec`
and the batch's own code. A dragged (not yet keyed) position and shape is a one-key key
file for its layer (in a pinned layer, a one-key offset from the pin): the frame is then
exactly the batch frame of that job. The avatar's pose, expressions and gaze are the
job's own fields, given only where the page sets them, so an unposed scene's job is
what it was.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import SpecError

SHAPE_CHANNELS = ("scale", "rotation", "opacity")
PROXIES = ("auto", "sphere", "ellipsoid", "capsule")


def keyfile(layer: dict) -> dict:
    """The versioned key file of a page layer (interpolation, v range, shape_by, keys; a
    pinned layer's v follows its pin, so it has no v range)."""
    kf = {
        "version": 1,
        "interpolation": layer.get("interpolation", "smooth"),
        "v_range": list(layer.get("v_range", [0.0, 1.0])),
        "keys": layer.get("keys", []),
    }
    if layer.get("pin") is not None:
        del kf["v_range"]
    if layer.get("shape_by", "dry") != "dry":
        kf["shape_by"] = layer["shape_by"]
    return kf


def overrides(state: dict) -> list[dict]:
    """The page's dragged (not yet keyed) positions: `override` and `overrides`, one per
    layer at most (a later one replaces an earlier one of the same layer)."""
    out: dict[int, dict] = {}
    first = state.get("override")
    for ov in ([first] if first else []) + list(state.get("overrides") or []):
        out[int(ov.get("layer", 0))] = ov
    return list(out.values())


def _override_keys(layer: dict, state: dict, ov: dict) -> dict:
    """The layer's key file while a position (and shape) is dragged: one key there (in a
    pinned layer its `offset` from the pin, [0, 0] where the page gives none)."""
    key: dict[str, Any] = {"view": dict(state["view"]), "light": dict(state["light"])}
    if layer.get("pin") is not None:
        key["offset"] = [float(x) for x in (ov.get("offset") or (0.0, 0.0))]
    else:
        key["u"], key["v"] = float(ov["u"]) % 1.0, float(ov["v"])
    for ch in SHAPE_CHANNELS:
        if ov.get(ch) is not None:
            key[ch] = ov[ch]
    return {**keyfile(layer), "keys": [key]}


def _mask(pl: dict, sl: dict) -> dict | None:
    """The layer's mask: the page's choice of materials, parts, pieces and piece regions,
    less the regions it takes out of its pieces (`exclude`) (all empty: the whole mesh),
    or the scene's starting mask when the page sends none."""
    m = pl.get("mask")
    if m is None:
        start: dict | None = sl.get("mask")
        return start
    picked = {k: list(m.get(k) or []) for k in ("materials", "parts", "pieces", "regions")}
    out: dict[str, Any] = {k: v for k, v in picked.items() if v}
    gone = list((m.get("exclude") or {}).get("regions") or [])
    if gone:
        out["exclude"] = {"regions": gone}
    return out or None


def texture_of(scene: dict, pl: dict, sl: dict, field: str) -> str:
    """The scene file a page layer's highlight texture is: the page's choice (one of the
    scene's textures) or the scene layer's own."""
    tex = pl.get("texture") or sl["texture"]
    known = set(scene.get("textures") or {}) | {x["texture"] for x in scene["layers"]}
    if tex not in known:
        raise SpecError(
            field, f"the scene has no texture {tex!r}; it has: {', '.join(sorted(known))}"
        )
    return tex


def _posing(state: dict) -> dict:
    """The job's pose, expressions and gaze fields, where the page sets them."""
    out: dict[str, Any] = {}
    pose = state.get("pose", "rest")
    if pose not in (None, "rest", {"preset": "rest"}, {"preset": "rest", "bones": {}}):
        out["pose"] = pose
    expressions = {k: w for k, w in (state.get("expressions") or {}).items() if w}
    if expressions:
        out["expressions"] = expressions
    if state.get("look_at") is not None:
        out["look_at"] = state["look_at"]
    return out


def _proxy(pl: dict) -> dict:
    """The spec fields of the layer's proxy choice: auto = `center: auto` (a sphere at the
    masked faces' centre, an eyeball behind a flat region); sphere and ellipsoid take the
    page's centre (auto, a point or a bone); capsule is fitted to the mask."""
    kind = pl.get("proxy", "auto")
    center = pl.get("center", "auto")
    if kind == "auto":
        return {"center": "auto"}
    if kind == "sphere" and center != "auto":
        return {"center": center}
    if kind in ("sphere", "ellipsoid"):
        return {"proxy": {"kind": kind, "center": center}}
    if kind == "capsule":
        return {"proxy": {"kind": "capsule"}}
    raise SpecError("proxy", f"unknown proxy {kind!r}: use {', '.join(PROXIES)}")


def page_layers(scene: dict, state: dict) -> list[tuple[int, dict, dict]]:
    """(scene layer index, scene layer, page layer) of the page's layers, matched by name
    (a page layer without a name: by position)."""
    by_name = {sl["name"]: (i, sl) for i, sl in enumerate(scene["layers"])}
    out = []
    for j, pl in enumerate(state.get("layers") or []):
        name = pl.get("name")
        if name is None:
            if j >= len(scene["layers"]):
                raise SpecError(
                    "layers", f"this scene has {len(scene['layers'])} highlight layer(s)"
                )
            out.append((j, scene["layers"][j], pl))
        elif name in by_name:
            out.append((*by_name[name], pl))
        else:
            raise SpecError(
                f"layers[{j}].name",
                f"the scene has no layer {name!r}; it has: "
                + ", ".join(sl["name"] for sl in scene["layers"]),
            )
    return out


def scene_spec(
    scene: dict,
    state: dict,
    *,
    sequence: dict | None = None,
    name: str = "editor",
    outputs: dict | None = None,
    paths: dict[str, str] | None = None,
) -> dict:
    """The job spec of the page's state on this scene (paths relative to the scene folder,
    or as `paths` maps the scene's file names).

    `state`: view, light, camera (frame, distance, target, fov), turn, resolution, aa,
    env, override(s), pose, expressions, look_at (with the page's sequence: "camera" is
    its first frame's) and per layer its name, texture, gamma, center, proxy, footprint,
    intensity, interpolation, v_range, shape_by, keys, position, mask, pin (see
    routes.EditorState)."""
    paths = paths or {}
    p = lambda n: paths.get(n, n)
    dragged = {int(ov.get("layer", 0)): ov for ov in overrides(state)}
    hl = []
    for j, (_, sl, pl) in enumerate(page_layers(scene, state)):
        keys = keyfile(pl)
        if j in dragged:
            keys = _override_keys(pl, state, dragged[j])
        h = {
            "name": sl["name"],
            "texture": p(texture_of(scene, pl, sl, f"highlights[{j}].texture")),
            "footprint": list(pl["footprint"]),
            "position": list(pl["position"]),
            "keys": keys,
            "gamma": pl["gamma"],
            "intensity": pl["intensity"],
            "lookup": sl["lookup"],
            **_proxy(pl),
        }
        mask = _mask(pl, sl)
        if mask:
            h["mask"] = mask
        if pl.get("pin") is not None:
            h["pin"] = pl["pin"]
        if sl.get("background"):
            h["background"] = {"image": p(sl["background"])}
        hl.append(h)
    for j in dragged:
        if not 0 <= j < len(hl):
            raise SpecError("override.layer", f"no layer {j} (there are {len(hl)})")
    posing = _posing(state)
    if sequence is None and posing.get("look_at") == "camera":
        sequence = state.get("sequence")  # the eyes look at its first frame's camera
    r = int(state.get("resolution", 384))
    env = state.get("env") or {"mode": "cube", "face_size": "auto"}
    cam = state.get("camera") or {}
    return {
        "version": 1,
        "name": name,
        "mesh": {"path": p(scene["mesh"]), "turn": state.get("turn", "auto")},
        "resolution": [r, r],
        "camera": {
            "frame": cam.get("frame", "auto"),
            "rx": state["view"]["rx"],
            "ry": state["view"]["ry"],
            "fov": cam.get("fov", 30.0),
            "distance": cam.get("distance", "auto"),
            "target": cam.get("target", "auto"),
        },
        "light": {"rx": state["light"]["rx"], "ry": state["light"]["ry"]},
        "sequence": sequence or {"kind": "still"},
        "cel": scene.get("cel") or {},
        "highlights": hl,
        "env": env,
        "aa": {"mode": state.get("aa", "none"), "samples": 2},
        "outputs": outputs or {"name": "preview", "exr": None, "png": {"bits": 8}},
        **posing,
    }


def curves(layer: dict, samples: int = 361) -> dict:
    """The layer's key curves, sampled by the renderer's own interpolation
    (`KeyFile.path(...)`): u(Δry) and v(Δrx), and its keys' relative angles."""
    from pydantic import ValidationError

    from ..method.angles import relative
    from ..spec import HighlightLayer, KeyFile, _raise_validation, key_path

    try:
        kf = KeyFile.model_validate(keyfile(layer))
    except ValidationError as e:
        _raise_validation(e, "keys")
    pos = tuple(layer.get("position", (0.5, 0.5)))
    try:
        path = key_path(HighlightLayer(texture="x", position=pos), kf, "layer")
    except SpecError as e:
        raise SpecError("keys", e.reason) from None
    ks = []
    for k in kf.keys:
        drx, dry = relative((k.view.rx, k.view.ry), (k.light.rx, k.light.ry))
        ks.append({"drx": drx, "dry": dry, "u": k.u, "v": k.v})
    return {**sampled(path, samples), "keys": ks}


def sampled(path, samples: int) -> dict:
    """A key path (method.keys.HighlightPath) sampled over the relative rotation:
    angles, u(dry) at drx 0 and v(drx) at dry 0, and its number of keys."""
    a = np.linspace(-180.0, 180.0, samples)
    u, _ = path.at(np.zeros_like(a), a)
    _, v = path.at(a, np.zeros_like(a))
    return {
        "angles": a.round(6).tolist(),
        "u": np.asarray(u).round(6).tolist(),
        "v": np.asarray(v).round(6).tolist(),
        "n": path.n,
    }


def validate_keyfile(data: Any, field: str = "keys") -> dict:
    """A key file as `spec.KeyFile` reads it (the versioned JSON); conflicts named."""
    from pydantic import ValidationError

    from ..method.keys import KeyConflict
    from ..spec import KEYS_VERSION, KeyFile, _raise_validation

    if isinstance(data, dict) and "version" in data and data["version"] != KEYS_VERSION:
        raise SpecError(
            f"{field}.version",
            f"unsupported key file version {data['version']!r} (this Tsuya reads {KEYS_VERSION})",
        )
    try:
        kf = KeyFile.model_validate(data)
    except ValidationError as e:
        _raise_validation(e, field)
    try:
        kf.path((0.5, 0.5))
    except KeyConflict as e:
        raise SpecError(field, str(e)) from None
    return kf.model_dump(mode="json")
