"""Back-face culling where it cannot change the image.

Two-sided meshes (hair cards, open shells) show their back faces, so the frame pass
draws both sides. A mesh whose every piece is closed and wound outward is different:
seen from outside all its pieces, the first surface a ray meets enters a piece, so it
is a front face, and every back face lies behind one. Culling back faces then skips their
vertex set-up and shading (about half the triangles) and leaves every pixel as it was.
Closedness is a property of the mesh, found once per loaded mesh
(`io.meshes.MeshData.closed`); "outside" is checked per frame here: the mesh's bounding
sphere lies wholly beyond the near plane, so the eye is outside every piece and the near
plane cuts none open.
"""

from __future__ import annotations

import numpy as np

from ..constants import CULL_NEAR_REL


def outside(view: np.ndarray, radius: float, near: float) -> bool:
    """True if a bounding sphere of `radius` about the view's origin lies wholly beyond
    the near plane (view: the (4, 4) origin-relative view matrix; the camera looks down -z)."""
    depth = -float(view[2, 3])
    return bool(depth - float(radius) > float(near) * (1.0 + CULL_NEAR_REL))
