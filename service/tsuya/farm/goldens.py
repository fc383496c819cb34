"""Golden images: `tsuya render JOB --check GOLDEN_DIR` and `--update`.

A golden folder holds one **set** per renderer fingerprint (GL renderer string and Mesa
version, see `gl.context.fingerprint`):

    GOLDEN_DIR/
      goldens.json                  {"reference": KEY, "thresholds": {...}}   (optional)
      KEY/golden.json               fingerprint, job, frames with files and pixel hashes
      KEY/NAME.0001.exr, .png ...   the frames

* On a renderer whose fingerprint has a set, the check is **exact**: every value of every
  frame must equal the golden's, and so must its pixel hash (manifest `pixel_sha256`, a
  hash of pixels, not of file bytes). Determinism is the promise behind this.
* On any other renderer the frames are compared with `tsuya compare` against the
  reference set (`goldens.json` "reference", else the only or the first set), under the
  thresholds of `goldens.json` ("thresholds", idiff's names) or `DEFAULT_THRESHOLDS`.
* `--update` writes (or rewrites) the set of the current fingerprint from the frames just
  rendered; the first set made becomes the reference.

The job must be the one the goldens were made from (its spec is stored and compared);
otherwise the check fails and says to run `--update`.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ..errors import SpecError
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
        for f in self.frames:
            if f.code != cmp.PASS:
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
        return cmp.Thresholds(
            **{k: float(v) if k != "allowfailures" else int(v) for k, v in t.items()}
        )
    except TypeError as e:
        raise SpecError("check", f"{INDEX}: bad thresholds: {e}") from None


def check(
    golden_dir: str | Path,
    manifest: dict,
    out_dir: str | Path,
    frames: list[int] | None = None,
    diff_dir: str | Path | None = None,
) -> CheckReport:
    """Check rendered frames (frame numbers `frames`, default: the manifest's last run, or
    all of its frames of this fingerprint) against the goldens."""
    golden_dir, out_dir = Path(golden_dir), Path(out_dir)
    sets = _sets(golden_dir)
    if not sets:
        raise SpecError("check", f"no goldens in {golden_dir}; make them with --update")
    fp = manifest["fingerprint"]
    index = _read_json(golden_dir / INDEX)
    mine = set_key(fp)
    if mine in sets:
        key, mode = mine, "exact"
    else:
        key = index.get("reference") if index.get("reference") in sets else next(iter(sets))
        mode = "thresholds"
    gset = sets[key]
    rep = CheckReport(str(golden_dir), fp, mode, key)
    if gset.get("job") != manifest["job"]:
        rep.message = f"the job differs from the one the goldens in {golden_dir / key} were made from (run --update)"
        return rep
    golden_frames = {r["frame"]: r for r in gset.get("frames", [])}
    records = {r["frame"]: r for r in manifest["frames"]}
    todo = frames if frames is not None else sorted(records)
    th = _thresholds(index)
    for n in todo:
        rec, g = records.get(n), golden_frames.get(n)
        if rec is None or g is None:
            rep.frames.append(
                FrameCheck(
                    n,
                    cmp.FILE_ERROR,
                    [f"frame {n} is missing from the {'render' if rec is None else 'goldens'}"],
                )
            )
            continue
        fc = FrameCheck(n, cmp.PASS)
        for kind, name in sorted(rec.get("files", {}).items()):
            gname = g.get("files", {}).get(kind)
            if gname is None:
                fc.code = max(fc.code, cmp.FILE_ERROR)
                fc.lines.append(f"no golden {kind} for frame {n}")
                continue
            a, b = out_dir / name, golden_dir / key / gname
            if mode == "exact":  # any difference fails: in the pixels, or in the recorded hashes
                r = cmp.compare_paths(str(a), str(b), EXACT)
                if (
                    r.code == cmp.PASS
                    and r.stats is not None
                    and r.stats.max_error == 0.0
                    and rec.get("pixel_sha256", {}).get(kind) == g.get("pixel_sha256", {}).get(kind)
                ):
                    continue
                if r.code < cmp.FAIL:
                    r.code, r.message = cmp.FAIL, "pixel hash differs from the golden's"
            else:
                r = cmp.compare_paths(str(a), str(b), th)
            fc.code = max(fc.code, r.code)
            fc.lines += cmp.format_result(r)
            if diff_dir is not None and r.stats is not None and r.code >= cmp.WARN:
                cmp.write_diff(
                    Path(diff_dir) / f"{Path(name).stem}.{kind}.diff.png",
                    cmp.read(a),
                    cmp.read(b),
                    scale=10.0,
                )
        rep.frames.append(fc)
    return rep


def update(golden_dir: str | Path, manifest: dict, out_dir: str | Path) -> Path:
    """(Re)write the set of the manifest's fingerprint from the rendered frames in out_dir
    (every frame of the manifest made by this fingerprint). Returns the set's folder."""
    golden_dir, out_dir = Path(golden_dir), Path(out_dir)
    fp = manifest["fingerprint"]
    key = set_key(fp)
    dest = golden_dir / key
    tmp = golden_dir / f".{key}.tmp{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    frames = []
    try:
        for r in manifest["frames"]:
            if r.get("fingerprint", fp) != fp:
                continue
            for name in r.get("files", {}).values():
                shutil.copyfile(out_dir / name, tmp / name)
            frames.append(
                {
                    "frame": r["frame"],
                    "files": r.get("files", {}),
                    "pixel_sha256": r.get("pixel_sha256", {}),
                }
            )
        (tmp / SET_FILE).write_text(
            json.dumps(
                {
                    "fingerprint": fp,
                    "renderer": manifest.get("renderer"),
                    "tsuya": manifest.get("tsuya"),
                    "job": manifest["job"],
                    "frames": frames,
                },
                indent=1,
            )
            + "\n"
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
        (golden_dir / INDEX).write_text(json.dumps(index, indent=1) + "\n")
    return dest
