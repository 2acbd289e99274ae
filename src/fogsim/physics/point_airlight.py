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

The same substitution gives a closed form for a point light with any phase: the scattering angle
is :math:`\theta_s = \pi/2 + \xi' = 2\xi`, so

.. math::

    L_a = \varpi A_0\,[G_g(A_1, v_{vp}) - G_g(A_1, \gamma/2)],\qquad
    G_g(u, v) = \int_0^v 4\pi\, p_g(2\xi)\, e^{-u\tan\xi}\, d\xi,

with the same :math:`A_0, A_1` and limits as above; :math:`G_0 = F`. :math:`G_g` is tabulated once
per g (:func:`phase_table`) on a square-root v axis that resolves the forward peak at
:math:`v = 0`. A spot light's cone cuts the ray into at most five pieces (the roots of two
quadratics in the ray parameter, :func:`cone_pieces`): outside the cone (skipped), inside the
inner cone (weight 1: the table) and in the soft edge (quadrature).

Kernels are compiled with numba on first use (:mod:`fogsim._lazy_jit`).
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numpy.typing import ArrayLike

from fogsim._lazy_jit import LazyKernels
from fogsim.errors import FogsimInputError
from fogsim.physics.checks import real_array, real_scalar

kernels = LazyKernels(globals())

#: Table size of :func:`f_table` (u nodes, v nodes), the largest tabulated u (beyond it the
#: leading asymptotic term (1 - exp(-u tan v)) / u is used, relative error <= 2/u^2 < 5e-4) and
#: the scale of the u axis, log(1 + u / u0): dense at u = 0, where F(u, pi/2) ~ pi/2 + u log u.
F_TABLE_SHAPE = (1024, 1024)
F_TABLE_U_MAX = 64.0
F_TABLE_U0 = 1e-3
#: Table size of :func:`phase_table` (the same u nodes as F; v on a square-root axis). Beyond
#: ``F_TABLE_U_MAX`` a light with g != 0 is integrated by quadrature (the forward peak makes the
#: leading asymptotic term too coarse there).
G_TABLE_SHAPE = (1024, 1024)
#: A light behind the start of a view ray (cos gamma < 0): the closed form's A0 carries
#: e^{T_sv |cos gamma|} and multiplies the difference of two nearly equal values of F / G_g, so
#: the table's error is amplified by that factor (a lamp 500 m behind in MOR 30 m fog gave
#: 1e22 instead of 1e-51). Beyond this exponent, -T_sv cos gamma, a ray is integrated by
#: quadrature (:func:`airlight_quadrature`'s) instead of the table.
BEHIND_TABLE_MAX = 0.5
#: ... and beyond this one its airlight is below e^{-700 / sqrt 2} of the light's (d >= (D_sv +
#: x) / sqrt 2 along such a ray): 0, where the prefactor e^{-T_sv cos gamma} would overflow.
BEHIND_ZERO = 700.0
#: A light nearly straight behind the ray (cos gamma < 0 and sin gamma below this): A0 ~
#: 1 / (T_sv sin gamma) multiplies G's increment over [gamma / 2, v_vp], an interval narrower
#: than (pi - gamma) / 2 next to v = pi/2, so the table's bilinear error is amplified by
#: ~1 / sin gamma (at gamma = 3.14 the closed form gave +94 %). Such rays are integrated by
#: quadrature too (``docs/night_fog.md#airlight-of-a-point-light``).
BEHIND_SIN_MIN = 0.2
#: A point light's ray is read from the table only where G's increment G(A1, v_vp) - G(A1,
#: gamma / 2) is at least this fraction of G(A1, v_vp); a smaller one is a difference of two
#: nearly equal tabulated values (a very short ray, a far light in dense fog), integrated by
#: quadrature instead.
TABLE_MIN_INCREMENT = 0.05
_HALF_PI = 0.5 * math.pi

_TABLE: np.ndarray | None = None
_GTABLES: dict[float, np.ndarray] = {}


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
    return phase_g_exact(u, v, 0.0)


def phase_g_exact(u: ArrayLike, v: ArrayLike, g: float) -> np.ndarray:
    r""":math:`G_g(u, v) = \int_0^v 4\pi p_g(2\xi)\, e^{-u\tan\xi}\,d\xi` (HG phase :math:`p_g`;
    :math:`G_0 = F`) by adaptive quadrature (SciPy ``quad``, the forward peak split off); the
    reference for :func:`phase_table`."""
    return _g_piece_exact(u, 0.0, v, g, 0.0)


def _g_piece_exact(u: ArrayLike, v0: ArrayLike, v1: ArrayLike, g: float, shift: ArrayLike) -> np.ndarray:
    r""":math:`e^{s} [G_g(u, v_1) - G_g(u, v_0)] = \int_{v_0}^{v_1} 4\pi p_g(2\xi)\,
    e^{s - u\tan\xi}\,d\xi` by adaptive quadrature, the factor :math:`e^s` inside the
    exponent (``shift`` s: a light behind the ray has :math:`s = -T_{sv}\cos\gamma` up to
    hundreds while the integrand is below :math:`e^{-T_{sv}}`)."""
    from scipy.integrate import quad

    g = float(g)

    def ph(x: float) -> float:
        if g == 0.0:
            return 1.0
        return (1.0 - g * g) / (1.0 + g * g - 2.0 * g * math.cos(2.0 * x)) ** 1.5

    def one(uu: float, va: float, vv: float, sh: float) -> float:
        va = max(va, 0.0)
        top = min(vv, _HALF_PI)
        if top <= va:
            return 0.0
        if uu == 0 and g == 0.0:
            return float(top - va) * math.exp(sh)
        f = (lambda x: ph(x) * math.exp(sh - uu * math.tan(x)) if x < _HALF_PI else 0.0)
        pts = [p for p in (0.5 * (1.0 - abs(g)), 2.0 * (1.0 - abs(g))) if va < p < top] if g else []
        return quad(f, va, top, points=pts or None, epsabs=0.0, epsrel=1e-13, limit=400)[0]

    return np.vectorize(one, otypes=[np.float64])(*(np.asarray(a, np.float64) for a in (u, v0, v1, shift)))


