r"""The 2.5-D night and dense-fog image model (``docs/night_fog.md``): extra linear-light terms
added to the physical mode's composition.

.. math::

    I = s\,J\,t\,\rho + s\,A\,(1 - t) + \sum_p H_p\,(e^{-\beta d_{k(p)}} - s\,t_p)
        + \frac{1}{Y_w}\Big(\sum_k L_{a,k} + \sum_k G_k\Big) + \sum_k E_k\,K(\theta_k; \beta d_k),
    \qquad I \leftarrow (1 - b)\,I + b\,(I * \mathcal{G}_{\sigma(T)})

* :math:`J t + A(1 - t)`: the physical mode's composition in linear light (unchanged code,
  :func:`fogsim.image.compose.compose_fog` with ``output="linear"``);
* :math:`H_p`: the light of a lamp's head seen in pixel p (:func:`light_heads`), attenuated by
  the lamp's own distance :math:`d_k` instead of the pixel's depth (``light_heads``;
  :func:`light_heads_direct`); the heads also emit as isotropic point lights the part of that
  light the given lights do not already send toward the camera (:func:`head_light_sources`);
* :math:`L_{a,k}`: single-scattered airlight of each light (Sun et al. 2005 closed form, with the
  fog's HG phase by default; quadrature in the soft edge of spot lights;
  :func:`light_airlight_image`), in cd/m^2, divided by
  the exposure :math:`Y_w` (``white_nits``: the luminance that maps to linear 1.0);
* :math:`E_k K`: the heads' light scattered two or more times at small angles, the halo of the
  small-angle approximation (:mod:`fogsim.physics.multiple_scattering`; ``multiple_scattering``;
  :func:`forward_halo_image`), :math:`E_k` the head's irradiance at the camera (with the glow
  on, only what the head shows beyond its glowing light: :func:`halo_irradiance`);
* :math:`\rho`: the loss of the lights' illumination on its way to each surface,
  :math:`\sum_k I_k\cos\theta_k e^{-\beta d_k}/d_k^2 / \sum_k I_k\cos\theta_k/d_k^2` with normals
  estimated from the depth map (``surface="attenuate"``; ``"none"``: 1, only airlight), which
  assumes the clear image is lit by these lights;
* :math:`G_k`: the multiply-scattered glow around each visible light (APSF of Narasimhan and
  Nayar 2003; :func:`glow_image`);
* :math:`b, \sigma(T)`: the depth-dependent multiple-scattering blur (:func:`multiple_scattering_blur`);
* :math:`s`: the dimming of sun/sky light under a layer of optical thickness
  ``layer_optical_thickness`` (:func:`fogsim.physics.slab.slab_transmittance`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from fogsim.camera.intrinsics import Intrinsics
from fogsim.errors import FogsimInputError
from fogsim.image.lights import LightSource, pack_lights

SURFACE_MODES = ("none", "attenuate")
PHASES = ("isotropic", "hg")


#: Luminances accepted for ``white_nits`` / ``saturated_nits`` (cd/m^2): from below starlight to
#: above the sun's disc; outside, the image's scale overflows float32 (1e-200 gave black pixels).
NITS_RANGE = (1e-9, 1e12)


@dataclass(frozen=True)
class NightConfig:
    """The night and dense-fog terms of :func:`fogsim.image.fog_image` (``FogConfig.night``).

    Parameters
    ----------
    white_nits : float
        Exposure: the luminance (cd/m^2) that maps to linear 1.0 (10: a night exposure).
    detect_lights : bool
        Detect lights in the clear image (:func:`fogsim.image.light_detection.detect_lights`)
        when none are given.
    saturated_nits : float
        Assumed luminance of clipped pixels of a detected light.
    phase : {"hg", "isotropic"}
        Phase function of the light airlight: the fog's Henyey-Greenstein ``hg_g`` (default; the
        tabulated closed form :math:`G_g`, as fast as the isotropic one) or isotropic (Sun et al.
        closed form).
    surface : {"none", "attenuate"}
        Attenuation of the lights' illumination on the way to each surface (needs intrinsics
        and depth; normals are estimated from the depth map).
    glow, blur : bool
        The APSF glow around visible lights; the multiple-scattering blur. Off by default, as in
        ``NIGHT`` (``NightConfig()`` is ``NIGHT``'s model): against the path tracer both lowered
        the scores (``docs/night_fog.md``). With the glow on, the heads' halo keeps only the
        heads' light beyond the lights' own (:func:`halo_irradiance`): the glow already holds
        the lights' multiply-scattered light.
    layer_optical_thickness : float
        Vertical optical thickness of a fog layer above the scene; > 0 dims the ambient (sun and
        sky) terms J and A by the slab's delta-Eddington transmittance. 0: off.
    stride : int
        Coarse-grid spacing (pixels) of the light airlight (:func:`light_airlight_image`).
    light_heads : bool
        The lamps' heads seen in the clear image (:func:`light_heads`): attenuated by the lamp's
        distance, not the pixel's depth (a head is often smaller than a pixel, whose depth is then
        the background's), and emitting as isotropic point lights what the given lights do not
        already send toward the camera (:func:`head_light_sources`).
    multiple_scattering : bool
        The heads' light scattered two or more times at small angles: the halo of the
        small-angle approximation (:func:`forward_halo_image`).
    head_threshold : float
        Linear value (0..1 of the clear image) a head's pixel needs in its brightest channel (the
        detection threshold); clipped pixels (a code >= 254 in any channel) always qualify.
    head_size_m : float
        Largest size of a lamp head (m): a head's pixels lie within f * size / (2 distance) + 1
        pixels of the light's projection.
    halo_cut_rad : float
        Small-angle cut of the halo (:data:`fogsim.physics.multiple_scattering.HALO_CUT_RAD`).
    head_saturated_nits : float or None
        Luminance (cd/m^2) given to a head's clipped pixels (a code >= 254). None (default): they
        count at the display white, so the heads' light is a lower bound of what the image shows
        (a clipped lamp is brighter by an unknown factor; ``saturated_nits``, the detection's
        assumption, is 40x the procedural scenes' 5000 cd/m^2 lamp heads).
    """

    white_nits: float = 10.0
    detect_lights: bool = True
    saturated_nits: float = 2.0e5
    phase: str = "hg"
    surface: str = "none"
    glow: bool = False
    blur: bool = False
    layer_optical_thickness: float = 0.0
    stride: int = 16
    light_heads: bool = True
    multiple_scattering: bool = True
    head_threshold: float = 0.9
    head_size_m: float = 1.0
    halo_cut_rad: float = 0.5
    head_saturated_nits: float | None = None

    def __post_init__(self) -> None:
        for n in ("white_nits", "saturated_nits"):
            v = getattr(self, n)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and NITS_RANGE[0] <= v <= NITS_RANGE[1]):
                raise FogsimInputError(f"{n}={v!r}: expected a luminance in [{NITS_RANGE[0]:g}, "
                                       f"{NITS_RANGE[1]:g}] cd/m^2")
        if self.phase not in PHASES:
            raise FogsimInputError(f"phase={self.phase!r}: expected one of {', '.join(PHASES)}")
        if self.surface not in SURFACE_MODES:
            raise FogsimInputError(f"surface={self.surface!r}: expected one of {', '.join(SURFACE_MODES)}")
        t = self.layer_optical_thickness
        if not (isinstance(t, (int, float)) and math.isfinite(t) and t >= 0):
            raise FogsimInputError(f"layer_optical_thickness={t!r}: expected a value >= 0")
        if not (isinstance(self.stride, (int, np.integer)) and 2 <= self.stride <= 64):
            raise FogsimInputError(f"stride={self.stride!r}: expected an int in [2, 64]")
        if self.head_saturated_nits is not None and not (
                isinstance(self.head_saturated_nits, (int, float)) and self.head_saturated_nits > 0):
            raise FogsimInputError(f"head_saturated_nits={self.head_saturated_nits!r}: expected None or > 0 cd/m^2")
        for n, lo, hi in (("head_threshold", 0.0, math.inf), ("head_size_m", 0.0, math.inf),
                          ("halo_cut_rad", 0.0, 1.5)):
            v = getattr(self, n)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo < v <= hi):
                raise FogsimInputError(f"{n}={v!r}: expected a value in ({lo:g}, {hi:g}]")


#: Ray lengths of the coarse table: 64 log-spaced 0.25 m .. 4 km (ratio 1.17; plus infinity).
D_NODES = np.geomspace(0.25, 4000.0, 64)
#: The per-pixel near field of each light: angles (in coarse-grid spacings stride / f) from the
#: light's direction where the smoothstep blend from the exact per-pixel airlight (inside) to the
#: interpolated coarse table (outside) starts and ends.
NEAR_BLEND = (1.5, 5.0)
#: Default light culling of the coarse table: per coarse ray, lights whose sky airlight (an upper
#: bound of their airlight at every ray length) is below CULL_REL / K of all K lights' sum are
#: skipped, so the skipped sum is below CULL_REL of the ray's sky airlight in every channel.
CULL_REL = 1e-3
#: A point light's airlight at the table's ray lengths past which the rest of it is provably below
#: SAT_TOL of its sky value is set to the sky value (no evaluation).
SAT_TOL = 1e-5
#: The fewest Gauss-Legendre nodes on a segment of a spot's soft edge between two ray lengths of
#: the coarse table (``nodes`` per pi of xi' otherwise).
SEGMENT_NODES_MIN = 3
#: Edge cells of a spot: a coarse cell whose interpolation stencil (4 x 4 coarse rays) sees the
#: spot's largest cone weight along the rays (up to the cell's ray lengths) change by more than
#: this is evaluated per pixel for that spot (``docs/night_fog.md#fast-evaluation``).
EDGE_WEIGHT_STEP = 0.3
#: ... where the spot's share of the coarse ray's sky airlight (all lights) reaches this at a ray
#: of the stencil (a fainter spot's interpolation error is below this share of the pixel).
EDGE_SHARE = 0.02


def light_airlight_image(shape: tuple[int, int], intrinsics: Intrinsics, distance_m: np.ndarray,
                         lights: list[LightSource], beta: float, *, albedo: float = 1.0,
                         g: float = 0.0, stride: int = 16, method: str = "table",
                         nodes: int = 48, cull: float = CULL_REL) -> np.ndarray:
    r"""Single-scattered airlight of the lights at every pixel (cd/m^2, linear RGB).

    .. math:: L(p) = \sum_k L_{a}(\beta, \mathbf{s}_k, \omega_p, D_p)\, \mathbf{I}_k

    with :math:`L_a` of :mod:`fogsim.physics.point_airlight` (points: the tabulated closed form,
    F for ``g = 0``, :math:`G_g` otherwise; spots: the ray's pieces inside the cone, table where
    the weight is 1, Gauss-Legendre quadrature in the soft edge), :math:`\omega_p` the pixel's
    ray and :math:`D_p` its length (``inf`` for sky). ``method="table"`` evaluates the lights on
    every ``stride``-th ray at the log-spaced ray lengths :data:`D_NODES` the pixels around it
    need and interpolates (bicubic in the image, monotone cubic in log D), exactly per pixel near
    each light's direction and, for a spot, in the cells its cone's silhouette or footprint
    crosses (:data:`EDGE_WEIGHT_STEP`, :data:`EDGE_SHARE`), skipping lights below ``cull``
    (``docs/night_fog.md#fast-evaluation``: relative error against ``"exact"`` median < 3e-3,
    p99 < 2.5 %, worst < 5 %, measured 4.1 % isotropic and 2.6 % HG on street scenes, wherever
    the airlight exceeds 1e-40 cd/m^2); ``method="exact"``
    evaluates every pixel and light (the reference, slow: the closed form for ``g = 0``,
    quadrature over every piece otherwise).

    Parameters
    ----------
    shape : (H, W)
    intrinsics : Intrinsics
    distance_m : ndarray (H, W)
        Ray length per pixel (m; ``inf`` sky).
    lights : list of LightSource
        Camera frame.
    beta, albedo, g : float
        Extinction (1/m), single-scattering albedo, HG asymmetry (0: isotropic).
    stride : int
        Coarse-grid spacing in pixels.
    method : {"table", "exact"}
    nodes : int
        Gauss-Legendre nodes per pi of the ray's angle variable (quadrature; at least
        ``QUAD_NODES_MIN`` per piece).
    cull : float
        Relative culling threshold of the table (:data:`CULL_REL`; 0: off): the lights skipped on
        a coarse ray sum to less than ``cull`` of that ray's sky airlight in every channel.

    Returns
    -------
    ndarray (H, W, 3) float64
    """
    from fogsim.image import _night_kernels as nk
    from fogsim.physics.point_airlight import QUAD_NODES_MIN, gl_rules, phase_table

    h, w = int(shape[0]), int(shape[1])
    dist = np.ascontiguousarray(distance_m, dtype=np.float64)
    if dist.shape != (h, w):
        raise FogsimInputError(f"distance: shape {dist.shape} does not match the image {(h, w)}")
    if not lights or beta <= 0:
        return np.zeros((h, w, 3))
    if not (0.0 <= cull < 1.0):
        raise FogsimInputError(f"cull={cull!r}: expected a relative threshold in [0, 1)")
    if method not in ("table", "exact"):
        raise FogsimInputError(f"method={method!r}: expected 'table' or 'exact'")
    nk.compile_kernels()
    pk = pack_lights(lights)
    k = intrinsics
    fmean = 0.5 * (k.fx + k.fy)
    min_sin = math.sin(0.5 / max(k.fx, k.fy))  # half a pixel: the light's own ray
    n = int(nodes)
    rules = gl_rules(max(n, QUAD_NODES_MIN))
    dens = n / math.pi
    tab, sq = phase_table(g)
    rgb = pk["rgb"] * float(albedo)
    args = (pk["pos"], rgb, pk["axis"], pk["cos_outer"], pk["cos_inner"], float(g))
    if method == "exact":
        out = np.zeros((h, w, 3))
        boxes = np.tile(np.array([0, h, 0, w], np.int64), (len(lights), 1))
        # the closed form for g = 0 (weight-1 pieces), quadrature otherwise
        nk.near_field(tab, sq, g == 0.0, beta, k.fx, k.fy, k.cx, k.cy, float(k.pixel_origin), *args, boxes,
                      0.0, 0.0, False, min_sin, *rules, dens, min(QUAD_NODES_MIN, n), dist, out)
        return out
    s = int(stride)
    ny, nx = (h - 1) // s + 2, (w - 1) // s + 2
    delta = s / fmean  # the coarse grid's angular spacing
    g0, g1 = NEAR_BLEND[0] * delta, NEAR_BLEND[1] * delta
    table = np.zeros((ny, nx, 3, D_NODES.size + 1))
    nrange = np.empty((ny, nx, 2), np.int64)
    nk.node_ranges(dist, s, ny, nx, D_NODES, nrange)
    po = float(k.pixel_origin)
    flags = np.zeros((len(lights), ny - 1, nx - 1), np.uint8)
    if (pk["cos_outer"] > -1.0).any():  # spots: the cells their cone's edge crosses
        lo, hi = np.empty((ny - 1, nx - 1)), np.empty((ny - 1, nx - 1))
        nk.cell_spans(dist, s, lo, hi)
        reach = (D_NODES[1] / D_NODES[0]) ** 2  # the log-D cubic reads two nodes either side
        lo /= reach
        hi *= reach
        nk.edge_flags(tab, sq, beta, float(g), k.fx, k.fy, k.cx, k.cy, po, s, ny, nx, pk["pos"], rgb, pk["axis"],
                      pk["cos_outer"], pk["cos_inner"], g0, g1, min_sin, lo, hi, EDGE_WEIGHT_STEP, EDGE_SHARE,
                      np.empty((len(lights), ny, nx)), np.empty((ny, nx)), flags)
    nocull = flags.any(axis=(1, 2)).astype(np.uint8)
    nk.coarse_table(tab, sq, beta, k.fx, k.fy, k.cx, k.cy, po, s, ny, nx, *args,
                    D_NODES, g0, g1, min_sin, float(cull), SAT_TOL, *rules, dens, SEGMENT_NODES_MIN,
                    nocull, nrange, table)
    out = np.empty((h, w, 3))
    nk.interpolate(table, s, D_NODES, dist, nrange, out)
    if nocull.any():
        ci, cj, lid = np.nonzero(flags.transpose(1, 2, 0))  # by cell, then light
        cell = ci * (nx - 1) + cj
        first, start = np.unique(cell, return_index=True)
        cells = np.stack([first // (nx - 1), first % (nx - 1)], axis=1).astype(np.int64)
        ptr = np.append(start, cell.size).astype(np.int64)
        nk.edge_cells(tab, sq, beta, k.fx, k.fy, k.cx, k.cy, po, s, ny, nx, *args, D_NODES, g0, g1, min_sin,
                      *rules, dens, min(QUAD_NODES_MIN, n), nrange, table, cells, ptr, lid.astype(np.int64),
                      dist, out)
    boxes = _near_boxes(pk["pos"], k, h, w, g1, s)
    nk.near_field(tab, sq, True, beta, k.fx, k.fy, k.cx, k.cy, float(k.pixel_origin), *args, boxes, g0, g1,
                  True, min_sin, *rules, dens, min(QUAD_NODES_MIN, n), dist, out)
    return out


def _near_boxes(pos: np.ndarray, k: Intrinsics, h: int, w: int, gam: float, stride: int) -> np.ndarray:
    """Pixel boxes (r0, r1, c0, c1) holding every pixel whose ray is within ``gam`` of each light's
    direction: the cells around the coarse rays (every ``stride``-th pixel) within
    ``gam + stride / min(fx, fy)`` of it (a pixel is closer than that margin, half a cell's
    diagonal, to a corner of its cell), for a light anywhere (also outside the image or behind
    the camera: the cone of rays of a wide-angle image can reach it); (0, 0, 0, 0): none."""
    ny, nx = (h - 1) // stride + 2, (w - 1) // stride + 2
    xv = (np.arange(nx) * stride + k.pixel_origin - k.cx) / k.fx
    yv = (np.arange(ny) * stride + k.pixel_origin - k.cy) / k.fy
    o = np.stack(np.broadcast_arrays(xv[None, :], yv[:, None], 1.0), axis=-1)
    o /= np.linalg.norm(o, axis=-1, keepdims=True)
    cosang = o @ (pos / np.linalg.norm(pos, axis=1, keepdims=True)).T  # (ny, nx, K)
    near = cosang > math.cos(min(gam + stride / min(k.fx, k.fy), math.pi))
    boxes = np.zeros((pos.shape[0], 4), np.int64)
    for i in range(pos.shape[0]):
        rows = np.flatnonzero(near[:, :, i].any(axis=1))
        cols = np.flatnonzero(near[:, :, i].any(axis=0))
        if rows.size:  # the cells on either side of the first and the last such ray
            boxes[i] = (max(0, (rows[0] - 1) * stride), min(h, (rows[-1] + 1) * stride + 1),
                        max(0, (cols[0] - 1) * stride), min(w, (cols[-1] + 1) * stride + 1))
    return boxes


def normals_from_depth(distance_m: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Unit surface normals (H, W, 3), camera frame, facing the camera, from the cross product of
    the back-projected points' image-space differences (central differences; sky and edges get
    the normal facing the camera)."""
    h, w = distance_m.shape
    from fogsim.camera.geometry import ray_directions

    dirs = ray_directions((h, w), intrinsics)
    d = np.where(np.isfinite(distance_m), distance_m, 0.0)
    p = dirs * d[..., None]
    du = np.zeros_like(p)
    dv = np.zeros_like(p)
    du[:, 1:-1] = p[:, 2:] - p[:, :-2]
    dv[1:-1] = p[2:] - p[:-2]
    n = np.cross(du, dv)
    nn = np.linalg.norm(n, axis=-1, keepdims=True)
    ok = (nn[..., 0] > 0) & np.isfinite(distance_m)
    n = np.where(ok[..., None], n / np.where(nn > 0, nn, 1.0), -dirs)
    flip = np.sum(n * dirs, axis=-1) > 0
    n[flip] *= -1.0
    return np.ascontiguousarray(n)


