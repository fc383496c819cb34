"""The Pareto front of the bench's rows: the points no other point beats on both time
and error."""

from __future__ import annotations


def pareto(rows: list[dict], x="frame_ms", y="p999_int") -> set[int]:
    """Indices (into rows) of the points no other point beats on both x and y."""
    pts = [
        (r[x], r[y], i) for i, r in enumerate(rows) if r.get(x) is not None and r.get(y) is not None
    ]
    front, best = set(), float("inf")
    for _xv, yv, i in sorted(pts):
        if yv < best:
            front.add(i)
            best = yv
    return front