@functools.lru_cache(maxsize=32)
def _gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    x, w = np.polynomial.legendre.leggauss(n)
    x.flags.writeable = False
    w.flags.writeable = False
    return x, w


def _build_table(g: float, shape: tuple[int, int], sqrt_axis: bool) -> np.ndarray:
    """Cumulative 8-point Gauss-Legendre integral of 4 pi p_g(2 xi) e^{-u tan xi} over the v cells
    (rows: u nodes of :func:`f_table`; columns: v = (pi/2) c or (pi/2) c^2, c uniform in [0, 1])."""
    nu, nv = shape
    u = F_TABLE_U0 * np.expm1(np.linspace(0.0, 1.0, nu) * math.log1p(F_TABLE_U_MAX / F_TABLE_U0))
    c = np.linspace(0.0, 1.0, nv)
    v = _HALF_PI * (c * c if sqrt_axis else c)
    x, w = _gauss_legendre(8)
    a, b = v[:-1], v[1:]
    xi = 0.5 * (b - a)[:, None] * x[None, :] + 0.5 * (a + b)[:, None]  # (nv-1, 8)
    with np.errstate(over="ignore"):
        tan = np.tan(xi)
    tab = np.zeros((nu, nv))
    for r0 in range(0, nu, 64):  # rows in chunks (bounded temporaries)
        e = np.exp(-u[r0:r0 + 64, None, None] * tan[None])
        if g != 0.0:
            e *= ((1.0 - g * g) / (1.0 + g * g - 2.0 * g * np.cos(2.0 * xi)) ** 1.5)[None]
        tab[r0:r0 + 64, 1:] = np.cumsum(e @ w * 0.5 * (b - a)[None, :], axis=1)
    return tab


def f_table() -> np.ndarray:
    r"""The tabulated :math:`F(u, v)` (built once per process, ~0.1 s).

    Nodes: :math:`w = \log(1+u/u_0)/\log(1+u_{max}/u_0)` uniform in [0, 1] (``F_TABLE_SHAPE[0]``
    nodes, :data:`F_TABLE_U_MAX`, :data:`F_TABLE_U0`), :math:`v` uniform in :math:`[0, \pi/2]` (``F_TABLE_SHAPE[1]`` nodes).
    Each row is a cumulative 8-point Gauss-Legendre integral over the v cells, accurate to
    ~1e-13; the bilinear lookup (:func:`sun_f`) is accurate to ~1e-5 relative (tested).
    """
    global _TABLE
    if _TABLE is None:
        _TABLE = _build_table(0.0, F_TABLE_SHAPE, False)
    return _TABLE


def phase_table(g: float) -> tuple[np.ndarray, bool]:
    r"""The table of a point light's airlight integral for the HG asymmetry g and its v axis:
    (:func:`f_table`, False) for g = 0 (uniform v: the closed form's F), else the tabulated
    :math:`G_g(u, v)` (built once per process and g, ~0.1 s) and True: the same u nodes as F, v
    on a square-root axis :math:`v = (\pi/2)c^2` (``G_TABLE_SHAPE[1]`` uniform c nodes), dense
    at the forward peak (v = 0, width ~(1 - g)/2). Bilinear lookup (:func:`phase_g`): accurate
    to ~1e-5 relative at g = 0.87 (tested)."""
    g = float(g)
    if not (-1.0 < g < 1.0):
        raise FogsimInputError(f"g={g!r}: expected an HG asymmetry parameter in (-1, 1)")
    if g == 0.0:
        return f_table(), False
    tab = _GTABLES.get(g)
    if tab is None:
        tab = _GTABLES[g] = _build_table(g, G_TABLE_SHAPE, True)
    return tab, True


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
    fu = math.log1p(u * 1000.0) * ((nu - 1) / 11.06665398721974)  # u0 = 1e-3; log1p(64 / u0)
    i = min(int(fu), nu - 2)
    return i, fu - i


@kernels.register(inline="always")
def _t_row(tab, sq, i, a, v):  # pragma: no cover - numba
    """Bilinear lookup at the row (i, a) of :func:`_f_urow` and v in [0, pi/2] of a table on a
    uniform (sq False: :func:`f_table`) or square-root (sq True: :func:`phase_table`) v axis;
    linear in v within the cell either way (on the square-root axis the cell's fraction is
    (fv^2 - j^2) / (2 j + 1)). Branch-free (selects), so loops over it vectorise."""
    nv = tab.shape[1]
    c = max(v, 0.0) * 0.6366197723675814  # 2 / pi
    fv = (math.sqrt(c) if sq else c) * (nv - 1)
    j = min(int(fv), nv - 2)
    b = (fv - j) * (fv + j) / (2 * j + 1) if sq else fv - j
    return ((1.0 - a) * ((1.0 - b) * tab[i, j] + b * tab[i, j + 1])
            + a * ((1.0 - b) * tab[i + 1, j] + b * tab[i + 1, j + 1]))


@kernels.register(inline="always")
def _f_row(tab, i, a, v):  # pragma: no cover - numba
    """Bilinear F at the row (i, a) of :func:`_f_urow` and v in [0, pi/2] (:func:`f_table`)."""
    return _t_row(tab, False, i, a, v)


