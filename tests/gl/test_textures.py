"""gl.textures: images to half-float GL textures, clamped to the half range, rows flipped
once."""

from __future__ import annotations

import numpy as np

from tsuya.constants import HALF_MAX
from tsuya.gl import textures


def _image() -> np.ndarray:
    rng = np.random.default_rng(3)
    img = ((rng.random((37, 53, 4)) - 0.5) * 2e5).astype(np.float32)  # over half's range too
    img[0, 0, 0], img[1, 2, 3] = np.inf, -np.inf
    img[5, 6, 1] = 1.0 + 2.0**-12  # a tie between two halves: rounds to even
    return img


def test_to_half_clamps_flips_and_rounds_as_astype():
    img = _image()
    want = np.clip(img, -HALF_MAX, HALF_MAX)[::-1].astype(np.float16)
    got = textures.to_half(img)
    assert got.dtype == np.float16 and got.flags.c_contiguous
    np.testing.assert_array_equal(got.view(np.uint16), want.view(np.uint16))
    assert np.isfinite(got).all() and got.max() == HALF_MAX and got.min() == -HALF_MAX
    np.testing.assert_array_equal(got[-1], want[-1])  # row 0 of the image is GL's top row


def test_an_upload_holds_those_halves(engine):
    img = _image()
    with engine.current() as ctx:
        tex = textures.upload(ctx, img, mipmaps=False)
        try:
            back = np.frombuffer(tex.read(), np.float16).reshape(img.shape)
        finally:
            tex.release()
    np.testing.assert_array_equal(back.view(np.uint16), textures.to_half(img).view(np.uint16))
