r"""The one fog description shared by every sensor (camera, LiDAR, path tracer).

A :class:`Fog` holds the primary physical quantities of a homogeneous fog; everything else
(MOR, LiDAR backscatter, per-wavelength extinction) is derived on access, so nothing goes stale.

Wavelength dependence follows an Angstrom law, :math:`\sigma_t(\lambda) = \sigma_t(\lambda_0)
(\lambda/\lambda_0)^{-q}`. Fog droplets (radius ~ 5-10 um) are much larger than visible and
905 nm wavelengths, so ``q = 0`` (grey fog, the default); haze has ``q ~ 0.3-1.3``
(``docs/physics.md#wavelength-dependence-angstrom-law``).

LiDAR backscatter follows Rasshofer et al. (2011) as used by Hahner et al. (2021) for advection fog:
:math:`\beta_{back} = k / \mathrm{MOR}` with :math:`k = 0.046` (range 0.023 .. 0.092) in 1/(m sr).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from fogsim.errors import FogsimInputError
from fogsim.physics.checks import real_array, real_scalar
from fogsim.physics.medium import angstrom_ratio, as_points, as_rays, check_rng, check_wavelengths
from fogsim.physics.visibility import CONTRAST_MOR, check_contrast, extinction_to_mor, mor_to_extinction

#: Reference wavelength of visibility (photopic peak), nm.
REFERENCE_WAVELENGTH_NM = 550.0
#: sRGB primaries' dominant wavelengths used for per-channel extinction, nm (R, G, B).
RGB_WAVELENGTHS_NM = (615.0, 550.0, 465.0)
#: Rasshofer et al. (2011) backscatter constant for advection fog: beta_back = k / MOR.
BACKSCATTER_K_ADVECTION = 0.046
#: Accepted range of :attr:`Fog.backscatter_k` (Rasshofer's plausible range is 0.023 .. 0.092).
BACKSCATTER_K_MAX = 1.0
#: The optical fields of a :class:`Fog` besides its density (``sigma_t_per_m`` and the
#: ``contrast`` it was stated at): what a derived fog keeps, and what samplers pass on.
OPTICS_FIELDS = ("albedo", "hg_g", "angstrom_exponent", "backscatter_k", "reference_wavelength_nm")
#: Accepted range of :attr:`Fog.angstrom_exponent` (the CLI's ``--angstrom`` range). Real
#: extinction lies in about [-1, 4] (fog ~0, haze 0.3-1.3, Rayleigh 4); the range is wider for
#: experiments, yet keeps (lambda/550 nm)^-q finite and meaningful for 400-1600 nm.
ANGSTROM_EXPONENT_RANGE = (-4.0, 8.0)


def lidar_backscatter_per_m_sr(sigma_t_per_m, k: float = BACKSCATTER_K_ADVECTION):
    r"""LiDAR backscatter coefficient of fog, :math:`\beta_{back} = k / \mathrm{MOR} = k / (\ln 20 /
    \sigma_t)` in 1/(m sr) (Rasshofer et al. 2011, as used by Hahner et al. 2021; ``k = 0.046`` for
    advection fog). The one place this formula lives; 0 for clear air. A float gives a float, an
    array an array. ``sigma_t_per_m`` must be finite and >= 0, ``k`` in (0, 1]."""
    k = real_scalar(k, "k", lo=0.0, hi=BACKSCATTER_K_MAX, lo_open=True,
                    expected=f"a backscatter constant in (0, {BACKSCATTER_K_MAX:g}] (0.046 for advection fog)")
    if np.ndim(sigma_t_per_m) == 0:
        s = real_scalar(sigma_t_per_m, "sigma_t_per_m", lo=0.0,
                        expected="a finite extinction >= 0 in 1/m")
        return 0.0 if s == 0 else k / (math.log(20.0) / s)
    s = real_array(sigma_t_per_m, "sigma_t_per_m", lo=0.0, expected="finite extinctions >= 0 in 1/m")
    with np.errstate(divide="ignore"):
        return np.where(s == 0, 0.0, k / (math.log(20.0) / np.where(s == 0, 1.0, s)))


@dataclass(frozen=True)
class Fog:
    """A homogeneous fog (or haze) medium.

    Parameters
    ----------
    sigma_t_per_m : float
        Extinction coefficient at ``reference_wavelength_nm`` in 1/m (``beta`` in image papers,
        ``alpha`` in LiDAR papers). ``0`` means clear air.
    albedo : float
        Single-scattering albedo sigma_s / sigma_t in [0, 1] (1 for water droplets in the visible).
    hg_g : float
        Henyey-Greenstein asymmetry parameter in (-1, 1) (0.87 advection fog, 0.85 small droplets).
    angstrom_exponent : float
        q of sigma_t(lambda) ~ lambda^-q, in [-4, 8] (:data:`ANGSTROM_EXPONENT_RANGE`); 0 for fog
        (grey), ~0.3-1.3 for haze, 4 for Rayleigh scattering.
    backscatter_k : float
        LiDAR backscatter constant k in beta_back = k / MOR (Rasshofer 2011), in (0, 1]; 0.046
        default (plausible range 0.023 .. 0.092).
    reference_wavelength_nm : float
        Wavelength at which ``sigma_t_per_m`` and the MOR (:attr:`mor_m`, :meth:`from_mor`) are
        defined (finite, > 0 nm; 550 nm, the default, makes the MOR the visual one; with another
        one and ``angstrom_exponent`` != 0 the visual MOR is ``ln(20) / sigma_t_at(550)``,
        docs/physics.md#wavelength-dependence-angstrom-law).
    contrast : float
        The contrast threshold the user's visibility was stated at, in (0, 1) (0.05: MOR, the
        default; 0.02: Koschmieder visual range; values within 1e-7 of these, such as
        ``np.float32(0.05)``, are stored as them exactly). It does not change the physics
        (``sigma_t_per_m`` does); it lets names and records say the visibility the way the user
        did (:attr:`stated_visibility_m`).

    Every numeric field is stored as a Python float; ``bool``, ``None``, strings and NaN are
    refused with a :class:`~fogsim.errors.FogsimInputError` naming the field.

    Examples
    --------
    >>> fog = Fog.from_mor(150.0)
    >>> round(fog.sigma_t_per_m, 5)
    0.01997
    >>> round(fog.mor_m, 6)
    150.0
    """

    sigma_t_per_m: float
    albedo: float = 1.0
    hg_g: float = 0.87
    angstrom_exponent: float = 0.0
    backscatter_k: float = BACKSCATTER_K_ADVECTION
    reference_wavelength_nm: float = field(default=REFERENCE_WAVELENGTH_NM)
    contrast: float = CONTRAST_MOR
    #: How the user stated the density: ``("visibility", value_m)`` (MOR / visual range at
    #: :attr:`contrast`) or ``None`` (as an extinction coefficient). Not part of equality.
    stated_as: tuple | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        q_lo, q_hi = ANGSTROM_EXPONENT_RANGE
        checked = {
            "sigma_t_per_m": real_scalar(self.sigma_t_per_m, "sigma_t_per_m", lo=0.0,
                                         expected="a finite extinction >= 0 in 1/m"),
            "albedo": real_scalar(self.albedo, "albedo", lo=0.0, hi=1.0),
            "hg_g": real_scalar(self.hg_g, "hg_g", lo=-1.0, hi=1.0, lo_open=True, hi_open=True),
            "angstrom_exponent": real_scalar(
                self.angstrom_exponent, "angstrom_exponent", lo=q_lo, hi=q_hi,
                expected=f"a finite exponent in [{q_lo:g}, {q_hi:g}] (0 for fog, ~0.3-1.3 for haze)"),
            "backscatter_k": real_scalar(
                self.backscatter_k, "backscatter_k", lo=0.0, hi=BACKSCATTER_K_MAX, lo_open=True,
                expected=f"a backscatter constant in (0, {BACKSCATTER_K_MAX:g}] (0.046 for advection fog)"),
            "reference_wavelength_nm": real_scalar(self.reference_wavelength_nm,
                                                   "reference_wavelength_nm", lo=0.0, lo_open=True,
                                                   expected="a finite wavelength > 0 nm"),
            "contrast": check_contrast(self.contrast),
        }
        for name, value in checked.items():
            object.__setattr__(self, name, value)

    # -- constructors -------------------------------------------------------------------------
    @classmethod
    def from_mor(cls, mor_m: float, contrast: float = CONTRAST_MOR, **kwargs: float) -> Fog:
        """Fog whose visibility at ``contrast`` (0.05: MOR, 0.02: visual range) is ``mor_m``.

        The contrast is remembered: ``Fog.from_mor(150, contrast=0.02).stated_visibility_m`` is
        150 m, while :attr:`mor_m` is the 5 % MOR of the same fog (114.9 m).
        """
        mor = real_scalar(mor_m, "mor_m", lo=0.0, lo_open=True,
                          expected="a finite visibility > 0 in metres (no fog: Fog.clear())")  # never True
        c = check_contrast(contrast)
        sigma = float(mor_to_extinction(mor, c))
        return cls(sigma_t_per_m=sigma, contrast=c, stated_as=("visibility", mor), **kwargs)

    @classmethod
    def from_beta(cls, beta_per_m: float, **kwargs: float) -> Fog:
        """Fog with extinction ``beta_per_m`` (the image papers' beta), which must be > 0."""
        beta = real_scalar(beta_per_m, "beta", lo=0.0, lo_open=True,
                           expected="an extinction coefficient > 0 in 1/m (Foggy Cityscapes uses "
                                    "0.005, 0.01, 0.02; no fog: Fog.clear())")
        return cls(sigma_t_per_m=beta, **kwargs)

    @classmethod
    def clear(cls) -> Fog:
        """No fog (sigma_t = 0): every fog operation is the identity."""
        return cls(sigma_t_per_m=0.0)

    def with_(self, **changes: float) -> Fog:
        """A copy with some fields changed (a new density forgets how the old one was stated).

        ``mor_m=`` gives the new density as a visibility instead, as :meth:`from_mor` does (at
        ``contrast=`` if given, else the 5 % MOR), keeping the other fields. Any other name is a
        one-line :class:`~fogsim.errors.FogsimInputError` listing the fields.

        >>> Fog.from_mor(80.0, albedo=0.9).with_(mor_m=30.0).stated()
        {'type': 'Fog', 'mor_m': 30.0, 'albedo': 0.9}
        """
        names = ("sigma_t_per_m", "contrast") + OPTICS_FIELDS
        unknown = sorted(set(changes) - set(names) - {"mor_m", "stated_as"})
        if unknown:
            raise FogsimInputError(f"Fog.with_: unknown field(s) {', '.join(unknown)}; expected "
                                   f"{', '.join(names)} or mor_m (a visibility, as Fog.from_mor)")
        if "mor_m" in changes:
            if "sigma_t_per_m" in changes:
                raise FogsimInputError("Fog.with_: give the density once, mor_m= or sigma_t_per_m=")
            mor = changes.pop("mor_m")
            contrast = changes.pop("contrast", CONTRAST_MOR)
            changes.pop("stated_as", None)
            optics = {name: changes.pop(name, getattr(self, name)) for name in OPTICS_FIELDS}
            return type(self).from_mor(mor, contrast=contrast, **optics)
        if "sigma_t_per_m" in changes or "contrast" in changes:
            changes.setdefault("stated_as", None)
        return replace(self, **changes)

    @classmethod
    def from_dict(cls, d: dict) -> Fog:
        """Inverse of :meth:`stated` (without its ``type`` key): exactly one of ``mor_m``,
        ``visibility_m`` (with ``contrast``), ``beta_per_m`` or ``sigma_t_per_m``, plus optional
        ``albedo``, ``hg_g``, ``angstrom_exponent``, ``backscatter_k``, ``reference_wavelength_nm``."""
        if not isinstance(d, dict):
            raise FogsimInputError(f"fog: expected a dict, got {d!r}")
        d = {k: v for k, v in d.items() if k != "type"}
        density = [k for k in ("mor_m", "visibility_m", "beta_per_m", "sigma_t_per_m") if k in d]
        if len(density) != 1:
            raise FogsimInputError(f"fog {d!r}: expected exactly one of mor_m, visibility_m, "
                                   "beta_per_m, sigma_t_per_m")
        extra = {k: v for k, v in d.items() if k not in density + ["contrast"]}
        allowed = set(OPTICS_FIELDS)
        if set(extra) - allowed:
            raise FogsimInputError(f"fog: unknown keys {sorted(set(extra) - allowed)}; expected "
                                   f"{', '.join(sorted(allowed))}")
        # every value is checked under its key's name (the fields by __post_init__)
        key = density[0]
        if key in ("mor_m", "visibility_m"):
            vis = real_scalar(d[key], key, lo=0.0, lo_open=True, expected="a visibility > 0 in metres")
            return cls.from_mor(vis, contrast=d.get("contrast", CONTRAST_MOR), **extra)
        if "contrast" in d:
            extra["contrast"] = d["contrast"]
        value = real_scalar(d[key], key, lo=0.0, expected="a finite extinction >= 0 in 1/m")
        if value == 0.0:
            return cls(sigma_t_per_m=0.0, **extra)
        return cls.from_beta(value, **extra)

    def stated(self) -> dict:
        """How this fog was stated, as a JSON-friendly dict that :func:`~fogsim.physics.medium.
        medium_from_dict` turns back into an equal :class:`Fog` (non-default fields only)."""
        out: dict[str, Any] = {"type": "Fog"}
        if self.stated_as is not None:
            out["mor_m" if self.contrast == CONTRAST_MOR else "visibility_m"] = self.stated_as[1]
        else:
            out["beta_per_m"] = self.sigma_t_per_m
        if self.contrast != CONTRAST_MOR:
            out["contrast"] = self.contrast
        for name, default in (("albedo", 1.0), ("hg_g", 0.87), ("angstrom_exponent", 0.0),
                              ("backscatter_k", BACKSCATTER_K_ADVECTION),
                              ("reference_wavelength_nm", REFERENCE_WAVELENGTH_NM)):
            if getattr(self, name) != default:
                out[name] = getattr(self, name)
        return out

    # -- derived quantities --------------------------------------------------------------------
    @property
    def beta_per_m(self) -> float:
        """Alias of :attr:`sigma_t_per_m` under the image literature's name."""
        return self.sigma_t_per_m

    @property
    def mor_m(self) -> float:
        """Meteorological optical range (5 % contrast) in metres; inf for clear air."""
        return math.inf if self.sigma_t_per_m == 0 else float(extinction_to_mor(self.sigma_t_per_m))

    def visibility_m(self, contrast: float = CONTRAST_MOR) -> float:
        """Visibility at a stated contrast threshold (0.05 MOR, 0.02 visual range)."""
        return math.inf if self.sigma_t_per_m == 0 else float(
            extinction_to_mor(self.sigma_t_per_m, contrast))

    @property
    def stated_visibility_m(self) -> float:
        """The visibility at the contrast this fog was stated with (:attr:`contrast`): the very
        number the user gave when stated as a visibility (no round trip through ln)."""
        if self.stated_as is not None:
            return self.stated_as[1]
        return self.visibility_m(self.contrast)

    @property
    def sigma_s_per_m(self) -> float:
        """Scattering coefficient albedo * sigma_t in 1/m."""
        return self.albedo * self.sigma_t_per_m

    @property
    def beta_back_per_m_sr(self) -> float:
        r"""LiDAR backscatter coefficient :math:`\beta_{back} = k/\mathrm{MOR}` at the reference
        wavelength (:func:`lidar_backscatter_per_m_sr`)."""
        return lidar_backscatter_per_m_sr(self.sigma_t_per_m, self.backscatter_k)

    def beta_back_at(self, wavelength_nm: float) -> float:
        """LiDAR backscatter at a sensor's wavelength: ``k / MOR`` with the extinction there."""
        return lidar_backscatter_per_m_sr(
            real_scalar(self.sigma_t_at(wavelength_nm), "wavelength_nm"), self.backscatter_k)

    def sigma_t_at(self, wavelength_nm: float | np.ndarray) -> float | np.ndarray:
        r"""Extinction at a wavelength (finite, > 0 nm; a scalar or an array):
        :math:`\sigma_t (\lambda/\lambda_0)^{-q}`."""
        lam = check_wavelengths(wavelength_nm)
        with np.errstate(over="ignore"):
            out = self.sigma_t_per_m * (lam / self.reference_wavelength_nm) ** (-self.angstrom_exponent)
        if not np.all(np.isfinite(out)):
            raise FogsimInputError(f"wavelength_nm: the extinction overflows at "
                                   f"{float(np.min(lam)):g} nm; expected a wavelength nearer "
                                   f"{self.reference_wavelength_nm:g} nm")
        return float(out) if out.ndim == 0 else out

    def sigma_t_rgb(self) -> np.ndarray:
        """Per-channel extinction (R, G, B) at :data:`RGB_WAVELENGTHS_NM`, shape (3,)."""
        return np.asarray(self.sigma_t_at(np.asarray(RGB_WAVELENGTHS_NM)), dtype=np.float64)

    # -- the FogMedium protocol (fogsim.physics.medium) ----------------------------------------
    @property
    def is_homogeneous(self) -> bool:
        """True: the same extinction everywhere."""
        return True

    def extinction_per_m(self, points_m: ArrayLike, wavelength_nm: float | None = None) -> np.ndarray:
        r""":math:`\sigma_t(\lambda)` at every point (..., 3) -> (...)."""
        p = as_points(points_m)
        return np.full(p.shape[:-1], self.sigma_t_per_m * angstrom_ratio(self, wavelength_nm))

    def backscatter_per_m_sr(self, points_m: ArrayLike, wavelength_nm: float | None = None) -> np.ndarray:
        r""":math:`\beta_{back} = k\,\sigma_t(\lambda)/\ln 20` at every point (..., 3) -> (...)."""
        p = as_points(points_m)
        s = self.sigma_t_per_m * angstrom_ratio(self, wavelength_nm)
        return np.full(p.shape[:-1], lidar_backscatter_per_m_sr(s, self.backscatter_k))

    def optical_depth_along(self, origins_m: ArrayLike, directions: ArrayLike, distances_m: ArrayLike,
                            wavelength_nm: float | None = None) -> np.ndarray:
        r"""Beer-Lambert optical depth :math:`\tau = \sigma_t d` of each ray (``inf`` distance in
        clear air gives 0, in fog ``inf``)."""
        _, _, d = as_rays(origins_m, directions, distances_m)
        s = self.sigma_t_per_m * angstrom_ratio(self, wavelength_nm)
        if s == 0.0:
            return np.zeros(d.shape)
        return s * d

    def sample_distance_m(self, origins_m: ArrayLike, directions: ArrayLike, rng: np.random.Generator,
                          wavelength_nm: float | None = None) -> np.ndarray:
        r"""Free-flight distances :math:`s = -\ln(1 - \xi)/\sigma_t`, :math:`\xi \sim U[0, 1)`
        (``inf`` in clear air)."""
        o, _, _ = as_rays(origins_m, directions)
        xi = check_rng(rng).random(o.shape[:-1])
        s = self.sigma_t_per_m * angstrom_ratio(self, wavelength_nm)
        if s == 0.0:
            return np.full(o.shape[:-1], np.inf)
        return -np.log1p(-xi) / s

    def mitsuba_medium(self, mi: Any, bounds_min_m: tuple = (), bounds_max_m: tuple = ()) -> dict:
        r"""Mitsuba 3 ``homogeneous`` medium with the ``hg`` phase; the bounds are the caller's
        fog volume (unused: constant inside).

        Grey fog: ``sigma_t`` = :attr:`sigma_t_per_m`, ``scale`` 1. A fog with an Angstrom
        exponent exports its per-channel extinction as a colour relative to its largest channel
        times that channel: ``sigma_t = \sigma_c / \max_c \sigma_c`` (in [0, 1]) and ``scale =
        \max_c \sigma_c``, as :meth:`fogsim.physics.field.FogField.to_mitsuba` exports a grid
        relative to a reference extinction: Mitsuba reads an RGB ``sigma_t`` as a reflectance
        spectrum, which must lie in [0, 1] (a raw ``(0.8, 1.0, 1.4)`` /m failed every frame)."""
        sig: Any = self.sigma_t_per_m
        scale = 1.0
        if not self.is_grey:
            rgb = np.asarray(self.sigma_t_rgb(), np.float64)
            scale = float(np.max(rgb))
            sig = {"type": "rgb", "value": [float(v) for v in (rgb / scale if scale > 0 else rgb)]}
        return {"type": "homogeneous", "sigma_t": sig, "albedo": float(self.albedo), "scale": scale,
                "phase": {"type": "hg", "g": float(self.hg_g)}}

    @property
    def is_grey(self) -> bool:
        """True when extinction does not depend on wavelength (q = 0)."""
        return self.angstrom_exponent == 0.0

    def __str__(self) -> str:
        vis = "" if self.contrast == CONTRAST_MOR else \
            f", visibility={self.stated_visibility_m:.4g} m at {100 * self.contrast:g} %"
        return (f"Fog(sigma_t={self.sigma_t_per_m:.6g}/m, MOR={self.mor_m:.4g} m{vis}, "
                f"albedo={self.albedo:g}, g={self.hg_g:g}, q={self.angstrom_exponent:g})")
