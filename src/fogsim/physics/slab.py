r"""Transmittance of a plane-parallel fog layer for sun and sky light: the delta-Eddington
two-stream approximation (Joseph, Wiscombe and Weinman 1976, J. Atmos. Sci. 33, 2452; two-stream
equations and Eddington coefficients of Meador and Weaver 1980, J. Atmos. Sci. 37, 630).

Delta scaling moves the forward peak :math:`f = g^2` into the direct beam:

.. math:: \tau' = (1 - \varpi f)\tau, \quad \varpi' = \frac{(1 - f)\varpi}{1 - \varpi f},
          \quad g' = \frac{g - f}{1 - f}.

The Eddington two-stream equations for the diffuse fluxes :math:`F^\pm` under a beam of cosine
:math:`\mu_0` (flux :math:`\pi F_0` normal to it) are

.. math::

    \frac{dF^+}{d\tau} = \gamma_1 F^+ - \gamma_2 F^- - \pi F_0 \varpi' \gamma_3 e^{-\tau/\mu_0},\quad
    \frac{dF^-}{d\tau} = \gamma_2 F^+ - \gamma_1 F^- + \pi F_0 \varpi' \gamma_4 e^{-\tau/\mu_0},

    \gamma_1 = \tfrac14\,[7 - \varpi'(4 + 3g')],\ \gamma_2 = -\tfrac14\,[1 - \varpi'(4 - 3g')],\
    \gamma_3 = \tfrac14\,(2 - 3g'\mu_0),\ \gamma_4 = 1 - \gamma_3,

with :math:`F^-(0) = 0` (no diffuse light on top) and :math:`F^+(\tau') = 0` (a black ground, so
the result is the layer's own transmittance). They are solved exactly with the matrix
exponential of the constant-coefficient system (stable also for conservative scattering, where
:math:`\gamma_1 = \gamma_2`). The total transmittance is
:math:`e^{-\tau'/\mu_0} + F^-(\tau')/(\mu_0 \pi F_0)`; for diffuse (overcast) incidence it is
averaged over :math:`\mu_0` with the weight :math:`2\mu_0`. (``docs/night_fog.md#sun-and-sky-under-a-thick-layer``)
"""

from __future__ import annotations

import math

import numpy as np

from fogsim.errors import FogsimInputError
from fogsim.physics.checks import real_scalar


def _eddington(tau: float, albedo: float, g: float, mu0: float) -> tuple[float, float]:
    """(total transmittance, reflectance) of the delta-scaled slab for a beam at mu0."""
    from scipy.linalg import expm

    f = g * g
    tp = (1.0 - albedo * f) * tau
    wp = min((1.0 - f) * albedo / (1.0 - albedo * f), 1.0)
    gp = (g - f) / (1.0 - f) if f < 1 else 0.0
    g1 = 0.25 * (7.0 - wp * (4.0 + 3.0 * gp))
    g2 = -0.25 * (1.0 - wp * (4.0 - 3.0 * gp))
    g3 = 0.25 * (2.0 - 3.0 * gp * mu0)
    g4 = 1.0 - g3
    # state (F+, F-, S), S = pi F0 exp(-tau/mu0) with pi F0 = 1 / mu0 (unit flux on the horizontal)
    a = np.array([[g1, -g2, -wp * g3], [g2, -g1, wp * g4], [0.0, 0.0, -1.0 / mu0]])
    m = expm(a * tp)
    s0 = 1.0 / mu0
    fplus0 = -m[0, 2] * s0 / m[0, 0]
    fminus = m[1, 0] * fplus0 + m[1, 2] * s0
    direct = math.exp(-tp / mu0)
    return direct + fminus, fplus0


def _checked(tau, albedo, g, mu0) -> tuple[float, float, float, float | None]:
    """The layer's parameters as floats, or a one-line error naming the first one out of range
    (g > -1/2: the delta-Eddington scaled asymmetry g / (1 + g) must stay above -1)."""
    t = real_scalar(tau, "tau", lo=0, expected="an optical thickness >= 0")
    a = real_scalar(albedo, "albedo", lo=0, hi=1, expected="a single-scattering albedo in [0, 1]")
    gg = real_scalar(g, "g", lo=-0.5, hi=1, lo_open=True, hi_open=True,
                     expected="an HG asymmetry parameter in (-0.5, 1) (delta-Eddington)")
    m = None if mu0 is None else real_scalar(mu0, "mu0", lo=0, hi=1, lo_open=True,
                                             expected="a cosine in (0, 1]")
    return t, a, gg, m


def slab_transmittance(tau: float, albedo: float = 1.0, g: float = 0.87,
                       mu0: float | None = None) -> float:
    r"""Total (direct + diffuse) transmittance of a fog layer of optical thickness ``tau``.

    Parameters
    ----------
    tau : float
        Vertical optical thickness of the layer (>= 0).
    albedo : float
        Single-scattering albedo (1 for fog droplets in the visible).
    g : float
        HG asymmetry parameter.
    mu0 : float, optional
        Cosine of the sun's zenith angle; ``None``: diffuse (sky) incidence.

    Returns
    -------
    float
        The factor by which sun or sky light under the layer is dimmed.

    Examples
    --------
    >>> slab_transmittance(0.0)
    1.0
    >>> 0.0 < slab_transmittance(10.0) < slab_transmittance(1.0) < 1.0
    True
    """
    t, albedo, g, mu0 = _checked(tau, albedo, g, mu0)
    if t == 0:
        return 1.0
    if mu0 is not None:
        return float(min(1.0, _eddington(t, albedo, g, mu0)[0]))
    x, w = np.polynomial.legendre.leggauss(16)
    mus = 0.5 * (x + 1.0)
    vals = np.array([_eddington(t, albedo, g, float(m))[0] for m in mus])
    return float(min(1.0, np.sum(0.5 * w * 2.0 * mus * vals)))


def slab_reflectance(tau: float, albedo: float = 1.0, g: float = 0.87, mu0: float = 1.0) -> float:
    """Reflectance of the same layer for a beam at ``mu0`` (for the energy check R + T = 1);
    the parameters as in :func:`slab_transmittance` (``mu0`` a cosine in (0, 1])."""
    if mu0 is None:
        raise FogsimInputError("mu0=None: slab_reflectance needs a beam's cosine in (0, 1]")
    t, albedo, g, mu0 = _checked(tau, albedo, g, mu0)
    if t == 0:
        return 0.0
    return float(min(1.0, max(0.0, _eddington(t, albedo, g, mu0)[1])))


__all__ = ["slab_reflectance", "slab_transmittance"]
