r"""sRGB -> CIELAB with the constants of MATLAB ``rgb2lab`` (the DBF colour reference).

The conversion (docs/reference_algorithms.md#segment-descriptors) is

.. math::
    c_{lin} &= \begin{cases} c / 12.92 & c \le 0.04045 \\
               \left(\frac{c + 0.055}{1.055}\right)^{2.4} & \text{otherwise} \end{cases} \\
    (X, Y, Z)^T &= M\, (r_{lin}, g_{lin}, b_{lin})^T, \qquad
    M = \begin{pmatrix} 0.4124 & 0.3576 & 0.1805 \\ 0.2126 & 0.7152 & 0.0722 \\
                        0.0193 & 0.1192 & 0.9505 \end{pmatrix} \\
    f(t) &= \begin{cases} t^{1/3} & t > (6/29)^3 \\
            t\,(29/3)^3/116 + 16/116 & \text{otherwise} \end{cases} \\
    L^* &= 116 f(Y/Y_n) - 16, \quad a^* = 500\,(f(X/X_n) - f(Y/Y_n)), \quad
    b^* = 200\,(f(Y/Y_n) - f(Z/Z_n))

with the white :math:`(X_n, Y_n, Z_n) = (0.9504, 1, 1.0888)` and the sRGB matrix rounded to four
digits, as the Octave image package documents MATLAB's ``rgb2lab``. These constants differ
slightly from the CIE/IEC values (e.g. ``skimage.color.rgb2lab``): expect differences of ~1e-2.
The dual-reference cross-bilateral filter of Foggy Cityscapes-DBF (Sakaridis et al., ECCV 2018)
uses this conversion. SLIC's own Lab variant (docs/reference_algorithms.md#slic-superpixels) is a
different function.
"""

from __future__ import annotations

import numba
import numpy as np

from fogsim.errors import FogsimInputError

#: sRGB (linear) -> XYZ, MATLAB ``rgb2lab`` constants (rounded to 4 digits).
SRGB_TO_XYZ_MATLAB = np.array([[0.4124, 0.3576, 0.1805],
                               [0.2126, 0.7152, 0.0722],
                               [0.0193, 0.1192, 0.9505]])
#: Reference white of MATLAB ``rgb2lab`` (D65, 4 digits).
WHITE_D65_MATLAB = (0.9504, 1.0, 1.0888)

_EPS_CIE = (6.0 / 29.0) ** 3
_KAPPA_CIE = (29.0 / 3.0) ** 3


def _linearize(c: np.ndarray) -> np.ndarray:
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


_LUT_U8 = _linearize(np.arange(256, dtype=np.float64) / 255.0)


def _f(t: np.ndarray) -> np.ndarray:
    return np.where(t > _EPS_CIE, np.cbrt(t), t * _KAPPA_CIE / 116.0 + 16.0 / 116.0)


@numba.njit(cache=True, inline="always")
def _popcount64(x):  # pragma: no cover - numba
    x = x - ((x >> np.uint64(1)) & np.uint64(0x5555555555555555))
    x = (x & np.uint64(0x3333333333333333)) + ((x >> np.uint64(2)) & np.uint64(0x3333333333333333))
    x = (x + (x >> np.uint64(4))) & np.uint64(0x0F0F0F0F0F0F0F0F)
    return np.int64((x * np.uint64(0x0101010101010101)) >> np.uint64(56))


@numba.njit(cache=True)
def _dedupe_u8(rgb):  # pragma: no cover - numba
    """Distinct colours of an (N, 3) uint8 array sorted by 0xRRGGBB, and each pixel's index.

    A 2^24-bit presence bitmap (2 MiB) with per-word prefix popcounts gives the rank of a colour.
    """
    n = rgb.shape[0]
    nw = 1 << 18
    bits = np.zeros(nw, np.uint64)
    one = np.uint64(1)
    for p in range(n):
        key = (np.int64(rgb[p, 0]) << 16) | (np.int64(rgb[p, 1]) << 8) | np.int64(rgb[p, 2])
        bits[key >> 6] |= one << np.uint64(key & 63)
    rank = np.empty(nw, np.int64)
    k = 0
    for w in range(nw):
        rank[w] = k
        k += _popcount64(bits[w])
    colours = np.empty((k, 3), np.uint8)
    m = 0
    for w in range(nw):
        b = bits[w]
        if b == 0:
            continue
        for i in range(64):
            if (b >> np.uint64(i)) & one:
                key = w * 64 + i
                colours[m, 0] = (key >> 16) & 255
                colours[m, 1] = (key >> 8) & 255
                colours[m, 2] = key & 255
                m += 1
    inv = np.empty(n, np.int32)
    for p in range(n):
        key = (np.int64(rgb[p, 0]) << 16) | (np.int64(rgb[p, 1]) << 8) | np.int64(rgb[p, 2])
        w = key >> 6
        below = bits[w] & ((one << np.uint64(key & 63)) - one)
        inv[p] = rank[w] + _popcount64(below)
    return colours, inv