def surface_attenuation(distance_m: np.ndarray, intrinsics: Intrinsics, lights: list[LightSource],
                        beta: float, normals: np.ndarray | None = None) -> np.ndarray:
    r"""Fraction of the lights' clear-air illumination that reaches each surface point in fog,

    .. math:: \rho = \frac{\sum_k I_k(\psi_k)\cos\theta_k\, e^{-\beta d_k}/d_k^2}
                         {\sum_k I_k(\psi_k)\cos\theta_k / d_k^2}

    (direct irradiance :math:`E = I e^{-\beta d}\cos\theta/d^2`; the surface radiance then
    travels to the camera with the composition's :math:`t`). Normals from
    :func:`normals_from_depth` unless given; 1 where no light reaches the point.
    """
    from fogsim.image import _night_kernels as nk

    nk.compile_kernels()
    dist = np.ascontiguousarray(distance_m, dtype=np.float64)
    nrm = normals_from_depth(dist, intrinsics) if normals is None else np.ascontiguousarray(normals)
    pk = pack_lights(lights)
    out = np.ones(dist.shape)
    k = intrinsics
    nk.surface_ratio(k.fx, k.fy, k.cx, k.cy, float(k.pixel_origin), pk["pos"], pk["rgb"], pk["axis"],
                     pk["cos_outer"], pk["cos_inner"], float(beta), dist, nrm, out)
    return out


