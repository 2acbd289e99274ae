r"""Fog through Gaussian splats: the exact compositing form for any fog medium, and the
screen-space approximation.

**Exact form.** Along a pixel ray the splats composite front to back with weights
:math:`w_i = \alpha_i T_i`, :math:`T_i = \prod_{j<i}(1-\alpha_j)` (:mod:`fogsim.splat.render`),
each at its distance :math:`d_i` (where its density peaks on the ray). With the fog's
transmittance :math:`F(s) = e^{-\tau(s)}`, :math:`\tau(s) = \int_0^s \sigma_t(\mathbf{o} +
r\mathbf{u})\,dr` (the medium's :meth:`~fogsim.physics.medium.FogMedium.optical_depth_along`),
the light of splat :math:`i` reaches the camera attenuated by :math:`F(d_i)`, and the fog between
consecutive splat distances adds its in-scattered airlight, seen through the splats in front:

.. math::
   I = \sum_i w_i c_i F(d_i) + T_N F(\infty) B
     + A \sum_{i=1}^{N+1} T_i \int_{d_{i-1}}^{d_i} \sigma_t(s) F(s)\,ds

with :math:`d_0 = 0`, :math:`d_{N+1} = \infty`, the background :math:`B` (sky) and the airlight
:math:`A` = the radiance of an infinitely deep fog (the horizon; :math:`A = \varpi L_{in}` for a
uniform in-scattered radiance :math:`L_{in}` and albedo :math:`\varpi`, the convention of
:func:`fogsim.image.fog_image`). Because :math:`dF/ds = -\sigma_t F`, each segment integral is
exact in closed form for *any* extinction profile,

.. math:: \int_{a}^{b} \sigma_t(s) F(s)\,ds = F(a) - F(b),

so the compositing pass accumulates :math:`A\,T_i\,(F(d_{i-1}) - F(d_i))` per splat and
:math:`A\,T_N (F(d_N) - F(\infty))` at the end. For homogeneous fog with the sky at infinity
(:math:`F(\infty) = 0`) the sum telescopes to :math:`A(1 - \sum_i w_i e^{-\sigma_t d_i})`.
What is left to compute is :math:`\tau` at each splat's distance: :math:`\sigma_t d` for
:class:`~fogsim.physics.fog.Fog`; for exponential height fog its closed form at each splat; for
every other medium (3-D fields) a per-pixel table of the transmittance :math:`F = e^{-\tau}` at
``table_depths`` distances from 0 to infinity on every ``table_stride``-th pixel (about 5 mrad
apart), interpolated bilinearly across pixels and linearly in distance between the depth nodes
inside the kernel (the extinction taken as constant between two nodes to first order; the last
bin, out to infinity, linear in :math:`u = d/(d + d_0)`; accuracy in docs/splatting.md). Wavelength dependence: :math:`\tau_c = \tau\,
(\lambda_c/\lambda_0)^{-q}` per channel (:func:`fogsim.physics.medium.angstrom_ratio`).

**Per splat** (``method="per_splat"``, an approximation of the exact form; :func:`splat_fog_colors`):
one transmittance per splat, :math:`F_i = F(\lVert \mu_i - \mathbf{o} \rVert)` along the ray to
its centre (3DGS gives each splat one depth), folded into its colour, :math:`c'_i = c_i F_i + A(1 -
F_i)`, and the background seen through the fog to infinity, :math:`B F(\infty) + A(1 - F(\infty))`
(:func:`background_transmittance`, bilinear between rays about 10 mrad apart). Because :math:`\sum_i w_i + T_N
= 1` this is the exact form above with :math:`F(d_i)` constant over each splat's footprint, for any
medium; the compositing pass is the clear one with three more colour sums, and any rasteriser that
composites per-splat colours (a CUDA one included) draws the same fog. It errs where a splat's
distance varies across its footprint (large splats seen at a grazing angle in dense fog; accuracy
in docs/splatting.md).

**Screen space** (``method="screen_space"``, an approximation; the blend of Weather-Magician,
2025): the clear render :math:`C` and its expected distance :math:`D` (clamped at
``max_distance_m``; sky pixels get the clamp) give

.. math:: I = C\,e^{-\tau(D)} + A\,(1 - e^{-\tau(D)}),

which is exact only for one opaque splat per pixel; it errs at splat edges (two depths in one
pixel), in semi-transparent splats, in the sky (a finite clamp lets the sky through) and where
the clamp cuts real depths (docs/splatting.md#screen-space-error).

References
----------
.. [1] H. Koschmieder, "Theorie der horizontalen Sichtweite", Beitr. Phys. freien Atm. 12, 1924.
.. [2] N. Max, "Optical models for direct volume rendering", IEEE TVCG 1(2), 1995 (emission-
       absorption compositing).
.. [3] Weather-Magician (weather effects on 3D Gaussian-splatting scenes, 2025): the
       screen-space fog blend on the rendered depth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from fogsim.camera.intrinsics import Intrinsics
from fogsim.errors import FogsimInputError
from fogsim.scene.model import CameraPose
from fogsim.splat import _kernels as K
from fogsim.splat.model import Splats
from fogsim.splat.render import NEAR_M, FogTerms, SplatRender, _camera, near_plane, render_splats

__all__ = ["METHODS", "SplatAirlight", "background_transmittance", "estimate_splat_airlight",
           "fog_screen_space", "fog_terms", "render_fog", "splat_fog_colors"]

METHODS = ("exact", "per_splat", "screen_space")
_TAU_CAP = 1e4


def _airlight(airlight: Any) -> tuple[float, float, float]:
    a = np.asarray(airlight, dtype=np.float64)
    if a.ndim == 0:
        a = np.repeat(a, 3)
    if a.shape != (3,) or not np.isfinite(a).all() or (a < 0).any():
        raise FogsimInputError(f"airlight={airlight!r}: expected a linear RGB triple (or one "
                               "value) >= 0")
    return float(a[0]), float(a[1]), float(a[2])


def _medium(medium: Any) -> Any:
    from fogsim.physics.medium import FogMedium, medium_from_dict

    if isinstance(medium, dict):
        medium = medium_from_dict(medium)
    if not isinstance(medium, FogMedium):
        raise FogsimInputError(f"medium={medium!r}: expected a fog medium (fogsim.physics.Fog, "
                               "ExponentialHeightFog, FogField, ...)")
    return medium


def _rgb_ratios(medium: Any) -> tuple[float, float, float]:
    from fogsim.physics.fog import RGB_WAVELENGTHS_NM
    from fogsim.physics.medium import angstrom_ratio

    if medium.angstrom_exponent == 0.0:
        return (1.0, 1.0, 1.0)
    r = [angstrom_ratio(medium, lam) for lam in RGB_WAVELENGTHS_NM]
    return (float(r[0]), float(r[1]), float(r[2]))


def _table_nodes(n: int, stride: int) -> np.ndarray:
    nodes = list(range(0, n, stride))
    if nodes[-1] != n - 1:
        nodes.append(n - 1)
    return np.asarray(nodes, dtype=np.int64)


def _angular_stride(intrinsics: Intrinsics, rad: float = 0.005) -> int:
    """Pixel spacing of about ``rad`` (``round(rad sqrt(fx fy))``, 1 to ``1600 rad`` px): the grid
    of the optical-depth tables (5 mrad: 1 to 8 px)."""
    return int(min(round(1600 * rad), max(1, round(rad * math.sqrt(intrinsics.fx * intrinsics.fy)))))


#: ray spacing of the per-splat method's background transmittance grid (rad): F(inf) varies with
#: the ray's direction only, smoothly (docs/splatting.md: 10 mrad costs the sky 2 dB of its 76 dB
#: against 5 mrad, and the field's rays to infinity a quarter)
BACKGROUND_RAD = 0.01


def fog_terms(medium: Any, intrinsics: Intrinsics, pose: CameraPose, width: int, height: int, *,
              airlight: Any, table_stride: int | None = None, table_depths: int = 64,
              table_scale_m: float = 25.0) -> FogTerms:
    """The fog terms of the compositing pass (module docstring).

    Parameters
    ----------
    medium : FogMedium
        :class:`~fogsim.physics.fog.Fog` (analytic) or any medium with ``optical_depth_along``
        (tabulated).
    intrinsics, pose, width, height :
        The camera.
    airlight : float or RGB triple
        Linear airlight :math:`A` (the radiance of infinitely deep fog, in the splats' units).
    table_stride : int or None
        Pixel spacing of the table rays (the last row and column are included); ``None``: about
        5 mrad (``round(0.005 sqrt(fx fy))``, 1 to 8 px).
    table_depths : int
        Distances per table ray, :math:`d = d_0 u / (1 - u)` for ``table_depths`` values of
        :math:`u` uniform in [0, 1] (0 m to infinity; :math:`d_0` = ``table_scale_m``): dense near
        the camera, the last node at infinity.

    Returns
    -------
    FogTerms
    """
    med = _medium(medium)
    air = _airlight(airlight)
    ratios = _rgb_ratios(med)
    from fogsim.physics.fog import Fog

    if isinstance(med, Fog):
        return FogTerms(kind=K.FOG_HOMOGENEOUS, sigma_per_m=float(med.sigma_t_per_m),
                        ratios=ratios, airlight=air)
    from fogsim.physics.heterogeneous import ExponentialHeightFog

    if isinstance(med, ExponentialHeightFog):
        rz = pose.rotation()[2]  # world z of the camera axes (camera -> world)
        return FogTerms(kind=K.FOG_HEIGHT, ratios=ratios, airlight=air,
                        height=(float(pose.position_m[2]), med.scale_height_m, med.ground_height_m,
                                med.top_m, float(med.sigma_t_ground_per_m),
                                float(rz[0]), float(rz[1]), float(rz[2])))
    if table_stride is None:
        table_stride = _angular_stride(intrinsics)
    if not (isinstance(table_stride, (int, np.integer)) and table_stride >= 1):
        raise FogsimInputError(f"table_stride={table_stride!r}: expected an integer >= 1")
    if not (isinstance(table_depths, (int, np.integer)) and table_depths >= 3):
        raise FogsimInputError(f"table_depths={table_depths!r}: expected an integer >= 3")
    if not (math.isfinite(table_scale_m) and table_scale_m > 0):
        raise FogsimInputError(f"table_scale_m={table_scale_m!r}: expected a distance > 0 m")
    rows = _table_nodes(height, int(table_stride))
    cols = _table_nodes(width, int(table_stride))
    d, _ = pose.pixel_rays(intrinsics, width, height, rows=rows, cols=cols)  # (ny, nx, 3)
    kd = int(table_depths)
    u = np.linspace(0.0, 1.0, kd)
    with np.errstate(divide="ignore"):
        dist = np.where(u < 1.0, table_scale_m * u / np.maximum(1.0 - u, 1e-300), np.inf)
    o = np.asarray(pose.position_m, np.float64)
    if hasattr(med, "optical_depth_profile"):  # one pass per ray (FogField)
        tab = np.ascontiguousarray(med.optical_depth_profile(o, d, dist), np.float64)
    else:
        tab = np.ascontiguousarray(med.optical_depth_along(o, d[:, :, None, :], dist), np.float64)
    # the kernel reads transmittance F = exp(-tau) per channel (one for grey fog): F is linear in
    # distance between the depth nodes there, so a lookup costs no exp
    ratio = np.asarray(ratios, np.float64)
    if np.all(ratio == 1.0):
        ratio = ratio[:1]
    ftab = np.empty(tab.shape + (ratio.size,))
    K.kernels.compile()
    K._k_transmittance_table(tab, _TAU_CAP, ratio, ftab)
    return FogTerms(kind=K.FOG_TABLE, ratios=ratios, airlight=air, table=ftab, stride=int(table_stride),
                    scale_m=float(table_scale_m))


def splat_fog_colors(colors: ArrayLike, centres_m: ArrayLike, origin_m: ArrayLike, medium: Any,
                     airlight: Any, *, ratios: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
    r"""Per-splat fog (``method="per_splat"``): each splat's colour seen through the fog to its
    centre plus the fog's light in front of it,

    .. math:: c'_i = c_i F_i + A (1 - F_i), \qquad F_i = e^{-\tau(\lVert \mu_i - \mathbf{o}
       \rVert)} \text{ along the ray to the centre } \mu_i,

    so that compositing the :math:`c'_i` with the clear weights, and the background
    :math:`B F(\infty) + A (1 - F(\infty))` behind them, gives the exact form of the module
    docstring with one transmittance per splat (3DGS gives each splat one depth) instead of one per
    pixel: :math:`\sum_i w_i c'_i + T_N (B F_\infty + A (1 - F_\infty)) = \sum_i w_i c_i F_i +
    T_N F_\infty B + A (1 - \sum_i w_i F_i - T_N F_\infty)` because :math:`\sum_i w_i + T_N = 1`.
    Any rasteriser that alpha-composites per-splat colours can draw fog this way.

    Parameters
    ----------
    colors : (n, 3) array_like
        Linear colours of the splats as seen from the camera (SH evaluated).
    centres_m : (n, 3) array_like
        Splat centres (world, metres).
    origin_m : (3,) array_like
        Camera centre.
    medium : FogMedium
        Its ``optical_depth_along`` to each centre (:math:`\tau_c = \tau\,(\lambda_c /
        \lambda_0)^{-q}` per channel for wavelength-dependent fog).
    airlight : float or RGB triple
        Linear airlight :math:`A`.
    ratios : (3,) array_like or None
        The per-channel extinction ratios (default: the medium's Angstrom ratios).

    Returns
    -------
    fogged : numpy.ndarray
        (n, 3) float64 :math:`c'_i`.
    transmittance : numpy.ndarray
        (n, 3) float64 :math:`F_i` per channel.
    """
    med = _medium(medium)
    c = np.asarray(colors, np.float64)
    p = np.asarray(centres_m, np.float64)
    o = np.asarray(origin_m, np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or c.shape != p.shape or o.shape != (3,):
        raise FogsimInputError(f"splat_fog_colors: expected colours and centres of shape (n, 3) and "
                               f"an origin (3,), got {c.shape}, {p.shape}, {o.shape}")
    rho = np.asarray(_rgb_ratios(med) if ratios is None else ratios, np.float64)
    if rho.shape != (3,) or not (np.isfinite(rho).all() and (rho > 0).all()):
        raise FogsimInputError(f"ratios={ratios!r}: expected three extinction ratios > 0 (R, G, B)")
    if not (np.isfinite(c).all() and np.isfinite(p).all() and np.isfinite(o).all()):
        raise FogsimInputError("splat_fog_colors: colours, centres and origin must be finite")
    out = _splat_fog(c, p, o, med, _airlight(airlight), rho)
    return out[:, :3], out[:, 3:]


def _splat_fog(colors: np.ndarray, centres_m: np.ndarray, origin_m: np.ndarray, medium: Any,
               airlight: Any, ratios: np.ndarray) -> np.ndarray:
    """(n, 6): the fogged colours and the transmittances of :func:`splat_fog_colors` (checked
    inputs)."""
    return _per_splat_job(centres_m, origin_m, medium, airlight, ratios, concurrent=False)(colors)[0].reshape(-1, 6)


def _overlaps(medium: Any) -> bool:
    """Whether the medium's optical depths run on a worker thread: a :class:`FogField`, whose ray
    kernels are the dear part of its per-splat fog, are serial numba kernels that release the GIL
    (no parallel kernel, which numba's workqueue threading layer cannot run from two threads at
    once) and run while the splats are projected. For homogeneous and height fog (numpy, a few
    ms) the thread's contention cost more than it hid (in-process A/B, docs/splatting.md)."""
    from fogsim.physics.field import FogField

    return type(medium) is FogField


def _per_splat_job(centres_m: np.ndarray, origin_m: np.ndarray, medium: Any, airlight: Any,
                   ratios: Any, *, table: np.ndarray | None = None, camera: tuple | None = None,
                   concurrent: bool = True) -> Any:
    r"""The medium's part of the per-splat fog, started now: the optical depth to every splat
    centre and, with ``camera = (intrinsics, pose, width, height, stride)`` and no ``table``
    given, the background's :math:`F(\infty)` grid (:func:`background_transmittance`).
    For a 3-D field it runs on a worker thread (``concurrent``, and numba allowed more than one
    thread; :func:`_overlaps`), so that on a multi-core machine it overlaps the projection,
    sorting and binning of the splats, which are mostly serial. Returns ``finish(colors) -> (hp,
    table)``: the (6 n,) fogged colours and transmittances (:func:`splat_fog_colors`, one
    parallel numba pass) and the grid."""
    K.kernels.compile()
    n = centres_m.shape[0]
    dist = np.empty(n)
    unit = np.empty((n, 3))
    o = np.ascontiguousarray(origin_m, np.float64)
    K._k_centre_rays(np.ascontiguousarray(centres_m, np.float64), o, dist, unit)

    def work() -> tuple[np.ndarray, np.ndarray | None]:
        tau = np.ascontiguousarray(medium.optical_depth_along(o, unit, dist), np.float64).reshape(n)
        if table is not None or camera is None:
            return tau, table
        intrinsics, pose, w, h, stride = camera
        return tau, background_transmittance(medium, intrinsics, pose, w, h, stride=stride)

    import numba

    if concurrent and numba.get_num_threads() > 1 and _overlaps(medium):
        from concurrent.futures import ThreadPoolExecutor

        ex = ThreadPoolExecutor(1, thread_name_prefix="fogsim-splat-fog")
        result = ex.submit(work).result
        ex.shutdown(wait=False)
    else:
        done = work()

        def result() -> tuple[np.ndarray, np.ndarray | None]:
            return done

    def finish(colors: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        tau, tab = result()
        out = np.empty((n, 6))
        K._k_fold_fog(np.ascontiguousarray(colors), tau, _TAU_CAP, np.asarray(ratios, np.float64),
                      np.asarray(airlight, np.float64), out)
        return out.ravel(), tab

    return finish


def background_transmittance(medium: Any, intrinsics: Intrinsics, pose: CameraPose, width: int,
                             height: int, *, stride: int | None = None) -> np.ndarray:
    r"""Transmittance to infinity :math:`F_c(\infty)` of the pixel rays for the sky behind the
    splats (``method="per_splat"``): (ny, nx, 1, 3) on every ``stride``-th pixel (default about 10
    mrad apart, ``BACKGROUND_RAD``; the last row and column included; the kernel interpolates
    bilinearly between, as it varies smoothly with the ray's direction); one node for homogeneous
    fog (0 on every ray, 1 without fog)."""
    med = _medium(medium)
    from fogsim.physics.fog import Fog

    if isinstance(med, Fog):
        return np.full((1, 1, 1, 3), 0.0 if med.sigma_t_per_m > 0.0 else 1.0)
    if stride is None:
        stride = _angular_stride(intrinsics, BACKGROUND_RAD)
    rows = _table_nodes(height, int(stride))
    cols = _table_nodes(width, int(stride))
    d, _ = pose.pixel_rays(intrinsics, width, height, rows=rows, cols=cols)  # (ny, nx, 3)
    o = np.asarray(pose.position_m, np.float64)
    if hasattr(med, "optical_depth_profile"):  # one parallel pass (FogField): the same numbers
        tau = np.asarray(med.optical_depth_profile(o, d, np.array([np.inf]))[..., 0], np.float64)
    else:
        tau = np.asarray(med.optical_depth_along(o, d, np.full(d.shape[:2], np.inf)), np.float64)
    ratios = np.asarray(_rgb_ratios(med), np.float64)
    return np.ascontiguousarray(np.exp(-np.minimum(tau, _TAU_CAP)[..., None, None] * ratios))


def _max_distance(max_distance_m: Any) -> float:
    """``max_distance_m`` checked: a finite distance > 0 m (a real number, not a string)."""
    from fogsim.physics.checks import real_scalar

    return real_scalar(max_distance_m, "max_distance_m", lo=0.0, lo_open=True,
                       expected="a finite distance > 0 m")


def fog_screen_space(render: SplatRender, medium: Any, airlight: Any, *,
                     max_distance_m: float = 1000.0) -> tuple[np.ndarray, np.ndarray]:
    r"""The screen-space blend :math:`I = C e^{-\tau(D)} + A(1 - e^{-\tau(D)})` of a clear render
    (an approximation; module docstring).

    Parameters
    ----------
    render : SplatRender
        The clear render: its colour :math:`C` and expected distance :math:`D`.
    medium : FogMedium
    airlight : float or RGB triple
        Linear airlight.
    max_distance_m : float
        Clamp of :math:`D` (sky pixels, whose :math:`D` is infinite, get it).

    Returns
    -------
    foggy : numpy.ndarray
        (H, W, 3) float32 linear foggy colour.
    transmittance : numpy.ndarray
        (H, W) float32 :math:`e^{-\tau(D)}` (green channel).
    """
    med = _medium(medium)
    a = np.asarray(_airlight(airlight), np.float64)
    max_distance_m = _max_distance(max_distance_m)
    dist = np.minimum(np.where(np.isfinite(render.distance_m), render.distance_m, max_distance_m),
                      max_distance_m)
    from fogsim.physics.fog import Fog

    if isinstance(med, Fog):
        tau = med.sigma_t_per_m * dist
    else:
        h, w = dist.shape
        dirs, _ = render.pose.pixel_rays(render.intrinsics, w, h)
        tau = np.asarray(med.optical_depth_along(np.asarray(render.pose.position_m), dirs, dist))
    t = np.exp(-tau[..., None] * np.asarray(_rgb_ratios(med)))
    foggy = render.rgb_linear * t + a * (1.0 - t)
    return foggy.astype(np.float32), t[..., 1].astype(np.float32)


def render_fog(splats: Splats, medium: Any, intrinsics: Intrinsics | None = None,
               pose: CameraPose | None = None, *, airlight: Any, width: int | None = None,
               height: int | None = None, background: ArrayLike | None = None,
               background_label: int = 23, method: str = "per_splat", max_distance_m: float = 1000.0,
               table_stride: int | None = None, table_depths: int = 64,
               near_m: float = NEAR_M) -> SplatRender:
    """Render splats in fog: the clear view and the foggy one from one compositing pass.

    Parameters
    ----------
    splats : Splats
    medium : FogMedium or dict
        Any fog medium (:class:`~fogsim.physics.fog.Fog`,
        :class:`~fogsim.physics.heterogeneous.ExponentialHeightFog`,
        :class:`~fogsim.physics.field.FogField`, ...) or its :meth:`stated` record.
    intrinsics, pose, width, height, background, background_label :
        As :func:`fogsim.splat.render.render_splats` (the background is the linear sky radiance).
    airlight : float or RGB triple
        Linear airlight :math:`A` (radiance of infinitely deep fog, in the splats' units).
    method : {"per_splat", "exact", "screen_space"}
        ``"per_splat"`` (default): one transmittance per splat, to its centre, folded into its
        colour (:func:`splat_fog_colors`; 3DGS gives each splat one depth), composited exactly;
        within 1-2 codes of 8-bit sRGB of ``"exact"`` on the procedural street at 1024 x 512 and
        what a CUDA rasteriser draws (:mod:`fogsim.splat.gsplat_backend`). ``"exact"``: the
        reference, the optical depth per pixel and splat, where the splat's density peaks on the
        pixel's ray (20-45 % dearer than the clear frame in height fog and 3-D fields against
        10-20 % per splat; docs/splatting.md#speed). ``"screen_space"``: the blend on the
        expected distance (an approximation, for comparison).
    max_distance_m : float
        ``screen_space``: the depth clamp (default 1000 m).
    table_stride, table_depths :
        Optical-depth table of non-homogeneous media (:func:`fog_terms`).
    near_m : float
        Near plane (:func:`fogsim.splat.render.render_splats`).

    Returns
    -------
    SplatRender
        With :attr:`~SplatRender.foggy_rgb_linear` and :attr:`~SplatRender.transmittance`.

    Examples
    --------
    One opaque disc 50 m ahead in fog of MOR 50 m, background = airlight: Koschmieder,
    :math:`I = C t + A (1 - t)` with :math:`t = 0.05` on the clear pixel :math:`C`.

    >>> import numpy as np
    >>> from fogsim.physics import Fog
    >>> from fogsim.splat import Splats, render_fog, rgb_to_sh_dc
    >>> s = Splats([[50.0, -1.75, 1.5]], [[5.0, 5.0, 0.01]], [[0.7071, 0, 0.7071, 0]], [1.0],
    ...            rgb_to_sh_dc([[0.9, 0.1, 0.1]])[:, None, :], color_space="linear")
    >>> k = Intrinsics(fx=30.0, fy=30.0, cx=16.0, cy=8.0, width=33, height=17)
    >>> r = render_fog(s, Fog.from_mor(50.0), k, width=33, height=17, airlight=0.5, background=0.5)
    >>> c, i = r.rgb_linear[8, 16], r.foggy_rgb_linear[8, 16]
    >>> bool(np.allclose(i, 0.05 * c + 0.5 * 0.95, atol=1e-6))
    True
    """
    if method not in METHODS:
        raise FogsimInputError(f"method={method!r}: expected one of {', '.join(METHODS)}")
    intrinsics, pose, w, h = _camera(splats, intrinsics, pose, width, height)
    near_m = near_plane(near_m)
    med = _medium(medium)
    if method == "screen_space":
        max_distance_m = _max_distance(max_distance_m)  # before the render
        clear = render_splats(splats, intrinsics, pose, width=w, height=h, background=background,
                              background_label=background_label, near_m=near_m)
        foggy, t = fog_screen_space(clear, med, airlight, max_distance_m=max_distance_m)
        from dataclasses import replace

        return replace(clear, foggy_rgb_linear=foggy, transmittance=t)
    if method == "per_splat":
        # the background grid (its stride read by the kernel) is computed by render_splats,
        # with the optical depths to the splats, while it projects them (_per_splat_job)
        terms = FogTerms(kind=K.FOG_PER_SPLAT, ratios=_rgb_ratios(med), airlight=_airlight(airlight),
                         medium=med, stride=_angular_stride(intrinsics, BACKGROUND_RAD))
    else:
        terms = fog_terms(med, intrinsics, pose, w, h, airlight=airlight, table_stride=table_stride,
                          table_depths=table_depths)
    return render_splats(splats, intrinsics, pose, width=w, height=h, background=background,
                         background_label=background_label, fog=terms, near_m=near_m)


#: accumulated opacity from which a pixel shows splats, not the background (the threshold of the
#: median distance and the labels, :class:`~fogsim.splat.render.SplatRender`)
SPLAT_PIXEL_ALPHA = 0.5
#: long side (px) of the view :func:`estimate_splat_airlight` renders: the estimate is the
#: view's, not the output size's (the dark channel's window is 15 px)
AIRLIGHT_VIEW_PX = 1024
#: an estimated airlight with a channel below this linear value is refused as near black
MIN_ESTIMATED_AIRLIGHT = 0.01


@dataclass(frozen=True)
class SplatAirlight:
    """An airlight estimated from a view of the splats (:func:`estimate_splat_airlight`).

    Attributes
    ----------
    airlight_linear : numpy.ndarray
        (3,) float64 linear RGB airlight.
    view_px : tuple of int
        ``(width, height)`` of the view it was estimated in.
    pixel : tuple of int
        ``(row, col)`` of the view's pixel it was taken from.
    splat_pixels : int
        Pixels of the view that show splats (accumulated opacity >= :data:`SPLAT_PIXEL_ALPHA`).
    """

    airlight_linear: np.ndarray
    view_px: tuple[int, int]
    pixel: tuple[int, int]
    splat_pixels: int

    def record(self) -> dict:
        """The JSON record of the estimate (a manifest's ``airlight_estimate``)."""
        return {"method": "dark channel (fogsim.image.estimate_airlight_reference) of the splat "
                          "pixels", "view_px": list(self.view_px), "pixel_row_col": list(self.pixel),
                "splat_pixels": self.splat_pixels}


def estimate_splat_airlight(splats: Splats, intrinsics: Intrinsics | None = None,
                            pose: CameraPose | None = None, *, width: int | None = None,
                            height: int | None = None, near_m: float = NEAR_M) -> SplatAirlight:
    r"""The airlight of a scene without a sky model, estimated from a clear view of its splats
    alone (never from the background behind them).

    The camera is rescaled to a view of :data:`AIRLIGHT_VIEW_PX` px on its long side
    (:meth:`~fogsim.camera.intrinsics.Intrinsics.scaled`: the same field of view), so the
    estimate does not depend on the output size. Over a black background the view's colour is
    :math:`C(x) = \sum_i w_i c_i` with accumulated opacity :math:`\alpha(x) = \sum_i w_i`; the
    splats' own colour is :math:`S(x) = C(x)/\alpha(x)` where :math:`\alpha(x) \ge 0.5`
    (:data:`SPLAT_PIXEL_ALPHA`) and 0 elsewhere (a background pixel is never a candidate), and
    the airlight is the dark-channel estimate of :math:`S` (the Foggy Cityscapes estimator,
    :func:`fogsim.image.estimate_airlight_reference`, on the 8-bit sRGB encoding), decoded to
    linear.

    Returns
    -------
    SplatAirlight

    Raises
    ------
    FogsimInputError
        When no pixel shows splats, when the estimate falls on no splat pixel, or when a channel
        of the estimate is below :data:`MIN_ESTIMATED_AIRLIGHT` (near black: fog of that airlight
        would darken the frames, which no fog does); the airlight must then be given.
    """
    from dataclasses import replace

    from fogsim.image.airlight import estimate_airlight_reference
    from fogsim.physics.color import srgb_to_linear
    from fogsim.splat.render import encode_srgb8

    intrinsics, pose, w, h = _camera(splats, intrinsics, pose, width, height)
    f = AIRLIGHT_VIEW_PX / max(w, h)
    vw, vh = max(2, round(w * f)), max(2, round(h * f))
    k = replace(intrinsics.scaled(f), width=vw, height=vh)
    r = render_splats(splats, k, pose, width=vw, height=vh, background=0.0, near_m=near_m)
    mask = r.alpha >= SPLAT_PIXEL_ALPHA
    n = int(mask.sum())
    if n == 0:
        raise FogsimInputError("cannot estimate the airlight: the view shows no splats (no pixel "
                               f"with accumulated opacity >= {SPLAT_PIXEL_ALPHA:g})")
    own = np.where(mask[..., None], r.rgb_linear / np.maximum(r.alpha, SPLAT_PIXEL_ALPHA)[..., None], 0.0)
    est = estimate_airlight_reference(encode_srgb8(own))
    a = np.asarray(srgb_to_linear(np.asarray(est.value, np.float64)), np.float64)
    if not mask[est.row, est.col] or a.min() < MIN_ESTIMATED_AIRLIGHT:
        shown = ", ".join(f"{v:.3g}" for v in a)
        raise FogsimInputError(f"cannot estimate the airlight: the splats' estimate is near black in "
                               f"a channel (linear {shown}, below {MIN_ESTIMATED_AIRLIGHT:g}; "
                               "fog of it would darken the frames)")
    return SplatAirlight(a, (vw, vh), (int(est.row), int(est.col)), n)
