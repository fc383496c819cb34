"""`tsuya compare A B`: image comparison with the thresholds and exit codes of OpenImageIO's
`idiff`, per channel and per AOV, a diff image, and NVIDIA FLIP as a perceptual metric.

idiff's semantics, reproduced here (checked against idiff 2.4 in tests/farm/test_compare.py):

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
HDR for EXR) and `--flipfail` to fail above a mean FLIP. idiff's `-o PATH` (with `-abs`,
`-scale`) writes its difference image.

Speed: the statistics are OpenImageIO's own `ImageBufAlgo.compare` (what idiff runs),
once over the compared channels and once per AOV over that AOV's channels (an ROI; the
per-AOV passes are skipped for one AOV or identical images), and per channel only when
asked (`per_channel`, the JSON report). Images holding NaN or Inf are compared in numpy
instead, where such a value against a number counts as a failing pixel.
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
from ..errors import ImageError
from ..io.atomic import write_text
from ..io.images import write_exr, write_png

PASS, WARN, FAIL, MISMATCH, FILE_ERROR = 0, 1, 2, 3, 4
VERDICTS = {
    PASS: "PASS",
    WARN: "WARNING",
    FAIL: "FAILURE",
    MISMATCH: "MISMATCH",
    FILE_ERROR: "FILE ERROR",
}
IMAGE_EXTS = (".exr", ".png")


class CompareFileError(ImageError):
    """An input image cannot be found or read (`tsuya compare`: exit 4). `field` names
    the input (`a`, `b`, or `image`), `reason` says why."""

    exit_code = 4  # idiff's file error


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


class Image:
    """An image as idiff sees it: an OpenImageIO buffer of float values (`buf`), and the
    same values as an (H, W, C) float32 array (`pixels`), each made from the other on
    first use."""

    def __init__(self, path, pixels=None, channels=(), format_name="", *, buf=None):
        self.path = Path(path)
        self.channels = list(channels)
        self.format_name = format_name
        self._pixels = None if pixels is None else np.asarray(pixels, np.float32)
        if self._pixels is not None and self._pixels.ndim == 2:
            self._pixels = self._pixels[:, :, None]
        self._buf = buf

    @property
    def pixels(self) -> np.ndarray:
        if self._pixels is None:
            px = np.asarray(self._buf.get_pixels("float"), np.float32)
            self._pixels = px[:, :, None] if px.ndim == 2 else px
        return self._pixels

    @property
    def buf(self):
        if self._buf is None:
            import OpenImageIO as oiio

            self._buf = oiio.ImageBuf(np.ascontiguousarray(self._pixels))
        return self._buf

    @property
    def shape(self) -> tuple[int, int, int]:
        """(height, width, channels)."""
        if self._pixels is not None:
            return self._pixels.shape
        s = self._buf.spec()
        return (s.height, s.width, s.nchannels)


def _oiio_message(obj) -> str:
    import OpenImageIO as oiio

    return " ".join((obj.geterror() or oiio.geterror() or "unreadable").split())


def read(path: str | Path, field: str = "image") -> Image:
    """Read an image the way idiff 2.4 does (see the module docstring); a missing or
    unreadable file raises CompareFileError naming `field`."""
    import OpenImageIO as oiio

    path = Path(path)
    if not path.is_file():
        raise CompareFileError(field, f"cannot read {path}: file not found")
    buf = oiio.ImageBuf(str(path))
    spec = buf.spec()
    if buf.has_error:
        raise CompareFileError(field, f"cannot read {path}: {_oiio_message(buf)}")
    fmt_name = buf.file_format_name
    names = list(spec.channelnames)
    alpha = int(spec.alpha_channel)
    if fmt_name == "png" and 0 <= alpha < spec.nchannels and str(spec.format) in _INT_TOPS:
        # OpenImageIO 2.4 (idiff) associates PNG alpha in the integer type, truncating:
        # read the stored codes and do the same.
        top = _INT_TOPS[str(spec.format)]
        cfg = oiio.ImageSpec()
        cfg.attribute("oiio:UnassociatedAlpha", 1)
        raw = oiio.ImageBuf(str(path), 0, 0, cfg)
        px = raw.get_pixels("float") if raw.read(0, 0, True, "float") else None
        if px is None:
            raise CompareFileError(field, f"cannot read {path}: {_oiio_message(raw)}")
        codes = np.round(np.asarray(px, np.float64) * top)
        a = codes[:, :, alpha : alpha + 1]
        assoc = np.floor(codes * a / top)
        assoc[:, :, alpha] = codes[:, :, alpha]
        return Image(path, (assoc / top).astype(np.float32), names, fmt_name)
    if not buf.read(0, 0, True, "float"):
        raise CompareFileError(field, f"cannot read {path}: {_oiio_message(buf)}")
    return Image(path, None, names, fmt_name, buf=buf)


_INT_TOPS = {"uint8": 255.0, "uint16": 65535.0}


# ----------------------------------------------------------------------------- comparing


def aov_of(channel: str) -> str:
    """AOV a channel belongs to: `diffuse.R` -> diffuse, `R` -> beauty, `Z` -> Z."""
    if "." in channel:
        return channel.rsplit(".", 1)[0]
    return "beauty" if channel in ("R", "G", "B", "A", "Y") else channel


def _f32(x: float) -> float:
    return float(np.float32(x))


def _verdict(nfail: int, nwarn: int, max_error: float, npels: int, th: Thresholds) -> int:
    limit_fail = _f32(th.failpercent) / 100.0 * npels
    limit_warn = _f32(th.warnpercent) / 100.0 * npels
    if nfail <= th.allowfailures:
        return PASS
    if nfail > limit_fail or max_error > _f32(th.hardfail):
        return FAIL
    if nwarn > limit_warn or max_error > _f32(th.hardwarn):
        return WARN
    return PASS


def _runs(idx: list[int]) -> list[tuple[int, int]]:
    """Contiguous [begin, end) ranges of sorted channel indices."""
    out: list[tuple[int, int]] = []
    for i in idx:
        if out and out[-1][1] == i:
            out[-1] = (out[-1][0], i + 1)
        else:
            out.append((i, i + 1))
    return out


class _Pair:
    """Two buffers compared with `ImageBufAlgo.compare` over channel subsets (ROIs)."""

    def __init__(self, a: Image, b: Image, names: list[str], npels: int, th: Thresholds):
        import OpenImageIO as oiio

        self.oiio, self.a, self.b = oiio, a.buf, b.buf
        self.names, self.npels, self.th = names, npels, th
        self.width = max(a.shape[1], b.shape[1])
        self.height = max(a.shape[0], b.shape[0])
        self._subsets: dict[tuple[int, ...], tuple] = {}

    def _compare(self, A, B, c0: int, c1: int):
        th, oiio = self.th, self.oiio
        roi = oiio.ROI(0, self.width, 0, self.height, 0, 1, c0, c1)
        return oiio.ImageBufAlgo.compare(
            A, B, th.fail, th.warn, th.failrelative, th.warnrelative, roi=roi
        )

    def stats(self, idx: list[int]) -> Stats:
        """Statistics over the channels `idx` (sorted indices): one ROI where they are
        contiguous, else over copies of just those channels."""
        runs = _runs(idx)
        if len(runs) == 1:
            cr, names = self._compare(self.a, self.b, *runs[0]), self.names
        else:
            key = tuple(idx)
            if key not in self._subsets:
                ch = self.oiio.ImageBufAlgo.channels
                self._subsets[key] = (ch(self.a, key), ch(self.b, key))
            A, B = self._subsets[key]
            cr, names = self._compare(A, B, 0, len(idx)), [self.names[i] for i in idx]
        s = Stats(npels=self.npels, nfail=int(cr.nfail), nwarn=int(cr.nwarn))
        s.max_error = float(cr.maxerror)
        if s.max_error > 0:
            s.max_at, s.max_channel = (int(cr.maxx), int(cr.maxy)), names[int(cr.maxc)]
        s.mean_error, s.rms_error = float(cr.meanerror), float(cr.rms_error)
        s.verdict = _verdict(s.nfail, s.nwarn, s.max_error, self.npels, self.th)
        return s


def _errors(a: np.ndarray, b: np.ndarray, th: Thresholds):
    """Per value error, and per value over-fail / over-warn flags (idiff's compare_value),
    with a NaN or Inf against a finite value counted as failing."""
    err = np.abs(a - b).astype(np.float64)  # the subtraction in float, as idiff
    fa, fb = np.isfinite(a), np.isfinite(b)
    both = fa & fb
    same_special = (~both) & (np.isnan(a) == np.isnan(b)) & (np.isinf(a) == np.isinf(b))
    err = np.where(both, err, np.where(same_special, 0.0, np.inf))
    mean_abs = 0.5 * (np.abs(a.astype(np.float64)) + np.abs(b.astype(np.float64)))
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.where(both & (mean_abs > 0), err / np.where(mean_abs > 0, mean_abs, 1.0), 0.0)
    rel = np.where(both, rel, np.where(same_special, 0.0, np.inf))
    over_fail = (err > _f32(th.fail)) & (rel > _f32(th.failrelative))
    over_warn = (err > _f32(th.warn)) & (rel > _f32(th.warnrelative))
    return err, over_fail, over_warn


def _array_stats(err, over_fail, over_warn, names, npels, th) -> Stats:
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


def _with_non_finite(ia: Image, ib: Image, res: Result, names, sel, groups, npels, th, per_channel):
    """The statistics in numpy, for images holding NaN or Inf (OpenImageIO's compare only
    records an infinite maximum there; tsuya counts such a pixel as failing)."""
    shape = tuple(max(x, y) for x, y in zip(ia.shape, ib.shape))
    a, b = _pad(ia.pixels, shape), _pad(ib.pixels, shape)
    names_sel = [names[i] for i in sel]
    err, of, ow = _errors(a[..., sel], b[..., sel], th)
    res.stats = _array_stats(err, of, ow, names_sel, npels, th)
    if per_channel:
        for j, n in enumerate(names_sel):
            k = slice(j, j + 1)
            res.per_channel[n] = _array_stats(err[..., k], of[..., k], ow[..., k], [n], npels, th)
    for g, idx in groups.items():
        cols = [sel.index(i) for i in idx]
        res.per_aov[g] = _array_stats(
            err[..., cols], of[..., cols], ow[..., cols], [names[i] for i in idx], npels, th
        )


def compare_images(
    ia: Image,
    ib: Image,
    th: Thresholds = Thresholds(),
    *,
    pad: bool = False,
    aovs: list[str] | None = None,
    flip: bool = False,
    per_channel: bool = True,
) -> Result:
    """Compare two images already read: statistics of all (or the `aovs`') channels, per
    AOV and (with `per_channel`) per channel, each from one `ImageBufAlgo.compare` over
    those channels."""
    (ha, wa, ca), (hb, wb, cb) = ia.shape, ib.shape
    res = Result(str(ia.path), str(ib.path), PASS, channels=list(ia.channels), size=(wa, ha))
    npels = ha * wa or 1
    names = ia.channels
    if (ha, wa, ca) != (hb, wb, cb) or ia.channels != ib.channels:
        if not pad:
            why = []
            if (ha, wa) != (hb, wb):
                why.append(f"size {wa}x{ha} vs {wb}x{hb}")
            if ia.channels != ib.channels:
                why.append(f"channels {','.join(ia.channels)} vs {','.join(ib.channels)}")
            res.code, res.message = MISMATCH, "; ".join(why)
            return res
        names = ia.channels if len(ia.channels) >= len(ib.channels) else ib.channels
    sel = list(range(len(names)))
    if aovs:
        sel = [i for i, n in enumerate(names) if aov_of(n) in aovs]
        missing = sorted(set(aovs) - {aov_of(n) for n in names})
        if missing:
            res.code, res.message = MISMATCH, f"no AOV {', '.join(missing)} in the images"
            return res
    groups: dict[str, list[int]] = {}
    for i in sel:
        groups.setdefault(aov_of(names[i]), []).append(i)
    pair = _Pair(ia, ib, names, npels, th)
    res.stats = pair.stats(sel)
    if not math.isfinite(res.stats.max_error):
        _with_non_finite(ia, ib, res, names, sel, groups, npels, th, per_channel)
    elif res.stats.max_error == 0.0:  # identical: every subset is too, no more passes
        res.per_channel = {names[i]: Stats(npels=npels) for i in sel} if per_channel else {}
        res.per_aov = {g: Stats(npels=npels) for g in groups}
    else:
        if len(groups) == 1:
            res.per_aov = dict.fromkeys(groups, res.stats)
        else:
            res.per_aov = {g: pair.stats(idx) for g, idx in groups.items()}
        if per_channel:
            res.per_channel = {names[i]: pair.stats([i]) for i in sel}
    res.code = res.stats.verdict
    if flip:
        res.flip = flip_error(ia, ib)
    return res


def _rgb(img: Image) -> np.ndarray:
    idx = [img.channels.index(c) for c in ("R", "G", "B") if c in img.channels]
    px = img.pixels[..., idx] if len(idx) == 3 else np.repeat(img.pixels[..., :1], 3, axis=2)
    return np.ascontiguousarray(np.nan_to_num(px, nan=0.0, posinf=0.0), dtype=np.float32)


# FLIP's widest filter (its blue-yellow Gaussian, b = 0.04) reaches
# ceil(3 * sqrt(0.04 / (2 pi^2)) * ppd) = 10 px at its default 67 ppd; the error of a pixel
# depends on nothing farther. A crop that keeps twice that (and slack) around every pixel
# where the images differ has the same error map as the whole frame, and 0 outside it.
FLIP_MARGIN = 24
# ACES, FLIP's default tone mapper for HDR (its ToneMappingCoefficients, with the 0.6
# pre-exposure cancellation): the exposure range is where it maps the brightest pixel to
# 0.85 and where it maps the median one there (FLIP's own rule).
_ACES = (0.6 * 0.6 * 2.51, 0.6 * 0.03, 0.0, 0.6 * 0.6 * 2.43, 0.6 * 0.59, 0.14)


def _exposures(rgb: np.ndarray, covered: np.ndarray) -> dict:
    """HDR-FLIP's exposure range (start, stop, count) by FLIP's rule, from the luminance
    of the reference's covered pixels (`covered`, (H, W) bool): the empty background of a
    render would put the median at 0 and ask for some twenty exposures that tone-map the
    subject to white."""
    y = rgb @ np.array([0.2126, 0.7152, 0.0722], np.float32)
    y = y[covered & (y > 0)]
    if y.size == 0:
        return {"startExposure": 0.0, "stopExposure": 0.0, "numExposures": 2}
    t = 0.85
    a, b, c = (_ACES[i] - t * _ACES[i + 3] for i in range(3))
    x_max = (-b + math.sqrt(b * b - 4 * a * c)) / (2 * a)
    start = math.log2(x_max / float(y.max()))
    median = float(np.partition(y, y.size // 2)[y.size // 2])  # FLIP's (the upper one)
    stop = math.log2(x_max / median)
    return {
        "startExposure": start,
        "stopExposure": stop,
        "numExposures": max(2, math.ceil(stop - start)),
    }


def flip_error(ia: Image, ib: Image) -> float:
    """Mean FLIP error of the beauty RGB of the two images as read (no resampling): LDR
    (sRGB values) for PNG, HDR (linear) for EXR, with the exposure range from the pixels
    the reference covers (its alpha, else its non-black pixels). FLIP runs on the
    bounding box of the pixels that differ, widened by FLIP_MARGIN, and the mean is taken
    over the whole frame: the same number as on the whole frame, for a fraction of the
    work where a change is local."""
    import flip_evaluator as flip

    hdr = ia.format_name == "openexr"
    ref, test = _rgb(ia), _rgb(ib)
    if hdr:
        ref, test = np.maximum(ref, 0.0), np.maximum(test, 0.0)
    else:
        ref, test = np.clip(ref, 0.0, 1.0), np.clip(test, 0.0, 1.0)
    differs = (ref != test).any(axis=2)
    if not differs.any():
        return 0.0
    params = {}
    if hdr:
        alpha = ia.pixels[..., ia.channels.index("A")] if "A" in ia.channels else None
        covered = alpha > 0 if alpha is not None else (ref > 0).any(axis=2)
        params = _exposures(ref, covered)
    rows, cols = np.flatnonzero(differs.any(axis=1)), np.flatnonzero(differs.any(axis=0))
    h, w = differs.shape
    y0, y1 = max(rows[0] - FLIP_MARGIN, 0), min(rows[-1] + 1 + FLIP_MARGIN, h)
    x0, x1 = max(cols[0] - FLIP_MARGIN, 0), min(cols[-1] + 1 + FLIP_MARGIN, w)
    crop = np.s_[y0:y1, x0:x1]
    _, mean, _ = flip.evaluate(
        np.ascontiguousarray(ref[crop]),
        np.ascontiguousarray(test[crop]),
        "HDR" if hdr else "LDR",
        inputsRGB=not hdr,
        applyMagma=False,
        computeMeanError=True,
        parameters=params,
    )
    return float(mean) * (y1 - y0) * (x1 - x0) / (h * w)


def write_diff(
    path: Path, ia: Image, ib: Image, scale: float = 1.0, *, signed: bool = False
) -> None:
    """|a - b| x scale (or, `signed`, (a - b) x scale as idiff's `-o` without `-abs`): an
    EXR keeps every channel (float); a PNG shows the RGB channels (or the largest error
    over all channels, grey), 8 bit, clipped to 0..1."""

    a, b = ia.pixels, ib.pixels
    if a.shape != b.shape:
        shape = tuple(max(x, y) for x, y in zip(a.shape, b.shape))
        a, b = _pad(a, shape), _pad(b, shape)
    d = (a - b) if signed else np.abs(a - b)
    d = np.nan_to_num(d * np.float32(scale), nan=0.0, posinf=HALF_MAX, neginf=-HALF_MAX)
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
    assert m is not None, f"{pattern} has no frame number pattern"  # callers pass a sequence
    width = int(m.group(1) or 0)
    return os.path.join(d, name[: m.start()] + f"{int(frame):0{width}d}" + name[m.end() :])


_FRAME_FILE = re.compile(r".+\.-?\d+\.(?:exr|png)\Z", re.IGNORECASE)


def _images_in(folder: Path) -> list[str]:
    return sorted(
        p.name
        for p in folder.iterdir()
        if p.is_file() and not p.name.startswith(".") and p.suffix.lower() in IMAGE_EXTS
    )


@dataclass
class Pairs:
    """What `tsuya compare A B` compares: image pairs (None where one side lacks it), and
    the images of two folders left out because they are not frames."""

    pairs: list[tuple[str | None, str | None]]
    skipped: list[str] = field(default_factory=list)


def pairs(a: str, b: str) -> Pairs:
    """The image pairs to compare: file/file, file/folder (the same name in the folder),
    folder/folder (images of the same name; one missing on either side is a pair with
    None), or patterns (`name.####.exr`, `name.%04d.exr`) frame by frame, also against a
    folder. Two folders holding frames (`NAME.####.exr|png`) compare only those: the
    other images there (a contact sheet, a key map) are skipped and listed."""
    pa, pb = Path(a), Path(b)
    if pa.is_dir():
        if not pb.is_dir():
            raise CompareFileError("b", f"{a} is a folder but {b} is not")
        na, nb = _images_in(pa), _images_in(pb)
        skipped = []
        if any(_FRAME_FILE.match(n) for n in na + nb):
            skipped = sorted({n for n in na + nb if not _FRAME_FILE.match(n)})
            na = [n for n in na if _FRAME_FILE.match(n)]
            nb = [n for n in nb if _FRAME_FILE.match(n)]
        return Pairs(
            [
                (str(pa / n) if n in na else None, str(pb / n) if n in nb else None)
                for n in sorted(set(na) | set(nb))
            ],
            skipped,
        )
    return Pairs(_file_pairs(a, b))


def _file_pairs(a: str, b: str) -> list[tuple[str | None, str | None]]:
    pa, pb = Path(a), Path(b)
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
            raise CompareFileError("a", f"no files match {a}")
        return [out[n] for n in sorted(out)]
    if any(c in a for c in "*?["):
        la = sorted(glob.glob(a))
        if not la:
            raise CompareFileError("a", f"no files match {a}")
        if not pb.is_dir():
            raise CompareFileError("b", f"with a glob {a}, {b} must be a folder")
        return [
            (p, str(pb / os.path.basename(p)) if (pb / os.path.basename(p)).is_file() else None)
            for p in la
        ]
    if pb.is_dir():
        pb = pb / pa.name
    return [(a, str(pb))]


def compare_files(a: str | Path, b: str | Path, th: Thresholds = Thresholds(), **kw) -> Result:
    """Compare two image files (`compare_images`'s keywords); a missing or unreadable one
    raises CompareFileError (an ImageError whose field is `a` or `b`)."""
    return compare_images(read(a, "a"), read(b, "b"), th, **kw)


def compare_paths(a: str | None, b: str | None, th: Thresholds = Thresholds(), **kw) -> Result:
    """Compare two image files; a missing or unreadable one is a FILE ERROR result (what a
    sequence reports per frame)."""
    return _compare_files(a, b, th, **kw)[0]


def _compare_files(a, b, th, **kw) -> tuple[Result, Image | None, Image | None]:
    if a is None or b is None:
        return Result(a or "-", b or "-", FILE_ERROR, f"no counterpart of {a or b}"), None, None
    try:
        ia, ib = read(a, "a"), read(b, "b")
    except CompareFileError as e:
        return Result(a, b, FILE_ERROR, e.reason), None, None
    return compare_images(ia, ib, th, **kw), ia, ib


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


def _diff_path(dest: str | Path, a: str, many: bool) -> Path:
    """A diff image's path: `dest`, or inside the folder `dest` (several pairs) named
    after the image with its extension kept (`shot.0001.exr.diff.png`), so the EXR and
    PNG of a frame get distinct diffs."""
    dp = Path(dest)
    return dp / f"{Path(a).name}.diff.png" if many or dp.is_dir() else dp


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
    idiff_out=None,
    absolute=False,
    scale=1.0,
    json_path=None,
    quiet=False,
    out=print,
) -> int:
    """The `tsuya compare` command: compare, print, write diff images and a JSON report.

    `diff`: |A - B| x scale per pair (a folder for several pairs, `NAME.EXT.diff.png`);
    `idiff_out`: idiff's `-o`, (A - B) x scale, or |A - B| with `absolute` (`-abs`)."""
    try:
        todo = pairs(a, b)
    except CompareFileError as e:
        out(f"FILE ERROR: {e.reason}")
        return FILE_ERROR
    if todo.skipped:
        out(
            f"skipped {len(todo.skipped)} images that are not frames (NAME.####.exr|png): "
            + ", ".join(todo.skipped)
        )
    if not todo.pairs:
        out(f"FILE ERROR: no images to compare in {a} and {b}")
        return FILE_ERROR
    results = []
    many = len(todo.pairs) > 1
    for pa, pb in todo.pairs:
        r, ia, ib = _compare_files(
            pa,
            pb,
            th,
            pad=pad,
            aovs=aovs,
            flip=flip or flipfail is not None,
            per_channel=json_path is not None,
        )
        if flipfail is not None and r.flip is not None and r.flip > flipfail and r.code < FAIL:
            r.code, r.message = FAIL, f"mean FLIP {r.flip:.4g} over {flipfail}"
        if r.stats is not None and pa is not None and ia is not None and ib is not None:
            for dest, signed in ((diff, False), (idiff_out, not absolute)):
                if dest:
                    write_diff(_diff_path(dest, pa, many), ia, ib, scale, signed=signed)
        results.append(r)
        if not quiet or r.code != PASS:
            for line in format_result(r):
                out(line)
    code = max(r.code for r in results)
    if len(results) > 1:
        counts: dict[str, int] = {}
        for r in results:
            counts[r.verdict] = counts.get(r.verdict, 0) + 1
        out(
            f"{len(results)} pairs: "
            + ", ".join(f"{v} {k}" for k, v in counts.items())
            + f" -> {VERDICTS[code]}"
        )
    if json_path:
        write_text(
            json_path,
            json.dumps(
                {
                    "verdict": VERDICTS[code],
                    "code": code,
                    "thresholds": {k: _finite(v) for k, v in asdict(th).items()},
                    "skipped": todo.skipped,
                    "results": [r.to_json() for r in results],
                },
                indent=1,
            )
            + "\n",
        )
    return code
