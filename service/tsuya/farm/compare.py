"""`tsuya compare A B`: image comparison with the thresholds and exit codes of OpenImageIO's
`idiff`, per channel and per AOV, a diff image, and NVIDIA FLIP as a perceptual metric.

idiff's semantics, reproduced here (checked against idiff 2.4 in tests/test_compare.py):

* Both images are read as float: integer files normalized to 0..1 *as stored* (sRGB-encoded
  values, no colour conversion); a PNG with alpha is premultiplied the way OpenImageIO 2.4
  reads it (in the integer type, truncating: `floor(c * a / max)`); EXR as stored.
* For every pixel and channel the error is `|a - b|`. A **pixel** counts as a warning
  when any channel's error is over `--warn` (and its relative error, error / mean(|a|, |b|),
  over `--warnrelative`), as a failure when any is over `--fail` (and `--failrelative`).
  "Over" is strictly greater. Percentages are of the pixels of the first image
  (width x height), not of channel values.
* The verdict: PASS when the failing pixels are at most `--allowfailures` (0 by default,
  so *no failing pixel is always a PASS*, whatever the warnings: idiff's own rule);
  else FAILURE when they are over `--failpercent` % or the largest error is over
  `--hardfail`; else WARNING when the warning pixels are over `--warnpercent` % or the
  largest error is over `--hardwarn`; else PASS. So a WARNING needs some failing pixels,
  fewer than `--failpercent` allows.
* Exit codes: 0 PASS, 1 WARNING, 2 FAILURE, 3 size or channel mismatch, 4 file error
  (missing, unreadable). Over a sequence the exit code is the worst of its frames.

Where this differs from idiff 2.4, on purpose:

* Images of different sizes or channel sets are a mismatch (exit 3), as the exit code's
  name says. idiff 2.x instead compares over the union of the two data windows with
  missing pixels and channels black (so a black border "passes"); `--pad` does that.
* A NaN or Inf against a finite value counts as a failing pixel (idiff only records an
  infinite max error and may PASS it). tsuya never writes NaN; this only matters for
  foreign files.

Beyond idiff: per-channel and per-AOV results (EXR channels `diffuse.R` ... group into
AOVs by prefix, `R,G,B,A` are `beauty`), `--aov` to compare only some AOVs, `--diff` to
write |a - b| x `--scale`, `--flip` for the mean FLIP error of the beauty (LDR for PNG,
HDR for EXR) and `--flipfail` to fail above a mean FLIP.
"""

from __future__ import annotations

import glob
import json
import math
import os
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..constants import COMPARE_FAIL, COMPARE_WARN, HALF_MAX

PASS, WARN, FAIL, MISMATCH, FILE_ERROR = 0, 1, 2, 3, 4
VERDICTS = {
    PASS: "PASS",
    WARN: "WARNING",
    FAIL: "FAILURE",
    MISMATCH: "MISMATCH",
    FILE_ERROR: "FILE ERROR",
}
IMAGE_EXTS = (".exr", ".png")


class CompareFileError(Exception):
    """An input image cannot be found or read (exit 4)."""


@dataclass(frozen=True)
class Thresholds:
    """idiff's options, with idiff's defaults."""

    fail: float = COMPARE_FAIL
    failrelative: float = 0.0
    failpercent: float = 0.0
    hardfail: float = math.inf
    allowfailures: int = 0
    warn: float = COMPARE_WARN
    warnrelative: float = 0.0
    warnpercent: float = 0.0
    hardwarn: float = math.inf

    def idiff_args(self) -> list[str]:
        """The same thresholds as idiff command-line options."""
        out = []
        for k, v in asdict(self).items():
            if k != "allowfailures" and v != getattr(Thresholds, k):
                out += [f"-{k}", repr(float(v))]
        if self.allowfailures:
            out += ["-allowfailures", str(self.allowfailures)]
        return out


@dataclass
class Stats:
    """Error statistics of a set of channels."""

    max_error: float = 0.0
    max_at: tuple[int, int] | None = None  # (x, y)
    max_channel: str | None = None
    mean_error: float = 0.0
    rms_error: float = 0.0
    nfail: int = 0  # pixels with any channel over --fail
    nwarn: int = 0  # pixels with any channel over --warn
    npels: int = 0
    verdict: int = PASS

    @property
    def fail_percent(self) -> float:
        return 100.0 * self.nfail / max(self.npels, 1)

    @property
    def warn_percent(self) -> float:
        return 100.0 * self.nwarn / max(self.npels, 1)


