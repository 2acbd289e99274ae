"""Colour encodings.

Conventions: docs/physics.md#srgb-and-linear-light, docs/physics.md#luminance-and-matlab-grey,
docs/physics.md#numbers-used-in-tests.
"""

from __future__ import annotations

import numpy as np
import pytest

from fogsim.physics import (
    MATLAB_RGB2GRAY_WEIGHTS,
    REC709_LUMINANCE_WEIGHTS,
    linear_to_srgb,
    luminance,
    rgb_to_gray_matlab,
    srgb_to_linear,
)
from fogsim.physics.color import srgb_uint8_to_linear_lut


def test_decode_numbers():
    assert float(srgb_to_linear(0.5)) == pytest.approx(0.2140, abs=5e-5)
    assert float(srgb_to_linear(189 / 255)) == pytest.approx(0.5089, abs=5e-5)
    assert float(srgb_to_linear(0.0)) == 0.0
    assert float(srgb_to_linear(1.0)) == pytest.approx(1.0, abs=1e-15)


def _decode_ref(c):
    return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4


def _encode_ref(v):
    return 12.92 * v if v <= 0.0031308 else 1.055 * v ** (1 / 2.4) - 0.055


def test_piecewise_formulas_against_scalar_reference():
    for c in np.linspace(0.0, 1.0, 1001):
        assert float(srgb_to_linear(c)) == pytest.approx(_decode_ref(c), rel=1e-14, abs=1e-17)
        assert float(linear_to_srgb(c)) == pytest.approx(_encode_ref(c), rel=1e-14, abs=1e-17)
    # linear segment near black
    assert float(srgb_to_linear(0.04)) == pytest.approx(0.04 / 12.92, rel=1e-15)
    assert float(linear_to_srgb(0.003)) == pytest.approx(0.003 * 12.92, rel=1e-15)


def test_round_trip_all_8bit_codes():
    codes = np.arange(256)
    lin = srgb_to_linear(codes / 255.0)
    back = np.floor(linear_to_srgb(lin) * 255.0 + 0.5).astype(int)
    np.testing.assert_array_equal(back, codes)
    np.testing.assert_array_equal(srgb_uint8_to_linear_lut(), lin)
    assert np.all(np.diff(lin) > 0)


def test_encode_clips():
    np.testing.assert_allclose(linear_to_srgb([-0.5, 1.5, 1.0]), [0.0, 1.0, 1.0], atol=1e-15, rtol=0)
    assert float(linear_to_srgb(-0.5)) == 0.0


def test_shapes_preserved():
    a = np.random.default_rng(0).random((4, 5, 3))
    assert srgb_to_linear(a).shape == a.shape
    assert linear_to_srgb(a).shape == a.shape
    np.testing.assert_allclose(linear_to_srgb(srgb_to_linear(a)), a, atol=1e-12)


def test_grey_weights():
    assert MATLAB_RGB2GRAY_WEIGHTS == (0.298936021293775, 0.587043074451121, 0.114020904255103)
    # first row of inv(NTSC YIQ matrix) (docs/physics.md#luminance-and-matlab-grey)
    yiq = np.array([[1, 0.956, 0.621], [1, -0.272, -0.647], [1, -1.106, 1.703]])
    np.testing.assert_allclose(np.linalg.inv(yiq)[0], MATLAB_RGB2GRAY_WEIGHTS, rtol=1e-12)
    assert REC709_LUMINANCE_WEIGHTS == (0.2126, 0.7152, 0.0722)
    rgb = np.array([[0.2, 0.5, 0.9], [1.0, 1.0, 1.0]])
    np.testing.assert_allclose(rgb_to_gray_matlab(rgb),
                               rgb @ np.array(MATLAB_RGB2GRAY_WEIGHTS), rtol=1e-15)
    np.testing.assert_allclose(luminance(rgb), rgb @ np.array(REC709_LUMINANCE_WEIGHTS), rtol=1e-15)
    assert float(luminance([1.0, 1.0, 1.0])) == pytest.approx(1.0, abs=1e-15)
