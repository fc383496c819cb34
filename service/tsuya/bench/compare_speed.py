"""`tsuya compare` against Debian's `idiff` on a frame-like EXR pair, in one run.

The pair is what `tsuya render` writes with every AOV: 1024² (256² with --quick),
19 channels (beauty, diffuse and highlight RGBA in half; N, Nb XYZ and Z in float), a
lit disc on black, the second image with a moved highlight. Each round runs `idiff -q A
B`, `tsuya compare A B -q` (both as the processes a CI runs, start-up included) and
OpenImageIO's read + one `ImageBufAlgo.compare` in this process (the floor), and
`tsuya compare A B -q --flip` (where flip-evaluator is installed), one after another; the
row holds the medians and the median of the per-round ratios. Targets: tsuya at most 1.2x
idiff, and with --flip at most 3x without.
"""

from __future__ import annotations

import importlib.util
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from ..constants import COMPARE_FAIL, COMPARE_WARN
from ..io.images import write_exr

TARGET = 1.2
FLIP_TARGET = 3.0
CHANNELS = (
    [*"RGBA"]
    + [f"diffuse.{c}" for c in "RGBA"]
    + [f"highlight.{c}" for c in "RGBA"]
    + [f"N.{c}" for c in "XYZ"]
    + [f"Nb.{c}" for c in "XYZ"]
    + ["Z"]
)
FORMATS = ["half"] * 12 + ["float"] * 7


def frame_pair(folder: Path, size: int) -> tuple[Path, Path]:
    """Two frame-like EXRs (see the module docstring); returns their paths."""

    y, x = (np.mgrid[0:size, 0:size] + 0.5) / size * 2.0 - 1.0
    r2 = x * x + y * y
    inside = (r2 < 0.8).astype(np.float32)
    nz = np.sqrt(np.clip(1.0 - r2, 0.0, 1.0))
    n = np.stack([x, -y, nz], -1) * inside[..., None]
    diffuse = np.clip(0.2 + 0.8 * nz, 0, 1)[..., None] * [0.9, 0.6, 0.5] * inside[..., None]
    paths = []
    for k, (hx, hy) in enumerate(((0.2, -0.3), (0.23, -0.28))):
        hl = np.exp(-((x - hx) ** 2 + (y - hy) ** 2) / 0.004) * inside
        highlight = np.repeat(hl[..., None], 3, -1)
        beauty = diffuse + highlight
        px = np.concatenate(
            [
                beauty,
                inside[..., None],
                diffuse,
                inside[..., None],
                highlight,
                hl[..., None],
                n,
                n,
                (3.0 - nz)[..., None] * inside[..., None],
            ],
            -1,
        ).astype(np.float32)
        p = folder / f"pair_{'ab'[k]}.exr"
        write_exr(p, px, CHANNELS, FORMATS)
        paths.append(p)
    return paths[0], paths[1]


def _tsuya_command() -> list[str]:
    script = Path(sys.executable).with_name("tsuya")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "tsuya"]


def _timed(cmd: list[str]) -> tuple[float, int]:
    t = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, timeout=600)
    return (time.perf_counter() - t) * 1e3, p.returncode


def _oiio_floor(a: Path, b: Path) -> float:

    t = time.perf_counter()
    bufs = []
    for p in (a, b):
        buf = oiio.ImageBuf(str(p))
        buf.read(0, 0, True, "float")
        bufs.append(buf)
    oiio.ImageBufAlgo.compare(bufs[0], bufs[1], COMPARE_FAIL, COMPARE_WARN)
    return (time.perf_counter() - t) * 1e3


def rows(work: Path, quick: bool = False, log=print) -> list[dict]:
    """The bench's compare row (none where idiff is not installed: the log says so)."""
    idiff = shutil.which("idiff")
    if idiff is None:
        log("compare: idiff not installed (apt-get install openimageio-tools): no row")
        return []
    size, rounds = (256, 2) if quick else (1024, 5)
    folder = work / "compare"
    folder.mkdir(parents=True, exist_ok=True)
    a, b = frame_pair(folder, size)
    log(f"compare: {size}², 19 channels, {rounds} rounds against idiff")
    flip = importlib.util.find_spec("flip_evaluator") is not None
    t_idiff, t_tsuya, t_oiio, t_flip, codes = [], [], [], [], set()
    for _ in range(rounds):
        ms, ci = _timed([idiff, "-q", str(a), str(b)])
        t_idiff.append(ms)
        ms, ct = _timed([*_tsuya_command(), "compare", str(a), str(b), "-q"])
        t_tsuya.append(ms)
        t_oiio.append(_oiio_floor(a, b))
        codes.add((ci, ct))
        if flip:
            ms, cf = _timed([*_tsuya_command(), "compare", str(a), str(b), "-q", "--flip"])
            t_flip.append(ms)
            codes.add((ci, cf))
    med = statistics.median
    ratio = med(t / i for t, i in zip(t_tsuya, t_idiff))
    row = {
        "group": "compare",
        "scene": "exr19",
        "res": size,
        "frames": rounds,
        "frame_ms": round(med(t_tsuya), 1),
        "fps": round(1e3 / med(t_tsuya), 2),  # pairs compared per second
        "peer": "idiff",
        "idiff_ms": round(med(t_idiff), 1),
        "oiio_ms": round(med(t_oiio), 1),
        "ratio_idiff": round(ratio, 3),
        "target": TARGET,
        "same_verdict": all(ci == ct for ci, ct in codes),
    }
    if t_flip:
        row["flip_ms"] = round(med(t_flip), 1)
        row["ratio_flip"] = round(med(f / t for f, t in zip(t_flip, t_tsuya)), 3)
        row["flip_target"] = FLIP_TARGET
    log(
        f"  tsuya compare {row['frame_ms']:.0f} ms, idiff {row['idiff_ms']:.0f} ms "
        f"({ratio:.2f}x, target {TARGET}x), OpenImageIO read + compare {row['oiio_ms']:.0f} ms"
        + (
            f"; --flip {row['flip_ms']:.0f} ms ({row['ratio_flip']:.2f}x, target {FLIP_TARGET}x)"
            if t_flip
            else ""
        )
    )
    return [row]


def markdown(rows_: list[dict]) -> list[str]:
    """The report's lines for the compare row(s)."""
    out = []
    for r in (r for r in rows_ if r["group"] == "compare"):
        met = "met" if r["ratio_idiff"] <= r["target"] else "**not met**"
        out += [
            "",
            "## Image compare",
            "",
            f"`tsuya compare A B -q` against Debian's `idiff -q A B` on a {r['res']}², "
            f"19-channel EXR pair (processes, start-up included; medians of {r['frames']} "
            "interleaved rounds):",
            "",
            "| tsuya compare | idiff | ratio (median of rounds) | OpenImageIO read + compare |",
            "|---|---|---|---|",
            f"| {r['frame_ms']:.0f} ms | {r['idiff_ms']:.0f} ms | {r['ratio_idiff']:.2f}× "
            f"(target {r['target']}×, {met}) | {r['oiio_ms']:.0f} ms |",
            "",
            f"Same exit code as idiff in every round: {'yes' if r['same_verdict'] else 'NO'}.",
        ]
        if "ratio_flip" in r:
            met = "met" if r["ratio_flip"] <= r["flip_target"] else "**not met**"
            out += [
                "",
                f"`tsuya compare A B -q --flip` (NVIDIA FLIP, HDR, on the same pair): "
                f"{r['flip_ms']:.0f} ms, {r['ratio_flip']:.2f}× the compare without it "
                f"(median of rounds; target {r['flip_target']}×, {met}).",
            ]
    return out
