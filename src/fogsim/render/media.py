"""Fog media for the path tracer: homogeneous, height-exponential ground fog, 3-D noise banks.

A medium is plain data (numpy arrays and floats). :meth:`to_mitsuba` turns it into the dict of a
Mitsuba 3 ``homogeneous`` or ``heterogeneous`` medium, with the ``hg`` phase function. The voxel
media are :class:`fogsim.physics.field.FogField` (``GridFog`` is that class): the path tracer,
the image plan and the LiDAR plan integrate the very same grid (``docs/heterogeneous.md``), and
any field (``fbm_banks``, ``worley_patches``, ``valley_fog``, an advected one) renders here.

Physics (``docs/physics.md#beer-lambert-transmittance``, ``#wavelength-dependence-angstrom-law``,
``#henyey-greenstein-phase-function``):

* extinction ``sigma_t`` in 1/m from the MOR (5 % contrast): ``sigma_t = ln 20 / MOR``
  (:meth:`fogsim.physics.fog.Fog.from_mor`); fog is grey (Angstrom law), so one value serves R, G, B
  unless the :class:`~fogsim.physics.fog.Fog` carries an Angstrom exponent;
* single-scattering albedo ``albedo = sigma_s / sigma_t`` (1 for water droplets in the visible);
* Henyey-Greenstein asymmetry ``g`` (0.87 for advection fog; ``g > 0`` forward scattering, the
  same sign as Mitsuba's ``hg`` plugin -- checked by a unit test).

The medium fills a box, the *fog volume* (``bounds_min_m`` .. ``bounds_max_m``, world metres),
which the exporter turns into the interface shape with the medium inside; the camera may be inside
it or above it (a shallow ground fog). Outside it the air is clear: a fog layer has a top
(``top_m``) and, far away, sides.

Mitsuba holds the extinction in float32; the path tracer takes media whose largest extinction is
at most :data:`MAX_RENDER_SIGMA_T_PER_M` (:func:`check_render_extinction`).
"""

from __future__ import annotations

import math

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from fogsim.errors import FogsimInputError
from fogsim.physics.field import FogField, fbm_banks
from fogsim.physics.fog import Fog
from fogsim.scene.model import _int, _real, _vec2

if TYPE_CHECKING:
    from fogsim.physics.heterogeneous import ExponentialHeightFog

#: Kinds of fog medium (``--fog`` on the command line).
FOG_KINDS: tuple[str, ...] = ("homogeneous", "height", "banks")

#: Default half-size of the fog volume around the camera (m): at MOR 600 m a horizontal ray
#: leaving it keeps exp(-ln20 * 3000 / 600) = 3e-7 of the background, so nothing leaks.
DEFAULT_EXTENT_M = 3000.0
#: Default fog-layer top above the ground (m); advection and radiation fog are 50-300 m deep.
DEFAULT_TOP_M = 200.0
#: Most voxels along z of a height fog's grid (a step of H / 8 is kept up to this).
HEIGHT_GRID_MAX_NZ = 4096
#: Default e-folding height (m) of the path tracer's height fog (``fogsim render --fog height``).
DEFAULT_SCALE_HEIGHT_M = 40.0
#: Largest extinction (1/m) the path tracer renders: MOR ln 20 / 1e3 = 3 mm, far denser than any
#: fog (MOR >= a few metres). Mitsuba stores sigma_t in float32: beyond ~3e38 /m it is inf and the
#: image NaN (a voxel fog's tracking never ends), and long before that a free path is below the
#: float32 spacing of the scene's coordinates.
MAX_RENDER_SIGMA_T_PER_M = 1.0e3


def _check_fog(fog: Any) -> Fog:
    if not isinstance(fog, Fog):
        raise FogsimInputError(f"fog: expected a fogsim.physics.Fog, got {type(fog).__name__}")
    return fog


def _positive(name: str, v: float) -> float:
    """A finite real number > 0 (Python or numpy scalar; bool refused) as a float."""
    return _real(v, name, "a finite value > 0", lambda x: x > 0)


