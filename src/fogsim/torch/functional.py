r"""Batched, device-agnostic fog operations on torch tensors (NCHW).

These mirror the numpy pipeline of :mod:`fogsim.image` (``docs/physics.md#reference-distance-convention``,
``docs/physics.md#beer-lambert-transmittance``, ``docs/reference_algorithms.md#atmospheric-light``, ``docs/reference_algorithms.md#composition-and-8-bit-output``) for batches ``(B, 3, H, W)`` on any torch device, with no host round-trips:

* :func:`distance_factor` -- ray distance over z-depth, ``reference`` (1-based grid, fx for both
  axes: :math:`D = z\sqrt{f_x^2 + (X-u_0)^2 + (Y-v_0)^2}/f_x`) or ``physical``
  (:math:`D = z\sqrt{1 + ((u-c_x)/f_x)^2 + ((v-c_y)/f_y)^2}`) convention;
* :func:`transmittance` -- :math:`t = e^{-\beta D}` (sky, :math:`D = \infty`, gives 0 and a zero
  gradient; :math:`\beta = 0` gives 1);
* :func:`dark_channel`, :func:`estimate_airlight_reference` -- the Foggy Cityscapes estimator,
  batched: 15x15 dark channel with in-image-only borders, the first :math:`k` pixels of a *stable*
  descending sort in column-major order (:math:`k = \lfloor N/1000\rfloor`, made odd), then the
  first of them whose MATLAB ``rgb2gray`` value equals their median;
* :func:`compose` -- :math:`I = tR + (1-t)L` on sRGB values (``reference``) or in linear light
  (``linear``, IEC 61966-2-1 transfer functions), 8-bit output with round-half-away rounding.

Everything is differentiable in ``beta`` and the airlight on the float paths.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from fogsim.errors import FogsimInputError
from fogsim.physics.color import MATLAB_RGB2GRAY_WEIGHTS

#: Distances at or beyond this are "infinitely far" (t = 0 for any beta >= 1e-28 1/m).
SKY_DISTANCE_M = 1e30


# -- colour -------------------------------------------------------------------------------------
def srgb_to_linear(c: torch.Tensor) -> torch.Tensor:
    r"""sRGB decode: :math:`c/12.92` for :math:`c \le 0.04045`, else :math:`((c+0.055)/1.055)^{2.4}`."""
    return torch.where(c <= 0.04045, c / 12.92,
                       ((torch.clamp(c, min=0.04045) + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(lin: torch.Tensor) -> torch.Tensor:
    r"""sRGB encode of linear values clipped to [0, 1]: :math:`12.92\,l` or :math:`1.055\,l^{1/2.4}-0.055`."""
    x = torch.clamp(lin, 0.0, 1.0)
    return torch.where(x <= 0.0031308, 12.92 * x,
                       1.055 * torch.clamp(x, min=0.0031308) ** (1.0 / 2.4) - 0.055)


def _srgb_lut(dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    codes = torch.arange(256, dtype=torch.float64, device=device) / 255.0
    return srgb_to_linear(codes).to(dtype)


def _srgb_code_bounds(dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    # linear value at which the 8-bit sRGB code switches from k to k+1: decode((k + 0.5)/255)
    mid = (torch.arange(255, dtype=torch.float64, device=device) + 0.5) / 255.0
    return srgb_to_linear(mid).to(dtype)


_ENC_CELLS = 4096
_ENC_CACHE: dict = {}


def _encode_tables(dtype: torch.dtype, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """Cell tables for :func:`linear_to_srgb_u8`: start code and next code boundary per cell."""
    key = (dtype, str(device))
    tab = _ENC_CACHE.get(key)
    if tab is None:
        bounds = _srgb_code_bounds(torch.float64, device)
        cells = torch.arange(_ENC_CELLS + 1, dtype=torch.float64, device=device) / _ENC_CELLS
        start = torch.bucketize(cells, bounds, right=True)  # code of the cell's lower edge
        nxt = torch.cat([bounds, torch.full((1,), math.inf, dtype=torch.float64, device=device)])
        tab = (start.to(torch.uint8), nxt[start].to(dtype))
        _ENC_CACHE[key] = tab
    return tab


def linear_to_srgb_u8(lin: torch.Tensor) -> torch.Tensor:
    """Linear values -> the nearest 8-bit sRGB code (round half away in sRGB), saturated.

    Code k is chosen where ``decode((k - 0.5)/255) <= v < decode((k + 0.5)/255)``. A 4096-cell
    table gives the code at each cell's lower edge; a cell holds at most one code boundary (the
    smallest code step in linear light, 1/(12.92*255), exceeds 1/4096), so one comparison is exact.

    Values outside [0, 1] saturate: ``-inf`` gives code 0 and ``+inf`` code 255. NaN has no
    nearest code; it gives code 0 (black), so the table lookup never leaves its range (on CUDA
    an out-of-range index would be a device-side assert). Callers that must not pass NaN on
    silently check ``torch.isfinite`` first (:func:`fogsim.learn.translator.translate` does).

    Parameters
    ----------
    lin : Tensor
        Linear-light values, any shape, floating point.

    Returns
    -------
    Tensor, uint8, the shape of ``lin``
    """
    start, nxt = _encode_tables(lin.dtype, lin.device)
    v = torch.clamp(torch.nan_to_num(lin, nan=0.0), 0.0, 1.0)  # NaN -> 0, +-inf -> 1 / 0
    idx = v.mul(_ENC_CELLS).to(torch.int32).reshape(-1)
    code = torch.index_select(start, 0, idx).view(v.shape)
    return code.add_((v >= torch.index_select(nxt, 0, idx).view(v.shape)).to(torch.uint8))


def decode_srgb_u8(images: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    """8-bit sRGB codes -> linear values (a 256-entry table, IEC 61966-2-1)."""
    lut = _srgb_lut(dtype, images.device)
    return torch.index_select(lut, 0, images.reshape(-1).to(torch.int32)).view(images.shape)


def round_half_away_u8(x255: torch.Tensor) -> torch.Tensor:
    """Values on the 0..255 scale -> uint8, round half away from zero, saturated (MATLAB im2uint8).

    ``-inf`` gives 0, ``+inf`` 255 and NaN 0 (as :func:`linear_to_srgb_u8`; a float NaN cast to
    an integer is otherwise undefined)."""
    v = torch.clamp(torch.nan_to_num(x255, nan=0.0), 0.0, 255.0)
    return v.add_(0.5).to(torch.uint8)  # trunc == floor for x >= 0


def to_uint8(x: torch.Tensor) -> torch.Tensor:
    """Float in [0, 1] -> uint8, ``floor(255 x + 0.5)`` saturated (fogsim.image.to_uint8)."""
    return round_half_away_u8(x * 255.0)


# -- geometry -----------------------------------------------------------------------------------
def intrinsics_stats(k: torch.Tensor) -> list[torch.Tensor]:
    """Value statistics of a ``(B, 4)`` ``[fx, fy, cx, cy]`` tensor, on its device (no host read):
    the count of NaN / inf entries and the smallest focal length."""
    kd = k.detach()
    return [(~torch.isfinite(kd)).sum(), kd[:, :2].amin()]


def check_intrinsics_stats(n_nonfinite: float, fmin: float) -> None:
    """Refuse tensor intrinsics from :func:`intrinsics_stats` (as ``Intrinsics`` refuses its fields)."""
    if n_nonfinite:
        raise FogsimInputError(f"intrinsics: {int(n_nonfinite)} NaN or inf values in the tensor; "
                               "expected finite [fx, fy, cx, cy] in pixels")
    if not fmin > 0:
        raise FogsimInputError(f"intrinsics: fx and fy must be > 0 pixels (min {fmin:g}) in the "
                               "tensor [fx, fy, cx, cy]")


def _check_intrinsics_dtype(k: torch.Tensor) -> None:
    if k.is_complex() or (not k.is_floating_point() and
                          k.dtype not in (torch.int32, torch.int64, torch.int16, torch.uint8)):
        raise FogsimInputError(f"intrinsics: tensor of dtype {k.dtype}; expected float [fx, fy, cx, cy]")


def check_intrinsics_tensor(k: torch.Tensor) -> None:
    """Shape ``(4,)`` or ``(N, 4)`` and values of a ``[fx, fy, cx, cy]`` tensor (one host read)."""
    if k.ndim not in (1, 2) or k.shape[-1] != 4 or k.numel() == 0 or (k.ndim == 1 and k.shape != (4,)):
        raise FogsimInputError(f"intrinsics: tensor of shape {tuple(k.shape)}; expected (4,) or "
                               "(B, 4) as [fx, fy, cx, cy] in pixels")
    _check_intrinsics_dtype(k)
    check_intrinsics_stats(*torch.stack([v.to(torch.float64) for v in
                                         intrinsics_stats(k.to(torch.float64).reshape(-1, 4))]).tolist())


def intrinsics_tensor(intrinsics: Any, batch: int, device: torch.device,
                      pixel_origin: int = 0, *, check: bool = True,
                      image_hw: tuple[int, int] | None = None,
                      name: str = "depth") -> tuple[torch.Tensor, torch.Tensor]:
    """Normalise intrinsics to a float64 ``(B, 4)`` tensor ``[fx, fy, cx, cy]`` and ``(B,)`` origins.

    Accepts a :class:`fogsim.camera.Intrinsics`, a sequence of ``B`` of them, or a tensor of shape
    ``(4,)`` or ``(B, 4)`` (``[fx, fy, cx, cy]`` in pixels, ``pixel_origin`` as given). A tensor's
    values must be finite with fx, fy > 0; ``check=False`` skips that value check (one host
    read), for callers that fold :func:`intrinsics_stats` into their own.

    ``image_hw``: the ``(H, W)`` of the images the rays are for. An ``Intrinsics`` that states
    its calibrated size (``width=``, ``height=``) must match it
    (:meth:`fogsim.camera.Intrinsics.check_shape`, as the numpy pipeline; ``name`` is the input
    named in the error): a crop or resize changes the rays, so a camera of another image size
    gives wrong distances. A tensor carries no size and is not checked.
    """
    from fogsim.camera.intrinsics import Intrinsics

    if isinstance(intrinsics, Intrinsics):
        intrinsics = [intrinsics] * batch
    if isinstance(intrinsics, (list, tuple)) and all(isinstance(k, Intrinsics) for k in intrinsics):
        if len(intrinsics) != batch:
            raise FogsimInputError(f"intrinsics: {len(intrinsics)} cameras for a batch of {batch}")
        if image_hw is not None:
            for cam in dict.fromkeys(intrinsics):  # each distinct camera once
                cam.check_shape(tuple(image_hw), name)
        k = torch.tensor([[c.fx, c.fy, c.cx, c.cy] for c in intrinsics], dtype=torch.float64,
                         device=device)
        o = torch.tensor([float(c.pixel_origin) for c in intrinsics], dtype=torch.float64,
                         device=device)
        return k, o
    if isinstance(intrinsics, torch.Tensor):
        if intrinsics.device != device:
            raise FogsimInputError(f"intrinsics: on {intrinsics.device}, but the images are on "
                                   f"{device}; move it with .to(images.device)")
        _check_intrinsics_dtype(intrinsics)  # before the float64 cast hides a bool tensor
        k = intrinsics.to(torch.float64)
        if k.shape == (4,):
            k = k.expand(batch, 4)
        if k.shape != (batch, 4):
            raise FogsimInputError(f"intrinsics: tensor of shape {tuple(intrinsics.shape)}; expected "
                                   f"(4,) or ({batch}, 4) as [fx, fy, cx, cy] in pixels")
        if pixel_origin not in (0, 1):
            raise FogsimInputError(f"pixel_origin={pixel_origin!r}: expected 0 or 1")
        if check:
            check_intrinsics_tensor(k)
        return k, torch.full((batch,), float(pixel_origin), dtype=torch.float64, device=device)
    raise FogsimInputError(f"intrinsics={type(intrinsics).__name__}: expected fogsim.camera."
                           "Intrinsics, a list of them, or a (B, 4) tensor [fx, fy, cx, cy]")


def distance_factor(height: int, width: int, k: torch.Tensor, origin: torch.Tensor,
                    convention: str = "physical") -> torch.Tensor:
    """Per-pixel D / z as a float64 ``(B, 1, H, W)`` tensor (see the module docstring).

    ``k`` is ``(B, 4)`` ``[fx, fy, cx, cy]``; ``origin`` the ``(B,)`` pixel origin. The reference
    convention's 1-based grid takes the principal point as
    :func:`fogsim.camera.geometry.reference_principal_point` does (``c + 1 - origin``; a 1-based
    camera's exactly as given).
    """
    dev = k.device
    fx, fy, cx, cy = (k[:, i].view(-1, 1, 1, 1) for i in range(4))
    if convention == "reference":
        x = torch.arange(1, width + 1, dtype=torch.float64, device=dev).view(1, 1, 1, -1)
        y = torch.arange(1, height + 1, dtype=torch.float64, device=dev).view(1, 1, -1, 1)
        one_based = origin.view(-1, 1, 1, 1) == 1
        u0, v0 = torch.where(one_based, cx, cx + 1.0), torch.where(one_based, cy, cy + 1.0)
        fx2 = fx ** 2
        return torch.sqrt((fx2 + ((x - u0) ** 2 + (y - v0) ** 2)) / fx2)
    if convention == "physical":
        o = origin.view(-1, 1, 1, 1)
        x = torch.arange(width, dtype=torch.float64, device=dev).view(1, 1, 1, -1) + o
        y = torch.arange(height, dtype=torch.float64, device=dev).view(1, 1, -1, 1) + o
        return torch.sqrt(1.0 + ((x - cx) / fx) ** 2 + ((y - cy) / fy) ** 2)
    raise FogsimInputError(f"convention={convention!r}: expected 'reference' or 'physical'")


def transmittance(distance_m: torch.Tensor, beta_per_m: torch.Tensor) -> torch.Tensor:
    r"""Beer-Lambert :math:`t = e^{-\beta D}`, batched.

    Parameters
    ----------
    distance_m : Tensor (B, 1, H, W)
        Ray distance in metres; ``inf`` (or >= :data:`SKY_DISTANCE_M`) = sky: t = 0 for
        beta > 0, t = 1 for beta = 0, and a zero gradient in beta and distance at every beta
        (not NaN, and not the :math:`-D\,t = -10^{30}` of the clamped distance at beta = 0).
    beta_per_m : Tensor (B,) or (B, 3)
        Extinction per sample, grey or per channel (1/m). ``0`` gives t = 1.

    Returns
    -------
    t : Tensor (B, 1, H, W) or (B, 3, H, W), the dtype of ``distance_m``
    """
    b = beta_per_m.to(distance_m.dtype)
    b = b.view(b.shape[0], -1, 1, 1)
    d = torch.clamp(distance_m, max=SKY_DISTANCE_M)  # inf -> 1e30: exp(-beta 1e30) = 0
    t = torch.exp(d * (-b))
    # sky: a constant t (dt/dbeta = -D t is 0 for beta > 0, but -1e30 at beta = 0, where t = 1)
    return torch.where(d >= SKY_DISTANCE_M, t.detach(), t)


# -- airlight -----------------------------------------------------------------------------------
def _erode_1d(x: torch.Tensor, window: int, dim: int) -> torch.Tensor:
    """Running minimum over ``window`` along ``dim``, borders counting in-image pixels only.

    Replicate padding is equivalent for a minimum. O(log window) elementwise minima by doubling.
    """
    r = window // 2
    n = x.shape[dim]
    shape = list(x.shape)
    shape[dim] = r
    y = torch.cat([x.narrow(dim, 0, 1).expand(shape), x, x.narrow(dim, n - 1, 1).expand(shape)], dim)
    span = 1
    while span * 2 <= window:
        m = y.shape[dim] - span
        y = torch.minimum(y.narrow(dim, 0, m), y.narrow(dim, span, m))
        span *= 2
    if span < window:
        s = window - span
        m = y.shape[dim] - s
        y = torch.minimum(y.narrow(dim, 0, m), y.narrow(dim, s, m))
    return y


def dark_channel(images: torch.Tensor, window: int = 15) -> torch.Tensor:
    r"""Dark channel :math:`\min_c \min_{y \in \Omega(x)} I_c(y)` of ``(B, 3, H, W)`` -> ``(B, H, W)``.

    ``window`` x ``window`` (odd) minimum; at the border only in-image pixels count (scipy
    ``minimum_filter`` mode 'nearest'). Keeps the input dtype (uint8 stays uint8).
    """
    if window < 1 or window % 2 == 0:
        raise FogsimInputError(f"window={window}: expected an odd size >= 1")
    cmin = torch.amin(images, dim=1)
    if window == 1:
        return cmin
    return _erode_1d(_erode_1d(cmin, window, -1), window, -2)


_REV_CACHE: dict = {}


def _colmajor_rank_reversed(h: int, w: int, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """(H, W) tensor of N - 1 - (column-major index): larger for earlier pixels in MATLAB order."""
    key = (h, w, dtype, str(device))
    rev = _REV_CACHE.get(key)
    if rev is None:
        n = h * w
        cm = (torch.arange(w, dtype=torch.int64, device=device) * h).view(1, w) + \
            torch.arange(h, dtype=torch.int64, device=device).view(h, 1)
        rev = (n - 1 - cm).to(dtype)
        if len(_REV_CACHE) > 8:
            _REV_CACHE.clear()
        _REV_CACHE[key] = rev
    return rev


def _stable_topk_colmajor(dark: torch.Tensor, k: int) -> torch.Tensor:
    """``(B, k)`` column-major linear indices of the first ``k`` pixels of a stable descending sort.

    The sort key combines the value (major) and the reversed column-major index (minor) into one
    unique integer, so a plain top-k is exactly the stable descending sort's first ``k``; no
    column-major copy of the image is made.
    """
    bsz, h, w = dark.shape
    n = h * w
    if dark.dtype == torch.uint8:
        kdt = torch.int32 if 256 * n < 2 ** 31 else torch.int64
        key = dark.to(kdt) * n + _colmajor_rank_reversed(h, w, kdt, dark.device)
    elif dark.dtype in (torch.float16, torch.bfloat16, torch.float32) and n <= 2 ** 31:
        # the int32 bit pattern of a non-negative float32 is monotone in its value (+0.0 for -0.0)
        bits = (dark.to(torch.float32) + 0.0).view(torch.int32).to(torch.int64)
        key = bits * (1 << 31) + _colmajor_rank_reversed(h, w, torch.int64, dark.device)
    else:
        cm = dark.transpose(1, 2).reshape(bsz, n)
        return torch.sort(cm, dim=1, descending=True, stable=True).indices[:, :k]
    flat = torch.topk(key.reshape(bsz, n), k, dim=1, largest=True, sorted=True).indices
    row, col = torch.div(flat, w, rounding_mode="floor"), flat % w
    return col * h + row


def reference_candidate_count(height: int, width: int) -> int:
    """k = floor(N/1000), plus one when even (``docs/reference_algorithms.md#atmospheric-light``)."""
    k = (height * width) // 1000
    return k + 1 if k % 2 == 0 else k


def _estimate_airlight_host(images: torch.Tensor, window: int) -> tuple[torch.Tensor, torch.Tensor]:
    # CPU tensors: the numpy estimator (OpenCV erosion, histogram top-k) per image; no copy
    from fogsim.image.airlight import estimate_airlight_reference as np_estimate

    arr = images.detach().permute(0, 2, 3, 1).numpy()
    est = [np_estimate(a, window) for a in arr]
    L = torch.from_numpy(np.array([e.value for e in est], dtype=np.float64))
    rc = torch.tensor([[e.row, e.col] for e in est], dtype=torch.int64)
    return L, rc


def estimate_airlight_reference(images: torch.Tensor, window: int = 15, *,
                                backend: str = "auto") -> tuple[torch.Tensor, torch.Tensor]:
    """The Foggy Cityscapes airlight of every image in a batch, on the images' device.

    Parameters
    ----------
    images : Tensor (B, 3, H, W)
        Clear images, uint8 or float in [0, 1], sRGB-encoded.
    window : int
        Dark-channel window (15).
    backend : {"auto", "torch", "numpy"}
        ``torch``: batched tensor ops on the images' device (no host round-trip). ``numpy``: the
        numpy estimator per image (CPU tensors only; faster there). ``auto``: numpy for CPU
        tensors, torch otherwise. Both give the same pixel.

    Returns
    -------
    airlight : Tensor (B, 3) float64
        RGB in [0, 1] (sRGB-encoded), equal to ``fogsim.image.estimate_airlight_reference``.
    pixel_rc : Tensor (B, 2) int64
        0-based (row, col) of the pixel each airlight came from.
    """
    if backend not in ("auto", "torch", "numpy"):
        raise FogsimInputError(f"backend={backend!r}: expected 'auto', 'torch' or 'numpy'")
    on_cpu = images.device.type == "cpu"
    if backend == "numpy" and not on_cpu:
        raise FogsimInputError(f"backend='numpy': the images are on {images.device}; use 'torch'")
    if on_cpu and backend in ("auto", "numpy") and window % 2 == 1:
        return _estimate_airlight_host(images, window)
    bsz, _, h, w = images.shape
    n = h * w
    k = min(reference_candidate_count(h, w), n)
    dark = dark_channel(images, window)
    cand = _stable_topk_colmajor(dark, k)  # (B, k) column-major, in stable sort order
    rows, cols = cand % h, torch.div(cand, h, rounding_mode="floor")
    flat = (rows * w + cols).unsqueeze(1).expand(bsz, 3, k)
    rgb = torch.gather(images.reshape(bsz, 3, n), 2, flat).to(torch.float64)
    if images.dtype == torch.uint8:
        rgb = rgb / 255.0
    w0, w1, w2 = MATLAB_RGB2GRAY_WEIGHTS
    grey = rgb[:, 0] * w0 + rgb[:, 1] * w1 + rgb[:, 2] * w2  # (B, k), numpy's operation order
    med = torch.kthvalue(grey, (k + 1) // 2, dim=1).values  # k is odd: the median is an element
    hit = grey == med.unsqueeze(1)
    first = torch.argmax(hit.to(torch.int64) * torch.arange(k, 0, -1, device=images.device), dim=1)
    airlight = torch.gather(rgb, 2, first.view(bsz, 1, 1).expand(bsz, 3, 1)).squeeze(2)
    rc = torch.stack([rows.gather(1, first[:, None])[:, 0], cols.gather(1, first[:, None])[:, 0]], 1)
    return airlight, rc


# -- composition --------------------------------------------------------------------------------
MODES = ("reference", "physical")


def compose(images: torch.Tensor, t: torch.Tensor, airlight: torch.Tensor, *,
            mode: str = "reference", output: str = "auto",
            compute_dtype: torch.dtype | None = None) -> torch.Tensor:
    r"""Compose a foggy batch, :math:`I = tR + (1-t)L`.

    Parameters
    ----------
    images : Tensor (B, 3, H, W)
        Clear images: uint8 sRGB or float sRGB-encoded in [0, 1].
    t : Tensor (B, 1, H, W) or (B, 3, H, W)
        Transmittance in [0, 1].
    airlight : Tensor (B, 3)
        Airlight in [0, 1], sRGB-encoded.
    mode : {"reference", "physical"}
        On sRGB code values (Foggy Cityscapes) or in linear light (decode, compose, encode).
    output : {"auto", "uint8", "float"}
        ``auto``: uint8 for uint8 input, else float of the input dtype. uint8 output uses
        round-half-away; in physical mode the code is the nearest 8-bit sRGB code of the composed
        linear value (the numpy pipeline's rule).
    compute_dtype : torch.dtype, optional
        Arithmetic precision; float32 by default (float64 for float64 input).

    Returns
    -------
    foggy : Tensor (B, 3, H, W)
    """
    from fogsim.image.compose import normalize_mode

    mode = normalize_mode(mode)
    if output == "auto":
        output = "uint8" if images.dtype == torch.uint8 else "float"
    if output not in ("uint8", "float"):
        raise FogsimInputError(f"output={output!r}: expected 'auto', 'uint8' or 'float'")
    u8 = images.dtype == torch.uint8
    cdt = compute_dtype or (torch.float64 if images.dtype == torch.float64 else torch.float32)
    bsz = images.shape[0]
    L = airlight.to(cdt).view(bsz, 3, 1, 1)
    tt = t.to(cdt)
    if mode == "reference":
        if u8 and output == "uint8":
            # on the 0..255 scale: L + t (R - L), then round half away
            x = torch.lerp(L * 255.0, images.to(cdt), tt)
            return x.add_(0.5).to(torch.uint8)
        R = images.to(cdt) / 255.0 if u8 else images.to(cdt)
        out = torch.lerp(L, R, tt)
        return round_half_away_u8(out * 255.0) if output == "uint8" else out.to(
            images.dtype if not u8 else cdt)
    # linear light
    if u8:
        R = decode_srgb_u8(images, cdt)
    else:
        R = srgb_to_linear(images.to(cdt))
    v = torch.lerp(srgb_to_linear(L), R, tt)
    if output == "uint8":
        return linear_to_srgb_u8(v)
    out = linear_to_srgb(v)
    return out if u8 else out.to(images.dtype)


# -- unknown depth --------------------------------------------------------------------------------
def _shift(x: torch.Tensor, dy: int, dx: int, fill: float) -> torch.Tensor:
    """``out[..., y, x] = x[..., y + dy, x + dx]``, ``fill`` outside the image."""
    if dy == 0 and dx == 0:
        return x
    h, w = x.shape[-2:]
    out = torch.full_like(x, fill)
    ys, yd = (slice(dy, h), slice(0, h - dy)) if dy >= 0 else (slice(0, h + dy), slice(-dy, h))
    xs, xd = (slice(dx, w), slice(0, w - dx)) if dx >= 0 else (slice(0, w + dx), slice(-dx, w))
    if (ys.stop - ys.start) > 0 and (xs.stop - xs.start) > 0:
        out[..., yd, xd] = x[..., ys, xs]
    return out


def fill_nearest(depth: torch.Tensor, invalid: torch.Tensor) -> torch.Tensor:
    """Unknown pixels take the depth of the nearest valid pixel of their image, on the device.

    ``depth`` and ``invalid`` are ``(B, 1, H, W)``. A jump-flood fill (Rong & Tan 2006) with a
    final step-1 pass (1+JFA): ``ceil(log2 max(H, W)) + 1`` rounds of 9 shifted candidates, no host
    round-trip. The chosen pixel is at the Euclidean nearest distance for all but a tiny fraction
    of pixels (where it is a near-nearest one); ties may pick another pixel than SciPy's
    ``distance_transform_edt`` (:func:`fogsim.image.fill_invalid_nearest`, used on CPU).
    Images without a valid pixel keep their values.
    """
    b, _, h, w = depth.shape
    dev = depth.device
    big = float(4 * (h + w) + 8)
    yy = torch.arange(h, device=dev, dtype=torch.float32).view(1, 1, h, 1).expand(b, 1, h, w)
    xx = torch.arange(w, device=dev, dtype=torch.float32).view(1, 1, 1, w).expand(b, 1, h, w)
    sy = torch.where(invalid, torch.full_like(yy, -big), yy)
    sx = torch.where(invalid, torch.full_like(xx, -big), xx)
    best = torch.where(invalid, torch.full_like(yy, math.inf), torch.zeros_like(yy))
    step = 1
    while step * 2 < max(h, w):
        step *= 2
    steps = []
    while step >= 1:
        steps.append(step)
        step //= 2
    steps.append(1)
    for s in steps:
        for dy in (-s, 0, s):
            for dx in (-s, 0, s):
                if dy == 0 and dx == 0:
                    continue
                cy, cx = _shift(sy, dy, dx, -big), _shift(sx, dy, dx, -big)
                dist2 = (cy - yy) ** 2 + (cx - xx) ** 2
                take = dist2 < best
                best = torch.where(take, dist2, best)
                sy = torch.where(take, cy, sy)
                sx = torch.where(take, cx, sx)
    ok = torch.isfinite(best)
    idx = (sy.clamp(0, h - 1) * w + sx.clamp(0, w - 1)).to(torch.int64)
    src = torch.gather(depth.reshape(b, 1, h * w), 2, idx.reshape(b, 1, h * w)).view(b, 1, h, w)
    return torch.where(invalid & ok, src, depth)
