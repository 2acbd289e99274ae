r"""Composition of a foggy image with the atmospheric scattering model (Koschmieder's law).

.. math:: I(x) = t(x)\, R(x) + (1 - t(x))\, L

with the clear image :math:`R`, transmittance :math:`t` and airlight :math:`L`.

Two modes:

* ``"reference"`` -- on sRGB code values as read (value/255), as Foggy Cityscapes does
  (``docs/reference_algorithms.md#composition-and-8-bit-output``). Bit-exact with the reference for 8-bit output.
* ``"physical"`` -- physically (``"linear"`` is its old name): decode sRGB to linear light, compose, encode
  once (``docs/physics.md#atmospheric-scattering-model-koschmieder``, ``docs/physics.md#srgb-and-linear-light``). The airlight is given (or estimated) in sRGB and decoded like the image.

8-bit output is ``round_half_away(255 x)`` saturated to [0, 255] (MATLAB ``im2uint8``).
A wavelength-dependent transmittance of shape (H, W, 3) is accepted in both modes.
"""

from __future__ import annotations

import numba
import numpy as np

from fogsim.errors import FogsimInputError
from fogsim.physics.color import linear_to_srgb, srgb_to_linear

MODES = ("reference", "physical")


def normalize_mode(mode: str) -> str:
    """``"physical"`` or ``"reference"``; ``"linear"`` is the old spelling of ``"physical"``
    (accepted for one release with a :class:`FutureWarning`)."""
    if mode == "linear":
        import warnings

        warnings.warn('mode="linear" is deprecated and will be removed in fogsim 0.3; '
                      'say mode="physical" (the same physical linear-light mode)',
                      FutureWarning, stacklevel=3)
        return "physical"
    if mode not in MODES:
        raise FogsimInputError(f"mode={mode!r}: expected one of {', '.join(MODES)}")
    return mode


@numba.njit(cache=True, inline="always", nogil=True)
def _round_u8(v: float) -> np.uint8:  # pragma: no cover - numba
    # round half away from zero, saturated (MATLAB im2uint8); int() truncates = floor for x >= 0
    x = v * 255.0
    if x <= 0.0:
        return np.uint8(0)
    if x >= 255.0:
        return np.uint8(255)
    f = int(x)
    return np.uint8(f + 1 if x - f >= 0.5 else f)


@numba.njit(cache=True, inline="always")
def _spread_t_row(t, y, t3):  # pragma: no cover - numba
    """Row y of t (H, W, 1|3) spread to the interleaved channel order of an RGB row (3W,)."""
    W = t.shape[1]
    if t.shape[2] == 1:
        for x in range(W):
            tv = t[y, x, 0]
            t3[3 * x] = tv
            t3[3 * x + 1] = tv
            t3[3 * x + 2] = tv
    else:
        for x in range(W):
            t3[3 * x] = t[y, x, 0]
            t3[3 * x + 1] = t[y, x, 1]
            t3[3 * x + 2] = t[y, x, 2]


@numba.njit(cache=True)
def _compose_reference_u8(img, t, L, unit):  # pragma: no cover - numba
    # Row-wise over the interleaved buffer so that the inner loop is contiguous and vectorises:
    # t is spread to the 3 channels of a row first. R = v / 255.0 (MATLAB im2double; the same
    # correctly rounded division as numpy's), rounding half away from zero, saturated.
    H, W = img.shape[0], img.shape[1]
    out = np.empty((H, W, 3), np.uint8)
    fi = img.reshape(H, W * 3)
    fo = out.reshape(H, W * 3)
    n = 3 * W
    Lrow = np.empty(n)
    for j in range(n):
        Lrow[j] = L[j % 3]
    t3 = np.empty(n)
    for y in range(H):
        _spread_t_row(t, y, t3)
        for j in range(n):
            tv = t3[j]
            v = tv * (np.float64(fi[y, j]) / 255.0) + (1.0 - tv) * Lrow[j]
            xx = min(max(v * 255.0, 0.0), 255.0)
            f = np.int32(xx)
            fo[y, j] = np.uint8(f + np.int32(xx - f >= 0.5))
    return out


_ENC_CELLS = 4096


@numba.njit(cache=True)
def _compose_linear_u8(img, t, L_lin, lut, bounds, start):  # pragma: no cover - numba
    # bounds[k]: linear value where the 8-bit sRGB code switches from k to k+1 (k = 0..254);
    # start[j]: the code of linear value j / 4096. Each 1/4096 cell holds at most one boundary
    # (the smallest code step in linear light is 1/(12.92*255) > 1/4096), so one check is exact.
    # Row-wise over the interleaved buffer (contiguous inner loops), as the reference kernel.
    H, W = img.shape[0], img.shape[1]
    out = np.empty((H, W, 3), np.uint8)
    fi = img.reshape(H, W * 3)
    fo = out.reshape(H, W * 3)
    n3 = 3 * W
    cells = start.shape[0] - 1
    Lrow = np.empty(n3)
    for j in range(n3):
        Lrow[j] = L_lin[j % 3]
    t3 = np.empty(n3)
    v = np.empty(n3)
    for y in range(H):
        _spread_t_row(t, y, t3)
        for j in range(n3):
            tv = t3[j]
            v[j] = min(max(tv * lut[fi[y, j]] + (1.0 - tv) * Lrow[j], 0.0), 1.0)
        for j in range(n3):
            vj = v[j]
            k = start[int(vj * cells)]
            kb = k if k < 255 else 254
            fo[y, j] = np.uint8(k + np.int64((k < 255) & (vj >= bounds[kb])))
    return out