@kernels.register(inline="always")
def _t_lookup(tab, sq, u, v):  # pragma: no cover - numba
    """Bilinear lookup of F(u, v) (sq False) or G_g(u, v) (sq True); u in [0, 64], v in [0, pi/2]."""
    if v <= 0.0:
        return 0.0
    if v > 1.5707963267948966:
        v = 1.5707963267948966
    i, a = _f_urow(tab.shape[0], u)
    return _t_row(tab, sq, i, a, v)


@kernels.register(inline="always")
def _f_lookup(tab, u, v):  # pragma: no cover - numba
    """Bilinear lookup of F(u, v) in :func:`f_table`; u >= 0, v in [0, pi/2]."""
    if u > 64.0 and v > 0.0:
        t = math.tan(v) if v < 1.5707963267948966 else 1e300
        return -math.expm1(-u * t) / u
    return _t_lookup(tab, False, u, v)


@kernels.register()
def _f_lookup_many(tab, u, v, out):  # pragma: no cover - numba
    for k in range(u.size):
        out[k] = _f_lookup(tab, u[k], v[k])


@kernels.register()
def _t_lookup_many(tab, sq, u, v, out):  # pragma: no cover - numba
    for k in range(u.size):
        out[k] = _t_lookup(tab, sq, u[k], v[k])


@kernels.register(inline="always")
def _tan_vhi(x):  # pragma: no cover - numba
    """tan(pi/4 + atan(x)/2) = x + sqrt(1 + x^2), without cancellation for x < 0."""
    r = math.sqrt(1.0 + x * x)
    return x + r if x >= 0.0 else 1.0 / (r - x)


@kernels.register(inline="always")
def _table_airlight_cond(tab, sq, beta, dsv, cosg, sing, dvp):  # pragma: no cover - numba
    """(A point light's airlight per unit intensity and albedo, A0 [G(A1, v_vp) - G(A1, gamma/2)],
    from the table (F: sq False; G_g: sq True, only for A1 <= 64 -- the callers integrate larger
    A1 by quadrature when g != 0); whether it is well conditioned: G's increment at least
    :data:`TABLE_MIN_INCREMENT` of G(A1, v_vp)).

    ``sing`` > 0 (the caller clamps gamma away from 0); ``dvp`` may be inf. Both lookups share
    the table row of u = A1; beyond the table (A1 > 64) F(u, v) = (1 - e^{-u tan v})/u with
    tan v from the arguments (no trigonometric call; always well conditioned)."""
    if dvp <= 0.0 or beta <= 0.0:
        return 0.0, True
    tsv = beta * dsv
    a1 = tsv * sing
    inf = dvp == math.inf
    x = 0.0 if inf else (beta * dvp - tsv * cosg) / a1
    if a1 > 64.0:
        # A0 (e^{-A1 tan v0} - e^{-A1 tan v1}) / A1 with A1 tan(gamma / 2) = T_sv (1 - cos gamma):
        # beta^2 e^{-T_sv} (1 - e^{-A1 (tan v1 - tan v0)}) / (2 pi A1^2), which neither overflows
        # nor cancels (for any gamma)
        thi = 1e300 if inf else _tan_vhi(x)
        tlo = sing / (1.0 + cosg) if cosg > -1.0 else 1e300  # tan(gamma / 2)
        return (beta * beta * math.exp(-tsv) * -math.expm1(-a1 * max(thi - tlo, 0.0))
                / (2.0 * math.pi * a1 * a1)), True
    a0 = beta * beta * math.exp(-tsv * cosg) / (2.0 * math.pi * a1)
    vhi = 1.5707963267948966 if inf else 0.7853981633974483 + 0.5 * _atan(x)
    i, a = _f_urow(tab.shape[0], a1)
    glo = _atan(sing / (1.0 + cosg)) if cosg > -1.0 else 1.5707963267948966  # gamma / 2
    ghi = _t_row(tab, sq, i, a, vhi)
    dg = ghi - _t_row(tab, sq, i, a, glo)
    return a0 * dg, dg >= TABLE_MIN_INCREMENT * ghi


@kernels.register(inline="always")
def _table_airlight(tab, sq, beta, dsv, cosg, sing, dvp):  # pragma: no cover - numba
    """The value of :func:`_table_airlight_cond` (a sky value for culling; callers that need the
    accurate airlight check its conditioning)."""
    return _table_airlight_cond(tab, sq, beta, dsv, cosg, sing, dvp)[0]


@kernels.register(inline="always")
def _iso_airlight(tab, beta, dsv, cosg, sing, dvp):  # pragma: no cover - numba
    """Sun et al. (2005) closed form per unit intensity and albedo (isotropic phase and source)."""
    return _table_airlight(tab, False, beta, dsv, cosg, sing, dvp)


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
def _phase_bound(cosg, g):  # pragma: no cover - numba
    """max of 4 pi p_g over the scattering angles of a ray, [gamma, pi]: at gamma (g >= 0, HG
    decreasing in theta) or at pi (g < 0)."""
    return 12.566370614359172 * _hg(cosg if g >= 0.0 else -1.0, g)


@kernels.register(inline="always")
def _gl_pick(length, dens, nmin, lad):  # pragma: no cover - numba
    """(offset, n) of the Gauss-Legendre rule for an interval of ``length`` rad in the packed
    rules of :func:`gl_rules`: ``dens`` nodes per rad, at least nmin, rounded up to the ladder
    ``lad`` of rule sizes (its last: the most)."""
    need = max(nmin, int(math.ceil(length * dens)))
    off = 0
    for q in range(lad.size - 1):
        if lad[q] >= need:
            return off, lad[q]
        off += lad[q]
    return off, lad[lad.size - 1]


