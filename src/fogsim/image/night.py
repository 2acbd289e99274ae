r"""The 2.5-D night and dense-fog image model (``docs/night_fog.md``): extra linear-light terms
added to the physical mode's composition.

.. math::

    I = s\,J\,t\,\rho + s\,A\,(1 - t) + \frac{1}{Y_w}\Big(\sum_k L_{a,k}
        + \sum_k G_k\Big), \qquad I \leftarrow (1 - b)\,I + b\,(I * \mathcal{G}_{\sigma(T)})

* :math:`J t + A(1 - t)`: the physical mode's composition in linear light (unchanged code,
  :func:`fogsim.image.compose.compose_fog` with ``output="linear"``);
* :math:`L_{a,k}`: single-scattered airlight of each light (Sun et al. 2005 closed form, with the
  fog's HG phase by default; quadrature in the soft edge of spot lights;
  :func:`light_airlight_image`), in cd/m^2, divided by
  the exposure :math:`Y_w` (``white_nits``: the luminance that maps to linear 1.0);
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
        The APSF glow around visible lights; the multiple-scattering blur.
    layer_optical_thickness : float
        Vertical optical thickness of a fog layer above the scene; > 0 dims the ambient (sun and
        sky) terms J and A by the slab's delta-Eddington transmittance. 0: off.
    stride : int
        Coarse-grid spacing (pixels) of the light airlight (:func:`light_airlight_image`).
    """

    white_nits: float = 10.0
    detect_lights: bool = True
    saturated_nits: float = 2.0e5
    phase: str = "hg"
    surface: str = "none"
    glow: bool = True
    blur: bool = True
    layer_optical_thickness: float = 0.0
    stride: int = 16

    def __post_init__(self) -> None:
        for n in ("white_nits", "saturated_nits"):
            v = getattr(self, n)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise FogsimInputError(f"{n}={v!r}: expected a luminance > 0 cd/m^2")
        if self.phase not in PHASES:
            raise FogsimInputError(f"phase={self.phase!r}: expected one of {', '.join(PHASES)}")
        if self.surface not in SURFACE_MODES:
            raise FogsimInputError(f"surface={self.surface!r}: expected one of {', '.join(SURFACE_MODES)}")
        t = self.layer_optical_thickness
        if not (isinstance(t, (int, float)) and math.isfinite(t) and t >= 0):
            raise FogsimInputError(f"layer_optical_thickness={t!r}: expected a value >= 0")
        if not (isinstance(self.stride, (int, np.integer)) and 2 <= self.stride <= 64):
            raise FogsimInputError(f"stride={self.stride!r}: expected an int in [2, 64]")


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
    each light's direction, skipping lights below ``cull``
    (``docs/night_fog.md#fast-evaluation``: relative error against ``"exact"`` median < 1e-3,
    p99 ~1.5 %, worst ~3 % on the benchmark scene, isotropic or HG); ``method="exact"``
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
    nk.coarse_table(tab, sq, beta, k.fx, k.fy, k.cx, k.cy, float(k.pixel_origin), s, ny, nx, *args,
                    D_NODES, g0, g1, min_sin, float(cull), SAT_TOL, *rules, dens, SEGMENT_NODES_MIN,
                    nrange, table)
    out = np.empty((h, w, 3))
    nk.interpolate(table, s, D_NODES, dist, nrange, out)
    boxes = _near_boxes(pk["pos"], k, h, w, g1)
    nk.near_field(tab, sq, True, beta, k.fx, k.fy, k.cx, k.cy, float(k.pixel_origin), *args, boxes, g0, g1,
                  True, min_sin, *rules, dens, min(QUAD_NODES_MIN, n), dist, out)
    return out


def _near_boxes(pos: np.ndarray, k: Intrinsics, h: int, w: int, gam: float) -> np.ndarray:
    """Pixel boxes (r0, r1, c0, c1) holding every ray within ``gam`` of each light's direction."""
    boxes = np.zeros((pos.shape[0], 4), np.int64)
    for i, (x, y, z) in enumerate(pos):
        d = math.sqrt(x * x + y * y + z * z)
        if z <= 1e-9 or z / d < math.cos(1.2):
            continue  # behind or far to the side: the cone of rays misses a normal field of view
        u = k.fx * x / z + k.cx - k.pixel_origin
        v = k.fy * y / z + k.cy - k.pixel_origin
        sec2 = (d / z) ** 2
        ru = k.fx * gam * sec2 * 1.15 + 2.0
        rv = k.fy * gam * sec2 * 1.15 + 2.0
        r0, r1 = int(max(0, math.floor(v - rv))), int(min(h, math.ceil(v + rv) + 1))
        c0, c1 = int(max(0, math.floor(u - ru))), int(min(w, math.ceil(u + ru) + 1))
        if r0 < r1 and c0 < c1:
            boxes[i] = (r0, r1, c0, c1)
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


