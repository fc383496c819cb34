"""The piece sheet of `tsuya inspect --sheet`: front, side and back views of a mesh with
each connected piece (io/pieces.py) in its own colour and numbered with its id, so a
user picks a mask by looking.

Each pixel is the piece its centre ray meets first where the frame pass would draw
(`Scene.piece_at`'s ray cast: alpha-cut texels and back faces of single-sided materials
let the ray through), lit by |N . V| so the shapes read. A piece's number sits at the
point of its visible region farthest from the region's edge; pieces smaller than
`MIN_LABEL_PX` pixels in a view are not numbered there. A split piece (`--split`,
io/pieces.py) shows its regions instead, each numbered `PIECE.REGION` as a mask's
`regions` names them.
"""

from __future__ import annotations

import colorsys
from pathlib import Path

import numpy as np

from .framing import fit
from .io.meshes import MeshData
from .io.pieces import Split
from .method.frame import Camera
from .method.reference import first_surface
from .scene import material_shading
from .spec import CelSpec

MIN_LABEL_PX = 30
VIEWS = (("front", 0.0), ("side", 90.0), ("back", 180.0))


def piece_color(i: int) -> np.ndarray:
    """(3,) float in [0, 1]: a distinct colour per id (golden-ratio hues)."""
    h = (i * 0.618033988749895) % 1.0
    s, v = (0.55, 0.95) if i % 2 == 0 else (0.8, 0.75)
    return np.array(colorsys.hsv_to_rgb(h, s, v))


def render_view(
    mesh: MeshData, ry: float, width: int, height: int, face_label: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """((H, W, 3) float image, (H, W) int64 labels, -1 for none) of one view: each face's
    piece id, or its `face_label` (m,) where given."""
    f = fit(mesh, "full")
    cam = Camera(0.0, ry, f.target, 1.0, width, height, fov=30.0)
    half = np.radians(cam.fov) / 2.0
    cam.distance = 1.1 * f.radius / np.sin(min(half, np.arctan(np.tan(half) * width / height)))
    mats, _ = mesh.material_table()
    shading = [material_shading(m, mesh, CelSpec(), "auto", "job", "none") for m in mats]
    ys, xs = np.mgrid[0:height, 0:width] + 0.5
    o, d = cam.rays(xs.ravel(), ys.ravel())
    face = first_surface(mesh, shading, o, d)
    labels = mesh.pieces.face_piece if face_label is None else face_label
    ids = np.where(face >= 0, labels[np.maximum(face, 0)], -1)
    p = np.asarray(mesh.positions, np.float64)[np.asarray(mesh.faces, np.int64)]
    ng = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    ng /= np.maximum(np.linalg.norm(ng, axis=1, keepdims=True), 1e-300)
    light = np.abs(np.sum(ng[np.maximum(face, 0)] * d, axis=1))
    img = np.ones((len(face), 3))
    hit = face >= 0
    palette = np.array([piece_color(i) for i in range(int(labels.max(initial=0)) + 1)])
    img[hit] = palette[ids[hit]] * (0.35 + 0.65 * light[hit, None])
    return img.reshape(height, width, 3), ids.reshape(height, width)


def _label_points(ids: np.ndarray) -> dict[int, tuple[int, int]]:
    from scipy.ndimage import distance_transform_edt

    out = {}
    for i in np.unique(ids[ids >= 0]):
        region = ids == i
        if region.sum() < MIN_LABEL_PX:
            continue
        dist = distance_transform_edt(np.pad(region, 1))[1:-1, 1:-1]
        y, x = np.unravel_index(int(np.argmax(dist)), dist.shape)
        out[int(i)] = (int(x), int(y))
    return out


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


def write_sheet(mesh: MeshData, path: Path, height: int = 720, splits: list[Split] = ()) -> Path:
    """Write the three-view piece sheet of `mesh` as a PNG (atomically), split pieces by
    their regions; returns the path."""
    face_label, names = _labels(mesh, list(splits))
    from PIL import Image, ImageDraw, ImageFont

    lo, hi = mesh.bounds()
    ext = hi - lo
    aspect = max(ext[0], ext[2]) / max(ext[1], 1e-12)
    width = int(np.clip(round(height * min(max(aspect, 0.4), 1.5)), 64, 2 * height))
    head = 28
    sheet = Image.new("RGB", (3 * width, height + head), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    try:
        font = ImageFont.load_default(size=14)
    except TypeError:  # Pillow < 10.1
        font = ImageFont.load_default()
    title = f"{Path(mesh.source).name}: {len(mesh.pieces.pieces)} pieces"
    draw.text((6, 6), title, fill=(0, 0, 0), font=font)
    for k, (name, ry) in enumerate(VIEWS):
        img, ids = render_view(mesh, ry, width, height, face_label)
        tile = Image.fromarray(np.round(np.clip(img, 0, 1) * 255).astype(np.uint8), "RGB")
        sheet.paste(tile, (k * width, head))
        draw.text((k * width + 6, head + 4), name, fill=(0, 0, 0), font=font)
        for i, (x, y) in _label_points(ids).items():
            draw.text(
                (k * width + x, head + y),
                names[i],
                fill=(255, 255, 255),
                font=font,
                anchor="mm",
                stroke_width=2,
                stroke_fill=(0, 0, 0),
            )
    from .io.images import write_png

    write_png(path, np.asarray(sheet, dtype=np.uint8))
    return Path(path)