@kernels.register(inline="always")
def _quad_segment(beta, dsv, cosg, sing, lx, ly, lz, ox, oy, oz, ax, ay, az, cos_outer, cos_inner,
                  g, xa, xb, glx, glw, off, n):  # pragma: no cover - numba
    """Integral of the xi' integrand over [xa, xb] with the n-node Gauss-Legendre rule at ``off``
    of the packed rules (glx, glw) of :func:`gl_rules`, without the prefactor
    beta exp(-T cos gamma) / h. ``cos_outer`` <= -1: no cone weight (a point light, or a piece
    inside the inner cone)."""
    if xb <= xa:
        return 0.0
    h = dsv * sing
    a1 = beta * h
    half = 0.5 * (xb - xa)
    mid = 0.5 * (xb + xa)
    acc = 0.0
    for k in range(n):
        xp = mid + half * glx[off + k]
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
        acc += glw[off + k] * w
    return acc * half


@kernels.register(inline="always")
def _quad_piece(beta, dsv, cosg, sing, lx, ly, lz, ox, oy, oz, ax, ay, az, cos_outer, cos_inner, g, xa,
                xb, glx, glw, lad, dens, nmin):  # pragma: no cover - numba
    """:func:`_quad_segment` over [xa, xb] with its rule picked by :func:`_gl_pick` from the
    length and from the e-folds E of the attenuation e^{-A1 (sec xi' + tan xi')} (at least
    0.6 E nodes); the piece ends where the attenuation has fallen by e^{-40} from its start
    (the rest is below 4e-18 of it: the phase varies by less than (1 + |g|)^3 / (1 - |g|)^3)."""
    if xb <= xa:
        return 0.0
    a1 = beta * dsv * sing
    ta = (1.0 + math.sin(xa)) / max(math.cos(xa), 1e-300)
    if a1 * ta > 700.0:
        return 0.0
    if a1 > 0.0:
        xb = min(xb, 2.0 * math.atan(ta + 40.0 / a1) - 1.5707963267948966)
        tb = (1.0 + math.sin(xb)) / max(math.cos(xb), 1e-300)
        nm = max(nmin, int(math.ceil(0.6 * a1 * (tb - ta))))
    else:
        nm = nmin
    off, n = _gl_pick(xb - xa, dens, nm, lad)
    return _quad_segment(beta, dsv, cosg, sing, lx, ly, lz, ox, oy, oz, ax, ay, az, cos_outer, cos_inner,
                         g, xa, xb, glx, glw, off, n)


@kernels.register(inline="always")
def _cone_roots(c, alpha, alpha0, cosg, sing, lo, hi, pts, m):  # pragma: no cover - numba
    """Append to pts[m:] the xi' in (lo, hi) where the ray crosses the double cone of cosine c
    around the spot axis (both nappes: spurious roots only add split points); s = x / D_sv
    solves (alpha s + alpha0)^2 = c^2 (s^2 - 2 s cos(gamma) + 1). Returns the new count."""
    qa = alpha * alpha - c * c
    qb = 2.0 * (alpha * alpha0 + c * c * cosg)
    qc = alpha0 * alpha0 - c * c
    r0 = -1.0
    r1 = -1.0
    if abs(qa) < 1e-12:
        if qb != 0.0:
            r0 = -qc / qb
    else:
        disc = qb * qb - 4.0 * qa * qc
        if disc >= 0.0:
            q = -0.5 * (qb + math.copysign(math.sqrt(disc), qb))
            r0 = q / qa
            if q != 0.0:
                r1 = qc / q
    for r in (r0, r1):
        if r > 0.0:
            t = math.atan((r - cosg) / sing)
            if lo < t < hi:
                pts[m] = t
                m += 1
    return m


@kernels.register(inline="always")
def _cone_pieces(cosg, sing, lx, ly, lz, dsv, ox, oy, oz, ax, ay, az, cos_outer, cos_inner, lo, hi,
                 pts, pc):  # pragma: no cover - numba
    """The pieces of [lo, hi] (in xi') where a spot's weight is > 0: pc[p] = (xi'_0, xi'_1, kind),
    kind 1 inside the inner cone (weight 1), 2 in the soft edge; sorted, adjacent pieces of one
    kind merged. Split points: the ray's crossings of the outer and inner cones. Returns the
    number of pieces (0: the ray misses the cone)."""
    alpha = ax * ox + ay * oy + az * oz
    alpha0 = -(ax * lx + ay * ly + az * lz) / dsv
    pts[0] = lo
    m = _cone_roots(cos_outer, alpha, alpha0, cosg, sing, lo, hi, pts, 1)
    m = _cone_roots(cos_inner, alpha, alpha0, cosg, sing, lo, hi, pts, m)
    pts[m] = hi
    m += 1
    for i in range(1, m):  # insertion sort (<= 6 points)
        t = pts[i]
        j = i - 1
        while j >= 0 and pts[j] > t:
            pts[j + 1] = pts[j]
            j -= 1
        pts[j + 1] = t
    npc = 0
    for i in range(m - 1):
        t0 = pts[i]
        t1 = pts[i + 1]
        if not (t1 > t0):
            continue
        tm = 0.5 * (t0 + t1)
        cm = math.cos(tm)
        s = cosg + sing * math.sin(tm) / cm  # x / D_sv at the midpoint
        cp = (alpha * s + alpha0) * cm / sing  # (a . (x o - l)) / d, d = h sec xi'
        if cp <= cos_outer:
            continue
        kind = 1.0 if cp >= cos_inner else 2.0
        if npc > 0 and pc[npc - 1, 2] == kind and pc[npc - 1, 1] == t0:
            pc[npc - 1, 1] = t1
        else:
            pc[npc, 0] = t0
            pc[npc, 1] = t1
            pc[npc, 2] = kind
            npc += 1
    return npc