def check_medium(medium: Any) -> Any:
    """``medium`` if it is a fog volume the path tracer takes (:class:`HomogeneousFog`,
    :data:`GridFog`) or None (clear air); anything else is refused with a hint (a bare
    :class:`Fog` has no volume: wrap it, ``HomogeneousFog(fog, center_xy_m=camera xy)``)."""
    if medium is None or isinstance(medium, (HomogeneousFog, FogField)):
        return medium
    from fogsim.physics.heterogeneous import ExponentialHeightFog

    got = type(medium).__name__
    if isinstance(medium, Fog):
        hint = ("a Fog has no fog volume: pass HomogeneousFog(fog, center_xy_m=(camera x, y)) or "
                "make_fog_medium('homogeneous', fog)")
    elif isinstance(medium, ExponentialHeightFog):
        hint = "pass height_exponential_fog(fog) (fogsim.render.media)"
    elif isinstance(medium, str):
        kind = repr(medium) if medium in FOG_KINDS else f"kind (one of {', '.join(FOG_KINDS)})"
        hint = (f"a name is not a medium: pass make_fog_medium({kind}, Fog.from_mor(...)) or "
                "HomogeneousFog(Fog.from_mor(...))")
    else:
        hint = "see fogsim.render.media"
    raise FogsimInputError(f"medium: expected None, a fogsim.render.HomogeneousFog or a GridFog "
                           f"(fogsim.physics.FogField), got {got}; {hint}")


def _reference_fog(medium: Any) -> Fog:
    if isinstance(medium, Fog):
        return medium
    if hasattr(medium, "ground_fog"):  # ExponentialHeightFog: densest at the ground
        return medium.ground_fog()
    return medium.fog


def peak_sigma_t_per_m(medium: Any) -> float:
    """Largest extinction (1/m) of a medium over space and the R, G, B channels: the fog's (a
    :class:`Fog`, a :class:`HomogeneousFog`), the ground level's (an
    :class:`~fogsim.physics.heterogeneous.ExponentialHeightFog`), or the reference extinction
    times the grid's largest relative density (a :data:`GridFog`)."""
    peak = float(np.max(_reference_fog(medium).sigma_t_rgb()))
    if isinstance(medium, FogField):
        peak *= float(np.max(medium.density)) if medium.density.size else 0.0
    return peak


def check_render_extinction(medium: Any) -> None:
    """Raise unless the medium's largest extinction (:func:`peak_sigma_t_per_m`) is at most
    :data:`MAX_RENDER_SIGMA_T_PER_M` and its reference extinction (a grid's ``scale`` in Mitsuba)
    is finite in float32. Takes the media of :func:`peak_sigma_t_per_m`."""
    peak = peak_sigma_t_per_m(medium)
    ref = float(np.max(_reference_fog(medium).sigma_t_rgb()))
    worst = peak if ref <= float(np.finfo(np.float32).max) else ref
    if not worst <= MAX_RENDER_SIGMA_T_PER_M:
        lim = MAX_RENDER_SIGMA_T_PER_M
        raise FogsimInputError(
            f"medium: extinction sigma_t={worst:.6g} /m (beta; MOR {math.log(20.0) / worst:.3g} m): "
            f"expected at most {lim:g} /m (MOR {1e3 * math.log(20.0) / lim:.2g} mm) in the path "
            "tracer, which stores it in float32")


#: Share of a white furnace's light still travelling after :func:`roulette_free_depth` events.
ROULETTE_LIGHT_LEFT = 1.0e-3


