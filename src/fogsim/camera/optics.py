r"""Camera optics: what the lens does to linear scene radiance before the sensor sees it.

The first stage of the capture pipeline (optics -> sensor -> ISP). Every function takes linear RGB
radiance ``(H, W, 3)`` float32 (float64 also works) on any non-negative scale -- absolute cd/m^2
from a render or relative values -- and returns an array of the same shape, scale and dtype.
Parameters that do nothing give the input back exactly (a copy).

:func:`apply_optics` runs the whole lens with an :class:`OpticsParams`, in this order
(docs/camera_optics.md#pipeline-and-conventions):

1. point spread: Gaussian PSF (:func:`apply_gaussian_psf`), diffraction-limited Airy core per
   channel (:func:`apply_diffraction`);
2. defocus: a pillbox of one radius (:func:`apply_defocus`) or the thin-lens circle of confusion
   of a depth map in a few depth layers (:func:`apply_depth_defocus`);
3. linear motion blur (:func:`apply_motion_blur`);
4. light scattered in the lens: bloom of the radiance above a saturation level
   (:func:`apply_bloom`) and veiling glare (:func:`apply_veiling_glare`);
5. vignetting, natural cos^4 and polynomial (:func:`apply_vignetting`);
6. lateral chromatic aberration (:func:`apply_chromatic_aberration`) and Brown-Conrady lens
   distortion (:func:`apply_distortion`), one bilinear resampling per channel.

Every convolution conserves the image's flux for ``border="reflect"`` (light that would leave the
frame is folded back in, exactly) and loses what leaves the frame for ``border="black"``
(docs/camera_optics.md#borders-and-energy-conservation). Geometric effects (5, 6) resample
radiance, which a lens conserves along a ray, so they do not conserve the pixel sum.

Pure NumPy / OpenCV, vectorised: 60 to 90 ms for a 2048 x 1024 frame on one core, depending on
the effects (docs/camera_optics.md#speed).

References
----------
.. [1] M. Born, E. Wolf, "Principles of Optics", 7th ed., Cambridge University Press 1999,
   section 8.5.2 (Airy pattern).
.. [2] M. Potmesil, I. Chakravarty, "A lens and aperture camera model for synthetic image
   generation", SIGGRAPH 1981 (thin-lens circle of confusion).
.. [3] D. C. Brown, "Decentering distortion of lenses", Photogrammetric Engineering 32(3), 1966;
   OpenCV calib3d camera model (k1, k2, p1, p2, k3).
.. [4] G. Spencer, P. Shirley, K. Zimmerman, D. P. Greenberg, "Physically-based glare effects for
   digital images", SIGGRAPH 1995.
.. [5] J. J. McCann, A. Rizzi, "Camera and visual veiling glare in HDR images", Journal of the
   Society for Information Display 15(9), 2007; ISO 9358:1994 (veiling glare index).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields, replace
from typing import Any

import cv2
import numpy as np

from fogsim.camera.intrinsics import Intrinsics
from fogsim.errors import FogsimInputError
from fogsim.physics.checks import as_generator, int_scalar, native, real_scalar

__all__ = [
    "OpticsParams", "airy_kernel", "apply_bloom", "apply_chromatic_aberration", "apply_defocus",
    "apply_depth_defocus", "apply_diffraction", "apply_distortion", "apply_gaussian_psf",
    "apply_motion_blur", "apply_optics", "apply_veiling_glare", "apply_vignetting",
    "circle_of_confusion_px", "disc_kernel", "distortion_source_map", "gaussian_kernel",
    "motion_kernel", "motion_px_from_angular_velocity", "sample_optics_params", "vignetting_map",
]

#: Borders of the convolutions: "reflect" folds light leaving the frame back in (flux conserved),
#: "black" treats the outside as dark (light leaving the frame is lost).
BORDERS = ("reflect", "black")
#: Outside the ideal image after distortion: "black" (no light there) or "replicate" (edge pixel).
DISTORTION_BORDERS = ("black", "replicate")
#: Dark rings of the Airy pattern: zeros of J1 (x = pi r / (lambda N)); the kernel ends at the 5th.
_AIRY_ZEROS = (3.8317, 7.0156, 10.1735, 13.3237, 16.4706)
_MAX_PX = 512.0  # largest blur radius / sigma / motion accepted (px); beyond it is not a lens
_GLARE_MAX_SIDE = 256  # the glare tail is convolved where the longer side is at most this (px)
_MAX_LEVEL = 5  # coarsest pyramid level of the bloom (1/32 resolution)
#: Radiance above this is scaled down by a power of two before the lens (and back after): the
#: sums of the FFTs (glare tail, large kernels) over an image would overflow float32 beyond it.
#: A power of two scales every float32 operation exactly: the result is the same numbers.
PRESCALE_ABOVE = 2.0 ** 100


# ---- validation ---------------------------------------------------------------------------------
def _num(name: str, v: Any, *, lo: float | None = None, hi: float | None = None,
         lo_open: bool = False, allow_inf: bool = False, what: str = "a number") -> float:
    """``v`` as a float, or a one-line FogsimInputError naming ``name`` and ``what`` was expected
    with its bounds (:func:`fogsim.physics.checks.real_scalar`: NumPy scalars accepted, bools and
    strings refused)."""
    bounds = [f"{'>' if lo_open else '>='} {lo:g}"] if lo is not None else []
    bounds += [f"<= {hi:g}"] if hi is not None else []
    desc = what if allow_inf or what != "a number" else "a finite number"
    return real_scalar(v, name, lo=lo, hi=hi, lo_open=lo_open, allow_inf=allow_inf,
                       expected=desc + (" " + " and ".join(bounds) if bounds else ""))


def _vec(name: str, v: Any, n: int | None, *, what: str = "numbers", **kw: Any) -> tuple[float, ...]:
    """``v`` as a tuple of ``n`` floats (any length >= 1 when ``n`` is None)."""
    if isinstance(v, (str, bytes)) or not hasattr(v, "__len__"):
        raise FogsimInputError(f"{name}={v!r}: expected a tuple of {n or 'one or more'} {what}")
    items = list(v)
    if (n is not None and len(items) != n) or not items:
        raise FogsimInputError(f"{name}={v!r}: expected a tuple of {n or 'one or more'} {what}, "
                               f"got {len(items)}")
    return tuple(_num(f"{name}[{i}]", x, what=what, **kw) for i, x in enumerate(items))


def _choice(name: str, v: Any, options: tuple[str, ...]) -> str:
    if not isinstance(v, str) or v not in options:
        raise FogsimInputError(f"{name}={v!r}: expected one of {', '.join(map(repr, options))}")
    return v


def _check_radiance(radiance: Any, name: str = "radiance") -> tuple[np.ndarray, float]:
    """Validated C-contiguous radiance and its maximum."""
    a = native(np.asarray(radiance))
    if a.ndim != 3 or a.shape[2] != 3 or a.shape[0] < 1 or a.shape[1] < 1:
        raise FogsimInputError(f"{name}: expected linear RGB radiance of shape (H, W, 3), "
                               f"got shape {a.shape}")
    if a.dtype not in (np.float32, np.float64):
        raise FogsimInputError(f"{name}: expected float32 (or float64) linear radiance, got dtype "
                               f"{a.dtype}")
    lo, hi = float(a.min()), float(a.max())
    if not (math.isfinite(lo) and math.isfinite(hi)):
        bad = int((~np.isfinite(a)).sum())
        raise FogsimInputError(f"{name}: contains {bad} NaN or infinite values; expected finite "
                               "non-negative radiance")
    if lo < 0:
        raise FogsimInputError(f"{name}: contains negative values (min {lo:g}); expected radiance "
                               ">= 0")
    return np.ascontiguousarray(a), hi


def _check_depth(depth_m: Any, shape: tuple[int, ...], name: str = "depth_m") -> np.ndarray:
    z = np.asarray(depth_m)
    if z.ndim != 2 or z.shape != tuple(shape[:2]):
        raise FogsimInputError(f"{name}: expected a (H, W) = {tuple(shape[:2])} depth map in metres, "
                               f"got shape {z.shape}")
    if not np.issubdtype(z.dtype, np.floating) and not np.issubdtype(z.dtype, np.integer):
        raise FogsimInputError(f"{name}: expected a numeric depth map, got dtype {z.dtype}")
    z = z.astype(np.float64)
    if np.isnan(z).any():
        raise FogsimInputError(f"{name}: contains {int(np.isnan(z).sum())} NaN values; expected "
                               "z-depth > 0 m (inf for sky)")
    if (z <= 0).any():
        raise FogsimInputError(f"{name}: contains depths <= 0 (min {z.min():g}); expected z-depth "
                               "> 0 m")
    return z


def _camera(shape: tuple[int, ...], intrinsics: Intrinsics | None) -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy) with a 0-based principal point; a default camera when None.

    The default: principal point at the image centre, ``fx = fy = W`` (a horizontal field of view
    of 53 degrees, about a road camera's).
    """
    h, w = int(shape[0]), int(shape[1])
    if intrinsics is None:
        return float(w), float(w), (w - 1) / 2.0, (h - 1) / 2.0
    if not isinstance(intrinsics, Intrinsics):
        raise FogsimInputError(f"intrinsics: expected a fogsim.camera.Intrinsics or None, got "
                               f"{type(intrinsics).__name__}")
    intrinsics.check_shape(shape, "radiance")
    o = intrinsics.pixel_origin
    return float(intrinsics.fx), float(intrinsics.fy), float(intrinsics.cx - o), float(intrinsics.cy - o)


# ---- convolution machinery ----------------------------------------------------------------------
def _mirror_symmetric(k: np.ndarray) -> bool:
    return bool(np.array_equal(k, k[::-1, :]) and np.array_equal(k, k[:, ::-1]))


