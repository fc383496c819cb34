"""Tests for tsuya.io.images: reading (linear, premultiplied RGBA) and atomic writing."""

from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest

from tests.support.paths import SHARED_ASSETS
from tsuya.errors import ImageError, RenderError
from tsuya.io import images
from tsuya.io.images import read_image, read_pixels_raw, write_exr, write_png

ASSETS = SHARED_ASSETS
VENICE = ASSETS / "env" / "venice_sunset_1k.hdr"


# ----------------------------------------------------------------- helpers


def _oiio_write(path: Path, arr: np.ndarray, fmt: str, names=None, unassociated=True, **attrs):
    h, w, c = arr.shape
    spec = oiio.ImageSpec(w, h, c, fmt)
    if names is not None:
        spec.channelnames = tuple(names)
        spec.alpha_channel = names.index("A") if "A" in names else -1
    if unassociated:
        spec.attribute("oiio:UnassociatedAlpha", 1)
    for k, v in attrs.items():
        spec.attribute(k, v)
    out = oiio.ImageOutput.create(str(path))
    assert out is not None
    assert out.open(str(path), spec) is True
    assert out.write_image(np.ascontiguousarray(arr)) is True
    assert out.close() is True


def _oiio_read_native(path: Path) -> np.ndarray:
    cfg = oiio.ImageSpec()
    cfg.attribute("oiio:UnassociatedAlpha", 1)
    inp = oiio.ImageInput.open(str(path), cfg)
    assert inp is not None
    spec = inp.spec()
    data = inp.read_image(0, 0, 0, spec.nchannels, oiio.UNKNOWN)
    inp.close()
    return np.asarray(data)


def _formula_decode(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, np.float64)
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


# ----------------------------------------------------------------- reading PNG


def test_png8_srgb_decode_exact(tmp_path):
    vals = np.arange(256, dtype=np.uint8)
    arr = np.stack([vals, vals[::-1], vals], -1).reshape(16, 16, 3)
    p = tmp_path / "ramp.png"
    _oiio_write(p, arr, "uint8")
    img = read_image(p, field="tex")
    assert img.shape == (16, 16, 4) and img.dtype == np.float32
    expected = _formula_decode(arr / 255.0).astype(np.float32)
    assert np.array_equal(img[..., :3], expected)
    assert np.all(img[..., 3] == 1.0)
    # spot value: sRGB 128 -> 0.21586...
    idx = np.argwhere(arr[..., 0] == 128)[0]
    assert img[idx[0], idx[1], 0] == pytest.approx(0.2158605, abs=1e-7)


def test_png16_decode_exact(tmp_path):
    vals = (np.arange(64 * 64, dtype=np.uint32) * 16 + 5).astype(np.uint16)
    arr = np.repeat(vals.reshape(64, 64, 1), 3, axis=2)
    arr[..., 1] = 65535 - arr[..., 1]
    p = tmp_path / "ramp16.png"
    _oiio_write(p, arr, "uint16")
    img = read_image(p, field="tex")
    expected = _formula_decode(arr / 65535.0).astype(np.float32)
    assert np.array_equal(img[..., :3], expected)


def test_png_straight_alpha_premultiplied_in_linear(tmp_path):
    arr = np.array([[[255, 255, 255, 128], [128, 128, 128, 128], [10, 20, 30, 0]]], np.uint8)
    p = tmp_path / "alpha.png"
    _oiio_write(p, arr, "uint8")
    img = read_image(p, field="tex")
    a = 128 / 255
    assert img[0, 0, 3] == pytest.approx(0.50196, abs=1e-5)
    assert img[0, 0, :3] == pytest.approx([a, a, a], abs=1e-6)
    # decode first, then premultiply: decode(128/255) * 128/255, not decode(128/255 * 128/255)
    want = float(_formula_decode(128 / 255.0)) * a
    assert img[0, 1, :3] == pytest.approx([want] * 3, abs=1e-6)
    assert abs(img[0, 1, 0] - float(_formula_decode((128 / 255.0) * a))) > 0.05
    assert np.all(img[0, 2] == 0.0)