def escape_optical_depth(medium: Any) -> float:
    """Optical depth (largest RGB channel) of the easiest way out of ``medium``'s fog volume: for
    each axis the largest optical depth of a line through the box along it, the smallest of the
    three axes. ``sigma_t`` times the box's smallest size for homogeneous fog; a voxel field sums
    its density along each axis (``sum(density) * step * sigma_t``)."""
    lo = np.asarray(medium.bounds_min_m, np.float64)
    hi = np.asarray(medium.bounds_max_m, np.float64)
    ref = float(np.max(_reference_fog(medium).sigma_t_rgb()))
    if isinstance(medium, FogField):
        d = np.asarray(medium.density, np.float64)  # (nz, ny, nx)
        if d.size == 0:
            return 0.0
        out = []
        for axis, world in ((0, 2), (1, 1), (2, 0)):
            step = (hi[world] - lo[world]) / d.shape[axis]
            out.append(float(np.max(d.sum(axis=axis))) * step * ref)
        return min(out)
    return ref * float(np.min(hi - lo))


def roulette_free_depth(medium: Any) -> float:
    """Scattering events after which less than :data:`ROULETTE_LIGHT_LEFT` (0.1 %) of the light of
    a white furnace in ``medium``'s fog volume is still inside it: how late Russian roulette
    (Mitsuba's, with its 0.95 survival cap) may start without darkening the image in practice.

    Diffusion estimate: a path entering a layer of optical thickness ``tau``
    (:func:`escape_optical_depth`; reflecting white ground on one side, escape on the other) is
    ``tau_tr = tau (1 - g)`` transport mean free paths from the way out; the share still inside
    after ``n`` events decays as ``(4 / pi) exp(-n / n1)`` with ``n1 = 12 tau_tr^2 / (pi^2 (1 - g))
    = 1.216 tau^2 (1 - g)`` events (slowest diffusion mode, ``D = 1/3`` per transport step), times
    ``albedo^n`` for absorption. So ``n = ln(4 / (pi 0.001)) / (1 / n1 - ln albedo)``, about
    ``8.7 tau^2 (1 - g)`` for albedo 1. Conservative for a street: dark ground and absorbing
    fog end paths sooner. Checked: the furnace in the default 200 m layer at MOR 10 m
    (``tau`` 60, 4100 events) renders 0.75 with roulette from 1024 and 1.005 +- 0.011 from 4096.
    """
    fog = _reference_fog(medium)
    tau = escape_optical_depth(medium)
    g = min(max(float(fog.hg_g), -0.999), 0.999)
    n1 = 12.0 / math.pi ** 2 * tau * tau * (1.0 - g)
    if n1 <= 0.0:
        return 0.0
    albedo = float(fog.albedo)
    absorb = -math.log(albedo) if albedo > 0.0 else math.inf
    return math.log(4.0 / (math.pi * ROULETTE_LIGHT_LEFT)) / (1.0 / n1 + absorb)


def _phase(fog: Fog) -> dict:
    return {"type": "hg", "g": float(fog.hg_g)}


@dataclass(frozen=True)
class HomogeneousFog:
    """Constant extinction ``fog.sigma_t_per_m`` in the box ``|x - cx|, |y - cy| <= extent_m``,
    ``0 <= z <= top_m``.

    Parameters
    ----------
    fog : Fog
        Extinction, albedo and HG g.
    top_m : float
        Height of the fog layer's top (m).
    extent_m : float
        Half-size of the fog volume along x and y (m), centred on ``center_xy_m``.
    center_xy_m : tuple of 2 float
        Centre of the fog volume (the camera position is a good choice).
    """

    fog: Fog
    top_m: float = DEFAULT_TOP_M
    extent_m: float = DEFAULT_EXTENT_M
    center_xy_m: tuple[float, float] = (0.0, 0.0)
    kind: str = field(default="homogeneous", init=False)

    def __post_init__(self) -> None:
        _check_fog(self.fog)
        object.__setattr__(self, "top_m", _positive("top_m", self.top_m))
        object.__setattr__(self, "extent_m", _positive("extent_m", self.extent_m))
        object.__setattr__(self, "center_xy_m", _vec2(self.center_xy_m, "center_xy_m", " (m)"))

    @property
    def bounds_min_m(self) -> tuple[float, float, float]:
        cx, cy = self.center_xy_m
        return (cx - self.extent_m, cy - self.extent_m, -1.0)

    @property
    def bounds_max_m(self) -> tuple[float, float, float]:
        cx, cy = self.center_xy_m
        return (cx + self.extent_m, cy + self.extent_m, float(self.top_m))

    def sigma_t_at(self, points_m: np.ndarray) -> np.ndarray:
        """Extinction (N,) in 1/m at world points (N, 3): ``sigma_t`` inside the volume, 0 outside."""
        p = np.asarray(points_m, np.float64).reshape(-1, 3)
        inside = np.all((p >= self.bounds_min_m) & (p <= self.bounds_max_m), axis=1)
        return np.where(inside, self.fog.sigma_t_per_m, 0.0)

    def to_mitsuba(self, mi: Any) -> dict:
        """Mitsuba ``homogeneous`` medium dict: the fog exports itself
        (:meth:`fogsim.physics.fog.Fog.mitsuba_medium`)."""
        return self.fog.mitsuba_medium(mi, self.bounds_min_m, self.bounds_max_m)


