r"""Unprocessing: invert the ISP of :mod:`fogsim.camera.isp`, sRGB photo -> camera-linear RGB -> raw.

Brooks et al. (CVPR 2019) turn an ordinary sRGB photograph into plausible raw sensor data by
running a camera pipeline backwards with randomly drawn camera parameters. fogsim uses it to get
(estimated) linear light out of photos, compose fog there, and capture the result again through
optics -> sensor -> :func:`fogsim.camera.isp.process` (``docs/camera_isp.md#unprocessing``):

* :func:`sample_isp_params` -- random colour matrix, white-balance and brightness gains, tone
  curve, with the paper's ranges, from an explicit ``numpy.random.Generator``;
* :func:`unprocess_to_linear` -- inverse tone curve (inverse smoothstep and gamma expansion, or the
  sRGB EOTF) and inverse colour correction: white-balanced camera-linear RGB (H, W, 3), where fog
  is composed (the CCM rows sum to 1, so a grey airlight stays grey here);
* :func:`linear_to_raw` -- highlight-preserving inverse white balance, clipping at the white level
  and Bayer mosaicking: the raw mosaic (H, W) (also the entry of a path-traced linear image);
* :func:`unprocess` -- both: sRGB -> raw mosaic.

:func:`fogsim.camera.isp.process` with the same :class:`~fogsim.camera.isp.ISPParams` and no
denoise/sharpen/JPEG returns the input, up to demosaicing error and in highlights (linear grey
above 0.9), where the safe inversion brightens on purpose (:func:`safe_invert_gains`).

Examples
--------
>>> import numpy as np
>>> from fogsim.camera.isp import process
>>> p = sample_isp_params(np.random.default_rng(0))
>>> srgb = np.full((8, 8, 3), 0.5, np.float32)
>>> raw = unprocess(srgb, p)
>>> raw.shape, raw.dtype
((8, 8), dtype('float32'))
>>> bool(np.abs(process(raw, p) - srgb).max() < 1e-3)
True

References
----------
.. [1] T. Brooks, B. Mildenhall, T. Xue, J. Chen, D. Sharlet, J. T. Barron, "Unprocessing Images
       for Learned Raw Denoising", CVPR 2019; reference implementation
       google-research/unprocessing (Apache-2.0), whose published constants are used here.
.. [2] T. Plötz, S. Roth, "Benchmarking Denoising Algorithms with Real Photographs" (the
       Darmstadt Noise Dataset, whose four cameras' XYZ -> camera matrices Brooks et al. use),
       CVPR 2017.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Final

import numpy as np
from numpy.typing import ArrayLike

from fogsim.camera.isp import (
    ISPParams,
    _check_params,
    _check_pattern,
    _check_pixels,
    _check_rgb,
    _gains3,
    apply_ccm,
    inverse_tone_map,
    mosaic,
)
from fogsim.errors import FogsimInputError
from fogsim.physics.checks import real_scalar

#: XYZ -> camera matrices (DNG ``ColorMatrix``) of the four cameras of the Darmstadt Noise Dataset,
#: as published with Brooks et al. 2019 (google-research/unprocessing, ``random_ccm``).
XYZ_TO_CAM_BROOKS2019: Final[tuple[tuple[tuple[float, float, float], ...], ...]] = (
    ((1.0234, -0.2969, -0.2266), (-0.5625, 1.6328, -0.0469), (-0.0703, 0.2188, 0.6406)),
    ((0.4913, -0.0541, -0.0202), (-0.613, 1.3513, 0.2906), (-0.1564, 0.2151, 0.7183)),
    ((0.838, -0.263, -0.0639), (-0.2887, 1.0725, 0.2496), (-0.0627, 0.1427, 0.5438)),
    ((0.6596, -0.2079, -0.0562), (-0.4782, 1.3016, 0.1933), (-0.097, 0.1581, 0.5181)),
)
#: Linear sRGB (Rec. 709 primaries, D65) -> CIE XYZ, as used by Brooks et al. (IEC 61966-2-1).
SRGB_TO_XYZ_D65: Final[tuple[tuple[float, float, float], ...]] = (
    (0.4124564, 0.3575761, 0.1804375),
    (0.2126729, 0.7151522, 0.0721750),
    (0.0193339, 0.1191920, 0.9503041),
)
#: Brooks et al.'s white-balance gain ranges (uniform) of the red and blue channels.
RED_GAIN_RANGE: Final[tuple[float, float]] = (1.9, 2.4)
BLUE_GAIN_RANGE: Final[tuple[float, float]] = (1.5, 1.9)
#: The brightness gain is ``1 / N(0.8, 0.1)`` (Brooks et al.); fogsim truncates the normal draw
#: to mean +- 3 sd so that a gain is never <= 0 or huge (a guard, not in the paper).
INV_BRIGHTNESS_MEAN_STD: Final[tuple[float, float]] = (0.8, 0.1)
INV_BRIGHTNESS_TRUNCATE_SD: Final[float] = 3.0
#: Linear grey level above which :func:`safe_invert_gains` blends the gains towards 1.
HIGHLIGHT_INFLECTION: Final[float] = 0.9
_ISP_FIELDS: Final[frozenset[str]] = frozenset(f.name for f in dataclasses.fields(ISPParams))
#: Space of the image given to :func:`linear_to_raw`.
LINEAR_SPACES: Final[tuple[str, ...]] = ("camera", "linear_srgb")


def _range(name: str, r: Any, *, allow_zero: bool = False) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in r)
    except (TypeError, ValueError):
        raise FogsimInputError(f"{name}={r!r}: expected a (low, high) pair of numbers") from None
    ok_low = a >= 0 if allow_zero else a > 0
    if not (np.isfinite(a) and np.isfinite(b) and ok_low and a <= b):
        raise FogsimInputError(f"{name}={r!r}: expected finite {'0 <=' if allow_zero else '0 <'} "
                               "low <= high")
    return a, b


def random_ccm(rng: np.random.Generator,
               xyz_to_cam: ArrayLike = XYZ_TO_CAM_BROOKS2019) -> np.ndarray:
    r"""A random camera -> linear-sRGB colour correction matrix (3, 3) float64 (Brooks et al.).

    .. math::

        w_k \sim U(10^{-8}, 10^{8}),\quad
        X = \frac{\sum_k w_k X_k}{\sum_k w_k},\quad
        C = \mathrm{rownorm}(X\, M_{sRGB \to XYZ}),\quad
        M_{cam \to sRGB} = C^{-1}

    a random convex combination of the XYZ -> camera matrices ``X_k``, turned into sRGB -> camera
    ``C`` with rows normalised to sum to 1 (white -> white), inverted. The rows of the inverse
    sum to 1 too (renormalised against rounding).

    Parameters
    ----------
    rng : numpy.random.Generator
        Draws ``len(xyz_to_cam)`` uniforms.
    xyz_to_cam : (K, 3, 3) floats
        XYZ -> camera matrices (DNG ``ColorMatrix``); default the four of Brooks et al.

    Returns
    -------
    ccm_cam_to_srgb : ndarray (3, 3) float64

    References
    ----------
    .. [1] T. Brooks et al., CVPR 2019, Sec. 3.2; google-research/unprocessing ``random_ccm``.
    """
    if not isinstance(rng, np.random.Generator):
        raise FogsimInputError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
    try:
        xs = np.asarray(xyz_to_cam, dtype=np.float64)
    except (TypeError, ValueError):
        raise FogsimInputError("xyz_to_cam: expected a (K, 3, 3) array of matrices") from None
    if xs.ndim != 3 or xs.shape[1:] != (3, 3) or xs.shape[0] < 1 or not np.isfinite(xs).all():
        raise FogsimInputError(f"xyz_to_cam: expected a (K, 3, 3) array of finite matrices, got shape {xs.shape}")
    w = rng.uniform(1e-8, 1e8, size=xs.shape[0])
    xyz2cam = np.tensordot(w, xs, axes=1) / w.sum()
    rgb2cam = xyz2cam @ np.asarray(SRGB_TO_XYZ_D65)
    rows = rgb2cam.sum(axis=1, keepdims=True)
    bad = "xyz_to_cam: the drawn mix of the camera matrices"
    if not (np.all(np.isfinite(rows)) and np.all(np.abs(rows) > 1e-12 * max(np.abs(rgb2cam).max(), 1e-300))):
        raise FogsimInputError(f"{bad} maps white to a row sum of 0 (all-zero or degenerate "
                               "matrices?); expected XYZ -> camera matrices (DNG ColorMatrix)")
    rgb2cam = rgb2cam / rows
    if np.linalg.cond(rgb2cam) > 1e12:
        raise FogsimInputError(f"{bad} is singular (not invertible); expected invertible XYZ -> "
                               "camera matrices (DNG ColorMatrix)")
    cam2rgb = np.linalg.inv(rgb2cam)
    out = cam2rgb / cam2rgb.sum(axis=1, keepdims=True)
    if not np.all(np.isfinite(out)):
        raise FogsimInputError(f"{bad} gives a colour matrix whose rows sum to 0; expected XYZ -> "
                               "camera matrices (DNG ColorMatrix)")
    return out


def sample_isp_params(rng: np.random.Generator, *,
                      red_gain_range: tuple[float, float] = RED_GAIN_RANGE,
                      blue_gain_range: tuple[float, float] = BLUE_GAIN_RANGE,
                      inv_brightness_mean_std: tuple[float, float] = INV_BRIGHTNESS_MEAN_STD,
                      xyz_to_cam: ArrayLike = XYZ_TO_CAM_BROOKS2019,
                      tone_curve: str = "brooks",
                      bayer_patterns: tuple[str, ...] = ("RGGB",),
                      demosaic_method: str = "bilinear",
                      jpeg_quality_range: tuple[int, int] | None = None,
                      sharpen_amount_range: tuple[float, float] | None = None,
                      **fixed: Any) -> ISPParams:
    r"""Draw random ISP parameters as Brooks et al. 2019 do (sampling only; apply with
    :func:`unprocess` and :func:`fogsim.camera.isp.process`).

    Draws, in this order (so a seed fixes everything):

    1. the colour matrix, :func:`random_ccm` (``len(xyz_to_cam)`` uniforms);
    2. the brightness gain :math:`g = 1/u`, :math:`u \sim N(0.8, 0.1)` truncated to mean +- 3 sd;
    3. the red gain :math:`r \sim U(1.9, 2.4)`; 4. the blue gain :math:`b \sim U(1.5, 1.9)`;
    5. a Bayer pattern of ``bayer_patterns`` (only if there are several);
    6. a JPEG quality (integer, uniform) if ``jpeg_quality_range``;
    7. an unsharp-mask amount (uniform) if ``sharpen_amount_range``.

    The white-balance gains are ``wb_gains_rgb = (g r, g, g b)``: the brightness gain is folded
    in so that :func:`~fogsim.camera.isp.process` undoes :func:`unprocess` (Brooks et al.'s own
    ``process`` applies only ``r`` and ``b``, leaving the result ``1/g`` darker). Recover the
    paper's parameters as ``g = wb[1]``, ``r = wb[0] / wb[1]``, ``b = wb[2] / wb[1]``.

    Parameters
    ----------
    rng : numpy.random.Generator
    red_gain_range, blue_gain_range : (low, high)
        Uniform ranges of the red and blue white-balance gains (the paper's by default).
    inv_brightness_mean_std : (mean, sd)
        Normal distribution of the inverse brightness gain (the paper's by default).
    xyz_to_cam : (K, 3, 3)
        Camera matrices whose random convex combination gives the colour matrix.
    tone_curve : {"brooks", "srgb", "none"}
        The paper's gamma + smoothstep by default.
    bayer_patterns : tuple of str
        Patterns drawn from uniformly (the paper uses RGGB).
    demosaic_method : str
        Passed on to :class:`~fogsim.camera.isp.ISPParams`.
    jpeg_quality_range : (low, high) ints in [1, 100], optional
    sharpen_amount_range : (low, high) floats >= 0, optional
    **fixed
        Further :class:`~fogsim.camera.isp.ISPParams` fields, not drawn (``denoise_method``,
        ``clip_highlights``, ...).

    Returns
    -------
    ISPParams

    References
    ----------
    .. [1] T. Brooks et al., CVPR 2019, Sec. 3.2; google-research/unprocessing ``random_ccm``,
           ``random_gains``.
    """
    if not isinstance(rng, np.random.Generator):
        raise FogsimInputError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
    r_lo, r_hi = _range("red_gain_range", red_gain_range)
    b_lo, b_hi = _range("blue_gain_range", blue_gain_range)
    try:
        mu, sd = (float(v) for v in inv_brightness_mean_std)
    except (TypeError, ValueError):
        raise FogsimInputError(f"inv_brightness_mean_std={inv_brightness_mean_std!r}: expected "
                               "(mean, sd)") from None
    k = INV_BRIGHTNESS_TRUNCATE_SD
    if not (np.isfinite(mu) and np.isfinite(sd) and sd >= 0 and mu - k * sd > 0):
        raise FogsimInputError(f"inv_brightness_mean_std={inv_brightness_mean_std!r}: expected a finite "
                               f"mean and sd >= 0 with mean - {k:g} sd > 0")
    pats = tuple(bayer_patterns) if not isinstance(bayer_patterns, str) else (bayer_patterns,)
    if not pats:
        raise FogsimInputError("bayer_patterns=(): expected at least one Bayer pattern")
    pats = tuple(_check_pattern(q) for q in pats)
    for name in fixed:
        if name in ("bayer_pattern", "wb_gains_rgb", "ccm_cam_to_srgb", "tone_curve", "demosaic_method"):
            raise FogsimInputError(f"{name}: drawn or set by its own argument of sample_isp_params, "
                                   "not a fixed field")
        if name not in _ISP_FIELDS:
            raise FogsimInputError(f"{name}: not a field of ISPParams; expected one of "
                                   f"{', '.join(sorted(_ISP_FIELDS))}")
    ccm = random_ccm(rng, xyz_to_cam)
    inv_g = float(np.clip(rng.normal(mu, sd), mu - k * sd, mu + k * sd))
    g = 1.0 / inv_g
    red = float(rng.uniform(r_lo, r_hi))
    blue = float(rng.uniform(b_lo, b_hi))
    pattern = pats[int(rng.integers(len(pats)))] if len(pats) > 1 else pats[0]
    extra: dict[str, Any] = {}
    if jpeg_quality_range is not None:
        q_lo, q_hi = _range("jpeg_quality_range", jpeg_quality_range)
        if not (float(q_lo).is_integer() and float(q_hi).is_integer() and 1 <= q_lo and q_hi <= 100):
            raise FogsimInputError(f"jpeg_quality_range={jpeg_quality_range!r}: expected integers in [1, 100]")
        extra["jpeg_quality"] = int(rng.integers(int(q_lo), int(q_hi) + 1))
    if sharpen_amount_range is not None:
        s_lo, s_hi = _range("sharpen_amount_range", sharpen_amount_range, allow_zero=True)
        extra["sharpen_amount"] = float(rng.uniform(s_lo, s_hi))
    return ISPParams(bayer_pattern=pattern, wb_gains_rgb=(g * red, g, g * blue),
                     ccm_cam_to_srgb=ccm, tone_curve=tone_curve, demosaic_method=demosaic_method,
                     **extra, **fixed)


def safe_invert_gains(rgb: ArrayLike, wb_gains_rgb: ArrayLike,
                      inflection: float = HIGHLIGHT_INFLECTION) -> np.ndarray:
    r"""Inverse white balance that keeps highlights white (Brooks et al. 2019), float32 (..., 3).

    .. math::

        \mu = \mathrm{mean}_c(I_c),\quad
        \alpha = \Big(\frac{\max(\mu - \theta, 0)}{1 - \theta}\Big)^2,\quad
        s_c = \max\big(\alpha + (1 - \alpha)/g_c,\; 1/g_c\big),\quad
        O_c = s_c I_c

    with the white-balance gains ``g`` and the inflection ``theta = 0.9``. Below the inflection
    (``alpha = 0``) this is the exact inverse ``I / g``; towards white the gains fade to 1, so a
    saturated (clipped) white maps to raw white and comes back white instead of being dimmed to
    a colour cast. Not clipped (:func:`linear_to_raw` clips at the white level).

    References
    ----------
    .. [1] T. Brooks et al., CVPR 2019, Sec. 3.2; google-research/unprocessing ``safe_invert_gains``.
    """
    a = _check_pixels(rgb, "rgb")
    inv = (1.0 / _gains3(wb_gains_rgb)).astype(np.float32)
    th = real_scalar(inflection, "inflection", lo=0.0, hi=1.0, hi_open=True,
                     expected="a grey level in [0, 1)")
    x = np.asarray(a, dtype=np.float32)
    gray = x.mean(axis=-1, keepdims=True, dtype=np.float32)
    alpha = np.square(np.maximum(gray - np.float32(th), np.float32(0.0)) / np.float32(1.0 - th))
    safe = np.maximum(alpha + (np.float32(1.0) - alpha) * inv, inv)
    return (x * safe).astype(np.float32)


def unprocess_to_linear(srgb: np.ndarray, params: ISPParams) -> np.ndarray:
    r"""Display sRGB (H, W, 3) in [0, 1] -> white-balanced camera-linear RGB (H, W, 3) float32.

    .. math:: L = M_{cam \to sRGB}^{-1}\; \mathrm{tone}^{-1}(I)

    :func:`~fogsim.camera.isp.inverse_tone_map` with ``params.tone_curve`` (for ``"brooks"``:
    inverse smoothstep, then gamma expansion :math:`x^{2.2}`), then the inverse colour correction
    (:func:`~fogsim.camera.isp.apply_ccm` with :func:`~fogsim.camera.isp.invert_ccm`). This is
    the estimated scene light in the camera's colour space, where fog is composed; values are not
    clipped (saturated colours can fall slightly outside [0, 1] in camera space).
    ``docs/camera_isp.md#unprocessing``.

    Parameters
    ----------
    srgb : ndarray (H, W, 3) float in [0, 1]
        Display-referred photo (divide 8-bit codes by 255).
    params : ISPParams

    Returns
    -------
    linear : ndarray (H, W, 3) float32

    References
    ----------
    .. [1] T. Brooks et al., CVPR 2019, Sec. 3.2 (``inverse_smoothstep``, ``gamma_expansion``,
           ``apply_ccm``).
    """
    p = _check_params(params)
    img = _check_rgb(srgb, "srgb")
    lo, hi = float(img.min()), float(img.max())
    if lo < 0.0 or hi > 1.0:
        raise FogsimInputError(f"srgb: values outside [0, 1] (min {lo:g}, max {hi:g}); expected a "
                               "display image in [0, 1]")
    lin = inverse_tone_map(img, p.tone_curve)
    return apply_ccm(lin, p.ccm_srgb_to_cam).astype(np.float32, copy=False)


def linear_to_raw(linear_rgb: np.ndarray, params: ISPParams, *, space: str = "camera",
                  safe_highlights: bool = True) -> np.ndarray:
    r"""Linear RGB (H, W, 3) -> raw Bayer mosaic (H, W) float32 in [0, 1] (0 black, 1 white level).

    .. math:: m(y, x) = \mathrm{clip}_{[0,1]}\big(s_c(L) \cdot L_c\big)(y, x),\quad c = c(y, x)

    :func:`safe_invert_gains` (or the plain ``L / g`` with ``safe_highlights=False``), clipping at
    the white level, and :func:`fogsim.camera.isp.mosaic` with ``params.bayer_pattern``.
    ``docs/camera_isp.md#unprocessing``.

    Parameters
    ----------
    linear_rgb : ndarray (H, W, 3) float
        White-balanced camera-linear RGB (:func:`unprocess_to_linear`, after fog), or, with
        ``space="linear_srgb"``, linear sRGB (e.g. a path-traced image already exposed to
        [0, 1]), which is first taken to camera RGB with the inverse colour correction.
    params : ISPParams
    space : {"camera", "linear_srgb"}
    safe_highlights : bool
        Brooks et al.'s highlight-preserving inversion (default) or the exact inverse gains.

    Returns
    -------
    raw_mosaic : ndarray (H, W) float32

    References
    ----------
    .. [1] T. Brooks et al., CVPR 2019, Sec. 3.2 (``safe_invert_gains``, ``mosaic``).
    """
    p = _check_params(params)
    img = _check_rgb(linear_rgb, "linear_rgb")
    if space not in LINEAR_SPACES:
        raise FogsimInputError(f"space={space!r}: expected 'camera' or 'linear_srgb'")
    if not isinstance(safe_highlights, (bool, np.bool_)):
        raise FogsimInputError(f"safe_highlights={safe_highlights!r}: expected True or False")
    if space == "linear_srgb":
        img = apply_ccm(img, p.ccm_srgb_to_cam)
    if safe_highlights:
        raw_rgb = safe_invert_gains(img, p.wb_gains)
    else:
        raw_rgb = np.asarray(img, dtype=np.float32) * (1.0 / p.wb_gains).astype(np.float32)
    np.clip(raw_rgb, 0.0, 1.0, out=raw_rgb)
    return mosaic(raw_rgb, p.bayer_pattern)


def unprocess(srgb: np.ndarray, params: ISPParams, *, safe_highlights: bool = True) -> np.ndarray:
    """Display sRGB (H, W, 3) in [0, 1] -> raw Bayer mosaic (H, W) float32: Brooks et al.'s
    unprocessing, :func:`linear_to_raw` of :func:`unprocess_to_linear`.

    Inverse tone curve -> inverse colour correction -> highlight-safe inverse white balance ->
    clip to [0, 1] -> mosaic. No noise is added (that is the sensor's part).

    References
    ----------
    .. [1] T. Brooks et al., "Unprocessing Images for Learned Raw Denoising", CVPR 2019, Sec. 3.
    """
    return linear_to_raw(unprocess_to_linear(srgb, params), params, safe_highlights=safe_highlights)


__all__ = [
    "BLUE_GAIN_RANGE", "HIGHLIGHT_INFLECTION", "INV_BRIGHTNESS_MEAN_STD",
    "INV_BRIGHTNESS_TRUNCATE_SD", "LINEAR_SPACES", "RED_GAIN_RANGE", "SRGB_TO_XYZ_D65",
    "XYZ_TO_CAM_BROOKS2019", "linear_to_raw", "random_ccm", "safe_invert_gains",
    "sample_isp_params", "unprocess", "unprocess_to_linear",
]