def _toward_camera(li: LightSource) -> float:
    """Fraction of the on-axis intensity a light sends toward the camera (its spot profile)."""
    from fogsim.physics.point_airlight import cone_cosines

    co, ci = cone_cosines(li.cone_half_angle_rad, li.falloff_rad)
    if co <= -1.0:
        return 1.0
    p = -np.asarray(li.position_m)
    cp = float(np.dot(p / np.linalg.norm(p), li.direction))
    from fogsim.image import _night_kernels as nk

    return float(nk._pa_cone(cp, co, ci))  # the kernels' one cone profile (plain or compiled)


@dataclass(frozen=True)
class LightHeads:
    r"""The lamps' heads in a clear image (:func:`light_heads`), stored per head pixel.

    Attributes
    ----------
    shape : (H, W)
    rows, cols : ndarray (N,) int64
        The head pixels.
    owner : ndarray (N,) int64
        Index (into the lights) of the light whose head each pixel shows.
    radiance_px : ndarray (N, 3)
        Light of the head in each pixel, :math:`H_p = \max(J_p - b_k, 0)` (the image's linear units).
    background : ndarray (K, 3)
        :math:`b_k`: the median of the head's surroundings (what its pixels would show without it).
    irradiance : ndarray (K, 3)
        :math:`E_k = \sum_p H_p \Omega_p` (image units times sr): the head's irradiance at the
        camera; its intensity toward the camera is :math:`E_k d_k^2`. 0 for a light without a head.
    distance_m : ndarray (K,)
        The lights' distances :math:`d_k` (0 for a light behind the camera).
    """

    shape: tuple[int, int]
    rows: np.ndarray
    cols: np.ndarray
    owner: np.ndarray
    radiance_px: np.ndarray
    background: np.ndarray
    irradiance: np.ndarray
    distance_m: np.ndarray

    @property
    def radiance(self) -> np.ndarray:
        """:math:`H` as an image (H, W, 3), 0 off the heads."""
        out = np.zeros((*self.shape, 3))
        out[self.rows, self.cols] = self.radiance_px
        return out

    @property
    def owner_map(self) -> np.ndarray:
        """The owner of each pixel as an image (H, W) int64, -1 off the heads."""
        out = np.full(self.shape, -1, np.int64)
        out[self.rows, self.cols] = self.owner
        return out


