"""What the editor's preview shows of the model, on a job's resolved scene: the map of a
frame the page draws its overlays from, the centre of a layer's mask as seen, and the
piece region under a pixel.

The map samples the frame at cell centres (every `step` pixels: at 384² a 96 x 96 grid),
casting each cell's ray through the mesh with the frame pass's rules
(`Scene.caster_for`, what picking and aiming cast): the piece and face each cell shows
first (hover highlights, the region overlay), whether it shows the current layer's mask
(the mask overlay; blended surfaces off the mask are seen through, as tsuya.aim's pixel
rule and the frame pass do) and, there, the (u, v) that would put the layer's highlight
centre on that cell (tsuya.method.aim's solve with the layer's own lookup: where the
page draws the footprint's handles and which way its axes run on the model). Every
number is the renderer's own; the page only interpolates between cells.
"""

from __future__ import annotations

import base64
from dataclasses import dataclass

import numpy as np

from ..aim import Aimed, aim_at, mask_at
from ..errors import SpecError
from ..io.pieces import Split, split_piece
from ..method import aim as solver
from ..method.frame import Camera

MAP_CELLS = 96  # cells along the frame's longer side
MAX_REGION_FACES = 200_000  # faces of a region the page is sent (to tint the overlay)


def _b64(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")


def map_step(camera: Camera) -> int:
    """The map's cell size in pixels for a frame of `camera`'s size."""
    return max(1, int(np.ceil(max(camera.width, camera.height) / MAP_CELLS)))


@dataclass
class MaskSeen:
    """Per ray: face (k,) int64 of the layer's mask it shows (-1: none), bary (k, 3)."""

    face: np.ndarray
    bary: np.ndarray


def mask_seen(scene, layer: int, camera: Camera, o: np.ndarray, d: np.ndarray) -> MaskSeen:
    """Where rays (origins o, directions d, (k, 3)) show layer `layer`'s mask: the first
    surface each meets on the mask, through blended surfaces off it; none where an
    opaque surface off the mask (or an outline) comes first. tsuya.aim.target_at_pixel's
    rule, for many rays at once."""
    k = len(o)
    h = scene.caster_for(camera).hits(o, d)
    on = (mask_at(scene, layer, h.face, h.bary) > 0.0) & ~h.outline
    stops = np.flatnonzero(on | ~h.blended)  # hits are sorted by ray, then front to back
    rays, at = np.unique(h.ray[stops], return_index=True)
    first = np.full(k, -1, np.int64)
    first[rays] = stops[at]
    good = first >= 0
    good[good] = on[first[good]]
    face = np.full(k, -1, np.int64)
    bary = np.zeros((k, 3))
    face[good] = h.face[first[good]]
    bary[good] = h.bary[first[good]]
    return MaskSeen(face, bary)


def frame_map(scene, layer: int, camera: Camera) -> dict:
    """The map of the frame `camera` sees (see the module docstring), JSON-ready: w, h
    (cells), step (pixels a cell), and base64 little-endian arrays, row-major from the
    top-left: piece and face (int32, -1: nothing), mask (uint8: the layer's mask shows),
    u and v (float32, NaN off the mask); centre: `mask_centre`'s record (None where the
    mask is not in view)."""
    step = map_step(camera)
    w, h = -(-camera.width // step), -(-camera.height // step)
    ys, xs = (np.mgrid[0:h, 0:w] + 0.5) * step
    xs, ys = np.minimum(xs, camera.width - 0.5).ravel(), np.minimum(ys, camera.height - 0.5).ravel()
    o, d = camera.rays(xs, ys)
    mesh = scene.mesh
    face = scene.caster.first(o, d)
    piece = np.where(face >= 0, mesh.pieces.face_piece[np.maximum(face, 0)], -1)
    seen = mask_seen(scene, layer, camera, o, d)
    on = seen.face >= 0
    u = np.full(len(xs), np.nan)
    v = np.full(len(xs), np.nan)
    if on.any():
        sl = scene.layers[layer]
        p, n, ng = solver.surface_point(
            mesh.positions, mesh.normals, mesh.faces, seen.face[on], seen.bary[on]
        )
        hs = sl.spec
        u[on], v[on] = solver.solve(
            camera, p, n, ng, sl.proxy, hs.gamma, hs.lookup, hs.space, float(scene.fit.bound)
        )
    centre = mask_centre(scene, layer, camera, xs, ys, on)
    return {
        "w": int(w),
        "h": int(h),
        "step": step,
        "piece": _b64(piece.astype("<i4")),
        "face": _b64(face.astype("<i4")),
        "mask": _b64(on.astype(np.uint8)),
        "u": _b64(u.astype("<f4")),
        "v": _b64(v.astype("<f4")),
        "cells": int(on.sum()),
        "centre": None if centre is None else _record(centre),
    }


def _record(a: Aimed) -> dict:
    return {**a.record(), "seen": a.seen}


def mask_centre(scene, layer: int, camera: Camera, xs, ys, on) -> Aimed | None:
    """The layer's mask as seen, at its centre: of the sample pixels (xs, ys) that show
    the mask (`on`), the one nearest their centroid, solved exactly (tsuya.aim.aim_at at
    that pixel: where a new layer's highlight starts). None where no sample shows it."""
    if not np.any(on):
        return None
    x, y = xs[on], ys[on]
    j = int(np.argmin((x - x.mean()) ** 2 + (y - y.mean()) ** 2))
    return aim_at(scene, layer, camera, pixel=(float(x[j]), float(y[j])))


def region_under(
    scene, camera: Camera, x: float, y: float, by: str, angle: float, tolerance: float, splits
) -> dict:
    """The piece region (io.pieces.split_piece `by` crease, uv or color) that pixel (x, y)
    shows first: {piece, by, region (its id), regions (how many the piece has), faces
    (its face indices, for the overlay)} and the split's angle or tolerance, as a mask's
    `regions` entry names it. `splits`: a dict the caller keeps, split pieces by their
    settings. SpecError("x") where the pixel shows nothing."""
    o, d = camera.rays(np.array([x]), np.array([y]))
    face = int(scene.caster.first(o, d)[0])
    if face < 0:
        raise SpecError("x", f"pixel [{x:g}, {y:g}] shows no surface")
    mesh = scene.mesh
    piece = int(mesh.pieces.face_piece[face])
    key = (id(mesh), piece, by, angle, tolerance)
    split: Split | None = splits.get(key)
    if split is None:
        split = split_piece(mesh, piece, by, angle, tolerance, "by")
        while len(splits) >= 64:
            splits.pop(next(iter(splits)))
        splits[key] = split
    region = int(split.label[np.searchsorted(split.faces, face)])
    faces = split.faces[split.label == region]
    return {
        "piece": piece,
        "by": by,
        **split.settings,
        "region": region,
        "regions": len(split.regions),
        "count": len(faces),
        "faces": faces[:MAX_REGION_FACES].tolist(),
    }
