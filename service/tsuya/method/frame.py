"""What one frame needs, as plain data, and the camera math shared by GL and reference.

Pixel coordinates: x to the right, y down from the top-left corner of the image, pixel
centres at (i + 0.5). The camera at angles (rx, ry) sits at `target + distance *
dir(rx, ry)` with camera-to-world rotation `Ry(ry) Rx(rx)` (looking down its -Z), so V
(target toward camera) is `dir(rx, ry)` and its up vector stays continuous through the
poles.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from ..constants import RAMP_MIN
from .angles import direction, rotation
from .latlong import Environment
from .proxies import Proxy
from .vectors import FloatArray, normalize


@dataclass
class Camera:
    """A camera aimed at `target` from angles (rx, ry) and a distance."""

    rx: float
    ry: float
    target: np.ndarray  # (3,) float64 world
    distance: float
    width: int
    height: int
    projection: str = "perspective"  # or "orthographic"
    fov: float = 30.0  # vertical field of view, degrees (perspective)
    ortho_height: float = 2.0  # full view height in world units (orthographic)
    near: float = 0.01
    far: float = 100.0

    @property
    def rot(self) -> np.ndarray:
        """(3, 3) camera-to-world rotation."""
        return rotation(self.rx, self.ry)

    @property
    def view_vector(self) -> np.ndarray:
        """V: unit vector from the target toward the camera."""
        return direction(self.rx, self.ry)

    @property
    def position(self) -> np.ndarray:
        """(3,) float64 camera position in world coordinates."""
        out: np.ndarray = (
            np.asarray(self.target, dtype=np.float64) + self.distance * self.view_vector
        )
        return out

    def view_matrix(self, origin: npt.ArrayLike) -> np.ndarray:
        """(4, 4) float64 world-relative-to-`origin` -> view transform."""
        r = self.rot.T
        m = np.eye(4)
        m[:3, :3] = r
        m[:3, 3] = -r @ (self.position - np.asarray(origin, dtype=np.float64))
        return m

    def projection_matrix(self, flip_y: bool = False) -> np.ndarray:
        """(4, 4) OpenGL projection. flip_y puts image row 0 at framebuffer row 0."""
        n, f = self.near, self.far
        aspect = self.width / self.height
        p = np.zeros((4, 4))
        if self.projection == "perspective":
            k = 1.0 / np.tan(np.radians(self.fov) / 2.0)
            p[0, 0], p[1, 1] = k / aspect, k
            p[2, 2], p[2, 3] = (f + n) / (n - f), 2 * f * n / (n - f)
            p[3, 2] = -1.0
        else:
            half_h = self.ortho_height / 2.0
            p[0, 0], p[1, 1] = 1.0 / (half_h * aspect), 1.0 / half_h
            p[2, 2], p[2, 3] = -2.0 / (f - n), -(f + n) / (f - n)
            p[3, 3] = 1.0
        if flip_y:
            p[1, :] *= -1.0
        return p

    def rays(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World ray origins and unit directions (..., 3) through pixel coordinates (x, y)."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        xn = 2.0 * x / self.width - 1.0
        yn = 1.0 - 2.0 * y / self.height
        aspect = self.width / self.height
        r = self.rot
        if self.projection == "perspective":
            k = np.tan(np.radians(self.fov) / 2.0)
            d_view = np.stack([xn * k * aspect, yn * k, -np.ones_like(xn)], axis=-1)
            d = normalize(d_view @ r.T)
            o = np.broadcast_to(self.position, d.shape).copy()
        else:
            half_h = self.ortho_height / 2.0
            off = np.stack([xn * half_h * aspect, yn * half_h, np.zeros_like(xn)], axis=-1) @ r.T
            o = self.position + off
            d = np.broadcast_to(-self.view_vector, o.shape).copy()
        return o, d

    def project(self, p: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (..., 2) of world points p (..., 3) (the inverse of `rays`:
        x right, y down from the top-left, pixel centres at +0.5) and their view depth
        (...,) (positive in front of the camera)."""
        q = (np.asarray(p, dtype=np.float64) - self.position) @ self.rot  # view space
        depth = -q[..., 2]
        aspect = self.width / self.height
        if self.projection == "perspective":
            k = np.tan(np.radians(self.fov) / 2.0)
            with np.errstate(divide="ignore", invalid="ignore"):
                xn = q[..., 0] / depth / (k * aspect)
                yn = q[..., 1] / depth / k
        else:
            half_h = self.ortho_height / 2.0
            xn, yn = q[..., 0] / (half_h * aspect), q[..., 1] / half_h
        xy = np.stack([(xn + 1.0) * self.width / 2.0, (1.0 - yn) * self.height / 2.0], axis=-1)
        return xy, depth


@dataclass
class Cel:
    """Cel diffuse: lit where dot(N, L) > threshold, over a ramp of width `softness`:
    a smoothstep (the job's cel) or linear (MToon's `linearstep`, ramp="linear"); a
    ramp narrower than RAMP_MIN (linear) or 0 (smooth) is a step."""

    threshold: float = 0.0
    softness: float = 0.02
    lit: tuple[float, float, float] = (1.0, 1.0, 1.0)
    shade: tuple[float, float, float] = (0.55, 0.55, 0.7)
    ramp: str = "smooth"

    @property
    def is_step(self) -> bool:
        """Whether the ramp is too narrow to be one: the lit weight steps at the threshold."""
        return self.softness <= (RAMP_MIN if self.ramp == "linear" else 0.0)

    def weight(self, t: npt.ArrayLike) -> FloatArray:
        """Lit weight s in [0, 1] of t = dot(N, L) (numpy, float64)."""
        ta = np.asarray(t, dtype=np.float64)
        if self.is_step:
            return (ta > self.threshold).astype(np.float64)
        e0 = self.threshold - self.softness / 2.0
        x = np.clip((ta - e0) / self.softness, 0.0, 1.0)
        return x if self.ramp == "linear" else x * x * (3.0 - 2.0 * x)


@dataclass
class Layer:
    """One highlight layer at one frame: its environment and how it maps onto the mesh."""

    env: Environment
    center: np.ndarray | Proxy  # the pseudo-normal proxy, or O (3,) float64 world: a sphere
    gamma: float = 1.0
    intensity: float = 1.0
    lookup: str = "reflect"  # or "normal" (lit-sphere / matcap)
    space: str = "view"  # environment space: "view" or "world"
    face_mask: np.ndarray | None = None  # (m,) bool, faces that carry the highlight


@dataclass
class Frame:
    """Everything the shading of one frame depends on, apart from the geometry."""

    camera: Camera
    light: np.ndarray  # L, (3,) unit world vector toward the light
    cel: Cel
    base_color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    layers: list[Layer] = field(default_factory=list)