#: The path tracer's voxel fog *is* the physics field (one implementation): ``GridFog(fog, density,
#: bounds_min_m, bounds_max_m, kind=...)``, ``to_mitsuba(mi)``, ``sigma_t_at(points)``, ``top_m``,
#: and the :class:`~fogsim.physics.medium.FogMedium` protocol with numba ray integration.
GridFog = FogField


def height_exponential_fog(fog: Fog | ExponentialHeightFog, *,
                           scale_height_m: float = DEFAULT_SCALE_HEIGHT_M,
                           top_m: float | None = None, extent_m: float = DEFAULT_EXTENT_M,
                           center_xy_m: tuple[float, float] = (0.0, 0.0),
                           nz: int | None = None) -> GridFog:
    """The fog volume of an :class:`~fogsim.physics.heterogeneous.ExponentialHeightFog` (the one
    height model), voxelised for the path tracer: ``sigma_t(z) = sigma_t0 * exp(-z / H)``.

    ``fog`` is the height fog itself, or its ground-level :class:`Fog` with ``scale_height_m``
    (the MOR holds at the ground). The volume ends at ``top_m`` (or the height fog's own finite
    top, whichever is lower); without ``top_m`` at the height fog's own top, else at
    max(:data:`DEFAULT_TOP_M`, 8 H) (density e^-8 there). Constant along x and y (two voxels
    suffice there).

    Parameters
    ----------
    fog : ExponentialHeightFog or Fog
    scale_height_m : float
        e-folding height H (m), when ``fog`` is a :class:`Fog`.
    top_m, extent_m, center_xy_m :
        The fog volume, as in :class:`HomogeneousFog`.
    nz : int, optional
        Voxels along z; default: enough for a step of at most H / 8 and 2 m (at least 64, at
        most :data:`HEIGHT_GRID_MAX_NZ`): the trilinear profile's optical depth is then within
        about (dz / H)^2 / 12 = 0.13 % of the exponential's, and the first voxel centre lies
        below the ground (64 voxels over 200 m gave 10-16 % too little transmittance at H = 2 m).
    """
    from fogsim.physics.heterogeneous import ExponentialHeightFog

    if isinstance(fog, ExponentialHeightFog):
        hf = fog
    else:
        hf = ExponentialHeightFog(_check_fog(fog), _positive("scale_height_m", scale_height_m))
    if top_m is None:
        top = hf.top_m if math.isfinite(hf.top_m) else max(DEFAULT_TOP_M, 8.0 * hf.scale_height_m)
    else:
        top = min(_positive("top_m", top_m), hf.top_m)
    ext = _positive("extent_m", extent_m)
    if nz is None:
        # a step of at most H / 8, and of 2 m so that the first voxel centre lies below the
        # ground (the trilinear lookup clamps below it: a 4.9 m step held the first 1.45 m at
        # the density of 1.45 m, 1.8 % too little fog along a ray to the road at H = 40 m)
        step = min(hf.scale_height_m / 8.0, 2.0)
        nz = int(min(HEIGHT_GRID_MAX_NZ, max(64, math.ceil((top + 1.0) / step))))
    nz = _int(nz, "nz", 2)
    cx, cy = _vec2(center_xy_m, "center_xy_m", " (m)")
    lo, hi = (cx - ext, cy - ext, -1.0), (cx + ext, cy + ext, top)
    return GridFog(hf.ground_fog(), hf.density_grid(lo, hi, nz), lo, hi, kind="height")