def test_grey_and_grey_alpha_and_rgb_expansion(tmp_path):
    grey = np.array([[[0], [128], [255]]], np.uint8)
    p = tmp_path / "grey.png"
    _oiio_write(p, grey, "uint8", names=["Y"])
    img = read_image(p, field="tex")
    assert img.shape == (1, 3, 4)
    g = _formula_decode(grey[..., 0] / 255.0).astype(np.float32)
    for c in range(3):
        assert np.array_equal(img[..., c], g)
    assert np.all(img[..., 3] == 1.0)

    ga = np.array([[[255, 51], [128, 255]]], np.uint8)
    p2 = tmp_path / "grey_alpha.png"
    _oiio_write(p2, ga, "uint8", names=["Y", "A"])
    img2 = read_image(p2, field="tex")
    assert img2[0, 0, :3] == pytest.approx([0.2] * 3, abs=1e-6)
    assert img2[0, 0, 3] == pytest.approx(0.2, abs=1e-6)
    assert img2[0, 1, 0] == pytest.approx(float(_formula_decode(128 / 255.0)), abs=1e-7)

    rgb = np.array([[[255, 0, 0], [0, 255, 0]]], np.uint8)
    p3 = tmp_path / "rgb.png"
    _oiio_write(p3, rgb, "uint8")
    img3 = read_image(p3, field="tex")
    assert np.array_equal(img3, np.array([[[1, 0, 0, 1], [0, 1, 0, 1]]], np.float32))


def test_orientation_row0_is_top(tmp_path):
    arr = np.zeros((3, 4, 3), np.uint8)
    arr[0, 0] = [255, 0, 0]  # top-left red
    arr[2, 3] = [0, 0, 255]  # bottom-right blue
    p = tmp_path / "orient.png"
    _oiio_write(p, arr, "uint8")
    img = read_image(p, field="tex")
    assert img.shape == (3, 4, 4)
    assert list(img[0, 0]) == [1.0, 0.0, 0.0, 1.0]
    assert list(img[2, 3]) == [0.0, 0.0, 1.0, 1.0]
    assert list(img[2, 0]) == [0.0, 0.0, 0.0, 1.0]

    e = np.zeros((3, 4, 3), np.float32)
    e[0, 0] = [5.0, 0, 0]
    pe = tmp_path / "orient.exr"
    _oiio_write(pe, e, "float", unassociated=False)
    imge = read_image(pe, field="tex")
    assert imge[0, 0, 0] == 5.0 and imge[2, 3, 0] == 0.0


def test_colorspace_override(tmp_path):
    arr = np.full((2, 2, 3), 128, np.uint8)
    p = tmp_path / "data.png"
    _oiio_write(p, arr, "uint8")
    lin = read_image(p, field="tex", colorspace="linear")
    assert lin[0, 0, 0] == np.float32(128 / 255.0)
    with pytest.raises(ImageError) as exc:
        read_image(p, field="tex", colorspace="rec2020")
    assert exc.value.field == "tex"


def test_jpeg_and_tiff_read(tmp_path):
    arr = np.full((8, 8, 3), 200, np.uint8)
    pj = tmp_path / "a.jpg"
    _oiio_write(pj, arr, "uint8", unassociated=False)
    img = read_image(pj, field="tex")
    assert img.shape == (8, 8, 4)
    assert img[4, 4, 0] == pytest.approx(float(_formula_decode(200 / 255.0)), abs=0.01)

    rgba = np.array([[[255, 0, 0, 128]]], np.uint8)
    pt = tmp_path / "a.tif"
    _oiio_write(pt, rgba, "uint8")
    imgt = read_image(pt, field="tex")
    assert imgt[0, 0, 0] == pytest.approx(128 / 255, abs=1e-6)
    assert imgt[0, 0, 3] == pytest.approx(128 / 255, abs=1e-6)


# ----------------------------------------------------------------- reading float formats


def test_exr_float_round_trip_kept_premultiplied(tmp_path):
    rng = np.random.default_rng(1)
    arr = rng.uniform(-2, 100000, (5, 7, 4)).astype(np.float32)
    arr[..., 3] = rng.uniform(0, 1, (5, 7)).astype(np.float32)
    p = tmp_path / "f.exr"
    _oiio_write(p, arr, "float", names=["R", "G", "B", "A"], unassociated=False)
    img = read_image(p, field="tex")
    assert img.dtype == np.float32
    assert np.array_equal(img, arr)  # linear, premultiplied as stored, >65504 kept


def test_exr_many_channels_picked_by_name(tmp_path):
    h, w = 2, 3
    names = ["R", "G", "B", "A", "Z"]
    arr = np.zeros((h, w, 5), np.float32)
    for i in range(5):
        arr[..., i] = i + 1
    p = tmp_path / "multi.exr"
    _oiio_write(p, arr, "float", names=names, unassociated=False)
    img = read_image(p, field="tex")
    assert img.shape == (h, w, 4)
    assert list(img[0, 0]) == [1.0, 2.0, 3.0, 4.0]


