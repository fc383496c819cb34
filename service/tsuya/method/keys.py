"""Key interpolation: highlight position (u, v) from the relative light/view rotation.

Two curves over a periodic angle domain (period 360 degrees):
`u(dry)` from the pairs (dry_k, u_k) and `v(drx)` from (drx_k, v_k).
Modes: `step` (hold the last key, cyclically), `linear`, `smooth` (periodic
monotone cubic Hermite with Fritsch-Carlson/Butland tangents, the PCHIP rule: no
overshoot). u is periodic in value (taken modulo 1; the closing segment goes to
`u_first + round(u_last - u_first)`); v is clamped to `v_range`.

Keys may also shape the footprint (`Placement`): `scale` (w, h factors) and `opacity`
are clamped like v (to KEY_SCALE_RANGE and [0, 1]); `rotation` (degrees) is periodic like
u (period 360, the closing segment the shorter way round). Each follows one relative
angle (`shape_by`: "dry", as u does, or "drx") over the keys that set it; a channel no
key sets keeps its default (scale 1, rotation 0, opacity 1).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, overload

import numpy as np
import numpy.typing as npt

from ..constants import ANGLE_EPS, KEY_SCALE_RANGE, VALUE_EPS
from .angles import wrap
from .vectors import FloatArray

# A shape channel's keys: (angles (k,), values, labels (k,)) over the keys that set it.
ShapeKeys = tuple[npt.ArrayLike, npt.ArrayLike, Sequence[str]]

MODES = ("step", "linear", "smooth")


class KeyConflict(ValueError):
    """Two keys at the same angle with different values; `.labels` names both."""

    def __init__(self, message: str, labels: tuple[str, str]) -> None:
        super().__init__(message)
        self.labels = labels


class Curve:
    """One periodic key curve y(angle).

    x: (n,) key angles in degrees (any range; taken modulo 360).
    y: (n,) key values. periodic_value: y is periodic with period `period` (u: 1,
    rotation: 360 degrees). labels: (n,) names for error messages (e.g. "keys[3]").
    """

    def __init__(
        self,
        x: npt.ArrayLike,
        y: npt.ArrayLike,
        mode: str = "smooth",
        periodic_value: bool = False,
        labels: Sequence[str] | None = None,
        angle_name: str = "angle",
        value_name: str = "value",
        period: float = 1.0,
    ) -> None:
        if mode not in MODES:
            raise ValueError(f"interpolation must be one of {', '.join(MODES)}, not {mode!r}")
        xa = np.asarray(x, dtype=np.float64).reshape(-1)
        ya = np.asarray(y, dtype=np.float64).reshape(-1)
        if xa.shape != ya.shape:
            raise ValueError("angles and values differ in length")
        if not (np.all(np.isfinite(xa)) and np.all(np.isfinite(ya))):
            raise ValueError("key angles and values must be finite")
        xw = np.asarray(wrap(xa), dtype=np.float64)
        names = list(labels) if labels is not None else [f"keys[{i}]" for i in range(len(xw))]
        order = np.argsort(xw, kind="stable")
        xw, ya = xw[order], ya[order]
        names = [names[i] for i in order]
        self.mode = mode
        self.periodic_value = periodic_value
        self.period = float(period)
        self.x, self.y = self._merge(xw, ya, names, angle_name, value_name)
        self._prepare()

    @staticmethod
    def _merge(
        x: FloatArray, y: FloatArray, labels: list[str], angle_name: str, value_name: str
    ) -> tuple[FloatArray, FloatArray]:
        if len(x) == 0:
            return x, y
        keep = np.ones(len(x), dtype=bool)
        first = 0  # index of the key that represents the current group
        for i in range(1, len(x)):
            if x[i] - x[first] <= ANGLE_EPS:
                if abs(y[i] - y[first]) > VALUE_EPS:
                    raise KeyConflict(
                        f"{labels[first]} and {labels[i]} are both at {angle_name}={x[first]:g} "
                        f"but set {value_name}={y[first]:g} and {value_name}={y[i]:g}",
                        (labels[first], labels[i]),
                    )
                keep[i] = False
            else:
                first = i
        # Cyclic duplicate: the last group against the first (-180 and 180 are one angle).
        last = int(np.flatnonzero(keep)[-1])
        if last != 0 and (x[0] + 360.0) - x[last] <= ANGLE_EPS:
            if abs(y[last] - y[0]) > VALUE_EPS:
                raise KeyConflict(
                    f"{labels[0]} and {labels[last]} are both at {angle_name}={x[0]:g} "
                    f"(angles are taken modulo 360) but set {value_name}={y[0]:g} and "
                    f"{value_name}={y[last]:g}",
                    (labels[0], labels[last]),
                )
            keep[last] = False
        return x[keep], y[keep]

    def _prepare(self) -> None:
        n = len(self.x)
        if n < 2:
            return
        P = self.period
        close = self.y[0] + (
            P * np.round((self.y[-1] - self.y[0]) / P) if self.periodic_value else 0.0
        )
        self.X = np.append(self.x, self.x[0] + 360.0)
        self.Y = np.append(self.y, close)
        h = np.diff(self.X)
        d = np.diff(self.Y) / h
        if self.mode == "smooth":
            d_prev, h_prev = np.roll(d, 1), np.roll(h, 1)
            w1, w2 = 2.0 * h + h_prev, h + 2.0 * h_prev
            same = d_prev * d > 0.0
            with np.errstate(divide="ignore", invalid="ignore"):
                m = np.where(
                    same,
                    (w1 + w2) / (w1 / np.where(same, d_prev, 1.0) + w2 / np.where(same, d, 1.0)),
                    0.0,
                )
            self.m = np.append(m, m[0])
        self.h, self.d = h, d

    @overload
    def __call__(self, a: float) -> float: ...
    @overload
    def __call__(self, a: npt.ArrayLike) -> FloatArray | float: ...
    def __call__(self, a: npt.ArrayLike) -> FloatArray | float:
        """Value(s) at angle(s) `a` (degrees): a float for a scalar, else an array. u is
        returned modulo 1 by the caller."""
        aa = np.asarray(a, dtype=np.float64)
        n = len(self.x)
        if n == 0:
            raise ValueError("a curve with no keys has no value")
        if n == 1:
            return np.full(aa.shape, self.y[0]) if aa.ndim else float(self.y[0])
        t = np.asarray(wrap(aa), dtype=np.float64)
        t = np.where(t < self.x[0], t + 360.0, t)
        i = np.clip(np.searchsorted(self.X, t, side="right") - 1, 0, n - 1)
        if self.mode == "step":
            out = self.Y[i]
        else:
            s = (t - self.X[i]) / self.h[i]
            if self.mode == "linear":
                out = self.Y[i] + s * (self.Y[i + 1] - self.Y[i])
            else:
                s2, s3 = s * s, s * s * s
                out = (
                    (2 * s3 - 3 * s2 + 1) * self.Y[i]
                    + (s3 - 2 * s2 + s) * self.h[i] * self.m[i]
                    + (-2 * s3 + 3 * s2) * self.Y[i + 1]
                    + (s3 - s2) * self.h[i] * self.m[i + 1]
                )
        return out if np.ndim(out) else float(out)


@dataclass(frozen=True)
class Placement:
    """Where and how a highlight sits on the lat-long at one frame.

    (u, v): footprint centre; scale: (w, h) factors of the layer's footprint; rotation:
    degrees, counter-clockwise as the lat-long image is displayed (row 0 on top), about
    (u, v) in the plane where a degree of u' and of v' are the same length; opacity:
    multiplies the highlight (premultiplied RGBA)."""

    u: float
    v: float
    scale: tuple[float, float] = (1.0, 1.0)
    rotation: float = 0.0
    opacity: float = 1.0

    @property
    def position(self) -> tuple[float, float]:
        return (self.u, self.v)

    @property
    def turned(self) -> bool:
        """Rotated or faded: the lookup needs the shaped footprint code (scale alone only
        changes the footprint's size)."""
        return self.rotation != 0.0 or self.opacity != 1.0

    def footprint(self, base: tuple[float, float]) -> tuple[float, float]:
        """The layer's footprint `base` (w, h) times the scale, at most 1 (one turn)."""
        return (min(base[0] * self.scale[0], 1.0), min(base[1] * self.scale[1], 1.0))

    def record(self) -> dict[str, Any]:
        """The manifest's per-frame shape of a layer."""
        return {
            "scale": [float(self.scale[0]), float(self.scale[1])],
            "rotation": float(self.rotation),
            "opacity": float(self.opacity),
        }


def placement_of(p: Placement | Sequence[float]) -> Placement:
    """A Placement from a Placement or a plain (u, v) pair."""
    return p if isinstance(p, Placement) else Placement(float(p[0]), float(p[1]))


class HighlightPath:
    """Highlight position (u, v) as a function of the relative rotation (drx, dry).

    Keys: dry (n,), u (n,), drx (n,), v (n,), all from the same key records.
    No keys: `fixed`. One key: constant. v is clamped to v_range; u is modulo 1.
    scale, rotation, opacity: None (no key sets it) or (angles (k,), values, labels (k,))
    over the keys that set it, the angles being the `shape_by` relative rotation;
    scale values are (k, 2). See `placement`. fades: the layer's opacity is also set
    per frame from outside the keys (a pinned highlight fades where its point is hidden,
    tsuya.aim), so its footprint turns (`turns`) even without opacity keys.
    """

    def __init__(
        self,
        dry: npt.ArrayLike,
        u: npt.ArrayLike,
        drx: npt.ArrayLike,
        v: npt.ArrayLike,
        mode: str = "smooth",
        v_range: tuple[float, float] = (0.0, 1.0),
        fixed: tuple[float, float] = (0.5, 0.5),
        labels: Sequence[str] | None = None,
        shape_by: str = "dry",
        scale: ShapeKeys | None = None,
        rotation: ShapeKeys | None = None,
        opacity: ShapeKeys | None = None,
        fades: bool = False,
    ) -> None:
        if shape_by not in ("dry", "drx"):
            raise ValueError(f"shape_by must be 'dry' or 'drx', not {shape_by!r}")
        self.shape_by = shape_by
        self.fixed = (float(fixed[0]), float(fixed[1]))
        self.v_range = (float(v_range[0]), float(v_range[1]))
        if not self.v_range[0] <= self.v_range[1]:
            raise ValueError(f"v_range must be ordered, got {v_range}")
        self.n = len(np.atleast_1d(u)) if np.size(u) else 0
        if self.n:
            self.u_curve = Curve(
                dry, u, mode, periodic_value=True, labels=labels, angle_name="dry", value_name="u"
            )
            self.v_curve = Curve(
                drx, v, mode, periodic_value=False, labels=labels, angle_name="drx", value_name="v"
            )
        self.shaped = any(c is not None for c in (scale, rotation, opacity))

        def curve(
            keys: ShapeKeys, values: npt.ArrayLike, periodic: bool, name: str, period: float = 1.0
        ) -> Curve:
            return Curve(keys[0], values, mode, periodic, keys[2], shape_by, name, period)

        self.scale_curves: tuple[Curve, Curve] | None = None
        if scale is not None:
            sv = np.asarray(scale[1], dtype=np.float64).reshape(-1, 2)
            self.scale_curves = (
                curve(scale, sv[:, 0], False, "scale w"),
                curve(scale, sv[:, 1], False, "scale h"),
            )
        # Rotation is periodic in value like u (period 360): the closing segment goes the
        # shorter way round, and a key may write 370 to pass over 360.
        self.rotation_curve = (
            curve(rotation, rotation[1], True, "rotation", 360.0) if rotation is not None else None
        )
        self.opacity_curve = (
            curve(opacity, opacity[1], False, "opacity") if opacity is not None else None
        )
        # Keys rotate or fade the footprint (the GL lookup needs the shaped variant).
        self.fades = fades
        self.turns = rotation is not None or opacity is not None or fades

    @overload
    def at(self, drx: float, dry: float) -> tuple[float, float]: ...
    @overload
    def at(
        self, drx: npt.ArrayLike, dry: npt.ArrayLike
    ) -> tuple[float, float] | tuple[FloatArray, FloatArray]: ...
    def at(
        self, drx: npt.ArrayLike, dry: npt.ArrayLike
    ) -> tuple[float, float] | tuple[FloatArray, FloatArray]:
        """(u, v) at relative rotation (drx, dry) in degrees; arrays broadcast."""
        if self.n == 0:
            u = np.broadcast_to(np.float64(self.fixed[0]), np.shape(dry)).copy()
            v = np.broadcast_to(np.float64(self.fixed[1]), np.shape(drx)).copy()
        else:
            u, v = self.u_curve(dry), self.v_curve(drx)
        u = np.mod(u, 1.0)
        u = np.where(u >= 1.0, 0.0, u)  # mod of a tiny negative rounds to 1.0; keep [0, 1)
        v = np.clip(v, *self.v_range)
        if np.ndim(u) == 0:
            return float(u), float(v)
        return u, v

    def min_scale(self) -> float:
        """The smallest footprint factor the path reaches (the smaller of w and h): the
        keys' own smallest, since no mode overshoots the keys; 1 without scale keys."""
        if self.scale_curves is None:
            return 1.0
        lo, hi = KEY_SCALE_RANGE
        return float(np.clip(min(c.y.min() for c in self.scale_curves), lo, hi))

    def placement(self, drx: float, dry: float) -> Placement:
        """The Placement at relative rotation (drx, dry) in degrees (scalars).

        scale is clamped to KEY_SCALE_RANGE, opacity to [0, 1], rotation wrapped to
        [-180, 180)."""
        u, v = self.at(drx, dry)
        if not self.shaped:
            return Placement(u, v)
        a = float(dry if self.shape_by == "dry" else drx)
        scale = (1.0, 1.0)
        if self.scale_curves is not None:
            lo, hi = KEY_SCALE_RANGE
            cw, ch = self.scale_curves
            scale = (float(np.clip(cw(a), lo, hi)), float(np.clip(ch(a), lo, hi)))
        rotation = 0.0
        if self.rotation_curve is not None:
            rotation = float(wrap(self.rotation_curve(a)))
        opacity = 1.0
        if self.opacity_curve is not None:
            opacity = float(np.clip(self.opacity_curve(a), 0.0, 1.0))
        return Placement(u, v, scale, rotation, opacity)