@dataclass
class Result:
    """One pair of images compared."""

    a: str
    b: str
    code: int
    message: str = ""
    channels: list[str] = field(default_factory=list)
    size: tuple[int, int] | None = None  # (width, height)
    stats: Stats | None = None
    per_channel: dict[str, Stats] = field(default_factory=dict)
    per_aov: dict[str, Stats] = field(default_factory=dict)
    flip: float | None = None

    @property
    def verdict(self) -> str:
        return VERDICTS[self.code]

    def to_json(self) -> dict:
        def st(s: Stats | None):
            if s is None:
                return None
            d = asdict(s)
            d["verdict"] = VERDICTS[s.verdict]
            d["max_error"] = _finite(s.max_error)
            return d

        return {
            "a": self.a,
            "b": self.b,
            "verdict": self.verdict,
            "code": self.code,
            "message": self.message,
            "channels": self.channels,
            "size": list(self.size) if self.size else None,
            "stats": st(self.stats),
            "per_channel": {k: st(v) for k, v in self.per_channel.items()},
            "per_aov": {k: st(v) for k, v in self.per_aov.items()},
            "flip": self.flip,
        }


def _finite(x: float):
    return x if math.isfinite(x) else str(x)


# ----------------------------------------------------------------------------- reading


@dataclass
class Image:
    path: Path
    pixels: np.ndarray  # (H, W, C) float32, as idiff sees them
    channels: list[str]
    format_name: str


def read(path: str | Path) -> Image:
    """Read an image the way idiff 2.4 does (see the module docstring)."""
    import OpenImageIO as oiio

    path = Path(path)
    if not path.is_file():
        raise CompareFileError(f"cannot read {path}: file not found")
    cfg = oiio.ImageSpec()
    cfg.attribute("oiio:UnassociatedAlpha", 1)
    inp = oiio.ImageInput.open(str(path), cfg)
    if inp is None:
        raise CompareFileError(f"cannot read {path}: {' '.join(oiio.geterror().split())}")
    try:
        spec = inp.spec()
        fmt_name = inp.format_name()
        names = list(spec.channelnames)
        basetype = str(spec.format)
        alpha = int(spec.alpha_channel)
        px = inp.read_image(0, 0, 0, spec.nchannels, "float")
        if px is None:
            raise CompareFileError(f"cannot read {path}: {' '.join(inp.geterror().split())}")
        px = np.asarray(px, dtype=np.float32)
        if px.ndim == 2:
            px = px[:, :, None]
        if fmt_name == "png" and 0 <= alpha < px.shape[2] and basetype in ("uint8", "uint16"):
            # OpenImageIO 2.4 (idiff) associates PNG alpha in the integer type, truncating.
            top = 255.0 if basetype == "uint8" else 65535.0
            codes = np.round(px.astype(np.float64) * top)
            a = codes[:, :, alpha : alpha + 1]
            assoc = np.floor(codes * a / top)
            assoc[:, :, alpha] = codes[:, :, alpha]
            px = (assoc / top).astype(np.float32)
    finally:
        inp.close()
    return Image(path, px, names, fmt_name)


# ----------------------------------------------------------------------------- comparing


def aov_of(channel: str) -> str:
    """AOV a channel belongs to: `diffuse.R` -> diffuse, `R` -> beauty, `Z` -> Z."""
    if "." in channel:
        return channel.rsplit(".", 1)[0]
    return "beauty" if channel in ("R", "G", "B", "A", "Y") else channel


def _errors(a: np.ndarray, b: np.ndarray, th: Thresholds):
    """Per value error, and per value over-fail / over-warn flags (idiff's compare_value)."""
    err = np.abs(a - b).astype(np.float64)  # the subtraction in float, as idiff
    fa, fb = np.isfinite(a), np.isfinite(b)
    both = fa & fb
    same_special = (~both) & (np.isnan(a) == np.isnan(b)) & (np.isinf(a) == np.isinf(b))
    err = np.where(both, err, np.where(same_special, 0.0, np.inf))
    mean_abs = 0.5 * (np.abs(a.astype(np.float64)) + np.abs(b.astype(np.float64)))
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.where(both & (mean_abs > 0), err / np.where(mean_abs > 0, mean_abs, 1.0), 0.0)
    rel = np.where(both, rel, np.where(same_special, 0.0, np.inf))
    f32 = lambda x: float(np.float32(x))
    over_fail = (err > f32(th.fail)) & (rel > f32(th.failrelative))
    over_warn = (err > f32(th.warn)) & (rel > f32(th.warnrelative))
    return err, over_fail, over_warn