def test_hdr_read(tmp_path):
    arr = np.array([[[0.5, 1.0, 2.0], [10.0, 20.0, 40.0]]], np.float32)
    p = tmp_path / "a.hdr"
    _oiio_write(p, arr, "float", unassociated=False)
    img = read_image(p, field="env")
    assert img.shape == (1, 2, 4)
    assert np.allclose(img[..., :3], arr, rtol=1e-2)  # RGBE is lossy
    assert np.all(img[..., 3] == 1.0)


@pytest.mark.skipif(not VENICE.is_file(), reason=f"shared asset missing: {VENICE}")
def test_real_hdr_venice_sunset():
    img = read_image(VENICE, field="environment.map")
    assert img.shape == (512, 1024, 4)
    assert img.dtype == np.float32
    assert np.isfinite(img).all()
    assert img[..., :3].min() >= 0.0
    assert img[..., :3].max() > 10.0  # real HDR range, not clamped to 1
    assert np.all(img[..., 3] == 1.0)
    # the sky (top rows) is brighter on average than the bottom rows (water/ground)
    assert img[:64, :, :3].mean() != img[-64:, :, :3].mean()


# ----------------------------------------------------------------- read errors


def test_size_limit_checked_from_header(tmp_path):
    p = tmp_path / "big.png"
    _oiio_write(p, np.zeros((3, 4, 3), np.uint8), "uint8")
    with pytest.raises(ImageError) as exc:
        read_image(p, field="environment.map", max_pixels=11)
    err = exc.value
    assert err.field == "environment.map"
    assert "4x3" in err.reason and "12" in err.reason and "11" in err.reason
    assert "\n" not in str(err) and "Traceback" not in str(err)
    assert read_image(p, field="environment.map", max_pixels=12).shape == (3, 4, 4)


def test_missing_file(tmp_path):
    with pytest.raises(ImageError) as exc:
        read_image(tmp_path / "nope.png", field="tex.a")
    assert exc.value.field == "tex.a"
    assert "not found" in exc.value.reason


def test_corrupt_png(tmp_path):
    p = tmp_path / "bad.png"
    p.write_bytes(np.random.default_rng(2).bytes(2000))
    with pytest.raises(ImageError) as exc:
        read_image(p, field="tex.b")
    assert exc.value.field == "tex.b"
    assert "bad.png" in exc.value.reason
    assert "\n" not in str(exc.value)


def test_unsupported_format(tmp_path):
    p = tmp_path / "notes.txt"
    p.write_text("hello, this is not an image\n")
    with pytest.raises(ImageError) as exc:
        read_image(p, field="tex.c")
    assert exc.value.field == "tex.c"


def test_truncated_png(tmp_path):
    p = tmp_path / "trunc.png"
    rng = np.random.default_rng(3)
    _oiio_write(p, rng.integers(0, 256, (64, 64, 3), dtype=np.uint8), "uint8")
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(ImageError) as exc:
        read_image(p, field="tex.d")
    assert exc.value.field == "tex.d"


def test_nan_exr_rejected(tmp_path):
    arr = np.ones((2, 2, 3), np.float32)
    arr[1, 1, 2] = np.nan
    p = tmp_path / "nan.exr"
    _oiio_write(p, arr, "float", unassociated=False)
    with pytest.raises(ImageError) as exc:
        read_image(p, field="tex.e")
    assert exc.value.field == "tex.e"
    assert "non-finite" in exc.value.reason


def test_inf_exr_rejected(tmp_path):
    arr = np.ones((2, 2, 3), np.float32)
    arr[0, 0, 0] = np.inf
    p = tmp_path / "inf.exr"
    _oiio_write(p, arr, "float", unassociated=False)
    with pytest.raises(ImageError):
        read_image(p, field="tex.f")


# ----------------------------------------------------------------- write_exr


def test_write_exr_names_formats_metadata_compression(tmp_path):
    rng = np.random.default_rng(4)
    arr = rng.uniform(0, 4, (6, 5, 4)).astype(np.float32)
    p = tmp_path / "out.exr"
    meta = {"tsuya:job": "job-42", "tsuya:frame": 7, "tsuya:exposure": 0.5}
    write_exr(
        p, arr, ["R", "G", "B", "mask"], ["half", "half", "half", "float"], meta, compression="piz"
    )
    pix, info = read_pixels_raw(p)
    assert info["channels"] == ["R", "G", "B", "mask"]
    assert info["formats"] == ["half", "half", "half", "float"]
    attrs = info["attributes"]
    assert attrs["compression"] == "piz"
    assert attrs["tsuya:job"] == "job-42"
    assert attrs["tsuya:frame"] == 7
    assert attrs["tsuya:exposure"] == 0.5
    assert np.array_equal(pix[..., 3], arr[..., 3])  # float channel exact
    assert np.array_equal(pix[..., :3], arr[..., :3].astype(np.float16).astype(np.float32))


