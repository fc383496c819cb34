"""The reference cache (tsuya.bench.refcache): a second call with the same parts reads
what the first stored, bit for bit; other parts, or another image in a file, compute
again; off without TSUYA_REFERENCE_CACHE; a damaged entry is computed again."""

from __future__ import annotations

import numpy as np

from tsuya.bench import refcache
from tsuya.io.digests import file_digest
from tsuya.io.images import write_exr


def test_hits_misses_and_damage(tmp_path, monkeypatch):
    calls = []

    def compute():
        calls.append(1)
        return {"beauty": np.full((4, 5, 4), len(calls), np.float64), "id": np.arange(3)}

    monkeypatch.delenv(refcache.ENV, raising=False)
    refcache.cached(("a",), compute)
    refcache.cached(("a",), compute)
    assert len(calls) == 2  # off: nothing stored

    monkeypatch.setenv(refcache.ENV, str(tmp_path / "cache"))
    first = refcache.cached(("a", 1), compute)
    again = refcache.cached(("a", 1), compute)
    assert len(calls) == 3
    assert set(again) == {"beauty", "id"}
    assert np.array_equal(again["beauty"], first["beauty"]) and again["beauty"].dtype == np.float64
    refcache.cached(("a", 2), compute)
    assert len(calls) == 4

    assert len(list((tmp_path / "cache").glob("*.npz"))) == 2  # one entry a key, no leftovers
    for p in (tmp_path / "cache").iterdir():
        p.write_bytes(b"not an npz")
    assert refcache.cached(("a", 1), compute)["beauty"][0, 0, 0] == 5
    assert len(calls) == 5


def test_an_image_is_known_by_its_pixels(tmp_path):
    img = np.random.default_rng(1).random((8, 8, 4)).astype(np.float32)
    write_exr(tmp_path / "a.exr", img, list("RGBA"), ["float"] * 4)
    write_exr(tmp_path / "b.exr", img, list("RGBA"), ["float"] * 4)
    img[3, 3, 0] += 0.5
    write_exr(tmp_path / "c.exr", img, list("RGBA"), ["float"] * 4)
    a, b, c = (file_digest(tmp_path / f"{n}.exr") for n in "abc")
    assert a == b != c
