r"""Beer-Lambert transmittance of a homogeneous medium.

.. math:: t(d) = \exp(-\sigma_t\, d)

A camera sees one-way attenuation; a LiDAR sees the two-way value :math:`\exp(-2\alpha R)`.
Infinite distance (sky) gives :math:`t = 0`; zero distance gives :math:`t = 1`.

References
----------
.. [1] E. J. McCartney, *Optics of the Atmosphere*, Wiley, 1976.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from fogsim.physics.checks import real_array


def _check(distance_m: ArrayLike, sigma_t_per_m: ArrayLike, name: str) -> tuple[np.ndarray, np.ndarray]:
    """The checks of :func:`transmittance` and :func:`optical_depth`: distances >= 0 (``inf``
    allowed, no NaN), extinction finite >= 0 as a scalar or one value per channel (C,)."""
    d = real_array(distance_m, name, lo=0.0, allow_inf=True,
                   expected="distances >= 0 in metres (inf for sky)")
    s = real_array(sigma_t_per_m, "sigma_t_per_m", lo=0.0, max_ndim=1,
                   expected="finite extinctions >= 0 in 1/m (a scalar, or one per channel)")
    return d, s


def transmittance(distance_m: ArrayLike, sigma_t_per_m: ArrayLike, *,
                  name: str = "distance_m") -> np.ndarray:
    r"""One-way transmittance :math:`t = \exp(-\sigma_t d)` (float64).

    Parameters
    ----------
    distance_m : array_like
        Distance along the ray in metres, ``>= 0``; ``inf`` for sky (gives 0).
    sigma_t_per_m : float or array_like
        Extinction coefficient in 1/m, ``>= 0``. An array of shape (C,) gives a per-channel result
        of shape ``distance.shape + (C,)`` (wavelength-dependent extinction).
    name : str
        Name used in error messages.

    Returns
    -------
    t : ndarray of float64 in [0, 1]
    """
    d, s = _check(distance_m, sigma_t_per_m, name)
    if s.ndim == 0:
        if s == 0:
            return np.ones_like(d)
        with np.errstate(over="ignore"):  # s d beyond 1.8e308 is inf: t = 0, as at the sky
            return np.exp(-s * d)
    with np.errstate(invalid="ignore", over="ignore"):
        t = np.exp(-d[..., None] * s)
    t[..., s == 0] = 1.0
    return t


def optical_depth(distance_m: ArrayLike, sigma_t_per_m: ArrayLike, *,
                  name: str = "distance_m") -> np.ndarray:
    r"""Optical depth :math:`\tau = \sigma_t d` of a homogeneous path (float64), with the inputs
    and shapes of :func:`transmittance` (whose :math:`t = e^{-\tau}`): an (C,) extinction gives
    ``distance.shape + (C,)``; clear air (:math:`\sigma_t = 0`) gives 0 also at ``inf``."""
    d, s = _check(distance_m, sigma_t_per_m, name)
    with np.errstate(invalid="ignore", over="ignore"):  # 0 * inf is fixed below; huge d s is inf
        tau = d * s if s.ndim == 0 else d[..., None] * s
    if s.ndim == 0:
        return np.zeros_like(d) if s == 0 else tau
    tau[..., s == 0] = 0.0
    return tau
