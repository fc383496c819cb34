"""Tsuya: anime-style painted highlights, rendered headless.

The Python API (what the CLI and the service run, without either):

    import tsuya

    job = tsuya.load_job("jobs/turntable.json")            # or a dict, with base=FOLDER
    manifest = tsuya.render(job, frames=[1, 12], out="/tmp/tt")   # frame numbers, as the CLI
    png = tsuya.preview(job, frame=12, size=256)            # bytes, from a warm context
    result = tsuya.compare("a.exr", "b.exr", fail=0.02, failpercent=0.5)
    result.verdict, result.code, result.per_aov["highlight"].max_error

Frames are numbered as the CLI numbers them and as the files are named: from
`outputs.first_frame` (1 by default). Bad input raises `tsuya.errors.TsuyaError` (with
`field` and `reason`). `import tsuya` imports nothing heavy: each function loads what it
needs on first use, and `render` and `preview` share one GL context per process, kept
warm (`tsuya.rendering.engine`: calls from several threads take turns on it).
"""

from __future__ import annotations

import threading

from .version import __version__

__all__ = ["__version__", "compare", "load_job", "preview", "render"]

_lock = threading.Lock()
_warm: dict = {}  # "live": the process's warm previewer (rendering.live), made on first use

# Each function imports what it needs when first called: `import tsuya` stays light
# (no numpy, moderngl, trimesh, OpenImageIO or pydantic; tests/test_api.py checks it).


def load_job(job, base=None):
    """A validated `tsuya.spec.Job` from a job file path, a spec dict (its relative paths
    resolve against `base`, default the current folder) or a Job (returned as is)."""
    from pathlib import Path

    from .spec import Job, parse_spec
    from .spec import load_job as _load

    if isinstance(job, Job):
        return job
    if isinstance(job, dict):
        return parse_spec(job, Path(base) if base is not None else Path.cwd())
    return _load(job)


def render(job, frames=None, out=None) -> dict:
    """Render `job` (see `load_job`) to EXR/PNG frames and `manifest.json` in `out` (default
    the spec's `outputs.dir`), as `tsuya render` does. `frames`: frame numbers (`[1, 12]`),
    a range text (`"1-8,12"`), or None for all. Returns the merged manifest (a dict)."""
    from .rendering.batch import render_job
    from .sequence import pick_frames

    j = load_job(job)
    picked = pick_frames(frames, j.spec.frame_count(), j.spec.outputs.first_frame)
    return render_job(j, frames=picked, out_dir=out)


def preview(job, frame=None, size=None, format: str = "png") -> bytes:
    """One frame of `job` as PNG (8-bit) or WebP bytes, from the process's warm context
    (`tsuya.rendering.live`: a scene seen before costs one draw). `frame`: a frame number
    (default the first); `size`: None (the job's resolution), the longer side in pixels, or
    (width, height). Web back-ends make thumbnails with it without running the service."""
    from .errors import SpecError
    from .rendering.live import LiveRenderer, encode_png
    from .sequence import select
    from .spec import parse_spec

    if format not in ("png", "webp"):
        raise SpecError("format", f"must be png or webp, got {format!r}")
    j = load_job(job)
    sp = j.spec
    number = sp.outputs.first_frame if frame is None else int(frame)
    (angles,) = select(sp, [number])
    data = sp.model_dump(mode="json")
    if size is not None:
        w, h = sp.resolution
        if isinstance(size, int):
            k = size / max(w, h)
            size = (max(1, round(w * k)), max(1, round(h * k)))
        data["resolution"] = [int(v) for v in size]
    data["outputs"]["png"] = {"bits": 8}
    if data != sp.model_dump(mode="json"):
        # the job's own trust: a CLI job's paths may leave its folder
        j = parse_spec(data, j.base, sandbox=j.sandbox)
    with _lock:
        if "live" not in _warm:
            _warm["live"] = LiveRenderer()
    pixels, _ = _warm["live"].frame(j, angles)
    return encode_png(pixels, format)


def compare(a, b, *, aovs=None, pad: bool = False, flip: bool = False, **thresholds):
    """Compare two image files (EXR or PNG) as `tsuya compare` does, with idiff's
    thresholds as keywords (`fail`, `failrelative`, `failpercent`, `hardfail`,
    `allowfailures`, `warn`, `warnrelative`, `warnpercent`, `hardwarn`; idiff's defaults).
    Returns a `tsuya.farm.compare.Result`: `code` (idiff's exit code: 0 pass, 1 warning,
    2 failure, 3 size or channel mismatch), `verdict`, `stats`, `per_aov`, `per_channel`,
    `flip`, `to_json()`. A missing or unreadable file raises `tsuya.errors.ImageError`
    (`field` "a" or "b", `reason`), where `tsuya compare` exits 4."""
    from dataclasses import fields

    from .farm import compare as cmp

    known = {f.name for f in fields(cmp.Thresholds)}
    bad = sorted(set(thresholds) - known)
    if bad:
        raise TypeError(
            f"unknown threshold {', '.join(bad)}; idiff's are {', '.join(sorted(known))}"
        )
    th = cmp.Thresholds(**thresholds)
    return cmp.compare_files(a, b, th, pad=pad, aovs=aovs, flip=flip)