def _verdict(nfail: int, nwarn: int, max_error: float, npels: int, th: Thresholds) -> int:
    limit_fail = float(np.float32(th.failpercent)) / 100.0 * npels
    limit_warn = float(np.float32(th.warnpercent)) / 100.0 * npels
    if nfail <= th.allowfailures:
        return PASS
    if nfail > limit_fail or max_error > float(np.float32(th.hardfail)):
        return FAIL
    if nwarn > limit_warn or max_error > float(np.float32(th.hardwarn)):
        return WARN
    return PASS


def _stats(err, over_fail, over_warn, names, npels, th) -> Stats:
    s = Stats(npels=npels)
    s.nfail = int(over_fail.any(axis=2).sum())
    s.nwarn = int(over_warn.any(axis=2).sum())
    if err.size:
        i = int(np.argmax(err))
        y, x, c = np.unravel_index(i, err.shape)
        s.max_error = float(err.flat[i])
        if s.max_error > 0:
            s.max_at, s.max_channel = (int(x), int(y)), names[c]
        finite = np.where(np.isfinite(err), err, 0.0)
        s.mean_error = float(finite.mean())
        s.rms_error = float(np.sqrt((finite**2).mean()))
    s.verdict = _verdict(s.nfail, s.nwarn, s.max_error, npels, th)
    return s


def _pad(a: np.ndarray, shape) -> np.ndarray:
    out = np.zeros(shape, np.float32)
    out[: a.shape[0], : a.shape[1], : a.shape[2]] = a
    return out


def compare_images(
    ia: Image,
    ib: Image,
    th: Thresholds = Thresholds(),
    *,
    pad: bool = False,
    aovs: list[str] | None = None,
    flip: bool = False,
) -> Result:
    """Compare two images already read."""
    a, b = ia.pixels, ib.pixels
    res = Result(
        str(ia.path), str(ib.path), PASS, channels=list(ia.channels), size=(a.shape[1], a.shape[0])
    )
    npels = a.shape[0] * a.shape[1] or 1
    if a.shape != b.shape or ia.channels != ib.channels:
        if not pad:
            why = []
            if a.shape[:2] != b.shape[:2]:
                why.append(f"size {a.shape[1]}x{a.shape[0]} vs {b.shape[1]}x{b.shape[0]}")
            if ia.channels != ib.channels:
                why.append(f"channels {','.join(ia.channels)} vs {','.join(ib.channels)}")
            res.code, res.message = MISMATCH, "; ".join(why)
            return res
        shape = (
            max(a.shape[0], b.shape[0]),
            max(a.shape[1], b.shape[1]),
            max(a.shape[2], b.shape[2]),
        )
        a, b = _pad(a, shape), _pad(b, shape)
        names = ia.channels if len(ia.channels) >= len(ib.channels) else ib.channels
    else:
        names = ia.channels
    sel = list(range(len(names)))
    if aovs:
        sel = [i for i, n in enumerate(names) if aov_of(n) in aovs]
        missing = sorted(set(aovs) - {aov_of(n) for n in names})
        if missing:
            res.code, res.message = MISMATCH, f"no AOV {', '.join(missing)} in the images"
            return res
    names_sel = [names[i] for i in sel]
    err, of, ow = _errors(a[..., sel], b[..., sel], th)
    res.stats = _stats(err, of, ow, names_sel, npels, th)
    for j, n in enumerate(names_sel):
        res.per_channel[n] = _stats(
            err[..., j : j + 1], of[..., j : j + 1], ow[..., j : j + 1], [n], npels, th
        )
    groups: dict[str, list[int]] = {}
    for j, n in enumerate(names_sel):
        groups.setdefault(aov_of(n), []).append(j)
    for g, idx in groups.items():
        res.per_aov[g] = _stats(
            err[..., idx], of[..., idx], ow[..., idx], [names_sel[i] for i in idx], npels, th
        )
    res.code = res.stats.verdict
    if flip:
        res.flip = flip_error(ia, ib)
    return res


def _rgb(img: Image) -> np.ndarray:
    idx = [img.channels.index(c) for c in ("R", "G", "B") if c in img.channels]
    px = img.pixels[..., idx] if len(idx) == 3 else np.repeat(img.pixels[..., :1], 3, axis=2)
    return np.ascontiguousarray(np.nan_to_num(px, nan=0.0, posinf=0.0), dtype=np.float32)


