"""Pictures for people: a contact sheet of a job's frames and a key-space map.

* `contact_sheet`: the rendered frames in a grid, each labelled with its frame number and
  its view and light angles (from the manifest).
* `key_map`: for each highlight layer, u and v over the Δrx × Δry plane (u follows Δry,
  v follows Δrx), the keys marked, and the job's highlight path (one point per frame,
  joined in frame order) drawn on it.
* `assemble`: what a farm runs after the last chunk: the merged manifest must hold every
  frame with its files (or every frame the farm was asked for), then both pictures are
  written next to it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..errors import RenderError, SpecError
from ..io.color import to_srgb8
from ..io.images import read_image
from ..method.angles import relative
from ..scene import build_scene
from ..sequence import frames as job_frames
from ..spec import Job

SHEET = "contact_sheet.png"
KEYMAP = "keymap.png"


def _thumb(out: Path, rec: dict) -> np.ndarray:
    """The frame as 8-bit sRGB RGB over a dark grey, from its PNG or its EXR beauty."""

    files = rec.get("files", {})
    name = files.get("png") or files.get("exr")
    img = read_image(out / name, field="frame")  # linear, premultiplied RGBA
    rgb = img[..., :3] + 0.02 * (1.0 - img[..., 3:4])  # over a dark grey
    return to_srgb8(rgb)


def contact_sheet(
    manifest: dict, out: Path, dest: Path, thumb: int = 160, columns: int | None = None
) -> Path:
    """Write the frames of `manifest` (files in `out`) as a labelled grid to `dest`."""
    from PIL import Image, ImageDraw, ImageFont

    recs = [r for r in manifest["frames"] if r.get("files")]
    if not recs:
        raise RenderError("assemble", f"no frames with files in the manifest of {out}")
    cols = columns or min(len(recs), max(1, math.ceil(math.sqrt(len(recs) * 1.5))))
    rows = math.ceil(len(recs) / cols)
    w, h = manifest["job"]["resolution"]
    s = thumb / max(w, h)
    tw, th = max(1, round(w * s)), max(1, round(h * s))
    label_h = 30
    title_h = 26
    sheet = Image.new("RGB", (cols * tw, title_h + rows * (th + label_h)), (24, 24, 28))
    draw = ImageDraw.Draw(sheet)
    try:
        font = ImageFont.load_default(size=11)
        tfont = ImageFont.load_default(size=14)
    except TypeError:  # Pillow < 10.1
        font = tfont = ImageFont.load_default()
    job = manifest["job"]
    draw.text(
        (6, 5),
        f"{job.get('name', '')}: {len(recs)} frames, {w}x{h}, {manifest.get('fingerprint', '')}",
        fill=(230, 230, 230),
        font=tfont,
    )
    for i, r in enumerate(recs):
        x0, y0 = (i % cols) * tw, title_h + (i // cols) * (th + label_h)
        im = Image.fromarray(_thumb(out, r)).resize((tw, th), Image.Resampling.LANCZOS)
        sheet.paste(im, (x0, y0))
        v, lt = r["view"], r["light"]
        draw.text(
            (x0 + 3, y0 + th + 2),
            f"#{r['frame']}  view {v[0]:.0f},{v[1]:.0f}",
            fill=(235, 235, 235),
            font=font,
        )
        draw.text(
            (x0 + 3, y0 + th + 15),
            f"light {lt[0]:.0f},{lt[1]:.0f}  rel {r['relative'][0]:.0f},{r['relative'][1]:.0f}",
            fill=(170, 170, 180),
            font=font,
        )
    dest.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(dest, optimize=True)
    return dest


def key_map(job: Job, dest: Path, n: int = 181) -> Path:
    """Write the key-space map of every highlight layer of `job` to `dest`. A layer with
    aimed keys shows their solved (u, v); a pinned layer its keys' offset from the pin
    (du, dv), which the pin's per-frame solve adds to."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sp = job.spec
    layers = list(enumerate(sp.highlights))
    fr = job_frames(sp)
    rel = np.array([relative(f.view, f.light) for f in fr], dtype=np.float64)  # (drx, dry)
    a = np.linspace(-180.0, 180.0, n)
    dry, drx = np.meshgrid(a, a)  # x: Δry, y: Δrx
    fig, axes = plt.subplots(
        len(layers), 2, figsize=(9.0, 3.9 * len(layers)), squeeze=False, constrained_layout=True
    )
    if any(p is None for p in job.paths):  # aimed keys or pins: solved against the mesh
        paths = build_scene(job).paths
    else:
        paths = [p for p in job.paths if p is not None]
    for row, (i, h) in enumerate(layers):
        path = paths[i]
        u, v = path.at(drx, dry)
        if h.pin is not None:
            u = (u + 0.5) % 1.0 - 0.5  # an offset: about 0, not modulo 1
        kf = job.keys[i]
        keys = (
            np.array([relative((k.view.rx, k.view.ry), (k.light.rx, k.light.ry)) for k in kf.keys])
            if kf is not None and kf.keys
            else np.zeros((0, 2))
        )
        names = ("du", "dv") if h.pin is not None else ("u", "v")
        for col, (val, name) in enumerate(zip((u, v), names)):
            ax = axes[row][col]
            lo, hi = float(np.min(val)), float(np.max(val))
            if hi - lo < 0.02:  # a constant (or nearly) coordinate: a readable scale around it
                lo, hi = (lo + hi) / 2 - 0.01, (lo + hi) / 2 + 0.01
            im = ax.imshow(
                val,
                origin="lower",
                extent=(-180, 180, -180, 180),
                cmap="viridis",
                vmin=lo,
                vmax=hi,
                aspect="equal",
                interpolation="nearest",
            )
            cb = fig.colorbar(im, ax=ax, shrink=0.85, label=name)
            cb.formatter.set_useOffset(False)  # type: ignore[attr-defined]  # a ScalarFormatter
            cb.update_ticks()
            if len(keys):
                ax.scatter(
                    keys[:, 1],
                    keys[:, 0],
                    s=46,
                    marker="D",
                    facecolor="white",
                    edgecolor="black",
                    linewidth=1.0,
                    zorder=3,
                    label="keys",
                )
            # the job's path: split where it wraps around ±180 so no line crosses the map
            pts = rel[:, ::-1]
            breaks = np.where(np.any(np.abs(np.diff(pts, axis=0)) > 180.0, axis=1))[0] + 1
            for seg in np.split(pts, breaks):
                ax.plot(seg[:, 0], seg[:, 1], "-", color="#ff3b6b", linewidth=1.8, zorder=4)
            ax.scatter(pts[:, 0], pts[:, 1], s=10, color="#ff3b6b", zorder=5, label="frames")
            ax.scatter(
                pts[:1, 0], pts[:1, 1], s=40, facecolor="none", edgecolor="#ff3b6b", zorder=5
            )
            ax.set_xlim(-180, 180)
            ax.set_ylim(-180, 180)
            ax.set_xticks(range(-180, 181, 90))
            ax.set_yticks(range(-180, 181, 90))
            ax.set_xlabel("Δry = ry_L − ry_V (°)")
            ax.set_ylabel("Δrx = rx_L − rx_V (°)")
            ax.set_title(
                f"{h.name or f'layer {i}'}: {name}{' from its pin' if h.pin else ''} "
                f"({kf.interpolation if kf else 'fixed'}, {len(keys)} keys)"
            )
            if row == 0 and col == 0:
                ax.legend(loc="lower left", fontsize=7, framealpha=0.8)
    fig.suptitle(f"{sp.name}: key space, path of {len(fr)} frames")
    dest.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(dest, dpi=80)
    plt.close(fig)
    return dest


