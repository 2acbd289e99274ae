r"""Pulsed-LiDAR equation of Rasshofer et al. (2011) as used by Hahner et al. (2021).

Pure functions on arrays; no I/O, no randomness. Symbols follow the LiDAR literature
(docs/reference_algorithms.md#lidar-symbols): ``alpha_per_m`` is the extinction coefficient,
``beta_back_per_m_sr`` the backscatter coefficient, ``tau_h_s`` the half-power pulse width.

Model (docs/reference_algorithms.md#pulse-model)
------------------------------------------------
* pulse :math:`H_T(t) = \sin^2(\pi t / (2\tau_H))` for :math:`0 \le t \le 2\tau_H`;
* channel :math:`H_C(R) = e^{-2\alpha R}\,\xi(R)/R^2` with the linear crossover
  :math:`\xi` (0 below :math:`R_1`, 1 above :math:`R_2`, linear between);
* hard target :math:`P_{hard}(R) \propto \beta_0\,\xi(R_0)/R_0^2\,e^{-2\alpha R_0}
  \sin^2(\pi (R-R_0)/(c\tau_H))`;
* homogeneous fog (soft target) in front of the hard target:
  :math:`P_{soft}(R) = C_A P_0 \beta \int_0^{2\tau_H} H_T(t)\,H_C(R - ct/2)\,U(R_0 - R + ct/2)\,dt`.

Two evaluations are provided:

* :func:`hahner_lookup_table` regenerates LiDAR_fog_sim's ``original`` lookup table exactly
  (the grid of docs/reference_algorithms.md#soft-return-lookup-tables, composite Simpson with
  SciPy < 1.11's ``even='avg'`` rule, which is what produced the shipped pickles), computed from
  the equations on the fly and cached in memory;
* :func:`soft_return_peak` evaluates the full-pulse soft return (no truncation at the target,
  docs/reference_algorithms.md#bugs-of-the-reference item 12) for any alpha and pulse width with
  Gauss-Legendre quadrature split at the crossover kinks, and returns its peak range and value, cached per parameter set.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from fogsim.errors import FogsimInputError
from fogsim.physics.checks import real_scalar

#: Speed of light in vacuum, m/s (``scipy.constants.speed_of_light``).
SPEED_OF_LIGHT_M_PER_S = 299_792_458.0


def _check_alpha(alpha_per_m) -> float:
    return real_scalar(alpha_per_m, "alpha_per_m", lo=0.0, expected="a finite value >= 0 in 1/m")


def _check_tau(tau_h_s) -> float:
    return real_scalar(tau_h_s, "tau_h_s", lo=0.0, lo_open=True, expected="a finite pulse width > 0 in s")


def _check_crossover(r1_m, r2_m) -> tuple[float, float]:
    """The crossover ends: finite, ``0 <= R1 < R2`` (equal ends would divide by zero)."""
    r1 = real_scalar(r1_m, "r1_m", lo=0.0, expected="a finite crossover start >= 0 m")
    r2 = real_scalar(r2_m, "r2_m", lo=r1, lo_open=True,
                     expected=f"a finite crossover end beyond r1_m = {r1:g} m")
    return r1, r2


def _check_ranges(range_m, name: str = "range_m") -> np.ndarray:
    try:
        r = np.asarray(range_m, dtype=np.float64)
    except (TypeError, ValueError):
        raise FogsimInputError(f"{name}: expected ranges in m (numbers)") from None
    if np.isnan(r).any():
        raise FogsimInputError(f"{name}: {int(np.isnan(r).sum())} NaN values; expected ranges in m")
    return r


def crossover_linear(range_m: np.ndarray, r1_m: float, r2_m: float) -> np.ndarray:
    r"""Linear crossover function :math:`\xi(R)` of a bistatic LiDAR.

    :math:`\xi = 0` for :math:`R \le R_1`, 1 for :math:`R \ge R_2` and
    :math:`(R-R_1)/(R_2-R_1)` in between (Hahner et al. 2021, ``linear_xsi=True``); the ends must
    satisfy ``0 <= R1 < R2`` (finite).
    """
    r1_m, r2_m = _check_crossover(r1_m, r2_m)
    r = _check_ranges(range_m)
    return np.clip((r - r1_m) / (r2_m - r1_m), 0.0, 1.0)


def pulse_sin2(t_s: np.ndarray, tau_h_s: float) -> np.ndarray:
    r"""Transmitted pulse :math:`H_T(t) = \sin^2(\pi t/(2\tau_H))` on :math:`[0, 2\tau_H]`, else 0."""
    tau_h_s = _check_tau(tau_h_s)
    t = _check_ranges(t_s, "t_s")
    out = np.sin(np.pi * t / (2.0 * tau_h_s)) ** 2
    return np.where((t >= 0) & (t <= 2.0 * tau_h_s), out, 0.0)


def hard_target_power(range_m: np.ndarray, target_range_m: float, alpha_per_m: float,
                      beta0_per_sr: float, tau_h_s: float, r1_m: float = 0.9,
                      r2_m: float = 1.0) -> np.ndarray:
    r"""Received power of a hard target over :math:`C_A P_0` (Rasshofer 2011 eq., Hahner 2021).

    :math:`P(R)/(C_A P_0) = e^{-2\alpha R_0}\beta_0\,\xi(R_0)/R_0^2\,\sin^2(\pi(R-R_0)/(c\tau_H))`
    for :math:`R_0 \le R \le R_0 + c\tau_H`, else 0. As in the reference, the Jacobian 2/c of
    the delta substitution is not included (docs/reference_algorithms.md#pulse-model).
    ``target_range_m`` must be finite and > 0, ``alpha_per_m`` and ``beta0_per_sr`` finite and
    >= 0, ``tau_h_s`` finite and > 0, ``0 <= r1_m < r2_m``.
    """
    target_range_m = real_scalar(target_range_m, "target_range_m", lo=0.0, lo_open=True,
                                 expected="a finite range > 0 m")
    alpha_per_m = _check_alpha(alpha_per_m)
    beta0_per_sr = real_scalar(beta0_per_sr, "beta0_per_sr", lo=0.0,
                               expected="a finite reflectivity >= 0 in 1/sr")
    tau_h_s = _check_tau(tau_h_s)
    r1_m, r2_m = _check_crossover(r1_m, r2_m)
    r = _check_ranges(range_m)
    ctau = SPEED_OF_LIGHT_M_PER_S * tau_h_s
    xi0 = float(crossover_linear(np.float64(target_range_m), r1_m, r2_m))
    shape = np.sin(np.pi * (r - target_range_m) / ctau) ** 2
    inside = (r >= target_range_m) & (r <= target_range_m + ctau)
    return np.where(inside, math.exp(-2 * alpha_per_m * target_range_m) * beta0_per_sr * xi0
                    / target_range_m ** 2 * shape, 0.0)


def _channel(range_m: np.ndarray, alpha_per_m: float, r1_m: float, r2_m: float) -> np.ndarray:
    """exp(-2 alpha R) xi(R) / R^2 with 1/R^2 := 0 for R <= R1 (as the reference)."""
    r = np.asarray(range_m, dtype=np.float64)
    safe = np.where(r > r1_m, r, 1.0)
    inv_r2 = np.where(r > r1_m, 1.0 / (safe * safe), 0.0)
    return np.exp(-2.0 * alpha_per_m * r) * crossover_linear(r, r1_m, r2_m) * inv_r2


# ------------------------------------------------------------------------------------------
# Reference lookup table (LiDAR_fog_sim ``integral_lookup_tables/original``), regenerated.
# ------------------------------------------------------------------------------------------

def _simpson_avg(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Composite Simpson along the last axis, SciPy < 1.11 ``simps(y, x)`` with ``even='avg'``.

    For an even number of samples the average of (Simpson on the first N-2 intervals + trapezoid
    on the last) and (trapezoid on the first + Simpson on the rest) is returned, with the
    unequal-spacing Simpson formula of SciPy's ``_basic_simps``.
    """
    n = y.shape[-1]

    def basic(start: int, stop: int) -> np.ndarray:
        h = np.diff(x)
        sl0 = slice(start, stop, 2)
        sl1 = slice(start + 1, stop + 1, 2)
        h0 = h[sl0]
        h1 = h[sl1]
        hsum = h0 + h1
        hprod = h0 * h1
        h0divh1 = h0 / h1
        tmp = hsum / 6.0 * (y[..., sl0] * (2.0 - 1.0 / h0divh1)
                            + y[..., sl1] * (hsum * hsum / hprod)
                            + y[..., start + 2:stop + 2:2] * (2.0 - h0divh1))
        return np.sum(tmp, axis=-1)

    if n % 2 == 1:
        return basic(0, n - 2)
    val = 0.5 * (x[-1] - x[-2]) * (y[..., -1] + y[..., -2])
    result = basic(0, n - 3)
    val = val + 0.5 * (x[1] - x[0]) * (y[..., 1] + y[..., 0])
    result = result + basic(1, n - 2)
    return result / 2.0 + val / 2.0


@dataclass(frozen=True)
class HahnerTable:
    """LiDAR_fog_sim lookup table ``{R0: (R_tmp, i)}`` as arrays indexed by key ``k`` (R0 = k/10 m).

    Attributes
    ----------
    alpha_per_m, tau_h_s, r1_m, r2_m : float
        Parameters of the table.
    fog_range_m : ndarray, shape (2001,)
        ``R_tmp``: first argmax over the range grid of the soft return, restricted to grid
        ranges <= R0 (raw time-of-flight convention, the ``original`` tables).
    integral : ndarray, shape (2001,)
        ``i`` = max soft return / (C_A P0 beta) in s/m^2.
    """

    alpha_per_m: float
    tau_h_s: float
    r1_m: float
    r2_m: float
    fog_range_m: np.ndarray
    integral: np.ndarray


#: Measured against the reference outputs built from the shipped pickles
#: (tests/lidar/test_reference_golden.py): the
#: tables agree to the last bit with this evaluation for alpha 0.005-0.1 when the channel is
#: evaluated as exp * xi / R^2 before the pulse factor; the 0.02 table matches the left-to-right
#: product pulse * exp * xi / R^2 and the 0.2 table was evidently computed with alpha one ulp
#: above 0.2. These only move the integral by 1-2 ulp; they make fog intensities bit-identical.
_AS_SHIPPED: dict[float, tuple[float, int]] = {
    0.02: (0.02, 1),
    0.2: (float(np.nextafter(0.2, 1.0)), 0),
}


@lru_cache(maxsize=32)
def hahner_lookup_table(alpha_per_m: float, tau_h_s: float = 2e-8, r1_m: float = 0.9,
                        r2_m: float = 1.0, shift: bool = False) -> HahnerTable:
    r"""Regenerate LiDAR_fog_sim's soft-return lookup table from the equations.

    As described in docs/reference_algorithms.md#soft-return-lookup-tables.

    Keys :math:`R_0 = k \cdot 0.1` m for k = 0..2000; range grid ``linspace(0, 200, 2000)``
    (step 0.10005 m); time grid ``linspace(0, 2 tau_H, 2000)`` integrated with SciPy < 1.11's
    composite Simpson. Because the integrand does not depend on :math:`R_0` for
    :math:`R \le R_0`, each key's entry is the running maximum (first argmax) of one function.

    Parameters
    ----------
    alpha_per_m : float
        Extinction coefficient, 1/m.
    tau_h_s : float
        Half-power pulse width, s (the reference ships 20 ns only).
    r1_m, r2_m : float
        Crossover start and end, m.
    shift : bool
        If True, ranges are in the peak-referenced ``shifted`` convention (R - c tau_H / 2).

    Returns
    -------
    HahnerTable
        Read-only arrays, cached in memory per parameter set (never pickled).
    """
    alpha_per_m, tau_h_s = _check_alpha(alpha_per_m), _check_tau(tau_h_s)
    r1_m, r2_m = _check_crossover(r1_m, r2_m)
    c = SPEED_OF_LIGHT_M_PER_S
    grid = np.linspace(0.0, 200.0, 2000)
    t = np.linspace(0.0, 2.0 * tau_h_s, 2000)
    pulse = np.sin(np.pi * t / (2.0 * tau_h_s)) ** 2
    rp = grid[:, None] - c * t[None, :] / 2.0
    a_eval, order = _AS_SHIPPED.get(float(alpha_per_m), (float(alpha_per_m), 0))
    xi = np.clip((rp - r1_m) / (r2_m - r1_m), 0.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        e = np.exp(-2 * a_eval * rp)
        if order == 0:
            integrand = pulse[None, :] * (e * xi / rp ** 2)
        else:
            integrand = pulse[None, :] * e * xi / rp ** 2
    integrand = np.where(rp <= r1_m, 0.0, integrand)
    f = _simpson_avg(integrand, t)  # soft return / (C_A P0 beta) on the grid
    if shift:
        grid = grid - c * tau_h_s / 2.0
    keys = np.round(np.arange(2001) * 0.1, 2)
    # number of grid points with grid <= key (grid ascending)
    n_allowed = np.searchsorted(np.linspace(0.0, 200.0, 2000), keys, side="right")
    # running first-argmax of f
    best_idx = np.zeros(f.size, dtype=np.int64)
    best = -np.inf
    bi = 0
    for j in range(f.size):
        if f[j] > best:
            best = f[j]
            bi = j
        best_idx[j] = bi
    idx = np.where(n_allowed > 0, best_idx[np.maximum(n_allowed - 1, 0)], 0)
    integral = f[idx]
    # keys whose allowed values are all 0 get argmax 0 (the whole row is 0)
    zero = integral <= 0
    idx = np.where(zero, 0, idx)
    integral = np.where(zero, 0.0, integral)
    fog_range = grid[idx]
    fog_range.setflags(write=False)
    integral.setflags(write=False)
    return HahnerTable(float(alpha_per_m), float(tau_h_s), float(r1_m), float(r2_m),
                       fog_range, integral)


# ------------------------------------------------------------------------------------------
# Physical mode: full-pulse soft return for any alpha and pulse width.
# ------------------------------------------------------------------------------------------

_GL_X, _GL_W = np.polynomial.legendre.leggauss(64)


def soft_return(range_m: np.ndarray, alpha_per_m: float, tau_h_s: float, r1_m: float,
                r2_m: float) -> np.ndarray:
    r"""Soft-target (homogeneous fog) return over :math:`C_A P_0 \beta` in s/m^2, full pulse.

    :math:`f(R) = \int_0^{2\tau_H} \sin^2(\pi t/(2\tau_H))\,e^{-2\alpha R'}\xi(R')/R'^2\,dt`,
    :math:`R' = R - ct/2`, fog extending beyond the evaluated range (no truncation at the hard
    target). Computed in the range variable,
    :math:`f(R) = (2/c)\int_{R-c\tau_H}^{R} \sin^2(\pi (R-R')/(c\tau_H)) H_C(R')\,dR'`, with
    64-point Gauss-Legendre on each piece between the kinks :math:`R_1, R_2`
    (docs/reference_algorithms.md#physical-mode-design item 8).

    Parameters
    ----------
    range_m : array_like
        Ranges R (time-of-flight convention), m.
    alpha_per_m, tau_h_s, r1_m, r2_m : float
        Extinction 1/m, half-power pulse width s, crossover start/end m.

    Returns
    -------
    ndarray
        f(R), same shape as ``range_m``.

    Raises
    ------
    FogsimInputError
        As :func:`soft_return_peak`: ``alpha_per_m`` not finite and >= 0, ``tau_h_s`` not finite
        and > 0, crossover ends not ``0 <= r1_m < r2_m``, NaN ranges.
    """
    alpha_per_m, tau_h_s = _check_alpha(alpha_per_m), _check_tau(tau_h_s)
    r1_m, r2_m = _check_crossover(r1_m, r2_m)
    r = np.atleast_1d(_check_ranges(range_m))
    c = SPEED_OF_LIGHT_M_PER_S
    ctau = c * tau_h_s
    lo_all = r - ctau
    total = np.zeros_like(r)
    # pieces: [lo, hi] intersected with (r1, r2) and [r2, inf)
    for a_fix, b_fix in ((r1_m, r2_m), (r2_m, np.inf)):
        lo = np.maximum(lo_all, a_fix)
        hi = np.minimum(r, b_fix)
        ok = hi > lo
        if not ok.any():
            continue
        lo_ = lo[ok][:, None]
        hi_ = hi[ok][:, None]
        half = (hi_ - lo_) / 2.0
        rp = lo_ + half * (_GL_X[None, :] + 1.0)
        integrand = (np.sin(np.pi * (r[ok][:, None] - rp) / ctau) ** 2
                     * _channel(rp, alpha_per_m, r1_m, r2_m))
        total[ok] += (integrand * half) @ _GL_W
    total *= 2.0 / c
    return total.reshape(np.shape(range_m)) if np.ndim(range_m) else total[0]


@dataclass(frozen=True)
class SoftPeak:
    """Peak of the full-pulse soft return.

    Attributes
    ----------
    range_m : float
        Range of the maximum in the raw time-of-flight convention, m.
    integral_s_per_m2 : float
        Maximum of :func:`soft_return`, s/m^2.
    shifted_range_m : float
        The same range in the peak-referenced convention, ``range_m - c tau_H / 2``, m.
    """

    range_m: float
    integral_s_per_m2: float
    shifted_range_m: float


@lru_cache(maxsize=4096)
def soft_return_peak(alpha_per_m: float, tau_h_s: float, r1_m: float = 0.9,
                     r2_m: float = 1.0) -> SoftPeak:
    """Peak range and value of :func:`soft_return` for one parameter set (cached, a few bytes).

    A coarse vectorised scan over (R1, R2 + c tau_H + 50/max(alpha, 1e-3)) is refined by
    golden-section search; any alpha >= 0 and any pulse width > 0 are accepted (no snapping);
    the crossover ends must be finite with ``0 <= r1_m < r2_m``.
    """
    alpha_per_m, tau_h_s = _check_alpha(alpha_per_m), _check_tau(tau_h_s)
    r1_m, r2_m = _check_crossover(r1_m, r2_m)
    ctau = SPEED_OF_LIGHT_M_PER_S * tau_h_s
    hi = r2_m + 3.0 * ctau + 5.0
    grid = np.linspace(r1_m, hi, 801)
    f = soft_return(grid, alpha_per_m, tau_h_s, r1_m, r2_m)
    j = int(np.argmax(f))
    a = grid[max(j - 1, 0)]
    b = grid[min(j + 1, grid.size - 1)]
    g = (math.sqrt(5.0) - 1.0) / 2.0
    x1 = b - g * (b - a)
    x2 = a + g * (b - a)
    f1 = float(soft_return(np.float64(x1), alpha_per_m, tau_h_s, r1_m, r2_m))
    f2 = float(soft_return(np.float64(x2), alpha_per_m, tau_h_s, r1_m, r2_m))
    for _ in range(60):
        if f1 < f2:
            a, x1, f1 = x1, x2, f2
            x2 = a + g * (b - a)
            f2 = float(soft_return(np.float64(x2), alpha_per_m, tau_h_s, r1_m, r2_m))
        else:
            b, x2, f2 = x2, x1, f1
            x1 = b - g * (b - a)
            f1 = float(soft_return(np.float64(x1), alpha_per_m, tau_h_s, r1_m, r2_m))
        if b - a < 1e-9:
            break
    x = (a + b) / 2.0
    fx = float(soft_return(np.float64(x), alpha_per_m, tau_h_s, r1_m, r2_m))
    return SoftPeak(float(x), fx, float(x - ctau / 2.0))
