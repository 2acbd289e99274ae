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
the result is the layer's own transmittance). Their closed-form solution (Meador and Weaver 1980,
eqs. 14-15; :math:`\pi F_0 = 1/\mu_0`, :math:`k = \sqrt{\gamma_1^2 - \gamma_2^2}`,
:math:`\alpha_1 = \gamma_1\gamma_4 + \gamma_2\gamma_3`, :math:`\alpha_2 = \gamma_1\gamma_3 +
\gamma_2\gamma_4`) is

.. math::

    R = \frac{\varpi'\,[(1 - k\mu_0)(\alpha_2 + k\gamma_3)e^{k\tau'}
        - (1 + k\mu_0)(\alpha_2 - k\gamma_3)e^{-k\tau'} - 2k(\gamma_3 - \alpha_2\mu_0)
        e^{-\tau'/\mu_0}]}{(1 - k^2\mu_0^2)\,[(k + \gamma_1)e^{k\tau'} + (k - \gamma_1)e^{-k\tau'}]},

    T = e^{-\tau'/\mu_0}\Big[1 - \frac{\varpi'\,[(1 + k\mu_0)(\alpha_1 + k\gamma_4)e^{k\tau'}
        - (1 - k\mu_0)(\alpha_1 - k\gamma_4)e^{-k\tau'} - 2k(\gamma_4 + \alpha_1\mu_0)
        e^{\tau'/\mu_0}]}{(1 - k^2\mu_0^2)\,[(k + \gamma_1)e^{k\tau'} + (k - \gamma_1)e^{-k\tau'}]}
        \Big],

:math:`T` the total (direct + diffuse) transmittance. It is evaluated in two algebraically equal
rearrangements that contain only decaying exponentials (a thick or absorbing layer neither
overflows nor cancels): for :math:`k < 1/2` in :math:`\tanh(k\tau')/k` and
:math:`1/\cosh(k\tau')`, regular at :math:`k = 0`, where it is the conservative limit
:math:`R = [\gamma_1\tau' + (\gamma_3 - \gamma_1\mu_0)(1 - e^{-\tau'/\mu_0})]/(1 + \gamma_1\tau')
= 1 - T` (Meador and Weaver eq. 16); for :math:`k \ge 1/2` with the divided difference
:math:`\psi = (e^{-k\tau'} - e^{-\tau'/\mu_0})/(1/\mu_0 - k)`, so that the removable singularity at
:math:`k\mu_0 = 1` cancels analytically,

.. math::

    R = \frac{\varpi' \mu_0^{-1}}{D}\Big[\frac{(\alpha_2 + k\gamma_3)(1 - e^{-(k + 1/\mu_0)\tau'})}
        {k + 1/\mu_0} - (\alpha_2 - k\gamma_3)\,\psi\,e^{-k\tau'}\Big],\quad
    T = e^{-\tau'/\mu_0} + \frac{\varpi' \mu_0^{-1}}{D}\Big[(\alpha_1 + k\gamma_4)\,\psi
        - \frac{(\alpha_1 - k\gamma_4)\,e^{-k\tau'}(1 - e^{-(k + 1/\mu_0)\tau'})}{k + 1/\mu_0}\Big],

:math:`D = (k + \gamma_1) + (k - \gamma_1)e^{-2k\tau'}`. (Earlier versions integrated the system
with a matrix exponential, whose growing mode :math:`e^{k\tau'}` overflowed and cancelled for an
absorbing layer beyond :math:`\tau \approx 30`.) A non-finite result is an error, never clipped.
For diffuse (overcast) incidence :math:`T` is averaged over :math:`\mu_0` with the weight
:math:`2\mu_0` (16-point Gauss-Legendre).
(``docs/night_fog.md#sun-and-sky-under-a-thick-layer``)
"""

from __future__ import annotations

import math

import numpy as np

from fogsim.errors import FogsimError, FogsimInputError
from fogsim.physics.checks import real_scalar


_K_SPLIT = 0.5   # k below: hyperbolic form (regular at k = 0); above: divided differences


def _phi(x: float) -> float:
    """(1 - e^-x) / x for x >= 0, 1 at x = 0 (no cancellation at small x)."""
    return 1.0 if x == 0.0 else -math.expm1(-x) / x


def _eddington(tau: float, albedo: float, g: float, mu0: float) -> tuple[float, float]:
    """(total transmittance, reflectance) of the delta-scaled slab for a beam at mu0 (closed
    form, only decaying exponentials; see the module docstring)."""
    f = g * g
    tp = (1.0 - albedo * f) * tau
    one_m_w = max(0.0, (1.0 - albedo) / (1.0 - albedo * f))   # 1 - w', without cancellation
    wp = 1.0 - one_m_w
    gp = (g - f) / (1.0 - f) if f < 1 else 0.0
    g1 = 0.25 * (7.0 - wp * (4.0 + 3.0 * gp))
    g2 = -0.25 * (1.0 - wp * (4.0 - 3.0 * gp))
    g3 = 0.25 * (2.0 - 3.0 * gp * mu0)
    g4 = 1.0 - g3
    a1 = g1 * g4 + g2 * g3
    a2 = g1 * g3 + g2 * g4
    k = math.sqrt(3.0 * one_m_w * (1.0 - wp * gp))            # = sqrt(g1^2 - g2^2)
    q = 1.0 / mu0
    direct = math.exp(-tp * q)
    kt = k * tp
    if k < _K_SPLIT:
        # hyperbolic form, regular at k = 0 (conservative: R = [g1 t + (g3 - g1 mu0)(1 - E)] /
        # (1 + g1 t)); 1 - k^2 mu0^2 >= 3/4 here, since k < 1/2
        t = tp if kt == 0.0 else math.tanh(kt) / k
        if kt < 20.0:
            c = math.cosh(kt)
            sh2 = 2.0 * math.sinh(0.5 * kt) ** 2                # cosh(kt) - 1
            one_m_e = (sh2 - math.expm1(-tp * q)) / c           # 1 - E / cosh
            inv_c_m_e = (-math.expm1(-tp * q) - direct * sh2) / c   # 1 / cosh - E
        else:
            b = math.exp(-kt)
            one_m_e = 1.0 - 2.0 * direct * b / (1.0 + b * b)
            inv_c_m_e = 2.0 * b / (1.0 + b * b) - direct
        den = (1.0 - k * k * mu0 * mu0) * (1.0 + g1 * t)
        refl = wp * ((a2 - k * k * mu0 * g3) * t + (g3 - mu0 * a2) * one_m_e) / den
        diffuse = wp * ((g4 + mu0 * a1) * inv_c_m_e - (a1 + k * k * mu0 * g4) * t * direct) / den
    else:
        # divided-difference form, regular at the resonance k mu0 = 1:
        # qpsi = (e^{-k tau'} - e^{-tau'/mu0}) / (1 - k mu0) (finite also for mu0 -> 0)
        b = math.exp(-kt)
        one_m_eb = -math.expm1(-(q + k) * tp)                   # 1 - e^{-(1/mu0 + k) tau'}
        if k * mu0 < 0.5:
            qpsi = b * -math.expm1(-(q - k) * tp) / (1.0 - k * mu0)
        else:
            qpsi = q * math.exp(-min(k, q) * tp) * tp * _phi(abs(q - k) * tp)
        den = (k + g1) + (k - g1) * b * b
        refl = wp * ((a2 + k * g3) * one_m_eb / (1.0 + k * mu0) - (a2 - k * g3) * qpsi * b) / den
        diffuse = wp * ((k * g4 + a1) * qpsi - (a1 - k * g4) * b * one_m_eb / (1.0 + k * mu0)) / den
    return direct + diffuse, refl


def _finite(value: float, what: str, tau, albedo, g, mu0) -> float:
    """``value`` if finite, else an error (never clipped into [0, 1] silently)."""
    if not math.isfinite(value):
        raise FogsimError(f"slab {what} is {value!r} for tau={tau!r}, albedo={albedo!r}, g={g!r}, "
                          f"mu0={mu0!r} (internal error: please report)")
    return value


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
        value = _eddington(t, albedo, g, mu0)[0]
    else:
        x, w = np.polynomial.legendre.leggauss(16)
        mus = 0.5 * (x + 1.0)
        vals = np.array([_eddington(t, albedo, g, float(m))[0] for m in mus])
        value = float(np.sum(0.5 * w * 2.0 * mus * vals))
    return float(min(1.0, max(0.0, _finite(value, "transmittance", tau, albedo, g, mu0))))


def slab_reflectance(tau: float, albedo: float = 1.0, g: float = 0.87, mu0: float = 1.0) -> float:
    """Reflectance of the same layer for a beam at ``mu0`` (for the energy check R + T = 1);
    the parameters as in :func:`slab_transmittance` (``mu0`` a cosine in (0, 1])."""
    if mu0 is None:
        raise FogsimInputError("mu0=None: slab_reflectance needs a beam's cosine in (0, 1]")
    t, albedo, g, mu0 = _checked(tau, albedo, g, mu0)
    if t == 0:
        return 0.0
    value = _finite(_eddington(t, albedo, g, mu0)[1], "reflectance", tau, albedo, g, mu0)
    return float(min(1.0, max(0.0, value)))


__all__ = ["slab_reflectance", "slab_transmittance"]