@kernels.register(inline="always")
def _piece_table(tab, sq, i, a, a1, t0, t1):  # pragma: no cover - numba
    """G(A1, v(t1)) - G(A1, v(t0)), v(t) = pi/4 + t/2, at the row (i, a) of u = A1; beyond the table
    (A1 > 64) the leading asymptotic term of F, (e^{-A1 tan v0} - e^{-A1 tan v1}) / A1 with
    tan v = sec t + tan t (g = 0 only; for g != 0 times the phase's maximum, a bound)."""
    if a1 > 64.0:
        e1 = math.exp(-a1 * (1.0 + math.sin(t1)) / math.cos(t1)) if t1 < 1.5707963267948966 else 0.0
        return (math.exp(-a1 * (1.0 + math.sin(t0)) / math.cos(t0)) - e1) / a1
    return (_t_row(tab, sq, i, a, 0.7853981633974483 + 0.5 * t1)
            - _t_row(tab, sq, i, a, 0.7853981633974483 + 0.5 * t0))


@kernels.register(inline="always")
def _ray_geometry(lx, ly, lz, ox, oy, oz, min_sin):  # pragma: no cover - numba
    """(D_sv, cos gamma, sin gamma) of the light l seen along the unit ray o, gamma clamped to
    asin(min_sin) (the light's own ray)."""
    dsv = math.sqrt(lx * lx + ly * ly + lz * lz)
    cosg = (lx * ox + ly * oy + lz * oz) / dsv
    cosg = min(1.0, max(-1.0, cosg))
    sing = math.sqrt(max(0.0, 1.0 - cosg * cosg))
    if sing < min_sin:
        sing = min_sin
        cosg = math.copysign(math.sqrt(1.0 - sing * sing), cosg)
    return dsv, cosg, sing


@kernels.register(inline="always")
def _behind_cancels(beta, dsv, cosg, sing):  # pragma: no cover - numba
    """Whether the light is so far behind the ray's start that the table's closed form cancels:
    -T_sv cos gamma > :data:`BEHIND_TABLE_MAX`, or cos gamma < 0 with sin gamma <
    :data:`BEHIND_SIN_MIN` (nearly straight behind)."""
    return -beta * dsv * cosg > BEHIND_TABLE_MAX or (cosg < 0.0 and sing < BEHIND_SIN_MIN)


@kernels.register(inline="always")
def _table_holds(g, beta, dsv, cosg, sing):  # pragma: no cover - numba
    """Whether a point light's ray may be read from the table: g = 0 or A1 <= 64, and the light not
    behind the ray's start (:func:`_behind_cancels`)."""
    return (g == 0.0 or beta * dsv * sing <= 64.0) and not _behind_cancels(beta, dsv, cosg, sing)


@kernels.register(inline="always")
def _point_airlight(tab, sq, use_table, g, beta, dsv, cosg, sing, dvp, glx, glw, lad, dens,
                    nmin):  # pragma: no cover - numba
    """A point light's airlight per unit intensity and albedo: the table (:func:`_table_airlight`)
    with ``use_table`` where it holds (:func:`_table_holds`) and is well conditioned, else
    quadrature over the whole ray."""
    if dvp <= 0.0 or beta <= 0.0 or -beta * dsv * cosg > BEHIND_ZERO:
        return 0.0
    if use_table and _table_holds(g, beta, dsv, cosg, sing):
        la, ok = _table_airlight_cond(tab, sq, beta, dsv, cosg, sing, dvp)
        if ok:
            return la
    h = dsv * sing
    lo = -math.atan2(cosg, sing)  # gamma - pi/2
    hi = 1.5707963267948966 if dvp == math.inf else math.atan((dvp - dsv * cosg) / h)
    pre = beta * math.exp(-beta * dsv * cosg) / h
    return pre * _quad_piece(beta, dsv, cosg, sing, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, -2.0,
                             -2.0, g, lo, hi, glx, glw, lad, dens, nmin)


@kernels.register()
def _point_airlight_many(tab, sq, use_table, g, beta, dsv, cosg, sing, dvp, glx, glw, lad, dens, nmin,
                         out):  # pragma: no cover - numba
    for k in range(out.size):
        out[k] = _point_airlight(tab, sq, use_table, g, beta, dsv[k], cosg[k], sing[k], dvp[k], glx, glw,
                                 lad, dens, nmin)


