r"""Inhomogeneous fog: an exponential height profile (ground / radiation fog).

Extinction decays with height above the ground,

.. math:: \sigma_t(z) = \sigma_0 \exp(-\max(z - z_g, 0)/H),

with ground-level extinction :math:`\sigma_0` and scale height :math:`H`: below the ground
height :math:`z_g` the extinction stays :math:`\sigma_0` (as :meth:`ExponentialHeightFog.density_grid`
and the voxelised :func:`~fogsim.physics.field.ground_fog` have it). Along a ray
:math:`z(s) = h_0 + s\,u` (``u`` = the unit direction's upward component) above the ground the
optical depth has a closed form:

.. math::
    \tau(d) = \int_0^d \sigma_t(z(s))\,ds = \sigma_t(h_0)\,\frac{1 - e^{-d u / H}}{u / H}
    \quad (\to \sigma_t(h_0)\, d \text{ as } u \to 0)

A ray crossing the ground height is split there: its part below adds :math:`\sigma_0` times that
part's length. A fog layer may have a top (``top_m``): a ray's path is clipped to
:math:`z \le z_{top}` and the formulas apply to the clipped segment. The medium is a
:class:`~fogsim.physics.fog.Fog` (its ground level: extinction, albedo, phase, wavelength
exponent, the contrast its visibility was stated at) times this height profile, and satisfies
:class:`~fogsim.physics.medium.FogMedium`.

An upward ray to the sky (:math:`d \to \infty`, :math:`u > 0`) sees a *finite* optical depth
:math:`\sigma_t(h_0) H / u`: the sky shines through a shallow ground fog, which a homogeneous model
cannot show. The atmospheric scattering model :math:`I = tR + (1-t)L` with
:math:`t = e^{-\tau}` stays exact for any extinction profile as long as the in-scattered radiance
and albedo are the same everywhere (``docs/physics.md#atmospheric-scattering-model-koschmieder``).

References
----------
.. [1] E. J. McCartney, *Optics of the Atmosphere*, Wiley 1976 (exponential aerosol profiles).
.. [2] FoHIS (Zhang et al.) and Foggy Synscapes use height-layered fog for the same reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from fogsim.errors import FogsimInputError
from fogsim.physics.checks import real_array, real_scalar
from fogsim.physics.fog import Fog, lidar_backscatter_per_m_sr
from fogsim.physics.medium import angstrom_ratio, as_points, as_rays, check_rng
from fogsim.physics.visibility import CONTRAST_MOR


@dataclass(frozen=True)
class ExponentialHeightFog:
    r"""Fog whose extinction decays exponentially with height: a ground-level :class:`Fog` times
    :math:`\exp(-(z - z_g)/H)` up to an optional layer top.

    Parameters
    ----------
    ground : Fog or float
        The fog at ground level (extinction, albedo, HG g, wavelength exponent, stated contrast);
        a float is its extinction in 1/m.
    scale_height_m : float
        Height over which the extinction falls by a factor e (> 0); tens of metres for
        radiation fog.
    ground_height_m : float
        Height of the ground in the world frame (0).
    top_m : float
        Height of the layer's top in the world frame (``inf``: no top); clear air above.

    Examples
    --------
    >>> hf = ExponentialHeightFog(Fog.from_mor(50.0), scale_height_m=10.0)
    >>> round(float(hf.transmittance(1.5, 1.0, np.inf)), 4)  # straight up: the sky shines through
    0.5971
    >>> hf.stated()["ground"]
    {'mor_m': 50.0}
    """

    ground: Fog | float
    scale_height_m: float
    ground_height_m: float = 0.0
    top_m: float = math.inf

    def __post_init__(self) -> None:
        g = self.ground
        if not isinstance(g, Fog):
            if isinstance(g, (bool, np.bool_)) or not isinstance(g, (int, float, np.floating, np.integer)):
                raise FogsimInputError(f"ground={g!r}: expected a fogsim.Fog (or an extinction in 1/m)")
            sigma = real_scalar(g, "sigma_t_ground_per_m", lo=0.0, expected="a finite extinction >= 0 in 1/m")
            object.__setattr__(self, "ground", Fog(sigma_t_per_m=sigma))
        hs = real_scalar(self.scale_height_m, "scale_height_m", lo=0.0, lo_open=True,
                         expected="a finite height > 0 m")
        zg = real_scalar(self.ground_height_m, "ground_height_m", expected="a finite height in metres")
        top = real_scalar(self.top_m, "top_m", lo=zg, lo_open=True, allow_inf=True,
                          expected=f"a layer top above the ground ({zg:g} m), or inf for none")
        for name, value in (("scale_height_m", hs), ("ground_height_m", zg), ("top_m", top)):
            object.__setattr__(self, name, value)

    @classmethod
    def from_mor(cls, ground_mor_m: float, scale_height_m: float, contrast: float = CONTRAST_MOR,
                 ground_height_m: float = 0.0, top_m: float = math.inf) -> ExponentialHeightFog:
        """Height fog whose horizontal visibility at ground level is ``ground_mor_m``."""
        return cls(Fog.from_mor(ground_mor_m, contrast), scale_height_m, ground_height_m, top_m)

    @classmethod
    def from_fog(cls, ground_fog: Fog, scale_height_m: float, ground_height_m: float = 0.0,
                 top_m: float = math.inf) -> ExponentialHeightFog:
        """Height fog whose ground level is ``ground_fog`` (kept whole)."""
        return cls(ground_fog, scale_height_m, ground_height_m, top_m)

    def ground_fog(self) -> Fog:
        """The homogeneous :class:`~fogsim.physics.fog.Fog` of the ground level."""
        return self.ground  # type: ignore[return-value]

    # -- the ground fog's properties ------------------------------------------------------------
    @property
    def sigma_t_ground_per_m(self) -> float:
        return self.ground.sigma_t_per_m  # type: ignore[union-attr]

    @property
    def albedo(self) -> float:
        return self.ground.albedo  # type: ignore[union-attr]

    @property
    def hg_g(self) -> float:
        return self.ground.hg_g  # type: ignore[union-attr]

    @property
    def angstrom_exponent(self) -> float:
        return self.ground.angstrom_exponent  # type: ignore[union-attr]

    @property
    def contrast(self) -> float:
        return self.ground.contrast  # type: ignore[union-attr]

    @property
    def reference_wavelength_nm(self) -> float:
        return self.ground.reference_wavelength_nm  # type: ignore[union-attr]

    @property
    def is_homogeneous(self) -> bool:
        return False

    # -- profile ------------------------------------------------------------------------------
    def sigma_t_at(self, height_m: ArrayLike) -> np.ndarray:
        """Extinction (1/m) at a height (m) at the reference wavelength: the ground's value below
        the ground (:attr:`ground_height_m`), 0 above the top. NaN heights are refused."""
        z = real_array(height_m, "height_m", allow_inf=True, expected="heights in metres")
        above = np.maximum(z - self.ground_height_m, 0.0)
        s = self.sigma_t_ground_per_m * np.exp(-above / self.scale_height_m)
        return np.where(z <= self.top_m, s, 0.0) if math.isfinite(self.top_m) else s

    def optical_depth(self, origin_height_m: ArrayLike, up_component: ArrayLike,
                      distance_m: ArrayLike) -> np.ndarray:
        """Optical depth (reference wavelength) from points at ``origin_height_m`` (finite) along
        unit rays with upward component ``up_component`` (in [-1, 1]) over ``distance_m`` (``inf``
        allowed): the closed form of the module docstring on the segment below the top, split at
        the ground height (below it the extinction is the ground's, so that part adds
        :math:`\\sigma_0` times its length)."""
        h0 = real_array(origin_height_m, "origin_height_m", expected="finite heights in metres")
        u = real_array(up_component, "up_component", lo=-1 - 1e-9, hi=1 + 1e-9,
                       expected="the z-components of unit directions, in [-1, 1]")
        d = real_array(distance_m, "distance_m", lo=0.0, allow_inf=True,
                       expected="distances >= 0 in metres (inf for sky)")
        try:
            shape = np.broadcast_shapes(h0.shape, u.shape, d.shape)
        except ValueError:
            raise FogsimInputError(f"origin_height_m, up_component and distance_m: shapes {h0.shape}, "
                                   f"{u.shape} and {d.shape} do not broadcast") from None
        if self.sigma_t_ground_per_m == 0.0:
            return np.zeros(shape)
        s0, s1 = self._segment(h0, u, d)
        zg, sig_g = self.ground_height_m, self.sigma_t_ground_per_m
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            # the ground crossing s_g splits [s0, s1] into the part above the ground, [p0, p1],
            # and the part below it, [b0, b1] (u = 0: all below when h0 < z_g, else all above)
            s_g = np.where(u != 0, (zg - h0) / np.where(u != 0, u, 1.0), np.where(h0 < zg, np.inf, -np.inf))
            up = u >= 0
            p0 = np.where(up, np.maximum(s0, s_g), s0)
            p1 = np.where(up, s1, np.minimum(s1, s_g))
            below = np.where(up, np.minimum(s1, s_g), s1) - np.where(up, s0, np.maximum(s0, s_g))
            tau_below = np.where(below > 0, sig_g * below, 0.0)
            k = u / self.scale_height_m  # 1/m
            length = p1 - p0
            x = length * k               # the drop of (h - h_g) / H over the segment
            # in scale heights above the ground at the segment's start (0 where it starts at the
            # ground crossing), and its lowest point: tau = sigma_g e^{-a_low} (1 - e^{-|x|}) / |k|,
            # which neither overflows (a ray coming down from many scale heights) nor loses the
            # segment to 0 * inf
            a0 = np.maximum((h0 + p0 * u - zg) / self.scale_height_m, 0.0)
            a_low = np.where(k < 0, a0 + np.where(np.isfinite(x), x, 0.0), a0)
            sig_low = sig_g * np.exp(-a_low)
            ax = np.abs(x)
            tau = np.where(ax < 1e-8, sig_low * length * (1.0 - 0.5 * ax),
                           sig_low * (-np.expm1(-ax)) / np.where(k != 0, np.abs(k), 1.0))
            tau = np.where(np.isinf(length) & (k > 0), sig_low / np.where(k > 0, k, 1.0), tau)
            tau = np.where(np.isinf(length) & (k <= 0), np.inf, tau)
            tau = np.where(length > 0, tau, 0.0) + tau_below
        return np.broadcast_to(tau, shape).astype(np.float64)

    def _segment(self, h0: np.ndarray, u: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The part [s0, s1] of each ray [0, d] below the layer top (s1 <= s0: none)."""
        shape = np.broadcast_shapes(h0.shape, u.shape, d.shape)
        h0, u, d = (np.broadcast_to(a, shape) for a in (h0, u, d))
        if not math.isfinite(self.top_m):
            return np.zeros(shape), d.astype(np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            s_top = np.where(u != 0, (self.top_m - h0) / np.where(u != 0, u, 1.0), np.inf)
        below = h0 <= self.top_m
        # from below the top: [0, min(d, s_top)] going up, [0, d] otherwise;
        # from above: [s_top, d] going down, nothing otherwise
        s0 = np.where(below, 0.0, np.where(u < 0, np.minimum(s_top, d), d))
        s1 = np.where(below, np.where(u > 0, np.minimum(d, s_top), d), d)
        return s0, s1

    def transmittance(self, origin_height_m: float, up_component: ArrayLike,
                      distance_m: ArrayLike) -> np.ndarray:
        """:math:`t = e^{-\\tau}` along the rays, in [0, 1]."""
        return np.exp(-self.optical_depth(origin_height_m, up_component, distance_m))

    def transmittance_rgb(self, origin_height_m: float, up_component: ArrayLike,
                          distance_m: ArrayLike) -> np.ndarray:
        r"""Transmittance per channel, :math:`t_c = e^{-\tau\,(\lambda_c/\lambda_0)^{-q}}` (the
        profile's shape does not depend on the wavelength, so the optical depth scales with the
        extinction at each channel's wavelength); ``(..., 3)``, or ``(...)`` for grey fog."""
        tau = self.optical_depth(origin_height_m, up_component, distance_m)
        if self.angstrom_exponent == 0.0:
            return np.exp(-tau)
        ratio = self.ground.sigma_t_rgb() / max(self.sigma_t_ground_per_m, 1e-300)  # type: ignore[union-attr]
        return np.exp(-tau[..., None] * ratio)

    # -- the FogMedium protocol ---------------------------------------------------------------
    def extinction_per_m(self, points_m: ArrayLike, wavelength_nm: float | None = None) -> np.ndarray:
        """Extinction at world points (..., 3) -> (...), 1/m."""
        p = as_points(points_m)
        return self.sigma_t_at(p[..., 2]) * angstrom_ratio(self, wavelength_nm)

    def backscatter_per_m_sr(self, points_m: ArrayLike, wavelength_nm: float | None = None) -> np.ndarray:
        """LiDAR backscatter ``k sigma_t(x) / ln 20`` from the local extinction (..., 3) -> (...)."""
        s = self.extinction_per_m(points_m, wavelength_nm)
        k = self.ground.backscatter_k  # type: ignore[union-attr]
        return np.asarray(lidar_backscatter_per_m_sr(s, k), dtype=np.float64)

    def optical_depth_along(self, origins_m: ArrayLike, directions: ArrayLike, distances_m: ArrayLike,
                            wavelength_nm: float | None = None) -> np.ndarray:
        """Closed-form optical depth of each ray (see :meth:`optical_depth`)."""
        o, u, d = as_rays(origins_m, directions, distances_m)
        return self.optical_depth(o[..., 2], np.clip(u[..., 2], -1.0, 1.0), d) * \
            angstrom_ratio(self, wavelength_nm)

    def sample_distance_m(self, origins_m: ArrayLike, directions: ArrayLike, rng: np.random.Generator,
                          wavelength_nm: float | None = None) -> np.ndarray:
        r"""Free-flight distance by inverting the closed-form optical depth: with a target
        :math:`\tau^* = -\ln(1-\xi)` and :math:`k = u_z/H`, :math:`s = s_0 - \ln(1 - \tau^* k /
        \sigma(s_0))/k` on the ray's segment below the top, and :math:`\tau^*/\sigma_0` further on
        the part below the ground (constant extinction); ``inf`` when the ray leaves the fog
        (upwards, or through the top) before reaching :math:`\tau^*`."""
        o, u, _ = as_rays(origins_m, directions)
        xi = check_rng(rng).random(o.shape[:-1])
        target = -np.log1p(-xi)
        h0, uz = o[..., 2], np.clip(u[..., 2], -1.0, 1.0)
        ratio = angstrom_ratio(self, wavelength_nm)
        if self.sigma_t_ground_per_m * ratio == 0.0:
            return np.full(o.shape[:-1], np.inf)
        s0, s1 = self._segment(h0, uz, np.full(o.shape[:-1], np.inf))
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            # a = (h - h_g) / H along the ray, a(s) = a0 + k s; tau(s) = sigma_g (e^{-a0} - e^{-a(s)}) / k.
            # Solved for tau = target in log space: upwards e^{-a} = e^{-a0} (1 - arg) with
            # arg = target k e^{a0} / sigma_g (>= 1: the ray escapes); downwards
            # -a = logaddexp(-a0, ln(target |k| / sigma_g)), which stays finite from any height.
            # Below the ground (a < 0) the extinction is sigma_g: a ray starting there first
            # crosses s_g - s0 = -a0 / k at that extinction (upwards), a ray coming down reaches
            # the ground with tau_g = sigma_g (1 - e^{-a0}) / |k| and goes on at sigma_g
            a0 = (h0 + s0 * uz - self.ground_height_m) / self.scale_height_m
            under = a0 < 0
            a0 = np.maximum(a0, 0.0)
            sig_g = ratio * self.sigma_t_ground_per_m
            sig0 = sig_g * np.exp(-a0)
            k = uz / self.scale_height_m
            flat = np.abs(k) < 1e-12
            # a ray starting below the ground, going up: the part below, then from the ground up
            a_start = (h0 + s0 * uz - self.ground_height_m) / self.scale_height_m
            cross = np.where(under & (k > 0) & ~flat, -a_start / np.where(k > 0, k, 1.0), 0.0)
            rest = target - sig_g * cross
            s_start = s0 + cross
            arg = rest * k / sig0
            up = s_start - np.log1p(-np.where(arg < 1, arg, 0.0)) / np.where(flat, 1.0, k)
            up = np.where(arg >= 1, np.inf, up)
            up = np.where(under & (rest <= 0), s0 + target / sig_g, up)
            a_hit = -np.logaddexp(-a0, np.log(target * np.abs(k) / sig_g))
            down = s0 + (a_hit - a0) / np.where(flat, -1.0, k)
            # past the ground: the rest at the ground's extinction
            tau_g = sig_g * (-np.expm1(-a0)) / np.where(flat, 1.0, np.abs(k))
            down = np.where(a_hit < 0, s0 - a0 / np.where(flat, -1.0, k) + (target - tau_g) / sig_g, down)
            s = np.where(flat, s0 + target / sig0, np.where(k > 0, up, down))
            s = np.where((s1 > s0) & (s <= s1), s, np.inf)
        return s

    def stated(self) -> dict:
        """``{"type": "ExponentialHeightFog", "ground": <Fog.stated()>, "scale_height_m": ...}``."""
        out: dict[str, Any] = {"type": "ExponentialHeightFog",
                               "ground": {k: v for k, v in self.ground.stated().items() if k != "type"},  # type: ignore[union-attr]
                               "scale_height_m": self.scale_height_m}
        if self.ground_height_m != 0.0:
            out["ground_height_m"] = self.ground_height_m
        if math.isfinite(self.top_m):
            out["top_m"] = self.top_m
        return out

    def density_grid(self, bounds_min_m: tuple, bounds_max_m: tuple, nz: int = 64) -> np.ndarray:
        """Relative density (nz, 2, 2) float32 at the voxel centres of a box (constant along x, y):
        the profile over the ground-level extinction, with the ground's value below the ground."""
        z0, z1 = float(bounds_min_m[2]), float(bounds_max_m[2])
        zc = z0 + (np.arange(nz) + 0.5) * (z1 - z0) / nz
        prof = np.exp(-np.maximum(zc - self.ground_height_m, 0.0) / self.scale_height_m)
        if math.isfinite(self.top_m):
            prof = np.where(zc <= self.top_m, prof, 0.0)
        return np.broadcast_to(prof.astype(np.float32)[:, None, None], (nz, 2, 2)).copy()

    def mitsuba_medium(self, mi: Any, bounds_min_m: tuple, bounds_max_m: tuple, nz: int = 64) -> dict:
        """Mitsuba ``heterogeneous`` medium: the profile on a ``gridvolume`` over the fog volume,
        ``scale`` = ground-level extinction; the voxel field's export
        (:meth:`fogsim.physics.field.FogField.to_mitsuba`: three channels for an Angstrom
        exponent), one implementation."""
        from fogsim.physics.field import FogField

        lo = tuple(float(v) for v in bounds_min_m)
        hi = tuple(float(v) for v in bounds_max_m)
        return FogField(self.ground_fog(), self.density_grid(lo, hi, nz), lo, hi,
                        kind="height").to_mitsuba(mi)
