"""`tsuya compare`: idiff's thresholds and exit codes, checked against idiff itself on the
same pairs; per-channel and per-AOV results, sequences, diff images, FLIP."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from tsuya.farm import compare as cmp
from tsuya.io.images import read_pixels_raw, write_exr, write_png

_SCRIPT = Path(sys.executable).with_name("tsuya")
TSUYA = [str(_SCRIPT)] if _SCRIPT.is_file() else [sys.executable, "-m", "tsuya.cli"]
IDIFF = shutil.which("idiff")


def tsuya(*args) -> subprocess.CompletedProcess:
    return subprocess.run([*TSUYA, *map(str, args)], capture_output=True, text=True, timeout=120)


def _images(d: Path) -> dict[str, list[Path]]:
    """Families of images: a base and variants of it, in several formats."""
    rng = np.random.default_rng(7)
    fam: dict[str, list[Path]] = {}
    h, w = 24, 32
    # 8-bit RGB and RGBA PNG (partial alpha: idiff premultiplies PNG alpha on read)
    for c in (3, 4):
        base = rng.integers(0, 256, (h, w, c), dtype=np.uint8)
        if c == 4:
            base[..., 3] = rng.choice([0, 64, 200, 255], (h, w))
        out = [d / f"p{c}_base.png"]
        write_png(out[0], base)
        v = base.astype(np.int32)
        variants = {
            "same": v,
            "lsb": np.where(
                rng.random((h, w, 1)) < 0.03, np.minimum(v + 1, 255), v
            ),  # 1/255 on ~3%
            "few": v.copy(),
            "many": np.minimum(v + rng.integers(0, 6, v.shape), 255),
        }
        variants["few"][3, 5, 0] = (variants["few"][3, 5, 0] + 40) % 256  # one big error
        variants["few"][10, 7, 1] = (variants["few"][10, 7, 1] + 3) % 256
        for k, arr in variants.items():
            p = d / f"p{c}_{k}.png"
            write_png(p, arr.astype(np.uint8))
            out.append(p)
        fam[f"png{c}"] = out
    # 16-bit RGB
    base16 = rng.integers(0, 65536, (h, w, 3), dtype=np.uint16)
    write_png(d / "p16_base.png", base16)
    v16 = base16.astype(np.int64)
    v16[::5, ::7, :] = np.clip(v16[::5, ::7, :] + 400, 0, 65535)
    write_png(d / "p16_var.png", v16.astype(np.uint16))
    fam["png16"] = [d / "p16_base.png", d / "p16_var.png"]
    # EXR: half beauty + float Z, like tsuya's frames
    beauty = rng.random((h, w, 4)).astype(np.float32) * 2.0
    z = (rng.random((h, w, 1)) * 10).astype(np.float32)
    names, fmts = ["R", "G", "B", "A", "Z"], ["half"] * 4 + ["float"]
    write_exr(d / "e_base.exr", np.concatenate([beauty, z], 2), names, fmts)
    b2 = beauty.copy()
    b2[2:6, 3:9, 1] += 0.02
    b2[0, 0, 0] += 0.3
    z2 = z.copy()
    z2[5, 5, 0] += 1e-3
    write_exr(d / "e_var.exr", np.concatenate([b2, z2], 2), names, fmts)
    fam["exr"] = [d / "e_base.exr", d / "e_var.exr"]
    # size and channel mismatches
    write_png(d / "m_small.png", np.zeros((h, w - 4, 3), np.uint8))
    write_png(d / "m_zero.png", np.zeros((h, w, 3), np.uint8))
    write_png(
        d / "m_rgba.png",
        np.concatenate([np.zeros((h, w, 3), np.uint8), np.full((h, w, 1), 255, np.uint8)], 2),
    )
    write_png(d / "m_grey.png", rng.integers(0, 256, (h, w - 4, 3), dtype=np.uint8))
    return fam


THRESHOLDS = [
    cmp.Thresholds(),  # idiff defaults
    cmp.Thresholds(fail=0.1, warn=0.01),  # warn needs a failure
    cmp.Thresholds(fail=0.005, failpercent=5.0, warn=0.001),  # allowed failures -> warn
    cmp.Thresholds(fail=0.005, failpercent=5.0, warn=0.001, warnpercent=50.0),
    cmp.Thresholds(fail=0.002, failpercent=10.0, hardfail=0.1, warn=0.001),  # hardfail
    cmp.Thresholds(fail=0.002, failpercent=100.0, hardwarn=0.05, warn=0.001),
    cmp.Thresholds(fail=0.003, allowfailures=2),
    cmp.Thresholds(fail=0.001, failrelative=0.05, failpercent=1.0, warn=0.001, warnrelative=0.01),
]


@pytest.fixture(scope="module")
def images(tmp_path_factory):
    d = tmp_path_factory.mktemp("compare")
    return d, _images(d)


def _pairs(d: Path, fam) -> list[tuple[Path, Path]]:
    out = []
    for paths in fam.values():
        out += [(paths[0], p) for p in paths]
    out += [
        (d / "m_zero.png", d / "m_small.png"),
        (d / "m_grey.png", d / "m_zero.png"),
        (d / "m_zero.png", d / "m_rgba.png"),
        (d / "p3_base.png", d / "m_small.png"),
    ]
    return out


def _idiff(a: Path, b: Path, th: cmp.Thresholds) -> int:
    return subprocess.run(
        [IDIFF, "-q", *th.idiff_args(), str(a), str(b)], capture_output=True, timeout=60
    ).returncode


@pytest.mark.skipif(
    IDIFF is None, reason="idiff not installed (Debian: apt-get install openimageio-tools)"
)
def test_same_verdicts_as_idiff(images):
    """Every pair x threshold set: tsuya's verdict is idiff's. Pairs whose sizes or
    channels differ: tsuya says MISMATCH (3); with --pad (idiff 2.x's union compare) it
    gives idiff's own verdict."""
    d, fam = images
    jobs = []
    for a, b in _pairs(d, fam):
        # every threshold set on the RGBA PNGs (premultiplied on read) and the EXRs, a few elsewhere
        sets = (
            THRESHOLDS if a.name.startswith(("p4", "e_")) else [THRESHOLDS[i] for i in (0, 2, 4, 7)]
        )
        jobs += [(a, b, th) for th in sets]
    with ThreadPoolExecutor(max_workers=4) as pool:
        wants = list(pool.map(lambda j: _idiff(*j), jobs))
    seen, rows, cache = set(), [], {}
    for (a, b, th), want in zip(jobs, wants):
        if (a, b) not in cache:
            cache[a, b] = cmp.read(a), cmp.read(b)
        ia, ib = cache[a, b]
        mismatch = ia.pixels.shape != ib.pixels.shape or ia.channels != ib.channels
        got = cmp.compare_images(ia, ib, th).code
        if mismatch:
            assert got == cmp.MISMATCH, (a.name, b.name)
            got = cmp.compare_images(ia, ib, th, pad=True).code
        rows.append((a.name, b.name, th, want, got))
        seen.add(want)
    bad = [r for r in rows if r[3] != r[4]]
    assert not bad, "\n".join(f"{a} vs {b} {th}: idiff {w}, tsuya {g}" for a, b, th, w, g in bad)
    assert {cmp.PASS, cmp.WARN, cmp.FAIL} <= seen  # the set covers pass, warn and fail
    assert len(rows) >= 80


@pytest.mark.skipif(
    IDIFF is None, reason="idiff not installed (Debian: apt-get install openimageio-tools)"
)
def test_cli_exit_codes_match_idiff(images):
    d, _ = images
    cases = [
        ("p3_base.png", "p3_same.png", []),
        ("p3_base.png", "p3_few.png", []),
        ("p3_base.png", "p3_few.png", ["-fail", "0.005", "-failpercent", "5", "-warn", "0.001"]),
        ("e_base.exr", "e_var.exr", ["--fail", "0.5"]),
        ("p3_base.png", "missing.png", []),
    ]
    for a, b, opts in cases:
        r = tsuya("compare", d / a, d / b, *opts)
        i = subprocess.run(
            [
                IDIFF,
                *[
                    o.lstrip("-").join(["-", ""])
                    if o.startswith("-") and not o[1:2].isdigit()
                    else o
                    for o in opts
                ],
                str(d / a),
                str(d / b),
            ],
            capture_output=True,
        )
        assert r.returncode == i.returncode, (a, b, opts, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and r.stdout.startswith("FILE ERROR")
    r = tsuya("compare", d / "m_zero.png", d / "m_small.png")
    assert r.returncode == 3 and "size 32x24 vs 28x24" in r.stdout
    r = tsuya("compare", d / "m_zero.png", d / "m_rgba.png")
    assert r.returncode == 3 and "channels R,G,B vs R,G,B,A" in r.stdout


def test_idiff_rules_without_idiff():
    """The verdict rules, on arrays (runs where idiff is missing too)."""

    def img(px, ch=("R", "G", "B")):
        return cmp.Image(Path("x.exr"), np.asarray(px, np.float32), list(ch), "openexr")

    a = img(np.zeros((10, 10, 3)))
    b = np.zeros((10, 10, 3))
    b[0, 0, 0], b[1, 1, 1] = 0.5, 0.02
    b = img(b)
    code = lambda **k: cmp.compare_images(a, b, cmp.Thresholds(**k)).code
    assert code() == cmp.FAIL
    assert code(fail=0.6, warn=0.01) == cmp.PASS  # no failure: PASS, as idiff
    assert code(fail=0.01, failpercent=2.0) == cmp.WARN  # 2 of 100 px fail: allowed, so warn
    assert code(fail=0.01, failpercent=2.0, warnpercent=2.0) == cmp.PASS
    assert code(fail=0.01, failpercent=1.0) == cmp.FAIL  # "over": 2 > 1% of 100
    assert code(fail=0.01, failpercent=2.0, hardfail=0.4) == cmp.FAIL
    assert code(fail=0.01, failpercent=2.0, warnpercent=5.0, hardwarn=0.4) == cmp.WARN
    assert code(fail=0.01, allowfailures=2) == cmp.PASS
    assert code(fail=0.5) == cmp.PASS  # 0.5 is not over 0.5
    r = cmp.compare_images(a, b, cmp.Thresholds(fail=0.01))
    assert r.stats.nfail == 2 and r.stats.max_error == pytest.approx(0.5)
    assert r.stats.max_at == (0, 0) and r.stats.max_channel == "R"
    assert r.per_channel["R"].nfail == 1 and r.per_channel["B"].nfail == 0
    nan = np.zeros((10, 10, 3))
    nan[2, 2, 2] = np.nan
    assert cmp.compare_images(a, img(nan), cmp.Thresholds(fail=1.0)).code == cmp.FAIL
    assert cmp.compare_images(img(nan), img(nan)).code == cmp.PASS


def _frame(d: Path, name: str, n: int, bump: float = 0.0, aov_bump: float = 0.0):
    rng = np.random.default_rng(n)
    beauty = rng.random((16, 16, 4)).astype(np.float32)
    hl = rng.random((16, 16, 4)).astype(np.float32)
    beauty[4, 4, 0] += bump
    hl[8, 8, 2] += aov_bump
    names = ["R", "G", "B", "A", "highlight.R", "highlight.G", "highlight.B", "highlight.A", "Z"]
    px = np.concatenate([beauty, hl, rng.random((16, 16, 1)).astype(np.float32)], 2)
    write_exr(d / f"{name}.{n:04d}.exr", px, names, ["half"] * 8 + ["float"])


def test_sequences_per_aov_diff_and_json(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    for n in (1, 2, 3):
        _frame(a, "shot", n)
        _frame(b, "shot", n, aov_bump=0.25 if n == 2 else 0.0)
    r = tsuya(
        "compare",
        a / "shot.####.exr",
        b / "shot.####.exr",
        "--fail",
        "0.1",
        "--json",
        tmp_path / "r.json",
        "--diff",
        tmp_path / "diffs",
        "--scale",
        "4",
    )
    assert r.returncode == 2, r.stdout
    rep = json.loads((tmp_path / "r.json").read_text())
    assert [x["verdict"] for x in rep["results"]] == ["PASS", "FAILURE", "PASS"]
    f2 = rep["results"][1]
    assert f2["per_aov"]["highlight"]["verdict"] == "FAILURE"
    assert f2["per_aov"]["beauty"]["verdict"] == "PASS" and f2["per_aov"]["Z"]["verdict"] == "PASS"
    assert (
        f2["per_channel"]["highlight.B"]["nfail"] == 1
        and f2["per_channel"]["highlight.R"]["nfail"] == 0
    )
    assert "3 pairs: 2 PASS, 1 FAILURE -> FAILURE" in r.stdout
    assert "  highlight: FAILURE" in r.stdout
    diff, _ = read_pixels_raw(tmp_path / "diffs" / "shot.0002.exr.diff.png")
    assert diff.shape == (16, 16, 3) and float(diff.max()) == 0.0  # the beauty did not change
    # only the beauty: passes; the same by %04d pattern and by folder
    assert (
        tsuya(
            "compare", a / "shot.%04d.exr", b / "shot.%04d.exr", "--fail", "0.1", "--aov", "beauty"
        ).returncode
        == 0
    )
    assert (
        tsuya("compare", a, b, "--fail", "0.1", "--aov", "beauty", "--aov", "Z", "-q").returncode
        == 0
    )
    assert tsuya("compare", a, b, "--aov", "diffuse").returncode == 3
    # a frame missing on one side is a file error
    (b / "shot.0003.exr").unlink()
    r = tsuya("compare", a, b, "--fail", "0.1", "--aov", "beauty")
    assert r.returncode == 4 and "no counterpart" in r.stdout


def test_diff_image_and_flip(tmp_path):
    base = np.zeros((32, 32, 3), np.uint8)
    base[8:24, 8:24] = 200
    other = base.copy()
    other[8:24, 8:12] = 100
    write_png(tmp_path / "a.png", base)
    write_png(tmp_path / "b.png", other)
    r = cmp.compare_paths(str(tmp_path / "a.png"), str(tmp_path / "b.png"), flip=True)
    same = cmp.compare_paths(str(tmp_path / "a.png"), str(tmp_path / "a.png"), flip=True)
    assert same.flip == 0.0 and 0.0 < r.flip < 1.0
    assert (
        tsuya(
            "compare", tmp_path / "a.png", tmp_path / "b.png", "--fail", "1", "--flipfail", "0.001"
        ).returncode
        == 2
    )
    assert (
        tsuya(
            "compare", tmp_path / "a.png", tmp_path / "b.png", "--fail", "1", "--flipfail", "0.9"
        ).returncode
        == 0
    )
    r = tsuya(
        "compare",
        tmp_path / "a.png",
        tmp_path / "b.png",
        "--diff",
        tmp_path / "d.png",
        "--scale",
        "2",
    )
    assert r.returncode == 2
    d, _ = read_pixels_raw(tmp_path / "d.png")
    assert float(d[10, 9, 0]) == pytest.approx(min(1.0, 2 * 100 / 255), abs=1 / 255)
    assert float(d[10, 20, 0]) == 0.0
    # HDR: EXR uses FLIP's HDR mode
    hdr = np.zeros((32, 32, 4), np.float32)
    hdr[..., 3] = 1
    hdr[8:24, 8:24, :3] = 4.0
    write_exr(tmp_path / "a.exr", hdr, list("RGBA"), ["half"] * 4)
    hdr[8:24, 8:12, :3] = 2.0
    write_exr(tmp_path / "b.exr", hdr, list("RGBA"), ["half"] * 4)
    r = cmp.compare_paths(str(tmp_path / "a.exr"), str(tmp_path / "b.exr"), flip=True)
    assert r.flip is not None and 0.0 < r.flip < 1.0 and math.isfinite(r.flip)


def _subject(h=150, w=190, seed=5):
    """A render-like RGBA frame: a smooth lit disc on an empty (black, alpha 0) background."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w] + 0.5
    inside = (x - 0.45 * w) ** 2 + (y - 0.5 * h) ** 2 < (0.35 * h) ** 2
    img = np.zeros((h, w, 4), np.float32)
    img[inside, :3] = 0.2 + 0.6 * rng.random(3) * (x[inside, None] / w)
    img[inside, 3] = 1.0
    return img


def test_flip_on_the_region_that_differs_equals_flip_on_the_frame(tmp_path, monkeypatch):
    """FLIP runs on the bounding box of the pixels that differ, widened by FLIP_MARGIN:
    its mean equals FLIP's over the whole frame (the margin taken as large as the frame),
    in LDR (PNG) and HDR (EXR)."""
    a = _subject()
    b = a.copy()
    b[60:70, 70:84, :3] += np.float32(0.5)  # a highlight moved in
    for ext in ("png", "exr"):
        pa, pb = tmp_path / f"a.{ext}", tmp_path / f"b.{ext}"
        for path, img in ((pa, a), (pb, b)):
            if ext == "png":
                write_png(path, np.round(np.clip(img, 0, 1) * 255).astype(np.uint8))
            else:
                write_exr(path, img, list("RGBA"), ["half"] * 4)
        ia, ib = cmp.read(pa), cmp.read(pb)
        cropped = cmp.flip_error(ia, ib)
        monkeypatch.setattr(cmp, "FLIP_MARGIN", 10**6)
        whole = cmp.flip_error(ia, ib)
        monkeypatch.undo()
        assert whole > 1e-4, ext
        assert cropped == pytest.approx(whole, rel=1e-5, abs=1e-9), ext
        assert cmp.flip_error(ia, ia) == 0.0


def test_hdr_flip_exposures_follow_flips_rule_over_the_covered_pixels():
    """The exposure range is FLIP's own rule (what flip_evaluator picks for a frame with
    no background), over the pixels the reference covers: an empty background does not
    ask for twenty exposures."""
    import flip_evaluator as flip

    rng = np.random.default_rng(2)
    full = (0.05 + 2.0 * rng.random((40, 50, 3))).astype(np.float32)
    _, _, picked = flip.evaluate(full, full * 1.1, "HDR", inputsRGB=False, applyMagma=False)
    ours = cmp._exposures(full, np.ones(full.shape[:2], bool))
    assert ours["numExposures"] == picked["numExposures"]
    assert ours["startExposure"] == pytest.approx(picked["startExposure"], abs=1e-4)
    assert ours["stopExposure"] == pytest.approx(picked["stopExposure"], abs=1e-4)
    frame = _subject()
    rgb, covered = frame[..., :3], frame[..., 3] > 0
    _, _, auto = flip.evaluate(rgb, rgb * 1.1, "HDR", inputsRGB=False, applyMagma=False)
    assert auto["numExposures"] > 10  # the background's median luminance is 0
    assert cmp._exposures(rgb, covered)["numExposures"] <= 3


def test_oiio_statistics_equal_the_numpy_reference():
    """The ImageBufAlgo.compare statistics (overall, per AOV over ROIs, per channel) equal
    a direct numpy evaluation of idiff's rules, also for AOVs whose channels are not
    contiguous and with relative thresholds."""
    rng = np.random.default_rng(3)
    names = ["R", "G", "B", "A", "Z", "diffuse.R", "highlight.R", "diffuse.G", "highlight.G"]
    a = rng.random((20, 30, len(names))).astype(np.float32)
    b = a + (rng.random(a.shape) < 0.05) * rng.normal(0, 0.05, a.shape).astype(np.float32)
    ia = cmp.Image(Path("a.exr"), a, names, "openexr")
    ib = cmp.Image(Path("b.exr"), b.astype(np.float32), names, "openexr")
    for th in (
        cmp.Thresholds(fail=0.02, warn=0.005, failpercent=3.0),
        cmp.Thresholds(fail=0.01, failrelative=0.05, warn=0.001, warnrelative=0.01),
    ):
        r = cmp.compare_images(ia, ib, th)
        err, of, ow = cmp._errors(a, b.astype(np.float32), th)
        want = cmp._array_stats(err, of, ow, names, 600, th)
        assert r.stats.nfail == want.nfail and r.stats.nwarn == want.nwarn
        assert (r.stats.max_at, r.stats.max_channel) == (want.max_at, want.max_channel)
        assert r.stats.max_error == pytest.approx(want.max_error, rel=1e-6)
        assert r.stats.mean_error == pytest.approx(want.mean_error, rel=1e-5)
        assert r.stats.rms_error == pytest.approx(want.rms_error, rel=1e-5)
        assert set(r.per_aov) == {"beauty", "Z", "diffuse", "highlight"}
        for g, s in r.per_aov.items():
            idx = [i for i, n in enumerate(names) if cmp.aov_of(n) == g]
            w = cmp._array_stats(
                err[..., idx], of[..., idx], ow[..., idx], [names[i] for i in idx], 600, th
            )
            assert (s.nfail, s.nwarn, s.max_channel, s.verdict) == (
                w.nfail,
                w.nwarn,
                w.max_channel,
                w.verdict,
            ), g
        for j, n in enumerate(names):
            assert r.per_channel[n].nfail == int(of[..., j].sum()), n
    same = cmp.compare_images(ia, ia)
    assert same.code == cmp.PASS and same.per_aov["diffuse"].max_error == 0.0


def test_folders_skip_non_frames_and_diffs_get_distinct_names(tmp_path):
    """Two render folders: the contact sheet and key map are not frames (skipped, and
    said); the EXR and PNG of one frame each get their own diff image."""
    a, b = tmp_path / "a", tmp_path / "b"
    for d, bump in ((a, 0.0), (b, 0.3)):
        d.mkdir()
        _frame(d, "shot", 1, bump=bump)
        px = np.full((16, 16, 4), 255, np.uint8)
        px[4, 4, 0] = 55 if bump else 255
        write_png(d / "shot.0001.png", px)
        write_png(
            d / ("contact_sheet.png" if d == a else "keymap.png"), np.zeros((4, 4, 3), np.uint8)
        )
    r = tsuya("compare", a, b, "--diff", tmp_path / "diffs", "-o", tmp_path / "signed", "-abs")
    assert r.returncode == 2, r.stdout
    assert (
        "skipped 2 images that are not frames (NAME.####.exr|png): contact_sheet.png, keymap.png"
        in r.stdout
    )
    assert "2 pairs: 2 FAILURE -> FAILURE" in r.stdout
    assert sorted(p.name for p in (tmp_path / "diffs").iterdir()) == [
        "shot.0001.exr.diff.png",
        "shot.0001.png.diff.png",
    ]
    d, _ = read_pixels_raw(tmp_path / "diffs" / "shot.0001.png.diff.png")
    assert round(float(d[4, 4, 0]) * 255) == 200 and float(d[5, 5, 0]) == 0.0
    assert (tmp_path / "signed" / "shot.0001.exr.diff.png").is_file()


def test_idiff_o_writes_the_signed_difference_scaled(tmp_path):
    a = np.zeros((8, 8, 4), np.float32)
    b = a.copy()
    a[2, 3, 0], b[5, 6, 1] = 0.25, 0.5
    write_exr(tmp_path / "a.exr", a, list("RGBA"), ["float"] * 4)
    write_exr(tmp_path / "b.exr", b, list("RGBA"), ["float"] * 4)
    for extra, want_g in (([], -1.0), (["-abs"], 1.0)):
        out = tmp_path / f"d{len(extra)}.exr"
        r = tsuya(
            "compare", tmp_path / "a.exr", tmp_path / "b.exr", "-o", out, "-scale", "2", *extra
        )
        assert r.returncode == 2, r.stdout + r.stderr
        d, info = read_pixels_raw(out)
        assert info["channels"] == list("RGBA")
        assert float(d[2, 3, 0]) == pytest.approx(0.5) and float(d[5, 6, 1]) == pytest.approx(
            want_g
        )
        assert float(np.abs(d).sum()) == pytest.approx(1.5)
