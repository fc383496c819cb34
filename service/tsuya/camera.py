"""A frame's camera: from the job's camera spec, the scene's framing (`framing.Fit`) and
the frame's view angles.

`distance: auto` stands back until the framed sphere fills the narrower field of view
(perspective; orthographic: three radii), `ortho_height: auto` frames the sphere, a given
`target` moves the framed sphere to it (its offset added to the radius), and the near and
far planes hold the whole mesh (`Fit.bound`), not only what is framed.
"""

from __future__ import annotations

import numpy as np

from .constants import NEAR_MIN_REL
from .framing import Fit
from .method.frame import Camera
from .sequence import FrameAngles
from .spec import Job


def make_camera(job: Job, angles: FrameAngles, fitted: Fit) -> Camera:
    """The camera of frame `angles` of `job` framed by `fitted`."""
    c = job.spec.camera
    w, h = job.spec.resolution
    target = fitted.target if c.target == "auto" else np.asarray(c.target, dtype=np.float64)
    r = fitted.radius * c.fit_margin
    bound = fitted.bound * c.fit_margin
    if c.target != "auto":
        off = float(np.linalg.norm(target - fitted.target))
        r += off
        bound += off
    half = np.radians(c.fov) / 2.0
    half_min = min(half, np.arctan(np.tan(half) * w / h))
    if c.distance == "auto":
        dist = r / np.sin(half_min) if c.projection == "perspective" else 3.0 * r
    else:
        dist = float(c.distance)
    ortho_h = (2.0 * r * max(1.0, h / w)) if c.ortho_height == "auto" else float(c.ortho_height)
    near = max(dist - 1.5 * bound, dist * NEAR_MIN_REL)
    far = dist + 1.5 * bound
    return Camera(
        rx=angles.view[0],
        ry=angles.view[1],
        target=target,
        distance=dist,
        width=w,
        height=h,
        projection=c.projection,
        fov=c.fov,
        ortho_height=ortho_h,
        near=near,
        far=far,
    )