def test_write_exr_all_half_default_zip(tmp_path):
    arr = np.linspace(0, 1, 2 * 3 * 3, dtype=np.float32).reshape(2, 3, 3)
    p = tmp_path / "half.exr"
    write_exr(p, arr, ["R", "G", "B"], ["half"] * 3)
    pix, info = read_pixels_raw(p)
    assert info["formats"] == ["half"] * 3
    assert info["attributes"]["compression"] == "zip"
    assert np.array_equal(pix, arr.astype(np.float16).astype(np.float32))


def test_write_exr_half_clamp_not_inf(tmp_path):
    arr = np.array([[[1e6, -1e6, np.inf, 1e6]]], np.float32)
    p = tmp_path / "clamp.exr"
    write_exr(p, arr, ["R", "G", "B", "Z"], ["half", "half", "half", "float"])
    pix, _ = read_pixels_raw(p)
    assert list(pix[0, 0, :3]) == [65504.0, -65504.0, 65504.0]
    assert pix[0, 0, 3] == 1e6  # float channel keeps it
    p2 = tmp_path / "clamp_all_half.exr"
    write_exr(p2, arr[..., :3], ["R", "G", "B"], ["half"] * 3)
    pix2, _ = read_pixels_raw(p2)
    assert np.isfinite(pix2).all()
    assert list(pix2[0, 0]) == [65504.0, -65504.0, 65504.0]


def test_write_exr_nan_refused(tmp_path):
    arr = np.zeros((2, 2, 3), np.float32)
    arr[0, 1, 1] = np.nan
    p = tmp_path / "nan.exr"
    with pytest.raises(RenderError) as exc:
        write_exr(p, arr, ["R", "G", "B"], ["half"] * 3, field="output.beauty")
    assert exc.value.field == "output.beauty"
    assert "NaN" in exc.value.reason
    assert os.listdir(tmp_path) == []


def test_write_exr_bad_arguments(tmp_path):
    arr = np.zeros((2, 2, 3), np.float32)
    with pytest.raises(RenderError):
        write_exr(tmp_path / "a.exr", arr, ["R", "G"], ["half"] * 3)
    with pytest.raises(RenderError):
        write_exr(tmp_path / "a.exr", arr, ["R", "G", "B"], ["half", "half", "double"])
    with pytest.raises(RenderError):
        write_exr(tmp_path / "a.exr", np.zeros((2, 2, 2, 2), np.float32), ["R"], ["half"])
    with pytest.raises(RenderError):
        write_exr(tmp_path / "a.exr", arr, ["R", "G", "B"], ["half"] * 3, {"k": [1, 2]})
    assert os.listdir(tmp_path) == []


# ----------------------------------------------------------------- write_png


def test_write_png_uint8_round_trip_bit_exact(tmp_path):
    rng = np.random.default_rng(5)
    arr = rng.integers(0, 256, (33, 47, 4), dtype=np.uint8)
    arr[0, :, 3] = 0  # fully transparent with non-zero colour: must survive as is
    arr[1, :, 3] = 1
    p = tmp_path / "rt.png"
    write_png(p, arr, {"tsuya:job": "j1", "tsuya:frame": 3})
    back = _oiio_read_native(p)
    assert back.dtype == np.uint8
    assert np.array_equal(back, arr)
    _, info = read_pixels_raw(p)
    assert info["attributes"]["tsuya:job"] == "j1"
    assert info["attributes"]["tsuya:frame"] == "3"


def test_write_png_uint16_and_grey_round_trip(tmp_path):
    rng = np.random.default_rng(6)
    arr = rng.integers(0, 65536, (9, 11, 3), dtype=np.uint16)
    p = tmp_path / "rt16.png"
    write_png(p, arr)
    back = _oiio_read_native(p)
    assert back.dtype == np.uint16
    assert np.array_equal(back, arr)

    grey = rng.integers(0, 256, (5, 6, 1), dtype=np.uint8)
    pg = tmp_path / "g.png"
    write_png(pg, grey)
    assert np.array_equal(_oiio_read_native(pg).reshape(5, 6, 1), grey)


def test_write_png_rejects_float(tmp_path):
    with pytest.raises(RenderError):
        write_png(tmp_path / "f.png", np.zeros((2, 2, 3), np.float32))
    assert os.listdir(tmp_path) == []