def _srgb_code_bounds() -> np.ndarray:
    # boundary between code k and k+1 is the sRGB value (k + 0.5)/255, in linear light
    return srgb_to_linear((np.arange(255, dtype=np.float64) + 0.5) / 255.0)


_UNIT = np.arange(256, dtype=np.float64) / 255.0
_LUT = srgb_to_linear(_UNIT)
_BOUNDS = _srgb_code_bounds()
_START = np.searchsorted(_BOUNDS, np.arange(_ENC_CELLS + 1) / _ENC_CELLS, side="right").astype(np.int64)


def to_uint8(x: np.ndarray) -> np.ndarray:
    """Float in [0, 1] -> uint8 with MATLAB ``im2uint8`` rounding (half away from zero, saturated)."""
    a = np.asarray(x, dtype=np.float64) * 255.0
    np.clip(a, 0.0, 255.0, out=a)
    return np.floor(a + 0.5).astype(np.uint8)


def check_transmittance(t: np.ndarray, shape: tuple[int, int], name: str = "transmittance") -> np.ndarray:
    """Validate a transmittance map for an (H, W) image: (H, W) or (H, W, 3), uint8 or float in [0, 1]."""
    a = np.asarray(t)
    if a.shape not in (shape, shape + (1,), shape + (3,)):
        raise FogsimInputError(f"{name}: shape {a.shape} does not match the image {shape} "
                               "(expected (H, W) or (H, W, 3))")
    if a.dtype == np.uint8:
        return a.astype(np.float64) / 255.0
    if a.dtype == np.uint16:
        return a.astype(np.float64) / 65535.0
    if not np.issubdtype(a.dtype, np.floating):
        raise FogsimInputError(f"{name}: transmittance of type {a.dtype}; expected float in [0, 1], "
                               "uint8 (t = v/255) or uint16 (t = v/65535)")
    af = a.astype(np.float64, copy=False)
    bad = ~np.isfinite(af)
    if bad.any():
        raise FogsimInputError(f"{name}: transmittance contains {int(bad.sum())} NaN or infinite "
                               "values; expected finite values in [0, 1]")
    lo, hi = float(af.min()), float(af.max())
    if lo < 0 or hi > 1:
        raise FogsimInputError(f"{name}: values outside [0, 1] (min {lo:g}, max {hi:g})")
    return af


def _check_image(clear: np.ndarray) -> np.ndarray:
    a = np.asarray(clear)
    if a.ndim != 3 or a.shape[2] != 3:
        raise FogsimInputError(f"image: expected an (H, W, 3) RGB image, got shape {a.shape}")
    if a.dtype == np.uint8:
        return a
    if not np.issubdtype(a.dtype, np.floating):
        raise FogsimInputError(f"image: expected uint8 or float RGB in [0, 1], got {a.dtype}")
    if not np.isfinite(a).all() or a.min() < 0 or a.max() > 1:
        raise FogsimInputError("image: float values must be finite and in [0, 1]")
    return a


def compose_fog(clear: np.ndarray, transmittance: np.ndarray, airlight: np.ndarray, *,
                mode: str = "reference", output: str = "uint8") -> np.ndarray:
    """Compose a foggy image, :math:`I = tR + (1-t)L` (see the module docstring).

    Parameters
    ----------
    clear : ndarray (H, W, 3)
        Clear image, uint8 sRGB or float sRGB-encoded in [0, 1].
    transmittance : ndarray (H, W) or (H, W, 3)
        t in [0, 1] (float) or as 8-bit PNG values (uint8, t = v/255).
    airlight : array_like (3,) or float
        Airlight L in [0, 1], sRGB-encoded (as the image).
    mode : {"reference", "physical"}
        Compose on sRGB code values (reference) or in linear light (physical).
    output : {"uint8", "float"}
        8-bit sRGB (reference rounding) or float64 sRGB-encoded in [0, 1].

    Returns
    -------
    foggy : ndarray (H, W, 3)
    """
    mode = normalize_mode(mode)
    if output not in ("uint8", "float"):
        raise FogsimInputError(f"output={output!r}: expected 'uint8' or 'float'")
    img = _check_image(clear)
    t = check_transmittance(transmittance, img.shape[:2])
    t3 = np.ascontiguousarray(t if t.ndim == 3 else t[..., None])
    L = np.asarray(airlight, dtype=np.float64).reshape(-1)
    if L.size == 1:
        L = np.repeat(L, 3)
    if L.shape != (3,) or not np.isfinite(L).all() or L.min() < 0 or L.max() > 1:
        raise FogsimInputError(f"airlight={airlight!r}: expected 3 values in [0, 1]")
    if img.dtype == np.uint8 and output == "uint8":
        if mode == "reference":
            return _compose_reference_u8(np.ascontiguousarray(img), t3, L, _UNIT)
        return _compose_linear_u8(np.ascontiguousarray(img), t3, srgb_to_linear(L), _LUT,
                                  _BOUNDS, _START)
    R = img.astype(np.float64) / 255.0 if img.dtype == np.uint8 else img.astype(np.float64)
    if mode == "reference":
        out = t3 * R + (1.0 - t3) * L
    else:
        out = linear_to_srgb(t3 * srgb_to_linear(R) + (1.0 - t3) * srgb_to_linear(L))
    return to_uint8(out) if output == "uint8" else out
