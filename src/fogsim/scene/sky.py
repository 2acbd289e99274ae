"""Daylight and night-sky model in photometric units (pure numpy).

One sky drives both renderers: the ray caster's sky pixels, reflections and ambient term
(:mod:`fogsim.scene.shading`) and the path tracer's ``envmap`` (:func:`sky_envmap`, exported
by :func:`fogsim.render.mitsuba_scene.export_scene`), so their skies are the same function.
Units (docs/rendering.md#light-levels-and-exposure): sky radiance is linear RGB whose Rec.709
luminance ``Y = 0.2126 R + 0.7152 G + 0.0722 B`` is the luminance in cd/m^2; the sun's
illuminance is in lux.

**Sky luminance distribution** -- the CIE standard general sky (CIE S 011/E:2003, ISO
15469:2004): the luminance of a sky element at zenith angle ``Z`` and angle ``chi`` from the sun
(sun at zenith angle ``Zs``), relative to the zenith luminance ``Lz``, is

    L / Lz = f(chi) phi(Z) / (f(Zs) phi(0)),
    phi(Z) = 1 + a exp(b / cos Z)        (gradation; phi(90 deg) = 1),
    f(chi) = 1 + c (exp(d chi) - exp(d pi / 2)) + e cos^2 chi     (scattering indicatrix),

with the standard's 15 parameter sets (:data:`CIE_SKY_TYPES`). Type 12 is the *CIE standard
clear sky, low luminance turbidity* (identical to the CIE 1973 clear sky, ``0.91 + 10 exp(-3 chi)
+ 0.45 cos^2 chi``), type 1 the *CIE standard overcast sky* (close to Moon & Spencer's
``(1 + 2 cos Z) / 3``), type 5 a sky of uniform luminance.

**Absolute levels (day, clear sky)** -- from the IES daylight availability model (IESNA Lighting
Handbook, 9th ed., 2000, ch. 8 "Daylighting"; IES RP-21):

* direct normal sun illuminance ``E_dn = E_xt exp(-c m)``, ``E_xt = 127.5 klx`` (extraterrestrial
  solar illuminance), clear-sky extinction ``c = 0.21``, relative air mass ``m`` of Kasten &
  Young (1989), ``m = 1 / (sin h + 0.50572 (h_deg + 6.07995)^-1.6364)``: ~100 klx at 60 deg;
* diffuse horizontal sky illuminance ``E_kh = A + B sin^C h`` with ``A = 0.8 klx, B = 15.5 klx,
  C = 0.5`` (clear sky): ~15 klx at 60 deg.

The zenith luminance is what makes the CIE distribution integrate to ``E_kh`` on a horizontal
surface (:func:`clear_sky_zenith_luminance`). At a sun elevation of 60 deg this gives ``E_dn =
100 klx``, direct horizontal 86.6 klx, diffuse horizontal 15.2 klx: a direct/diffuse ratio of
5.7 (measured clear skies: 4-8 at high sun, e.g. Darula & Kittler 2002, "CIE general sky
standard defining luminance distributions", eSim 2002; Littlefair 1985, Building and
Environment 20), and ``Lz`` = 4.8 kcd/m^2 (Karayel et al. 1984, Energy and Buildings 6:
``Lz = (1.376 T - 1.81) tan h + 0.38 kcd/m^2`` gives 4.4 kcd/m^2 at Linke turbidity T = 3).

**Night** -- :data:`NIGHT_SKY_LUMINANCE_CD_M2`: an urban, light-polluted night sky of 0.02
cd/m^2 (~16.8 mag/arcsec^2 with ``L = 10.8e4 * 10^(-0.4 m)`` cd/m^2; natural night sky 22 mag/
arcsec^2 = 0.17 mcd/m^2, city centres 15-17 mag/arcsec^2 = 0.02-0.1 cd/m^2: Falchi et al. 2016,
"The new world atlas of artificial night sky brightness", Science Advances 2; Kyba et al. 2015,
Scientific Reports 5), uniform (type 5), tinted by the sodium / LED light it scatters.

>>> import numpy as np
>>> from fogsim.scene.sky import Sky, sun_normal_illuminance_lux, diffuse_horizontal_lux
>>> round(sun_normal_illuminance_lux(np.radians(60.0)) / 1000, 1)  # klx
100.1
>>> round(diffuse_horizontal_lux(np.radians(60.0)) / 1000, 1)
15.2
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Final

import numpy as np

from fogsim.errors import FogsimInputError

RGB = tuple[float, float, float]

#: Rec.709 / sRGB luminance weights of linear RGB (Y = w . rgb, in cd/m^2 for radiance).
LUMINANCE_WEIGHTS: Final[tuple[float, float, float]] = (0.2126, 0.7152, 0.0722)

#: CIE S 011/E:2003 table 1: sky type -> (a, b, c, d, e) (gradation a, b; indicatrix c, d, e).
CIE_SKY_TYPES: Final[dict[int, tuple[float, float, float, float, float]]] = {
    1: (4.0, -0.70, 0.0, -1.0, 0.00),   # CIE standard overcast sky, steep gradation
    2: (4.0, -0.70, 2.0, -1.5, 0.15),
    3: (1.1, -0.80, 0.0, -1.0, 0.00),
    4: (1.1, -0.80, 2.0, -1.5, 0.15),
    5: (0.0, -1.00, 0.0, -1.0, 0.00),   # sky of uniform luminance
    6: (0.0, -1.00, 2.0, -1.5, 0.15),
    7: (0.0, -1.00, 5.0, -2.5, 0.30),
    8: (0.0, -1.00, 10.0, -3.0, 0.45),
    9: (-1.0, -0.55, 2.0, -1.5, 0.15),
    10: (-1.0, -0.55, 5.0, -2.5, 0.30),
    11: (-1.0, -0.55, 10.0, -3.0, 0.45),
    12: (-1.0, -0.32, 10.0, -3.0, 0.45),  # CIE standard clear sky, low luminance turbidity
    13: (-1.0, -0.32, 16.0, -3.0, 0.30),  # CIE standard clear sky, polluted atmosphere
    14: (-1.0, -0.15, 16.0, -3.0, 0.30),
    15: (-1.0, -0.15, 24.0, -2.8, 0.15),
}

#: Extraterrestrial solar illuminance (lux), IES.
SOLAR_ILLUMINANCE_CONSTANT_LUX: Final = 127_500.0
#: IES clear-sky atmospheric extinction coefficient ``c`` of ``E_dn = E_xt exp(-c m)``.
CLEAR_SKY_EXTINCTION: Final = 0.21
#: IES clear-sky diffuse horizontal illuminance ``A + B sin^C h`` (lux, lux, -).
CLEAR_SKY_DIFFUSE_ABC: Final = (800.0, 15_500.0, 0.5)
#: Urban light-polluted night sky luminance (cd/m^2), see the module doc.
NIGHT_SKY_LUMINANCE_CD_M2: Final = 0.02

#: Chromaticity tints (luminance 1) of a clear day sky at the zenith and at the horizon.
DAY_TINT_ZENITH: Final[RGB] = (0.8759, 1.0121, 1.2457)
DAY_TINT_HORIZON: Final[RGB] = (0.9688, 1.0051, 1.0414)
#: Tint (luminance 1) of direct sunlight at mid elevations (~5500 K after the atmosphere).
SUN_TINT: Final[RGB] = (1.0473, 0.9951, 0.9113)
#: Tint (luminance 1) of a night sky lit by sodium / warm-white LED street lighting.
NIGHT_TINT: Final[RGB] = (1.35, 0.95, 0.62)


def luminance(rgb: Any) -> np.ndarray:
    """Rec.709 luminance ``0.2126 R + 0.7152 G + 0.0722 B`` of linear RGB (last axis 3).

    >>> float(luminance((1.0, 1.0, 1.0)))
    1.0
    """
    return np.asarray(rgb, dtype=np.float64) @ np.asarray(LUMINANCE_WEIGHTS)


def _tint(v: Any, name: str) -> RGB:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.isfinite(a).all() or (a < 0).any() or luminance(a) <= 0:
        raise FogsimInputError(f"{name}={v!r}: expected 3 finite numbers >= 0 with luminance > 0")
    return (float(a[0]), float(a[1]), float(a[2]))


@dataclass(frozen=True)
class Sky:
    """A CIE general sky: luminance distribution type, absolute level and colour.

    Parameters
    ----------
    cie_type : int
        CIE S 011 sky type 1-15 (:data:`CIE_SKY_TYPES`); 12 = standard clear sky.
    zenith_luminance_cd_m2 : float or None
        Zenith luminance (cd/m^2); None: from the IES clear-sky diffuse illuminance at the sun's
        elevation (:func:`clear_sky_zenith_luminance`).
    tint_zenith_rgb, tint_horizon_rgb : tuple of 3 float
        Colour at the zenith and at the horizon, blended with ``(1 - max(d_z, 0))^3``; each is
        normalised to luminance 1 where used (they colour the sky, the CIE model sets its
        luminance).
    """

    cie_type: int = 12
    zenith_luminance_cd_m2: float | None = None
    tint_zenith_rgb: RGB = DAY_TINT_ZENITH
    tint_horizon_rgb: RGB = DAY_TINT_HORIZON

    def __post_init__(self) -> None:
        if self.cie_type not in CIE_SKY_TYPES or isinstance(self.cie_type, bool):
            raise FogsimInputError(f"cie_type={self.cie_type!r}: expected a CIE sky type 1 to 15")
        z = self.zenith_luminance_cd_m2
        if z is not None:
            if not (isinstance(z, (int, float)) and math.isfinite(z) and z >= 0):
                raise FogsimInputError(f"zenith_luminance_cd_m2={z!r}: expected None or a "
                                       "luminance >= 0 cd/m^2")
            object.__setattr__(self, "zenith_luminance_cd_m2", float(z))
        object.__setattr__(self, "tint_zenith_rgb", _tint(self.tint_zenith_rgb, "tint_zenith_rgb"))
        object.__setattr__(self, "tint_horizon_rgb", _tint(self.tint_horizon_rgb, "tint_horizon_rgb"))

    def zenith_luminance(self, sun_direction: Any) -> float:
        """Zenith luminance (cd/m^2) of this sky with the sun in ``sun_direction``."""
        if self.zenith_luminance_cd_m2 is not None:
            return self.zenith_luminance_cd_m2
        return clear_sky_zenith_luminance(sun_direction, self.cie_type)

    def radiance(self, directions: Any, sun_direction: Any) -> np.ndarray:
        """Linear-RGB sky radiance (..., 3) (luminance in cd/m^2) along unit ``directions``
        (world frame, z up); below the horizon the horizon value of that azimuth."""
        d = np.asarray(directions, dtype=np.float64)
        rel = relative_luminance(d, sun_direction, self.cie_type)
        w = (1.0 - np.clip(d[..., 2], 0.0, 1.0)) ** 3
        zen, hor = np.asarray(self.tint_zenith_rgb), np.asarray(self.tint_horizon_rgb)
        zen, hor = zen / luminance(zen), hor / luminance(hor)
        tint = zen + (hor - zen) * w[..., None]
        return (self.zenith_luminance(sun_direction) * rel)[..., None] * tint


#: The default night sky: uniform, urban light-polluted.
NIGHT_SKY: Final = Sky(cie_type=5, zenith_luminance_cd_m2=NIGHT_SKY_LUMINANCE_CD_M2,
                       tint_zenith_rgb=NIGHT_TINT, tint_horizon_rgb=NIGHT_TINT)


def gradation(zenith_angle: Any, a: float, b: float) -> np.ndarray:
    """CIE gradation ``phi(Z) = 1 + a exp(b / cos Z)``; 1 at and below the horizon (b < 0)."""
    c = np.cos(np.asarray(zenith_angle, dtype=np.float64))
    with np.errstate(divide="ignore", over="ignore"):
        return np.where(c > 1e-9, 1.0 + a * np.exp(b / np.maximum(c, 1e-9)), 1.0)


def indicatrix(chi: Any, c: float, d: float, e: float) -> np.ndarray:
    """CIE scattering indicatrix ``f(chi) = 1 + c (exp(d chi) - exp(d pi/2)) + e cos^2 chi``."""
    x = np.asarray(chi, dtype=np.float64)
    return 1.0 + c * (np.exp(d * x) - math.exp(d * math.pi / 2)) + e * np.cos(x) ** 2


def _unit(v: Any, name: str = "sun_direction") -> np.ndarray:
    s = np.asarray(v, dtype=np.float64).reshape(-1)
    n = float(np.linalg.norm(s)) if s.shape == (3,) else 0.0
    if not (n > 0 and math.isfinite(n)):
        raise FogsimInputError(f"{name}={v!r}: expected a non-zero 3-vector")
    return s / n


def relative_luminance(directions: Any, sun_direction: Any, cie_type: int = 12) -> np.ndarray:
    """``L / Lz`` of the CIE general sky ``cie_type`` along unit ``directions`` (..., 3), z up.

    >>> round(float(relative_luminance((1.0, 0.0, 0.0), (0.0, 0.0, 1.0), 12)), 4)  # horizon, sun at zenith
    0.3214
    """
    if cie_type not in CIE_SKY_TYPES:
        raise FogsimInputError(f"cie_type={cie_type!r}: expected a CIE sky type 1 to 15")
    a, b, c, dd, e = CIE_SKY_TYPES[cie_type]
    s = _unit(sun_direction)
    d = np.asarray(directions, dtype=np.float64)
    zs = math.acos(min(max(s[2], -1.0), 1.0))
    zs_eff = min(zs, math.pi / 2)  # the sun below the horizon: as at the horizon
    z = np.arccos(np.clip(d[..., 2], -1.0, 1.0))
    chi = np.arccos(np.clip(d @ s, -1.0, 1.0))
    num = indicatrix(chi, c, dd, e) * gradation(z, a, b)
    den = float(indicatrix(zs_eff, c, dd, e)) * float(gradation(0.0, a, b))
    return num / den


def air_mass(elevation_rad: float) -> float:
    """Relative optical air mass of Kasten & Young (1989, Applied Optics 28, 4735)."""
    h = max(float(elevation_rad), 0.0)
    return 1.0 / (math.sin(h) + 0.50572 * (math.degrees(h) + 6.07995) ** -1.6364)


def sun_normal_illuminance_lux(elevation_rad: float, extinction: float = CLEAR_SKY_EXTINCTION) -> float:
    """Direct normal sun illuminance (lux) under a clear sky, IES: ``127.5 klx exp(-c m)``;
    0 for a sun below the horizon."""
    if elevation_rad <= 0:
        return 0.0
    return SOLAR_ILLUMINANCE_CONSTANT_LUX * math.exp(-extinction * air_mass(elevation_rad))


def diffuse_horizontal_lux(elevation_rad: float) -> float:
    """Diffuse horizontal sky illuminance (lux) under a clear sky, IES ``A + B sin^C h``."""
    a, b, c = CLEAR_SKY_DIFFUSE_ABC
    return a + b * max(math.sin(elevation_rad), 0.0) ** c


def _hemisphere_grid(n_theta: int = 180, n_phi: int = 360) -> tuple[np.ndarray, np.ndarray]:
    """Midpoint directions (n, 3) of the upper hemisphere and their solid angles (n,)."""
    th = (np.arange(n_theta) + 0.5) / n_theta * (math.pi / 2)
    ph = (np.arange(n_phi) + 0.5) / n_phi * 2 * math.pi
    t, p = np.meshgrid(th, ph, indexing="ij")
    d = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1).reshape(-1, 3)
    dw = (np.sin(t) * (math.pi / 2 / n_theta) * (2 * math.pi / n_phi)).reshape(-1)
    return d, dw


def horizontal_illuminance_factor(sun_direction: Any, cie_type: int = 12) -> float:
    """``E_h / Lz``: the horizontal illuminance of the sky per unit zenith luminance (sr),
    ``integral of L/Lz cos Z dw`` over the sky hemisphere (7 pi / 9 = 2.44 for the classic
    overcast sky)."""
    d, dw = _hemisphere_grid()
    return float(np.sum(relative_luminance(d, sun_direction, cie_type) * d[:, 2] * dw))


def clear_sky_zenith_luminance(sun_direction: Any, cie_type: int = 12) -> float:
    """Zenith luminance (cd/m^2) that gives the CIE sky ``cie_type`` the IES clear-sky diffuse
    horizontal illuminance (:func:`diffuse_horizontal_lux`) at the sun's elevation."""
    s = _unit(sun_direction)
    e = diffuse_horizontal_lux(math.asin(min(max(s[2], -1.0), 1.0)))
    return e / horizontal_illuminance_factor(s, cie_type)


