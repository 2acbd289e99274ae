"""Exposure of photometric renders (pure numpy; docs/rendering.md#light-levels-and-exposure).

fogsim's renderers output absolute luminance (linear RGB, ``Y`` in cd/m^2): ~10^3-10^4 cd/m^2 by
day, ~10^-2-10 cd/m^2 at night. A display image needs an exposure ``k`` (``display = k L``):

* :func:`auto_exposure` -- Reinhard et al. (2002, "Photographic tone reproduction for digital
  images", SIGGRAPH, eq. 1-2): the log-average luminance ``L_avg = exp(mean(log(delta + Y)))``
  maps to the ``key`` (0.18, middle grey), ``k = key / L_avg``. Robust: the mean is taken over
  the pixels between the ``low`` and ``high`` luminance percentiles, so a few lamps, the sun's
  glint or black pixels do not set the exposure. For the hard ``clip`` tone curve the exposure
  is also capped so that the ``white_percentile`` (99th) luminance maps to at most 1 (a bright
  sky would otherwise clip, and fog, whose airlight approaches the sky, with it);
* :func:`exposure_from_ev` -- a camera's exposure value at ISO 100 (saturation-based sensitivity,
  ISO 12232; Lagarde & de Rousiers 2014, "Moving Frostbite to physically based rendering"):
  ``k = 1 / (1.2 * 2^EV100)``, ``L_max = 1.2 * 2^EV100`` cd/m^2 saturates;
  :func:`ev100_from_luminance` is the reflected-light meter, ``EV100 = log2(L_avg S / K)`` with
  ``S = 100``, ``K = 12.5``.

>>> import numpy as np
>>> img = np.full((4, 4, 3), 2000.0)  # a uniform 2000 cd/m^2 view
>>> round(auto_exposure(img) * 2000.0, 6)  # the log-average maps to the key
0.18
>>> round(exposure_from_ev(15.0) * 1.2 * 2 ** 15, 6)  # sunny-16 daylight: EV100 15
1.0
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fogsim.errors import FogsimInputError
from fogsim.scene.model import _real

__all__ = ["DEFAULT_KEY", "EV100_RANGE", "auto_exposure", "ev100_from_luminance", "exposure_from_ev",
           "log_average_luminance", "resolve_exposure"]

#: Reinhard's middle-grey key.
DEFAULT_KEY = 0.18
#: Exposure values (EV100) :func:`exposure_from_ev` takes: beyond +-1000 the exposure or the
#: saturating luminance ``1.2 * 2^EV100`` leaves float64 (2^1000 ~ 1e301). Scenes span about
#: -6 (starlight) to 20 (sunlit snow).
EV100_RANGE = (-1000.0, 1000.0)
_WEIGHTS = np.array([0.2126, 0.7152, 0.0722])


def _luminance(radiance_linear: Any) -> np.ndarray:
    a = np.asarray(radiance_linear, dtype=np.float64)
    if a.ndim < 1 or a.shape[-1] != 3 or a.size == 0:
        raise FogsimInputError(f"radiance_linear: expected an (..., 3) RGB array, got {a.shape}")
    y = np.nan_to_num(a, nan=0.0, posinf=0.0, neginf=0.0) @ _WEIGHTS
    return np.maximum(y, 0.0).reshape(-1)


def log_average_luminance(radiance_linear: Any, *, low: float = 1.0, high: float = 99.0,
                          delta: float = 1e-4) -> float:
    """Reinhard's log-average luminance ``exp(mean(log(delta + Y)))`` (cd/m^2) over the pixels
    whose luminance ``Y`` lies between the ``low`` and ``high`` percentiles (0 and 100: all)."""
    if not (0.0 <= low < high <= 100.0):
        raise FogsimInputError(f"low={low!r}, high={high!r}: expected 0 <= low < high <= 100 "
                               "(percentiles)")
    if not (math.isfinite(delta) and delta > 0):
        raise FogsimInputError(f"delta={delta!r}: expected a luminance > 0 cd/m^2")
    y = _luminance(radiance_linear)
    lo, hi = np.percentile(y, [low, high])
    sel = y[(y >= lo) & (y <= hi)]
    if sel.size == 0:
        sel = y
    return float(np.exp(np.mean(np.log(delta + sel))))


def auto_exposure(radiance_linear: Any, key: float = DEFAULT_KEY, *, low: float = 1.0,
                  high: float = 99.0, delta: float = 1e-4,
                  white_percentile: float | None = None) -> float:
    """Exposure ``key / L_avg`` that maps the robust log-average luminance
    (:func:`log_average_luminance`) of ``radiance_linear`` (..., 3) to ``key``.

    ``delta`` (cd/m^2) keeps black pixels finite in the logarithm (Reinhard's small delta;
    1e-4 cd/m^2 is below a moonless night sky). An all-black image gives ``key / delta``.
    ``white_percentile`` (e.g. 99): at most ``1 / Y_p``, so that no more than ``100 - p`` % of
    the pixels exceed 1 (for a clipping tone curve); None: no cap.
    """
    if not (math.isfinite(key) and key > 0):
        raise FogsimInputError(f"key={key!r}: expected a key value > 0 (0.18: middle grey)")
    k = float(key) / log_average_luminance(radiance_linear, low=low, high=high, delta=delta)
    if white_percentile is not None:
        if not (0.0 < white_percentile <= 100.0):
            raise FogsimInputError(f"white_percentile={white_percentile!r}: expected None or a "
                                   "percentile in (0, 100]")
        yw = float(np.percentile(_luminance(radiance_linear), white_percentile))
        if yw > 0:
            k = min(k, 1.0 / yw)
    return k


def exposure_from_ev(ev100: float) -> float:
    """Exposure ``1 / (1.2 * 2^ev100)`` of a camera at ``ev100`` (exposure value at ISO 100,
    saturation-based): luminance ``1.2 * 2^ev100`` cd/m^2 maps to 1. ``ev100`` is a number in
    :data:`EV100_RANGE` (-1000 to 1000)."""
    lo, hi = EV100_RANGE
    ev = _real(ev100, "ev100", f"a finite exposure value from {lo:g} to {hi:g}",
               lambda v: lo <= v <= hi)
    return 1.0 / (1.2 * 2.0 ** ev)


def ev100_from_luminance(luminance_cd_m2: float) -> float:
    """Exposure value at ISO 100 of a reflected-light meter reading ``luminance_cd_m2``:
    ``log2(L * 100 / 12.5)`` (calibration constant K = 12.5)."""
    y = _real(luminance_cd_m2, "luminance_cd_m2", "a luminance > 0", lambda v: v > 0)
    return math.log2(y * 100.0 / 12.5)


#: ``white_percentile`` of the auto exposure per tone curve (the Reinhard curve compresses
#: highlights itself).
WHITE_PERCENTILE = {"clip": 99.0, "reinhard": None}


def resolve_exposure(exposure: Any, radiance_linear: Any, curve: str = "clip") -> float:
    """A numeric exposure: ``"auto"`` -> :func:`auto_exposure` of ``radiance_linear`` for the
    tone ``curve`` (``"clip"``: highlights capped at the 99th percentile); a number > 0 as it is."""
    if isinstance(exposure, str):
        if exposure.strip().lower() != "auto":
            raise FogsimInputError(f"exposure={exposure!r}: expected 'auto' or a number > 0")
        return auto_exposure(radiance_linear, white_percentile=WHITE_PERCENTILE.get(curve))
    try:
        e = float(exposure)
    except (TypeError, ValueError):
        raise FogsimInputError(f"exposure={exposure!r}: expected 'auto' or a number > 0") from None
    if not (math.isfinite(e) and e > 0):
        raise FogsimInputError(f"exposure={exposure!r}: expected 'auto' or a number > 0")
    return e
