"""Golden images: `tsuya render JOB --check GOLDEN_DIR` and `--update`.

A golden folder holds one **set** per renderer fingerprint (GL renderer string and Mesa
version, see `gl.context.fingerprint`):

    GOLDEN_DIR/
      goldens.json                  {"reference": KEY, "thresholds": {...}}   (optional)
      KEY/golden.json               fingerprint, job, scale, files, frames (files, hashes)
      KEY/NAME.0001.exr, .png ...   the frames (or their reduced copies)

* On a renderer whose fingerprint has a set, the check is **exact**: the pixel hash of
  every rendered file (manifest `pixel_sha256`, a hash of the full-size pixels, not of
  file bytes) must equal the golden's, and for full-size goldens every value too.
  Determinism is the promise behind this.
* On any other renderer the frames are compared with `tsuya compare` against the
  reference set (`goldens.json` "reference", else the only or the first set), under the
  thresholds of `goldens.json` ("thresholds", idiff's names) or `DEFAULT_THRESHOLDS`.
* `--update` writes (or rewrites) the set of the current fingerprint from the frames just
  rendered; the first set made becomes the reference.
* **Reduced goldens** (`--update --golden-scale 0.25 --golden-files png`): the set keeps
  each frame box-filtered by 1/scale (a whole factor), only its PNG (`png`), only its EXR
  in half (`half-exr`) or every file (`all`). The full-size hashes are still recorded,
  so the exact check stays exact; compares (thresholds, and the report of where an
  exact check failed) reduce the rendered file the same way first. A 24-frame 512² job
  keeps its goldens in a few hundred KB instead of tens of MB.

The job must be the one the goldens were made from (its spec is stored and compared).
When it is not, the check fails, names the fields that differ, and still compares the
pixels (with the thresholds) wherever the frames have the goldens' size, with diffs.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from ..errors import SpecError
from ..io.atomic import write_text
from ..io.images import read_pixels_raw, write_exr, write_png
from . import compare as cmp

DEFAULT_THRESHOLDS = cmp.Thresholds(
    fail=0.05, failpercent=1.0, hardfail=0.75, warn=0.01, warnpercent=5.0
)
EXACT = cmp.Thresholds(fail=0.0, warn=0.0)
INDEX = "goldens.json"
SET_FILE = "golden.json"


def set_key(fingerprint: str) -> str:
    """A folder name for a fingerprint: readable slug plus a short hash."""
    slug = re.sub(r"[^a-z0-9.]+", "-", fingerprint.lower()).strip("-")[:60]
    return f"{slug}-{hashlib.sha256(fingerprint.encode()).hexdigest()[:8]}"


@dataclass
class FrameCheck:
    frame: int
    code: int
    lines: list[str] = field(default_factory=list)


@dataclass
class CheckReport:
    golden_dir: str
    fingerprint: str
    mode: str  # "exact" or "thresholds"
    reference: str  # the set compared against
    frames: list[FrameCheck] = field(default_factory=list)
    message: str = ""

    @property
    def code(self) -> int:
        """Worst compare code (0 pass, 1 warn, 2 fail, 3 mismatch, 4 missing)."""
        worst = max((f.code for f in self.frames), default=cmp.PASS)
        return max(worst, cmp.FAIL if self.message else cmp.PASS)

    @property
    def ok(self) -> bool:
        return self.code <= cmp.WARN

    def lines(self) -> list[str]:
        out = [
            f"check: {len(self.frames)} frames against {self.reference} ({self.mode}): "
            f"{cmp.VERDICTS[self.code]}"
        ]
        if self.message:
            out.append(f"check: {self.message}")
            counts: dict[str, int] = {}
            for f in self.frames:
                counts[cmp.VERDICTS[f.code]] = counts.get(cmp.VERDICTS[f.code], 0) + 1
            out.append("check: pixels: " + ", ".join(f"{v} {k}" for k, v in counts.items()))
        for f in self.frames:
            if f.code != cmp.PASS or self.message:
                out += [f"check: frame {f.frame}: {line}" for line in f.lines]
        return out


def _read_json(p: Path) -> dict:
    try:
        return json.loads(p.read_text())
    except FileNotFoundError:
        return {}
    except ValueError as e:
        raise SpecError("check", f"{p} is not valid JSON: {e}") from None


def _sets(golden_dir: Path) -> dict[str, dict]:
    if not golden_dir.is_dir():
        return {}
    return {
        d.name: _read_json(d / SET_FILE)
        for d in sorted(golden_dir.iterdir())
        if (d / SET_FILE).is_file()
    }


def _thresholds(index: dict) -> cmp.Thresholds:
    t = index.get("thresholds")
    if not t:
        return DEFAULT_THRESHOLDS
    try:
        kw: dict[str, Any] = {k: float(v) if k != "allowfailures" else int(v) for k, v in t.items()}
        return cmp.Thresholds(**kw)
    except TypeError as e:
        raise SpecError("check", f"{INDEX}: bad thresholds: {e}") from None


FILES = ("all", "png", "half-exr")


def golden_factor(scale: float) -> int:
    """The box-filter factor of a golden scale: 1/scale, which must be a whole number."""
    if not 0.0 < scale <= 1.0:
        raise SpecError("golden-scale", f"must be in (0, 1], got {scale:g}")
    k = round(1.0 / scale)
    if abs(k * scale - 1.0) > 1e-6:  # 1/k as a decimal (0.333333) still counts as 1/k
        raise SpecError("golden-scale", f"must be 1/k for a whole k (0.5, 0.25 ...), got {scale:g}")
    return k


def reduce_frame(src: Path, dst: Path, factor: int, half: bool = False) -> str:
    """Write the image `src` box-filtered by `factor` (edge pixels repeated to a whole
    number of boxes) to `dst`: a PNG keeps its bit depth (stored values averaged), an EXR
    its channels, in half when `half`. Returns the SHA-256 of the pixels written."""
    import numpy as np

    px, info = read_pixels_raw(src)
    h, w, c = px.shape
    if factor > 1:
        ph, pw = -h % factor, -w % factor
        p = np.pad(px.astype(np.float64), ((0, ph), (0, pw), (0, 0)), mode="edge")
        px = p.reshape(p.shape[0] // factor, factor, p.shape[1] // factor, factor, c).mean((1, 3))
    if info["format_name"] == "png":
        wide = "uint16" in info["formats"]
        top, dtype = (65535.0, np.uint16) if wide else (255.0, np.uint8)
        data = np.round(np.clip(px, 0.0, 1.0) * top).astype(dtype)
        write_png(dst, data, field="goldens")
    else:
        fmts = ["half"] * c if half else info["formats"]
        data = np.asarray(px, np.float32).copy()
        is_half = np.array([f == "half" for f in fmts])
        data[..., is_half] = data[..., is_half].astype(np.float16).astype(np.float32)
        write_exr(dst, data, info["channels"], fmts, field="goldens")
    return hashlib.sha256(np.ascontiguousarray(data).tobytes()).hexdigest()


def job_differences(old, new, path: str = "") -> list[str]:
    """Where two job specs differ, as `field: OLD -> NEW` lines (dotted, [i] for lists)."""
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for k in sorted(set(old) | set(new), key=str):
            sub = f"{path}.{k}" if path else str(k)
            if k not in old:
                out.append(f"{sub}: (none) -> {json.dumps(new[k])}")
            elif k not in new:
                out.append(f"{sub}: {json.dumps(old[k])} -> (none)")
            else:
                out += job_differences(old[k], new[k], sub)
        return out
    if isinstance(old, list) and isinstance(new, list) and len(old) == len(new):
        return [
            d
            for i, (x, y) in enumerate(zip(old, new))
            for d in job_differences(x, y, f"{path}[{i}]")
        ]
    return [] if old == new else [f"{path}: {json.dumps(old)} -> {json.dumps(new)}"]


def check(
    golden_dir: str | Path,
    manifest: dict,
    out_dir: str | Path,
    frames: list[int] | None = None,
    diff_dir: str | Path | None = None,
    update_hint: str = "--update",
) -> CheckReport:
    """Check rendered frames (frame numbers `frames`, default: the manifest's last run, or
    all of its frames of this fingerprint) against the goldens. `update_hint` names the
    option that rewrites them, for the report's advice."""
    import tempfile

    golden_dir, out_dir = Path(golden_dir), Path(out_dir)
    sets = _sets(golden_dir)
    if not sets:
        raise SpecError("check", f"no goldens in {golden_dir}; make them with {update_hint}")
    fp = manifest["fingerprint"]
    index = _read_json(golden_dir / INDEX)
    mine = set_key(fp)
    if mine in sets:
        key, mode = mine, "exact"
    else:
        ref = index.get("reference")
        key = ref if isinstance(ref, str) and ref in sets else next(iter(sets))
        mode = "thresholds"
    gset = sets[key]
    factor = int(gset.get("factor", 1))
    rep = CheckReport(str(golden_dir), fp, mode, key)
    differs = job_differences(gset.get("job"), manifest["job"])
    if differs:
        shown = "; ".join(differs[:8]) + (
            f"; ... {len(differs) - 8} more" if len(differs) > 8 else ""
        )
        rep.message = (
            f"the job differs from the one the goldens in {golden_dir / key} were made from "
            f"({shown}); pixels compared with the thresholds where the sizes match "
            f"({update_hint} to accept the new job)"
        )
        mode = rep.mode = "thresholds, job differs"
    golden_frames = {r["frame"]: r for r in gset.get("frames", [])}
    records = {r["frame"]: r for r in manifest["frames"]}
    todo = frames if frames is not None else sorted(records)
    th = _thresholds(index)
    with tempfile.TemporaryDirectory(prefix="tsuya-goldens-") as tmp:
        for n in todo:
            rec, g = records.get(n), golden_frames.get(n)
            if rec is None or g is None:
                where = "render" if rec is None else "goldens"
                rep.frames.append(
                    FrameCheck(n, cmp.FILE_ERROR, [f"frame {n} is missing from the {where}"])
                )
                continue
            fc = FrameCheck(n, cmp.PASS)
            for kind, gname in sorted(g.get("files", {}).items()):
                name = rec.get("files", {}).get(kind)
                if name is None:
                    fc.code = max(fc.code, cmp.FILE_ERROR)
                    fc.lines.append(f"frame {n} has no {kind} to check against the golden {gname}")
                    continue
                a, b = out_dir / name, golden_dir / key / gname
                same_hash = rec.get("pixel_sha256", {}).get(kind) == g.get("pixel_sha256", {}).get(
                    kind
                )
                if mode == "exact" and same_hash and factor > 1:
                    continue  # the full-size pixels are the golden's: nothing to compare
                if factor > 1:
                    a = Path(tmp) / gname
                    reduce_frame(out_dir / name, a, factor, half=gset.get("files") == "half-exr")
                r = cmp.compare_paths(str(a), str(b), EXACT if mode == "exact" else th)
                if mode == "exact":
                    if (
                        r.code == cmp.PASS
                        and r.stats is not None
                        and r.stats.max_error == 0.0
                        and same_hash
                    ):
                        continue
                    if r.code < cmp.FAIL:
                        r.code, r.message = cmp.FAIL, "pixel hash differs from the golden's"
                fc.code = max(fc.code, r.code)
                fc.lines += cmp.format_result(r)
                if diff_dir is not None and r.stats is not None and r.code >= cmp.WARN:
                    cmp.write_diff(
                        Path(diff_dir) / f"{Path(name).name}.diff.png",
                        cmp.read(a),
                        cmp.read(b),
                        scale=10.0,
                    )
            rep.frames.append(fc)
    return rep