def missing_frames(
    job: Job, manifest: dict, out: Path, frames: list[int] | None = None
) -> list[int]:
    """Frame numbers of the job (or of `frames`, numbers) that the manifest lacks, or
    whose files are not in `out`."""
    first = job.spec.outputs.first_frame
    want = set(frames) if frames is not None else {first + i for i in range(job.spec.frame_count())}
    have = {
        r["frame"]
        for r in manifest.get("frames", [])
        if r.get("files") and all((out / f).is_file() for f in r["files"].values())
    }
    return sorted(want - have)


def _ranges(ns: list[int]) -> str:
    out, i = [], 0
    while i < len(ns):
        j = i
        while j + 1 < len(ns) and ns[j + 1] == ns[j] + 1:
            j += 1
        out.append(str(ns[i]) if i == j else f"{ns[i]}-{ns[j]}")
        i = j + 1
    return ",".join(out)


def assemble(
    job: Job,
    out_dir: str | Path | None = None,
    require_complete: bool = True,
    frames: list[int] | None = None,
) -> list[Path]:
    """Check the merged manifest (every frame, or the frame numbers `frames`, with its
    files present) and write the contact sheet (of those frames) and key map into the
    output folder. Returns the written paths."""
    out = job.out_dir(out_dir)
    try:
        manifest = json.loads((out / "manifest.json").read_text())
    except FileNotFoundError:
        raise RenderError(
            "assemble", f"no manifest.json in {out}: nothing was rendered there"
        ) from None
    except ValueError as e:
        raise RenderError("assemble", f"{out / 'manifest.json'} is not valid JSON: {e}") from None
    if manifest.get("job") != json.loads(job.spec.model_dump_json()):
        raise SpecError("assemble", f"the manifest in {out} is of another job")
    if require_complete:
        miss = missing_frames(job, manifest, out, frames)
        if miss:
            raise RenderError("assemble", f"{len(miss)} frames missing from {out}: {_ranges(miss)}")
    if frames is not None:
        keep = set(frames)
        manifest = {**manifest, "frames": [r for r in manifest["frames"] if r["frame"] in keep]}
    return [contact_sheet(manifest, out, out / SHEET), key_map(job, out / KEYMAP)]