def noise_bank_fog(fog: Fog, rng: np.random.Generator, *, bank_size_m: float = 80.0,
                   coverage: float = 0.55, scale_height_m: float = DEFAULT_SCALE_HEIGHT_M,
                   top_m: float = 120.0,
                   extent_m: float = 1200.0, center_xy_m: tuple[float, float] = (0.0, 0.0),
                   shape: tuple[int, int, int] = (24, 96, 96), background: float = 0.15) -> GridFog:
    """Patchy fog banks: 3-D fBm value noise thresholded into banks, times a height profile
    (:func:`fogsim.physics.field.fbm_banks` with its defaults; the box spans -1 m .. ``top_m``).

    ``density = (background + (1 - background) * smoothstep(c - 0.15, c + 0.15, fbm)) * exp(-z / H)``
    with ``c = 1 - coverage``; ``fbm`` sums three octaves of value noise (feature sizes
    ``bank_size_m``, /2, /4) normalised to [0, 1]. Inside a bank the extinction reaches
    ``fog.sigma_t_per_m``; between banks it is ``background`` times that.

    Parameters
    ----------
    fog : Fog
    rng : numpy.random.Generator
        The only source of randomness (explicit seed).
    bank_size_m : float
        Typical horizontal size of a bank (m); vertical features are 4x smaller.
    coverage : float
        Fraction of the volume, roughly, inside banks (0..1).
    scale_height_m, top_m, extent_m, center_xy_m :
        Height profile and fog volume.
    shape : tuple of 3 int
        Grid (nz, ny, nx).
    background : float
        Relative density between banks (0..1).
    """
    if not isinstance(rng, np.random.Generator):
        raise FogsimInputError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
    return fbm_banks(_check_fog(fog), rng, bank_size_m=bank_size_m, coverage=coverage,
                     scale_height_m=_positive("scale_height_m", scale_height_m), top_m=top_m,
                     extent_m=extent_m, center_xy_m=center_xy_m, shape=shape, background=background,
                     bottom_m=-1.0, kind="banks")


def make_fog_medium(kind: str, fog: Any, *, rng: np.random.Generator | None = None,
                    center_xy_m: tuple[float, float] = (0.0, 0.0), **kwargs: Any):
    """The fog volume of ``kind`` (one of :data:`FOG_KINDS`) for a medium: a :class:`Fog`
    (``height`` then uses the default scale height) or an
    :class:`~fogsim.physics.heterogeneous.ExponentialHeightFog` (kind ``height``); ``banks``
    needs ``rng``."""
    from fogsim.physics.heterogeneous import ExponentialHeightFog

    if isinstance(fog, FogField):  # a 3-D field exports itself, in its own box (the same world)
        return fog
    if isinstance(fog, ExponentialHeightFog):
        if kind != "height":
            raise FogsimInputError(f"fog kind={kind!r} for a height fog medium: expected 'height'")
        return height_exponential_fog(fog, center_xy_m=center_xy_m, **kwargs)
    if kind == "homogeneous":
        return HomogeneousFog(fog, center_xy_m=center_xy_m, **kwargs)
    if kind == "height":
        return height_exponential_fog(fog, center_xy_m=center_xy_m, **kwargs)
    if kind == "banks":
        if rng is None:
            raise FogsimInputError("rng: fog kind 'banks' draws noise; pass rng=numpy.random.default_rng(seed)")
        return noise_bank_fog(fog, rng, center_xy_m=center_xy_m, **kwargs)
    raise FogsimInputError(f"fog kind={kind!r}: expected one of {', '.join(FOG_KINDS)}")
