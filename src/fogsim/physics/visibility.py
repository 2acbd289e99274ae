r"""Visibility conventions: meteorological optical range (MOR) and extinction.

Koschmieder's law gives the apparent contrast of a black object against the horizon sky,
:math:`C(d) = C_0 \exp(-\sigma_t d)`. The *visibility* is the distance at which the contrast has
fallen to a threshold :math:`\varepsilon`:

.. math::  V = -\ln(\varepsilon) / \sigma_t

Two thresholds are in use, and fogsim never mixes them silently:

* ``contrast=0.05`` -- the **meteorological optical range** (WMO), :math:`V = \ln 20/\sigma_t
  \approx 2.9957/\sigma_t`. Used by Foggy Cityscapes, SynFog, Hahner et al. (LiDAR). fogsim's default.
* ``contrast=0.02`` -- the classic Koschmieder **visual range**, :math:`V = 3.912/\sigma_t`.
  Used by HazeRD and FoHIS.

References
----------
.. [1] H. Koschmieder, "Theorie der horizontalen Sichtweite", Beitr. Phys. freien Atm., 1924.
.. [2] C. Sakaridis, D. Dai, L. Van Gool, "Semantic Foggy Scene Understanding with Synthetic
       Data", IJCV 2018.
"""

from __future__ import annotations

import math
from typing import Final

import numpy as np
from numpy.typing import ArrayLike

from fogsim.errors import FogsimInputError
from fogsim.physics.checks import real_array, real_scalar, show

#: Contrast threshold of the meteorological optical range (WMO, 5 %).
CONTRAST_MOR: Final[float] = 0.05
#: Contrast threshold of the classic Koschmieder visual range (2 %).
CONTRAST_VISUAL_RANGE: Final[float] = 0.02

#: Foggy Cityscapes extinction coefficients in 1/m (Sakaridis et al. 2018), by name.
FOGGY_CITYSCAPES_BETAS_PER_M: Final[dict[str, float]] = {
    "light": 0.005,  # MOR ~ 599 m
    "medium": 0.01,  # MOR ~ 300 m
    "dense": 0.02,  # MOR ~ 150 m
}


def check_contrast(contrast: float, name: str = "contrast") -> float:
    """A contrast threshold in (0, 1) as a float; values within 1e-7 (relative) of the named
    conventions 0.05 (MOR) and 0.02 (visual range), such as ``np.float32(0.05)``, are snapped to
    them exactly, so that a fog stated at 5 % is always an MOR."""
    c = real_scalar(contrast, name, lo=0.0, hi=1.0, lo_open=True, hi_open=True,
                    expected="a contrast threshold in (0, 1), e.g. 0.05 (MOR) or 0.02 (visual range)")
    for named in (CONTRAST_MOR, CONTRAST_VISUAL_RANGE):
        if abs(c - named) <= 1e-7 * named:
            return named
    return c


def mor_to_extinction(mor_m: ArrayLike, contrast: float = CONTRAST_MOR) -> float | np.ndarray:
    r"""Extinction coefficient from a visibility distance.

    .. math:: \sigma_t = -\ln(\varepsilon) / V

    Parameters
    ----------
    mor_m : float or array_like
        Visibility in metres (> 0). With the default ``contrast`` this is the MOR.
    contrast : float, optional
        Contrast threshold :math:`\varepsilon`: 0.05 (MOR, default) or 0.02 (visual range).

    Returns
    -------
    sigma_t_per_m : float or ndarray
        Extinction coefficient in 1/m.

    Examples
    --------
    >>> round(mor_to_extinction(299.5732273553991), 12)
    0.01
    """
    c = check_contrast(contrast)
    v = real_array(mor_m, "mor_m", lo=0.0, lo_open=True, expected="visibilities > 0 in metres")
    with np.errstate(over="ignore"):
        out = -math.log(c) / v
    if not np.all(np.isfinite(out)):  # a subnormal visibility
        raise FogsimInputError(f"mor_m={show(mor_m)}: too small, the extinction -ln(contrast)/mor_m "
                               "overflows; expected a visibility > 0 in metres")
    return float(out) if out.ndim == 0 else out


def extinction_to_mor(sigma_t_per_m: ArrayLike, contrast: float = CONTRAST_MOR) -> float | np.ndarray:
    r"""Visibility distance from an extinction coefficient, :math:`V = -\ln(\varepsilon)/\sigma_t`.

    Parameters
    ----------
    sigma_t_per_m : float or array_like
        Extinction coefficient in 1/m (> 0). Image papers call it beta, LiDAR papers alpha.
    contrast : float, optional
        0.05 (MOR, default) or 0.02 (visual range).

    Returns
    -------
    mor_m : float or ndarray
        Visibility in metres.
    """
    c = check_contrast(contrast)
    s = real_array(sigma_t_per_m, "sigma_t_per_m", lo=0.0, lo_open=True,
                   expected="finite extinctions > 0 in 1/m")
    with np.errstate(over="ignore"):
        out = -math.log(c) / s
    if not np.all(np.isfinite(out)):
        raise FogsimInputError(f"sigma_t_per_m={show(sigma_t_per_m)}: too small, the visibility "
                               "-ln(contrast)/sigma_t_per_m overflows; expected an extinction > 0 in 1/m")
    return float(out) if out.ndim == 0 else out


def foggy_cityscapes_beta(name: str) -> float:
    """Extinction coefficient (1/m) of a named Foggy Cityscapes density: light, medium, dense."""
    try:
        return FOGGY_CITYSCAPES_BETAS_PER_M[name]
    except KeyError:
        raise FogsimInputError(f"fog preset {name!r}: expected one of "
                               f"{', '.join(FOGGY_CITYSCAPES_BETAS_PER_M)}") from None
