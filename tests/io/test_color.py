"""The sRGB transfer functions (io/color.py): known values, inverse, dtypes, the LUT."""

from __future__ import annotations

import numpy as np
import pytest

from tsuya.io.color import decode_lut, srgb_decode, srgb_encode, to_srgb8


def test_srgb_curves_known_values_and_inverse():
    assert srgb_decode(np.array([0.0]))[0] == 0.0
    assert srgb_decode(np.array([1.0]))[0] == pytest.approx(1.0, abs=1e-15)
    assert srgb_decode(np.array([0.04045]))[0] == pytest.approx(0.04045 / 12.92, rel=1e-15)
    assert srgb_decode(np.array([0.5]))[0] == pytest.approx(0.21404114048223255, rel=1e-12)
    assert srgb_encode(np.array([0.0031308]))[0] == pytest.approx(0.0031308 * 12.92, rel=1e-15)
    x = np.linspace(0, 1, 1001)
    assert np.max(np.abs(srgb_encode(srgb_decode(x)) - x)) < 1e-12
    assert srgb_decode(np.float32(0.5) * np.ones(3, np.float32)).dtype == np.float32
    assert srgb_decode(np.arange(3)).dtype == np.float64


def test_lut_is_the_curve_on_every_code():
    lut = decode_lut(256)
    assert lut.shape == (256,) and lut.dtype == np.float32
    np.testing.assert_array_equal(lut, srgb_decode(np.arange(256) / 255.0).astype(np.float32))


def test_to_srgb8_clips_and_rounds():
    got = to_srgb8(np.array([-1.0, 0.0, 0.21404114048223255, 1.0, 7.0]))
    np.testing.assert_array_equal(got, [0, 0, 128, 255, 255])