def glow_image(shape: tuple[int, int], intrinsics: Intrinsics, distance_m: np.ndarray,
               lights: list[LightSource], beta: float, *, albedo: float = 1.0, q: float = 0.87,
               downsample: int = 4, out: np.ndarray | None = None) -> np.ndarray:
    r"""Multiply-scattered glow around each visible light (cd/m^2, linear RGB, float32), splatted
    at its pixel:

    .. math:: G_k(\theta) = \frac{\mathbf{I}_k(\psi_k)}{D_k^2}\, m(T_k)\, P_{T_k}(\theta),
              \qquad T_k = \beta D_k

    with the normalised APSF :math:`P_T` (:func:`fogsim.physics.apsf.apsf`, 1/sr) at the angle
    :math:`\theta` between a pixel's ray and the light's direction, and the multiply-scattered
    fraction :math:`m(T) = \varpi(1 - e^{-T} - T e^{-T})`
    (:func:`fogsim.physics.apsf.multiple_scatter_fraction`; the once-scattered part is in the
    light airlight). A light is visible when it is in front of the camera, inside the image and
    not behind the surface at its pixel. The profiles are interpolated between cached thickness
    nodes (:data:`GLOW_T_RATIO`); all lights are splatted in one kernel on a grid ``downsample``
    times coarser, then resized (bilinear). With ``out`` (H, W, 3), the glow is added to it and
    ``out`` returned.
    """
    from fogsim.image import _night_kernels as nk
    from fogsim.physics.apsf import multiple_scatter_fraction

    h, w = int(shape[0]), int(shape[1])
    if out is None:
        out = np.zeros((h, w, 3), np.float32)
    elif out.shape != (h, w, 3):
        raise FogsimInputError(f"out: shape {out.shape}; expected {(h, w, 3)}")
    if not lights or beta <= 0:
        return out
    k = intrinsics
    dirs, amps, Ts = [], [], []
    for li in lights:
        p = np.asarray(li.position_m)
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
        dirs.append(p / dsv)
        amps.append(amp * np.asarray(li.intensity_cd, np.float64))
        Ts.append(T)
    if not dirs:
        return out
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


def apply_night(img: np.ndarray, t: np.ndarray, airlight_srgb: np.ndarray, dist: np.ndarray,
                intrinsics: Intrinsics | None, fog: Any, night: NightConfig,
                lights: list[LightSource]) -> tuple[np.ndarray, dict]:
    """Compose a night/dense-fog image: the physical composition in linear light plus the light
    terms (module docstring); returns the uint8 sRGB image and what was applied."""
    from fogsim.image.compose import compose_fog

    if intrinsics is None:
        raise FogsimInputError("night fog needs intrinsics= (the lights' rays and the glow)")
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
    extra = light_airlight_image(img.shape[:2], intrinsics, dist, lights, beta, albedo=fog.albedo,
                                 g=g, stride=night.stride)
    if night.glow:
        glow_image(img.shape[:2], intrinsics, dist, lights, beta, albedo=fog.albedo,
                   q=min(max(fog.hg_g, 0.0), 0.99), out=extra)
    extra *= 1.0 / night.white_nits
    lin += extra
    if night.blur:
        with np.errstate(invalid="ignore"):
            tau = beta * dist
        lin = multiple_scattering_blur(lin, tau, 0.5 * (intrinsics.fx + intrinsics.fy),
                                       albedo=fog.albedo, g=max(fog.hg_g, 0.0))
    from fogsim.image import _night_kernels as nk
    from fogsim.image._fused import _BOUNDS256, _CELL_START

    nk.compile_kernels()
    out = np.empty(lin.shape, np.uint8)
    nk.encode_u8(np.ascontiguousarray(lin), _BOUNDS256, _CELL_START, out)  # to_uint8(linear_to_srgb(lin))
    return out, info


__all__ = ["BLUR_LEVELS_T", "D_NODES", "NightConfig", "apply_night", "glow_image",
           "light_airlight_image", "multiple_scattering_blur", "normals_from_depth",
           "surface_attenuation"]
