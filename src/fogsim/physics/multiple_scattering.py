r"""Multiple forward scattering of a point source seen through fog: the small-angle halo.

A lamp seen directly through fog of optical thickness :math:`T = \sigma_t R` sends the camera
its unscattered light :math:`(I/R^2)\,e^{-T}` (a point), its once-scattered light (the single-
scattering airlight of :mod:`fogsim.physics.point_airlight`, exact, any angle) and light scattered
two or more times. With a forward-peaked phase (Henyey-Greenstein :math:`g = 0.87`) most of the
latter arrives within a few tenths of a radian of the lamp: a halo. This module gives that halo,
orders :math:`n \ge 2`, in the **small-angle approximation** (SAA) of radiative transfer
(Dolin 1964; Wells 1973; Zege, Ivanov & Katsev 1991, *Image transfer through a scattering
medium*, ch. 2): deflections are small, path lengths are :math:`R`, so the apparent angle of a
photon that was deflected by :math:`\boldsymbol\theta_i` at the fractions :math:`s_i` of the way
from the source (uniform along the path: the events of a Poisson process) is the 2-vector sum

.. math:: \boldsymbol\alpha = \sum_i s_i\,\boldsymbol\theta_i

(the bridge from the source to the pinhole: the emission direction is
:math:`-\sum_i (1 - s_i)\boldsymbol\theta_i`). Its 2-D Fourier transform therefore factorises:

.. math::

    \frac{L(\boldsymbol\alpha)}{I/R^2} \;\leftrightarrow\; e^{-T}\sum_{n}\frac{(\varpi T q(\nu))^n}{n!},
    \qquad q(\nu) = \int_0^1 \tilde p_c(\nu s)\, ds,

with :math:`\tilde p_c` the Hankel transform of the small-angle part of the phase function and
:math:`\varpi` the single-scattering albedo. The halo is the part :math:`n \ge 2`:

.. math::

    K(\alpha; T) = \frac{1}{2\pi}\int_0^\infty \Big(e^{-T}\big[e^{\varpi T q} - 1 - \varpi T q\big]\Big)
                   J_0(\nu\alpha)\,\nu\, d\nu \quad [1/\mathrm{sr}],

    \int K\, d^2\alpha = e^{-T}\left[e^{\varpi F_c T} - 1 - \varpi F_c T\right]
                       \le 1 - e^{-T} - T e^{-T},

the last bound being the Poisson probability of two or more scattering events (so the halo never
carries more than the lamp sends toward the camera).

**The phase function's small-angle part.** For small :math:`\theta` the HG phase is
:math:`\propto (a^2 + \theta^2)^{-3/2}` with :math:`a = (1 - g)/\sqrt g` (from
:math:`1 + g^2 - 2g\cos\theta \approx g(a^2 + \theta^2)`); normalised in the plane,
:math:`p_a(\theta) = \frac{a}{2\pi}(a^2 + \theta^2)^{-3/2}` with :math:`\tilde p_a(\nu) = e^{-a\nu}`.
Its :math:`\theta^{-3}` tail belongs to wide-angle scattering, outside the SAA's validity; a
photon scattered that way leaves the halo for the diffuse field. The small-angle part kept is

.. math:: p_c = p_a - r\,p_{b}, \qquad b = a / r, \qquad r = 1 - F_c,

non-negative, with the tail cancelled (:math:`p_c \sim \theta^{-5}`; the cut sits near
:math:`\theta \approx b`) and the weight :math:`\int p_c = F_c`, the probability that one HG
scattering deflects by less than ``cut_rad`` (:func:`hg_cone_fraction`). Then
:math:`\tilde p_c = e^{-a\nu} - r e^{-b\nu}` and, with :math:`y = a\nu`,

.. math:: q(y) = \frac{1 - e^{-y}}{y} - r^2\,\frac{1 - e^{-y/r}}{y} .

**Evaluation.** In the scaled angle :math:`x = \alpha/a`, :math:`K = k(x)/a^2`. The second-order
term has a closed form: :math:`q^2 = A(y)^2/y^2` with
:math:`A = (1 - r^2) - e^{-y} + r^2 e^{-y/r} = \sum_m \kappa_m e^{-c_m y}` (:math:`\sum\kappa_m = 0`),
and the Frullani-type integral :math:`\int_0^\infty (e^{-c_1 y} - e^{-c_2 y}) J_0(xy)\, dy/y =
\ln\frac{c_2 + \sqrt{c_2^2 + x^2}}{c_1 + \sqrt{c_1^2 + x^2}}` gives

.. math:: h_2(x) = \frac{1}{2\pi}\int_0^\infty q^2 J_0(xy)\, y\, dy
          = -\frac{1}{2\pi}\sum_m \kappa_m \ln\!\big(c_m + \varepsilon + \sqrt{(c_m + \varepsilon)^2 + x^2}\big),

log-singular at :math:`x = 0`; :math:`\varepsilon` (scaled) convolves it with a 2-D Cauchy kernel
of that width (energy-conserving; the table uses its node spacing). The orders
:math:`n \ge 3` (:math:`R_3 = e^{-T}[e^{w} - 1 - w - w^2/2]`, :math:`w = \varpi T q`, bounded,
:math:`\sim y^{-3}`) are a numerical Hankel transform (trapezoid rule, :func:`_k3`).
:func:`forward_halo_profile` is the reference; :func:`forward_halo_table` tabulates it once per
(g, cut, albedo) on the glow kernels' chord nodes for the image splat
(:func:`fogsim.image.night.forward_halo_image`).

This is an approximation: small angles (``cut_rad`` = 0.5 rad: sin and tan within 4 %, 9 %),
homogeneous fog, no occlusion of the photons' bridge, the halo's source is isotropic over the
bridge's emission angles (a lamp head, not a narrow beam).
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numpy.typing import ArrayLike

from fogsim.errors import FogsimInputError
from fogsim.physics.checks import real_array, real_scalar

#: Default cut between small-angle (halo) and wide-angle (diffuse) scattering (rad).
HALO_CUT_RAD = 0.5
#: Largest angle of the halo's table (rad); beyond it the halo is set to 0.
HALO_THETA_MAX_RAD = 1.5
#: Optical thicknesses of :func:`forward_halo_table`: HALO_T_MIN * HALO_T_RATIO**i up to HALO_T_MAX.
HALO_T_MIN = 1e-3
HALO_T_RATIO = 1.08
HALO_T_MAX = 100.0
#: Uniform chord nodes 2 sin(theta / 2) in [0, 2] of the table (the glow kernels' layout).
HALO_CHORD_NODES = 4097


def _check(g: float, cut_rad: float, albedo: float) -> None:
    real_scalar(g, "g", lo=0, hi=1, lo_open=True, hi_open=True,
                expected="a forward-scattering HG 0 < g < 1 (the small-angle halo)")
    real_scalar(cut_rad, "cut_rad", lo=0, hi=1.5, lo_open=True, expected="a small-angle cut in (0, 1.5] rad")
    real_scalar(albedo, "albedo", lo=0, hi=1, expected="a single-scattering albedo in [0, 1]")


def hg_small_angle_width(g: float) -> float:
    r"""Width :math:`a = (1 - g)/\sqrt g` (rad) of the HG phase's small-angle form
    :math:`\propto (a^2 + \theta^2)^{-3/2}`."""
    return (1.0 - g) / math.sqrt(g)


def hg_cone_fraction(g: float, cut_rad: float) -> float:
    r"""Probability that one Henyey-Greenstein scattering deflects by less than ``cut_rad``,

    .. math:: F_c = \frac{1 - g^2}{2g}\left[\frac{1}{1 - g} - \frac{1}{\sqrt{1 + g^2 - 2g\cos\theta_c}}\right].
    """
    if g == 0.0:
        return 0.5 * (1.0 - math.cos(cut_rad))
    return (1.0 - g * g) / (2.0 * g) * (1.0 / (1.0 - g) - 1.0 / math.sqrt(1.0 + g * g - 2.0 * g * math.cos(cut_rad)))


def wide_angle_factor(extent_rad: ArrayLike, g: float, albedo: float = 1.0, n: int = 64) -> np.ndarray:
    r"""Ratio :math:`\eta = \beta_w / \beta` of the extinction that the image of an extended
    uniform surface shows to the true one, for surfaces of angular half-extent ``extent_rad``.

    Light scattered by a small angle :math:`\theta` at the fraction :math:`u` of the way from
    the camera to a surface at distance :math:`d` left the surface :math:`\theta (1 - u) d` from
    the point the pixel sees, i.e. at the apparent angle :math:`\theta (1 - u)`: it stays in the
    surface's image while :math:`\theta < \alpha / (1 - u)`. Such scattering does not dim the
    surface's image, so its radiance falls as :math:`e^{-\beta_w d}` with

    .. math:: \beta_w = \beta\left(1 - \varpi \int_0^1 F_c\!\left(\frac{\alpha}{1 - u}\right) du\right),

    :math:`F_c` the phase function's fraction within a cone (:func:`hg_cone_fraction`, capped at
    :math:`\pi`), and the in-scattered airlight fills the same :math:`1 - e^{-\beta_w d}`
    (small-angle, single-deflection picture; Zege, Ivanov & Katsev 1991, ch. 2). ``n``-point
    midpoint rule in :math:`u`. :math:`\eta \to 1` for small surfaces (fine texture, a pixel)
    and :math:`1 - \varpi` for very large ones; HG g = 0.87: 0.68 / 0.48 / 0.27 at 0.05 / 0.1 / 0.2 rad.

    >>> round(float(wide_angle_factor(0.2, 0.87)), 2), round(float(wide_angle_factor(1e-4, 0.87)), 3)
    (0.27, 1.0)
    """
    a = np.asarray(extent_rad, np.float64)
    if not (0.0 <= albedo <= 1.0) or not (-1.0 < g < 1.0):
        raise FogsimInputError(f"g={g!r}, albedo={albedo!r}: expected -1 < g < 1 and 0 <= albedo <= 1")
    if np.isnan(a).any() or (a < 0).any():
        raise FogsimInputError("extent_rad: expected angles >= 0 rad, no NaN")
    if a.size > _WIDE_TABLE_NODES:  # a map: the exact factor on a log grid of angles, interpolated
        pos = a[a > 0]
        if pos.size == 0:
            return np.ones(a.shape)
        lo, hi = float(pos.min()), float(pos.max())
        nodes = np.geomspace(lo, max(hi, lo * (1 + 1e-9)), _WIDE_TABLE_NODES)
        vals = _wide_angle_exact(nodes, g, albedo, n)
        with np.errstate(divide="ignore"):
            out = np.interp(np.log(np.where(a > 0, a, lo)), np.log(nodes), vals)
        return np.where(a > 0, out, 1.0)
    return _wide_angle_exact(a, g, albedo, n)


#: Above this many angles, :func:`wide_angle_factor` interpolates a table of this many exact
#: values (log-spaced between the smallest and largest angle; error < 1e-7 on 0..pi).
_WIDE_TABLE_NODES = 8192


def _wide_angle_exact(a: np.ndarray, g: float, albedo: float, n: int) -> np.ndarray:
    u = (np.arange(n) + 0.5) / n
    th = np.minimum(a[..., None] / (1.0 - u), math.pi)
    if g == 0.0:
        fc = 0.5 * (1.0 - np.cos(th))
    else:
        fc = (1.0 - g * g) / (2.0 * g) * (1.0 / (1.0 - g) - 1.0 / np.sqrt(1.0 + g * g - 2.0 * g * np.cos(th)))
    return 1.0 - albedo * fc.mean(axis=-1)


def _params(g: float, cut_rad: float) -> tuple[float, float]:
    """(a, r) of the small-angle phase p_c = p_a - r p_{a/r}."""
    return hg_small_angle_width(g), 1.0 - hg_cone_fraction(g, cut_rad)


def halo_transfer(y: ArrayLike, r: float) -> np.ndarray:
    r""":math:`q(y) = (1 - e^{-y})/y - r^2 (1 - e^{-y/r})/y` (scaled frequency :math:`y = a\nu`;
    :math:`q(0) = 1 - r = F_c`)."""
    y = np.asarray(y, np.float64)
    ys = np.where(y > 0, y, 1.0)
    q = (-np.expm1(-ys) - r * r * -np.expm1(-ys / r)) / ys
    return np.where(y > 0, q, 1.0 - r)


def forward_halo_fraction(T: ArrayLike, g: float, *, cut_rad: float = HALO_CUT_RAD,
                          albedo: float = 1.0) -> np.ndarray:
    r"""Fraction of a point source's unscattered irradiance :math:`I/R^2` that reaches the observer
    in the small-angle halo (orders :math:`n \ge 2`):

    .. math:: \int K\, d\Omega = e^{-T}\left[e^{\varpi F_c T} - 1 - \varpi F_c T\right]

    (:math:`F_c` = :func:`hg_cone_fraction`); 0 at :math:`T = 0`, :math:`\approx (\varpi F_c T)^2/2`
    for thin fog, bounded by :math:`1 - e^{-T} - T e^{-T}`, and vanishing again for
    :math:`T \to \infty` when :math:`\varpi F_c < 1` (every photon ends up scattered wide).

    Parameters
    ----------
    T : array_like
        Optical thickness :math:`\sigma_t R` between source and observer.
    g : float
        HG asymmetry (0 < g < 1).
    cut_rad : float
        Small-angle cut (rad).
    albedo : float
        Single-scattering albedo.

    Returns
    -------
    ndarray
        The fraction, the shape of ``T``.
    """
    _check(g, cut_rad, albedo)
    T = real_array(T, "T", lo=0, allow_inf=True, expected="an optical thickness >= 0 (inf allowed)")
    w = albedo * hg_cone_fraction(g, cut_rad) * T
    with np.errstate(invalid="ignore", over="ignore"):
        out = _poisson_tail2(w, T)
    # T -> inf: 0, every photon ends up scattered wide (albedo F_c < 1 for a cut below pi)
    return np.where(np.isinf(T), 0.0, out)


def _poisson_tail2(w: np.ndarray, T: np.ndarray) -> np.ndarray:
    """e^{-T} (e^w - 1 - w), stable for small w and large T."""
    w = np.asarray(w, np.float64)
    small = np.abs(w) < 0.5
    ws = np.where(small, w, 0.0)
    ser = np.zeros_like(ws)
    term = ws * ws / 2.0
    for n in range(3, 16):
        ser += term
        term = term * ws / n
    big = np.exp(np.where(small, 0.0, w) - T) - np.exp(-T) * (1.0 + w)
    return np.where(small, np.exp(-T) * ser, big)


def _poisson_tail3(w: np.ndarray, T: np.ndarray | float) -> np.ndarray:
    """e^{-T} (e^w - 1 - w - w^2/2), stable for small w (Horner series to w^15 where |w| < 1)."""
    w, T = np.broadcast_arrays(np.asarray(w, np.float64), np.asarray(T, np.float64))
    out = np.empty(w.shape)
    small = np.abs(w) < 1.0
    ws = w[small]
    acc = np.full(ws.shape, 1.0 / math.factorial(15))
    for n in range(14, 2, -1):
        acc *= ws
        acc += 1.0 / math.factorial(n)
    out[small] = np.exp(-T[small]) * ws * ws * ws * acc
    wb, tb = w[~small], T[~small]
    out[~small] = np.exp(wb - tb) - np.exp(-tb) * (1.0 + wb + 0.5 * wb * wb)
    return out


def second_order_shape(x: ArrayLike, r: float, eps: float = 0.0) -> np.ndarray:
    r"""Closed-form inverse Hankel transform of :math:`q^2` in the scaled angle :math:`x = \alpha/a`,

    .. math:: h_2(x) = -\frac{1}{2\pi}\sum_m \kappa_m \ln\!\big(c_m + \varepsilon + \sqrt{(c_m + \varepsilon)^2 + x^2}\big),

    :math:`(\kappa_m, c_m)` = :math:`((1 - r^2)^2, 0), (-2(1 - r^2), 1), (2(1 - r^2) r^2, 1/r),
    (1, 2), (-2r^2, 1 + 1/r), (r^4, 2/r)` (the expansion of :math:`A^2`, module docstring);
    :math:`\int 2\pi x\, h_2\, dx = F_c^2`. ``eps`` > 0 (scaled) smooths the log core by a 2-D
    Cauchy kernel of that width (finite at 0, same integral)."""
    x = np.asarray(x, np.float64)
    s = r * r
    kap = ((1 - s) ** 2, -2 * (1 - s), 2 * (1 - s) * s, 1.0, -2 * s, s * s)
    cs = (0.0, 1.0, 1.0 / r, 2.0, 1.0 + 1.0 / r, 2.0 / r)
    acc = np.zeros_like(x)
    for k, c in zip(kap, cs):
        ce = c + eps
        if ce == 0.0:
            acc += k * np.log(np.where(x > 0, x, 1e-300))
        else:
            acc += k * np.log(ce + np.sqrt(ce * ce + x * x))
    return -acc / (2.0 * math.pi)


def _k3(x: np.ndarray, T: np.ndarray, r: float, albedo: float, *, y_max: float = 200.0) -> np.ndarray:
    """(len(T), len(x)): (1/2pi) int_0^ymax R3(y; T) J0(x y) y dy, R3 = e^{-T}[e^w - 1 - w - w^2/2],
    w = albedo T q(y); trapezoid rule with >= 16 nodes per period of J0 at the largest x (the
    neglected tail is below e^{-T} (albedo T (1 - r^2))^3 / (6 y_max) in absolute value)."""
    from scipy.special import j0

    x = np.asarray(x, np.float64)
    xm = max(float(x.max()), 1.0)
    h = min(0.05, 2.0 * math.pi / (16.0 * xm))
    n = math.ceil(y_max / h) + 1
    y = np.linspace(0.0, y_max, n)
    wq = np.full(n, y[1] - y[0])
    wq[0] = wq[-1] = 0.5 * (y[1] - y[0])
    q = halo_transfer(y, r)
    T = np.atleast_1d(np.asarray(T, np.float64))
    R = _poisson_tail3(albedo * T[:, None] * q[None, :], T[:, None])  # (nT, n)
    R *= (wq * y)[None, :]
    out = np.zeros((T.size, x.size))
    step = max(1, int(4e6 // n))
    for i0 in range(0, x.size, step):
        J = j0(np.outer(y, x[i0:i0 + step]))  # (n, m)
        out[:, i0:i0 + step] = R @ J
    return out / (2.0 * math.pi)


def forward_halo_profile(theta_rad: ArrayLike, T: float, g: float, *, cut_rad: float = HALO_CUT_RAD,
                         albedo: float = 1.0, smoothing_rad: float = 0.0) -> np.ndarray:
    r"""The small-angle halo :math:`K(\theta; T)` (1/sr) of a point source at optical distance ``T``
    (module docstring): radiance per unit unscattered irradiance :math:`I/R^2` at the angle
    ``theta_rad`` from the source, orders :math:`n \ge 2`, the exact evaluation (closed-form second
    order plus the numerical Hankel transform of the higher orders; 0 beyond
    :data:`HALO_THETA_MAX_RAD`).

    Parameters
    ----------
    theta_rad : array_like
        Angle from the direction to the source (rad).
    T : float
        Optical thickness between source and observer (:math:`\sigma_t R`), >= 0.
    g : float
        HG asymmetry (0 < g < 1).
    cut_rad : float
        Small-angle cut (:data:`HALO_CUT_RAD`).
    albedo : float
        Single-scattering albedo.
    smoothing_rad : float
        Width of the 2-D Cauchy kernel that smooths the (log-singular) core; 0: none.

    Returns
    -------
    ndarray
        :math:`K` in 1/sr, the shape of ``theta_rad``.
    """
    _check(g, cut_rad, albedo)
    if not (math.isfinite(T) and T >= 0):
        raise FogsimInputError(f"T={T!r}: expected an optical thickness >= 0")
    th = np.asarray(theta_rad, np.float64)
    a, r = _params(g, cut_rad)
    if T == 0.0:
        return np.zeros_like(th)
    x = th.ravel() / a
    w2 = (albedo * T) ** 2 / 2.0 * math.exp(-T)
    k = w2 * second_order_shape(x, r, smoothing_rad / a) + _k3(x, np.array([T]), r, albedo)[0]
    k = np.where(th.ravel() <= HALO_THETA_MAX_RAD, np.maximum(k, 0.0), 0.0)
    return (k / (a * a)).reshape(th.shape)


def halo_t_nodes() -> np.ndarray:
    """The optical thicknesses of :func:`forward_halo_table`."""
    n = math.floor(math.log(HALO_T_MAX / HALO_T_MIN) / math.log(HALO_T_RATIO)) + 1
    return HALO_T_MIN * HALO_T_RATIO ** np.arange(n)


@functools.lru_cache(maxsize=16)
def forward_halo_table(g: float, cut_rad: float = HALO_CUT_RAD, albedo: float = 1.0
                       ) -> tuple[np.ndarray, np.ndarray]:
    r"""(T nodes (N,), profiles (N, :data:`HALO_CHORD_NODES`) float32): :func:`forward_halo_profile`
    at :func:`halo_t_nodes` on uniform chord nodes :math:`2\sin(\theta/2) \in [0, 2]`, the core
    smoothed by one node spacing. The higher orders are evaluated on 200 log-spaced angles and
    interpolated (they are smooth); cached per (g, cut, albedo). ~0.1 s."""
    _check(g, cut_rad, albedo)
    a, r = _params(g, cut_rad)
    Ts = halo_t_nodes()
    chord = np.linspace(0.0, 2.0, HALO_CHORD_NODES)
    th = 2.0 * np.arcsin(np.minimum(chord / 2.0, 1.0))
    x = th / a
    inside = th <= HALO_THETA_MAX_RAD
    xmax = float(x[inside].max())
    xs = np.concatenate([[0.0], np.geomspace(1e-3, xmax, 199)])
    k3 = _k3(xs, Ts, r, albedo)  # (nT, 200)
    lx = np.log(np.maximum(xs, 1e-3))
    lxq = np.log(np.maximum(x, 1e-3))
    eps = (2.0 / (HALO_CHORD_NODES - 1)) / a
    h2 = second_order_shape(x, r, eps)
    w2 = (albedo * Ts) ** 2 / 2.0 * np.exp(-Ts)
    prof = w2[:, None] * h2[None, :]
    for i in range(Ts.size):
        prof[i] += np.interp(lxq, lx, k3[i])
    prof = np.where(inside[None, :], np.maximum(prof, 0.0), 0.0) / (a * a)
    return Ts, prof.astype(np.float32)


def halo_profiles(T: ArrayLike, g: float, cut_rad: float = HALO_CUT_RAD, albedo: float = 1.0) -> np.ndarray:
    """(K, :data:`HALO_CHORD_NODES`) float32 halo profiles (1/sr) at the thicknesses ``T``: the
    table's, log K linear in log T between nodes (geometric: the halo's ~T^n e^{-cT} laws; below
    the first node: scaled as T^2, the second order's law)."""
    Ts, tab = forward_halo_table(float(g), float(cut_rad), float(albedo))
    T = np.atleast_1d(np.asarray(T, np.float64))
    out = np.zeros((T.size, tab.shape[1]), np.float32)
    lt = np.log(Ts)
    for i, t in enumerate(T):
        if not (t > 0):
            continue
        if t <= Ts[0]:
            out[i] = tab[0] * np.float32((t / Ts[0]) ** 2)
            continue
        x = (math.log(min(t, Ts[-1])) - lt[0]) / (lt[1] - lt[0])
        i0 = min(int(x), Ts.size - 2)
        f = x - i0
        a, b = tab[i0].astype(np.float64), tab[i0 + 1].astype(np.float64)
        pos = (a > 0) & (b > 0)
        geo = np.exp((1 - f) * np.log(np.where(pos, a, 1.0)) + f * np.log(np.where(pos, b, 1.0)))
        out[i] = np.where(pos, geo, (1 - f) * a + f * b)
    return out


__all__ = ["HALO_CHORD_NODES", "HALO_CUT_RAD", "HALO_THETA_MAX_RAD", "forward_halo_fraction",
           "forward_halo_profile", "forward_halo_table", "halo_profiles", "halo_t_nodes",
           "halo_transfer", "hg_cone_fraction", "hg_small_angle_width", "second_order_shape",
           "wide_angle_factor"]