@kernels.register(inline="always")
def _ray_airlight(tab, sq, use_table, beta, lx, ly, lz, ox, oy, oz, dvp, ax, ay, az, cos_outer,
                  cos_inner, g, min_sin, glx, glw, lad, dens, nmin, pts, pc):  # pragma: no cover
    """Airlight per unit (on-axis) intensity and albedo along the unit ray o from the origin to
    dvp, light at l, spot axis a (ignored for a full cone), HG asymmetry g: the one per-ray
    evaluation of the exact reference and the fast path. The ray is cut into the cone's pieces
    (:func:`_cone_pieces`; one piece for a point light); with ``use_table`` the weight-1 pieces
    are table lookups (``tab``, ``sq`` of :func:`phase_table` for this g; A1 <= 64 or g = 0),
    the others Gauss-Legendre quadrature (``dens`` nodes per rad, at least nmin: :func:`_gl_pick`)."""
    if dvp <= 0.0 or beta <= 0.0:
        return 0.0
    dsv, cosg, sing = _ray_geometry(lx, ly, lz, ox, oy, oz, min_sin)
    if cos_outer <= -1.0:
        return _point_airlight(tab, sq, use_table, g, beta, dsv, cosg, sing, dvp, glx, glw, lad, dens,
                               nmin)
    if -beta * dsv * cosg > BEHIND_ZERO:
        return 0.0
    a1 = beta * dsv * sing
    tabok = use_table and _table_holds(g, beta, dsv, cosg, sing)
    h = dsv * sing
    lo = -math.atan2(cosg, sing)  # gamma - pi/2
    hi = 1.5707963267948966 if dvp == math.inf else math.atan((dvp - dsv * cosg) / h)
    if not (hi > lo):
        return 0.0
    pre = beta * math.exp(-beta * dsv * cosg) / h
    npc = _cone_pieces(cosg, sing, lx, ly, lz, dsv, ox, oy, oz, ax, ay, az, cos_outer, cos_inner,
                       lo, hi, pts, pc)
    acc_q = 0.0
    acc_t = 0.0
    i, a = _f_urow(tab.shape[0], min(a1, 64.0))
    for p in range(npc):
        t0, t1 = pc[p, 0], pc[p, 1]
        if pc[p, 2] == 1.0 and tabok:
            acc_t += _piece_table(tab, sq, i, a, a1, t0, t1)
        else:
            co = cos_outer if pc[p, 2] == 2.0 else -2.0
            acc_q += _quad_piece(beta, dsv, cosg, sing, lx, ly, lz, ox, oy, oz, ax, ay, az, co,
                                 cos_inner, g, t0, t1, glx, glw, lad, dens, nmin)
    return pre * (acc_q + acc_t * 0.15915494309189535)  # A0 = pre / (2 pi)


@kernels.register()
def _ray_airlight_many(tab, sq, use_table, beta, lights, dirs, dvp, axes, cos_outer, cos_inner, g,
                       min_sin, glx, glw, lad, dens, nmin, out):  # pragma: no cover - numba
    pts = np.empty(8)
    pc = np.empty((8, 3))
    for k in range(out.size):
        out[k] = _ray_airlight(tab, sq, use_table, beta, lights[k, 0], lights[k, 1], lights[k, 2],
                               dirs[k, 0], dirs[k, 1], dirs[k, 2], dvp[k], axes[k, 0], axes[k, 1],
                               axes[k, 2], cos_outer[k], cos_inner[k], g, min_sin, glx, glw, lad,
                               dens, nmin, pts, pc)


@kernels.register()
def _cone_pieces_many(cosg, sing, lx, ly, lz, dsv, ox, oy, oz, ax, ay, az, cos_outer, cos_inner,
                      lo, hi, out):  # pragma: no cover - numba
    pts = np.empty(8)
    return _cone_pieces(cosg, sing, lx, ly, lz, dsv, ox, oy, oz, ax, ay, az, cos_outer, cos_inner,
                        lo, hi, pts, out)