def clear_sky_sun_lux(sun_direction: Any, tint: Any = SUN_TINT) -> RGB:
    """Sun illuminance (linear RGB, luminance = normal illuminance in lux) of a clear sky for
    the sun in ``sun_direction``: :func:`sun_normal_illuminance_lux` times the ``tint``."""
    s = _unit(sun_direction)
    e = sun_normal_illuminance_lux(math.asin(min(max(s[2], -1.0), 1.0)))
    t = np.asarray(_tint(tint, "tint"))
    t = t / luminance(t) * e
    return (float(t[0]), float(t[1]), float(t[2]))


def sky_envmap(sky: Sky, sun_direction: Any, rows: int = 128, scale: float = 1.0) -> np.ndarray:
    """Lat-long sky map (rows, 2 rows, 3) float32 in Mitsuba 3's ``envmap`` layout for the
    ``to_world = rotate(x, 90 deg)`` that :func:`fogsim.render.mitsuba_scene.export_scene` uses:
    pixel (row i, column j) looks along the world direction ``(sin t sin 2 pi u, sin t cos 2 pi u,
    cos t)``, ``t = pi (i + 1/2) / rows``, ``u = (j + 1/2) / (2 rows)`` (row 0 = zenith)."""
    return np.ascontiguousarray(sky.radiance(envmap_directions(rows), sun_direction) * scale,
                                dtype=np.float32)


