r"""Batched torch twin of :func:`fogsim.camera.camera_model.capture` (``docs/camera_torch.md``).

:func:`capture_torch` runs the camera of a :class:`~fogsim.camera.camera_model.CameraModel` on a
batch of linear radiance ``(B, 3, H, W)`` on any torch device, for training-time augmentation:

1. auto exposure per image: Reinhard's log-average luminance between the 1st and 99th
   percentile (every 4th pixel when H, W >= 64) at ``key`` of the saturation exposure
   :math:`H_{sat} = 78 / S`, :math:`t = k H_{sat} / (\pi \bar L T / (4 N^2))`; beyond
   ``max_exposure_s`` the ISO rises up to ``max_iso`` (as
   :func:`~fogsim.camera.camera_model.auto_exposure_s`);
2. optics (:func:`apply_optics_torch`, the order and kernels of
   :func:`fogsim.camera.optics.apply_optics`, the kernel builders imported from it): Gaussian PSF
   (separable), diffraction (Airy kernel per channel), defocus (pillbox
   :func:`~fogsim.camera.optics.disc_kernel`, or thin-lens layers of a depth map), motion blur
   (:func:`~fogsim.camera.optics.motion_kernel`, also from ``angular_velocity_rad_s`` over each
   image's exposure) as convolutions (``F.conv2d``, FFT for kernels over 21 x 21); bloom of the
   radiance above the saturation level and veiling glare (uniform veil and the power-law tail by
   FFT, scaled by a power of two per image above 2^100 so that its sums stay finite),
   :math:`L' = (1 - f)[L - bE + b(E * B)] + (1 - a)[f_u \bar L + f_t (L * P)]`, on numpy's
   pyramid with its flux scaling; vignetting
   :math:`V = \cos^4\theta \max(0, 1 + k_1 r^2 + k_2 r^4 + k_3 r^6)`; lateral chromatic
   aberration and Brown-Conrady distortion by ``F.grid_sample`` on numpy's source maps
   (:func:`~fogsim.camera.optics.distortion_source_map`);
3. colour filter: inverse colour matrix and white balance, Bayer mosaic;
4. sensor: :math:`H = \pi L t T / (4N^2)`; electrons :math:`\mu = k H g_{PRNU} + I_d t`
   (+ hot pixels), Poisson shot noise (``torch.poisson``), full well, read / row / column noise,
   DSNU and row / column offsets (the maps of :func:`fogsim.camera.sensor.fixed_pattern`, the same
   as numpy's), ISO gain, ADC rounding and clipping;
5. ISP: white balance (clipped at 0, and at ``min(1, min gain)`` when ``clip_highlights``),
   bilinear or edge-aware demosaic (OpenCV's rule, :func:`demosaic_edge_aware`), colour matrix,
   tone curve (sRGB / Brooks / none), optional bilateral denoise (OpenCV's filter: a circular
   window of radius r, space sigma r, range weight on the L1 colour distance), optional unsharp
   mask, optional JPEG (torchvision's libjpeg on the CPU, bit-exact with OpenCV's here).

Everything but the noise draws, the exposure meter and JPEG is differentiable in the radiance
(the ADC rounding, Poisson noise and JPEG pass the gradient straight through). NL-means denoise
and the VNG demosaic are not implemented: they raise :class:`~fogsim.errors.FogsimInputError`
naming them, and :func:`torch_supported_camera` switches them off (VNG -> edge-aware).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from fogsim.camera.camera_model import (
    ABSOLUTE_MAX_CD_M2,
    DEFAULT_LUMINANCE_SCALE_CD_M2,
    CameraModel,
    _response_matrix,
    check_luminance_range,
    frame_optics,
)
from fogsim.camera.isp import BROOKS_GAMMA, GAMMA_FLOOR, bayer_channel_tile
from fogsim.camera.optics import (
    _GLARE_MAX_SIDE,
    _MAX_LEVEL,
    PRESCALE_ABOVE,
    _camera,
    _glare_otf,
    airy_kernel,
    circle_of_confusion_px,
    disc_kernel,
    distortion_source_map,
    gaussian_kernel,
    motion_kernel,
    motion_px_from_angular_velocity,
)
from fogsim.camera.sensor import ISO_SATURATION_CONSTANT, MAX_EXPOSURE_S, MAX_ISO, fixed_pattern
from fogsim.errors import FogsimInputError

_LUMA = (0.2126, 0.7152, 0.0722)


# -- checks ------------------------------------------------------------------------------------

def _unsupported(camera: CameraModel) -> list[str]:
    """Names of the effects of ``camera`` switched on that the torch twin does not implement."""
    i = camera.isp
    bad = []
    if i.demosaic_method not in ("bilinear", "edge_aware"):
        bad.append(f"isp.demosaic_method={i.demosaic_method!r} (only 'bilinear' and 'edge_aware')")
    if i.denoise_method == "nlmeans":
        bad.append("isp.denoise_method='nlmeans' (only 'bilateral')")
    return bad


def torch_supported_camera(camera: CameraModel) -> CameraModel:
    """A copy of ``camera`` with the effects :func:`capture_torch` lacks switched off: the
    edge-aware demosaic instead of VNG, no NL-means denoise."""
    i = camera.isp
    i = dataclasses.replace(i, demosaic_method="edge_aware" if i.demosaic_method == "vng" else i.demosaic_method,
                            denoise_method=None if i.denoise_method == "nlmeans" else i.denoise_method)
    return dataclasses.replace(camera, isp=i)


def _check_radiance(radiance: Any) -> tuple[torch.Tensor, torch.Tensor]:
    """``radiance`` checked, and the (B,) float64 maximum of each image on the host (one sync:
    the minima and maxima, which show NaN and +-inf)."""
    if not isinstance(radiance, torch.Tensor):
        raise FogsimInputError(f"radiance: expected a torch.Tensor (B, 3, H, W), got "
                               f"{type(radiance).__name__}")
    if radiance.ndim != 4 or radiance.shape[0] < 1 or radiance.shape[1] != 3 or radiance.shape[2] < 4 \
            or radiance.shape[3] < 4:
        raise FogsimInputError(f"radiance: expected a (B, 3, H, W) linear RGB batch with B >= 1 and "
                               f"H, W >= 4, got shape {tuple(radiance.shape)}")
    if not radiance.is_floating_point():
        raise FogsimInputError(f"radiance: expected linear float radiance, got {radiance.dtype} "
                               "(an sRGB photo? unprocess it first)")
    with torch.no_grad():
        r = radiance.detach()
        lo_hi = torch.stack([r.amin((1, 2, 3)), r.amax((1, 2, 3))]).double().cpu()
    if not bool(torch.isfinite(lo_hi).all()) or bool((lo_hi[0] < 0).any()):
        raise FogsimInputError("radiance: expected finite values >= 0")
    return radiance, lo_hi[1]


def _per_image(name: str, v: Any, b: int, like: torch.Tensor, hi: float) -> torch.Tensor | None:
    """None, a float or a (B,) tensor -> a (B,) float64 tensor on ``like``'s device, each value in
    (0, ``hi``] (the numpy capture's limits). Strings, booleans and non-real arrays are refused
    in one line (as :func:`fogsim.physics.checks.real_scalar` refuses them)."""
    if v is None:
        return None
    want = f"expected a value in (0, {hi:g}] or one per image ({b})"
    kind = v.dtype if isinstance(v, (torch.Tensor, np.ndarray)) else None
    if isinstance(v, (str, bytes, bool, np.bool_)) or (
            kind is not None and (kind in (torch.bool, torch.complex64, torch.complex128)
                                  or (isinstance(kind, np.dtype) and kind.kind not in "fiu"))):
        raise FogsimInputError(f"{name}={v!r}: {want}, as numbers")
    try:
        t = torch.as_tensor(v, dtype=torch.float64, device=like.device).reshape(-1)
    except (TypeError, ValueError, RuntimeError):
        raise FogsimInputError(f"{name}={v!r}: {want}, as numbers") from None
    if t.numel() == 1:
        t = t.expand(b).clone()
    if t.numel() != b or not bool(torch.isfinite(t).all()) or bool(((t <= 0) | (t > hi)).any()):
        raise FogsimInputError(f"{name}={v!r}: expected a value in (0, {hi:g}] or one per image ({b})")
    return t


# -- exposure ----------------------------------------------------------------------------------

def log_average_luminance(lum: torch.Tensor, low: float = 0.01, high: float = 0.99,
                          delta: float = 1e-4) -> torch.Tensor:
    """(B,) Reinhard log-average luminance of each image (between the percentiles), as
    :func:`fogsim.render.exposure.log_average_luminance` on every 4th pixel (H, W >= 64)."""
    with torch.no_grad():
        sub = lum[:, :, ::4, ::4] if min(lum.shape[2:]) >= 64 else lum
        w = torch.tensor(_LUMA, dtype=torch.float64, device=lum.device).view(1, 3, 1, 1)
        y = (sub.double() * w).sum(1).flatten(1).clamp_min(0.0)
        q = torch.quantile(y, torch.tensor([low, high], dtype=torch.float64, device=y.device), dim=1)
        sel = (y >= q[0][:, None]) & (y <= q[1][:, None])
        logs = torch.log(delta + y)
        n = sel.sum(1)
        mean_sel = (logs * sel).sum(1) / n.clamp_min(1)
        return torch.exp(torch.where(n > 0, mean_sel, logs.mean(1)))


def _exposure_per_s(lum: torch.Tensor | float, camera: CameraModel):
    """Sensor-plane exposure per second, pi L T / (4 N^2)."""
    return lum * (math.pi * camera.lens_transmittance / (4.0 * camera.f_number ** 2))


def auto_exposure_torch(lum_cd_m2: torch.Tensor, camera: CameraModel,
                        iso: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """(B,) exposure times and ISOs of the auto exposure (the formula of
    :func:`fogsim.camera.camera_model.auto_exposure_s`); with ``iso`` (B,) given, the times for
    those ISOs (at least the sensor's base ISO), at most ``max_exposure_s``."""
    lavg = log_average_luminance(lum_cd_m2).clamp_min(1e-9)
    base = camera.sensor.base_iso if camera.sensor is not None else 100.0
    if iso is not None:
        s = iso.to(torch.float64).clamp_min(base) if camera.sensor is not None else iso.to(torch.float64)
        t = camera.key * (ISO_SATURATION_CONSTANT / s) / _exposure_per_s(lavg, camera)
        return t.clamp_max(camera.max_exposure_s), s
    t = camera.key * (ISO_SATURATION_CONSTANT / base) / _exposure_per_s(lavg, camera)
    over = t > camera.max_exposure_s
    iso = torch.where(over, (base * t / camera.max_exposure_s).clamp_max(max(camera.max_iso, base)),
                      torch.full_like(t, base))
    return torch.where(over, torch.full_like(t, camera.max_exposure_s), t), iso


# -- optics ------------------------------------------------------------------------------------

def _border_index(n: int, lo: int, hi: int, mode: str, device) -> torch.Tensor:
    """Source indices of ``range(-lo, n + hi)`` for a border ``mode``: ``"reflect"``
    (cv2.BORDER_REFLECT, ``fedcba|abcdefgh|hgfedcb``) or ``"reflect101"`` (cv2.BORDER_REFLECT_101,
    ``gfedcb|abcdefgh|gfedcba``), both repeated for a reach beyond the image as OpenCV does."""
    i = torch.arange(-lo, n + hi, device=device)
    if mode == "reflect":
        m = torch.remainder(i, 2 * n)
        return torch.where(m >= n, 2 * n - 1 - m, m)
    if n == 1:
        return torch.zeros_like(i)
    m = torch.remainder(i, 2 * n - 2)
    return torch.where(m >= n, 2 * n - 2 - m, m)


def _pad(x: torch.Tensor, ry: int, rx: int, border: str) -> torch.Tensor:
    """Pad the last two axes by ``ry`` rows and ``rx`` columns on each side: ``"black"`` (zeros),
    ``"reflect"`` or ``"reflect101"`` (:func:`_border_index`; any reach)."""
    if border == "black":
        return F.pad(x, (rx, rx, ry, ry))
    for dim, r in ((x.ndim - 2, ry), (x.ndim - 1, rx)):
        n = x.shape[dim]
        if r == 0:
            continue
        o = 0 if border == "reflect" else 1
        if r + o <= n:  # mirrored strips (cheaper than a gather)
            lo = x.narrow(dim, o, r).flip(dim)
            hi = x.narrow(dim, n - r - o, r).flip(dim)
            x = torch.cat([lo, x, hi], dim)
        else:
            x = x.index_select(dim, _border_index(n, r, r, border, x.device))
    return x


def _taps(xp: torch.Tensor, k, dim: int, n: int) -> torch.Tensor:
    """Correlate the padded ``xp`` with the 1-D taps ``k`` along ``dim`` (output length ``n``):
    shifted slices summed (faster than a depthwise convolution on CPU, as fast on GPU)."""
    out = xp.narrow(dim, 0, n) * float(k[0])
    for i in range(1, len(k)):
        if k[i] != 0:
            out.add_(xp.narrow(dim, i, n), alpha=float(k[i]))  # fused multiply-add
    return out


def _separable(x: torch.Tensor, kx: np.ndarray, ky: np.ndarray, border: str) -> torch.Tensor:
    """Separable (symmetric) kernels ``kx`` along W and ``ky`` along H of every channel, the
    border of cv2.sepFilter2D (``reflect``: BORDER_REFLECT, ``black``: zeros)."""
    h, w = x.shape[-2:]
    rx, ry = (len(kx) - 1) // 2, (len(ky) - 1) // 2
    x = _taps(_pad(x, 0, rx, border), kx, x.ndim - 1, w)
    return _taps(_pad(x, ry, 0, border), ky, x.ndim - 2, h)


#: 2-D kernels with more taps than this are applied by FFT (torch.fft) instead of conv2d.
_FFT_TAPS = 441


def _correlate(xp: torch.Tensor, kern: torch.Tensor) -> torch.Tensor:
    """Valid 2-D convolution of the padded ``xp`` (B, C, Hp, Wp) with one kernel per channel
    ``kern`` (C, kh, kw): depthwise ``F.conv2d`` of the flipped kernel, or for large kernels the
    same by FFT (circular convolution of period (Hp, Wp), whose valid part does not wrap)."""
    c, kh, kw = kern.shape
    hp, wp = xp.shape[-2:]
    if kh * kw <= _FFT_TAPS:
        return F.conv2d(xp, kern.flip(-2, -1).unsqueeze(1), groups=c)
    kp = F.pad(kern, (0, wp - kw, 0, hp - kh))
    s = _fft_scale(xp)
    z = torch.fft.irfft2(torch.fft.rfft2(xp / s) * torch.fft.rfft2(kp), s=(hp, wp))
    return z[..., kh - 1:, kw - 1:] * s


def _fft_scale(x: torch.Tensor) -> torch.Tensor:
    """(B, 1, 1, 1) power of two per image to divide ``x`` by before an FFT (and multiply after):
    1, or for radiance above :data:`~fogsim.camera.optics.PRESCALE_ABOVE` the power of two at or
    below its maximum (the FFT's sums would overflow float32 otherwise; a power of two scales
    exactly). Computed on the device: no sync."""
    with torch.no_grad():
        top = x.detach().flatten(1).amax(1).to(torch.float64)
        s = torch.where(top > PRESCALE_ABOVE, torch.exp2(torch.floor(torch.log2(top.clamp_min(1.0)))),
                        torch.ones_like(top))
    return s.to(x.dtype).view(-1, *([1] * (x.ndim - 1)))


def _mirror_symmetric(k: np.ndarray) -> bool:
    return bool(np.allclose(k, k[::-1, :], rtol=1e-12, atol=0.0)
                and np.allclose(k, k[:, ::-1], rtol=1e-12, atol=0.0))


def _filter2d(x: torch.Tensor, kernels: list[np.ndarray], border: str) -> torch.Tensor:
    r"""Convolve channel c of ``x`` (B, C, H, W) with ``kernels[c]`` (odd-sized, centred; one
    kernel is used for every channel), the border of :func:`fogsim.camera.optics._filter`.

    ``black``: zeros outside. ``reflect``: the light that would leave the frame stays inside
    (sum conserved); for kernels symmetric about both axes that is a BORDER_REFLECT-padded
    convolution, otherwise (a diagonal motion) the light a pixel would send out of the frame stays
    in that pixel (:func:`fogsim.camera.optics._kept_border_conv`): the zero-border convolution
    plus each pixel times the share of its kernel that fell outside, so a uniform image stays
    uniform.
    """
    c = x.shape[1]
    ks = list(kernels) if len(kernels) == c else [kernels[0]] * c
    ry = max(k.shape[0] for k in ks) // 2
    rx = max(k.shape[1] for k in ks) // 2
    if ry == 0 and rx == 0:
        return x * torch.as_tensor(np.array([float(k[0, 0]) for k in ks]), dtype=x.dtype,
                                   device=x.device).view(1, c, 1, 1)
    kern = np.zeros((c, 2 * ry + 1, 2 * rx + 1))
    for i, k in enumerate(ks):
        oy, ox = ry - k.shape[0] // 2, rx - k.shape[1] // 2
        kern[i, oy:oy + k.shape[0], ox:ox + k.shape[1]] = k
    kt = torch.as_tensor(kern, dtype=x.dtype, device=x.device)
    if border == "black" or all(_mirror_symmetric(k) for k in ks):
        return _correlate(_pad(x, ry, rx, border), kt)
    h, w = x.shape[-2:]
    out = _correlate(_pad(x, ry, rx, "black"), kt)
    cover = _correlate(_pad(x.new_ones(1, c, h, w), ry, rx, "black"), kt)  # kernel share inside
    lost = (kt.sum((-2, -1)).view(1, c, 1, 1) - cover).clamp_min(0)
    if h > 2 * ry and w > 2 * rx:  # exactly 0 in the interior (no rounding left there)
        lost[..., ry:h - ry, rx:w - rx] = 0
    return out + x * lost


def _depth_defocus(x: torch.Tensor, depth_m, p, border: str) -> torch.Tensor:
    """Thin-lens defocus per image (:func:`fogsim.camera.optics.apply_depth_defocus`): the
    circle of confusion of each pixel (:func:`~fogsim.camera.optics.circle_of_confusion_px`),
    capped; ``layers`` radii between its extremes, each pixel's light split linearly between the
    two nearest, :math:`L' = \\sum_k (w_k L) * \\mathrm{disc}_{\\rho_k}`. The depth is not
    differentiated (it sets the kernels)."""
    outs = []
    for i in range(x.shape[0]):
        r = np.minimum(circle_of_confusion_px(depth_m[i], focus_distance_m=p.focus_distance_m,
                                              f_number=p.f_number, focal_length_mm=p.focal_length_mm,
                                              pixel_pitch_um=p.pixel_pitch_um), p.defocus_max_radius_px)
        img = x[i:i + 1]
        lo, hi = float(r.min()), float(r.max())
        if hi - lo < 1e-3 or p.defocus_layers == 1:
            outs.append(_filter2d(img, [disc_kernel((lo + hi) / 2)], border))
            continue
        levels = np.linspace(lo, hi, p.defocus_layers)
        step = levels[1] - levels[0]
        acc = None
        for rho in levels:
            wgt = np.clip(1.0 - np.abs(r - rho) / step, 0.0, 1.0)
            if not wgt.any():
                continue
            wt = torch.as_tensor(wgt, device=x.device).to(x.dtype)  # numpy: astype(img.dtype)
            part = _filter2d(img * wt, [disc_kernel(rho)], border)
            acc = part if acc is None else acc + part
        outs.append(acc)
    return torch.cat(outs, 0)


def _check_depth(depth_m: Any, b: int, h: int, w: int) -> np.ndarray:
    """(B, H, W) float64 depth on the host (it sets kernels: no gradient) from a tensor or array
    of shape (B, H, W), (B, 1, H, W) or (H, W) (one map for every image)."""
    if isinstance(depth_m, torch.Tensor):
        depth_m = depth_m.detach().cpu().double().numpy()
    z = np.asarray(depth_m)
    if z.dtype.kind not in "fiu":
        raise FogsimInputError(f"depth_m: expected a numeric z-depth map in metres, got dtype {z.dtype}")
    if z.ndim == 4 and z.shape[1] == 1:
        z = z[:, 0]
    if z.ndim == 2:
        z = np.broadcast_to(z, (b,) + z.shape)
    if z.shape != (b, h, w):
        raise FogsimInputError(f"depth_m: expected a (B, H, W) = {(b, h, w)} z-depth map in metres, "
                               f"got shape {z.shape}")
    z = z.astype(np.float64)
    if np.isnan(z).any() or (z <= 0).any():
        raise FogsimInputError("depth_m: expected z-depth > 0 m (inf for sky), got NaN or <= 0")
    return z


def _halve(a: torch.Tensor, size_hw: tuple[int, int]) -> torch.Tensor:
    """Area average to ``size_hw`` (cv2 INTER_AREA; an exact halving is the 2 x 2 mean, as numpy's
    INTER_LINEAR at a factor of 2): per axis, the pair mean or the overlap weights of a cell of
    n / m input pixels."""
    for dim, m in ((a.ndim - 2, size_hw[0]), (a.ndim - 1, size_hw[1])):
        n = a.shape[dim]
        if n == m:
            continue
        if n == 2 * m:
            a = 0.5 * (a.narrow(dim, 0, 2 * m).unflatten(dim, (m, 2)).sum(dim + 1))
            continue
        idx, wgt = _area_taps(n, m)
        idx_t = torch.as_tensor(idx, device=a.device)
        wgt_t = torch.as_tensor(wgt, device=a.device).to(a.dtype)
        shape = [1] * a.ndim
        shape[dim] = m
        out = None
        for j in range(idx.shape[1]):
            term = a.index_select(dim, idx_t[:, j]) * wgt_t[:, j].view(shape)
            out = term if out is None else out + term
        a = out
    return a


@functools.lru_cache(maxsize=32)
def _area_taps(n: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """INTER_AREA from n to m samples: output i averages the input interval
    [i n / m, (i + 1) n / m); (m, K) source indices and weights (overlap / cell length)."""
    s = n / m
    rows = []
    for i in range(m):
        a, b = i * s, (i + 1) * s
        taps = [(j, (min(b, j + 1) - max(a, j)) / s) for j in range(math.floor(a), min(n, math.ceil(b)))]
        rows.append([t for t in taps if t[1] > 1e-12])
    k = max(len(r) for r in rows)
    idx = np.zeros((m, k), np.int64)
    wgt = np.zeros((m, k))
    for i, r in enumerate(rows):
        for j, (src, wt) in enumerate(r):
            idx[i, j], wgt[i, j] = src, wt
    return idx, wgt


def _sums(a: torch.Tensor) -> torch.Tensor:
    return a.double().sum((2, 3))


def _upsample(a: torch.Tensor, size_hw: tuple[int, int]) -> torch.Tensor:
    """cv2.resize INTER_LINEAR (half-pixel centres, edge clamped) = bilinear, align_corners=False."""
    if tuple(a.shape[-2:]) == tuple(size_hw):
        return a
    return F.interpolate(a, size=size_hw, mode="bilinear", align_corners=False)


def _fft_glare(src: torch.Tensor, sy: float, sx: float, n: float, r0: float, border: str) -> torch.Tensor:
    """The glare tail P (the OTF of numpy's :func:`~fogsim.camera.optics._glare_otf`, over every
    pixel offset, sum 1) by FFT on the (2h, 2w) period-2N mirror extension (reflect) or the
    zero-padded copy (black)."""
    h, w = src.shape[-2:]
    otf = torch.as_tensor(_glare_otf(h, w, sy, sx, n, r0), device=src.device)
    if border == "reflect":
        top = torch.cat([src, src.flip(-1)], -1)
        ext = torch.cat([top, top.flip(-2)], -2)
    else:
        ext = F.pad(src, (0, w, 0, h))
    s = _fft_scale(src)
    spec = torch.fft.rfft2(ext / s)
    return torch.fft.irfft2(spec * otf.to(spec.dtype), s=(2 * h, 2 * w))[..., :h, :w] * s


def _scatter(img: torch.Tensor, hi: torch.Tensor, threshold: torch.Tensor | None, p) -> torch.Tensor:
    """Bloom and veiling glare (numpy's :func:`~fogsim.camera.optics._scatter`):

    .. math:: L' = (1 - f)\\,[L - bE + b\\,(E * B)] + (1 - a)\\,[f_u \\bar L + f_t\\,(L * P)],
              \\quad E = \\max(L - T, 0),\\ f = f_u + f_t

    on the same area-averaged pyramid, with the same levels, Gaussians, coarse-to-fine sum and
    flux scaling. Bloom is on for an image whose maximum ``hi`` exceeds its threshold ``T``;
    images that differ in that run as two sub-batches (the pyramid's structure depends on it).
    """
    fu, ft, b = p.glare_uniform_fraction, p.glare_psf_fraction, p.bloom_fraction
    on = torch.zeros(img.shape[0], dtype=torch.bool) if threshold is None or b <= 0 else \
        (hi.double().cpu() > threshold.double().cpu())
    if fu + ft <= 0 and not bool(on.any()):
        return img
    if bool(on.all()) or not bool(on.any()):
        return _scatter_group(img, threshold if bool(on.all()) else None, p)
    i_on = torch.nonzero(on).flatten().to(img.device)
    i_off = torch.nonzero(~on).flatten().to(img.device)
    a = _scatter_group(img.index_select(0, i_on), threshold.to(img.device).index_select(0, i_on), p)
    c = _scatter_group(img.index_select(0, i_off), None, p)
    return torch.zeros_like(img).index_copy(0, i_on, a).index_copy(0, i_off, c)


def _scatter_group(img: torch.Tensor, threshold: torch.Tensor | None, p) -> torch.Tensor:
    """:func:`_scatter` for a batch that all bloom (``threshold`` (B,)) or none (None)."""
    fu, ft, b = p.glare_uniform_fraction, p.glare_psf_fraction, p.bloom_fraction
    absorbed, border = p.glare_absorbed_fraction, p.border
    f = fu + ft
    if threshold is None and f <= 0:
        return img
    bsz, ch, h_full, w_full = img.shape
    sizes = [(h_full, w_full)]
    for _ in range(_MAX_LEVEL):
        hh, ww = sizes[-1]
        sizes.append(((hh + 1) // 2, (ww + 1) // 2))

    def cells(lev: int) -> float:  # full-resolution pixels per cell of a level
        return (h_full * w_full) / (sizes[lev][0] * sizes[lev][1])

    pyr_l = [img]

    def l_level(lev: int) -> torch.Tensor:
        while len(pyr_l) <= lev:
            pyr_l.append(_halve(pyr_l[-1], sizes[len(pyr_l)]))
        return pyr_l[lev]

    parts: dict[int, list] = {}
    flux = torch.zeros(bsz, ch, dtype=torch.float64, device=img.device)

    def add(lev: int, spread: torch.Tensor, coef: float) -> None:
        nonlocal flux
        flux = flux + coef * _sums(spread) * cells(lev)
        parts.setdefault(lev, []).append((spread, coef))

    base = None
    if threshold is not None:
        sigmas, weights = p.bloom_sigmas_px, p.bloom_weights
        levels = []
        for sig in sigmas:
            lev = 0
            while (lev < _MAX_LEVEL and 2 ** (lev + 1) <= min(sig / 2, sig / 4 + 1)
                   and min(sizes[lev + 1]) >= 8):
                lev += 1
            levels.append(lev)
        t = threshold.to(device=img.device, dtype=torch.float32).to(img.dtype).view(bsz, 1, 1, 1)
        m = torch.minimum(img, t)
        base = m if b == 1 else (1 - f) * (1 - b) * img + (1 - f) * b * m
        if min(levels) == 0:
            pyr_e = [img - m]
        else:  # E at 1/2 from the averages of L and min(L, T), as numpy
            pyr_e = [None, (l_level(1) - _halve(m, sizes[1])).clamp_min(0.0)]
        for lev in range(len(pyr_e), max(levels) + 1):
            pyr_e.append(_halve(pyr_e[-1], sizes[lev]))
        wsum = float(sum(weights))
        for sig, wgt, lev in zip(sigmas, weights, levels):
            if wgt == 0:
                continue
            s = 2.0 ** lev
            sig_low = sig if lev == 0 else math.sqrt(sig * sig - s * s / 6) / s
            g = gaussian_kernel(sig_low)
            add(lev, _separable(pyr_e[lev], g, g, border), (1 - f) * b * wgt / wsum)
    veil = None
    if ft > 0:
        lev = 0
        while max(sizes[lev]) > _GLARE_MAX_SIDE and lev < _MAX_LEVEL:
            lev += 1
        hh, ww = sizes[lev]
        add(lev, _fft_glare(l_level(lev), h_full / hh, w_full / ww, p.glare_tail_exponent,
                            p.glare_core_px, border), (1 - absorbed) * ft)
    if fu > 0:
        top = len(pyr_l) - 1
        veil = (1 - absorbed) * fu * _sums(pyr_l[top]) * cells(top) / (h_full * w_full)
        flux = flux + veil * (h_full * w_full)
    if not parts:  # the uniform veil alone
        return (1 - f) * img + veil.to(img.dtype).view(bsz, ch, 1, 1)
    order = sorted(parts, reverse=True)
    acc = None
    for lev in range(order[0], order[-1] - 1, -1):
        if acc is not None:
            acc = _upsample(acc, sizes[lev])
        for spread, coef in parts.get(lev, ()):
            acc = spread * coef if acc is None else acc + coef * spread
        if veil is not None and lev == order[0]:
            acc = acc + veil.to(acc.dtype).view(bsz, ch, 1, 1)
    up = _upsample(acc, (h_full, w_full))
    predicted = _sums(up)
    scale = torch.where(predicted > 0, flux / torch.where(predicted > 0, predicted, 1.0), 0.0)
    up = up * scale.to(up.dtype).view(bsz, ch, 1, 1)
    if base is None:
        return (1 - f) * img + up
    return (base * (1 - f) if b == 1 else base) + up


@functools.lru_cache(maxsize=4)
def _remap_grids(h: int, w: int, cam: tuple, coeffs: tuple, ca: tuple, intrinsics_key, device: str,
                 dtype: torch.dtype) -> tuple[torch.Tensor, ...]:
    """grid_sample grids (H, W, 2) for R, G, B (or one shared): numpy's source maps (the
    distortion map of :func:`~fogsim.camera.optics.distortion_source_map`, each channel magnified
    about the principal point by 1 / (1 + a_c) for lateral CA) in grid_sample's normalised
    coordinates with ``align_corners=True`` (-1 and 1 are the centres of the first and last
    pixel, OpenCV's 0-based pixel centres)."""
    _, _, cx, cy = cam
    if any(coeffs):
        ux, uy = distortion_source_map((h, w), coeffs, intrinsics_key[0])
        if any(ca):  # numpy's float32 arithmetic of the per-channel maps
            maps = [((np.float32(cx) + (ux - np.float32(cx)) * np.float32(1.0 / (1.0 + c))),
                     (np.float32(cy) + (uy - np.float32(cy)) * np.float32(1.0 / (1.0 + c))))
                    if c else (ux, uy) for c in (ca[0], 0.0, ca[1])]
        else:
            maps = [(ux, uy)]
        maps = [(a.astype(np.float64), b.astype(np.float64)) for a, b in maps]
    else:  # CA alone: cv2.warpAffine's exact affine source position
        xs, ys = np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64)
        maps = []
        for c in (ca[0], 0.0, ca[1]):
            s = 1.0 / (1.0 + c)
            mx = np.broadcast_to((cx + (xs - cx) * s)[None, :], (h, w))
            my = np.broadcast_to((cy + (ys - cy) * s)[:, None], (h, w))
            maps.append((mx, my))
    grids = []
    for mx, my in maps:
        g = np.stack([2.0 * mx / (w - 1) - 1.0, 2.0 * my / (h - 1) - 1.0], -1)
        grids.append(torch.as_tensor(g, device=device).to(dtype))
    return tuple(grids)


def _finish(x: torch.Tensor, p, intrinsics) -> torch.Tensor:
    """Vignetting, then lateral CA and distortion: bilinear ``F.grid_sample`` per channel on
    numpy's maps (OpenCV 5's remap / warpAffine sample at the exact float position; tested to
    1e-7), ``padding_mode`` zeros for ``distortion_border="black"``, border (edge replicated) for
    ``"replicate"`` and for CA alone."""
    h, w = x.shape[-2:]
    fx, fy, cx, cy = _camera((h, w, 3), intrinsics)
    if p.natural_vignetting or any(p.vignetting_k):
        ax = ((torch.arange(w, dtype=torch.float64, device=x.device) - cx) / fx) ** 2
        ay = ((torch.arange(h, dtype=torch.float64, device=x.device) - cy) / fy) ** 2
        r2 = ay[:, None] + ax[None, :]
        v = 1.0 / (1.0 + r2) ** 2 if p.natural_vignetting else torch.ones_like(r2)
        k = p.vignetting_k
        if any(k):
            v = v * torch.clamp(1.0 + r2 * (k[0] + r2 * (k[1] + r2 * k[2])), min=0.0)
        x = x * v.to(x.dtype)
    coeffs, ca = tuple(p.distortion_coeffs), tuple(p.lateral_ca_fraction)
    if not any(coeffs) and not any(ca):
        return x
    grids = _remap_grids(h, w, (fx, fy, cx, cy), coeffs, ca, (intrinsics,), str(x.device), x.dtype)
    mode = "border" if (not any(coeffs) or p.distortion_border == "replicate") else "zeros"
    b = x.shape[0]
    if len(grids) == 1:
        return F.grid_sample(x, grids[0].expand(b, h, w, 2), mode="bilinear", padding_mode=mode,
                             align_corners=True)
    planes = [x[:, i:i + 1] if (ca[0], 0.0, ca[1])[i] or any(coeffs) else None for i in range(3)]
    outs = []
    for i in range(3):
        if planes[i] is None:  # CA alone leaves green in place
            outs.append(x[:, i:i + 1])
        else:
            outs.append(F.grid_sample(planes[i], grids[i].expand(b, h, w, 2), mode="bilinear",
                                      padding_mode=mode, align_corners=True))
    return torch.cat(outs, 1)


def apply_optics_torch(x: torch.Tensor, p, *, intrinsics=None, depth_m=None,
                       bloom_threshold: Any = None) -> torch.Tensor:
    r"""The lens of :func:`fogsim.camera.optics.apply_optics` on a batch (B, 3, H, W).

    The same effects, order, kernels (imported from :mod:`fogsim.camera.optics`) and maps:
    Gaussian PSF (an axis-aligned motion joins its separable pass, as in numpy), diffraction
    (Airy kernel per channel), defocus (pillbox or thin-lens layers of ``depth_m``), motion blur,
    bloom and veiling glare on numpy's pyramid, vignetting, lateral CA and distortion
    (``grid_sample`` on numpy's source maps).

    Parameters
    ----------
    x : torch.Tensor (B, 3, H, W) float
        Linear radiance, any non-negative scale.
    p : OpticsParams
    intrinsics : Intrinsics, optional
        None: principal point at the centre, fx = fy = W.
    depth_m : tensor or array (B, H, W), optional
        Planar z-depth in metres for thin-lens defocus (``p.focus_distance_m``).
    bloom_threshold : float or (B,) tensor, optional
        The bloom level per image in the units of ``x`` (None: ``p.bloom_threshold``).
    """
    from fogsim.camera.optics import OpticsParams

    if not isinstance(p, OpticsParams):
        raise FogsimInputError(f"optics: expected an OpticsParams, got {type(p).__name__}")
    if not isinstance(x, torch.Tensor) or x.ndim != 4 or x.shape[1] != 3 or not x.is_floating_point():
        raise FogsimInputError("x: expected a (B, 3, H, W) float tensor of linear radiance, got "
                               f"{type(x).__name__} {tuple(getattr(x, 'shape', ()))}")
    b, _, h, w = x.shape
    fx, fy, _, _ = _camera((h, w, 3), intrinsics)
    hi = x.detach().amax((1, 2, 3))
    out = x
    dx, dy = p.motion_px
    if p.exposure_s > 0 and any(p.angular_velocity_rad_s):
        mx, my = motion_px_from_angular_velocity(p.angular_velocity_rad_s, p.exposure_s, fx, fy)
        dx, dy = dx + mx, dy + my
    motion = motion_kernel((dx, dy)) if dx or dy else None
    if p.psf_sigma_px > 0:
        g = gaussian_kernel(p.psf_sigma_px)
        if motion is not None and min(motion.shape) == 1:  # axis-aligned motion: one separable pass
            m = motion.ravel()
            kx, ky = (np.convolve(g, m), g) if motion.shape[0] == 1 else (g, np.convolve(g, m))
            motion = None
        else:
            kx = ky = g
        out = _separable(out, kx, ky, p.border)
    if p.diffraction:
        out = _filter2d(out, [airy_kernel(p.f_number, lam, p.pixel_pitch_um) for lam in p.wavelengths_nm],
                        p.border)
    if p.focus_distance_m is not None:
        if depth_m is None:
            raise FogsimInputError("depth_m: thin-lens defocus (optics.focus_distance_m) needs a "
                                   "(B, H, W) z-depth map in metres")
        out = _depth_defocus(out, _check_depth(depth_m, b, h, w), p, p.border)
    elif p.defocus_radius_px > 0:
        out = _filter2d(out, [disc_kernel(p.defocus_radius_px)], p.border)
    if motion is not None:
        out = _filter2d(out, [motion], p.border)
    if bloom_threshold is None:
        thr = None if not math.isfinite(p.bloom_threshold) else \
            torch.full((b,), float(p.bloom_threshold), dtype=torch.float64)
    else:
        thr = torch.as_tensor(bloom_threshold, dtype=torch.float64).reshape(-1).expand(b).cpu()
    out = _scatter(out, hi, thr, p)
    return _finish(out, p, intrinsics)


# -- colour filter, ISP helpers ----------------------------------------------------------------

def _site_masks(pattern: str, h: int, w: int, device, dtype) -> torch.Tensor:
    """(3, H, W) 0/1 masks of the R, G, B sites of the Bayer pattern."""
    tile = bayer_channel_tile(pattern)
    m = torch.zeros(3, h, w, dtype=dtype, device=device)
    for dy in (0, 1):
        for dx in (0, 1):
            m[int(tile[dy, dx]), dy::2, dx::2] = 1.0
    return m


def _color_matrix(x: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
    """``M @ rgb`` per pixel of (B, 3, H, W) (a batched matmul: faster than a 1 x 1 convolution)."""
    return torch.matmul(m, x.flatten(2)).view_as(x)


def _camera_response(x: torch.Tensor, camera: CameraModel, masks: torch.Tensor) -> torch.Tensor:
    """Linear sRGB -> raw response of each site (inverse CCM, inverse WB, mosaic): (B, 1, H, W)."""
    mt = torch.as_tensor(_response_matrix(camera.isp), dtype=x.dtype, device=x.device)
    cam = _color_matrix(x, mt).clamp_min(0.0)
    return (cam * masks).sum(1, keepdim=True)


def demosaic_bilinear(mosaic: torch.Tensor, pattern: str = "RGGB") -> torch.Tensor:
    """Bilinear demosaic (B, 1, H, W) -> (B, 3, H, W): measured sites kept, each missing colour the
    mean of its 2 or 4 nearest same-colour sites (reflected border, the phase kept). R and B: the
    masked plane filtered with [1/2, 1, 1/2] x [1/2, 1, 1/2]; G: with the cross
    [[0, 1/4, 0], [1/4, 1, 1/4], [0, 1/4, 0]]."""
    _, _, h, w = mosaic.shape
    masks = _site_masks(pattern, h, w, mosaic.device, mosaic.dtype)
    planes = F.pad(mosaic * masks.unsqueeze(0), (1, 1, 1, 1), mode="reflect")  # (B, 3, H+2, W+2)
    rb = planes[:, 0::2]
    rb = _taps(_taps(rb, (0.5, 1.0, 0.5), 3, w), (0.5, 1.0, 0.5), 2, h)
    g = planes[:, 1:2]
    gc = g[:, :, 1:-1]
    g = (g[:, :, 1:-1, 1:-1] + 0.25 * (g[:, :, :-2, 1:-1] + g[:, :, 2:, 1:-1]
                                       + gc[:, :, :, :-2] + gc[:, :, :, 2:]))
    return torch.cat([rb[:, :1], g, rb[:, 1:]], 1)


def demosaic_edge_aware(mosaic: torch.Tensor, pattern: str = "RGGB") -> torch.Tensor:
    """Edge-aware demosaic (B, 1, H, W) -> (B, 3, H, W), the rule of OpenCV's ``Bayer*2RGB_EA``
    (what :func:`fogsim.camera.isp.demosaic` runs for ``"edge_aware"``) in float: measured sites
    kept; green at a red or blue site the mean of the vertical pair where the horizontal
    difference is larger, else of the horizontal pair; at a green site the colour of its row's
    other sites the mean of the horizontal pair and the third colour the mean of the vertical
    pair; red at blue sites and blue at red ones the mean of the 4 diagonals. Reflected border
    (BORDER_REFLECT_101, as the numpy ISP pads before OpenCV). OpenCV rounds each mean to its
    integer codes (16-bit in the ISP): within 1/65535 of this; the direction of the green pair
    is chosen on those codes, as OpenCV chooses it (the codes of the white level's scale,
    ``floor(65535 v + 1/2)``, also above it, where the numpy ISP demosaics in float by this rule:
    :func:`fogsim.camera._isp_kernels.demosaic_float`)."""
    _, _, h, w = mosaic.shape
    masks = _site_masks(pattern, h, w, mosaic.device, mosaic.dtype)
    r_site, g_site, b_site = masks[0], masks[1], masks[2]
    p = F.pad(mosaic, (1, 1, 1, 1), mode="reflect")
    left, right = p[:, :, 1:-1, :-2], p[:, :, 1:-1, 2:]
    up, down = p[:, :, :-2, 1:-1], p[:, :, 2:, 1:-1]
    horiz, vert = 0.5 * (left + right), 0.5 * (up + down)
    diag = 0.25 * (p[:, :, :-2, :-2] + p[:, :, :-2, 2:] + p[:, :, 2:, :-2] + p[:, :, 2:, 2:])
    # the direction is chosen on the 16-bit codes OpenCV compares (the numpy ISP's codes of the
    # white level's scale, round half up, in float32; not clipped above 1, where numpy's float
    # demosaic compares the same codes): compared in float, gradients within one code of each
    # other picked the other pair, 0.3 of full scale apart at that pixel
    q = p.detach().to(torch.float32) * 65535.0
    q.clamp_(min=0.0).add_(0.5).floor_()
    ql, qr = q[:, :, 1:-1, :-2], q[:, :, 1:-1, 2:]
    qu, qd = q[:, :, :-2, 1:-1], q[:, :, 2:, 1:-1]
    g_est = torch.where((ql - qr).abs() > (qd - qu).abs(), vert, horiz)
    row_r = (r_site.amax(1, keepdim=True) > 0).to(mosaic.dtype)  # rows that hold red sites
    at_g_r = row_r * horiz + (1 - row_r) * vert  # red at a green site: its row's or its column's pair
    at_g_b = (1 - row_r) * horiz + row_r * vert
    red = r_site * mosaic + b_site * diag + g_site * at_g_r
    green = g_site * mosaic + (1 - g_site) * g_est
    blue = b_site * mosaic + r_site * diag + g_site * at_g_b
    return torch.cat([red, green, blue], 1)


def _tone(x: torch.Tensor, curve: str) -> torch.Tensor:
    x = x.clamp(0.0, 1.0)
    if curve == "srgb":
        return torch.where(x <= 0.0031308, 12.92 * x,
                           1.055 * torch.clamp(x, min=0.0031308) ** (1.0 / 2.4) - 0.055)
    if curve == "brooks":
        g = torch.clamp(x, min=GAMMA_FLOOR) ** (1.0 / BROOKS_GAMMA)
        return 3.0 * g * g - 2.0 * g * g * g
    return x


def _unsharp(x: torch.Tensor, amount: float, sigma: float) -> torch.Tensor:
    r = max(1, round(sigma * 8 + 1) | 1) // 2  # cv2.GaussianBlur's float kernel size
    t = np.arange(-r, r + 1, dtype=np.float64)
    g = np.exp(-0.5 * (t / sigma) ** 2)
    g /= g.sum()
    h, w = x.shape[2:]
    blur = _taps(_pad(x, 0, r, "reflect101"), g, 3, w)
    blur = _taps(_pad(blur, r, 0, "reflect101"), g, 2, h)
    return x + amount * (x - blur)


def bilateral_torch(x: torch.Tensor, sigma_color: float, radius_px: int) -> torch.Tensor:
    r"""OpenCV's ``cv2.bilateralFilter`` on float images (B, C, H, W), per image:

    .. math:: o(p) = \frac{\sum_q w_{pq} I(q)}{\sum_q w_{pq}}, \qquad
              w_{pq} = e^{-|p - q|^2 / 2 r^2}\, e^{-\|I(p) - I(q)\|_1^2 / 2 \sigma_c^2},
              \qquad |p - q| \le r

    over the disc of radius ``radius_px`` = r (the window of diameter 2r + 1 with its corners
    dropped, as OpenCV does), space sigma r, range sigma ``sigma_color`` on the L1 colour distance
    (the sum of the channels' absolute differences, OpenCV's colour metric), border
    BORDER_REFLECT_101. OpenCV reads the range weight from a 4096-bin-per-channel table with
    linear interpolation; the exact exponential here differs from it by about 1e-7. An image
    that is constant (range below float32 epsilon) is returned as is, as OpenCV does.
    Accumulated offset by offset (shifted slices, the memory of a few images; equivalent to
    ``unfold`` over the window), differentiable.

    References
    ----------
    .. [1] C. Tomasi, R. Manduchi, "Bilateral filtering for gray and color images", ICCV 1998.
    .. [2] OpenCV, ``cv::bilateralFilter`` (imgproc/src/bilateral_filter).
    """
    r = int(radius_px)
    h, w = x.shape[2:]
    xp = _pad(x, r, r, "reflect101")
    color = -0.5 / (float(sigma_color) ** 2)
    num = x.clone()  # the centre: weight 1
    den = torch.ones_like(x[:, :1])
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            if (dy == 0 and dx == 0) or math.sqrt(dy * dy + dx * dx) > r:
                continue
            q = xp[:, :, r + dy:r + dy + h, r + dx:r + dx + w]
            d1 = (q - x).abs().sum(1, keepdim=True)  # L1 colour distance
            space = -(dy * dy + dx * dx) / (2.0 * r * r)  # log of the space weight
            wgt = torch.exp(torch.addcmul(torch.full_like(d1, space), d1, d1, value=color))
            num.addcmul_(wgt, q)
            den.add_(wgt)
    out = num / den
    with torch.no_grad():
        flat = (x.amax((1, 2, 3)) - x.amin((1, 2, 3))) < float(np.finfo(np.float32).eps)
    return torch.where(flat.view(-1, 1, 1, 1), x, out)


def jpeg_torch(x: torch.Tensor, quality: int) -> torch.Tensor:
    """JPEG round trip of sRGB (B, 3, H, W) in [0, 1] (numpy's
    :func:`~fogsim.camera.isp.jpeg_roundtrip`): 8-bit codes ``floor(255 x + 0.5)`` (clipped),
    ``torchvision.io.encode_jpeg`` at ``quality`` (libjpeg, baseline, 4:2:0) and
    ``decode_jpeg`` on the CPU, codes / 255 back on ``x``'s device. Not differentiable: the
    gradient passes straight through (``x + (jpeg(x) - x).detach()``)."""
    try:
        from torchvision.io import decode_jpeg, encode_jpeg
    except ImportError as e:  # pragma: no cover - the torchvision extra missing
        raise FogsimInputError("isp.jpeg_quality: the torch JPEG needs torchvision "
                               "(pip install fogsim[torchvision])") from e
    with torch.no_grad():
        codes = torch.floor(x.detach().double().mul(255.0).clamp(0.0, 255.0) + 0.5)
        codes = codes.to(torch.uint8).cpu()
        dec = [decode_jpeg(encode_jpeg(codes[i].contiguous(), quality=int(quality)))
               for i in range(codes.shape[0])]
        y = torch.stack(dec).to(device=x.device, dtype=x.dtype) / 255.0
    return x + (y - x.detach())


def process_torch(raw: torch.Tensor, camera: CameraModel) -> torch.Tensor:
    """The ISP (:func:`fogsim.camera.isp.process`, bilinear or edge-aware demosaic): raw mosaic
    (B, 1, H, W), 0 = black, 1 = white -> sRGB (B, 3, H, W) in [0, 1]: white balance, demosaic,
    colour matrix, tone curve, then the optional bilateral denoise, unsharp mask and JPEG."""
    isp = camera.isp
    h, w = raw.shape[2:]
    masks = _site_masks(isp.bayer_pattern, h, w, raw.device, raw.dtype)
    gains = torch.as_tensor(np.asarray(isp.wb_gains_rgb, np.float64), dtype=raw.dtype, device=raw.device)
    x = raw * (masks * gains.view(3, 1, 1)).sum(0)
    # no negative light reaches the demosaic (numpy's 16-bit codes clip at 0); with
    # clip_highlights the white balanced values are also clipped at min(1, min gain), where a
    # saturated site stays neutral (ISPParams.highlight_level)
    x = x.clamp(0.0, isp.highlight_level) if isp.clip_highlights else x.clamp_min(0.0)
    x = (demosaic_edge_aware if isp.demosaic_method == "edge_aware" else demosaic_bilinear)(x, isp.bayer_pattern)
    ccm = torch.as_tensor(np.asarray(isp.ccm_cam_to_srgb, np.float64), dtype=raw.dtype, device=raw.device)
    x = _color_matrix(x, ccm).clamp(0.0, 1.0)
    x = _tone(x, isp.tone_curve)
    if isp.denoise_method == "bilateral":
        x = bilateral_torch(x, float(isp.denoise_strength), int(isp.denoise_radius_px))
    if isp.sharpen_amount > 0:
        x = _unsharp(x, float(isp.sharpen_amount), float(isp.sharpen_radius_px)).clamp(0.0, 1.0)
    if isp.jpeg_quality is not None:
        x = jpeg_torch(x.clamp(0.0, 1.0), int(isp.jpeg_quality))
    return x.clamp(0.0, 1.0)


# -- sensor ------------------------------------------------------------------------------------

def _sensor(h_lux_s: torch.Tensor, camera: CameraModel, t: torch.Tensor, iso: torch.Tensor,
            generator: torch.Generator | None) -> torch.Tensor:
    """Sensor-plane exposure (B, 1, H, W) lux-s -> normalised raw (0 black, 1 white), per image
    exposure ``t`` and ISO ``iso`` ((B,))."""
    sp = camera.sensor
    b, _, hh, ww = h_lux_s.shape
    dev, dt = h_lux_s.device, h_lux_s.dtype
    pat = fixed_pattern(sp, (hh, ww))

    def z(a):
        return torch.as_tensor(np.array(a, dtype=np.float32), device=dev).to(dt)

    view = (b, 1, 1, 1)
    factor = sp.dark_current_factor
    dark_e = (sp.dark_current_e_per_s * factor * t).to(dt).view(view)
    mu = h_lux_s * float(sp.electrons_per_lux_s)
    if sp.prnu_fraction > 0:
        mu = mu * torch.clamp(1.0 + float(sp.prnu_fraction) * z(pat.prnu_z), min=0.0)
    mu = mu + dark_e
    if sp.hot_pixel_fraction > 0 and sp.hot_pixel_dark_current_e_per_s > 0:
        hot = (z(pat.hot_u) < sp.hot_pixel_fraction).to(dt)
        mu = mu + hot * (sp.hot_pixel_dark_current_e_per_s * factor * t).to(dt).view(view)
    with torch.no_grad():
        q = torch.poisson(mu.detach().clamp_min(0.0), generator=generator)
    q = mu + (q - mu.detach())  # the noise as an additive term (its gradient is 1)
    q = torch.clamp(q, max=float(sp.full_well_e))

    def normal(*shape):
        return torch.randn(*shape, generator=generator, device=dev, dtype=dt)

    e = q
    if sp.read_noise_e > 0:
        e = e + float(sp.read_noise_e) * normal(b, 1, hh, ww)
    if sp.dsnu_e > 0:
        e = e + float(sp.dsnu_e) * z(pat.dsnu_z)
    row = float(sp.row_fpn_e) * z(pat.row_z).view(1, 1, hh, 1)
    col = float(sp.column_fpn_e) * z(pat.column_z).view(1, 1, 1, ww)
    if sp.row_noise_e > 0:
        row = row + float(sp.row_noise_e) * normal(b, 1, hh, 1)
    if sp.column_noise_e > 0:
        col = col + float(sp.column_noise_e) * normal(b, 1, 1, ww)
    e = e + row + col
    white, black = float(sp.white_level_dn), float(sp.black_level_dn)
    gain_e_per_dn = ISO_SATURATION_CONSTANT * sp.electrons_per_lux_s / (iso * (white - black))
    d = e / gain_e_per_dn.to(dt).view(view) + black
    d = d + (torch.floor(d.detach() + 0.5) - d.detach())  # ADC rounding (straight-through)
    d = torch.clamp(d, 0.0, white)
    return (d - black) / (white - black)


# -- capture -----------------------------------------------------------------------------------

def _frame_optics(lum: torch.Tensor, optics, t: torch.Tensor, intrinsics, depth_m,
                  thr: torch.Tensor | None) -> torch.Tensor:
    """:func:`apply_optics_torch` with each image's exposure ``t`` (B,) for the motion blur of a
    turning camera (:func:`~fogsim.camera.camera_model.frame_optics`: the frame's exposure, not
    ``optics.exposure_s``); the images that share an exposure run together."""
    if not any(optics.angular_velocity_rad_s):
        return apply_optics_torch(lum, optics, intrinsics=intrinsics, depth_m=depth_m, bloom_threshold=thr)
    b, _, h, w = lum.shape
    z = None if depth_m is None else _check_depth(depth_m, b, h, w)
    groups: dict[float, list[int]] = {}
    for i, ti in enumerate(t.detach().cpu().tolist()):  # one sync
        groups.setdefault(ti, []).append(i)
    if len(groups) == 1:
        return apply_optics_torch(lum, frame_optics(optics, next(iter(groups))), intrinsics=intrinsics,
                                  depth_m=z, bloom_threshold=thr)
    out = torch.zeros_like(lum)
    for ti, idx in groups.items():
        sel = torch.as_tensor(idx, device=lum.device)
        part = apply_optics_torch(lum.index_select(0, sel), frame_optics(optics, ti), intrinsics=intrinsics,
                                  depth_m=None if z is None else z[idx],
                                  bloom_threshold=None if thr is None else thr[idx])
        out = out.index_copy(0, sel, part)
    return out


def _check_sensor_plane(h: torch.Tensor, camera: CameraModel, rad_max: torch.Tensor,
                        scale: torch.Tensor, t: torch.Tensor, s_iso: torch.Tensor) -> None:
    """Refuse sensor-plane exposures ``h`` (B, 1, H, W) that are not finite, or whose electrons
    (the ideal sensor: its normalised raw) overflow ``h``'s type: an overflow of radiance x
    ``luminance_scale_cd_m2`` x exposure (the lens's NaN too; a Poisson error or a black image
    otherwise). One sync."""
    with torch.no_grad():
        st = torch.stack([h.detach().flatten(1).amax(1).double(), s_iso.double(), t.double(),
                          scale.double()]).cpu()
    top_h, iso_h, t_h, sc_h = st
    factor = float(camera.sensor.electrons_per_lux_s) if camera.sensor is not None else \
        iso_h / ISO_SATURATION_CONSTANT
    bad = ~torch.isfinite(top_h) | (top_h * factor > torch.finfo(h.dtype).max)
    if bool(bad.any()):
        i = int(torch.nonzero(bad)[0])
        kind = str(h.dtype).replace("torch.", "")
        raise FogsimInputError(f"radiance: image {i}: the sensor-plane exposure is not finite in {kind} "
                               f"(radiance up to {float(rad_max[i]):.3g}, luminance_scale_cd_m2 "
                               f"{float(sc_h[i]):.3g}, exposure {float(t_h[i]):.3g} s); lower "
                               "luminance_scale_cd_m2 or exposure_s")


def capture_torch(radiance: torch.Tensor, camera: CameraModel,
                  generator: torch.Generator | None = None, *,
                  luminance_scale_cd_m2: float | None = None, exposure_s: Any = None,
                  iso: Any = None, intrinsics=None, depth_m: Any = None) -> dict[str, torch.Tensor]:
    """Capture a batch of linear radiance with ``camera`` (module docstring).

    Parameters
    ----------
    radiance : torch.Tensor (B, 3, H, W) float, B >= 1, H, W >= 4
        Linear RGB radiance (Rec. 709 primaries); cd/m^2 when ``luminance_scale_cd_m2`` is 1.
        Luminances (times ``luminance_scale_cd_m2``) or sensor-plane exposures beyond the working
        type are refused, naming the scale and the exposure.
    camera : CameraModel
        The camera (its parameter dataclasses are the numpy pipeline's); the effects without a
        torch implementation (NL-means denoise, VNG demosaic) raise
        :class:`FogsimInputError` (see :func:`torch_supported_camera`).
    generator : torch.Generator, optional
        Source of the temporal noise (on the radiance's device); the fixed pattern comes from
        the sensor's ``fixed_pattern_seed`` as in numpy.
    luminance_scale_cd_m2 : float, optional
        Luminance of radiance 1.0; None: per image, 1 when its log-average is above 1 or a value
        above :data:`~fogsim.camera.camera_model.ABSOLUTE_MAX_CD_M2` (absolute), else
        :data:`~fogsim.camera.camera_model.DEFAULT_LUMINANCE_SCALE_CD_M2` (the numpy rule).
    exposure_s, iso : float or (B,) tensor, optional
        Override the camera's exposure control: in (0, ``MAX_EXPOSURE_S``] s and (0, ``MAX_ISO``]
        (:mod:`fogsim.camera.sensor`, numpy's limits). A turning camera
        (``optics.angular_velocity_rad_s``) blurs over each image's exposure, not
        ``optics.exposure_s``.
    intrinsics : fogsim.camera.Intrinsics, optional
        For vignetting, CA, distortion and angular-velocity motion (None: principal point at the
        centre, fx = fy = W).
    depth_m : tensor or array (B, H, W) or (H, W), optional
        Planar z-depth in metres (> 0, inf for sky) for thin-lens defocus
        (``optics.focus_distance_m``); it sets the kernels and is not differentiated.

    Returns
    -------
    dict
        ``srgb`` (B, 3, H, W) in [0, 1], ``raw`` (B, 1, H, W) normalised mosaic (0 black level,
        1 white level), ``exposure_s`` (B,) and ``iso`` (B,) (float64).
    """
    if not isinstance(camera, CameraModel):
        raise FogsimInputError(f"camera={camera!r}: expected a fogsim.camera.camera_model.CameraModel "
                               "(e.g. camera_preset('ideal'))")
    bad = _unsupported(camera)
    if bad:
        raise FogsimInputError("capture_torch: not implemented in torch: " + ", ".join(bad)
                               + " (switch them off, e.g. fogsim.torch.capture.torch_supported_camera"
                               "(camera), or use the numpy fogsim.camera.camera_model.capture)")
    if generator is not None and not isinstance(generator, torch.Generator):
        raise FogsimInputError(f"generator={generator!r}: expected a torch.Generator or None")
    rad, rad_max = _check_radiance(radiance)
    if rad.dtype in (torch.float16, torch.bfloat16):
        # half precision: computed in float32 (torch's FFT and several kernels have no half on
        # CPU), the float32 outputs cast back; differentiable through the casts
        out = capture_torch(rad.float(), camera, generator, luminance_scale_cd_m2=luminance_scale_cd_m2,
                            exposure_s=exposure_s, iso=iso, intrinsics=intrinsics, depth_m=depth_m)
        return {k: v.to(rad.dtype) if isinstance(v, torch.Tensor) and v.dtype == torch.float32 else v
                for k, v in out.items()}
    b = rad.shape[0]
    if luminance_scale_cd_m2 is None:  # the numpy capture's rule (without its warning: no sync)
        # (relative radiance is at most ABSOLUTE_MAX_CD_M2: x 3000 cd/m^2, float32 holds it)
        absolute = (log_average_luminance(rad) > 1.0) | (rad_max.to(rad.device) > ABSOLUTE_MAX_CD_M2)
        scale = torch.where(absolute, 1.0, DEFAULT_LUMINANCE_SCALE_CD_M2).to(torch.float64)
    else:
        from fogsim.physics.checks import real_scalar

        v = luminance_scale_cd_m2
        if isinstance(v, torch.Tensor):
            if v.numel() != 1:  # one float (docs); float() of a (B,) tensor was a ValueError
                raise FogsimInputError(f"luminance_scale_cd_m2: tensor of shape {tuple(v.shape)}; "
                                       "expected one luminance > 0 in cd/m^2")
            v = v.detach().cpu().numpy()
        s = real_scalar(v, "luminance_scale_cd_m2", lo=0.0, lo_open=True,
                        expected="a luminance > 0 in cd/m^2")
        check_luminance_range(float(rad_max.max()), s,
                              np.float64 if rad.dtype == torch.float64 else np.float32)
        scale = torch.full((b,), s, dtype=torch.float64, device=rad.device)
    lum = rad * scale.to(rad.dtype).view(b, 1, 1, 1)
    t_over = _per_image("exposure_s", exposure_s, b, rad, MAX_EXPOSURE_S)
    iso_over = _per_image("iso", iso, b, rad, MAX_ISO)
    base = camera.sensor.base_iso if camera.sensor is not None else 100.0
    if camera.exposure == "auto" and t_over is None:
        # a given ISO (the call's, else the camera's) fixes the gain (numpy's rule)
        fixed = iso_over if iso_over is not None or camera.iso is None else \
            torch.full((b,), float(camera.iso), dtype=torch.float64, device=rad.device)
        t, s_iso = auto_exposure_torch(lum, camera, iso=fixed)
    else:
        t = t_over if t_over is not None else torch.full((b,), float(camera.exposure),
                                                         dtype=torch.float64, device=rad.device)
        s_iso = torch.full((b,), float(camera.iso or base), dtype=torch.float64, device=rad.device)
    if iso_over is not None:
        s_iso = iso_over
    if camera.sensor is not None:  # the sensor runs at base ISO at least (the bloom too)
        s_iso = torch.clamp(s_iso, min=camera.sensor.base_iso)
    optics = camera.optics
    thr = None
    if math.isfinite(optics.bloom_threshold):  # relative to the grey that clips the raw, per image
        # (numpy's bloom_level_cd_m2: the largest row sum of the colour filter clips first)
        most = float(_response_matrix(camera.isp).sum(1).max())
        l_sat = (ISO_SATURATION_CONSTANT / s_iso) / (t * _exposure_per_s(1.0, camera)) / most
        thr = (float(optics.bloom_threshold) * l_sat).cpu()
    lum = _frame_optics(lum, optics, t, intrinsics, depth_m, thr)
    masks = _site_masks(camera.isp.bayer_pattern, *lum.shape[2:], lum.device, lum.dtype)
    resp = _camera_response(lum, camera, masks)
    per = _exposure_per_s(1.0, camera)
    h = resp * (t * per).to(resp.dtype).view(b, 1, 1, 1)
    _check_sensor_plane(h, camera, rad_max, scale, t, s_iso)
    if camera.sensor is None:
        raw = h * (s_iso / ISO_SATURATION_CONSTANT).to(h.dtype).view(b, 1, 1, 1)
        if camera.isp.clip_highlights:
            raw = torch.clamp(raw, max=1.0)
        iso_out = s_iso
    else:
        iso_out = s_iso  # clamped to the base ISO above
        raw = _sensor(h, camera, t, iso_out, generator)
    srgb = process_torch(raw, camera)
    return {"srgb": srgb, "raw": raw, "exposure_s": t, "iso": iso_out}


__all__ = ["apply_optics_torch", "auto_exposure_torch", "bilateral_torch", "capture_torch",
           "demosaic_bilinear", "demosaic_edge_aware", "jpeg_torch", "log_average_luminance", "process_torch",
           "torch_supported_camera"]