def _kept_border_conv(img: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Convolution in which the light a pixel would send out of the frame stays in that pixel.

    ``out(q) = sum_{o: q - o inside} k(o) I(q - o) + I(q) sum_{o: q - o outside} k(o)``: the
    zero-border convolution plus each pixel's own value times the share of the kernel that fell
    outside. For a point-symmetric kernel (``k(o) = k(-o)``, as every kernel here) the light a
    pixel loses through the frame is exactly that share, so the operator conserves the sum *and*
    keeps a uniform image uniform (its rows and columns both sum to 1); the interior (farther
    from every edge than the kernel's reach) is the plain convolution. ``k`` is already flipped
    for ``cv2.filter2D``.
    """
    out = cv2.filter2D(img, -1, k, borderType=cv2.BORDER_CONSTANT)
    if out.ndim < img.ndim:
        out = out[..., None]
    h, w = img.shape[:2]
    ry, rx = k.shape[0] // 2, k.shape[1] // 2
    total = np.asarray(k.sum(dtype=np.float64), img.dtype)

    def missing(shape: tuple[int, int]) -> np.ndarray:  # kernel share outside a frame of `shape`
        cover = cv2.filter2D(np.ones(shape, dtype=img.dtype), -1, k, borderType=cv2.BORDER_CONSTANT)
        return np.maximum(total - cover, 0).astype(img.dtype)

    def add(rows: slice, cols: slice, miss: np.ndarray) -> None:
        out[rows, cols] += img[rows, cols] * (miss[..., None] if img.ndim == 3 else miss)

    if 2 * ry >= h or 2 * rx >= w:  # the kernel spans the frame: every pixel may lose light
        miss = missing((h, w))
        miss[ry:h - ry, rx:w - rx] = 0
        add(slice(None), slice(None), miss)
        return out.reshape(img.shape)
    # only the edge strips lose light, and what they lose depends on the distance to the edges
    # alone: the share of a (2 ry + 1) x (2 rx + 1) frame (its first / middle / last rows and
    # columns stand for the image's first ry, interior and last ry ones), spread over the strips
    small = missing((2 * ry + 1, 2 * rx + 1))
    cols = np.concatenate([np.arange(rx), np.full(w - 2 * rx, rx), np.arange(rx + 1, 2 * rx + 1)])
    if ry:
        add(slice(0, ry), slice(None), small[:ry][:, cols])
        add(slice(h - ry, h), slice(None), small[ry + 1:][:, cols])
    if rx:
        mid = slice(ry, h - ry)
        add(mid, slice(0, rx), np.broadcast_to(small[ry, :rx], (h - 2 * ry, rx)))
        add(mid, slice(w - rx, w), np.broadcast_to(small[ry, rx + 1:], (h - 2 * ry, rx)))
    return out.reshape(img.shape)


def _filter(img: np.ndarray, kernel: np.ndarray, border: str) -> np.ndarray:
    """Convolve ``img`` (H, W[, C]) with an odd-sized, centred, normalised, point-symmetric 2-D
    kernel.

    ``reflect``: the light that would leave the frame stays inside, so the sum is conserved
    exactly and a uniform image stays uniform. For a kernel symmetric about both axes that is
    OpenCV's BORDER_REFLECT (the light folded back, mirrored about the edge); for any other
    kernel (a diagonal motion) mirroring would brighten one corner and darken the other, so the
    light that would leave stays in the pixel it comes from (:func:`_kept_border_conv`; the two
    agree away from the edges). ``black``: zero outside.
    """
    if kernel.shape == (1, 1):
        return img.copy()
    k = np.ascontiguousarray(kernel[::-1, ::-1], dtype=img.dtype)  # filter2D correlates
    if border == "black":
        return cv2.filter2D(img, -1, k, borderType=cv2.BORDER_CONSTANT)
    if _mirror_symmetric(k):
        return cv2.filter2D(img, -1, k, borderType=cv2.BORDER_REFLECT)
    return _kept_border_conv(img, k)


def _filter_channels(img: np.ndarray, kernels: list[np.ndarray], border: str) -> np.ndarray:
    """A different kernel per channel."""
    out = np.empty_like(img)
    for c, k in enumerate(kernels):
        out[..., c] = _filter(np.ascontiguousarray(img[..., c]), k, border)
    return out


def _gaussian(img: np.ndarray, sigma: float, border: str) -> np.ndarray:
    k = gaussian_kernel(sigma).astype(img.dtype)
    bt = cv2.BORDER_REFLECT if border == "reflect" else cv2.BORDER_CONSTANT
    return cv2.sepFilter2D(img, -1, k, k, borderType=bt)


def _trim(k: np.ndarray) -> np.ndarray:
    """Drop all-zero outer rows / columns in symmetric pairs (the kernel stays centred)."""
    while k.shape[0] > 1 and not k[0].any() and not k[-1].any():
        k = k[1:-1]
    while k.shape[1] > 1 and not k[:, 0].any() and not k[:, -1].any():
        k = k[:, 1:-1]
    return k


# ---- kernels ------------------------------------------------------------------------------------
def gaussian_kernel(sigma_px: float, truncate: float = 4.0) -> np.ndarray:
    r"""Sampled, normalised 1-D Gaussian, the kernel of ``scipy.ndimage.gaussian_filter``.

    :math:`g_i \propto \exp(-i^2 / 2\sigma^2)` for :math:`|i| \le \lfloor 4\sigma + 0.5\rfloor`,
    :math:`\sum_i g_i = 1`.

    Parameters
    ----------
    sigma_px : float
        Standard deviation in pixels (> 0).
    truncate : float
        Half-width in standard deviations (finite, > 0 and at most 100).

    Returns
    -------
    kernel : ndarray (2 r + 1,) float64
    """
    s = _num("sigma_px", sigma_px, lo=0.0, lo_open=True, hi=_MAX_PX, what="a standard deviation in px")
    t = _num("truncate", truncate, lo=0.0, lo_open=True, hi=100.0, what="a half-width in standard deviations")
    r = int(t * s + 0.5)
    x = np.arange(-r, r + 1, dtype=np.float64)
    g = np.exp(-0.5 * (x / s) ** 2)
    return g / g.sum()


def airy_kernel(f_number: float, wavelength_nm: float, pixel_pitch_um: float, *,
                supersample: int = 9) -> np.ndarray:
    r"""Diffraction-limited PSF of a circular aperture, integrated over square pixels.

    .. math:: I(r) = I_0 \left[\frac{2 J_1(x)}{x}\right]^2, \qquad x = \frac{\pi r}{\lambda N}

    with :math:`r` the distance on the sensor, :math:`\lambda` the wavelength and :math:`N` the
    f-number; the first dark ring is at :math:`r = 1.22\,\lambda N`. The kernel ends at the 5th dark
    ring (:math:`x = 16.47`, 97 % of the energy) and is normalised to sum 1; each pixel is the mean
    of ``supersample`` x ``supersample`` point samples.

    Parameters
    ----------
    f_number : float
        Aperture f-number N (> 0).
    wavelength_nm : float
        Wavelength in nm.
    pixel_pitch_um : float
        Pixel pitch in micrometres.
    supersample : int
        Samples per pixel and axis.

    Returns
    -------
    kernel : ndarray (2 R + 1, 2 R + 1) float64

    References
    ----------
    .. [1] M. Born, E. Wolf, "Principles of Optics", 7th ed., 1999, section 8.5.2.
    """
    from scipy.special import j1

    n = _num("f_number", f_number, lo=0.0, lo_open=True, hi=1000.0, what="an f-number")
    lam = _num("wavelength_nm", wavelength_nm, lo=100.0, hi=20000.0, what="a wavelength in nm")
    pitch = _num("pixel_pitch_um", pixel_pitch_um, lo=0.0, lo_open=True, hi=1000.0,
                 what="a pixel pitch in um")
    lam_n = lam * 1e-3 * n  # um
    r_max_um = _AIRY_ZEROS[-1] / math.pi * lam_n
    big_r = max(1, math.ceil(r_max_um / pitch - 0.5))
    if big_r > _MAX_PX:
        raise FogsimInputError(f"f_number={f_number!r}: the Airy pattern is wider than {_MAX_PX:g} px "
                               "at this pixel pitch; expected a smaller f-number")
    ss = int(supersample)
    sub = (np.arange(ss) + 0.5) / ss - 0.5
    pos = (np.arange(-big_r, big_r + 1)[:, None] + sub[None, :]).ravel() * pitch  # um
    r = np.hypot(pos[:, None], pos[None, :])
    x = math.pi * r / lam_n
    with np.errstate(invalid="ignore", divide="ignore"):
        i = np.where(x > 0, (2.0 * j1(x) / x) ** 2, 1.0)
    i[r > r_max_um] = 0.0
    m = 2 * big_r + 1
    k = i.reshape(m, ss, m, ss).sum(axis=(1, 3))
    return k / k.sum()


def disc_kernel(radius_px: float, *, supersample: int = 16) -> np.ndarray:
    r"""Pillbox (defocus) kernel: the fraction of each pixel inside a disc of radius ``radius_px``.

    .. math:: K(\mathbf{x}) = \frac{1}{\pi R^2}\,[\,|\mathbf{x}| \le R\,]

    integrated over square pixels (``supersample`` samples per axis) and normalised to sum 1.

    Parameters
    ----------
    radius_px : float
        Blur-circle radius R in pixels (0 gives the 1 x 1 identity kernel).
    supersample : int
        Samples per pixel and axis.

    Returns
    -------
    kernel : ndarray (2 ceil(R) + 1, 2 ceil(R) + 1) float64
    """
    rad = _num("radius_px", radius_px, lo=0.0, hi=_MAX_PX, what="a radius in px")
    if rad == 0:
        return np.ones((1, 1))
    big_r = max(1, math.ceil(rad - 0.5 + 1e-12))
    ss = int(supersample)
    sub = (np.arange(ss) + 0.5) / ss - 0.5
    pos = (np.arange(-big_r, big_r + 1)[:, None] + sub[None, :]).ravel()
    inside = (pos[:, None] ** 2 + pos[None, :] ** 2) <= rad * rad
    m = 2 * big_r + 1
    k = inside.reshape(m, ss, m, ss).sum(axis=(1, 3)).astype(np.float64)
    if k.sum() == 0:  # a disc smaller than every sample: a point
        return np.ones((1, 1))
    return _trim(k / k.sum())


def motion_kernel(motion_px: tuple[float, float]) -> np.ndarray:
    r"""Linear motion-blur kernel: a segment from :math:`-\mathbf{d}/2` to :math:`+\mathbf{d}/2`.

    The image of a point moves uniformly by :math:`\mathbf{d} = (d_x, d_y)` px over the exposure, so
    its PSF is a box of length :math:`|\mathbf{d}|` along :math:`\mathbf{d}`, centred on the
    mid-exposure position. The segment is splatted bilinearly (``8 |d|`` samples), so a dot
    blurs into a line whose integral over its peak is :math:`|\mathbf{d}|` px long, one pixel
    wide. Sum 1, point-symmetric.

    Parameters
    ----------
    motion_px : (float, float)
        Image displacement (dx, dy) in pixels over the exposure (x right, y down).

    Returns
    -------
    kernel : ndarray (2 ry + 1, 2 rx + 1) float64

    References
    ----------
    .. [1] M. Potmesil, I. Chakravarty, "Modeling motion blur in computer-generated images",
       SIGGRAPH 1983.
    """
    dx, dy = _vec("motion_px", motion_px, 2, what="displacements in px", lo=-_MAX_PX, hi=_MAX_PX)
    length = math.hypot(dx, dy)
    if length == 0:
        return np.ones((1, 1))
    rx, ry = math.ceil(abs(dx) / 2) + 1, math.ceil(abs(dy) / 2) + 1
    n = max(2, math.ceil(8 * length))
    t = (np.arange(n) + 0.5) / n - 0.5
    x, y = t * dx + rx, t * dy + ry
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = x - x0, y - y0
    x0, y0 = x0.astype(np.intp), y0.astype(np.intp)
    k = np.zeros((2 * ry + 1, 2 * rx + 1))
    for oy, ox, wgt in ((0, 0, (1 - fx) * (1 - fy)), (0, 1, fx * (1 - fy)),
                        (1, 0, (1 - fx) * fy), (1, 1, fx * fy)):
        np.add.at(k, (y0 + oy, x0 + ox), wgt)
    k = 0.5 * (k + k[::-1, ::-1])  # exact point symmetry
    if dx == 0 or dy == 0:  # axis-aligned: exactly mirror-symmetric (fast reflect border)
        k = 0.5 * (k + k[::-1, :])
        k = 0.5 * (k + k[:, ::-1])
    k[k < 1e-12 * k.max()] = 0.0
    return _trim(k / k.sum())


# ---- PSF, defocus, motion -----------------------------------------------------------------------
def apply_gaussian_psf(radiance: np.ndarray, sigma_px: float, *, border: str = "reflect") -> np.ndarray:
    r"""Blur with a Gaussian point spread function (lens aberrations, sensor crosstalk).

    .. math:: L'(\mathbf{x}) = (L * G_\sigma)(\mathbf{x}), \qquad
              G_\sigma(\mathbf{x}) = \frac{1}{2\pi\sigma^2} e^{-|\mathbf{x}|^2 / 2\sigma^2}

    Separable, sampled as :func:`gaussian_kernel` (the same numbers as
    ``scipy.ndimage.gaussian_filter(L, (sigma, sigma, 0), mode="reflect")``).

    Parameters
    ----------
    radiance : ndarray (H, W, 3) float32
        Linear radiance, any non-negative scale.
    sigma_px : float
        PSF standard deviation in pixels; 0 gives the input back.
    border : {"reflect", "black"}
        See docs/camera_optics.md#borders-and-energy-conservation.

    Returns
    -------
    ndarray (H, W, 3), the dtype of ``radiance``
    """
    a, _ = _check_radiance(radiance)
    s = _num("sigma_px", sigma_px, lo=0.0, hi=_MAX_PX, what="a standard deviation in px")
    _choice("border", border, BORDERS)
    return a.copy() if s == 0 else _gaussian(a, s, border)


def apply_diffraction(radiance: np.ndarray, f_number: float, pixel_pitch_um: float,
                      wavelengths_nm: tuple[float, float, float] = (610.0, 550.0, 465.0), *,
                      border: str = "reflect") -> np.ndarray:
    r"""Convolve each channel with the Airy pattern of its wavelength (:func:`airy_kernel`).

    .. math:: L'_c = L_c * \mathrm{Airy}(N, \lambda_c, p)

    Red blurs more than blue (the Airy radius :math:`1.22\,\lambda N` grows with wavelength).

    Parameters
    ----------
    radiance : ndarray (H, W, 3) float32
    f_number : float
        Aperture f-number N.
    pixel_pitch_um : float
        Pixel pitch p in micrometres.
    wavelengths_nm : (float, float, float)
        Effective wavelength of the R, G, B channels in nm.
    border : {"reflect", "black"}

    Returns
    -------
    ndarray (H, W, 3), the dtype of ``radiance``

    References
    ----------
    .. [1] M. Born, E. Wolf, "Principles of Optics", 7th ed., 1999, section 8.5.2.
    """
    a, _ = _check_radiance(radiance)
    lams = _vec("wavelengths_nm", wavelengths_nm, 3, what="wavelengths in nm", lo=100.0, hi=20000.0)
    _choice("border", border, BORDERS)
    return _filter_channels(a, [airy_kernel(f_number, lam, pixel_pitch_um) for lam in lams], border)


def apply_defocus(radiance: np.ndarray, radius_px: float, *, border: str = "reflect") -> np.ndarray:
    r"""Uniform defocus: convolve with a pillbox of radius ``radius_px`` (:func:`disc_kernel`).

    .. math:: L' = L * \frac{[\,|\mathbf{x}| \le R\,]}{\pi R^2}

    Parameters
    ----------
    radiance : ndarray (H, W, 3) float32
    radius_px : float
        Blur-circle radius in pixels; 0 gives the input back.
    border : {"reflect", "black"}

    Returns
    -------
    ndarray (H, W, 3), the dtype of ``radiance``
    """
    a, _ = _check_radiance(radiance)
    _choice("border", border, BORDERS)
    return _filter(a, disc_kernel(radius_px), border)


def circle_of_confusion_px(depth_m: Any, *, focus_distance_m: float, f_number: float,
                           focal_length_mm: float, pixel_pitch_um: float) -> np.ndarray:
    r"""Thin-lens blur-circle radius in pixels of objects at z-depth ``depth_m``.

    .. math:: c = \frac{f}{N}\,\frac{f}{s_f - f}\,\frac{|s - s_f|}{s}, \qquad
              R = \frac{c}{2 p}

    with :math:`f` the focal length, :math:`N` the f-number, :math:`s_f` the focus distance,
    :math:`s` the object distance (z-depth) and :math:`p` the pixel pitch. At
    :math:`s \to \infty`, :math:`c = f^2 / (N (s_f - f))`.

    Parameters
    ----------
    depth_m : float or array_like
        Planar z-depth in metres (> 0; inf for sky).
    focus_distance_m : float
        Distance the lens is focused at, in metres (> focal length).
    f_number : float
    focal_length_mm : float
    pixel_pitch_um : float

    Returns
    -------
    radius_px : ndarray float64, the shape of ``depth_m``

    References
    ----------
    .. [1] M. Potmesil, I. Chakravarty, "A lens and aperture camera model for synthetic image
       generation", SIGGRAPH 1981.
    """
    n = _num("f_number", f_number, lo=0.0, lo_open=True, hi=1000.0, what="an f-number")
    f = _num("focal_length_mm", focal_length_mm, lo=0.0, lo_open=True, hi=1e5,
             what="a focal length in mm") * 1e-3
    sf = _num("focus_distance_m", focus_distance_m, lo=f, lo_open=True, allow_inf=True,
              what="a focus distance in m, beyond the focal length,")
    p = _num("pixel_pitch_um", pixel_pitch_um, lo=0.0, lo_open=True, hi=1000.0,
             what="a pixel pitch in um") * 1e-6
    s = np.asarray(depth_m, dtype=np.float64)
    if np.isnan(s).any() or (s <= 0).any():
        raise FogsimInputError("depth_m: expected z-depth > 0 m (inf for sky), got NaN or <= 0")
    with np.errstate(invalid="ignore", divide="ignore"):
        if math.isinf(sf):
            c = np.where(np.isinf(s), 0.0, (f / n) * f / s)
        else:
            rel = np.where(np.isinf(s), 1.0, np.abs(s - sf) / s)
            c = (f / n) * (f / (sf - f)) * rel
    return c / (2.0 * p)


def _depth_defocus(img: np.ndarray, radius_px: np.ndarray, layers: int, border: str) -> np.ndarray:
    lo, hi = float(radius_px.min()), float(radius_px.max())
    if hi - lo < 1e-3 or layers == 1:
        return _filter(img, disc_kernel((lo + hi) / 2), border)
    levels = np.linspace(lo, hi, layers)
    step = levels[1] - levels[0]
    out = np.zeros_like(img)
    for rho in levels:
        w = np.clip(1.0 - np.abs(radius_px - rho) / step, 0.0, 1.0).astype(img.dtype)
        if not w.any():
            continue
        out += _filter(img * w[..., None], disc_kernel(rho), border)
    return out


def apply_depth_defocus(radiance: np.ndarray, depth_m: Any, *, focus_distance_m: float,
                        f_number: float, focal_length_mm: float, pixel_pitch_um: float,
                        layers: int = 4, max_radius_px: float = 32.0,
                        border: str = "reflect") -> np.ndarray:
    r"""Depth-dependent defocus: a thin-lens circle of confusion per pixel, in depth layers.

    Each pixel's blur radius :math:`R(\mathbf{x})` is :func:`circle_of_confusion_px` of its depth
    (capped at ``max_radius_px``). ``layers`` radii :math:`\rho_k` span
    :math:`[\min R, \max R]`; a pixel's light is split between the two nearest with linear
    weights :math:`w_k(\mathbf{x})` (:math:`\sum_k w_k = 1`) and

    .. math:: L' = \sum_k (w_k L) * \mathrm{disc}_{\rho_k},

    so each pixel spreads its own light with (about) its own blur circle: flux is conserved. Not
    modelled: occlusion (a blurred foreground edge adds to, but does not hide, the background).

    Parameters
    ----------
    radiance : ndarray (H, W, 3) float32
    depth_m : ndarray (H, W)
        Planar z-depth in metres (> 0, inf for sky).
    focus_distance_m, f_number, focal_length_mm, pixel_pitch_um : float
        Thin lens, see :func:`circle_of_confusion_px`.
    layers : int
        Number of blur radii (1 to 32).
    max_radius_px : float
        Cap on the blur radius.
    border : {"reflect", "black"}

    Returns
    -------
    ndarray (H, W, 3), the dtype of ``radiance``

    References
    ----------
    .. [1] M. Potmesil, I. Chakravarty, "A lens and aperture camera model for synthetic image
       generation", SIGGRAPH 1981.
    """
    a, _ = _check_radiance(radiance)
    z = _check_depth(depth_m, a.shape)
    n_layers = _int("layers", layers, 1, 32)
    cap = _num("max_radius_px", max_radius_px, lo=0.0, lo_open=True, hi=_MAX_PX, what="a radius in px")
    _choice("border", border, BORDERS)
    r = circle_of_confusion_px(z, focus_distance_m=focus_distance_m, f_number=f_number,
                               focal_length_mm=focal_length_mm, pixel_pitch_um=pixel_pitch_um)
    return _depth_defocus(a, np.minimum(r, cap), n_layers, border)


def _int(name: str, v: Any, lo: int, hi: int) -> int:
    return int_scalar(v, name, lo=lo, hi=hi, expected=f"an integer from {lo} to {hi}")


def motion_px_from_angular_velocity(angular_velocity_rad_s: tuple[float, float], exposure_s: float,
                                    fx_px: float, fy_px: float) -> tuple[float, float]:
    r"""Image displacement over the exposure of a camera turning at a constant angular velocity.

    For a small rotation about the camera's x axis (pitch, :math:`\omega_x`) and y axis (yaw,
    :math:`\omega_y`), OpenCV camera frame (x right, y down, z forward), a point near the
    principal point moves by

    .. math:: d_x = -f_x\,\omega_y\,t, \qquad d_y = f_y\,\omega_x\,t

    over the exposure time :math:`t`. (Off axis it moves up to :math:`1 + \tan^2\theta` times more;
    the blur kernel is taken as the same everywhere.)

    Parameters
    ----------
    angular_velocity_rad_s : (float, float)
        (omega_x, omega_y) in rad/s.
    exposure_s : float
        Exposure time in seconds.
    fx_px, fy_px : float
        Focal lengths in pixels.

    Returns
    -------
    (dx_px, dy_px) : (float, float)
    """
    wx, wy = _vec("angular_velocity_rad_s", angular_velocity_rad_s, 2, what="angular velocities in rad/s",
                  lo=-1e3, hi=1e3)
    t = _num("exposure_s", exposure_s, lo=0.0, hi=60.0, what="an exposure time in s")
    fx = _num("fx_px", fx_px, lo=0.0, lo_open=True, what="a focal length in px")
    fy = _num("fy_px", fy_px, lo=0.0, lo_open=True, what="a focal length in px")
    return (-fx * wy * t, fy * wx * t)


def apply_motion_blur(radiance: np.ndarray, motion_px: tuple[float, float], *,
                      border: str = "reflect") -> np.ndarray:
    r"""Linear motion blur: convolve with :func:`motion_kernel` of the displacement ``motion_px``.

    .. math:: L'(\mathbf{x}) = \int_{-1/2}^{1/2} L(\mathbf{x} - u\,\mathbf{d})\,du

    Parameters
    ----------
    radiance : ndarray (H, W, 3) float32
    motion_px : (float, float)
        Image displacement (dx, dy) in pixels over the exposure; see
        :func:`motion_px_from_angular_velocity` for a turning camera.
    border : {"reflect", "black"}

    Returns
    -------
    ndarray (H, W, 3), the dtype of ``radiance``

    References
    ----------
    .. [1] M. Potmesil, I. Chakravarty, "Modeling motion blur in computer-generated images",
       SIGGRAPH 1983.
    """
    a, _ = _check_radiance(radiance)
    _choice("border", border, BORDERS)
    return _filter(a, motion_kernel(motion_px), border)


# ---- vignetting ---------------------------------------------------------------------------------
@functools.lru_cache(maxsize=4)
def _vignetting_cached(h: int, w: int, cam: tuple[float, float, float, float], natural: bool,
                       k: tuple[float, float, float], dtype: str, channels: int) -> np.ndarray:
    fx, fy, cx, cy = cam
    ax = ((np.arange(w, dtype=np.float64) - cx) / fx) ** 2
    ay = ((np.arange(h, dtype=np.float64) - cy) / fy) ** 2
    r2 = ay[:, None] + ax[None, :]
    v = np.ones((h, w)) if not natural else 1.0 / (1.0 + r2) ** 2
    if any(k):
        v = v * np.maximum(0.0, 1.0 + r2 * (k[0] + r2 * (k[1] + r2 * k[2])))
    v = v.astype(dtype)
    if channels > 1:
        v = np.repeat(v[..., None], channels, axis=2)
    v.setflags(write=False)
    return v


def vignetting_map(shape: tuple[int, ...], intrinsics: Intrinsics | None = None, *,
                   natural: bool = True, k: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    r"""Relative illumination :math:`V(\mathbf{x})` of each pixel (1 on the optical axis).

    .. math:: V = \cos^4\theta \cdot \max\!\left(0,\ 1 + k_1 r^2 + k_2 r^4 + k_3 r^6\right),
              \qquad r^2 = \tan^2\theta = \left(\frac{u - c_x}{f_x}\right)^2
              + \left(\frac{v - c_y}{f_y}\right)^2

    :math:`\cos^4\theta = (1 + r^2)^{-2}` is the natural falloff of an ideal lens (irradiance at
    field angle :math:`\theta`); the polynomial in the normalised radius :math:`r` models optical
    (mechanical) vignetting. ``natural=False`` leaves only the polynomial.

    Parameters
    ----------
    shape : (H, W, ...)
    intrinsics : Intrinsics or None
        Camera; None: principal point at the image centre and ``fx = fy = W``.
    natural : bool
        Include the cos^4 law.
    k : (float, float, float)
        Polynomial coefficients (k1, k2, k3) in :math:`r^2, r^4, r^6`.

    Returns
    -------
    V : ndarray (H, W) float64

    References
    ----------
    .. [1] S. B. Kang, R. Weiss, "Can we calibrate a camera using an image of a flat, textureless
       Lambertian surface?", ECCV 2000 (cos^4 law and vignetting).
    .. [2] D. B. Goldman, J.-H. Chen, "Vignette and exposure calibration and compensation",
       ICCV 2005 (polynomial vignetting).
    """
    if len(shape) < 2 or shape[0] < 1 or shape[1] < 1:
        raise FogsimInputError(f"shape={shape!r}: expected (H, W, ...)")
    kk = _vec("k", k, 3, what="vignetting coefficients", lo=-1e6, hi=1e6)
    cam = _camera(tuple(shape), intrinsics)
    return np.array(_vignetting_cached(int(shape[0]), int(shape[1]), cam, bool(natural), kk,
                                       "float64", 1))


def apply_vignetting(radiance: np.ndarray, intrinsics: Intrinsics | None = None, *,
                     natural: bool = True, k: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    r"""Multiply the radiance by :func:`vignetting_map`: :math:`L' = V(\mathbf{x})\,L`.

    Parameters
    ----------
    radiance : ndarray (H, W, 3) float32
    intrinsics : Intrinsics or None
        None: principal point at the image centre and ``fx = fy = W``.
    natural : bool
        Natural cos^4 falloff.
    k : (float, float, float)
        Polynomial vignetting; with ``natural=False`` and ``k = 0`` the input comes back.

    Returns
    -------
    ndarray (H, W, 3), the dtype of ``radiance``
    """
    a, _ = _check_radiance(radiance)
    kk = _vec("k", k, 3, what="vignetting coefficients", lo=-1e6, hi=1e6)
    cam = _camera(a.shape, intrinsics)
    out = _finish(a, cam, bool(natural), kk, (0.0, 0.0), (0.0,) * 5, "black")
    return a.copy() if out is a else out


# ---- chromatic aberration and distortion --------------------------------------------------------
def _undistort_grid(h: int, w: int, cam: tuple[float, float, float, float],
                    coeffs: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """For each distorted pixel, its undistorted (ideal pinhole) pixel position, (H, W) float32.

    ``cv2.undistortPoints`` (iterated to 1e-9 px) on a 4 px grid reaching 8 px beyond the image;
    the displacement (undistorted - distorted) is interpolated bilinearly to every pixel
    (``cv2.resize``, whose cell centres the grid matches). Interpolation error: 0.002 px for a
    road camera (k1 = -0.25 at fx = W), 0.03 px for k1 = -0.3 at fx = 0.8 W.
    """
    fx, fy, cx, cy = cam
    kmat = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    step = 4
    pad = 2 * step
    we, he = math.ceil((w + 2 * pad) / step) * step, math.ceil((h + 2 * pad) / step) * step
    gx = -pad + (np.arange(we // step) + 0.5) * step - 0.5
    gy = -pad + (np.arange(he // step) + 0.5) * step - 0.5
    grid = np.stack(np.broadcast_arrays(gx[None, :], gy[:, None]), axis=-1)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-9)
    und = cv2.undistortPoints(grid.reshape(-1, 1, 2), kmat, np.asarray(coeffs, dtype=np.float64), None,
                              None, kmat, crit).reshape(grid.shape)
    disp = (und - grid).astype(np.float32)
    full = cv2.resize(disp, (we, he), interpolation=cv2.INTER_LINEAR)[pad:pad + h, pad:pad + w]
    ux = full[..., 0] + np.arange(w, dtype=np.float32)[None, :]
    uy = full[..., 1] + np.arange(h, dtype=np.float32)[:, None]
    return ux, uy


@functools.lru_cache(maxsize=2)
def _geometry_maps(h: int, w: int, cam: tuple[float, float, float, float], coeffs: tuple[float, ...],
                   ca: tuple[float, float]) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """Source maps (map_x, map_y) float32: one shared, or R, G, B when there is lateral CA."""
    _, _, cx, cy = cam
    if any(coeffs):
        ux, uy = _undistort_grid(h, w, cam, coeffs)
    else:
        ux = np.ascontiguousarray(np.broadcast_to(np.arange(w, dtype=np.float32)[None, :], (h, w)))
        uy = np.ascontiguousarray(np.broadcast_to(np.arange(h, dtype=np.float32)[:, None], (h, w)))
    if not any(ca):
        maps: tuple = ((ux, uy),)
    else:
        maps = tuple(((np.float32(cx) + (ux - np.float32(cx)) * np.float32(1.0 / (1.0 + c))),
                      (np.float32(cy) + (uy - np.float32(cy)) * np.float32(1.0 / (1.0 + c))))
                     if c else (ux, uy) for c in (ca[0], 0.0, ca[1]))
    for m in maps:
        m[0].setflags(write=False)
        m[1].setflags(write=False)
    return maps


def distortion_source_map(shape: tuple[int, ...], coeffs: tuple[float, float, float, float, float],
                          intrinsics: Intrinsics | None = None) -> tuple[np.ndarray, np.ndarray]:
    r"""Where each pixel of the distorted image looks in the ideal pinhole image.

    OpenCV's Brown-Conrady model maps ideal normalised coordinates :math:`(x, y)` to distorted
    ones,

    .. math::
        x_d = x (1 + k_1 r^2 + k_2 r^4 + k_3 r^6) + 2 p_1 x y + p_2 (r^2 + 2 x^2), \\
        y_d = y (1 + k_1 r^2 + k_2 r^4 + k_3 r^6) + p_1 (r^2 + 2 y^2) + 2 p_2 x y,

    :math:`u = f_x x_d + c_x` (what ``cv2.projectPoints`` does). A distorted output pixel shows
    the ideal image at the inverse of that map, which is ``cv2.undistortPoints`` with ``P = K``
    (``cv2.initUndistortRectifyMap`` is the opposite direction: it builds the map that *removes*
    distortion).

    Parameters
    ----------
    shape : (H, W, ...)
    coeffs : (k1, k2, p1, p2, k3)
        OpenCV distortion coefficients.
    intrinsics : Intrinsics or None
        None: principal point at the image centre and ``fx = fy = W``.

    Returns
    -------
    map_x, map_y : ndarray (H, W) float32
        0-based pixel positions in the ideal image.

    References
    ----------
    .. [1] D. C. Brown, "Decentering distortion of lenses", Photogrammetric Engineering 32(3), 1966.
    """
    if len(shape) < 2 or shape[0] < 1 or shape[1] < 1:
        raise FogsimInputError(f"shape={shape!r}: expected (H, W, ...)")
    d = _vec("coeffs", coeffs, 5, what="distortion coefficients", lo=-1e3, hi=1e3)
    cam = _camera(tuple(shape), intrinsics)
    mx, my = _geometry_maps(int(shape[0]), int(shape[1]), cam, d, (0.0, 0.0))[0]
    return mx.copy(), my.copy()


def _finish(img: np.ndarray | _Pending, cam: tuple[float, float, float, float], natural: bool,
            k: tuple[float, float, float], ca: tuple[float, float], coeffs: tuple[float, ...],
            distortion_border: str, planar: bool = False) -> np.ndarray | tuple[np.ndarray, ...]:
    """Vignetting, lateral CA and distortion; ``img`` itself if none. With ``planar`` and CA on,
    the three (H, W) channel planes (no final merge) for a caller that reads planes.

    Distortion: one bilinear remap (per channel with CA). CA alone: the R and B planes magnified
    by ``cv2.warpAffine`` (the same bilinear resampling, no maps to read). A pending bloom/glare
    composite is formed strip by strip together with the vignetting and the split into planes.
    """
    pending = isinstance(img, _Pending)
    h, w = img.shape[:2]
    vig = natural or any(k)
    distort = any(coeffs)
    if not vig and not distort and not any(ca):
        return _materialise(img)
    dt = str(img.dtype)
    if not any(ca):
        if vig:
            v3 = _vignetting_cached(h, w, cam, natural, k, dt, 3)
            if pending:
                src = np.empty(img.shape, img.dtype)
                for y0, y1 in _strips(h):
                    cv2.multiply(img.rows(y0, y1), v3[y0:y1], dst=src[y0:y1])
            else:
                src = cv2.multiply(img, v3)
        else:
            src = _materialise(img)
        if not distort:
            return src
        mode = cv2.BORDER_CONSTANT if distortion_border == "black" else cv2.BORDER_REPLICATE
        mx, my = _geometry_maps(h, w, cam, coeffs, (0.0, 0.0))[0]
        return cv2.remap(src, mx, my, cv2.INTER_LINEAR, borderMode=mode, borderValue=0)
    v = _vignetting_cached(h, w, cam, natural, k, dt, 1) if vig else None
    if pending:
        planes = np.empty((3, h, w), img.dtype)
        for y0, y1 in _strips(h):
            t = img.rows(y0, y1)
            for c in range(3):
                if v is None:
                    planes[c, y0:y1] = t[..., c]
                else:
                    np.multiply(t[..., c], v[y0:y1], out=planes[c, y0:y1])
    else:
        planes = np.ascontiguousarray(img.transpose(2, 0, 1))
        if v is not None:
            for c in range(3):
                cv2.multiply(planes[c], v, dst=planes[c])
    if distort:
        mode = cv2.BORDER_CONSTANT if distortion_border == "black" else cv2.BORDER_REPLICATE
        maps = _geometry_maps(h, w, cam, coeffs, ca)
        outs = [cv2.remap(planes[c], m[0], m[1], cv2.INTER_LINEAR, borderMode=mode, borderValue=0)
                for c, m in enumerate(maps)]
    else:
        _, _, cx, cy = cam
        outs = []
        for c, a in ((0, ca[0]), (1, 0.0), (2, ca[1])):
            if a == 0:
                outs.append(planes[c])
                continue
            s = 1.0 / (1.0 + a)  # output x shows the input at c + (x - c) / (1 + a)
            mat = np.array([[s, 0.0, cx * (1 - s)], [0.0, s, cy * (1 - s)]])
            outs.append(cv2.warpAffine(planes[c], mat, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                       borderMode=cv2.BORDER_REPLICATE))
    return tuple(outs) if planar else cv2.merge(outs)


def apply_chromatic_aberration(radiance: np.ndarray, ca_fraction: tuple[float, float],
                               intrinsics: Intrinsics | None = None) -> np.ndarray:
    r"""Lateral chromatic aberration: R and B magnified about the principal point relative to G.

    .. math:: L'_c(\mathbf{x}) = L_c\!\left(\mathbf{c} + \frac{\mathbf{x} - \mathbf{c}}{1 + a_c}\right),
              \qquad c \in \{R, B\}

    so a point at radius :math:`r` from the principal point :math:`\mathbf{c}` shows at
    :math:`r(1 + a_R)` in red and :math:`r(1 + a_B)` in blue. Bilinear (``cv2.warpAffine`` of the
    R and B planes), edge pixels replicated outside. Radiance is resampled, not rescaled (the flux
    change :math:`(1 + a)^{-2}` is below 1 % for real lenses and is ignored).

    Parameters
    ----------
    radiance : ndarray (H, W, 3) float32
    ca_fraction : (float, float)
        (a_R, a_B), relative magnification of red and blue (typically +-1e-3).
    intrinsics : Intrinsics or None
        Principal point; None: the image centre.

    Returns
    -------
    ndarray (H, W, 3), the dtype of ``radiance``

    References
    ----------
    .. [1] J. Mallon, P. F. Whelan, "Calibration and removal of lateral chromatic aberration in
       images", Pattern Recognition Letters 28(1), 2007.
    """
    a, _ = _check_radiance(radiance)
    ca = _vec("ca_fraction", ca_fraction, 2, what="fractions", lo=-0.5, hi=0.5)
    cam = _camera(a.shape, intrinsics)
    out = _finish(a, cam, False, (0.0, 0.0, 0.0), ca, (0.0,) * 5, "replicate")
    return a.copy() if out is a else out


def apply_distortion(radiance: np.ndarray, coeffs: tuple[float, float, float, float, float],
                     intrinsics: Intrinsics | None = None, *, border: str = "black") -> np.ndarray:
    r"""Render what a distorting lens sees from an ideal pinhole image.

    :math:`L'(\mathbf{u}_d) = L(\mathbf{u})` with :math:`\mathbf{u}` the undistorted position of
    the distorted pixel :math:`\mathbf{u}_d` (:func:`distortion_source_map`), bilinear
    ``cv2.remap``. A 3-D point that ``cv2.projectPoints`` (with these coefficients) projects to
    :math:`\mathbf{u}_d` appears there.

    Parameters
    ----------
    radiance : ndarray (H, W, 3) float32
        Ideal pinhole image.
    coeffs : (k1, k2, p1, p2, k3)
        OpenCV distortion coefficients; all 0 gives the input back.
    intrinsics : Intrinsics or None
        None: principal point at the image centre and ``fx = fy = W``.
    border : {"black", "replicate"}
        What shows where the distorted view looks outside the ideal image (barrel distortion
        widens the view): no light, or the edge pixel.

    Returns
    -------
    ndarray (H, W, 3), the dtype of ``radiance``

    References
    ----------
    .. [1] D. C. Brown, "Decentering distortion of lenses", Photogrammetric Engineering 32(3), 1966.
    """
    a, _ = _check_radiance(radiance)
    d = _vec("coeffs", coeffs, 5, what="distortion coefficients", lo=-1e3, hi=1e3)
    _choice("border", border, DISTORTION_BORDERS)
    cam = _camera(a.shape, intrinsics)
    out = _finish(a, cam, False, (0.0, 0.0, 0.0), (0.0, 0.0), d, border)
    return a.copy() if out is a else out


# ---- glare and bloom ----------------------------------------------------------------------------
@functools.lru_cache(maxsize=8)
def _glare_otf(h: int, w: int, sy: float, sx: float, n: float, r0: float) -> np.ndarray:
    r"""rfft2 of the glare kernel on the (2h, 2w) torus of a grid with cells sy x sy px.

    :math:`P(r) \propto (1 + (r / r_0)^2)^{-n/2}` over every offset between two pixels of the
    image (|dy| < H, |dx| < W), each cell the mean of point samples ~1 px apart, sum 1.
    """
    m = int(min(8, max(1, math.ceil(max(sy, sx)))))
    sub = (np.arange(m) + 0.5) / m - 0.5
    oy = ((np.arange(h + 1)[:, None] + sub[None, :]).ravel() * sy) / r0
    ox = ((np.arange(w + 1)[:, None] + sub[None, :]).ravel() * sx) / r0
    q = (1.0 + oy[:, None] ** 2 + ox[None, :] ** 2) ** (-0.5 * n)
    q = q.reshape(h + 1, m, w + 1, m).sum(axis=(1, 3))
    iy = np.r_[0:h, h:0:-1]
    ix = np.r_[0:w, w:0:-1]
    k = q[np.ix_(iy, ix)]
    k /= k.sum()
    from scipy import fft

    return fft.rfft2(k)


def _fft_glare(src: np.ndarray, sy: float, sx: float, n: float, r0: float, border: str) -> np.ndarray:
    from scipy import fft

    h, w, c = src.shape
    otf = _glare_otf(h, w, sy, sx, n, r0)
    ext = np.zeros((2 * h, 2 * w, c), dtype=src.dtype)
    ext[:h, :w] = src
    if border == "reflect":  # period-2N mirror extension = BORDER_REFLECT, flux conserved
        ext[:h, w:] = src[:, ::-1]
        ext[h:] = ext[:h][::-1]
    spec = fft.rfft2(ext, axes=(0, 1))
    spec *= otf.astype(spec.dtype)[..., None]
    return np.ascontiguousarray(fft.irfft2(spec, s=(2 * h, 2 * w), axes=(0, 1))[:h, :w], dtype=src.dtype)


@functools.lru_cache(maxsize=16)
def _upsample_weights(n_low: int, n_high: int) -> np.ndarray:
    """Total weight of each low-res sample in ``cv2.resize(..., INTER_LINEAR)`` to n_high."""
    eye = np.eye(n_low, dtype=np.float32)
    return cv2.resize(eye, (n_low, n_high), interpolation=cv2.INTER_LINEAR).sum(axis=0, dtype=np.float64)


def _sums(a: np.ndarray) -> np.ndarray:
    return np.asarray(cv2.sumElems(a)[:3], dtype=np.float64)


_STRIP = 64  # rows per strip of the fused passes (a multiple of every pyramid factor)


class _Pending:
    """``base * base_scale + upsample(acc)``, not yet formed: the last stages read it in strips.

    ``acc`` is either full size (``s == 1``) or exactly ``s`` times smaller on both axes, so a
    strip of the bilinear upsampling is the upsampling of a few low-resolution rows (the same
    numbers as ``cv2.resize`` of the whole).
    """

    def __init__(self, base: np.ndarray, base_scale: float, acc: np.ndarray, s: int) -> None:
        self.base, self.base_scale, self.acc, self.s = base, base_scale, acc, s
        self.shape, self.dtype = base.shape, base.dtype

    def rows(self, y0: int, y1: int) -> np.ndarray:
        s, acc = self.s, self.acc
        if s == 1:
            up = acc[y0:y1]
        else:
            lo, hi = y0 // s, -(-y1 // s)
            a, b = max(lo - 1, 0), min(hi + 1, acc.shape[0])
            win = cv2.resize(acc[a:b], (self.shape[1], (b - a) * s), interpolation=cv2.INTER_LINEAR)
            up = win[y0 - a * s:y1 - a * s]
        if self.base_scale == 1:
            return cv2.add(self.base[y0:y1], up)
        return cv2.scaleAdd(self.base[y0:y1], self.base_scale, up)

    def full(self) -> np.ndarray:
        if self.s == 1:
            up = self.acc
        else:
            up = cv2.resize(self.acc, (self.shape[1], self.shape[0]), interpolation=cv2.INTER_LINEAR)
        dst = None if up is self.acc else up  # never write into acc: the composite stays valid
        if self.base_scale == 1:
            return cv2.add(self.base, up, dst=dst)
        return cv2.scaleAdd(self.base, self.base_scale, up, dst=dst)


def _materialise(img: np.ndarray | _Pending) -> np.ndarray:
    return img.full() if isinstance(img, _Pending) else img


def _strips(h: int):
    for y0 in range(0, h, _STRIP):
        yield y0, min(y0 + _STRIP, h)


def _halve(a: np.ndarray, size_hw: tuple[int, int]) -> np.ndarray:
    """Area average to ``size_hw``; an exact halving (even sides) by INTER_LINEAR, which at a
    factor of exactly 2 samples the middle of each 2 x 2 block: the same mean, faster."""
    h, w = a.shape[:2]
    exact = size_hw[0] * 2 == h and size_hw[1] * 2 == w
    return cv2.resize(a, size_hw[::-1], interpolation=cv2.INTER_LINEAR if exact else cv2.INTER_AREA)


def _threshold_and_halve(img: np.ndarray, threshold: float,
                         mix: tuple[float, float] | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One pass of strips: ``base`` = min(L, T) (or ``mix[0] L + mix[1] min(L, T)``) and the
    2 x 2 means of L and of min(L, T); even sides only."""
    h, w = img.shape[:2]
    base = np.empty_like(img)
    l1 = np.empty((h // 2, w // 2, 3), img.dtype)
    m1 = np.empty_like(l1)
    for y0, y1 in _strips(h):
        src = img[y0:y1]
        if mix is None:
            m = cv2.threshold(src, threshold, 0, cv2.THRESH_TRUNC, dst=base[y0:y1])[1]
        else:
            m = cv2.threshold(src, threshold, 0, cv2.THRESH_TRUNC)[1]
            cv2.addWeighted(src, mix[0], m, mix[1], 0.0, dst=base[y0:y1])
        size = (w // 2, (y1 - y0) // 2)  # exact halving: INTER_LINEAR is the 2 x 2 mean
        cv2.resize(src, size, dst=l1[y0 // 2:y1 // 2], interpolation=cv2.INTER_LINEAR)
        cv2.resize(m, size, dst=m1[y0 // 2:y1 // 2], interpolation=cv2.INTER_LINEAR)
    return base, l1, m1


def _scatter(img: np.ndarray, hi: float, *, fu: float, ft: float, n: float, r0: float, absorbed: float,
             threshold: float, b: float, sigmas: tuple[float, ...], weights: tuple[float, ...],
             border: str) -> np.ndarray | _Pending:
    r"""Bloom and veiling glare in one pass; ``img`` itself when both are off (see the docs).

    Returns the result as a :class:`_Pending` composite (formed by the caller, in strips) unless
    only the uniform veil is on.

    .. math:: L' = (1 - f)\,[L - bE + b\,(E * B)] + (1 - a)\,[f_u \bar L + f_t\,(L * P)],
              \quad E = \max(L - T, 0),\ f = f_u + f_t

    The wide kernels run on an area-averaged pyramid (each Gaussian of B where sigma spans >= 2
    cells, P by FFT at <= 256 px); INTER_AREA keeps the flux, so each part's flux is known from
    its low-resolution sum. The parts are added coarse to fine, upsampled once (bilinear) and
    scaled per channel so that the upsampled total carries exactly that flux.
    """
    h_full, w_full = img.shape[:2]
    f = fu + ft
    glare = f > 0
    bloom = b > 0 and hi > threshold
    if not glare and not bloom:
        return img
    sizes = [(h_full, w_full)]
    for _ in range(_MAX_LEVEL):
        hh, ww = sizes[-1]
        sizes.append(((hh + 1) // 2, (ww + 1) // 2))

    def cells(lev: int) -> float:  # full-resolution pixels per cell of a level
        return (h_full * w_full) / (sizes[lev][0] * sizes[lev][1])

    pyr_l = [img]

    def l_level(lev: int) -> np.ndarray:
        while len(pyr_l) <= lev:
            pyr_l.append(_halve(pyr_l[-1], sizes[len(pyr_l)]))
        return pyr_l[lev]

    parts: dict[int, list[tuple[np.ndarray, float]]] = {}
    flux = np.zeros(3)

    def add(lev: int, spread: np.ndarray, coef: float) -> None:
        flux[:] += coef * _sums(spread) * cells(lev)
        parts.setdefault(lev, []).append((spread, coef))

    base = None
    if bloom:
        levels = []
        for sig in sigmas:
            lev = 0
            # coarsest level with sigma >= 2 cells and a cell offset (s - 1) / 2 <= sigma / 8
            while (lev < _MAX_LEVEL and 2 ** (lev + 1) <= min(sig / 2, sig / 4 + 1)
                   and min(sizes[lev + 1]) >= 8):
                lev += 1
            levels.append(lev)
        # (1 - f) (L - bE) = (1 - f) ((1 - b) L + b min(L, T)); for b = 1 the base is min(L, T)
        # (scaled by 1 - f later), otherwise the mix
        mix = None if b == 1 else ((1 - f) * (1 - b), (1 - f) * b)
        if min(levels) > 0 and h_full % 2 == 0 and w_full % 2 == 0:
            base, l1, m1 = _threshold_and_halve(img, threshold, mix)  # one pass of strips
            pyr_l.append(l1)
        else:
            m = cv2.threshold(img, threshold, 0, cv2.THRESH_TRUNC)[1]
            m1 = None if min(levels) == 0 else _halve(m, sizes[1])
            base = m if mix is None else cv2.addWeighted(img, mix[0], m, mix[1], 0.0)
        if min(levels) == 0:
            pyr_e = [cv2.subtract(img, m)]  # (the full-resolution branch: m exists)
        else:  # E at 1/2 from the averages of L and min(L, T): no full-resolution E
            e1 = cv2.subtract(l_level(1), m1)
            pyr_e = [None, np.maximum(e1, 0, out=e1)]
        for lev in range(len(pyr_e), max(levels) + 1):
            pyr_e.append(_halve(pyr_e[-1], sizes[lev]))
        wsum = float(sum(weights))
        for sig, wgt, lev in zip(sigmas, weights, levels):
            if wgt == 0:
                continue
            s = 2.0 ** lev
            # the bilinear upsampling adds ~s^2 / 6 px^2
            sig_low = sig if lev == 0 else math.sqrt(sig * sig - s * s / 6) / s
            add(lev, _gaussian(pyr_e[lev], sig_low, border), (1 - f) * b * wgt / wsum)
    veil = None
    if ft > 0:
        lev = 0
        while max(sizes[lev]) > _GLARE_MAX_SIDE and lev < _MAX_LEVEL:
            lev += 1
        hh, ww = sizes[lev]
        add(lev, _fft_glare(l_level(lev), h_full / hh, w_full / ww, n, r0, border), (1 - absorbed) * ft)
    if fu > 0:
        top = len(pyr_l) - 1
        veil = (1 - absorbed) * fu * _sums(pyr_l[top]) * cells(top) / (h_full * w_full)
        flux[:] += veil * (h_full * w_full)
    if not parts:  # the uniform veil alone: (1 - f) L + veil in one pass
        mat = np.zeros((3, 4))
        mat[:, :3] = np.eye(3) * (1 - f)
        mat[:, 3] = veil
        return cv2.transform(img, mat)
    order = sorted(parts, reverse=True)
    acc = None
    for lev in range(order[0], order[-1] - 1, -1):
        if acc is not None:
            acc = cv2.resize(acc, sizes[lev][::-1], interpolation=cv2.INTER_LINEAR)
        for spread, coef in parts.get(lev, ()):
            acc = spread * np.asarray(coef, spread.dtype) if acc is None else cv2.scaleAdd(spread, coef, acc)
        if veil is not None and lev == order[0]:
            acc = cv2.add(acc, tuple(float(v) for v in veil) + (0.0,))
    finest = order[-1]
    if finest == 0:
        predicted = _sums(acc)
    else:  # the sum that the bilinear upsampling will give, from its weights
        hh, ww = sizes[finest]
        wy, wx = _upsample_weights(hh, h_full), _upsample_weights(ww, w_full)
        if np.ptp(wy) < 1e-6 * wy[0] and np.ptp(wx) < 1e-6 * wx[0]:  # integer factor: uniform
            predicted = _sums(acc) * (wy[0] * wx[0])
        else:
            rows = wy.astype(acc.dtype) @ acc.reshape(hh, -1)  # (ww * 3,)
            predicted = wx @ rows.reshape(ww, -1).astype(np.float64)
    scale = np.divide(flux, predicted, out=np.zeros(3), where=predicted > 0)
    acc = cv2.multiply(acc, tuple(float(v) for v in scale) + (0.0,))
    s = 2 ** finest
    if finest and (sizes[finest][0] * s != h_full or sizes[finest][1] * s != w_full):
        acc = cv2.resize(acc, (w_full, h_full), interpolation=cv2.INTER_LINEAR)  # not an integer factor
        s = 1
    if base is None:
        return _Pending(img, 1 - f, acc, s)
    return _Pending(base, 1 - f if b == 1 else 1.0, acc, s)


def _glare_args(uniform_fraction: float, psf_fraction: float, tail_exponent: float, core_px: float,
                absorbed_fraction: float, prefix: str = "") -> tuple[float, float, float, float, float]:
    fu = _num(prefix + "uniform_fraction", uniform_fraction, lo=0.0, hi=1.0, what="a fraction")
    ft = _num(prefix + "psf_fraction", psf_fraction, lo=0.0, hi=1.0, what="a fraction")
    if fu + ft > 1:
        raise FogsimInputError(f"{prefix}uniform_fraction + {prefix}psf_fraction = {fu + ft:g}: "
                               "expected a scattered fraction <= 1")
    n = _num(prefix + "tail_exponent", tail_exponent, lo=0.0, lo_open=True, hi=20.0, what="an exponent")
    r0 = _num(prefix + "core_px", core_px, lo=0.0, lo_open=True, hi=_MAX_PX, what="a core radius in px")
    a = _num(prefix + "absorbed_fraction", absorbed_fraction, lo=0.0, hi=1.0, what="a fraction")
    return fu, ft, n, r0, a


def _bloom_args(threshold: float, fraction: float, sigmas_px: Any, weights: Any,
                prefix: str = "") -> tuple[float, float, tuple[float, ...], tuple[float, ...]]:
    t = _num(prefix + "threshold", threshold, lo=0.0, allow_inf=True, what="a radiance level")
    b = _num(prefix + "fraction", fraction, lo=0.0, hi=1.0, what="a fraction")
    sig = _vec(prefix + "sigmas_px", sigmas_px, None, what="standard deviations in px", lo=0.0,
               lo_open=True, hi=_MAX_PX)
    wgt = _vec(prefix + "weights", weights, None, what="weights", lo=0.0)
    if len(wgt) != len(sig):
        raise FogsimInputError(f"{prefix}weights={weights!r}: expected one weight per sigma "
                               f"({len(sig)})")
    if sum(wgt) <= 0:
        raise FogsimInputError(f"{prefix}weights={weights!r}: expected weights with a positive sum")
    return t, b, sig, wgt


def apply_veiling_glare(radiance: np.ndarray, *, uniform_fraction: float = 0.0,
                        psf_fraction: float = 0.0, tail_exponent: float = 2.5, core_px: float = 4.0,
                        absorbed_fraction: float = 0.0, border: str = "reflect") -> np.ndarray:
    r"""Veiling glare: light scattered inside the lens, a uniform veil plus a wide power-law halo.

    .. math:: L' = (1 - f_u - f_t)\,L + (1 - a)\left[f_u\,\bar L + f_t\,(L * P)\right],
              \qquad P(r) \propto \left(1 + (r / r_0)^2\right)^{-n/2}

    :math:`\bar L` is the image's mean radiance per channel, :math:`P` the glare spread function
    (a :math:`1/r^n` tail with a core of radius :math:`r_0`, over every offset between two pixels,
    sum 1), :math:`a` the fraction of the scattered light absorbed by the barrel. The flux
    becomes :math:`(1 - a(f_u + f_t))` times the input's (reflect border). The tail is convolved
    by FFT on a copy at <= 256 px on the longer side (1/8 for 2048 px), so its structure finer
    than that cell is not resolved.

    Parameters
    ----------
    radiance : ndarray (H, W, 3) float32
    uniform_fraction : float
        :math:`f_u`, fraction of the light spread uniformly (the veiling glare index).
    psf_fraction : float
        :math:`f_t`, fraction spread by the tail :math:`P`.
    tail_exponent : float
        :math:`n`.
    core_px : float
        :math:`r_0` in pixels.
    absorbed_fraction : float
        :math:`a`.
    border : {"reflect", "black"}

    Returns
    -------
    ndarray (H, W, 3), the dtype of ``radiance``

    References
    ----------
    .. [1] J. J. McCann, A. Rizzi, "Camera and visual veiling glare in HDR images", Journal of the
       Society for Information Display 15(9), 2007.
    .. [2] E.-V. Talvala, A. Adams, M. Horowitz, M. Levoy, "Veiling glare in high dynamic range
       imaging", SIGGRAPH 2007.
    .. [3] ISO 9358:1994, "Veiling glare of image forming systems".
    """
    a, hi = _check_radiance(radiance)
    fu, ft, n, r0, ab = _glare_args(uniform_fraction, psf_fraction, tail_exponent, core_px, absorbed_fraction)
    _choice("border", border, BORDERS)
    out = _materialise(_scatter(a, hi, fu=fu, ft=ft, n=n, r0=r0, absorbed=ab, threshold=math.inf,
                                b=0.0, sigmas=(1.0,), weights=(1.0,), border=border))
    return a.copy() if out is a else out


def apply_bloom(radiance: np.ndarray, threshold: float, *, fraction: float = 1.0,
                sigmas_px: tuple[float, ...] = (4.0, 16.0, 64.0),
                weights: tuple[float, ...] = (0.6, 0.3, 0.1), border: str = "reflect") -> np.ndarray:
    r"""Bloom: the radiance above a saturation level spreads into a wide halo (street lamps).

    .. math:: E = \max(L - T, 0), \qquad L' = L - bE + b\,(E * B), \qquad
              B = \sum_i \frac{w_i}{\sum_j w_j}\,G_{\sigma_i}

    Only the excess :math:`E` over the level :math:`T` is spread (light below it is untouched);
    :math:`B` is a sum of Gaussians, each computed on an area-averaged pyramid level where
    :math:`\sigma_i` spans >= 2 cells and upsampled bilinearly; the spread is scaled so that it
    carries exactly the flux :math:`b \sum E` (reflect border): energy is conserved.

    Parameters
    ----------
    radiance : ndarray (H, W, 3) float32
    threshold : float
        :math:`T`, in the units of ``radiance`` (e.g. the radiance that saturates the sensor);
        inf gives the input back.
    fraction : float
        :math:`b`, the part of the excess that is spread.
    sigmas_px : tuple of float
        Standard deviations of the Gaussians in pixels.
    weights : tuple of float
        Their weights (normalised).
    border : {"reflect", "black"}

    Returns
    -------
    ndarray (H, W, 3), the dtype of ``radiance``

    References
    ----------
    .. [1] G. Spencer, P. Shirley, K. Zimmerman, D. P. Greenberg, "Physically-based glare effects
       for digital images", SIGGRAPH 1995.
    .. [2] M. Kawase, "Practical implementation of high dynamic range rendering", Game Developers
       Conference 2004 (bloom on a downsampled pyramid).
    """
    a, hi = _check_radiance(radiance)
    t, b, sig, wgt = _bloom_args(threshold, fraction, sigmas_px, weights)
    _choice("border", border, BORDERS)
    out = _materialise(_scatter(a, hi, fu=0.0, ft=0.0, n=1.0, r0=1.0, absorbed=0.0, threshold=t, b=b,
                                sigmas=sig, weights=wgt, border=border))
    return a.copy() if out is a else out


# ---- parameters ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class OpticsParams:
    r"""Lens of :func:`apply_optics`; the defaults do nothing (the input comes back exactly).

    Parameters
    ----------
    psf_sigma_px : float
        Gaussian PSF standard deviation in px (:func:`apply_gaussian_psf`).
    diffraction : bool
        Convolve with the Airy pattern of ``f_number`` at ``wavelengths_nm`` (needs
        ``f_number`` and ``pixel_pitch_um``; :func:`apply_diffraction`).
    f_number : float or None
        Aperture f-number (diffraction and thin-lens defocus).
    pixel_pitch_um : float or None
        Pixel pitch in micrometres (diffraction and thin-lens defocus).
    wavelengths_nm : (float, float, float)
        Effective R, G, B wavelengths in nm.
    defocus_radius_px : float
        Uniform defocus: pillbox radius in px (:func:`apply_defocus`).
    focus_distance_m : float or None
        Thin-lens, depth-dependent defocus focused at this distance (needs ``f_number``,
        ``focal_length_mm``, ``pixel_pitch_um`` and ``depth_m`` in :func:`apply_optics`;
        :func:`apply_depth_defocus`). Not together with ``defocus_radius_px``.
    focal_length_mm : float or None
        Focal length in mm (thin-lens defocus).
    defocus_layers : int
        Depth layers of the thin-lens defocus.
    defocus_max_radius_px : float
        Cap on the thin-lens blur radius in px.
    motion_px : (float, float)
        Image motion (dx, dy) in px over the exposure (:func:`apply_motion_blur`).
    angular_velocity_rad_s : (float, float)
        Camera pitch and yaw rates (omega_x, omega_y) in rad/s; with ``exposure_s`` and the focal
        lengths they add :func:`motion_px_from_angular_velocity` to ``motion_px``.
    exposure_s : float
        Exposure time in seconds (for ``angular_velocity_rad_s``) of :func:`apply_optics` alone:
        :func:`fogsim.camera.capture` and the torch twin blur over the exposure they chose for the
        frame instead (:func:`fogsim.camera.camera_model.frame_optics`).
    natural_vignetting : bool
        cos^4 falloff (:func:`apply_vignetting`).
    vignetting_k : (float, float, float)
        Polynomial vignetting (k1, k2, k3) in r^2, r^4, r^6.
    lateral_ca_fraction : (float, float)
        Magnification of R and B relative to G (:func:`apply_chromatic_aberration`).
    distortion_coeffs : (float, float, float, float, float)
        OpenCV (k1, k2, p1, p2, k3) (:func:`apply_distortion`).
    distortion_border : {"black", "replicate"}
        What shows beyond the ideal image after distortion.
    glare_uniform_fraction : float
        Veiling glare: fraction spread uniformly (:func:`apply_veiling_glare`).
    glare_psf_fraction : float
        Fraction spread by the power-law glare PSF.
    glare_tail_exponent : float
        Exponent n of the glare PSF's 1/r^n tail.
    glare_core_px : float
        Core radius r0 of the glare PSF in px.
    glare_absorbed_fraction : float
        Fraction of the scattered light absorbed.
    bloom_threshold : float
        Bloom saturation level in the units of the radiance (inf: no bloom; :func:`apply_bloom`).
    bloom_fraction : float
        Part of the excess over the level that is spread.
    bloom_sigmas_px : tuple of float
        Standard deviations of the bloom Gaussians in px.
    bloom_weights : tuple of float
        Their weights.
    border : {"reflect", "black"}
        Border of every convolution (docs/camera_optics.md#borders-and-energy-conservation).

    Raises
    ------
    FogsimInputError
        A parameter out of range, naming it.
    """

    psf_sigma_px: float = 0.0
    diffraction: bool = False
    f_number: float | None = None
    pixel_pitch_um: float | None = None
    wavelengths_nm: tuple[float, float, float] = (610.0, 550.0, 465.0)
    defocus_radius_px: float = 0.0
    focus_distance_m: float | None = None
    focal_length_mm: float | None = None
    defocus_layers: int = 4
    defocus_max_radius_px: float = 32.0
    motion_px: tuple[float, float] = (0.0, 0.0)
    angular_velocity_rad_s: tuple[float, float] = (0.0, 0.0)
    exposure_s: float = 0.0
    natural_vignetting: bool = False
    vignetting_k: tuple[float, float, float] = (0.0, 0.0, 0.0)
    lateral_ca_fraction: tuple[float, float] = (0.0, 0.0)
    distortion_coeffs: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    distortion_border: str = "black"
    glare_uniform_fraction: float = 0.0
    glare_psf_fraction: float = 0.0
    glare_tail_exponent: float = 2.5
    glare_core_px: float = 4.0
    glare_absorbed_fraction: float = 0.0
    bloom_threshold: float = math.inf
    bloom_fraction: float = 1.0
    bloom_sigmas_px: tuple[float, ...] = (4.0, 16.0, 64.0)
    bloom_weights: tuple[float, ...] = (0.6, 0.3, 0.1)
    border: str = "reflect"

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        def optional(name: str, **kw: Any) -> None:
            v = getattr(self, name)
            if v is not None:
                put(name, _num(name, v, **kw))

        put("psf_sigma_px", _num("psf_sigma_px", self.psf_sigma_px, lo=0.0, hi=_MAX_PX,
                                 what="a standard deviation in px"))
        for name in ("diffraction", "natural_vignetting"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise FogsimInputError(f"{name}={getattr(self, name)!r}: expected True or False")
            put(name, bool(getattr(self, name)))
        optional("f_number", lo=0.0, lo_open=True, hi=1000.0, what="an f-number")
        optional("pixel_pitch_um", lo=0.0, lo_open=True, hi=1000.0, what="a pixel pitch in um")
        optional("focal_length_mm", lo=0.0, lo_open=True, hi=1e5, what="a focal length in mm")
        optional("focus_distance_m", lo=0.0, lo_open=True, allow_inf=True, what="a focus distance in m")
        put("wavelengths_nm", _vec("wavelengths_nm", self.wavelengths_nm, 3, what="wavelengths in nm",
                                   lo=100.0, hi=20000.0))
        put("defocus_radius_px", _num("defocus_radius_px", self.defocus_radius_px, lo=0.0, hi=_MAX_PX,
                                      what="a radius in px"))
        put("defocus_layers", _int("defocus_layers", self.defocus_layers, 1, 32))
        put("defocus_max_radius_px", _num("defocus_max_radius_px", self.defocus_max_radius_px, lo=0.0,
                                          lo_open=True, hi=_MAX_PX, what="a radius in px"))
        put("motion_px", _vec("motion_px", self.motion_px, 2, what="displacements in px",
                              lo=-_MAX_PX, hi=_MAX_PX))
        put("angular_velocity_rad_s", _vec("angular_velocity_rad_s", self.angular_velocity_rad_s, 2,
                                           what="angular velocities in rad/s", lo=-1e3, hi=1e3))
        put("exposure_s", _num("exposure_s", self.exposure_s, lo=0.0, hi=60.0, what="an exposure time in s"))
        put("vignetting_k", _vec("vignetting_k", self.vignetting_k, 3, what="vignetting coefficients",
                                 lo=-1e6, hi=1e6))
        put("lateral_ca_fraction", _vec("lateral_ca_fraction", self.lateral_ca_fraction, 2,
                                        what="fractions", lo=-0.5, hi=0.5))
        put("distortion_coeffs", _vec("distortion_coeffs", self.distortion_coeffs, 5,
                                      what="distortion coefficients", lo=-1e3, hi=1e3))
        _choice("distortion_border", self.distortion_border, DISTORTION_BORDERS)
        for name, v in zip(("glare_uniform_fraction", "glare_psf_fraction", "glare_tail_exponent",
                            "glare_core_px", "glare_absorbed_fraction"),
                           _glare_args(self.glare_uniform_fraction, self.glare_psf_fraction,
                                       self.glare_tail_exponent, self.glare_core_px,
                                       self.glare_absorbed_fraction, prefix="glare_")):
            put(name, v)
        for name, v in zip(("bloom_threshold", "bloom_fraction", "bloom_sigmas_px", "bloom_weights"),
                           _bloom_args(self.bloom_threshold, self.bloom_fraction, self.bloom_sigmas_px,
                                       self.bloom_weights, prefix="bloom_")):
            put(name, v)
        _choice("border", self.border, BORDERS)
        if self.diffraction and (self.f_number is None or self.pixel_pitch_um is None):
            raise FogsimInputError("diffraction=True: expected f_number and pixel_pitch_um")
        if self.diffraction:
            airy_kernel(self.f_number, max(self.wavelengths_nm), self.pixel_pitch_um, supersample=1)
        if self.focus_distance_m is not None:
            missing = [n for n in ("f_number", "focal_length_mm", "pixel_pitch_um")
                       if getattr(self, n) is None]
            if missing:
                raise FogsimInputError(f"focus_distance_m={self.focus_distance_m!r}: thin-lens defocus "
                                       f"also needs {', '.join(missing)}")
            if self.focus_distance_m <= self.focal_length_mm * 1e-3:
                raise FogsimInputError(f"focus_distance_m={self.focus_distance_m!r}: expected a focus "
                                       f"distance beyond the focal length ({self.focal_length_mm:g} mm)")
            if self.defocus_radius_px > 0:
                raise FogsimInputError("defocus_radius_px and focus_distance_m: expected one defocus "
                                       "model, not both")


def apply_optics(radiance: np.ndarray, params: OpticsParams, *, intrinsics: Intrinsics | None = None,
                 depth_m: np.ndarray | None = None) -> np.ndarray:
    r"""The whole lens: PSF, defocus, motion, bloom and glare, vignetting, CA and distortion.

    Runs, in this order (docs/camera_optics.md#pipeline-and-conventions), whichever effects
    ``params`` switches on: :func:`apply_gaussian_psf`, :func:`apply_diffraction`,
    :func:`apply_defocus` or :func:`apply_depth_defocus`, :func:`apply_motion_blur`,
    :func:`apply_bloom` with :func:`apply_veiling_glare` (one pass), :func:`apply_vignetting`,
    then :func:`apply_chromatic_aberration` with :func:`apply_distortion` (one resampling per
    channel).

    Parameters
    ----------
    radiance : ndarray (H, W, 3) float32
        Linear RGB radiance, any non-negative scale (cd/m^2 or relative).
    params : OpticsParams
        The lens; ``OpticsParams()`` gives the input back exactly.
    intrinsics : Intrinsics or None
        Camera (vignetting, CA, distortion, angular-velocity motion). None: principal point at the
        image centre and ``fx = fy = W``.
    depth_m : ndarray (H, W) or None
        Planar z-depth in metres, needed by thin-lens defocus (``params.focus_distance_m``).

    Returns
    -------
    ndarray (H, W, 3)
        Radiance at the sensor, the dtype and scale of ``radiance``.

    Raises
    ------
    FogsimInputError
        Radiance not a finite non-negative (H, W, 3) float array, params not an OpticsParams, a
        depth map missing or malformed, intrinsics of another image size.

    Examples
    --------
    >>> import numpy as np
    >>> from fogsim.camera.optics import OpticsParams, apply_optics
    >>> lamp = np.zeros((64, 96, 3), np.float32); lamp[32, 48] = 1000.0
    >>> out = apply_optics(lamp, OpticsParams(psf_sigma_px=1.0, bloom_threshold=10.0))
    >>> out.shape, out.dtype, bool(abs(out.sum() - lamp.sum()) < 1e-3 * lamp.sum())
    ((64, 96, 3), dtype('float32'), True)
    >>> np.array_equal(apply_optics(lamp, OpticsParams()), lamp)
    True
    """
    a, hi = _check_radiance(radiance)
    out = _optics(a, hi, params, intrinsics=intrinsics, depth_m=depth_m)
    return a.copy() if out is a else out


def _optics(a: np.ndarray, hi: float, params: OpticsParams, *, intrinsics: Intrinsics | None = None,
            depth_m: np.ndarray | None = None, planar: bool = False) -> np.ndarray | tuple[np.ndarray, ...]:
    """:func:`apply_optics` on checked C-contiguous radiance ``a`` of maximum ``hi``; returns ``a``
    itself (not a copy) when no effect is on. ``planar``: the result may come as three (H, W)
    channel planes (when the last step, lateral CA, resamples the planes apart)."""
    if not isinstance(params, OpticsParams):
        raise FogsimInputError(f"params: expected an OpticsParams, got {type(params).__name__}")
    p = params
    if hi > PRESCALE_ABOVE:  # the FFTs' sums would overflow float32; the lens is linear
        s = 2.0 ** math.floor(math.log2(hi))  # <= 2^127: finite in float32
        low = _optics(a * np.float32(1.0 / s), hi / s, replace(p, bloom_threshold=p.bloom_threshold / s),
                      intrinsics=intrinsics, depth_m=depth_m, planar=planar)
        if isinstance(low, tuple):
            return tuple(c * np.float32(s) for c in low)
        return low * np.float32(s)
    cam = _camera(a.shape, intrinsics)
    z = None if depth_m is None else _check_depth(depth_m, a.shape)
    out = a
    dx, dy = p.motion_px
    if p.exposure_s > 0 and any(p.angular_velocity_rad_s):
        mx, my = motion_px_from_angular_velocity(p.angular_velocity_rad_s, p.exposure_s, cam[0], cam[1])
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
        bt = cv2.BORDER_REFLECT if p.border == "reflect" else cv2.BORDER_CONSTANT
        out = cv2.sepFilter2D(out, -1, kx.astype(out.dtype), ky.astype(out.dtype), borderType=bt)
    if p.diffraction:
        out = _filter_channels(out, [airy_kernel(p.f_number, lam, p.pixel_pitch_um)
                                     for lam in p.wavelengths_nm], p.border)
    if p.focus_distance_m is not None:
        if z is None:
            raise FogsimInputError("depth_m: thin-lens defocus (params.focus_distance_m) needs a "
                                   "(H, W) z-depth map in metres")
        r = circle_of_confusion_px(z, focus_distance_m=p.focus_distance_m, f_number=p.f_number,
                                   focal_length_mm=p.focal_length_mm, pixel_pitch_um=p.pixel_pitch_um)
        out = _depth_defocus(out, np.minimum(r, p.defocus_max_radius_px), p.defocus_layers, p.border)
    elif p.defocus_radius_px > 0:
        out = _filter(out, disc_kernel(p.defocus_radius_px), p.border)
    if motion is not None:
        out = _filter(out, motion, p.border)
    out = _scatter(out, hi, fu=p.glare_uniform_fraction, ft=p.glare_psf_fraction,
                   n=p.glare_tail_exponent, r0=p.glare_core_px, absorbed=p.glare_absorbed_fraction,
                   threshold=p.bloom_threshold, b=p.bloom_fraction, sigmas=p.bloom_sigmas_px,
                   weights=p.bloom_weights, border=p.border)
    return _finish(out, cam, p.natural_vignetting, p.vignetting_k, p.lateral_ca_fraction,
                   p.distortion_coeffs, p.distortion_border, planar)


# ---- sampling -----------------------------------------------------------------------------------
#: Default ranges of :func:`sample_optics_params` (uniform), a road camera: mild PSF, barrel
#: distortion, small lateral CA, natural vignetting, a little veiling glare and camera shake.
#: Bloom is off unless ``bloom_threshold`` is given (it is in the units of the radiance).
SAMPLE_RANGES: dict[str, tuple[float, float]] = {
    "psf_sigma_px": (0.3, 1.0),
    "distortion_k1": (-0.25, 0.05),
    "distortion_k2": (-0.02, 0.05),
    "distortion_p1": (-5e-4, 5e-4),
    "distortion_p2": (-5e-4, 5e-4),
    "vignetting_k1": (-0.2, 0.0),
    "lateral_ca_red_fraction": (0.0, 1.5e-3),
    "lateral_ca_blue_fraction": (-1.5e-3, 0.0),
    "motion_x_px": (-1.5, 1.5),
    "motion_y_px": (-0.5, 0.5),
    "glare_uniform_fraction": (0.0, 0.02),
    "glare_psf_fraction": (0.0, 0.04),
}
#: Range names for one component of a tuple field.
_COMPONENTS: dict[str, tuple[str, int]] = {
    **{f"distortion_{c}": ("distortion_coeffs", i) for i, c in enumerate(("k1", "k2", "p1", "p2", "k3"))},
    **{f"vignetting_k{i + 1}": ("vignetting_k", i) for i in range(3)},
    "lateral_ca_red_fraction": ("lateral_ca_fraction", 0),
    "lateral_ca_blue_fraction": ("lateral_ca_fraction", 1),
    "motion_x_px": ("motion_px", 0), "motion_y_px": ("motion_px", 1),
    "angular_velocity_x_rad_s": ("angular_velocity_rad_s", 0),
    "angular_velocity_y_rad_s": ("angular_velocity_rad_s", 1),
    **{f"wavelength_{c}_nm": ("wavelengths_nm", i) for i, c in enumerate("rgb")},
}
_SCALARS = ("psf_sigma_px", "f_number", "pixel_pitch_um", "defocus_radius_px", "focus_distance_m",
            "focal_length_mm", "defocus_max_radius_px", "exposure_s", "glare_uniform_fraction",
            "glare_psf_fraction", "glare_tail_exponent", "glare_core_px", "glare_absorbed_fraction",
            "bloom_threshold", "bloom_fraction")


def sample_optics_params(rng: np.random.Generator | int | None = None, **ranges: Any) -> OpticsParams:
    """Draw a random lens for augmentation.

    Every scalar field of :class:`OpticsParams` and every tuple component named in the table
    below can be given as ``(lo, hi)`` (uniform draw) or as one number (fixed); ``None`` keeps the
    field's default. Other fields of :class:`OpticsParams` (``natural_vignetting``, ``border``,
    ``bloom_sigmas_px``, ...) are passed through as given. Defaults: :data:`SAMPLE_RANGES` and
    ``natural_vignetting=True``. Draws happen in sorted name order, so a seed gives the same lens.

    Tuple components: ``distortion_k1, distortion_k2, distortion_p1, distortion_p2, distortion_k3,
    vignetting_k1..3, lateral_ca_red_fraction, lateral_ca_blue_fraction, motion_x_px,
    motion_y_px, angular_velocity_x_rad_s, angular_velocity_y_rad_s, wavelength_r_nm,
    wavelength_g_nm, wavelength_b_nm``.

    Parameters
    ----------
    rng : numpy.random.Generator, int or None
        Random generator or seed (an int >= 0). None: seed 0, so that the call is reproducible
        (as :func:`fogsim.camera.capture`); pass a Generator for fresh draws.
    **ranges
        ``name=(lo, hi)``, ``name=value`` or ``name=None``.

    Returns
    -------
    OpticsParams

    Examples
    --------
    >>> from fogsim.camera.optics import sample_optics_params
    >>> p = sample_optics_params(0, bloom_threshold=50.0, psf_sigma_px=(0.5, 0.6))
    >>> 0.5 <= p.psf_sigma_px <= 0.6 and p.bloom_threshold == 50.0 and p.natural_vignetting
    True
    """
    gen = as_generator(rng, default_seed=0)  # None: seed 0
    names = {f.name for f in fields(OpticsParams)}
    spec: dict[str, Any] = dict(SAMPLE_RANGES)
    fixed: dict[str, Any] = {"natural_vignetting": True}
    for key, val in ranges.items():
        if key in _COMPONENTS or key in _SCALARS:
            spec[key] = val
        elif key in names:
            fixed[key] = val
        else:
            raise FogsimInputError(f"sample_optics_params: unknown parameter {key!r}; expected a field "
                                   "of OpticsParams or a component such as 'distortion_k1'")
    for key in list(spec):  # a whole tuple given fixed replaces the default ranges of its components
        if key in _COMPONENTS and _COMPONENTS[key][0] in fixed and key not in ranges:
            del spec[key]
    values: dict[str, Any] = {}
    for key in sorted(spec):
        v = spec[key]
        if v is None:
            continue
        if isinstance(v, (tuple, list)):
            if len(v) != 2:
                raise FogsimInputError(f"{key}={v!r}: expected a range (lo, hi) or one number")
            lo = _num(f"{key}[0]", v[0], allow_inf=True)
            hi = _num(f"{key}[1]", v[1], allow_inf=True)
            if lo > hi or (lo != hi and (math.isinf(lo) or math.isinf(hi))):
                raise FogsimInputError(f"{key}={v!r}: expected a finite range with lo <= hi")
            values[key] = lo if lo == hi else float(gen.uniform(lo, hi))
        else:
            values[key] = _num(key, v, allow_inf=True)
    kwargs: dict[str, Any] = dict(fixed)
    defaults = OpticsParams()
    for key, v in values.items():
        if key in _COMPONENTS:
            field_name, i = _COMPONENTS[key]
            cur = list(kwargs.get(field_name, getattr(defaults, field_name)))
            cur[i] = v
            kwargs[field_name] = tuple(cur)
        else:
            kwargs[key] = v
    return OpticsParams(**kwargs)