def envmap_directions(rows: int = 128) -> np.ndarray:
    """World directions (rows, 2 rows, 3) of the pixel centres of :func:`sky_envmap`."""
    t = (np.arange(rows) + 0.5) / rows * math.pi
    u = (np.arange(2 * rows) + 0.5) / (2 * rows)
    tt, uu = np.meshgrid(t, u, indexing="ij")
    return np.stack([np.sin(tt) * np.sin(2 * math.pi * uu), np.sin(tt) * np.cos(2 * math.pi * uu),
                     np.cos(tt)], -1)


def irradiance_table(sky: Sky, sun_direction: Any, ground_radiance_rgb: Any, n_theta: int = 32,
                     n_phi: int = 64, rows: int = 96) -> np.ndarray:
    """Irradiance (n_theta, n_phi, 3) on surfaces of normal ``(sin t cos p, sin t sin p, cos t)``,
    ``t = pi i / (n_theta - 1)``, ``p = 2 pi j / n_phi``, from the sky (upper hemisphere) and a
    uniform ground of radiance ``ground_radiance_rgb`` (lower hemisphere): ``integral of
    L(w) max(n . w, 0) dw`` (unoccluded; the ray caster's ambient term)."""
    dirs = envmap_directions(rows).reshape(-1, 3)
    t = (np.arange(rows) + 0.5) / rows * math.pi
    dw = np.repeat(np.sin(t) * (math.pi / rows) * (2 * math.pi / (2 * rows)), 2 * rows)
    rad = sky.radiance(dirs, sun_direction)
    rad[dirs[:, 2] < 0] = np.asarray(ground_radiance_rgb, np.float64)
    th = np.arange(n_theta) / (n_theta - 1) * math.pi
    ph = np.arange(n_phi) / n_phi * 2 * math.pi
    tt, pp = np.meshgrid(th, ph, indexing="ij")
    nrm = np.stack([np.sin(tt) * np.cos(pp), np.sin(tt) * np.sin(pp), np.cos(tt)], -1).reshape(-1, 3)
    cos = np.maximum(nrm @ dirs.T, 0.0) * dw[None, :]
    return (cos @ rad).reshape(n_theta, n_phi, 3)