def unique_colours_u8(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct colours of a uint8 RGB image and the index of each pixel's colour.

    Parameters
    ----------
    rgb : ndarray (..., 3) uint8

    Returns
    -------
    colours : ndarray (K, 3) uint8
        Sorted by the packed value 0xRRGGBB.
    index : ndarray (...) int32
        ``colours[index]`` equals ``rgb``.
    """
    a = np.asarray(rgb)
    if a.dtype != np.uint8 or a.ndim < 1 or a.shape[-1] != 3:
        raise FogsimInputError(f"rgb: expected an (..., 3) uint8 array, got {a.dtype} {a.shape}")
    colours, inv = _dedupe_u8(np.ascontiguousarray(a.reshape(-1, 3)))
    return colours, inv.reshape(a.shape[:-1])


def _lab_from_linear(lin: np.ndarray) -> np.ndarray:
    M = SRGB_TO_XYZ_MATLAB
    r, g, b = lin[..., 0], lin[..., 1], lin[..., 2]
    fx = _f((M[0, 0] * r + M[0, 1] * g + M[0, 2] * b) / WHITE_D65_MATLAB[0])
    fy = _f((M[1, 0] * r + M[1, 1] * g + M[1, 2] * b) / WHITE_D65_MATLAB[1])
    fz = _f((M[2, 0] * r + M[2, 1] * g + M[2, 2] * b) / WHITE_D65_MATLAB[2])
    out = np.empty(lin.shape, dtype=np.float64)
    out[..., 0] = 116.0 * fy - 16.0
    out[..., 1] = 500.0 * (fx - fy)
    out[..., 2] = 200.0 * (fy - fz)
    return out


def rgb_to_lab_matlab(rgb: np.ndarray) -> np.ndarray:
    r"""CIELAB of an sRGB image with MATLAB ``rgb2lab``'s constants (see the module docstring).

    Parameters
    ----------
    rgb : ndarray (..., 3)
        sRGB-encoded image: uint8 (scaled by 1/255, as MATLAB ``im2double``) or float in [0, 1].

    Returns
    -------
    lab : ndarray (..., 3) float64
        :math:`(L^*, a^*, b^*)`; :math:`L^*` is 0 for black and 100 for white.

    References
    ----------
    .. [1] C. Sakaridis, D. Dai, S. Hecker, L. Van Gool, "Model Adaptation with Synthetic and Real
       Data for Semantic Dense Foggy Scene Understanding", ECCV 2018 (the DBF colour reference).
    .. [2] IEC 61966-2-1 (sRGB); CIE 15:2004 (CIELAB).

    Examples
    --------
    >>> rgb_to_lab_matlab(np.array([[255, 255, 255]], np.uint8)).round(6).tolist()
    [[100.0, 0.017536, -0.012245]]
    """
    a = np.asarray(rgb)
    if a.ndim < 1 or a.shape[-1] != 3:
        raise FogsimInputError(f"rgb: expected an (..., 3) RGB array, got shape {a.shape}")
    if a.dtype == np.uint8:  # evaluate once per distinct colour (elementwise, so identical)
        colours, index = unique_colours_u8(a)
        return _lab_from_linear(_LUT_U8[colours])[index]
    if np.issubdtype(a.dtype, np.floating):
        c = a.astype(np.float64)
        if not np.isfinite(c).all() or c.min(initial=0.0) < 0.0 or c.max(initial=0.0) > 1.0:
            raise FogsimInputError("rgb: float input must be finite sRGB values in [0, 1]")
        return _lab_from_linear(_linearize(c))
    raise FogsimInputError(f"rgb: expected uint8 or float in [0, 1], got {a.dtype}")
