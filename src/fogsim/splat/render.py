r"""A CPU splat renderer (forward only): EWA splatting with 3DGS's tile rasteriser, in numba.

For every splat (Zwicker et al. 2001, EWA; the conventions of Kerbl et al. 2023, forward.cu):

* camera-frame centre :math:`\mathbf{t} = W(\mu - \mathbf{o})` (OpenCV axes; splats with
  :math:`t_z \le 0.2` m are culled), covariance :math:`\Sigma' = J W \Sigma W^T J^T + 0.3 I`
  with the affine Jacobian of the perspective projection

  .. math:: J = \begin{pmatrix} f_x/t_z & 0 & -f_x t_x/t_z^2 \\ 0 & f_y/t_z & -f_y t_y/t_z^2
     \end{pmatrix}

  (``t_x/t_z`` clamped to 1.3 times the half field of view, as 3DGS does) and the 0.3 px
  low-pass dilation; the conic :math:`\Sigma'^{-1}`, the radius
  :math:`\lceil 3\sqrt{\lambda_{max}(\Sigma')}\rceil` (3 sigma) and the 16 x 16 tiles it touches;
* per tile the splats sorted front to back by :math:`t_z`; per pixel, with
  :math:`\mathbf{d} = \mu' - \mathbf{p}`,

  .. math:: \alpha_i = \min\!\big(0.99,\; o_i \exp(-\tfrac12 \mathbf{d}^T \Sigma'^{-1}_i
     \mathbf{d})\big), \qquad C = \sum_i c_i \alpha_i \prod_{j<i} (1 - \alpha_j) + T_N B,

  skipping :math:`\alpha < 1/255` and stopping before the transmittance :math:`T` drops below
  :math:`10^{-4}` (3DGS's early termination); :math:`B` is the background (the sky).

Depth: each splat's distance along a pixel ray is where the splat's density peaks on that ray,
:math:`\lambda = \mathbf{u}^T \Sigma^{-1} \mathbf{t} / \mathbf{u}^T \Sigma^{-1} \mathbf{u}` (the
3D Gaussian Ray Tracing convention, Moenne-Loccoz et al. 2024; for a flat disc it is the
ray-plane intersection), clamped to 3 sigma around the centre. The outputs are the *ray distance*
(fogsim's convention for fog, docs/physics.md#z-depth-and-ray-distance): the expected distance
:math:`\sum w_i \lambda_i |\mathbf{u}| / \sum w_i` (and its variance), the median distance (of
the splat at which the accumulated alpha crosses 0.5) and that splat's label.

Colours: SH evaluated per splat towards the camera centre; ``"srgb"`` splats are decoded to
linear light per splat (compositing happens in linear light; 3DGS blends in its training space,
which differs only in semi-transparent pixels).

References
----------
.. [1] M. Zwicker, H. Pfister, J. van Baar, M. Gross, "EWA Volume Splatting", IEEE Visualization 2001.
.. [2] B. Kerbl et al., "3D Gaussian Splatting for Real-Time Radiance Field Rendering", SIGGRAPH 2023.
.. [3] N. Moenne-Loccoz et al., "3D Gaussian Ray Tracing", SIGGRAPH Asia 2024.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from fogsim.camera.intrinsics import Intrinsics
from fogsim.errors import FogsimInputError
from fogsim.physics.checks import int_scalar, real_scalar
from fogsim.scene.model import CameraPose
from fogsim.splat import _kernels as K
from fogsim.splat.model import Splats

__all__ = ["SplatRender", "render_splats"]

#: 3DGS's near plane: 0.2 of the scene's units (metres for fogsim's own scenes; a trained scene
#: converted to metres, :class:`fogsim.splat.frame.SceneFrame`, keeps its 0.2 units: give
#: ``near_m=NEAR_M * metres_per_unit``).
NEAR_M = 0.2


@dataclass(frozen=True)
class SplatRender:
    """A rendered splat view (H x W).

    Attributes
    ----------
    rgb_linear : numpy.ndarray
        (H, W, 3) float32 linear colour of the clear view (background included).
    alpha : numpy.ndarray
        (H, W) float32 accumulated opacity :math:`1 - T_N`.
    distance_m : numpy.ndarray
        (H, W) float64 expected ray distance :math:`\\sum w_i \\lambda_i / \\sum w_i` (``inf``
        where no splat contributes).
    distance_var_m2 : numpy.ndarray
        (H, W) float64 weighted variance of the splat distances in the pixel (large at edges).
    median_distance_m : numpy.ndarray
        (H, W) float64 distance of the splat at which the accumulated alpha crosses 0.5 (``inf``
        where it never does).
    label_ids : numpy.ndarray or None
        (H, W) uint8 label of that splat (``background_label`` where alpha stays below 0.5);
        ``None`` for splats without labels.
    foggy_rgb_linear : numpy.ndarray or None
        (H, W, 3) float32 the foggy view (:mod:`fogsim.splat.fog`), when fog was given.
    transmittance : numpy.ndarray or None
        (H, W) float32 the pixel's effective fog transmittance :math:`\\sum w_i e^{-\\tau_i} +
        T_N e^{-\\tau_\\infty}` (green channel), when fog was given.
    intrinsics, pose :
        The camera.
    n_visible : int
        Splats in front of the camera that touch the image.
    """

    rgb_linear: np.ndarray
    alpha: np.ndarray
    distance_m: np.ndarray
    distance_var_m2: np.ndarray
    median_distance_m: np.ndarray
    label_ids: np.ndarray | None
    foggy_rgb_linear: np.ndarray | None
    transmittance: np.ndarray | None
    intrinsics: Intrinsics
    pose: CameraPose
    n_visible: int

    @property
    def rgb_srgb(self) -> np.ndarray:
        """(H, W, 3) uint8 sRGB encoding of :attr:`rgb_linear` (clipped to [0, 1])."""
        return encode_srgb8(self.rgb_linear)

    @property
    def foggy_rgb_srgb(self) -> np.ndarray | None:
        """(H, W, 3) uint8 sRGB encoding of :attr:`foggy_rgb_linear`."""
        return None if self.foggy_rgb_linear is None else encode_srgb8(self.foggy_rgb_linear)


def near_plane(near_m: Any) -> float:
    """``near_m`` checked: a finite distance > 0 in metres."""
    return real_scalar(near_m, "near_m", lo=0.0, lo_open=True, expected="a near plane > 0 m")


def encode_srgb8(linear: np.ndarray) -> np.ndarray:
    """Linear RGB -> uint8 sRGB (clipped; :func:`fogsim.physics.color.linear_to_srgb` and
    :func:`fogsim.image.compose.to_uint8`)."""
    from fogsim.image.compose import to_uint8
    from fogsim.physics.color import linear_to_srgb

    return to_uint8(linear_to_srgb(np.clip(np.asarray(linear, np.float64), 0.0, 1.0)))


@dataclass(frozen=True)
class FogTerms:
    """What the compositing pass needs of a fog medium (built by :func:`fogsim.splat.fog.fog_terms`)."""

    kind: int
    sigma_per_m: float = 0.0
    ratios: tuple = (1.0, 1.0, 1.0)
    airlight: tuple = (0.0, 0.0, 0.0)
    table: np.ndarray | None = None       # (ny, nx, K, C) transmittance at d0 u / (1 - u), u uniform
                                          # (the last node: infinity); C: 1 grey, 3 coloured;
                                          # kind 5: (ny, nx, 1, 3) the transmittance to infinity
                                          # (None: render_splats computes it)
    stride: int = 1
    scale_m: float = 25.0                 # d0
    height: tuple | None = None           # kind 3: (h0, H, z_ground, top, sigma_ground, R[2, 0..2])
    medium: Any = None                    # kind 5: the medium (its optical depth to each splat centre)


def _camera(splats: Any, intrinsics: Intrinsics | None, pose: CameraPose | None,
            width: int | None, height: int | None) -> tuple[Intrinsics, CameraPose, int, int]:
    if not isinstance(splats, Splats):
        raise FogsimInputError(f"splats: expected fogsim.splat.Splats, got {type(splats).__name__}")
    if pose is None:
        pose = CameraPose()
    if not isinstance(pose, CameraPose):
        raise FogsimInputError(f"pose: expected a fogsim.scene.CameraPose, got {type(pose).__name__}")
    # a size given is checked as given (0 is an error, not "the default")
    if width is not None:
        width = int_scalar(width, "width", lo=1, expected="None or an image width >= 1 px")
    if height is not None:
        height = int_scalar(height, "height", lo=1, expected="None or an image height >= 1 px")
    if intrinsics is None:
        from fogsim.scene.raycast import default_intrinsics

        intrinsics = default_intrinsics(1024 if width is None else width,
                                        512 if height is None else height)
    if not isinstance(intrinsics, Intrinsics):
        raise FogsimInputError(f"intrinsics: expected fogsim.camera.Intrinsics, got {type(intrinsics).__name__}")
    w = width if width is not None else (1024 if intrinsics.width is None else intrinsics.width)
    h = height if height is not None else (512 if intrinsics.height is None else intrinsics.height)
    if not (isinstance(w, (int, np.integer)) and isinstance(h, (int, np.integer)) and w > 0 and h > 0):
        raise FogsimInputError(f"width={w!r}, height={h!r}: expected image sizes > 0 px")
    intrinsics.check_shape((h, w), "render size")
    return intrinsics, pose, int(w), int(h)


def _background(background: ArrayLike | None, h: int, w: int) -> np.ndarray:
    if background is None:
        return np.zeros((h, w, 3), np.float32)
    b = np.asarray(background, dtype=np.float32)
    if b.ndim == 0:
        b = np.repeat(b, 3)
    if b.shape == (3,):
        b = np.broadcast_to(b, (h, w, 3))
    if b.shape != (h, w, 3):
        raise FogsimInputError(f"background: expected an RGB triple or an ({h}, {w}, 3) image, "
                               f"got shape {b.shape}")
    if not np.isfinite(b).all() or (b < 0).any():
        raise FogsimInputError("background: expected finite linear RGB >= 0")
    return np.ascontiguousarray(b)


def splat_colors(splats: Splats, camera_center_m: ArrayLike, index: ArrayLike | None = None) -> np.ndarray:
    """(N, 3) float32 linear colours of the splats seen from ``camera_center_m`` (SH
    evaluation; sRGB splats decoded with :func:`fogsim.physics.color.srgb_to_linear`); with
    ``index``, of those splats only (no validated copy of the set, as ``splats.subset`` makes)."""
    c = splats.colors(camera_center_m, index)
    if splats.color_space == "srgb":
        from fogsim.physics.color import srgb_to_linear

        c = srgb_to_linear(np.clip(c, 0.0, 1.0)).astype(np.float32)
    return np.ascontiguousarray(c, dtype=np.float32)


def render_splats(splats: Splats, intrinsics: Intrinsics | None = None, pose: CameraPose | None = None,
                  *, width: int | None = None, height: int | None = None,
                  background: ArrayLike | None = None, background_label: int = 23,
                  fog: FogTerms | None = None, near_m: float = NEAR_M) -> SplatRender:
    """Render splats from a pinhole camera (see the module docstring for the equations).

    Parameters
    ----------
    splats : Splats
    intrinsics : Intrinsics or None
        Default :func:`fogsim.scene.default_intrinsics` for the size.
    pose : CameraPose or None
        World-from-camera pose (fogsim's convention, :class:`fogsim.scene.CameraPose`).
    width, height : int or None
        Image size (default the intrinsics' size, else 1024 x 512).
    background : RGB triple, (H, W, 3) array or None
        Linear background radiance behind the splats (the sky; one value: grey); default black.
    background_label : int
        Label id 0..255 (an int) of pixels whose alpha never reaches 0.5 (23: Cityscapes sky).
    fog : FogTerms or None
        Fog terms (use :func:`fogsim.splat.fog.render_fog`, which builds them).
    near_m : float
        Near plane (metres, > 0): splats whose centre is nearer in depth are not drawn (3DGS's
        0.2 scene units; :data:`NEAR_M`).

    Returns
    -------
    SplatRender

    Examples
    --------
    One splat 10 m straight ahead; the centre pixel has alpha 0.99 (3DGS's clamp):

    >>> import numpy as np
    >>> from fogsim.splat import Splats, render_splats, rgb_to_sh_dc
    >>> s = Splats([[10.0, -1.75, 1.5]], [[0.5, 0.5, 0.5]], [[1.0, 0, 0, 0]], [1.0],
    ...            rgb_to_sh_dc([[0.8, 0.2, 0.1]])[:, None, :], color_space="linear")
    >>> k = Intrinsics(fx=60.0, fy=60.0, cx=32.0, cy=16.0, width=65, height=33)
    >>> r = render_splats(s, k)
    >>> r.rgb_linear[16, 32].astype(float).round(3).tolist(), round(float(r.distance_m[16, 32]), 3)
    ([0.792, 0.198, 0.099], 10.0)
    """
    intrinsics, pose, w, h = _camera(splats, intrinsics, pose, width, height)
    bg = _background(background, h, w)
    background_label = int_scalar(background_label, "background_label", lo=0, hi=255,
                                  expected="a label id 0..255 (an int)")
    near_m = near_plane(near_m)
    K.kernels.compile()
    n = len(splats)
    rw = pose.rotation()  # camera -> world
    wc = np.ascontiguousarray(rw.T)
    org = np.asarray(pose.position_m, np.float64)
    k = intrinsics
    cx = k.cx - k.pixel_origin
    cy = k.cy - k.pixel_origin
    limx = 1.3 * max(cx + 0.5, w - 0.5 - cx) / k.fx
    limy = 1.3 * max(cy + 0.5, h - 0.5 - cy) / k.fy
    fog_job = None
    if fog is not None and fog.kind == K.FOG_PER_SPLAT:  # runs while the splats are projected
        from fogsim.splat.fog import _per_splat_job

        fog_job = _per_splat_job(splats.positions_m, org, fog.medium, fog.airlight, fog.ratios,
                                 table=fog.table, camera=(intrinsics, pose, w, h, fog.stride))
    mean2d = np.zeros((n, 2))
    conic = np.zeros((n, 3))
    depth = np.zeros(n)
    prec = np.zeros((n, 6))
    avec = np.zeros((n, 3))
    smax = np.zeros(n)
    radius = np.zeros(n, np.int32)
    rect = np.zeros((n, 4), np.int64)
    ext = np.zeros((n, 2))
    K._k_project(splats.positions_m, splats.scales, splats.rotations, splats.opacity, wc, org, float(k.fx),
                 float(k.fy), float(cx), float(cy), w, h, limx, limy, near_m,
                 mean2d, conic, depth, prec, avec, smax, ext, radius, rect)
    vis = np.flatnonzero(radius > 0)
    order = vis[np.argsort(depth[vis], kind="stable")]
    tiles_x = (w + K.TILE - 1) // K.TILE
    tiles_y = (h + K.TILE - 1) // K.TILE
    n_tiles = tiles_x * tiles_y
    n_pairs = int(K._pair_count(rect, order))
    starts = np.zeros(n_tiles + 1, np.int64)
    lists = np.empty(n_pairs, np.int64)
    K._k_bin(order, rect, n_tiles, tiles_x, starts, lists)
    if vis.size == n:
        colors = splat_colors(splats, org)
    else:
        colors = np.zeros((n, 3), np.float32)
        if vis.size:
            colors[vis] = splat_colors(splats, org, vis)
    labels = splats.labels if splats.labels is not None else np.zeros(n, np.uint8)
    opacity = splats.opacity
    rgb = np.empty((h, w, 3), np.float32)
    alpha = np.empty((h, w), np.float32)
    dmean = np.empty((h, w))
    dvar = np.empty((h, w))
    dmed = np.empty((h, w))
    lab = np.empty((h, w), np.uint8)
    if fog is None:
        fog = FogTerms(kind=K.FOG_NONE)
    with_fog = fog.kind != K.FOG_NONE
    rgbf = np.empty((h, w, 3) if with_fog else (1, 1, 3), np.float32)
    teff = np.empty((h, w) if with_fog else (1, 1), np.float32)
    ratios = np.asarray(fog.ratios, np.float64)
    hp = np.asarray(fog.height if fog.height is not None else (0.0,) * 8, np.float64)
    tab = fog.table
    if fog_job is not None:  # per splat i at 6 i .. 6 i + 5: its fogged colour and F
        hp, tab = fog_job(colors)
    if tab is None:
        tab = np.zeros((1, 1, 2, 1))
    grey = bool(np.all(ratios == 1.0))
    tiles, kind = K.tiles_kernel(fog.kind, grey)
    tiles(starts, lists, mean2d, conic, ext, opacity, colors, prec, avec, depth, smax, labels,
               w, h, tiles_x, float(k.fx), float(k.fy), float(cx), float(cy), bg,
               np.uint8(background_label), kind, float(fog.sigma_per_m), ratios, grey,
               np.asarray(fog.airlight, np.float64), np.ascontiguousarray(tab, np.float64),
               int(fog.stride), float(fog.scale_m),
               int(tab.shape[2]), hp,
               rgb, alpha, dmean, dvar, dmed, lab, rgbf, teff)
    return SplatRender(rgb_linear=rgb, alpha=alpha, distance_m=dmean, distance_var_m2=dvar,
                       median_distance_m=dmed,
                       label_ids=lab if splats.labels is not None else None,
                       foggy_rgb_linear=rgbf if with_fog else None,
                       transmittance=teff if with_fog else None,
                       intrinsics=intrinsics, pose=pose, n_visible=int(vis.size))


def pixel_footprint_m(distance_m: float, intrinsics: Intrinsics) -> float:
    """Size of one pixel at ``distance_m`` facing the camera, metres (``d / sqrt(fx fy)``)."""
    return float(distance_m) / math.sqrt(intrinsics.fx * intrinsics.fy)
