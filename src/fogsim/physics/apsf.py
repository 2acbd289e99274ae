r"""The atmospheric point-spread function (APSF) of Narasimhan and Nayar (2003, "Shedding light on
the weather", CVPR 2003): the multiply-scattered glow around a point source seen through fog.

For an isotropic point source in a homogeneous, scattering-only medium with a Henyey-Greenstein
phase of forward-scattering parameter :math:`q` (= HG :math:`g`), the radiance reaching an
observer at optical distance :math:`T = \beta R` from the direction making the angle
:math:`\theta = \arccos\mu` with the direction to the source is the Legendre series

.. math::

    I(T, \mu) = \sum_{m=0}^{\infty} \left(g_m(T) + g_{m+1}(T)\right) L_m(\mu),
    \qquad g_m(T) = I_0\, e^{-\beta_m T - \alpha_m \log T},

    \alpha_m = m + 1, \qquad \beta_m = \frac{2m + 1}{m}\left(1 - q^{m-1}\right)\ (m \ge 1),
    \qquad g_0 = 0,

(``docs/night_fog.md#glow-the-atmospheric-point-spread-function``). The coefficients are written
from the paper's equations as remembered and are **unverified** against the paper; what is tested
is their consequences: with :math:`g_0 = 0` the series integrates to :math:`4\pi g_1` over the
sphere (only :math:`L_0` has a non-zero integral), so :func:`apsf` is normalised analytically to
:math:`\int P\, d\Omega = 1`; it narrows as :math:`T` falls and widens as :math:`T` grows. As
:math:`\beta_m \to 2`, :math:`g_m \to e^{-2T} T^{-(m+1)}`: the series converges only for
:math:`T > 1`, and :func:`apsf` clamps :math:`T \ge` :data:`APSF_T_MIN` (thinner fog has little
multiple scattering: :func:`multiple_scatter_fraction` is small there).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from fogsim.errors import FogsimInputError
from fogsim.physics.checks import real_array, real_scalar

#: Smallest optical thickness the series is evaluated at (g_m -> exp(-2T) T^-(m+1): it converges only for T > 1).
APSF_T_MIN = 1.05
#: Series terms (enough for T >= APSF_T_MIN, q <= 0.95: the terms fall below 1e-12 g_1).
APSF_TERMS = 400


def apsf_coefficients(T: float, q: float, terms: int = APSF_TERMS) -> np.ndarray:
    r"""The series coefficients :math:`g_m(T)/I_0`, m = 0 .. terms (``g_0 = 0``)."""
    if not (math.isfinite(T) and T > 0):
        raise FogsimInputError(f"T={T!r}: expected an optical thickness > 0")
    if not (0.0 <= q < 1.0):
        raise FogsimInputError(f"q={q!r}: expected a forward-scattering parameter in [0, 1)")
    m = np.arange(1, terms + 2, dtype=np.float64)
    beta_m = (2.0 * m + 1.0) / m * (1.0 - q ** (m - 1.0))
    alpha_m = m + 1.0
    g = np.zeros(terms + 2)
    g[1:] = np.exp(-beta_m * T - alpha_m * math.log(T))
    return g


def apsf(theta_rad: ArrayLike, T: ArrayLike, q: float, terms: int = APSF_TERMS) -> np.ndarray:
    r"""Normalised APSF :math:`P(\theta)` (1/sr) with :math:`\int_{S^2} P\, d\Omega = 1`.

    Parameters
    ----------
    theta_rad : array_like
        Angle from the direction to the source (rad).
    T : float or array_like
        Optical thickness between source and observer, >= 0 (raised to :data:`APSF_T_MIN`); an array
        evaluates every thickness at once (one Legendre recurrence, a matrix product).
    q : float
        Forward-scattering parameter (HG g; 0.87 for advection fog).

    Returns
    -------
    ndarray
        :math:`I(T, \cos\theta) / (4\pi g_1(T))`, shape ``T.shape + theta.shape``; negative
        truncation ripples are clipped to 0.

    Examples
    --------
    >>> import numpy as np
    >>> th = np.linspace(0, np.pi, 20001)
    >>> p = apsf(th, 2.0, 0.87)
    >>> round(float(np.trapezoid(p * 2 * np.pi * np.sin(th), th)), 3)
    1.0
    """
    Ta = real_array(T, "T", lo=0, expected="an optical thickness >= 0")
    q = real_scalar(q, "q", lo=0, hi=1, hi_open=True, expected="a forward-scattering parameter in [0, 1)")
    Ts = np.maximum(Ta.reshape(-1), APSF_T_MIN)
    g = np.stack([apsf_coefficients(float(t), q, terms) for t in Ts])  # (nT, terms + 2)
    c = g[:, :-1] + g[:, 1:]  # (g_m + g_{m+1}), m = 0 .. terms
    keep = np.nonzero((c > 1e-14 * c[:, :1]).any(axis=0))[0]
    n = int(keep[-1]) + 1 if keep.size else 1
    th = np.asarray(theta_rad, np.float64)
    mu_all = np.cos(th).reshape(-1)
    out = np.empty((Ts.size, mu_all.size))
    blk = 4096
    for s0 in range(0, mu_all.size, blk):  # Legendre rows L_0 .. L_{n-1} (Bonnet), then c @ L
        mu = mu_all[s0:s0 + blk]
        leg = np.empty((n, mu.size))
        leg[0] = 1.0
        if n > 1:
            leg[1] = mu
        for k in range(2, n):
            leg[k] = ((2 * k - 1) * mu * leg[k - 1] - (k - 1) * leg[k - 2]) / k
        out[:, s0:s0 + blk] = c[:, :n] @ leg
    out = np.maximum(out, 0.0) / (4.0 * math.pi * g[:, 1:2])
    return out.reshape(Ta.shape + th.shape)


def apsf_half_energy_angle(T: float, q: float) -> float:
    r"""Angle :math:`\theta_{50}` (rad) of the cone around the source that holds half of the
    APSF's energy: the width used for the multiple-scattering blur."""
    th = np.linspace(0.0, math.pi, 8001)
    p = apsf(th, T, q)
    dE = p * 2.0 * math.pi * np.sin(th)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (dE[1:] + dE[:-1]) * np.diff(th))])
    return float(np.interp(0.5 * cum[-1], cum, th))


