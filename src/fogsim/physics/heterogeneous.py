r"""Inhomogeneous fog: an exponential height profile (ground / radiation fog).

Extinction decays with height above the ground,

.. math:: \sigma_t(z) = \sigma_0 \exp(-(z - z_g)/H),

with ground-level extinction :math:`\sigma_0` and scale height :math:`H`. Along a ray
:math:`z(s) = h_0 + s\,u` (``u`` = the unit direction's upward component) the optical depth has a
closed form:

.. math::
    \tau(d) = \int_0^d \sigma_t(z(s))\,ds = \sigma_t(h_0)\,\frac{1 - e^{-d u / H}}{u / H}
    \quad (\to \sigma_t(h_0)\, d \text{ as } u \to 0)

An upward ray to the sky (:math:`d \to \infty`, :math:`u > 0`) sees a *finite* optical depth
:math:`\sigma_t(h_0) H / u`: the sky shines through a shallow ground fog, which a homogeneous model
cannot show. The atmospheric scattering model :math:`I = tR + (1-t)L` with
:math:`t = e^{-\tau}` stays exact for any extinction profile as long as the in-scattered radiance
and albedo are the same everywhere (physics spec section 2).

References
----------
.. [1] E. J. McCartney, *Optics of the Atmosphere*, Wiley 1976 (exponential aerosol profiles).
.. [2] FoHIS (Zhang et al.) and Foggy Synscapes use height-layered fog for the same reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from fogsim.errors import FogsimInputError
from fogsim.physics.visibility import CONTRAST_MOR, mor_to_extinction


@dataclass(frozen=True)
class ExponentialHeightFog:
    """Fog whose extinction decays exponentially with height.

    Parameters
    ----------
    sigma_t_ground_per_m : float
        Extinction at ground level (``z = ground_height_m``), 1/m.
    scale_height_m : float
        Height over which the extinction falls by a factor e (> 0); tens of metres for
        radiation fog.
    ground_height_m : float
        Height of the ground in the world frame (0).
    angstrom_exponent : float
        Wavelength exponent q of the extinction, as :class:`fogsim.physics.fog.Fog` (0: grey).
    contrast : float
        Contrast threshold the ground visibility was stated at (0.05: MOR).
    """

    sigma_t_ground_per_m: float
    scale_height_m: float
    ground_height_m: float = 0.0
    angstrom_exponent: float = 0.0
    contrast: float = CONTRAST_MOR

    def __post_init__(self) -> None:
        if not (math.isfinite(self.sigma_t_ground_per_m) and self.sigma_t_ground_per_m >= 0):
            raise FogsimInputError(f"sigma_t_ground_per_m={self.sigma_t_ground_per_m!r}: expected >= 0")
        if not (math.isfinite(self.scale_height_m) and self.scale_height_m > 0):
            raise FogsimInputError(f"scale_height_m={self.scale_height_m!r}: expected a height > 0 m")

    @classmethod
    def from_mor(cls, ground_mor_m: float, scale_height_m: float, contrast: float = CONTRAST_MOR,
                 ground_height_m: float = 0.0) -> "ExponentialHeightFog":
        """Height fog whose horizontal visibility at ground level is ``ground_mor_m``."""
        return cls(float(mor_to_extinction(ground_mor_m, contrast)), scale_height_m, ground_height_m,
                   contrast=contrast)

    @classmethod
    def from_fog(cls, ground_fog, scale_height_m: float,
                 ground_height_m: float = 0.0) -> "ExponentialHeightFog":
        """Height fog whose ground level is ``ground_fog`` (a :class:`~fogsim.physics.fog.Fog`):
        its extinction, wavelength exponent and stated contrast are kept."""
        return cls(ground_fog.sigma_t_per_m, scale_height_m, ground_height_m,
                   angstrom_exponent=ground_fog.angstrom_exponent, contrast=ground_fog.contrast)

    def ground_fog(self):
        """The homogeneous :class:`~fogsim.physics.fog.Fog` of the ground level."""
        from fogsim.physics.fog import Fog

        return Fog(sigma_t_per_m=self.sigma_t_ground_per_m, angstrom_exponent=self.angstrom_exponent,
                   contrast=self.contrast)

    def transmittance_rgb(self, origin_height_m: float, up_component: ArrayLike,
                          distance_m: ArrayLike) -> np.ndarray:
        r"""Transmittance per channel, :math:`t_c = e^{-	au\,(\lambda_c/\lambda_0)^{-q}}` (the
        profile's shape does not depend on the wavelength, so the optical depth scales with the
        extinction at each channel's wavelength); ``(..., 3)``, or ``(...)`` for grey fog."""
        tau = self.optical_depth(origin_height_m, up_component, distance_m)
        if self.angstrom_exponent == 0.0:
            return np.exp(-tau)
        ratio = self.ground_fog().sigma_t_rgb() / max(self.sigma_t_ground_per_m, 1e-300)
        return np.exp(-tau[..., None] * ratio)

    def sigma_t_at(self, height_m: ArrayLike) -> np.ndarray:
        """Extinction (1/m) at a height (m)."""
        z = np.asarray(height_m, dtype=np.float64)
        return self.sigma_t_ground_per_m * np.exp(-(z - self.ground_height_m) / self.scale_height_m)

    def optical_depth(self, origin_height_m: float, up_component: ArrayLike,
                      distance_m: ArrayLike) -> np.ndarray:
        """Optical depth from a point at ``origin_height_m`` along unit rays with upward component
        ``up_component`` (in [-1, 1]) over ``distance_m`` (``inf`` allowed)."""
        u = np.asarray(up_component, dtype=np.float64)
        d = np.asarray(distance_m, dtype=np.float64)
        if np.isnan(d).any() or (d < 0).any():
            raise FogsimInputError("distance_m: expected distances >= 0 m (inf for sky), no NaN")
        if (np.abs(u) > 1 + 1e-9).any():
            raise FogsimInputError("up_component: expected the z-component of unit directions, in [-1, 1]")
        s0 = float(self.sigma_t_at(origin_height_m))
        if s0 == 0.0:
            return np.zeros(np.broadcast(u, d).shape)
        k = u / self.scale_height_m  # 1/m
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            x = d * k
            # (1 - exp(-x)) / k written with expm1 for accuracy near u = 0
            tau = np.where(np.abs(x) < 1e-8, s0 * d * (1.0 - 0.5 * x), s0 * (-np.expm1(-x)) / k)
            tau = np.where(np.isinf(d) & (k > 0), s0 / np.where(k > 0, k, 1.0), tau)
            tau = np.where(np.isinf(d) & (k <= 0), np.inf, tau)
        return tau

    def transmittance(self, origin_height_m: float, up_component: ArrayLike,
                      distance_m: ArrayLike) -> np.ndarray:
        """:math:`t = e^{-\\tau}` along the rays, in [0, 1]."""
        return np.exp(-self.optical_depth(origin_height_m, up_component, distance_m))