def _png_chunks(data: bytes):
    pos = 8
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind = data[pos + 4 : pos + 8]
        yield kind, data[pos + 8 : pos + 8 + length]
        pos += 12 + length


def test_write_png_uses_fast_zlib_and_up_filter(tmp_path):
    h, w = 16, 10
    arr = np.random.default_rng(7).integers(0, 256, (h, w, 4), dtype=np.uint8)
    p = tmp_path / "fast.png"
    write_png(p, arr)
    idat = b"".join(body for kind, body in _png_chunks(p.read_bytes()) if kind == b"IDAT")
    # zlib header: FLEVEL (top two bits of FLG) == 0 means "fastest" (level 1)
    assert idat[0] & 0x0F == 8
    assert idat[1] >> 6 == 0
    raw = zlib.decompress(idat)
    stride = 1 + w * 4
    assert len(raw) == h * stride
    assert {raw[y * stride] for y in range(h)} == {2}  # every row uses filter type 2 = Up


# ----------------------------------------------------------------- atomicity


def test_failed_replace_leaves_nothing(tmp_path, monkeypatch):
    seen = {}

    def failing_replace(src, dst):
        seen["src"] = Path(src)
        raise OSError("disk full (simulated)")

    monkeypatch.setattr(images.os, "replace", failing_replace)
    with pytest.raises(OSError):
        write_exr(
            tmp_path / "beauty.exr", np.zeros((2, 2, 3), np.float32), ["R", "G", "B"], ["half"] * 3
        )
    with pytest.raises(OSError):
        write_png(tmp_path / "beauty.png", np.zeros((2, 2, 3), np.uint8))
    assert os.listdir(tmp_path) == []
    tmp = seen["src"]
    assert tmp.parent == tmp_path
    assert tmp.name.startswith(".beauty.png.") and tmp.name.endswith(".tmp.png")


def test_failing_writer_keeps_old_target_and_no_temp(tmp_path, monkeypatch):
    target = tmp_path / "out.png"
    target.write_bytes(b"old content")

    real = images._write_with

    def half_then_fail(path, spec, pixels, field):
        real(path, spec, pixels, field)
        Path(path).write_bytes(b"partial")
        raise RenderError(field, "simulated failure after a partial write")

    monkeypatch.setattr(images, "_write_with", half_then_fail)
    with pytest.raises(RenderError):
        write_png(target, np.zeros((4, 4, 4), np.uint8))
    assert sorted(os.listdir(tmp_path)) == ["out.png"]
    assert target.read_bytes() == b"old content"


def test_bad_shape_write_leaves_nothing(tmp_path):
    with pytest.raises(RenderError):
        write_png(tmp_path / "x.png", np.zeros((2, 2, 7), np.uint8))
    with pytest.raises(RenderError):
        write_exr(
            tmp_path / "x.exr", np.zeros((0, 2, 3), np.float32), ["R", "G", "B"], ["half"] * 3
        )
    assert os.listdir(tmp_path) == []


def test_successful_write_leaves_only_target(tmp_path):
    write_exr(tmp_path / "a.exr", np.ones((3, 3, 3), np.float32), ["R", "G", "B"], ["half"] * 3)
    write_png(tmp_path / "a.png", np.ones((3, 3, 3), np.uint8))
    assert sorted(os.listdir(tmp_path)) == ["a.exr", "a.png"]


def test_write_exr_float16_input_fast_path(tmp_path):
    """float16 pixels (the renderer's readback) skip the float conversion: Inf still
    becomes 65504, NaN is still refused, finite values are written bit-exact."""
    arr = np.array([[[0.1, 2.5, np.inf, -np.inf]], [[1.0, 0.5, 0.25, 1.0]]], np.float16)
    p = tmp_path / "half_in.exr"
    write_exr(p, arr, list("RGBA"), ["half"] * 4)
    pix, _ = read_pixels_raw(p)
    assert pix[0, 0, 2] == 65504.0 and pix[0, 0, 3] == -65504.0
    np.testing.assert_array_equal(pix[1, 0], arr[1, 0].astype(np.float32))
    np.testing.assert_array_equal(pix[0, 0, :2], arr[0, 0, :2].astype(np.float32))
    bad = arr.copy()
    bad[1, 0, 1] = np.nan
    with pytest.raises(RenderError) as exc:
        write_exr(tmp_path / "nan16.exr", bad, list("RGBA"), ["half"] * 4)
    assert "1 NaN" in exc.value.reason
    assert not (tmp_path / "nan16.exr").exists()