def multiple_scatter_fraction(T: ArrayLike, albedo: float = 1.0) -> np.ndarray:
    r"""Fraction of a source's light that reaches the observer after two or more scatterings,

    .. math:: m(T) = e^{-T}\left(e^{\varpi T} - 1 - \varpi T\right)
              = e^{-T} \sum_{n \ge 2} \frac{(\varpi T)^n}{n!}

    (Poisson counts of scattering events along the path, each survived with the probability
    :math:`\varpi`: :math:`e^{-T}` arrives unscattered, :math:`\varpi T e^{-T}` once scattered,
    which the single-scattering airlight already holds; :math:`1 - e^{-T} - T e^{-T}` at
    :math:`\varpi = 1`). The same count as :func:`fogsim.physics.multiple_scattering.forward_halo_fraction`
    with every deflection kept. An approximation
    (``docs/night_fog.md#glow-the-atmospheric-point-spread-function``).

    >>> round(float(multiple_scatter_fraction(3.0)), 4), round(float(multiple_scatter_fraction(3.0, 0.5)), 4)
    (0.8009, 0.0987)
    """
    from fogsim.physics.multiple_scattering import _poisson_tail2

    t = real_array(T, "T", lo=0, allow_inf=True, expected="an optical thickness >= 0 (inf allowed)")
    w = real_scalar(albedo, "albedo", lo=0, hi=1, expected="a single-scattering albedo in [0, 1]")
    with np.errstate(invalid="ignore", over="ignore"):
        out = _poisson_tail2(w * t, t)
    return np.where(np.isinf(t), 1.0 if w == 1.0 else 0.0, out)


__all__ = ["APSF_TERMS", "APSF_T_MIN", "apsf", "apsf_coefficients", "apsf_half_energy_angle",
           "multiple_scatter_fraction"]