def pixel_solid_angles(shape: tuple[int, int], intrinsics: Intrinsics, rows: np.ndarray | None = None,
                       cols: np.ndarray | None = None) -> np.ndarray:
    r"""Solid angle of each pixel (H, W), :math:`\Omega = \cos^3\theta / (f_x f_y)`; with ``rows``
    and ``cols``, of those pixels only (N,)."""
    k = intrinsics
    if rows is not None:
        xn = (np.asarray(cols) + k.pixel_origin - k.cx) / k.fx
        yn = (np.asarray(rows) + k.pixel_origin - k.cy) / k.fy
        return 1.0 / (k.fx * k.fy) / (1.0 + xn ** 2 + yn ** 2) ** 1.5
    h, w = int(shape[0]), int(shape[1])
    xn = (np.arange(w) + k.pixel_origin - k.cx) / k.fx
    yn = (np.arange(h) + k.pixel_origin - k.cy) / k.fy
    return 1.0 / (k.fx * k.fy) / (1.0 + xn[None, :] ** 2 + yn[:, None] ** 2) ** 1.5


def light_heads(clear: np.ndarray, distance_m: np.ndarray, intrinsics: Intrinsics,
                lights: list[LightSource], *, threshold: float = 0.9, head_size_m: float = 1.0,
                saturated_linear: float | None = None) -> LightHeads:
    r"""Find each light's head in the clear image: the pixels that show the lamp itself.

    For light k in front of the camera at distance :math:`d_k`: it is hidden when the depth map
    puts a surface in front of it (:math:`D_p < 0.9\,d_k - 0.5` m) at the pixel holding its
    projection; otherwise its head is the 8-connected set of bright pixels (brightest channel >=
    ``threshold``, or clipped in the 8-bit input: a red or green lamp's luminance may never reach
    the threshold), not in front of it by the depth map and within :math:`f\,s/(2 d_k) + 1` pixels of its
    projection (:math:`s` = ``head_size_m``: the head's radius and one pixel of mixed border),
    grown from the one nearest to the projection. A head smaller than a pixel leaves the pixel the
    background's depth, which passes. A pixel reached from several lights belongs to the one whose
    projection is nearest. The head's light is what the pixel shows above its surroundings,
    :math:`H_p = \max(J_p - b_k, 0)` with :math:`b_k` the median of the head's 8-neighbours that
    are not bright, and its irradiance at the camera
    :math:`E_k = \sum_p H_p\,\Omega_p` (:func:`pixel_solid_angles`), i.e. the intensity
    :math:`E_k d_k^2` toward the camera that :func:`fogsim.image.light_detection.detect_lights`
    measures.

    Parameters
    ----------
    clear : ndarray (H, W, 3)
        The clear image: linear light (float, any units) or 8-bit sRGB (uint8: decoded where it is
        read, around the lights; clipped pixels, a code >= 254, carry ``saturated_linear``).
    distance_m : ndarray (H, W)
        Ray length per pixel (m; ``inf`` sky).
    intrinsics : Intrinsics
    lights : list of LightSource
        Camera frame.
    threshold : float
        Value a head's pixel needs in its brightest channel, in the linear units of ``clear``
        (uint8 input: of its decoded linear light; its clipped pixels qualify at any threshold).
    head_size_m : float
        Largest size of a head (m).
    saturated_linear : float, optional
        For uint8 input: the linear luminance given to clipped pixels (their chromaticity kept), as
        ``detect_lights`` assumes (``saturated_nits / white_nits``); default: left at 1.

    Returns
    -------
    LightHeads
    """
    from fogsim.image import _night_kernels as nk

    h, w = clear.shape[:2]
    dist = np.ascontiguousarray(distance_m, np.float64)
    if dist.shape != (h, w):
        raise FogsimInputError(f"distance: shape {dist.shape} does not match the image {(h, w)}")
    if not (threshold > 0 and head_size_m > 0):
        raise FogsimInputError(f"threshold={threshold!r}, head_size_m={head_size_m!r}: expected > 0")
    nkl = len(lights)
    k = intrinsics
    u = np.zeros(nkl)
    v = np.zeros(nkl)
    dk = np.zeros(nkl)
    rmax = np.zeros(nkl)
    for i, li in enumerate(lights):
        x, y, z = li.position_m
        if z <= 1e-9:
            continue
        d = math.sqrt(x * x + y * y + z * z)
        u[i] = k.fx * x / z + k.cx - k.pixel_origin
        v[i] = k.fy * y / z + k.cy - k.pixel_origin
        dk[i] = d
        rmax[i] = 0.5 * max(k.fx, k.fy) * head_size_m / d + 1.0
    empty = LightHeads((h, w), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64),
                       np.zeros((0, 3)), np.zeros((nkl, 3)), np.zeros((nkl, 3)), dk)
    if nkl == 0:
        return empty
    if clear.dtype == np.uint8:
        img, clip = _decode_boxes(clear, u, v, dk, rmax, saturated_linear)
    else:
        img = np.ascontiguousarray(clear, np.float64)
        clip = np.zeros((h, w), np.uint8)  # linear light: nothing is known to be clipped
    owner = np.zeros((h, w), np.int64)  # k + 1; calloc'd: only the lights' surroundings are touched
    best = np.zeros((h, w))
    stamp = np.zeros((h, w), np.int64)
    bg = np.zeros((nkl, 3))
    nk.compile_kernels()
    nk.head_components(img, clip, dist, u, v, dk, rmax, float(threshold), owner, best, stamp, bg)
    rows, cols = _box_nonzero(owner, u, v, dk, rmax)
    if rows.size == 0:
        return LightHeads((h, w), rows, cols, rows.copy(), np.zeros((0, 3)), bg, np.zeros((nkl, 3)), dk)
    o = owner[rows, cols] - 1
    hp = np.maximum(img[rows, cols] - bg[o], 0.0)
    om = pixel_solid_angles((h, w), k, rows, cols)
    irr = np.zeros((nkl, 3))
    for c in range(3):
        irr[:, c] = np.bincount(o, weights=hp[:, c] * om, minlength=nkl)
    return LightHeads((h, w), rows, cols, o, hp, bg, irr, dk)


def _boxes(h: int, w: int, u: np.ndarray, v: np.ndarray, dk: np.ndarray, rmax: np.ndarray, pad: int):
    for i in range(u.size):
        if not (dk[i] > 0):
            continue
        r0, r1 = max(0, math.floor(v[i] - rmax[i]) - pad), min(h, math.ceil(v[i] + rmax[i]) + pad + 1)
        c0, c1 = max(0, math.floor(u[i] - rmax[i]) - pad), min(w, math.ceil(u[i] + rmax[i]) + pad + 1)
        if r0 < r1 and c0 < c1:
            yield r0, r1, c0, c1


