"""Camera framing: what the automatic target and distance look at (`camera.frame`).

A `Fit` is a sphere to fit in the view (`target`, `radius`) and the sphere about the same
target that holds the whole mesh (`extent`, for the near and far planes and for culling).

* full: the whole mesh (its bounding box centre and half diagonal): what Tsuya always did.
* head: the head. With humanoid bones: the vertices above the neck bone that lie within
  the width of what is above the head bone (arms held out at shoulder height are left
  out, hair buns are in), framed close: the sphere about their box's centre whose
  radius is `FRAME_HEAD_ROOM` times half the box's longest side, so the head fills the
  frame seen from the front or the side (a bounding sphere, the box's half diagonal,
  would hold its corners too and frame a chibi's head hardly closer than her bust).
  Without bones: the top `FRAME_HEAD_TOP` of the height.
* bust: head and shoulders. With bones: the vertices above the chest bone (or half way up
  the spine to the neck) within the head's width or `FRAME_SHOULDER` times the
  shoulder span, whichever is wider. Without bones: the top `FRAME_BUST_TOP`.
* auto: bust for a humanoid, full for anything else.

The bones are the rest pose as stored (io/vrm.py), after the mesh's turn.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .constants import FRAME_BUST_TOP, FRAME_HEAD_ROOM, FRAME_HEAD_TOP, FRAME_SHOULDER


@dataclass
class Fit:
    """Where the camera looks and how far it stands. target (3,) float64; radius: the
    framed sphere; extent: the sphere about target holding the whole mesh (None: radius);
    frame: what was framed; source: "bones", "bounds" or "mesh"."""

    target: np.ndarray
    radius: float
    extent: float | None = None
    frame: str = "full"
    source: str = "mesh"

    @property
    def bound(self) -> float:
        return self.radius if self.extent is None else self.extent

    def record(self) -> dict:
        """JSON-ready (the manifest's `framing`)."""
        return {
            "frame": self.frame,
            "from": self.source,
            "target": np.round(self.target, 9).tolist(),
            "radius": round(float(self.radius), 9),
        }


def _sphere(pts: np.ndarray) -> tuple[np.ndarray, float]:
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    r = 0.5 * float(np.linalg.norm(hi - lo))
    return (lo + hi) / 2.0, (r if r > 0 else 1.0)


def fit(mesh, frame: str = "full") -> Fit:
    """The framing `frame` ("auto", "full", "bust", "head") of a MeshData, over what is
    drawn (`MeshData.drawn_positions`: unused vertices and those only degenerate faces use
    cannot move the camera)."""
    pos = np.asarray(mesh.drawn_positions(), dtype=np.float64)
    humanoid = "head" in mesh.bones and "hips" in mesh.bones
    if frame == "auto":
        frame = "bust" if humanoid else "full"
    if frame == "full":
        c, r = _sphere(pos)
        return Fit(c, r, None, "full", "mesh")
    pts = framed_points(mesh, frame)
    source = "bones" if humanoid else "bounds"
    c, r = _sphere(pts)
    if frame == "head" and humanoid:
        r = FRAME_HEAD_ROOM * 0.5 * float((pts.max(axis=0) - pts.min(axis=0)).max())
    lo, hi = pos.min(axis=0), pos.max(axis=0)
    corners = np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )
    extent = float(np.linalg.norm(corners - c, axis=1).max())
    return Fit(c, r, max(extent, r), frame, source)


def framed_points(mesh, frame: str) -> np.ndarray:
    """(n, 3) float64: the drawn positions the framing `frame` ("full", "bust", "head")
    holds (see the module docstring)."""
    pos = np.asarray(mesh.drawn_positions(), dtype=np.float64)
    if frame == "full":
        return pos
    if "head" in mesh.bones and "hips" in mesh.bones:
        return _bone_region(pos, mesh.bones, frame)
    lo, hi = pos.min(axis=0), pos.max(axis=0)
    top = FRAME_HEAD_TOP if frame == "head" else FRAME_BUST_TOP
    return pos[pos[:, 1] >= hi[1] - top * (hi[1] - lo[1])]


def _bone_region(pos: np.ndarray, bones: dict, frame: str) -> np.ndarray:
    head = bones["head"]
    neck_y = bones["neck"][1] if "neck" in bones else head[1]
    above = pos[pos[:, 1] >= head[1]]
    if len(above) == 0:
        above = pos[pos[:, 1] >= neck_y] if (pos[:, 1] >= neck_y).any() else pos
    half = float(np.abs(above[:, 0] - head[0]).max())
    if frame == "head":
        bottom = neck_y
    else:
        if "chest" in bones:
            bottom = bones["chest"][1]
        else:
            spine_y = bones["spine"][1] if "spine" in bones else bones["hips"][1]
            bottom = 0.5 * (spine_y + neck_y)
        arms = [bones[b][0] for b in ("leftUpperArm", "rightUpperArm") if b in bones]
        if len(arms) == 2:
            half = max(half, FRAME_SHOULDER * 0.5 * abs(arms[0] - arms[1]))
    keep = (pos[:, 1] >= bottom) & (np.abs(pos[:, 0] - head[0]) <= half)
    return pos[keep] if keep.any() else pos