def flip_error(ia: Image, ib: Image) -> float:
    """Mean FLIP error of the beauty RGB: LDR (sRGB values) for PNG, HDR (linear) for EXR."""
    import flip_evaluator as flip

    hdr = ia.format_name == "openexr"
    ref, test = _rgb(ia), _rgb(ib)
    if hdr:
        ref, test = np.maximum(ref, 0.0), np.maximum(test, 0.0)
    else:
        ref, test = np.clip(ref, 0.0, 1.0), np.clip(test, 0.0, 1.0)
    _, mean, _ = flip.evaluate(
        ref,
        test,
        "HDR" if hdr else "LDR",
        inputsRGB=not hdr,
        applyMagma=False,
        computeMeanError=True,
    )
    return float(mean)


def write_diff(path: Path, ia: Image, ib: Image, scale: float = 1.0) -> None:
    """|a - b| x scale: an EXR keeps every channel (float); a PNG shows the RGB channels
    (or the largest error over all channels, grey), 8 bit, clipped to 0..1."""
    from ..io.images import write_exr, write_png

    a, b = ia.pixels, ib.pixels
    if a.shape != b.shape:
        shape = tuple(max(x, y) for x, y in zip(a.shape, b.shape))
        a, b = _pad(a, shape), _pad(b, shape)
    d = np.nan_to_num(np.abs(a - b) * np.float32(scale), nan=0.0, posinf=HALF_MAX)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".exr":
        names = (
            ia.channels if len(ia.channels) == d.shape[2] else [f"C{i}" for i in range(d.shape[2])]
        )
        write_exr(path, d, names, ["float"] * d.shape[2], field="diff")
        return
    rgb_idx = [ia.channels.index(c) for c in ("R", "G", "B") if c in ia.channels]
    if len(rgb_idx) == 3 and max(rgb_idx) < d.shape[2]:
        img = d[..., rgb_idx]
    else:
        img = np.repeat(d.max(axis=2, keepdims=True), 3, axis=2)
    write_png(path, np.round(np.clip(img, 0.0, 1.0) * 255.0).astype(np.uint8), field="diff")


# ----------------------------------------------------------------------------- pairing

_HASHES = re.compile(r"#+")
_PRINTF = re.compile(r"%0?(\d*)d")


def _is_pattern(s: str) -> bool:
    return bool(
        _HASHES.search(os.path.basename(s))
        or _PRINTF.search(os.path.basename(s))
        or any(c in s for c in "*?[")
    )


def _frame_regex(pattern: str) -> tuple[str, re.Pattern] | None:
    """A `#`/`%04d` pattern as (glob, regex with a `frame` group); None when it has neither."""
    name = os.path.basename(pattern)
    m = _HASHES.search(name) or _PRINTF.search(name)
    if m is None:
        return None
    g = os.path.join(os.path.dirname(pattern), name[: m.start()] + "*" + name[m.end() :])
    rx = re.compile(
        re.escape(name[: m.start()]) + r"(?P<frame>-?\d+)" + re.escape(name[m.end() :]) + r"\Z"
    )
    return g, rx


def _subst(pattern: str, frame: str) -> str:
    d, name = os.path.split(pattern)
    m = _HASHES.search(name)
    if m is not None:
        n = int(frame)
        return os.path.join(d, name[: m.start()] + f"{n:0{len(m.group())}d}" + name[m.end() :])
    m = _PRINTF.search(name)
    width = int(m.group(1) or 0)
    return os.path.join(d, name[: m.start()] + f"{int(frame):0{width}d}" + name[m.end() :])


def _images_in(folder: Path) -> list[str]:
    return sorted(
        p.name
        for p in folder.iterdir()
        if p.is_file() and not p.name.startswith(".") and p.suffix.lower() in IMAGE_EXTS
    )