def _decode_boxes(img8: np.ndarray, u, v, dk, rmax,
                  saturated_linear: float | None) -> tuple[np.ndarray, np.ndarray]:
    """The 8-bit image decoded to linear light around the lights only (zeros elsewhere), clipped
    pixels at ``saturated_linear`` (their chromaticity kept); and the clipped pixels (a code >= 254
    in any channel) as an (H, W) uint8 mask, also only around the lights."""
    from fogsim.physics.color import REC709_LUMINANCE_WEIGHTS as wl
    from fogsim.physics.color import srgb_uint8_to_linear_lut

    lut = srgb_uint8_to_linear_lut()
    h, w = img8.shape[:2]
    out = np.zeros((h, w, 3))
    clip = np.zeros((h, w), np.uint8)
    for r0, r1, c0, c1 in _boxes(h, w, u, v, dk, rmax, 1):
        blk = lut[img8[r0:r1, c0:c1]].astype(np.float64)
        sat = (img8[r0:r1, c0:c1] >= 254).any(axis=2)
        clip[r0:r1, c0:c1] = sat
        if saturated_linear is not None and sat.any():
            y = blk[sat] @ np.asarray(wl)
            blk[sat] *= (float(saturated_linear) / np.maximum(y, 1e-6))[:, None]
        out[r0:r1, c0:c1] = blk
    return out, clip


