"""The piece sheet of `tsuya inspect --sheet`: front, side and back views of a mesh with
each connected piece (io/pieces.py) in its own colour and numbered with its id, so a
user picks a mask by looking. A mesh with a head (humanoid bones) gets a second row, the
head close up from the same three sides, where the small pieces of a face (irises,
highlights, lashes) are big enough to number.

Each view is orthographic and framed to what it shows: the whole mesh, or the head
(`framing.framed_points(mesh, "head")`), projected onto the view's plane, so a T-pose does not
leave most of a tile empty. Each pixel is the piece its centre ray meets first where the
frame pass would draw (`Scene.piece_at`'s ray cast: alpha-cut texels and back faces of
single-sided materials let the ray through), lit by |N . V| so the shapes read.

Numbers never overlap: in each view they are placed smallest piece first, each at the
point of its visible region farthest from the region's edge, or, where that number's
box would cover one already placed, at the next best point of the region (deepest
first); a piece with no free place, or smaller than `MIN_LABEL_PX` pixels, is not
numbered in that view (its close-up or another side numbers it). A split piece
(`--split`, io/pieces.py) shows its regions instead, each numbered `PIECE.REGION` as a
mask's `regions` names them.
"""

from __future__ import annotations

import colorsys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .framing import framed_points
from .io.images import write_png
from .io.meshes import MeshData
from .io.pieces import Split
from .method.angles import rotation
from .method.frame import Camera
from .method.reference import first_surface
from .method.vectors import normalize
from .scene import material_shading
from .spec import CelSpec

MIN_LABEL_PX = 30
VIEWS = (("front", 0.0), ("side", 90.0), ("back", 180.0))
MARGIN = 1.08  # a tile frames what it shows with this much room
CANDIDATES = 400  # points of a region tried for its number, deepest first


@dataclass
class Label:
    """A piece's number as drawn: the tile (view and framing), the piece id and the box
    (x0, y0, x1, y1) it covers on the sheet."""

    tile: str
    piece: int
    box: tuple[int, int, int, int]


def piece_color(i: int) -> np.ndarray:
    """(3,) float in [0, 1]: a distinct colour per id (golden-ratio hues)."""
    h = (i * 0.618033988749895) % 1.0
    s, v = (0.55, 0.95) if i % 2 == 0 else (0.8, 0.75)
    return np.array(colorsys.hsv_to_rgb(h, s, v))


def _frame(points: np.ndarray, ry: float) -> tuple[np.ndarray, float, float]:
    """(target (3,), width, height) of `points` (n, 3) seen from (0, ry), orthographic:
    their box on the view's plane, centred."""
    rot = rotation(0.0, ry)
    right, up = rot[:, 0], rot[:, 1]
    x, y = points @ right, points @ up
    cx, cy = (x.min() + x.max()) / 2.0, (y.min() + y.max()) / 2.0
    centre = points.mean(axis=0)
    target = centre + (cx - centre @ right) * right + (cy - centre @ up) * up
    return target, float(x.max() - x.min()), float(y.max() - y.min())


def tile_size(mesh: MeshData, points: np.ndarray, ry: float, height: int) -> tuple[int, int]:
    """(width, height) in pixels of a tile `height` tall framing `points` from (0, ry)."""
    _, w, h = _frame(points, ry)
    aspect = min(max(w / max(h, 1e-12), 0.35), 1.6)  # (a flat view: the widest tile)
    return max(64, round(height * aspect)), height


