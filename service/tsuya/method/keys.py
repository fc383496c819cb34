"""Key interpolation: highlight position (u, v) from the relative light/view rotation.

Two curves over a periodic angle domain (period 360 degrees):
`u(dry)` from the pairs (dry_k, u_k) and `v(drx)` from (drx_k, v_k).
Modes: `step` (hold the last key, cyclically), `linear`, `smooth` (periodic
monotone cubic Hermite with Fritsch-Carlson/Butland tangents, the PCHIP rule: no
overshoot). u is periodic in value (taken modulo 1; the closing segment goes to
`u_first + round(u_last - u_first)`); v is clamped to `v_range`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..constants import ANGLE_EPS, VALUE_EPS
from .angles import wrap

MODES = ("step", "linear", "smooth")


class KeyConflict(ValueError):
    """Two keys at the same angle with different values; `.labels` names both."""

    def __init__(self, message: str, labels: tuple[str, str]):
        super().__init__(message)
        self.labels = labels


class Curve:
    """One periodic key curve y(angle).

    x: (n,) key angles in degrees (any range; taken modulo 360).
    y: (n,) key values. periodic_value: y is a position modulo 1 (u).
    labels: (n,) names for error messages (e.g. "keys[3]").
    """

    def __init__(
        self,
        x: Sequence[float],
        y: Sequence[float],
        mode: str = "smooth",
        periodic_value: bool = False,
        labels: Sequence[str] | None = None,
        angle_name: str = "angle",
        value_name: str = "value",
    ):
        if mode not in MODES:
            raise ValueError(f"interpolation must be one of {', '.join(MODES)}, not {mode!r}")
        x = np.asarray(x, dtype=np.float64).reshape(-1)
        y = np.asarray(y, dtype=np.float64).reshape(-1)
        if x.shape != y.shape:
            raise ValueError("angles and values differ in length")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            raise ValueError("key angles and values must be finite")
        x = wrap(x)
        labels = list(labels) if labels is not None else [f"keys[{i}]" for i in range(len(x))]
        order = np.argsort(x, kind="stable")
        x, y = x[order], y[order]
        labels = [labels[i] for i in order]
        self.mode = mode
        self.periodic_value = periodic_value
        self.x, self.y = self._merge(x, y, labels, angle_name, value_name)
        self._prepare()

    @staticmethod
    def _merge(x, y, labels, angle_name, value_name):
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

    def _prepare(self):
        n = len(self.x)
        if n < 2:
            return
        close = self.y[0] + (np.round(self.y[-1] - self.y[0]) if self.periodic_value else 0.0)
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

    def __call__(self, a):
        """Value(s) at angle(s) `a` (degrees). u is returned modulo 1 by the caller."""
        a = np.asarray(a, dtype=np.float64)
        n = len(self.x)
        if n == 0:
            raise ValueError("a curve with no keys has no value")
        if n == 1:
            return np.full(a.shape, self.y[0]) if a.ndim else float(self.y[0])
        t = wrap(a)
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


class HighlightPath:
    """Highlight position (u, v) as a function of the relative rotation (drx, dry).

    Keys: dry (n,), u (n,), drx (n,), v (n,), all from the same key records.
    No keys: `fixed`. One key: constant. v is clamped to v_range; u is modulo 1.
    """

    def __init__(
        self,
        dry,
        u,
        drx,
        v,
        mode: str = "smooth",
        v_range: tuple[float, float] = (0.0, 1.0),
        fixed: tuple[float, float] = (0.5, 0.5),
        labels: Sequence[str] | None = None,
    ):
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

    def at(self, drx, dry):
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