def update(
    golden_dir: str | Path,
    manifest: dict,
    out_dir: str | Path,
    scale: float = 1.0,
    files: str = "all",
) -> Path:
    """(Re)write the set of the manifest's fingerprint from the rendered frames in out_dir
    (every frame of the manifest made by this fingerprint), reduced by `scale` and to
    `files` (see the module docstring). Returns the set's folder."""

    if files not in FILES:
        raise SpecError("golden-files", f"must be one of {', '.join(FILES)}, got {files!r}")
    factor = golden_factor(scale)
    golden_dir, out_dir = Path(golden_dir), Path(out_dir)
    fp = manifest["fingerprint"]
    key = set_key(fp)
    dest = golden_dir / key
    tmp = golden_dir / f".{key}.tmp{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    keep = {"all": ("png", "exr"), "png": ("png",), "half-exr": ("exr",)}[files]
    frames = []
    try:
        for r in manifest["frames"]:
            if r.get("fingerprint", fp) != fp:
                continue
            kinds = {k: v for k, v in r.get("files", {}).items() if k in keep}
            for kind, name in kinds.items():
                if factor == 1 and files != "half-exr":
                    shutil.copyfile(out_dir / name, tmp / name)
                else:
                    reduce_frame(out_dir / name, tmp / name, factor, half=kind == "exr")
            frames.append(
                {
                    "frame": r["frame"],
                    "files": kinds,
                    "pixel_sha256": {
                        k: v for k, v in r.get("pixel_sha256", {}).items() if k in kinds
                    },
                }
            )
        if not any(f["files"] for f in frames):
            raise SpecError("golden-files", f"the frames have no {' or '.join(keep)} files to keep")
        write_text(
            tmp / SET_FILE,
            json.dumps(
                {
                    "fingerprint": fp,
                    "renderer": manifest.get("renderer"),
                    "tsuya": manifest.get("tsuya"),
                    "job": manifest["job"],
                    "scale": 1.0 / factor,
                    "factor": factor,
                    "files": files,
                    "frames": frames,
                },
                indent=1,
            )
            + "\n",
        )
        if dest.exists():
            shutil.rmtree(dest)
        os.replace(tmp, dest)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    index = _read_json(golden_dir / INDEX)
    if index.get("reference") not in _sets(golden_dir):
        index["reference"] = key
        index.setdefault(
            "thresholds",
            {
                k: cmp._finite(v)
                for k, v in asdict(DEFAULT_THRESHOLDS).items()
                if v != getattr(cmp.Thresholds, k)
            },
        )
        write_text(golden_dir / INDEX, json.dumps(index, indent=1) + "\n")
    return dest
