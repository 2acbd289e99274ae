r"""Single-scattered airlight of a point light in homogeneous fog (Sun, Ramamoorthi, Narasimhan and
Nayar 2005, "A practical analytic single scattering model for real time rendering", SIGGRAPH 2005),
and its extension to a Henyey-Greenstein phase and to spot lights by quadrature.

Geometry (``docs/night_fog.md#airlight-of-a-point-light``): the viewer is at the origin, the light
at distance :math:`D_{sv}`, the view ray makes the angle :math:`\gamma` with the direction to the
light and ends on a surface at :math:`D_{vp}` (``inf``: sky). The airlight radiance (units of the
intensity per m\ :sup:`2`, i.e. cd/m\ :sup:`2` for an intensity in cd) is

.. math::

    L_a = \int_0^{D_{vp}} \varpi\beta\, p(\theta_s)\, I(\psi)\,
          \frac{e^{-\beta d(x)}}{d(x)^2}\, e^{-\beta x}\, dx,
    \qquad d(x)^2 = D_{sv}^2 + x^2 - 2 x D_{sv}\cos\gamma .

For an isotropic phase (:math:`p = 1/4\pi`) and an isotropic source it has the closed form

.. math::

    L_a = \varpi A_0 \left[F\!\left(A_1, \tfrac{\pi}{4} + \tfrac12
          \arctan\frac{T_{vp} - T_{sv}\cos\gamma}{T_{sv}\sin\gamma}\right)
          - F\!\left(A_1, \tfrac{\gamma}{2}\right)\right],

    A_0 = \frac{\beta^2 I_0 e^{-T_{sv}\cos\gamma}}{2\pi T_{sv}\sin\gamma},\quad
    A_1 = T_{sv}\sin\gamma,\quad F(u, v) = \int_0^v e^{-u\tan\xi}\, d\xi,

with :math:`T_{sv} = \beta D_{sv}`, :math:`T_{vp} = \beta D_{vp}` (Sun et al. 2005, eq. for the
airlight; the upper limit becomes :math:`\pi/2` for an unbounded ray). :math:`F` is tabulated once
(:func:`f_table`, bilinear lookup).

The quadrature form uses the substitution :math:`x = D_{sv}\cos\gamma + h\tan\xi'`,
:math:`h = D_{sv}\sin\gamma`, under which :math:`d = h\sec\xi'`, the scattering angle satisfies
:math:`\cos\theta_s = -\sin\xi'` and

.. math::

    L_a = \frac{\varpi\beta e^{-T_{sv}\cos\gamma}}{h}\int_{\gamma-\pi/2}^{\xi'_{vp}}
          p(-\sin\xi')\, I(\psi(\xi'))\, e^{-A_1(\sec\xi' + \tan\xi')}\, d\xi',

a smooth bounded integrand evaluated with Gauss-Legendre nodes (:func:`airlight_quadrature`). For
:math:`g = 0` and a full cone it equals the closed form (the substitution
:math:`\xi = \pi/4 + \xi'/2` turns :math:`\sec\xi' + \tan\xi'` into :math:`\tan\xi`).

Kernels are compiled with numba on first use (:mod:`fogsim._lazy_jit`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from fogsim._lazy_jit import LazyKernels
from fogsim.errors import FogsimInputError

kernels = LazyKernels(globals())

#: Table size of :func:`f_table` (u nodes, v nodes) and the largest tabulated u; beyond it the
#: leading asymptotic term (1 - exp(-u tan v)) / u is used (relative error <= 2/u^2 < 5e-4).
F_TABLE_SHAPE = (512, 1024)
F_TABLE_U_MAX = 64.0
_HALF_PI = 0.5 * math.pi

_TABLE: np.ndarray | None = None


def sun_f_exact(u: ArrayLike, v: ArrayLike) -> np.ndarray:
    r""":math:`F(u, v) = \int_0^v e^{-u\tan\xi}\,d\xi` by adaptive quadrature (SciPy ``quad``).

    The reference for :func:`f_table`; slow (one ``quad`` per element).

    Examples
    --------
    >>> float(sun_f_exact(0.0, 0.7))
    0.7
    >>> float(sun_f_exact(2.0, 0.0))
    0.0
    """
    from scipy.integrate import quad

    def one(uu: float, vv: float) -> float:
        if vv <= 0:
            return 0.0
        if uu == 0:
            return float(vv)
        return quad(lambda x: math.exp(-uu * math.tan(x)) if x < _HALF_PI else 0.0, 0.0,
                    min(vv, _HALF_PI), epsabs=0.0, epsrel=1e-13, limit=200)[0]

    return np.vectorize(one, otypes=[np.float64])(np.asarray(u, np.float64), np.asarray(v, np.float64))


def _gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    x, w = np.polynomial.legendre.leggauss(n)
    return x, w


def f_table() -> np.ndarray:
    r"""The tabulated :math:`F(u, v)` (built once per process, ~0.1 s).

    Nodes: :math:`w = \log(1+u)/\log(1+u_{max})` uniform in [0, 1] (``F_TABLE_SHAPE[0]`` nodes,
    :data:`F_TABLE_U_MAX`), :math:`v` uniform in :math:`[0, \pi/2]` (``F_TABLE_SHAPE[1]`` nodes).
    Each row is a cumulative 8-point Gauss-Legendre integral over the v cells, accurate to
    ~1e-13; the bilinear lookup (:func:`sun_f`) is accurate to ~1e-5 relative (tested).
    """
    global _TABLE
    if _TABLE is None:
        nu, nv = F_TABLE_SHAPE
        u = np.expm1(np.linspace(0.0, 1.0, nu) * math.log1p(F_TABLE_U_MAX))
        v = np.linspace(0.0, _HALF_PI, nv)
        x, w = _gauss_legendre(8)
        a, b = v[:-1], v[1:]
        xi = 0.5 * (b - a)[:, None] * x[None, :] + 0.5 * (a + b)[:, None]  # (nv-1, 8)
        with np.errstate(over="ignore"):
            tan = np.tan(xi)
        cells = np.exp(-u[:, None, None] * tan[None]) @ w * 0.5 * (b - a)[None, :]  # (nu, nv-1)
        tab = np.zeros((nu, nv))
        tab[:, 1:] = np.cumsum(cells, axis=1)
        _TABLE = tab
    return _TABLE


@kernels.register(inline="always")
def _atan(x):  # pragma: no cover - numba
    """arctan by range reduction to |t| <= tan(pi/8) and a degree-9 odd polynomial (Cephes
    ``atanf`` coefficients; |error| < 1e-8 rad). Branch-free (selects), so loops over it
    vectorise; ~1.5x faster than ``math.atan`` even scalar."""
    ax = abs(x)
    big = ax > 2.414213562373095
    mid = ax > 0.41421356237309503
    t = -1.0 / max(ax, 1e-300) if big else ((ax - 1.0) / (ax + 1.0) if mid else ax)
    off = 1.5707963267948966 if big else (0.7853981633974483 if mid else 0.0)
    z = t * t
    r = off + ((((8.05374449538e-2 * z - 1.38776856032e-1) * z + 1.99777106478e-1) * z
                - 3.33329491539e-1) * z * t + t)
    return r if x >= 0.0 else -r


@kernels.register(inline="always")
def _f_urow(nu, u):  # pragma: no cover - numba
    """Row (index, weight) of u <= 64 in :func:`f_table` (shared by every v lookup at this u)."""
    fu = math.log1p(u) * ((nu - 1) / 4.174387269895637)  # log1p(64)
    i = min(int(fu), nu - 2)
    return i, fu - i


@kernels.register(inline="always")
def _f_row(tab, i, a, v):  # pragma: no cover - numba
    """Bilinear F at the row (i, a) of :func:`_f_urow` and v in [0, pi/2]."""
    nv = tab.shape[1]
    fv = v * ((nv - 1) / 1.5707963267948966)
    j = min(int(fv), nv - 2)
    b = fv - j
    return ((1.0 - a) * ((1.0 - b) * tab[i, j] + b * tab[i, j + 1])
            + a * ((1.0 - b) * tab[i + 1, j] + b * tab[i + 1, j + 1]))


@kernels.register(inline="always")
def _f_lookup(tab, u, v):  # pragma: no cover - numba
    """Bilinear lookup of F(u, v) in :func:`f_table`; u >= 0, v in [0, pi/2]."""
    if v <= 0.0:
        return 0.0
    if v > 1.5707963267948966:
        v = 1.5707963267948966
    if u > 64.0:
        t = math.tan(v) if v < 1.5707963267948966 else 1e300
        return -math.expm1(-u * t) / u
    i, a = _f_urow(tab.shape[0], u)
    return _f_row(tab, i, a, v)


@kernels.register()
def _f_lookup_many(tab, u, v, out):  # pragma: no cover - numba
    for k in range(u.size):
        out[k] = _f_lookup(tab, u[k], v[k])


@kernels.register(inline="always")
def _tan_vhi(x):  # pragma: no cover - numba
    """tan(pi/4 + atan(x)/2) = x + sqrt(1 + x^2), without cancellation for x < 0."""
    r = math.sqrt(1.0 + x * x)
    return x + r if x >= 0.0 else 1.0 / (r - x)


@kernels.register(inline="always")
def _iso_airlight(tab, beta, dsv, cosg, sing, dvp):  # pragma: no cover - numba
    """Sun et al. (2005) closed form per unit intensity and albedo (isotropic phase and source).

    ``sing`` > 0 (the caller clamps gamma away from 0); ``dvp`` may be inf. Both F lookups share
    the table row of u = A1; beyond the table (A1 > 64) F(u, v) = (1 - e^{-u tan v})/u with
    tan v from the arguments (no trigonometric call)."""
    if dvp <= 0.0 or beta <= 0.0:
        return 0.0
    tsv = beta * dsv
    a1 = tsv * sing
    a0 = beta * beta * math.exp(-tsv * cosg) / (2.0 * math.pi * a1)
    inf = dvp == math.inf
    x = 0.0 if inf else (beta * dvp - tsv * cosg) / a1
    if a1 > 64.0:
        thi = 1e300 if inf else _tan_vhi(x)
        tlo = sing / (1.0 + cosg) if cosg > -1.0 else 1e300  # tan(gamma / 2)
        return a0 * (math.expm1(-a1 * tlo) - math.expm1(-a1 * thi)) / a1
    vhi = 1.5707963267948966 if inf else 0.7853981633974483 + 0.5 * _atan(x)
    i, a = _f_urow(tab.shape[0], a1)
    glo = _atan(sing / (1.0 + cosg)) if cosg > -1.0 else 1.5707963267948966  # gamma / 2
    return a0 * (_f_row(tab, i, a, vhi) - _f_row(tab, i, a, glo))


@kernels.register()
def _iso_airlight_many(tab, beta, dsv, cosg, sing, dvp, out):  # pragma: no cover - numba
    for k in range(out.size):
        out[k] = _iso_airlight(tab, beta, dsv[k], cosg[k], sing[k], dvp[k])


@kernels.register(inline="always")
def _cone_weight(cos_psi, cos_outer, cos_inner):  # pragma: no cover - numba
    """Spot profile: 1 inside the inner cone, 0 outside the outer one, smoothstep between."""
    if cos_outer <= -1.0:
        return 1.0
    if cos_psi >= cos_inner:
        return 1.0
    if cos_psi <= cos_outer:
        return 0.0
    t = (cos_psi - cos_outer) / (cos_inner - cos_outer)
    return t * t * (3.0 - 2.0 * t)


@kernels.register(inline="always")
def _hg(cos_t, g):  # pragma: no cover - numba
    if g == 0.0:
        return 0.07957747154594767  # 1 / (4 pi)
    den = 1.0 + g * g - 2.0 * g * cos_t
    return 0.07957747154594767 * (1.0 - g * g) / (den * math.sqrt(den))


@kernels.register(inline="always")
def _quad_segment(beta, dsv, cosg, sing, lx, ly, lz, ox, oy, oz, ax, ay, az, cos_outer, cos_inner,
                  g, xa, xb, gx, gw):  # pragma: no cover - numba
    """Integral of the xi' integrand over [xa, xb] (Gauss-Legendre nodes gx, weights gw), without
    the prefactor beta exp(-T cos gamma) / h."""
    if xb <= xa:
        return 0.0
    h = dsv * sing
    a1 = beta * h
    half = 0.5 * (xb - xa)
    mid = 0.5 * (xb + xa)
    acc = 0.0
    for k in range(gx.size):
        xp = mid + half * gx[k]
        s = math.sin(xp)
        c = math.cos(xp)
        if c <= 1e-300:
            continue
        e = a1 * (1.0 + s) / c  # sec + tan
        if e > 700.0:
            continue
        w = math.exp(-e) * _hg(-s, g)
        if cos_outer > -1.0:
            x = dsv * cosg + h * s / c
            d = h / c
            cp = (ax * (x * ox - lx) + ay * (x * oy - ly) + az * (x * oz - lz)) / d
            w *= _cone_weight(cp, cos_outer, cos_inner)
        acc += gw[k] * w
    return acc * half


@kernels.register(inline="always")
def _quad_airlight(beta, lx, ly, lz, ox, oy, oz, dvp, ax, ay, az, cos_outer, cos_inner, g, min_sin,
                   gx, gw):  # pragma: no cover - numba
    """Airlight per unit (on-axis) intensity and albedo along the unit ray o from the origin to
    dvp, light at l, spot axis a (ignored for a full cone), HG asymmetry g."""
    if dvp <= 0.0 or beta <= 0.0:
        return 0.0
    dsv = math.sqrt(lx * lx + ly * ly + lz * lz)
    cosg = (lx * ox + ly * oy + lz * oz) / dsv
    cosg = min(1.0, max(-1.0, cosg))
    sing = math.sqrt(max(0.0, 1.0 - cosg * cosg))
    if sing < min_sin:
        sing = min_sin
        cosg = math.copysign(math.sqrt(1.0 - sing * sing), cosg)
    h = dsv * sing
    lo = -math.atan2(cosg, sing)  # gamma - pi/2
    if dvp == math.inf:
        hi = 1.5707963267948966
    else:
        hi = math.atan((dvp - dsv * cosg) / h)
    pre = beta * math.exp(-beta * dsv * cosg) / h
    return pre * _quad_segment(beta, dsv, cosg, sing, lx, ly, lz, ox, oy, oz, ax, ay, az, cos_outer,
                               cos_inner, g, lo, hi, gx, gw)


@kernels.register()
def _quad_airlight_many(beta, lights, dirs, dvp, axes, cos_outer, cos_inner, g, min_sin, gx, gw,
                        out):  # pragma: no cover - numba
    for k in range(out.size):
        out[k] = _quad_airlight(beta, lights[k, 0], lights[k, 1], lights[k, 2], dirs[k, 0], dirs[k, 1],
                                dirs[k, 2], dvp[k], axes[k, 0], axes[k, 1], axes[k, 2], cos_outer[k],
                                cos_inner[k], g, min_sin, gx, gw)


def sun_f(u: ArrayLike, v: ArrayLike) -> np.ndarray:
    """:math:`F(u, v)` by bilinear lookup in :func:`f_table` (broadcast arrays, float64)."""
    kernels.compile()
    uu, vv = np.broadcast_arrays(np.asarray(u, np.float64), np.asarray(v, np.float64))
    if (uu < 0).any() or (vv < 0).any():
        raise FogsimInputError("sun_f: expected u >= 0 and v >= 0")
    out = np.empty(uu.shape)
    _f_lookup_many(f_table(), np.ascontiguousarray(uu).ravel(), np.ascontiguousarray(vv).ravel(),
                   out.reshape(-1))
    return out


def _check_beta(beta: float) -> float:
    b = float(beta)
    if not (math.isfinite(b) and b >= 0):
        raise FogsimInputError(f"beta={beta!r}: expected an extinction coefficient >= 0 (1/m)")
    return b


def point_light_airlight(beta: float, d_sv: ArrayLike, d_vp: ArrayLike, gamma: ArrayLike,
                         intensity: ArrayLike = 1.0, albedo: float = 1.0, *,
                         exact: bool = False) -> np.ndarray:
    r"""Single-scattered airlight of an isotropic point light, isotropic phase (Sun et al. 2005).

    Parameters
    ----------
    beta : float
        Extinction coefficient :math:`\beta` (1/m).
    d_sv : array_like
        Viewer-to-light distance :math:`D_{sv}` (m, > 0).
    d_vp : array_like
        Length of the view ray :math:`D_{vp}` (m; ``inf`` for sky).
    gamma : array_like
        Angle between the view ray and the direction to the light (rad, in (0, pi)).
    intensity : array_like
        Intensity :math:`I_0` (e.g. cd; the result is then in cd/m^2).
    albedo : float
        Single-scattering albedo :math:`\varpi` (the scattering coefficient is
        :math:`\varpi\beta`; Sun et al. assume 1).
    exact : bool
        Evaluate :math:`F` by adaptive quadrature (:func:`sun_f_exact`) instead of the table.

    Returns
    -------
    ndarray
        :math:`L_a` (see the module docstring for the equation).

    Examples
    --------
    >>> round(float(point_light_airlight(0.02, 10.0, 50.0, 0.3, exact=True)), 9)
    0.001089479
    """
    b = _check_beta(beta)
    dsv, dvp, gam, i0 = np.broadcast_arrays(*(np.asarray(a, np.float64) for a in
                                              (d_sv, d_vp, gamma, intensity)))
    if (dsv <= 0).any() or (dvp < 0).any() or (gam <= 0).any() or (gam >= math.pi).any():
        raise FogsimInputError("point_light_airlight: expected d_sv > 0, d_vp >= 0 and gamma in (0, pi)")
    if not exact:
        kernels.compile()
        out = np.empty(dsv.shape)
        _iso_airlight_many(f_table(), b, np.ascontiguousarray(dsv).ravel(),
                           np.ascontiguousarray(np.cos(gam)).ravel(),
                           np.ascontiguousarray(np.sin(gam)).ravel(), np.ascontiguousarray(dvp).ravel(),
                           out.reshape(-1))
        return albedo * i0 * out
    tsv = b * dsv
    a1 = tsv * np.sin(gam)
    with np.errstate(divide="ignore", invalid="ignore"):
        a0 = b * b * np.exp(-tsv * np.cos(gam)) / (2.0 * math.pi * a1)
        vhi = np.where(np.isinf(dvp), _HALF_PI,
                       0.25 * math.pi + 0.5 * np.arctan((b * dvp - tsv * np.cos(gam)) / a1))
    la = a0 * (sun_f_exact(a1, vhi) - sun_f_exact(a1, gam / 2.0))
    return albedo * i0 * np.where((dvp == 0) | (b == 0), 0.0, la)


def airlight_quadrature(beta: float, light_m: ArrayLike, view_dir: ArrayLike, d_vp: ArrayLike, *,
                        intensity: ArrayLike = 1.0, albedo: float = 1.0, g: float = 0.0,
                        spot_axis: ArrayLike | None = None, cone_half_angle_rad: float = math.pi,
                        falloff_rad: float = 0.0, nodes: int = 64,
                        min_gamma_rad: float = 1e-6) -> np.ndarray:
    r"""Single-scattered airlight of a point or spot light, Henyey-Greenstein phase, by
    Gauss-Legendre quadrature in the transformed variable :math:`\xi'` (module docstring).

    Parameters
    ----------
    beta : float
        Extinction coefficient (1/m).
    light_m : array_like (..., 3)
        Light position relative to the viewer (m).
    view_dir : array_like (..., 3)
        View ray directions (normalised here).
    d_vp : array_like (...)
        Ray lengths (m; ``inf`` for sky).
    intensity : array_like
        On-axis intensity (cd for cd/m^2).
    albedo, g : float
        Single-scattering albedo and HG asymmetry parameter (0: isotropic; > 0 forward).
    spot_axis : array_like (3,) or (..., 3), optional
        Spot direction (unit vector); with ``cone_half_angle_rad < pi``.
    cone_half_angle_rad, falloff_rad : float
        Spot cone: full intensity up to ``cone - falloff``, smoothstep to 0 at ``cone``.
    nodes : int
        Gauss-Legendre nodes over the whole ray.
    min_gamma_rad : float
        Rays closer to the light direction are evaluated at this angle (the integrand diverges
        like 1/gamma on the light's own ray).

    Returns
    -------
    ndarray (...)

    Examples
    --------
    >>> import math
    >>> la = airlight_quadrature(0.02, [10 * math.cos(0.3), 10 * math.sin(0.3), 0], [1, 0, 0], 50.0)
    >>> round(float(la), 9)
    0.001089479
    """
    kernels.compile()
    b = _check_beta(beta)
    if not (-1.0 < g < 1.0):
        raise FogsimInputError(f"g={g!r}: expected an HG asymmetry parameter in (-1, 1)")
    lm = np.asarray(light_m, np.float64)
    vd = np.asarray(view_dir, np.float64)
    dv = np.asarray(d_vp, np.float64)
    shape = np.broadcast_shapes(lm.shape[:-1], vd.shape[:-1], dv.shape)
    lm = np.ascontiguousarray(np.broadcast_to(lm, shape + (3,))).reshape(-1, 3)
    vd = np.broadcast_to(vd, shape + (3,)).reshape(-1, 3)
    vd = np.ascontiguousarray(vd / np.linalg.norm(vd, axis=-1, keepdims=True))
    dv = np.ascontiguousarray(np.broadcast_to(dv, shape)).ravel()
    if (np.linalg.norm(lm, axis=-1) <= 0).any() or (dv < 0).any():
        raise FogsimInputError("airlight_quadrature: expected the light away from the viewer and d_vp >= 0")
    co, ci = cone_cosines(cone_half_angle_rad, falloff_rad)
    if spot_axis is None:
        if co > -1.0:
            raise FogsimInputError("airlight_quadrature: a cone needs spot_axis=")
        ax = np.zeros((dv.size, 3))
    else:
        ax = np.asarray(spot_axis, np.float64)
        ax = ax / np.linalg.norm(ax, axis=-1, keepdims=True)
        ax = np.ascontiguousarray(np.broadcast_to(ax, shape + (3,))).reshape(-1, 3)
    gx, gw = _gauss_legendre(int(nodes))
    out = np.empty(dv.size)
    _quad_airlight_many(b, lm, vd, dv, ax, np.full(dv.size, co), np.full(dv.size, ci), float(g),
                        math.sin(min_gamma_rad), gx, gw, out)
    return (albedo * np.broadcast_to(np.asarray(intensity, np.float64), shape) * out.reshape(shape))


def cone_cosines(cone_half_angle_rad: float, falloff_rad: float = 0.0) -> tuple[float, float]:
    """(cos outer, cos inner) of a spot profile; a half angle >= pi is a full sphere (-1, -1)."""
    c = float(cone_half_angle_rad)
    f = float(falloff_rad)
    if not (c > 0 and math.isfinite(c)) or not (0 <= f <= c):
        raise FogsimInputError(f"cone_half_angle_rad={cone_half_angle_rad!r}, falloff_rad={falloff_rad!r}: "
                               "expected a cone > 0 and 0 <= falloff <= cone")
    if c >= math.pi:
        return -1.0, -1.0
    return math.cos(c), math.cos(c - f) if f > 0 else math.cos(c) + 1e-12


__all__ = ["F_TABLE_SHAPE", "F_TABLE_U_MAX", "airlight_quadrature", "cone_cosines", "f_table",
           "point_light_airlight", "sun_f", "sun_f_exact"]
