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
from fogsim.physics.checks import native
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


_ENC_CELLS = 4096


def _srgb_code_bounds() -> np.ndarray:
    # boundary between code k and k+1 is the sRGB value (k + 0.5)/255, in linear light
    return srgb_to_linear((np.arange(255, dtype=np.float64) + 0.5) / 255.0)


_UNIT = np.arange(256, dtype=np.float64) / 255.0
_LUT = srgb_to_linear(_UNIT)
_BOUNDS = _srgb_code_bounds()
_START = np.searchsorted(_BOUNDS, np.arange(_ENC_CELLS + 1) / _ENC_CELLS, side="right").astype(np.int64)


@numba.njit(cache=True, nogil=True)
def _to_uint8_f32(x, out):  # pragma: no cover - numba
    # the float64 operations of to_uint8's numpy path, one pass (no float64 temporaries)
    for i in range(x.size):
        a = np.float64(x[i]) * 255.0
        if a > 255.0:
            a = 255.0
        elif not a >= 0.0:  # NaN -> 0, as np.clip + astype give on x86 (tests pin it)
            a = 0.0
        out[i] = np.uint8(np.floor(a + 0.5))


def to_uint8(x: np.ndarray) -> np.ndarray:
    """Float in [0, 1] -> uint8 with MATLAB ``im2uint8`` rounding (half away from zero, saturated:
    values outside [0, 1], ``inf`` included, give 0 or 255). A scalar gives a uint8 scalar; NaN is
    refused (it has no code)."""
    xa = np.asarray(x)
    if xa.dtype.kind not in "biuf":
        raise FogsimInputError(f"x: expected real values in [0, 1], got {xa.dtype}")
    if xa.dtype.kind == "f" and xa.size and np.isnan(xa.min()):  # min propagates NaN
        raise FogsimInputError(f"x: contains {int(np.isnan(xa).sum())} NaN; expected values in [0, 1]")
    if xa.dtype == np.float32 and xa.size >= 65536:  # one compiled pass, the same numbers
        xc = np.ascontiguousarray(xa)
        out = np.empty(xc.shape, np.uint8)
        _to_uint8_f32(xc.reshape(-1), out.reshape(-1))
        return out
    a = np.asarray(np.asarray(xa, dtype=np.float64) * 255.0)  # 0-d stays an array (np.clip out=)
    np.clip(a, 0.0, 255.0, out=a)
    return np.floor(a + 0.5).astype(np.uint8)


def check_transmittance(t: np.ndarray, shape: tuple[int, int], name: str = "transmittance") -> np.ndarray:
    """Validate a transmittance map for an (H, W) image: (H, W) or (H, W, 3), uint8 or float in [0, 1]."""
    a = native(np.asarray(t))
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


def check_image(clear: np.ndarray) -> np.ndarray:
    a = native(np.asarray(clear))
    if a.ndim != 3 or a.shape[2] != 3:
        raise FogsimInputError(f"image: expected an (H, W, 3) RGB image, got shape {a.shape}")
    if a.shape[0] < 1 or a.shape[1] < 1:
        raise FogsimInputError(f"image: empty (shape {a.shape}); expected at least 1x1 pixels")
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
    output : {"uint8", "float", "linear"}
        8-bit sRGB (reference rounding), float64 sRGB-encoded in [0, 1], or (physical mode only)
        the float64 linear-light sum before clipping and encoding, to which further linear terms
        can be added (:mod:`fogsim.image.night`).

    Returns
    -------
    foggy : ndarray (H, W, 3)
    """
    mode = normalize_mode(mode)
    if output not in ("uint8", "float", "linear"):
        raise FogsimInputError(f"output={output!r}: expected 'uint8', 'float' or 'linear'")
    if output == "linear" and mode != "physical":
        raise FogsimInputError("output='linear' is only defined for mode='physical'")
    img = check_image(clear)
    t = check_transmittance(transmittance, img.shape[:2])
    t3 = np.ascontiguousarray(t if t.ndim == 3 else t[..., None])
    L = np.asarray(airlight, dtype=np.float64).reshape(-1)
    if L.size == 1:
        L = np.repeat(L, 3)
    if L.shape != (3,) or not np.isfinite(L).all() or L.min() < 0 or L.max() > 1:
        raise FogsimInputError(f"airlight={airlight!r}: expected 3 values in [0, 1]")
    if img.dtype == np.uint8 and output == "uint8":
        from fogsim.image._fused import (
            compose_u8,  # the one compose kernel (also the fused path's)
        )

        return compose_u8(img, t3, L, mode)
    if output == "linear" and img.dtype == np.uint8:
        # decoded by the 256-entry table: the same values as srgb_to_linear(img / 255)
        out = t3 * _LUT[img]
        out += (1.0 - t3) * srgb_to_linear(L)
        return out
    R = img.astype(np.float64) / 255.0 if img.dtype == np.uint8 else img.astype(np.float64)
    if mode == "reference":
        out = t3 * R + (1.0 - t3) * L
    elif output == "linear":
        out = t3 * srgb_to_linear(R)
        out += (1.0 - t3) * srgb_to_linear(L)
        return out
    else:
        out = linear_to_srgb(t3 * srgb_to_linear(R) + (1.0 - t3) * srgb_to_linear(L))
    return to_uint8(out) if output == "uint8" else out