def pairs(a: str, b: str) -> list[tuple[str | None, str | None]]:
    """The image pairs to compare: file/file, file/folder (the same name in the folder),
    folder/folder (images of the same name; one missing on either side is a pair with None),
    or patterns (`name.####.exr`, `name.%04d.exr`) frame by frame, also against a folder."""
    pa, pb = Path(a), Path(b)
    if pa.is_dir():
        if not pb.is_dir():
            raise CompareFileError(f"{a} is a folder but {b} is not")
        na, nb = _images_in(pa), _images_in(pb)
        return [
            (str(pa / n) if n in na else None, str(pb / n) if n in nb else None)
            for n in sorted(set(na) | set(nb))
        ]
    fr = _frame_regex(a)
    if fr is not None:
        g, rx = fr
        found = {}
        for p in glob.glob(g):
            m = rx.match(os.path.basename(p))
            if m:
                found[int(m.group("frame"))] = p
        out: dict[int, tuple[str | None, str | None]] = {}
        for n, p in found.items():
            other = os.path.join(b, os.path.basename(p)) if pb.is_dir() else _subst(b, str(n))
            out[n] = (p, other if os.path.isfile(other) else None)
        frb = _frame_regex(b) if not pb.is_dir() else None
        if frb is not None:  # frames only in B
            gb, rxb = frb
            for p in glob.glob(gb):
                m = rxb.match(os.path.basename(p))
                if m and int(m.group("frame")) not in out:
                    out[int(m.group("frame"))] = (None, p)
        if not out:
            raise CompareFileError(f"no files match {a}")
        return [out[n] for n in sorted(out)]
    if any(c in a for c in "*?["):
        la = sorted(glob.glob(a))
        if not la:
            raise CompareFileError(f"no files match {a}")
        if not pb.is_dir():
            raise CompareFileError(f"with a glob {a}, {b} must be a folder")
        return [
            (p, str(pb / os.path.basename(p)) if (pb / os.path.basename(p)).is_file() else None)
            for p in la
        ]
    if pb.is_dir():
        pb = pb / pa.name
    return [(a, str(pb))]


def compare_paths(a: str | None, b: str | None, th: Thresholds = Thresholds(), **kw) -> Result:
    """Compare two image files; a missing or unreadable one is a FILE ERROR result."""
    if a is None or b is None:
        return Result(a or "-", b or "-", FILE_ERROR, f"no counterpart of {a or b}")
    try:
        ia, ib = read(a), read(b)
    except CompareFileError as e:
        return Result(a, b, FILE_ERROR, str(e))
    return compare_images(ia, ib, th, **kw)


# ----------------------------------------------------------------------------- report


def _fmt_stats(s: Stats) -> str:
    txt = f"max {s.max_error:.6g}"
    if s.max_at is not None:
        txt += f" ({s.max_channel} @ {s.max_at[0]},{s.max_at[1]})"
    txt += (
        f", mean {s.mean_error:.3g}, {s.nfail} px ({s.fail_percent:.3g}%) over fail, "
        f"{s.nwarn} px ({s.warn_percent:.3g}%) over warn"
    )
    return txt


def format_result(r: Result, per_aov: bool = True) -> list[str]:
    head = f"{r.verdict}: {r.a} vs {r.b}"
    if r.stats is None:
        return [f"{head}: {r.message}"]
    line = f"{head}: {_fmt_stats(r.stats)}"
    if r.flip is not None:
        line += f", FLIP {r.flip:.4g}"
    if r.message:
        line += f" ({r.message})"
    lines = [line]
    if per_aov and len(r.per_aov) > 1:
        for g, s in r.per_aov.items():
            lines.append(f"  {g}: {VERDICTS[s.verdict]}, {_fmt_stats(s)}")
    return lines


def run(
    a: str,
    b: str,
    th: Thresholds,
    *,
    pad=False,
    aovs=None,
    flip=False,
    flipfail=None,
    diff=None,
    scale=1.0,
    json_path=None,
    quiet=False,
    out=print,
) -> int:
    """The `tsuya compare` command: compare, print, write diff images and a JSON report."""
    try:
        todo = pairs(a, b)
    except CompareFileError as e:
        out(f"FILE ERROR: {e}")
        return FILE_ERROR
    results = []
    for pa, pb in todo:
        r = compare_paths(pa, pb, th, pad=pad, aovs=aovs, flip=flip or flipfail is not None)
        if flipfail is not None and r.flip is not None and r.flip > flipfail and r.code < FAIL:
            r.code, r.message = FAIL, f"mean FLIP {r.flip:.4g} over {flipfail}"
        if diff and r.stats is not None:
            dp = Path(diff)
            if len(todo) > 1 or dp.is_dir():
                dp = dp / (Path(pa).stem + ".diff.png")
            write_diff(dp, read(pa), read(pb), scale)
        results.append(r)
        if not quiet or r.code != PASS:
            for line in format_result(r):
                out(line)
    code = max(r.code for r in results)
    if len(results) > 1:
        counts = {}
        for r in results:
            counts[r.verdict] = counts.get(r.verdict, 0) + 1
        out(
            f"{len(results)} pairs: "
            + ", ".join(f"{v} {k}" for k, v in counts.items())
            + f" -> {VERDICTS[code]}"
        )
    if json_path:
        Path(json_path).write_text(
            json.dumps(
                {
                    "verdict": VERDICTS[code],
                    "code": code,
                    "thresholds": {k: _finite(v) for k, v in asdict(th).items()},
                    "results": [r.to_json() for r in results],
                },
                indent=1,
            )
            + "\n"
        )
    return code
