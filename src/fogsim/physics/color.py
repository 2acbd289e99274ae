r"""Colour encodings: sRGB transfer functions (IEC 61966-2-1) and grey/luminance weights.

The atmospheric scattering model is linear in *radiance*; composing fog on sRGB code values
(as Foggy Cityscapes does) is a convention, not physics. fogsim's ``linear`` mode decodes with
:func:`srgb_to_linear`, composes, and encodes with :func:`linear_to_srgb`.
"""

from __future__ import annotations

from typing import Final

import numpy as np
from numpy.typing import ArrayLike

from fogsim.errors import FogsimInputError
from fogsim.physics.checks import native

#: MATLAB ``rgb2gray`` weights: first row of inv(NTSC YIQ matrix), on *encoded* values.
MATLAB_RGB2GRAY_WEIGHTS: Final[tuple[float, float, float]] = (
    0.298936021293775, 0.587043074451121, 0.114020904255103)
#: Rec. 709 / sRGB luminance weights, on *linear* values.
REC709_LUMINANCE_WEIGHTS: Final[tuple[float, float, float]] = (0.2126, 0.7152, 0.0722)


def _float_values(values: ArrayLike, name: str) -> np.ndarray:
    """A float array without NaN: integer codes are refused (they are not values in [0, 1])."""
    a = np.asarray(values)
    if a.dtype.kind in "biu":
        raise FogsimInputError(f"{name}: got {a.dtype} values; expected floats in [0, 1] (divide "
                               "8-bit codes by 255, 16-bit codes by 65535)")
    if a.dtype.kind != "f":
        raise FogsimInputError(f"{name}: expected float values in [0, 1], got {a.dtype}")
    if a.size and np.isnan(a.min()):  # min propagates NaN
        raise FogsimInputError(f"{name}: contains {int(np.isnan(a).sum())} NaN; expected float "
                               "values in [0, 1]")
    return a


def srgb_to_linear(encoded: ArrayLike) -> np.ndarray:
    r"""Decode sRGB values in [0, 1] to linear light (IEC 61966-2-1); float32 stays float32.

    .. math:: c_{lin} = c/12.92 \;(c \le 0.04045), \quad ((c+0.055)/1.055)^{2.4} \text{ otherwise}

    The input must be floats (integer or bool arrays are refused: divide 8-bit codes by 255) and
    contain no NaN; values outside [0, 1] follow the same two formulas.
    """
    c = native(np.asarray(_float_values(encoded, "encoded")))
    if c.dtype == np.float32:  # float32 in, float32 out (3x faster; within 2e-7 of float64)
        # np.asarray: a ufunc gives a scalar for 0-d input, which np.copyto cannot write into
        out = np.asarray(np.power((np.maximum(c, np.float32(0.04045)) + np.float32(0.055))
                                  / np.float32(1.055), np.float32(2.4)))
        np.copyto(out, c / np.float32(12.92), where=c <= np.float32(0.04045))
        return out
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((np.maximum(c, 0.04045) + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(linear: ArrayLike) -> np.ndarray:
    r"""Encode linear values to sRGB in [0, 1]; the input is clipped to [0, 1] first (so ``inf``
    encodes as 1); NaN is refused; float32 stays float32 (computed in float32), every other input
    is computed in float64.

    .. math:: c = 12.92\,l \;(l \le 0.0031308), \quad 1.055\,l^{1/2.4} - 0.055 \text{ otherwise}
    """
    a = native(np.asarray(linear))
    if a.dtype.kind not in "biuf":
        raise FogsimInputError(f"linear: expected real values, got {a.dtype}")
    if a.dtype.kind == "f" and a.size and np.isnan(a.min()):
        raise FogsimInputError(f"linear: contains {int(np.isnan(a).sum())} NaN; expected linear "
                               "values (clipped to [0, 1])")
    if a.dtype == np.float32:  # float32 in, float32 out (3x faster; within 2e-7 of float64)
        lin = np.clip(a, np.float32(0.0), np.float32(1.0))
        out = np.asarray(np.power(np.maximum(lin, np.float32(0.0031308)), np.float32(1.0 / 2.4)))
        out *= np.float32(1.055)
        out -= np.float32(0.055)
        np.copyto(out, lin * np.float32(12.92), where=lin <= np.float32(0.0031308))
        return out
    lin = np.clip(np.asarray(a, dtype=np.float64), 0.0, 1.0)
    return np.where(lin <= 0.0031308, 12.92 * lin,
                    1.055 * np.maximum(lin, 0.0031308) ** (1.0 / 2.4) - 0.055)


def srgb_uint8_to_linear_lut() -> np.ndarray:
    """Lookup table (256,) float64 of linear values for each 8-bit sRGB code."""
    return srgb_to_linear(np.arange(256, dtype=np.float64) / 255.0)


def _rgb(values: ArrayLike, name: str) -> np.ndarray:
    a = np.asarray(values, dtype=np.float64)
    if a.ndim == 0 or a.shape[-1] != 3:
        raise FogsimInputError(f"{name}: expected RGB values of shape (..., 3), got shape {a.shape}")
    return a


def rgb_to_gray_matlab(rgb: ArrayLike) -> np.ndarray:
    """MATLAB ``rgb2gray`` luma of encoded RGB values (..., 3) -> (...)."""
    a = _rgb(rgb, "rgb")
    w = MATLAB_RGB2GRAY_WEIGHTS
    return a[..., 0] * w[0] + a[..., 1] * w[1] + a[..., 2] * w[2]


def luminance(linear_rgb: ArrayLike) -> np.ndarray:
    """Rec. 709 relative luminance Y of linear RGB (..., 3) -> (...)."""
    a = _rgb(linear_rgb, "linear_rgb")
    w = REC709_LUMINANCE_WEIGHTS
    return a[..., 0] * w[0] + a[..., 1] * w[1] + a[..., 2] * w[2]