def gl_rules(nmax: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gauss-Legendre rules on [-1, 1] for the per-ray quadrature, packed: (nodes, weights, ladder)
    with the rules of 1 .. 8 nodes, then sizes growing by ~1.25 up to ``nmax`` (the last), one after
    the other (:func:`_gl_pick` finds a rule's offset). Cached."""
    return _gl_rules(int(nmax))


@functools.lru_cache(maxsize=16)
def _gl_rules(nmax: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if nmax < 1:
        raise FogsimInputError(f"nodes={nmax!r}: expected >= 1 Gauss-Legendre nodes")
    lad = list(range(1, min(8, nmax) + 1))
    while lad[-1] < nmax:
        lad.append(min(nmax, int(math.ceil(lad[-1] * 1.25))))
    xs, ws = zip(*(_gauss_legendre(n) for n in lad))
    out = (np.concatenate(xs), np.concatenate(ws), np.asarray(lad, np.int64))
    for a in out:
        a.flags.writeable = False
    return out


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
    return real_scalar(beta, "beta", lo=0, expected="an extinction coefficient >= 0 (1/m)")


def point_light_airlight(beta: float, d_sv: ArrayLike, d_vp: ArrayLike, gamma: ArrayLike,
                         intensity: ArrayLike = 1.0, albedo: float = 1.0, *, g: float = 0.0,
                         exact: bool = False) -> np.ndarray:
    r"""Single-scattered airlight of an isotropic point light: isotropic phase (Sun et al. 2005),
    or the HG phase of asymmetry g by the tabulated :math:`G_g` (module docstring).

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
    g : float
        HG asymmetry parameter (0: isotropic, the closed form with F).
    exact : bool
        Evaluate :math:`F` / :math:`G_g` by adaptive quadrature (:func:`phase_g_exact`) instead of
        the table. Without it, rays where the table's difference is ill-conditioned (a light
        behind the ray: :data:`BEHIND_TABLE_MAX`, :data:`BEHIND_SIN_MIN`; an increment below
        :data:`TABLE_MIN_INCREMENT` of G) are integrated by the ray quadrature.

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
    who = "point_light_airlight"
    albedo = real_scalar(albedo, f"{who}: albedo", lo=0, hi=1)
    tab, sq = phase_table(g)
    parts = (real_array(d_sv, f"{who}: d_sv", lo=0, lo_open=True),
             real_array(d_vp, f"{who}: d_vp", lo=0, allow_inf=True),
             real_array(gamma, f"{who}: gamma", lo=0, hi=math.pi, lo_open=True, hi_open=True),
             real_array(intensity, f"{who}: intensity", lo=0))
    try:
        dsv, dvp, gam, i0 = np.broadcast_arrays(*parts)
    except ValueError as e:  # shapes that do not broadcast
        raise FogsimInputError(f"{who}: d_sv, d_vp, gamma and intensity do not broadcast ({e})") from None
    if not exact:
        kernels.compile()
        out = np.empty(dsv.shape)
        glx, glw, lad = gl_rules(QUAD_NODES)
        _point_airlight_many(tab, sq, True, float(g), b, np.ascontiguousarray(dsv).ravel(),
                             np.ascontiguousarray(np.cos(gam)).ravel(),
                             np.ascontiguousarray(np.sin(gam)).ravel(), np.ascontiguousarray(dvp).ravel(),
                             glx, glw, lad, QUAD_NODES / math.pi, QUAD_NODES_MIN, out.reshape(-1))
        return albedo * i0 * out
    tsv = b * dsv
    a1 = tsv * np.sin(gam)
    with np.errstate(divide="ignore", invalid="ignore"):
        vhi = np.where(np.isinf(dvp), _HALF_PI,
                       0.25 * math.pi + 0.5 * np.arctan((b * dvp - tsv * np.cos(gam)) / a1))
    # A0 [G(A1, v_vp) - G(A1, gamma/2)] as one integral over [gamma/2, v_vp] with A0's
    # e^{-T_sv cos gamma} inside the exponent: no cancellation, no overflow (a light behind)
    la = b * b / (2.0 * math.pi * a1) * _g_piece_exact(a1, gam / 2.0, vhi, g, -tsv * np.cos(gam))
    return albedo * i0 * np.where((dvp == 0) | (b == 0), 0.0, la)


def phase_g(u: ArrayLike, v: ArrayLike, g: float) -> np.ndarray:
    r""":math:`G_g(u, v)` by bilinear lookup in :func:`phase_table` (broadcast arrays; u in
    [0, 64], v in [0, pi/2]); g = 0 is :func:`sun_f`."""
    kernels.compile()
    tab, sq = phase_table(g)
    uu, vv = np.broadcast_arrays(np.asarray(u, np.float64), np.asarray(v, np.float64))
    if (uu < 0).any() or (uu > F_TABLE_U_MAX).any() or (vv < 0).any():
        raise FogsimInputError(f"phase_g: expected 0 <= u <= {F_TABLE_U_MAX} and v >= 0")
    out = np.empty(uu.shape)
    _t_lookup_many(tab, sq, np.ascontiguousarray(uu).ravel(), np.ascontiguousarray(vv).ravel(),
                   out.reshape(-1))
    return out


#: Gauss-Legendre nodes of the per-ray quadrature per pi of xi' (a sky ray's whole range), and
#: the fewest on any piece of a ray (:func:`airlight_quadrature`).
QUAD_NODES = 64
QUAD_NODES_MIN = 8


def _vectors(value, name: str, who: str) -> np.ndarray:
    """A finite float64 array of 3-vectors (..., 3), or a one-line error naming ``name``."""
    from fogsim.physics.medium import as_points

    return as_points(real_array(value, f"{who}: {name}"), f"{who}: {name}")


def _prep_rays(light_m, view_dir, d_vp, spot_axis, cone_half_angle_rad, falloff_rad, who):
    lm = _vectors(light_m, "light_m", who)
    vd = _vectors(view_dir, "view_dir", who)
    dv = real_array(d_vp, f"{who}: d_vp", lo=0, allow_inf=True)
    if (np.linalg.norm(vd, axis=-1) <= 0).any():
        raise FogsimInputError(f"{who}: view_dir: expected non-zero direction vectors")
    shape = np.broadcast_shapes(lm.shape[:-1], vd.shape[:-1], dv.shape)
    lm = np.ascontiguousarray(np.broadcast_to(lm, shape + (3,))).reshape(-1, 3)
    vd = np.broadcast_to(vd, shape + (3,)).reshape(-1, 3)
    vd = np.ascontiguousarray(vd / np.linalg.norm(vd, axis=-1, keepdims=True))
    dv = np.ascontiguousarray(np.broadcast_to(dv, shape)).ravel()
    if (np.linalg.norm(lm, axis=-1) <= 0).any() or (dv < 0).any():
        raise FogsimInputError(f"{who}: expected the light away from the viewer and d_vp >= 0")
    co, ci = cone_cosines(cone_half_angle_rad, falloff_rad)
    if spot_axis is None:
        if co > -1.0:
            raise FogsimInputError(f"{who}: a cone needs spot_axis=")
        ax = np.zeros((dv.size, 3))
    else:
        ax = _vectors(spot_axis, "spot_axis", who)
        n_ax = np.linalg.norm(ax, axis=-1, keepdims=True)
        if (n_ax <= 0).any():
            raise FogsimInputError(f"{who}: spot_axis: expected a non-zero direction vector")
        ax = ax / n_ax
        ax = np.ascontiguousarray(np.broadcast_to(ax, shape + (3,))).reshape(-1, 3)
    return shape, lm, vd, dv, ax, co, ci


def airlight_quadrature(beta: float, light_m: ArrayLike, view_dir: ArrayLike, d_vp: ArrayLike, *,
                        intensity: ArrayLike = 1.0, albedo: float = 1.0, g: float = 0.0,
                        spot_axis: ArrayLike | None = None, cone_half_angle_rad: float = math.pi,
                        falloff_rad: float = 0.0, nodes: int = QUAD_NODES,
                        min_nodes: int = QUAD_NODES_MIN, cone_split: bool = True,
                        table: bool = False, min_gamma_rad: float = 1e-6) -> np.ndarray:
    r"""Single-scattered airlight of a point or spot light, Henyey-Greenstein phase, by
    Gauss-Legendre quadrature in the transformed variable :math:`\xi'` (module docstring).

    A spot's ray is cut at its crossings of the outer and inner cones (:func:`cone_pieces`): the
    pieces outside the cone are skipped, each other piece gets its own rule (the integrand is
    smooth on it).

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
    nodes, min_nodes : int
        Gauss-Legendre nodes per pi of :math:`\xi'` (a sky ray's whole range), at least
        ``min_nodes`` and at most ``nodes`` per piece.
    cone_split : bool
        False: one rule of ``nodes`` nodes over the whole ray with the cone weight at each node
        (the unsplit reference; slow convergence at the cone's edges).
    table : bool
        Evaluate the weight-1 pieces (a point light's whole ray) from :func:`phase_table` instead
        (the fast path of :func:`fogsim.image.night.light_airlight_image`).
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
    g = real_scalar(g, "g", lo=-1, hi=1, lo_open=True, hi_open=True,
                    expected="an HG asymmetry parameter in (-1, 1)")
    albedo = real_scalar(albedo, "airlight_quadrature: albedo", lo=0, hi=1)
    shape, lm, vd, dv, ax, co, ci = _prep_rays(light_m, view_dir, d_vp, spot_axis, cone_half_angle_rad,
                                               falloff_rad, "airlight_quadrature")
    n = int(nodes)
    out = np.empty(dv.size)
    if cone_split:
        tab, sq = phase_table(g) if table else (f_table(), False)
        glx, glw, lad = gl_rules(n)
        _ray_airlight_many(tab, sq, bool(table), b, lm, vd, dv, ax, np.full(dv.size, co),
                           np.full(dv.size, ci), float(g), math.sin(min_gamma_rad), glx, glw, lad, n / math.pi,
                           min(int(min_nodes), n), out)
    else:
        glx, glw = _gauss_legendre(n)
        _quad_unsplit_many(b, lm, vd, dv, ax, co, ci, float(g), math.sin(min_gamma_rad), glx, glw, n, out)
    i0 = real_array(intensity, "airlight_quadrature: intensity", lo=0)
    try:
        i0 = np.broadcast_to(i0, shape)
    except ValueError:
        raise FogsimInputError(f"airlight_quadrature: intensity of shape {i0.shape} does not broadcast "
                               f"to the rays' shape {shape}") from None
    return albedo * i0 * out.reshape(shape)


@kernels.register()
def _quad_unsplit_many(beta, lights, dirs, dvp, axes, cos_outer, cos_inner, g, min_sin, glx, glw, n,
                       out):  # pragma: no cover - numba
    for k in range(out.size):
        lx, ly, lz = lights[k, 0], lights[k, 1], lights[k, 2]
        ox, oy, oz = dirs[k, 0], dirs[k, 1], dirs[k, 2]
        if dvp[k] <= 0.0 or beta <= 0.0:
            out[k] = 0.0
            continue
        dsv, cosg, sing = _ray_geometry(lx, ly, lz, ox, oy, oz, min_sin)
        if -beta * dsv * cosg > BEHIND_ZERO:
            out[k] = 0.0
            continue
        h = dsv * sing
        lo = -math.atan2(cosg, sing)
        hi = 1.5707963267948966 if dvp[k] == math.inf else math.atan((dvp[k] - dsv * cosg) / h)
        out[k] = beta * math.exp(-beta * dsv * cosg) / h * _quad_segment(
            beta, dsv, cosg, sing, lx, ly, lz, ox, oy, oz, axes[k, 0], axes[k, 1], axes[k, 2], cos_outer,
            cos_inner, g, lo, hi, glx, glw, 0, n)


def cone_pieces(light_m: ArrayLike, view_dir: ArrayLike, d_vp: float, spot_axis: ArrayLike,
                cone_half_angle_rad: float, falloff_rad: float = 0.0,
                min_gamma_rad: float = 1e-6) -> np.ndarray:
    r"""The pieces of one ray where a spot light's weight is > 0, in :math:`\xi'`: an array
    (m, 3) of (start, end, kind), kind 1 inside the inner cone (weight 1), 2 in the soft edge;
    empty when the ray misses the cone. The ray runs from :math:`\xi' = \gamma - \pi/2` (the
    camera) to :math:`\xi'_{vp}` (module docstring)."""
    kernels.compile()
    _, lm, vd, dv, ax, co, ci = _prep_rays(light_m, view_dir, d_vp, spot_axis, cone_half_angle_rad,
                                           falloff_rad, "cone_pieces")
    if lm.shape[0] != 1:
        raise FogsimInputError("cone_pieces: one ray at a time")
    if co <= -1.0:
        raise FogsimInputError("cone_pieces: expected a cone < pi")
    l, o, d = lm[0], vd[0], float(dv[0])
    dsv = float(np.linalg.norm(l))
    cosg = min(1.0, max(-1.0, float(l @ o) / dsv))
    sing = max(math.sqrt(max(0.0, 1.0 - cosg * cosg)), math.sin(min_gamma_rad))
    cosg = math.copysign(math.sqrt(1.0 - sing * sing), cosg)
    lo = -math.atan2(cosg, sing)
    hi = _HALF_PI if d == math.inf else math.atan((d - dsv * cosg) / (dsv * sing))
    out = np.zeros((8, 3))
    m = _cone_pieces_many(cosg, sing, *l, dsv, *o, *ax[0], co, ci, lo, hi, out) if hi > lo else 0
    return out[:m].copy()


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


__all__ = ["F_TABLE_SHAPE", "F_TABLE_U_MAX", "G_TABLE_SHAPE", "QUAD_NODES", "QUAD_NODES_MIN",
           "airlight_quadrature", "cone_cosines", "cone_pieces", "f_table", "gl_rules", "phase_g",
           "phase_g_exact", "phase_table", "point_light_airlight", "sun_f", "sun_f_exact"]
