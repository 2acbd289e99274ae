"""Full-reference image quality: PSNR, SSIM and CIEDE2000 (docs/metrics.md#image-quality).

Every function takes the prediction first and the ground truth second (``pred, gt``), as the rest
of :mod:`fogsim.metrics`; the library calls underneath take the reference first, and the order is
swapped for them. Images are (H, W) grey or (H, W, C) arrays, both of the same shape and of the
same kind of dtype:

* ``uint8``: data range 255 unless ``data_range`` says otherwise;
* ``uint16``: data range 65535 unless ``data_range`` says otherwise (give ``data_range=4095``
  for 12-bit data stored in 16 bits);
* float (and any other integer type): ``data_range`` must be given (1.0 for images in [0, 1]);
  nothing is guessed from the dtype.

Values must lie in ``[0, data_range]``: an image in [0, 255] scored with ``data_range=1`` is
refused rather than scored wrongly, and so is the reverse, float images whose every value lies
in [0, 1] under a stated ``data_range`` of 2 or more. NaN and infinite values are refused. (For a float
image against an 8-bit one, :func:`fogsim.metrics.evaluate_folders` brings the pair to one scale
first: see its docstring.)
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from fogsim.errors import FogsimInputError
from fogsim.physics.checks import int_scalar, native, real_scalar

#: Data range (peak value) assumed for an integer dtype when ``data_range`` is not given.
_DEFAULT_RANGES = {np.dtype(np.uint8): 255.0, np.dtype(np.uint16): 65535.0}

#: Parameters of the SSIM of Wang et al. 2004 (Sec. III-C): an 11x11 circular-symmetric Gaussian
#: window of standard deviation 1.5 normalised to unit sum, K1 = 0.01, K2 = 0.03, and population
#: (not sample) statistics inside the window.
WANG2004_SSIM = {"gaussian_weights": True, "sigma": 1.5, "use_sample_covariance": False,
                 "K1": 0.01, "K2": 0.03}


def default_data_range(dtype) -> float | None:
    """The data range fogsim assumes for ``dtype``: 255 for uint8, 65535 for uint16, else None.

    >>> default_data_range(np.uint8), default_data_range(np.uint16), default_data_range(np.float32)
    (255.0, 65535.0, None)
    """
    return _DEFAULT_RANGES.get(np.dtype(dtype).newbyteorder("="))  # '>u2' is uint16 too


def _as_image(a, name: str) -> np.ndarray:
    a = native(np.asarray(a))
    if a.dtype.kind not in "uif" or a.dtype == np.bool_:
        raise FogsimInputError(f"{name}: expected a numeric image array, got dtype {a.dtype}")
    if a.ndim not in (2, 3):
        raise FogsimInputError(f"{name}: expected an (H, W) or (H, W, C) image, got shape {a.shape}")
    if a.ndim == 3 and a.shape[2] > 4:
        raise FogsimInputError(f"{name}: expected channels last, (H, W, C) with C <= 4, got shape "
                               f"{a.shape} (a (C, H, W) array? transpose it to (H, W, C))")
    if a.size == 0:
        raise FogsimInputError(f"{name}: the image is empty (shape {a.shape})")
    if a.dtype.kind == "f" and not np.isfinite(a).all():
        raise FogsimInputError(f"{name}: holds NaN or infinite values")
    return a


def _check_pair(pred, gt) -> tuple[np.ndarray, np.ndarray]:
    p = _as_image(pred, "pred")
    g = _as_image(gt, "gt")
    if p.shape != g.shape:
        raise FogsimInputError(f"pred shape {p.shape} does not match gt shape {g.shape}")
    if p.dtype != g.dtype and not (p.dtype.kind == g.dtype.kind == "f"):
        raise FogsimInputError(f"pred is {p.dtype} but gt is {g.dtype}: give both images at the "
                               "same bit depth (or both as floats with one data_range)")
    return p, g


#: Largest ``data_range`` taken: beyond it PSNR's and SSIM's squares overflow float64 (an
#: OverflowError at 1e300, SSIM null from about 1e77); no image format holds such values.
MAX_DATA_RANGE = 1e30


def _data_range(p: np.ndarray, g: np.ndarray, data_range: float | None) -> float:
    """The data range to use (validated), and a check that both images lie inside it."""
    if data_range is None:
        dr = default_data_range(p.dtype)
        if dr is None:
            raise FogsimInputError(f"data_range: {p.dtype} images need an explicit data_range "
                                   "(1.0 for images in [0, 1], 255.0 for images in [0, 255])")
    else:
        dr = real_scalar(data_range, "data_range", lo=0.0, lo_open=True, hi=MAX_DATA_RANGE,
                         expected=f"a number in (0, {MAX_DATA_RANGE:g}]")
    tol = 1e-6 * dr
    top = max(float(p.max()), float(g.max())) if p.size else 0.0
    if data_range is not None and dr >= 2.0 and 0.0 < top <= 1.0 and p.dtype.kind == "f" \
            and g.dtype.kind == "f":  # floats only: a dark 8-bit frame or a 0/1 mask is valid
        # the reverse mistake: [0, 1] images under a range of 255 score PSNR 74 dB for 26
        raise FogsimInputError(f"data_range={dr:g}: every value of both images lies in [0, 1] "
                               f"(max {top:.6g}); images in [0, 1] take data_range=1.0")
    for name, a in (("pred", p), ("gt", g)):
        lo, hi = float(a.min()), float(a.max())
        if lo < -tol or hi > dr + tol:
            raise FogsimInputError(f"{name}: values span [{lo:.6g}, {hi:.6g}], outside [0, "
                                   f"data_range={dr:g}]; give the data_range of the images "
                                   "(e.g. 1.0 for [0, 1], 255 for [0, 255])")
    return dr


def psnr(pred, gt, *, data_range: float | None = None) -> float:
    r"""Peak signal-to-noise ratio in dB, through :func:`skimage.metrics.peak_signal_noise_ratio`.

    .. math:: \mathrm{PSNR} = 10 \log_{10} \frac{R^2}{\mathrm{MSE}},\qquad
              \mathrm{MSE} = \frac{1}{N} \sum_i (\hat x_i - x_i)^2

    with ``R = data_range`` and the mean taken over **all pixels and all channels at once** (one
    MSE for an RGB image, not the mean of three per-channel PSNRs), on the stored values (sRGB
    for 8-bit images; no conversion to luma). This is the convention of the dehazing benchmarks
    that score RGB images with scikit-image or MATLAB's ``psnr``; super-resolution papers often
    score the Y channel of YCbCr instead, which this function does not do. Identical images give
    ``inf``. Over a dataset, report the mean of the per-image values (what
    :func:`fogsim.metrics.evaluate_folders` does).

    Parameters
    ----------
    pred, gt : ndarray
        Prediction and ground truth, the same shape, (H, W) or (H, W, C).
    data_range : float, optional
        Peak value R: 255 for uint8 and 65535 for uint16 by default; required for floats.

    Returns
    -------
    float
        PSNR in dB (``inf`` for identical images).

    Examples
    --------
    >>> gt = np.zeros((4, 4), np.uint8)
    >>> pred = gt.copy(); pred[0, 0] = 16            # MSE = 16**2 / 16 = 16
    >>> round(psnr(pred, gt), 4)                     # 10 log10(255**2 / 16)
    36.0896
    """
    from skimage.metrics import peak_signal_noise_ratio

    p, g = _check_pair(pred, gt)
    dr = _data_range(p, g, data_range)
    with np.errstate(divide="ignore"):  # identical images: MSE 0 -> inf, by design
        return float(peak_signal_noise_ratio(g, p, data_range=dr))


def _channel_axis(a: np.ndarray, channel_axis) -> int | None:
    if isinstance(channel_axis, str) and channel_axis == "auto":
        return -1 if a.ndim == 3 else None
    if channel_axis is None:
        return None
    if a.ndim != 3:
        raise FogsimInputError(f"channel_axis={channel_axis!r}: a 2-D (grey) image has no "
                               "channel axis; use channel_axis=None")
    return int_scalar(channel_axis, "channel_axis", lo=-3, hi=2, expected="'auto', None or an axis "
                      "of the (H, W, C) image, -1 (or 2) for its channels")


def ssim(pred, gt, *, data_range: float | None = None, channel_axis: int | None | str = "auto",
         gaussian_weights: bool = True, sigma: float = 1.5, use_sample_covariance: bool = False,
         win_size: int | None = None, K1: float = 0.01, K2: float = 0.03) -> float:
    r"""Mean structural similarity (SSIM) through :func:`skimage.metrics.structural_similarity`.

    .. math:: \mathrm{SSIM}(x, y) = \frac{(2\mu_x\mu_y + C_1)(2\sigma_{xy} + C_2)}
              {(\mu_x^2 + \mu_y^2 + C_1)(\sigma_x^2 + \sigma_y^2 + C_2)},\quad
              C_1 = (K_1 R)^2,\ C_2 = (K_2 R)^2

    averaged over the image (the mean SSIM, MSSIM). The defaults are those of Wang, Bovik,
    Sheikh & Simoncelli, "Image quality assessment: from error visibility to structural
    similarity", IEEE TIP 13(4), 2004, Sec. III-C: ``gaussian_weights=True`` with ``sigma=1.5``
    (an 11x11 window: scikit-image truncates the Gaussian at 3.5 sigma), population statistics
    (``use_sample_covariance=False``), ``K1=0.01``, ``K2=0.03``, ``R = data_range``.
    scikit-image's own defaults differ (a 7x7 uniform window with sample covariance); pass
    ``gaussian_weights=False, use_sample_covariance=True`` to get them.

    Colour: SSIM is defined on one channel. For (H, W, C) images the SSIM is computed per channel
    (``channel_axis=-1``) and averaged, as scikit-image's ``channel_axis`` does; MATLAB's
    ``ssim`` on ``rgb2gray`` images (used by some dehazing papers) gives other numbers. Wang et
    al.'s reference MATLAB code also downsamples large images by ``round(min(H, W) / 256)``
    first; this function does not. The borders (half a window wide) are left out of the mean, as
    scikit-image does.

    Parameters
    ----------
    pred, gt : ndarray
        Prediction and ground truth, the same shape, (H, W) or (H, W, C); at least 11 pixels on
        each side with the default window.
    data_range : float, optional
        Peak value R: 255 for uint8 and 65535 for uint16 by default; required for floats.
    channel_axis : int or None or "auto"
        ``"auto"`` (default): -1 for (H, W, C) images, None for (H, W).
    gaussian_weights, sigma, use_sample_covariance, win_size, K1, K2
        Passed to scikit-image (defaults: Wang et al. 2004). ``sigma``, ``K1`` and ``K2`` must
        be finite numbers > 0 (Python or numpy scalars), ``win_size`` None or an odd int >= 3
        (with ``gaussian_weights`` the window is the Gaussian's, ``win_size`` only sets the
        border left out).

    Returns
    -------
    float
        The mean SSIM, 1.0 for identical images.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> img = rng.integers(0, 256, (32, 32, 3), dtype=np.uint8)
    >>> ssim(img, img)
    1.0
    """
    from skimage.metrics import structural_similarity

    p, g = _check_pair(pred, gt)
    dr = _data_range(p, g, data_range)
    axis = _channel_axis(p, channel_axis)
    sigma = real_scalar(sigma, "sigma", lo=0.0, lo_open=True, expected="a finite number > 0")
    K1 = real_scalar(K1, "K1", lo=0.0, lo_open=True, expected="a finite number > 0 (0.01)")
    K2 = real_scalar(K2, "K2", lo=0.0, lo_open=True, expected="a finite number > 0 (0.03)")
    if win_size is not None:
        want = "None or an odd int >= 3 (the SSIM window's side in pixels)"
        win_size = int_scalar(win_size, "win_size", lo=3, expected=want)
        if win_size % 2 == 0:
            raise FogsimInputError(f"win_size={win_size!r}: expected {want}")
    kw = {"win_size": win_size} if win_size is not None else {}
    if gaussian_weights:
        kw["sigma"] = sigma
    need = win_size if win_size is not None else (2 * int(3.5 * sigma + 0.5) + 1 if gaussian_weights
                                                   else 7)
    spatial = p.shape if axis is None else tuple(n for i, n in enumerate(p.shape) if i != axis % p.ndim)
    if min(spatial) < need:
        raise FogsimInputError(f"pred/gt: images of {spatial[1]}x{spatial[0]} pixels are smaller "
                               f"than the {need}x{need} SSIM window")
    try:
        val = structural_similarity(g, p, data_range=dr, channel_axis=axis,
                                    gaussian_weights=bool(gaussian_weights),
                                    use_sample_covariance=bool(use_sample_covariance),
                                    K1=K1, K2=K2, **kw)
    except ValueError as exc:  # e.g. an even win_size
        raise FogsimInputError(f"ssim: {' '.join(str(exc).split())}") from None
    return float(val)


def ciede2000(pred, gt, *, data_range: float | None = None,
              space: Literal["srgb", "lab"] = "srgb",
              reduction: Literal["mean", "none"] = "mean", kL: float = 1.0, kC: float = 1.0,
              kH: float = 1.0):
    r"""Mean CIEDE2000 colour difference Delta E00 between two colour images.

    The images are converted to CIELAB with :func:`skimage.color.rgb2lab` and compared pixel by
    pixel with :func:`skimage.color.deltaE_ciede2000` (Luo, Cui & Rigg, "The development of the
    CIE 2000 colour-difference formula: CIEDE2000", Color Res. Appl. 26(5), 2001; implemented as
    in Sharma, Wu & Dalal, Color Res. Appl. 30(1), 2005), with the parametric factors
    ``kL = kC = kH = 1`` (reference conditions); the result is the mean over pixels.

    Assumption: the stored values are **sRGB** (IEC 61966-2-1: the sRGB transfer curve, Rec. 709
    primaries, white point **D65**), which is what 8-bit PNG/JPEG images from cameras and from
    fogsim are; CIELAB is taken relative to the D65 white with the CIE 1931 2-degree observer
    (scikit-image's ``illuminant="D65", observer="2"``). Linear-light images must be encoded to
    sRGB first (``fogsim.physics.color``). With ``space="lab"`` the inputs are already
    L*a*b* values (..., 3) and are compared as they are.

    Parameters
    ----------
    pred, gt : ndarray
        (H, W, 3) RGB images (or (..., 3) arrays of colours), the same shape. With
        ``space="srgb"``: uint8, uint16 or float in ``[0, data_range]``; they are divided by the
        data range to [0, 1] before the conversion.
    data_range : float, optional
        255 for uint8 and 65535 for uint16 by default; required for floats (1.0 for [0, 1]).
    space : {"srgb", "lab"}
        Colour space of the inputs.
    reduction : {"mean", "none"}
        ``"mean"`` (default): the mean Delta E00, a float; ``"none"``: the per-pixel map.
    kL, kC, kH : float
        Parametric weighting factors, finite numbers > 0 (1 under the reference conditions).

    Examples
    --------
    >>> black = np.zeros((2, 2, 3), np.uint8); white = np.full((2, 2, 3), 255, np.uint8)
    >>> round(ciede2000(black, white), 2)            # L* 0 vs 100, neutral: Delta E00 = 100
    100.0
    """
    from skimage.color import deltaE_ciede2000, rgb2lab

    if space not in ("srgb", "lab"):
        raise FogsimInputError(f"space={space!r}: expected 'srgb' or 'lab'")
    if reduction not in ("mean", "none"):
        raise FogsimInputError(f"reduction={reduction!r}: expected 'mean' or 'none'")
    kL, kC, kH = (real_scalar(v, n, lo=0.0, lo_open=True, expected="a finite weighting factor > 0 "
                              "(1 under the reference conditions)")
                  for n, v in (("kL", kL), ("kC", kC), ("kH", kH)))
    p, g = np.asarray(pred), np.asarray(gt)
    for name, a in (("pred", p), ("gt", g)):
        if a.dtype.kind not in "uif" or a.dtype == np.bool_:
            raise FogsimInputError(f"{name}: expected a numeric array, got dtype {a.dtype}")
        if a.ndim < 1 or a.shape[-1] != 3:
            raise FogsimInputError(f"{name}: CIEDE2000 needs colour images (..., 3) "
                                   f"({'RGB' if space == 'srgb' else 'L*a*b*'}), got shape {a.shape}")
        if a.size == 0:
            raise FogsimInputError(f"{name}: the image is empty (shape {a.shape})")
        if a.dtype.kind == "f" and not np.isfinite(a).all():
            raise FogsimInputError(f"{name}: holds NaN or infinite values")
    if p.shape != g.shape:
        raise FogsimInputError(f"pred shape {p.shape} does not match gt shape {g.shape}")
    if space == "srgb":
        if p.dtype != g.dtype and not (p.dtype.kind == g.dtype.kind == "f"):
            raise FogsimInputError(f"pred is {p.dtype} but gt is {g.dtype}: give both images at "
                                   "the same bit depth")
        dr = _data_range(p, g, data_range)
        lab_p = rgb2lab(np.clip(p.astype(np.float64) / dr, 0.0, 1.0), illuminant="D65", observer="2")
        lab_g = rgb2lab(np.clip(g.astype(np.float64) / dr, 0.0, 1.0), illuminant="D65", observer="2")
    else:
        if data_range is not None:
            raise FogsimInputError("data_range: not used with space='lab' (L*a*b* values)")
        lab_p, lab_g = p.astype(np.float64), g.astype(np.float64)
    de = deltaE_ciede2000(lab_g, lab_p, kL=kL, kC=kC, kH=kH, channel_axis=-1)
    return float(np.mean(de)) if reduction == "mean" else de
