"""Fog media for the path tracer: homogeneous, height-exponential ground fog, 3-D noise banks.

A medium is plain data (numpy arrays and floats). :meth:`to_mitsuba` turns it into the dict of a
Mitsuba 3 ``homogeneous`` or ``heterogeneous`` medium, with the ``hg`` phase function.

Physics (``docs/physics.md#beer-lambert-transmittance``, ``#wavelength-dependence-angstrom-law``,
``#henyey-greenstein-phase-function``):

* extinction ``sigma_t`` in 1/m from the MOR (5 % contrast): ``sigma_t = ln 20 / MOR``
  (:meth:`fogsim.physics.fog.Fog.from_mor`); fog is grey (Angstrom law), so one value serves R, G, B
  unless the :class:`~fogsim.physics.fog.Fog` carries an Angstrom exponent;
* single-scattering albedo ``albedo = sigma_s / sigma_t`` (1 for water droplets in the visible);
* Henyey-Greenstein asymmetry ``g`` (0.87 for advection fog; ``g > 0`` forward scattering, the
  same sign as Mitsuba's ``hg`` plugin -- checked by a unit test).

The medium fills a box, the *fog volume* (``bounds_min_m`` .. ``bounds_max_m``, world metres),
which the exporter turns into the interface shape that holds the camera. Outside it the air is
clear: a fog layer has a top (``top_m``) and, far away, sides.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fogsim.errors import FogsimInputError
from fogsim.physics.fog import Fog

#: Kinds of fog medium (``--fog`` on the command line).
FOG_KINDS: tuple[str, ...] = ("homogeneous", "height", "banks")

#: Default half-size of the fog volume around the camera (m): at MOR 600 m a horizontal ray
#: leaving it keeps exp(-ln20 * 3000 / 600) = 3e-7 of the background, so nothing leaks.
DEFAULT_EXTENT_M = 3000.0
#: Default fog-layer top above the ground (m); advection and radiation fog are 50-300 m deep.
DEFAULT_TOP_M = 200.0


def _check_fog(fog: Any) -> Fog:
    if not isinstance(fog, Fog):
        raise FogsimInputError(f"fog: expected a fogsim.physics.Fog, got {type(fog).__name__}")
    return fog


def _positive(name: str, v: float) -> float:
    if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
        raise FogsimInputError(f"{name}={v!r}: expected a finite value > 0")
    return float(v)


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
        _positive("top_m", self.top_m)
        _positive("extent_m", self.extent_m)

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


@dataclass(frozen=True, eq=False)
class GridFog:
    """Heterogeneous fog: ``sigma_t(x) = fog.sigma_t_per_m * density(x)`` on a voxel grid.

    Parameters
    ----------
    fog : Fog
        ``sigma_t_per_m`` is the extinction where ``density == 1`` (ground level); albedo and g.
    density : numpy.ndarray
        (nz, ny, nx) float32 relative density >= 0 at the voxel centres, trilinearly interpolated.
    bounds_min_m, bounds_max_m : tuple of 3 float
        World box the grid spans (x, y, z).
    kind : str
        ``"height"`` or ``"banks"`` (what built it).
    """

    fog: Fog
    density: np.ndarray
    bounds_min_m: tuple[float, float, float]
    bounds_max_m: tuple[float, float, float]
    kind: str = "grid"

    def __post_init__(self) -> None:
        _check_fog(self.fog)
        d = np.asarray(self.density, np.float32)
        if d.ndim != 3 or min(d.shape) < 2 or not np.isfinite(d).all() or (d < 0).any():
            raise FogsimInputError(f"density: expected an (nz, ny, nx) grid of finite values >= 0 "
                                   f"with every size >= 2, got shape {d.shape}")
        lo = tuple(float(v) for v in self.bounds_min_m)
        hi = tuple(float(v) for v in self.bounds_max_m)
        if len(lo) != 3 or len(hi) != 3 or not all(a < b for a, b in zip(lo, hi)):
            raise FogsimInputError(f"bounds_min_m={lo}, bounds_max_m={hi}: expected min < max on every axis")
        object.__setattr__(self, "density", np.ascontiguousarray(d))
        object.__setattr__(self, "bounds_min_m", lo)
        object.__setattr__(self, "bounds_max_m", hi)

    @property
    def top_m(self) -> float:
        return self.bounds_max_m[2]

    def sigma_t_at(self, points_m: np.ndarray) -> np.ndarray:
        """Extinction (N,) in 1/m at world points (N, 3), trilinear like Mitsuba's gridvolume
        (voxel values at cell centres, clamped at the faces), 0 outside the box."""
        from scipy.ndimage import map_coordinates

        p = np.asarray(points_m, np.float64).reshape(-1, 3)
        lo, hi = np.asarray(self.bounds_min_m), np.asarray(self.bounds_max_m)
        u = (p - lo) / (hi - lo)  # [0, 1] in x, y, z
        nz, ny, nx = self.density.shape
        coords = np.stack([u[:, 2] * nz - 0.5, u[:, 1] * ny - 0.5, u[:, 0] * nx - 0.5])
        v = map_coordinates(self.density, coords, order=1, mode="nearest")
        inside = np.all((u >= 0) & (u <= 1), axis=1)
        return np.where(inside, v * self.fog.sigma_t_per_m, 0.0)

    # -- the FogMedium protocol (fogsim.physics.medium) ----------------------------------------
    albedo = property(lambda self: self.fog.albedo)
    hg_g = property(lambda self: self.fog.hg_g)
    angstrom_exponent = property(lambda self: self.fog.angstrom_exponent)
    reference_wavelength_nm = property(lambda self: self.fog.reference_wavelength_nm)
    is_homogeneous = property(lambda self: False)

    def extinction_per_m(self, points_m: np.ndarray, wavelength_nm: float | None = None) -> np.ndarray:
        """Extinction at world points (..., 3) -> (...), trilinear (:meth:`sigma_t_at`)."""
        from fogsim.physics.medium import angstrom_ratio, as_points

        p = as_points(points_m)
        return self.sigma_t_at(p).reshape(p.shape[:-1]) * angstrom_ratio(self, wavelength_nm)

    def backscatter_per_m_sr(self, points_m: np.ndarray, wavelength_nm: float | None = None) -> np.ndarray:
        """LiDAR backscatter from the local extinction, ``k sigma_t(x) / ln 20``."""
        from fogsim.physics.fog import lidar_backscatter_per_m_sr

        return np.asarray(lidar_backscatter_per_m_sr(self.extinction_per_m(points_m, wavelength_nm),
                                                     self.fog.backscatter_k), np.float64)

    @property
    def step_m(self) -> float:
        """Marching step: half the smallest voxel size."""
        size = (np.asarray(self.bounds_max_m) - np.asarray(self.bounds_min_m)) / \
            np.asarray(self.density.shape[::-1])
        return 0.5 * float(size.min())

    def _march(self, o: np.ndarray, u: np.ndarray, d: np.ndarray, wavelength_nm: float | None):
        """Midpoint-rule optical depth of each ray segment [0, min(d, exit)] in steps of
        :attr:`step_m`; returns (cumulative tau per step (n, K), step lengths (n, K), starts)."""
        lo, hi = np.asarray(self.bounds_min_m), np.asarray(self.bounds_max_m)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / u
            t0 = np.where(u != 0, (lo - o) * inv, -np.inf)
            t1 = np.where(u != 0, (hi - o) * inv, np.inf)
        inside_axis = (u != 0) | ((o >= lo) & (o <= hi))
        tn = np.max(np.where(inside_axis, np.minimum(t0, t1), np.inf), axis=-1)
        tf = np.min(np.where(inside_axis, np.maximum(t0, t1), -np.inf), axis=-1)
        tn = np.maximum(tn, 0.0)
        tf = np.minimum(tf, d)
        length = np.where(tf > tn, tf - tn, 0.0)
        n_steps = max(1, int(np.ceil(float(length.max(initial=0.0)) / self.step_m)))
        frac = (np.arange(n_steps) + 0.5) / n_steps
        ds = length / n_steps
        pts = o[:, None, :] + (tn[:, None] + frac[None, :] * length[:, None])[..., None] * u[:, None, :]
        sig = self.extinction_per_m(pts, wavelength_nm)
        return np.cumsum(sig * ds[:, None], axis=1), ds, tn

    def optical_depth_along(self, origins_m: np.ndarray, directions: np.ndarray, distances_m: np.ndarray,
                            wavelength_nm: float | None = None) -> np.ndarray:
        """Optical depth of each ray through the grid (midpoint rule, steps of half a voxel)."""
        from fogsim.physics.medium import as_rays

        o, u, d = as_rays(origins_m, directions, distances_m)
        shape = d.shape
        cum, _, _ = self._march(o.reshape(-1, 3), u.reshape(-1, 3), d.reshape(-1), wavelength_nm)
        return cum[:, -1].reshape(shape)

    def sample_distance_m(self, origins_m: np.ndarray, directions: np.ndarray, rng: np.random.Generator,
                          wavelength_nm: float | None = None) -> np.ndarray:
        """Free-flight distance: the first marching step whose cumulative optical depth passes
        ``-ln(1 - xi)``, inverted linearly inside the step; ``inf`` when the ray leaves the grid."""
        from fogsim.physics.medium import as_rays, check_rng

        o, u, _ = as_rays(origins_m, directions)
        shape = o.shape[:-1]
        o2, u2 = o.reshape(-1, 3), u.reshape(-1, 3)
        target = -np.log1p(-check_rng(rng).random(o2.shape[0]))
        cum, ds, tn = self._march(o2, u2, np.full(o2.shape[0], np.inf), wavelength_nm)
        k = np.array([np.searchsorted(c, t) for c, t in zip(cum, target)], dtype=np.int64)
        hit = k < cum.shape[1]
        kk = np.minimum(k, cum.shape[1] - 1)
        rows = np.arange(cum.shape[0])
        before = np.where(kk > 0, cum[rows, np.maximum(kk - 1, 0)], 0.0)
        step_tau = cum[rows, kk] - before
        with np.errstate(divide="ignore", invalid="ignore"):
            within = np.where(step_tau > 0, (target - before) / step_tau, 0.0)
        s = tn + (kk + within) * ds
        return np.where(hit, s, np.inf).reshape(shape)

    def stated(self) -> dict:
        """A description for records (a grid is data: it is not rebuilt from this)."""
        return {"type": "GridFog", "kind": self.kind,
                "ground": {k: v for k, v in self.fog.stated().items() if k != "type"},
                "shape": list(self.density.shape), "bounds_min_m": list(self.bounds_min_m),
                "bounds_max_m": list(self.bounds_max_m)}

    def mitsuba_medium(self, mi: Any, bounds_min_m: tuple = (), bounds_max_m: tuple = ()) -> dict:
        """The grid exported to Mitsuba (its own bounds): :meth:`to_mitsuba`."""
        return self.to_mitsuba(mi)

    def to_mitsuba(self, mi: Any) -> dict:
        """Mitsuba ``heterogeneous`` medium: a ``gridvolume`` of relative density, ``scale`` = sigma_t."""
        lo, hi = np.asarray(self.bounds_min_m), np.asarray(self.bounds_max_m)
        to_world = mi.ScalarTransform4f().translate(lo.tolist()).scale((hi - lo).tolist())
        grid = mi.VolumeGrid(self.density[..., None])
        f = self.fog
        return {"type": "heterogeneous", "albedo": float(f.albedo), "scale": float(f.sigma_t_per_m),
                "sigma_t": {"type": "gridvolume", "grid": grid, "to_world": to_world,
                            "filter_type": "trilinear"},
                "phase": _phase(f)}


def height_exponential_fog(fog: "Fog | ExponentialHeightFog", *, scale_height_m: float = 40.0,
                           top_m: float = DEFAULT_TOP_M, extent_m: float = DEFAULT_EXTENT_M,
                           center_xy_m: tuple[float, float] = (0.0, 0.0), nz: int = 64) -> GridFog:
    """The fog volume of an :class:`~fogsim.physics.heterogeneous.ExponentialHeightFog` (the one
    height model), voxelised for the path tracer: ``sigma_t(z) = sigma_t0 * exp(-z / H)``.

    ``fog`` is the height fog itself, or its ground-level :class:`Fog` with ``scale_height_m``
    (the MOR holds at the ground). The volume ends at ``top_m`` (or the height fog's own finite
    top, whichever is lower); constant along x and y (two voxels suffice there).

    Parameters
    ----------
    fog : ExponentialHeightFog or Fog
    scale_height_m : float
        e-folding height H (m), when ``fog`` is a :class:`Fog`.
    top_m, extent_m, center_xy_m :
        The fog volume, as in :class:`HomogeneousFog`.
    nz : int
        Voxels along z.
    """
    from fogsim.physics.heterogeneous import ExponentialHeightFog

    if isinstance(fog, ExponentialHeightFog):
        hf = fog
    else:
        hf = ExponentialHeightFog(_check_fog(fog), _positive("scale_height_m", scale_height_m))
    top = min(_positive("top_m", top_m), hf.top_m)
    ext = _positive("extent_m", extent_m)
    if not (isinstance(nz, int) and nz >= 2):
        raise FogsimInputError(f"nz={nz!r}: expected an int >= 2")
    cx, cy = center_xy_m
    lo, hi = (cx - ext, cy - ext, -1.0), (cx + ext, cy + ext, top)
    return GridFog(hf.ground_fog(), hf.density_grid(lo, hi, nz), lo, hi, kind="height")


def _value_noise_3d(shape: tuple[int, int, int], cells: tuple[int, int, int],
                    rng: np.random.Generator) -> np.ndarray:
    """Smooth value noise in [0, 1] on a grid: random lattice values, cubic (smoothstep) blend."""
    from scipy.ndimage import zoom

    lattice = rng.random(tuple(c + 1 for c in cells))
    out = zoom(lattice, [s / (c + 1) for s, c in zip(shape, cells)], order=3, mode="nearest",
               grid_mode=True)
    return out[: shape[0], : shape[1], : shape[2]]


def noise_bank_fog(fog: Fog, rng: np.random.Generator, *, bank_size_m: float = 80.0,
                   coverage: float = 0.55, scale_height_m: float = 40.0, top_m: float = 120.0,
                   extent_m: float = 1200.0, center_xy_m: tuple[float, float] = (0.0, 0.0),
                   shape: tuple[int, int, int] = (24, 96, 96), background: float = 0.15) -> GridFog:
    """Patchy fog banks: 3-D fBm value noise thresholded into banks, times a height profile.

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
    _check_fog(fog)
    if not isinstance(rng, np.random.Generator):
        raise FogsimInputError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
    size = _positive("bank_size_m", bank_size_m)
    h = _positive("scale_height_m", scale_height_m)
    top = _positive("top_m", top_m)
    ext = _positive("extent_m", extent_m)
    if not 0.0 <= coverage <= 1.0:
        raise FogsimInputError(f"coverage={coverage!r}: expected a value in [0, 1]")
    if not 0.0 <= background <= 1.0:
        raise FogsimInputError(f"background={background!r}: expected a value in [0, 1]")
    if len(shape) != 3 or min(shape) < 2:
        raise FogsimInputError(f"shape={shape!r}: expected (nz, ny, nx) with every size >= 2")
    nz, ny, nx = (int(s) for s in shape)
    dims_m = (top + 1.0, 2 * ext, 2 * ext)
    fbm = np.zeros((nz, ny, nx))
    amp_sum = 0.0
    for octave in range(3):
        feat = size / 2 ** octave
        cells = tuple(max(1, int(round(d / (feat if i else feat / 4)))) for i, d in enumerate(dims_m))
        amp = 0.5 ** octave
        fbm += amp * _value_noise_3d((nz, ny, nx), cells, rng)
        amp_sum += amp
    fbm /= amp_sum
    fbm = (fbm - fbm.min()) / max(float(np.ptp(fbm)), 1e-12)
    c = 1.0 - coverage
    x = np.clip((fbm - (c - 0.15)) / 0.3, 0.0, 1.0)
    bank = x * x * (3 - 2 * x)
    z0 = -1.0
    zc = z0 + (np.arange(nz) + 0.5) * (top - z0) / nz
    prof = np.exp(-np.maximum(zc, 0.0) / h)
    dens = ((background + (1 - background) * bank) * prof[:, None, None]).astype(np.float32)
    cx, cy = center_xy_m
    return GridFog(fog, dens, (cx - ext, cy - ext, z0), (cx + ext, cy + ext, top), kind="banks")


def make_fog_medium(kind: str, fog: Any, *, rng: np.random.Generator | None = None,
                    center_xy_m: tuple[float, float] = (0.0, 0.0), **kwargs: Any):
    """The fog volume of ``kind`` (one of :data:`FOG_KINDS`) for a medium: a :class:`Fog`
    (``height`` then uses the default scale height) or an
    :class:`~fogsim.physics.heterogeneous.ExponentialHeightFog` (kind ``height``); ``banks``
    needs ``rng``."""
    from fogsim.physics.heterogeneous import ExponentialHeightFog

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
