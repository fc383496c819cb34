"""MToon's inverted-hull outline in float64: the hull's vertices for one camera.

The hull is the mesh with every vertex pushed out along its unit normal; drawn with its
front faces culled, only its back faces show, as a rim around the silhouette. The push
(shaders/outline.vert does the same in float32; the sources are cited in io/mtoon.py):

- rule "world": `p + width * n` (width in mesh units, MToon's worldCoordinates);
- rule "1.0" (MToon 1.0 screenCoordinates, three-vrm mtoon.vert):
  `p + width * n * depth / |P[1][1]|`, depth the vertex's view depth;
- rule "0.x" (MToon 0.x screen, UniVRM): in clip space,
  `clip.xy += width * normalize((P3 n_view).xy) * min(clip.w, max_distance)` with x times
  height / width, times `saturate(1 - |n_view.z|)`; the point is taken back to world space
  through the inverse of P V (exact in float64).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from .frame import Camera
from .material import Outline
from .vectors import FloatArray, normalize


def hull(
    positions: npt.ArrayLike, normals: npt.ArrayLike, outline: Outline, camera: Camera
) -> FloatArray:
    """(n, 3) float64 world positions of the hull of (n, 3) `positions` with (n, 3)
    `normals` (any length; normalised here) for `camera`."""
    p = np.asarray(positions, dtype=np.float64)
    n = normalize(normals)
    w = float(outline.width)
    target = np.asarray(camera.target, dtype=np.float64)
    view = camera.view_matrix(target)
    rel = p - target
    if outline.rule == "world":
        return p + w * n
    if outline.rule == "1.0":
        proj = camera.projection_matrix()
        depth = -(rel @ view[:3, :3].T + view[:3, 3])[:, 2]
        result: FloatArray = p + w * n * (depth / abs(proj[1, 1]))[:, None]
        return result
    if outline.rule != "0.x":
        raise ValueError(f"outline rule must be world, 1.0 or 0.x, not {outline.rule!r}")
    proj = camera.projection_matrix()
    pv = proj @ view
    h = np.concatenate([rel, np.ones((len(rel), 1))], axis=1)
    clip = h @ pv.T
    vn = n @ view[:3, :3].T
    cn = vn @ proj[:3, :3].T
    cl = np.linalg.norm(cn[:, :2], axis=1)
    ok = cl > 0
    pn = np.zeros((len(p), 2))
    pn[ok] = cn[ok, :2] / cl[ok, None]
    pn *= np.minimum(clip[:, 3], float(outline.max_distance))[:, None]
    pn[:, 0] *= camera.height / camera.width
    fade = np.clip(1.0 - np.abs(vn[:, 2]), 0.0, 1.0)
    clip[:, :2] += w * pn * fade[:, None]
    back = clip @ np.linalg.inv(pv).T
    world: FloatArray = back[:, :3] / back[:, 3:4] + target
    return world