def render_view(
    mesh: MeshData,
    ry: float,
    width: int,
    height: int,
    points: np.ndarray | None = None,
    face_label: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """((H, W, 3) float image, (H, W) int64 labels, -1 for none) of one view, framed to
    `points` (default: the whole mesh), orthographic: each face's piece id, or its
    `face_label` (m,) where given."""
    pos = np.asarray(mesh.drawn_positions(), np.float64)
    points = pos if points is None else points
    target, w, h = _frame(points, ry)
    reach = float(np.linalg.norm(pos - target, axis=1).max())
    cam = Camera(
        0.0,
        ry,
        target,
        2.0 * reach + 1.0,
        width,
        height,
        projection="orthographic",
        ortho_height=MARGIN * max(h, w * height / width, 1e-9),  # a point: any frame
    )
    mats, _ = mesh.material_table()
    shading = [material_shading(m, mesh, CelSpec(), "auto", "job", "none") for m in mats]
    ys, xs = np.mgrid[0:height, 0:width] + 0.5
    o, d = cam.rays(xs.ravel(), ys.ravel())
    face = first_surface(mesh, shading, o, d)
    labels = mesh.pieces.face_piece if face_label is None else face_label
    ids = np.where(face >= 0, labels[np.maximum(face, 0)], -1)
    p = np.asarray(mesh.positions, np.float64)[np.asarray(mesh.faces, np.int64)]
    ng = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    ng = normalize(ng)
    light = np.abs(np.sum(ng[np.maximum(face, 0)] * d, axis=1))
    img = np.ones((len(face), 3))
    hit = face >= 0
    palette = np.array([piece_color(i) for i in range(int(labels.max(initial=0)) + 1)])
    img[hit] = palette[ids[hit]] * (0.35 + 0.65 * light[hit, None])
    return img.reshape(height, width, 3), ids.reshape(height, width)


def _overlaps(box, boxes) -> bool:
    x0, y0, x1, y1 = box
    return any(x0 < b[2] and b[0] < x1 and y0 < b[3] and b[1] < y1 for b in boxes)


def place_labels(
    ids: np.ndarray, size_of, taken: list | None = None
) -> dict[int, tuple[int, int, tuple[int, int, int, int]]]:
    """{piece: (x, y, box)}: where each piece's number goes in a view's id image, its box
    (x0, y0, x1, y1) centred on (x, y) and sized by `size_of(piece) -> (w, h)`, no box
    overlapping another (nor those in `taken`) nor leaving the image (see the module
    docstring)."""
    from scipy.ndimage import distance_transform_edt

    h, w = ids.shape
    boxes = list(taken or [])
    regions = [(int((ids == i).sum()), int(i)) for i in np.unique(ids[ids >= 0])]
    out = {}
    for area, i in sorted(regions):
        if area < MIN_LABEL_PX:
            continue
        dist = distance_transform_edt(np.pad(ids == i, 1))[1:-1, 1:-1]
        order = np.argsort(dist, axis=None)[::-1][: min(area, CANDIDATES * 8)]
        bw, bh = size_of(i)
        for flat in order[:: max(1, len(order) // CANDIDATES)]:
            y, x = np.unravel_index(int(flat), dist.shape)
            box = (int(x) - bw // 2, int(y) - bh // 2, int(x) - bw // 2 + bw, int(y) - bh // 2 + bh)
            if box[0] < 0 or box[1] < 0 or box[2] > w or box[3] > h or _overlaps(box, boxes):
                continue
            boxes.append(box)
            out[i] = (int(x), int(y), box)
            break
    return out


def layout(mesh: MeshData) -> list[tuple[str, float, np.ndarray | None]]:
    """The sheet's tiles, row by row: (name, ry, points framed or None for the whole
    mesh): the three sides whole, and for a mesh with a head the three sides of it."""
    tiles: list[tuple[str, float, np.ndarray | None]] = [(name, ry, None) for name, ry in VIEWS]
    if "head" in mesh.bones and "hips" in mesh.bones:
        head = framed_points(mesh, "head")
        tiles += [(f"head {name}", ry, head) for name, ry in VIEWS]
    return tiles


def _labels(mesh: MeshData, splits: list[Split]) -> tuple[np.ndarray, dict[int, str]]:
    """(m,) int64 label of each face and each label's name: the piece ids, then one label
    per region of each split piece (named PIECE.REGION)."""
    label = mesh.pieces.face_piece.astype(np.int64).copy()
    names = {i: str(i) for i in range(len(mesh.pieces.pieces))}
    nxt = len(names)
    for sp in splits:
        for r in sp.regions:
            label[sp.faces[sp.label == r.id]] = nxt
            names[nxt] = f"{sp.piece}.{r.id}"
            nxt += 1
    return label, names


def write_sheet(
    mesh: MeshData, path: Path, height: int = 560, splits: Sequence[Split] = ()
) -> tuple[Path, list[Label]]:
    """Write the piece sheet of `mesh` as a PNG (atomically), split pieces by their
    regions; returns the path and the labels drawn."""
    from PIL import Image, ImageDraw, ImageFont

    face_label, names = _labels(mesh, list(splits))
    try:
        font = ImageFont.load_default(size=14)
    except TypeError:  # Pillow < 10.1
        font = ImageFont.load_default()
    pos = np.asarray(mesh.drawn_positions(), np.float64)
    tiles = layout(mesh)
    rows = [tiles[k : k + len(VIEWS)] for k in range(0, len(tiles), len(VIEWS))]
    sizes = [[tile_size(mesh, pos if p is None else p, ry, height) for _, ry, p in r] for r in rows]
    head, cap = 28, 20
    width = max(sum(w for w, _ in r) for r in sizes)
    sheet = Image.new("RGB", (width, head + len(rows) * (height + cap)), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    title = f"{Path(mesh.source).name}: {len(mesh.pieces.pieces)} pieces"
    draw.text((6, 6), title, fill=(0, 0, 0), font=font)

    def size_of(i: int) -> tuple[int, int]:
        x0, y0, x1, y1 = draw.textbbox((0, 0), names[i], font=font, stroke_width=2)
        return int(x1 - x0) + 2, int(y1 - y0) + 2  # whole pixels, typed float by Pillow

    labels = []
    for r, (row, row_sizes) in enumerate(zip(rows, sizes)):
        x0, y0 = 0, head + r * (height + cap)
        for (name, ry, points), (w, h) in zip(row, row_sizes):
            img, ids = render_view(mesh, ry, w, h, points, face_label)
            tile = Image.fromarray(np.round(np.clip(img, 0, 1) * 255).astype(np.uint8), "RGB")
            sheet.paste(tile, (x0, y0 + cap))
            draw.text((x0 + 6, y0 + 3), name, fill=(0, 0, 0), font=font)
            for i, (x, y, box) in place_labels(ids, size_of).items():
                draw.text(
                    (x0 + x, y0 + cap + y),
                    names[i],
                    fill=(255, 255, 255),
                    font=font,
                    anchor="mm",
                    stroke_width=2,
                    stroke_fill=(0, 0, 0),
                )
                b = (box[0] + x0, box[1] + y0 + cap, box[2] + x0, box[3] + y0 + cap)
                labels.append(Label(name, i, b))
            x0 += w

    write_png(path, np.asarray(sheet, dtype=np.uint8))
    return Path(path), labels