def _box_nonzero(owner: np.ndarray, u, v, dk, rmax) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the owned pixels, looking only inside the lights' boxes."""
    h, w = owner.shape
    idx = [np.flatnonzero(owner[r0:r1, c0:c1]) for r0, r1, c0, c1 in _boxes(h, w, u, v, dk, rmax, 0)]
    boxes = list(_boxes(h, w, u, v, dk, rmax, 0))
    lin = [(i // (c1 - c0) + r0) * w + (i % (c1 - c0) + c0) for i, (r0, r1, c0, c1) in zip(idx, boxes)]
    if not lin:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    q = np.unique(np.concatenate(lin)).astype(np.int64)
    return q // w, q % w


def light_heads_direct(heads: LightHeads, t: np.ndarray, beta: float, *,
                       displayed: np.ndarray | None = None, ambient_scale: float = 1.0,
                       out: np.ndarray | None = None) -> np.ndarray:
    r"""The correction that attenuates each head's pixels by the lamp's own distance:

    .. math:: \Delta I_p = H_p\, e^{-\beta d_{k(p)}} - s\,\max(J'_p - b_{k(p)}, 0)\, t_p

    to add to a composition that holds :math:`s J' t` (``displayed`` :math:`J'`: the clear image the
    composition used, (H, W, 3) or its values at the head pixels (N, 3), e.g. clipped at 1;
    default the heads' own source, :math:`J' - b = H`; :math:`s` = ``ambient_scale``, the layer
    dimming of :func:`apply_night`). With it the head's pixels hold
    :math:`s\,b_k t_p + H_p e^{-\beta d_k}`: the background behind it at the pixel's depth, the
    head at its own (Beer-Lambert along the lamp's own line of sight).

    Parameters
    ----------
    heads : LightHeads
    t : ndarray (H, W) or (H, W, 3)
        The composition's transmittance (of the pixels' depths).
    beta : float
        Extinction (1/m).
    displayed : ndarray (H, W, 3) or (N, 3), optional
    ambient_scale : float
    out : ndarray (H, W, 3), optional
        Added to in place and returned.

    Returns
    -------
    ndarray (H, W, 3)
        The correction, in the units of the heads' image (non-zero only at the head pixels).
    """
    if out is None:
        out = np.zeros((*heads.shape, 3))
    if heads.rows.size == 0:
        return out
    r, c, o = heads.rows, heads.cols, heads.owner
    tt = np.asarray(t)
    tp = tt[r, c] if tt.ndim == 3 else tt[r, c][:, None]
    if displayed is None:
        hd = heads.radiance_px
    else:
        dsp = np.asarray(displayed, np.float64)
        dsp = dsp[r, c] if dsp.ndim == 3 else dsp
        hd = np.maximum(dsp - heads.background[o], 0.0)
    att = np.exp(-float(beta) * heads.distance_m[o])[:, None]
    out[r, c] += heads.radiance_px * att - float(ambient_scale) * hd * tp
    return out


def _head_extra(heads: LightHeads, lights: list[LightSource], nits_per_unit: float) -> dict[int, np.ndarray]:
    """Light index -> the intensity (RGB, cd) its head sends toward the camera beyond the light."""
    extra = {}
    for i, li in enumerate(lights):
        e, d = heads.irradiance[i], heads.distance_m[i]
        if not (d > 0) or not (e > 0).any():
            continue
        toward = _toward_camera(li) if li.kind == "spot" else 1.0
        x = np.maximum(e * d * d * float(nits_per_unit) - toward * np.asarray(li.intensity_cd), 0.0)
        if (x > 0).any():
            extra[i] = x
    return extra


def head_light_sources(heads: LightHeads, lights: list[LightSource], *,
                       nits_per_unit: float = 1.0) -> list[LightSource]:
    r"""The heads as isotropic point lights: at light k's position, with the intensity the head
    sends toward the camera beyond what light k already does,

    .. math:: I'_k = \max\!\big(E_k d_k^2\, Y - I_k(\psi_{cam}),\ 0\big)

    per channel (:math:`Y` = ``nits_per_unit``, the luminance of the image's linear 1.0;
    :math:`I_k(\psi_{cam})` the spot's intensity toward the camera, its full intensity for a point
    light). A detected light is its head (:math:`I' \approx 0`); a street lamp's downward spot
    sends nothing toward the camera, so its head adds its own light. **Assumption**: the head
    emits isotropically what the camera sees of it.

    Parameters
    ----------
    heads : LightHeads
        Of ``lights`` (:func:`light_heads`).
    lights : list of LightSource
    nits_per_unit : float
        Luminance (cd/m^2) of the heads' image's linear 1.0 (``white_nits``; 1 for an image in
        cd/m^2).

    Returns
    -------
    list of LightSource
        Point lights in cd, one per light whose head shows more than the light sends.
    """
    return [LightSource(lights[i].position_m, tuple(float(c) for c in x), name=f"head of {lights[i].name}")
            for i, x in _head_extra(heads, lights, nits_per_unit).items()]


def lights_with_heads(heads: LightHeads, lights: list[LightSource], *,
                      nits_per_unit: float = 1.0) -> list[LightSource]:
    """The lights for the airlight with their heads (:func:`head_light_sources`): a point light's
    head joins the light itself (same position, both isotropic: one evaluation instead of two), a
    spot's head is an extra isotropic point light."""
    import dataclasses

    extra = _head_extra(heads, lights, nits_per_unit)
    out, add = [], []
    for i, li in enumerate(lights):
        if i not in extra:
            out.append(li)
        elif li.kind == "point":
            out.append(dataclasses.replace(li, intensity_cd=tuple(float(a + b) for a, b in zip(li.intensity_cd,
                                                                                                 extra[i]))))
        else:
            out.append(li)
            add.append(LightSource(li.position_m, tuple(float(c) for c in extra[i]), name=f"head of {li.name}"))
    return out + add


def forward_halo_image(shape: tuple[int, int], intrinsics: Intrinsics, positions_m: np.ndarray,
                       irradiance: np.ndarray, beta: float, *, g: float = 0.87, albedo: float = 1.0,
                       cut_rad: float | None = None, downsample: int = 4,
                       out: np.ndarray | None = None) -> np.ndarray:
    r"""The small-angle multiple-scattering halo (orders >= 2) of point sources seen through the fog,

    .. math:: L(p) = \sum_k \mathbf{E}_k\, K(\theta_{p,k};\ \beta d_k)

    with :math:`\mathbf{E}_k` the source's unscattered-equivalent irradiance at the camera
    (:math:`I/d^2`; a head's :attr:`LightHeads.irradiance`), :math:`\theta_{p,k}` the angle between
    pixel p's ray and the source's direction and :math:`K` the SAA halo
    (:func:`fogsim.physics.multiple_scattering.forward_halo_profile`, 1/sr; its integral, the
    energy of the halo, is :func:`~fogsim.physics.multiple_scattering.forward_halo_fraction` of
    :math:`\mathbf{E}_k`, below the two-or-more-scatterings probability). The profiles come from the
    cached table (:func:`~fogsim.physics.multiple_scattering.halo_profiles`, geometric in T), are
    splatted on a grid ``downsample`` times coarser (the glow's kernel) and resized bilinearly.
    Source: the small-angle approximation of radiative transfer (Dolin 1964; Wells 1973; Zege,
    Ivanov & Katsev 1991), module :mod:`fogsim.physics.multiple_scattering`.

    Parameters
    ----------
    shape : (H, W)
    intrinsics : Intrinsics
    positions_m : ndarray (K, 3)
        Sources in the camera frame (m); those behind the camera or with zero irradiance are skipped.
    irradiance : ndarray (K, 3)
        :math:`\mathbf{E}_k` (any radiance unit times sr, e.g. cd/m^2 sr = lux, or the image's
        linear units times sr).
    beta : float
        Extinction (1/m); the optical distance is :math:`\beta d_k`.
    g, albedo : float
        HG asymmetry (0 < g < 1), single-scattering albedo.
    cut_rad : float, optional
        Small-angle cut (:data:`~fogsim.physics.multiple_scattering.HALO_CUT_RAD`).
    downsample : int
        Coarse-grid factor of the splat (1: every pixel exactly).
    out : ndarray (H, W, 3), optional
        Added to in place and returned.

    Returns
    -------
    ndarray (H, W, 3)
        The halo's radiance in the units of ``irradiance`` per sr (float32 unless ``out``).
    """
    from fogsim.image import _night_kernels as nk
    from fogsim.physics.multiple_scattering import (
        HALO_CHORD_NODES,
        HALO_CUT_RAD,
        halo_profiles,
    )

    h, w = int(shape[0]), int(shape[1])
    if out is None:
        out = np.zeros((h, w, 3), np.float32)
    elif out.shape != (h, w, 3):
        raise FogsimInputError(f"out: shape {out.shape}; expected {(h, w, 3)}")
    pos = np.asarray(positions_m, np.float64).reshape(-1, 3)
    irr = np.asarray(irradiance, np.float64).reshape(-1, 3)
    if beta <= 0 or pos.shape[0] == 0:
        return out
    d = np.linalg.norm(pos, axis=1)
    keep = (pos[:, 2] > 0) & (d > 0) & (irr > 0).any(axis=1)
    if not keep.any():
        return out
    pos, irr, d = pos[keep], irr[keep], d[keep]
    prof = halo_profiles(beta * d, g, HALO_CUT_RAD if cut_rad is None else cut_rad, albedo)
    nk.compile_kernels()
    k = intrinsics
    ds = max(1, int(downsample))
    hs, ws = (h + ds - 1) // ds, (w + ds - 1) // ds
    ks = k.scaled(1.0 / ds) if ds > 1 else k
    small = np.empty((hs, ws, 3), np.float32)
    nk.glow_splat(ks.fx, ks.fy, ks.cx, ks.cy, float(ks.pixel_origin), pos / d[:, None], irr, prof,
                  (HALO_CHORD_NODES - 1) / 2.0, small)
    if ds == 1:
        out += small.astype(out.dtype)
        return out
    ty = [a[None, :h] for a in _linear_taps(hs, hs * ds)]
    tx = [a[None, :w] for a in _linear_taps(ws, ws * ds)]
    nk.upsample_add(small[None], *ty, *tx, out)
    return out


#: APSF profiles of the glow: log-spaced optical thicknesses T_i = APSF_T_MIN * GLOW_T_RATIO^i
#: (linear interpolation between two nodes: <= 0.4 % of the peak, tested), each tabulated on
#: GLOW_CHORD_NODES uniform chord lengths 2 sin(theta / 2) in [0, 2]; computed when first needed
#: and kept for the process (per q).
GLOW_T_RATIO = 1.02
GLOW_CHORD_NODES = 4097
_APSF_NODES: dict[tuple[float, int], np.ndarray] = {}


def _apsf_profiles(Ts: np.ndarray, q: float) -> np.ndarray:
    """(K, GLOW_CHORD_NODES) float32 APSF profiles at the thicknesses Ts, linear in log T between
    the cached nodes."""
    from fogsim.physics.apsf import APSF_T_MIN, apsf

    x = np.log(np.maximum(Ts, APSF_T_MIN) / APSF_T_MIN) / math.log(GLOW_T_RATIO)
    i0 = np.floor(x).astype(np.int64)
    f = (x - i0).astype(np.float32)
    need = sorted({int(i) for i in np.concatenate([i0, i0 + 1])} - {i for (qq, i) in _APSF_NODES if qq == q})
    if need:
        th = 2.0 * np.arcsin(np.linspace(0.0, 1.0, GLOW_CHORD_NODES))
        prof = apsf(th, APSF_T_MIN * GLOW_T_RATIO ** np.asarray(need, np.float64), q).astype(np.float32)
        for i, row in zip(need, prof):
            _APSF_NODES[(q, i)] = row
    return np.stack([(1.0 - fk) * _APSF_NODES[(q, int(ik))] + fk * _APSF_NODES[(q, int(ik) + 1)]
                     for ik, fk in zip(i0, f)])


def _glow_sources(shape: tuple[int, int], k: Intrinsics, distance_m: np.ndarray, lights: list[LightSource],
                  beta: float, albedo: float) -> list[tuple[int, np.ndarray, np.ndarray, float]]:
    r"""The lights that get a glow (:func:`glow_image`): (index, position, amplitude
    :math:`\mathbf{I}_k(\psi_k) m(T_k) / D_k^2` (RGB), :math:`T_k`) of each light in front of the
    camera, inside the image, not behind the surface at its pixel and sending light toward
    the camera."""
    from fogsim.physics.apsf import multiple_scatter_fraction

    h, w = int(shape[0]), int(shape[1])
    out = []
    for i, li in enumerate(lights):
        p = np.asarray(li.position_m, np.float64)
        dsv = float(np.linalg.norm(p))
        if p[2] <= 0:
            continue
        u = k.fx * p[0] / p[2] + k.cx - k.pixel_origin
        v = k.fy * p[1] / p[2] + k.cy - k.pixel_origin
        if not (0 <= u <= w - 1 and 0 <= v <= h - 1):
            continue
        if distance_m[int(round(v)), int(round(u))] < 0.95 * dsv:
            continue  # behind a surface
        T = beta * dsv
        amp = float(multiple_scatter_fraction(T, albedo)) * _toward_camera(li) / (dsv * dsv)
        if amp <= 0:
            continue
        out.append((i, p, amp * np.asarray(li.intensity_cd, np.float64), T))
    return out


def glow_image(shape: tuple[int, int], intrinsics: Intrinsics, distance_m: np.ndarray,
               lights: list[LightSource], beta: float, *, albedo: float = 1.0, q: float = 0.87,
               downsample: int = 4, out: np.ndarray | None = None) -> np.ndarray:
    r"""Multiply-scattered glow around each visible light (cd/m^2, linear RGB, float32), splatted
    at its pixel:

    .. math:: G_k(\theta) = \frac{\mathbf{I}_k(\psi_k)}{D_k^2}\, m(T_k)\, P_{T_k}(\theta),
              \qquad T_k = \beta D_k

    with the normalised APSF :math:`P_T` (:func:`fogsim.physics.apsf.apsf`, 1/sr) at the angle
    :math:`\theta` between a pixel's ray and the light's direction, and the multiply-scattered
    fraction :math:`m(T) = e^{-T}(e^{\varpi T} - 1 - \varpi T)`
    (:func:`fogsim.physics.apsf.multiple_scatter_fraction`; the once-scattered part is in the
    light airlight). A light is visible when it is in front of the camera, inside the image and
    not behind the surface at its pixel. The profiles are interpolated between cached thickness
    nodes (:data:`GLOW_T_RATIO`); all lights are splatted in one kernel on a grid ``downsample``
    times coarser, then resized (bilinear). With ``out`` (H, W, 3), the glow is added to it and
    ``out`` returned.
    """
    from fogsim.image import _night_kernels as nk

    h, w = int(shape[0]), int(shape[1])
    if out is None:
        out = np.zeros((h, w, 3), np.float32)
    elif out.shape != (h, w, 3):
        raise FogsimInputError(f"out: shape {out.shape}; expected {(h, w, 3)}")
    if not lights or beta <= 0:
        return out
    k = intrinsics
    src = _glow_sources((h, w), k, distance_m, lights, beta, albedo)
    if not src:
        return out
    dirs = [p / np.linalg.norm(p) for _, p, _, _ in src]
    amps = [a for _, _, a, _ in src]
    Ts = [T for _, _, _, T in src]
    nk.compile_kernels()
    ds = max(1, int(downsample))
    hs, ws = (h + ds - 1) // ds, (w + ds - 1) // ds
    ks = k.scaled(1.0 / ds) if ds > 1 else k
    small = np.empty((hs, ws, 3), np.float32)
    prof = _apsf_profiles(np.asarray(Ts), float(q))
    nk.glow_splat(ks.fx, ks.fy, ks.cx, ks.cy, float(ks.pixel_origin), np.asarray(dirs), np.asarray(amps),
                  prof, (GLOW_CHORD_NODES - 1) / 2.0, small)
    # bilinear, as cv2.resize of the (ws ds, hs ds) image cropped to (w, h)
    ty = [a[None, :h] for a in _linear_taps(hs, hs * ds)]
    tx = [a[None, :w] for a in _linear_taps(ws, ws * ds)]
    nk.upsample_add(small[None], *ty, *tx, out)
    return out


#: Optical thicknesses of the blur stack.
BLUR_LEVELS_T = (1.5, 3.0, 6.0, 12.0)


@functools.lru_cache(maxsize=256)
def _blur_sigma_px(T: float, q: float, f_px: float, cap_px: float) -> float:
    from fogsim.physics.apsf import apsf

    th = np.linspace(0.0, 0.5 * math.pi, 4001)
    p = apsf(th, T, q)
    hm = float(th[np.argmax(p < 0.5 * p[0])]) if (p < 0.5 * p[0]).any() else float(th[-1])
    return min(f_px * math.tan(min(hm, 1.4)) / math.sqrt(2.0 * math.log(2.0)), cap_px)


def _linear_taps(n_src: int, n_dst: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Source taps (i0, i1, weight) of OpenCV's bilinear resize from n_src to n_dst samples."""
    x = (np.arange(n_dst) + 0.5) * (n_src / n_dst) - 0.5
    i0 = np.floor(x).astype(np.int64)
    f = x - i0
    f[i0 < 0] = 0.0
    i0 = np.clip(i0, 0, n_src - 1)
    i1 = np.minimum(i0 + 1, n_src - 1)
    return i0, i1, f


def multiple_scattering_blur(linear: np.ndarray, optical_depth: np.ndarray, f_px: float, *,
                             albedo: float = 1.0, g: float = 0.87, q: float | None = None,
                             max_sigma_frac: float = 0.05) -> np.ndarray:
    r"""Depth-dependent multiple-scattering blur of a linear image (H, W, 3; float32 result).

    .. math:: I' = (1 - b)\, I + b\, (I * \mathcal{G}_{\sigma(T)}), \qquad b = 1 - e^{-\varpi g^2 T}

    :math:`b` is the part of the transmitted light that delta-Eddington scaling (Joseph et al.
    1976) counts as scattered into the forward peak (direct with :math:`\tau' = (1-\varpi g^2)\tau`
    instead of :math:`\tau`), moved, energy-conserving, into a Gaussian whose half maximum is the
    APSF's (:func:`fogsim.physics.apsf.apsf`) at the pixel's optical depth, capped at
    ``max_sigma_frac`` of the image width. A stack of blurs at :data:`BLUR_LEVELS_T`, blended
    linearly in T: each distinct sigma is blurred once on an image reduced so that it is ~4 pixels
    there (OpenCV area reduction and Gaussian), and one kernel samples the two levels of each
    pixel bilinearly and blends (no full-size intermediate images).
    """
    import cv2

    from fogsim.image import _night_kernels as nk

    img = np.ascontiguousarray(linear, np.float32)
    h, w = img.shape[:2]
    qq = g if q is None else q
    tau = np.ascontiguousarray(optical_depth, np.float64)
    cap = max_sigma_frac * w
    sig = [_blur_sigma_px(float(Tl), float(qq), float(f_px), float(cap)) for Tl in BLUR_LEVELS_T]
    uniq = sorted(set(sig))
    lmap = np.array([uniq.index(sv) for sv in sig], np.int64)
    smalls = []
    for sv in uniq:
        fac = max(1, int(sv / 4.0))
        sm = cv2.resize(img, (max(1, w // fac), max(1, h // fac)), interpolation=cv2.INTER_AREA)
        smalls.append(cv2.GaussianBlur(sm, (0, 0), max(sv / fac, 0.3), borderType=cv2.BORDER_REFLECT))
    hm = max(sm.shape[0] for sm in smalls)
    wm = max(sm.shape[1] for sm in smalls)
    stack = np.zeros((len(smalls), hm, wm, 3), np.float32)
    tap_y = [_linear_taps(sm.shape[0], h) for sm in smalls]
    tap_x = [_linear_taps(sm.shape[1], w) for sm in smalls]
    for i, sm in enumerate(smalls):
        stack[i, :sm.shape[0], :sm.shape[1]] = sm
    iy0, iy1, wy = (np.stack(a) for a in zip(*tap_y))
    ix0, ix1, wx = (np.stack(a) for a in zip(*tap_x))
    nk.compile_kernels()
    out = np.empty_like(img)
    nk.blur_blend(img, tau, float(albedo * g * g), np.asarray(BLUR_LEVELS_T, np.float64), lmap, stack,
                  iy0, iy1, wy, ix0, ix1, wx, out)
    return out


def lights_scattered_image(shape: tuple[int, int], intrinsics: Intrinsics, distance_m: np.ndarray,
                           lights: list[LightSource], beta: float, *, heads: LightHeads | None = None,
                           albedo: float = 1.0, g: float = 0.0, halo_g: float | None = None,
                           white_nits: float = 1.0, stride: int = 16, head_sources: bool = True,
                           halo: bool = True, halo_cut_rad: float | None = 0.5, glow: bool = False,
                           out: np.ndarray | None = None) -> np.ndarray:
    r"""The lights' light scattered by the fog toward the camera, in the image's linear units:

    .. math:: \frac{1}{Y_w}\Big(\sum_k L_{a,k} + \sum_k G_k\Big) + \sum_k E_k\,K(\theta_k; \beta d_k)

    the single-scattered airlight of the lights and, with ``heads``, of their heads as isotropic
    point lights (:func:`light_airlight_image` of :func:`lights_with_heads`), the optional APSF
    glow (:func:`glow_image`), both divided by :math:`Y_w` = ``white_nits``, and the heads'
    small-angle multiple-scattering halo (:func:`forward_halo_image`); with the glow, the halo's
    :math:`E_k` is :func:`halo_irradiance`'s :math:`E'_k` (the heads' light beyond what the
    glowing lights send toward the camera: no light is multiply scattered twice). The light terms of
    :func:`apply_night` (the ``NIGHT`` model) and of the night fit of
    :func:`fogsim.estimate.estimate_fog_directional` (``lights=``): one implementation.

    Parameters
    ----------
    shape : (H, W)
    intrinsics : Intrinsics
    distance_m : ndarray (H, W)
        Ray length per pixel (m; ``inf`` sky).
    lights : list of LightSource
        Camera frame, candela.
    beta : float
        Extinction (1/m).
    heads : LightHeads or None
        The lights' heads in the clear image (:func:`light_heads`); None: no head terms.
    albedo, g : float
        Single-scattering albedo; HG asymmetry of the airlight's phase (0: isotropic).
    halo_g : float or None
        HG asymmetry of the halo (default ``g``); no halo when it is <= 0.
    white_nits : float
        Luminance (cd/m^2) of the image's linear 1.0.
    stride : int
        Coarse-grid spacing of :func:`light_airlight_image`.
    head_sources, halo, glow : bool
        Which terms: the heads' emission, their halo, the lights' APSF glow.
    halo_cut_rad : float or None
        The halo's small-angle cut.
    out : ndarray (H, W, 3), optional
        Added to in place and returned.

    Returns
    -------
    ndarray (H, W, 3) float64
    """
    h, w = int(shape[0]), int(shape[1])
    if out is None:
        out = np.zeros((h, w, 3))
    if not lights or not beta > 0:
        return out
    hg = float(g if halo_g is None else halo_g)
    air = lights_with_heads(heads, lights, nits_per_unit=white_nits) if (
        heads is not None and head_sources and heads.rows.size) else lights
    extra = light_airlight_image((h, w), intrinsics, distance_m, air, beta, albedo=albedo, g=g, stride=stride)
    if glow:
        glow_image((h, w), intrinsics, distance_m, lights, beta, albedo=albedo, q=min(max(hg, 0.0), 0.99),
                   out=extra)
    extra *= 1.0 / float(white_nits)
    out += extra
    if halo and heads is not None and heads.rows.size and hg > 0:
        irr = heads.irradiance
        if glow:  # the glow holds the light's own multiply-scattered light: the halo the rest
            irr = halo_irradiance(heads, lights, distance_m, intrinsics, beta, albedo=albedo,
                                  nits_per_unit=white_nits)
        forward_halo_image((h, w), intrinsics, np.array([li.position_m for li in lights], np.float64),
                           irr, beta, g=min(hg, 0.99), albedo=albedo, cut_rad=halo_cut_rad,
                           downsample=max(1, min(8, min(h, w) // 128)), out=out)
    return out


def halo_irradiance(heads: LightHeads, lights: list[LightSource], distance_m: np.ndarray,
                    intrinsics: Intrinsics, beta: float, *, albedo: float = 1.0,
                    nits_per_unit: float = 1.0) -> np.ndarray:
    r"""The heads' irradiance left for the small-angle halo when the APSF glow is on:

    .. math:: \mathbf{E}'_k = \max\!\big(\mathbf{E}_k - \mathbf{I}_k(\psi_{cam}) / (Y d_k^2),\ 0\big)

    for each light that gets a glow (:func:`glow_image`; :math:`\mathbf{E}_k` otherwise). Both
    terms are the light scattered two or more times: the glow spreads the light's own
    intensity toward the camera, :math:`\mathbf{I}_k(\psi_{cam}) m(T)/d^2`, the halo the head's
    light, so a head that shows the light (a detected light, a lamp facing the camera) counted
    it twice and the sum passed the probability of two or more scatterings,
    :math:`1 - e^{-T} - T e^{-T}` of the source (one lamp at T = 2 in a +-76 deg image: 0.708 of
    it against 0.594). What the head shows beyond the light (:func:`head_light_sources`' extra
    intensity) keeps its halo: each part of the light is multiply scattered once, by one of the
    two kernels. (K, 3), in the units of ``heads.irradiance``.
    """
    irr = np.array(heads.irradiance, np.float64)
    glowing = [i for i, *_ in _glow_sources(heads.shape, intrinsics, distance_m, lights, beta, albedo)]
    if not glowing:
        return irr
    extra = _head_extra(heads, lights, nits_per_unit)
    for i in glowing:
        d = heads.distance_m[i]
        irr[i] = extra[i] / (float(nits_per_unit) * d * d) if i in extra else 0.0
    return irr



def apply_night(img: np.ndarray, t: np.ndarray, airlight_srgb: np.ndarray, dist: np.ndarray,
                intrinsics: Intrinsics | None, fog: Any, night: NightConfig,
                lights: list[LightSource]) -> tuple[np.ndarray, dict]:
    """Compose a night/dense-fog image: the physical composition in linear light plus the light
    terms (module docstring); returns the uint8 sRGB image and what was applied."""
    from fogsim.image.compose import compose_fog

    if intrinsics is None:
        raise FogsimInputError("night fog needs the camera intrinsics (the lights' rays and the "
                               "glow): give --camera J or --intrinsics fx,fy,cx,cy "
                               "(API: intrinsics=)")
    beta = float(fog.sigma_t_per_m)
    info: dict = {"lights": len(lights)}
    if night.layer_optical_thickness > 0:
        from fogsim.physics.slab import slab_transmittance

        s = slab_transmittance(night.layer_optical_thickness, fog.albedo, fog.hg_g)
        info["layer_transmittance"] = s
    else:
        s = 1.0
    t_eff = t
    if night.surface == "attenuate" and lights:
        rho = surface_attenuation(dist, intrinsics, lights, beta)
        t_eff = (t if t.ndim == 3 else t[..., None]) * rho[..., None]
    # J t rho + A (1 - t): one composition for both products (the t of the airlight is the plain t)
    lin = compose_fog(img, t, airlight_srgb, mode="physical", output="linear")
    if t_eff is not t:
        from fogsim.physics.color import srgb_uint8_to_linear_lut

        J = srgb_uint8_to_linear_lut()[img]
        t3 = t if t.ndim == 3 else t[..., None]
        lin = lin + J * (t_eff - t3)
    if s != 1.0:
        lin *= s
    g = fog.hg_g if night.phase == "hg" else 0.0
    heads = None
    if lights and (night.light_heads or night.multiple_scattering):
        from fogsim.physics.color import srgb_uint8_to_linear_lut

        sat = None if night.head_saturated_nits is None else night.head_saturated_nits / night.white_nits
        heads = light_heads(img, dist, intrinsics, lights, threshold=night.head_threshold,
                            head_size_m=night.head_size_m, saturated_linear=sat)
        info["light_heads"] = int((heads.irradiance > 0).any(axis=1).sum())
        if night.light_heads and heads.rows.size:
            shown = srgb_uint8_to_linear_lut()[img[heads.rows, heads.cols]]
            light_heads_direct(heads, t, beta, displayed=shown, ambient_scale=s, out=lin)
    lights_scattered_image(img.shape[:2], intrinsics, dist, lights, beta, heads=heads, albedo=fog.albedo,
                           g=g, halo_g=fog.hg_g, white_nits=night.white_nits, stride=night.stride,
                           head_sources=night.light_heads, halo=night.multiple_scattering,
                           halo_cut_rad=night.halo_cut_rad, glow=night.glow, out=lin)
    if night.blur:
        with np.errstate(invalid="ignore"):
            tau = beta * dist if beta > 0 else np.zeros_like(dist)  # 0 * inf (sky) is no fog, not NaN
        lin = multiple_scattering_blur(lin, tau, 0.5 * (intrinsics.fx + intrinsics.fy),
                                       albedo=fog.albedo, g=max(fog.hg_g, 0.0))
    from fogsim.image import _night_kernels as nk
    from fogsim.image._fused import _BOUNDS256, _CELL_START

    nk.compile_kernels()
    out = np.empty(lin.shape, np.uint8)
    nk.encode_u8(np.ascontiguousarray(lin), _BOUNDS256, _CELL_START, out)  # to_uint8(linear_to_srgb(lin))
    return out, info


__all__ = ["BLUR_LEVELS_T", "D_NODES", "LightHeads", "NightConfig", "apply_night",
           "forward_halo_image", "glow_image", "halo_irradiance", "head_light_sources", "light_airlight_image",
           "light_heads", "light_heads_direct", "lights_scattered_image", "lights_with_heads",
           "multiple_scattering_blur", "normals_from_depth", "pixel_solid_angles", "surface_attenuation"]
