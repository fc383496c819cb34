"""Pure: the tiles a supersampled frame is shaded in.

A frame with a resolve pass (SSAA or MSAA) is shaded tile by tile into targets of at most
TILE samples a side (a 4096² SSAA 4 frame would need 16384² targets: past what llvmpipe
allocates, and some 3 GB of them), each tile resolved into the full-size output before
the next is drawn. A tile is drawn with the frame's own projection followed by `clip`,
the window-to-tile map on clip coordinates, so its samples lie exactly where the whole
frame's would; a frame that fits in one tile is drawn as before (`clip` is the identity).
Rectangles are (x, y, w, h) in output pixels, y the readback array's row (GL's window
row under the y-flipped projection).
"""

from __future__ import annotations

import math

Rect = tuple[int, int, int, int]

TILE = 4096  # shading samples per side of a target at most (times the MSAA samples' side)


def tile_px(ssaa: int, msaa: int, limit: int = TILE) -> int:
    """Output pixels per side of a tile: `limit` samples over the SSAA factor, and over
    the side of an MSAA pixel's samples (ceil sqrt: 2 for 2 and 4, 3 for 8)."""
    side = max(1, math.ceil(math.sqrt(msaa))) if msaa > 1 else 1
    return max(1, limit // (max(ssaa, 1) * side))


def split(rect: Rect, size: int) -> list[Rect]:
    """`rect` cut into tiles of at most `size` pixels a side, row by row from its
    origin."""
    x, y, w, h = rect
    return [
        (x + i, y + j, min(size, w - i), min(size, h - j))
        for j in range(0, h, size)
        for i in range(0, w, size)
    ]


def clip(tile: Rect, width: int, height: int) -> tuple[float, float, float, float]:
    """(sx, sy, ox, oy): the map from the frame's clip coordinates to the tile's,
    xy' = xy * s + o * w, that takes the window rectangle `tile` of a width x height frame
    to the tile's whole viewport. The identity for the whole frame."""
    x, y, w, h = tile
    return (width / w, height / h, (width - 2 * x - w) / w, (height - 2 * y - h) / h)