def lookup_irradiance(table: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Bilinear lookup (N, 3) of :func:`irradiance_table` at unit ``normals`` (N, 3)."""
    n_theta, n_phi = table.shape[:2]
    n = np.asarray(normals, dtype=np.float64)
    ft = np.arccos(np.clip(n[:, 2], -1.0, 1.0)) / math.pi * (n_theta - 1)
    fp = (np.arctan2(n[:, 1], n[:, 0]) % (2 * math.pi)) / (2 * math.pi) * n_phi
    i0 = np.clip(np.floor(ft).astype(np.int64), 0, n_theta - 2)
    wt = (ft - i0)[:, None]
    j0 = np.floor(fp).astype(np.int64) % n_phi
    j1 = (j0 + 1) % n_phi
    wp = (fp - np.floor(fp))[:, None]
    a = table[i0, j0] * (1 - wp) + table[i0, j1] * wp
    b = table[i0 + 1, j0] * (1 - wp) + table[i0 + 1, j1] * wp
    return a * (1 - wt) + b * wt


__all__ = [
    "CIE_SKY_TYPES", "LUMINANCE_WEIGHTS", "NIGHT_SKY", "NIGHT_SKY_LUMINANCE_CD_M2", "SUN_TINT", "Sky",
    "air_mass", "clear_sky_sun_lux", "clear_sky_zenith_luminance", "diffuse_horizontal_lux",
    "envmap_directions", "gradation", "horizontal_illuminance_factor", "indicatrix",
    "irradiance_table", "lookup_irradiance", "luminance", "relative_luminance", "sky_envmap",
    "sun_normal_illuminance_lux",
]
