r"""A camera image signal processor (ISP): raw Bayer mosaic -> display sRGB, one function per step.

:func:`process` runs, in this order (``docs/camera_isp.md#the-pipeline``):

1. :func:`white_balance_mosaic` -- per-channel gains on the mosaic, then highlight clipping;
2. :func:`demosaic` -- OpenCV's bilinear, VNG or edge-aware Bayer interpolation;
3. :func:`apply_ccm` -- the camera -> linear-sRGB colour correction matrix, then clipping;
4. :func:`tone_map` -- the sRGB OETF, Brooks et al.'s gamma + smoothstep, or none;
5. :func:`denoise` -- optional OpenCV bilateral or non-local-means filter;
6. :func:`unsharp_mask` -- optional sharpening;
7. :func:`jpeg_roundtrip` -- optional JPEG encode/decode.

Conventions (shared by :mod:`fogsim.camera.unprocess` and the sensor model): images are float32;
RGB images are (H, W, 3); a raw mosaic is (H, W), linear, with 0 the black level and 1 the white
level (saturation). The Bayer pattern names the colours of the top-left 2x2 cell in reading order
(``"RGGB"``: R at (0, 0), G at (0, 1) and (1, 0), B at (1, 1)). Every step is a pure function;
the parameters are one frozen :class:`ISPParams` (draw random ones with
:func:`fogsim.camera.unprocess.sample_isp_params`).

Examples
--------
>>> import numpy as np
>>> from fogsim.camera.isp import ISPParams, mosaic, process
>>> grey = np.full((8, 8, 3), 0.18, np.float32)
>>> out = process(mosaic(grey, "RGGB"), ISPParams(tone_curve="srgb"))
>>> out.shape, out.dtype, round(float(out[4, 4, 1]), 4)
((8, 8, 3), dtype('float32'), 0.4614)

References
----------
.. [1] T. Brooks, B. Mildenhall, T. Xue, J. Chen, D. Sharlet, J. T. Barron, "Unprocessing Images
       for Learned Raw Denoising", CVPR 2019.
.. [2] R. Ramanath, W. E. Snyder, G. L. Bilbro, W. A. Sander, "Demosaicking methods for Bayer
       color arrays", J. Electronic Imaging 11(3), 2002.
.. [3] OpenCV, "Color conversions: Bayer -> RGB" (``cv::cvtColor``, ``COLOR_Bayer*2RGB``,
       ``_VNG``, ``_EA``), https://docs.opencv.org/4.x/de/d25/imgproc_color_conversions.html
.. [4] IEC 61966-2-1:1999, sRGB (``fogsim.physics.color``, docs/physics.md#srgb-and-linear-light).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from numpy.typing import ArrayLike

from fogsim.errors import FogsimInputError
from fogsim.physics.checks import native, real_scalar
from fogsim.physics.color import linear_to_srgb, srgb_to_linear

#: Bayer patterns: colours of the top-left 2x2 cell in reading order.
BAYER_PATTERNS: Final[tuple[str, ...]] = ("RGGB", "BGGR", "GRBG", "GBRG")
#: Tone curves of :func:`tone_map`.
TONE_CURVES: Final[tuple[str, ...]] = ("srgb", "brooks", "none")
#: Demosaicing methods of :func:`demosaic`.
DEMOSAIC_METHODS: Final[tuple[str, ...]] = ("bilinear", "vng", "edge_aware")
#: Denoisers of :func:`denoise` (``None``: off).
DENOISE_METHODS: Final[tuple[str | None, ...]] = (None, "bilateral", "nlmeans")
#: Gamma of Brooks et al.'s tone curve (a plain power law).
BROOKS_GAMMA: Final[float] = 2.2
#: Floor of the gamma power law (Brooks et al. clamp at 1e-8 against the singular derivative at 0).
GAMMA_FLOOR: Final[float] = 1e-8
#: Tolerance on the row sums of a colour correction matrix (rows must sum to 1: white stays white).
CCM_ROW_SUM_TOL: Final[float] = 1e-4

# OpenCV names a Bayer pattern by the colours at (1, 1) and (1, 2) -- the second and third pixel of
# the second row -- so its "BG" is RGGB in the reading-order naming used here (OpenCV >= 4.x also
# has the aliases COLOR_BayerRGGB2RGB == COLOR_BayerBG2RGB, ...). The legacy names exist in every
# OpenCV version; tests/camera/test_isp_unprocess.py checks each pattern colour by colour.
_OPENCV_BAYER: Final[dict[str, str]] = {"RGGB": "BG", "BGGR": "RG", "GRBG": "GB", "GBRG": "GR"}
_OPENCV_SUFFIX: Final[dict[str, str]] = {"bilinear": "", "vng": "_VNG", "edge_aware": "_EA"}
#: Reflected border added around the mosaic before demosaicing (even: keeps the CFA phase).
_DEMOSAIC_PAD: Final[int] = 4
_IDENTITY3: Final[tuple[tuple[float, ...], ...]] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


# ------------------------------------------------------------------------------------------------
# input checks
# ------------------------------------------------------------------------------------------------

def _check_pattern(pattern: Any) -> str:
    if not isinstance(pattern, str) or pattern.upper() not in BAYER_PATTERNS:
        raise FogsimInputError(f"bayer_pattern={pattern!r}: expected one of {', '.join(BAYER_PATTERNS)}")
    return pattern.upper()


def check_float32_range(largest: float, name: str, fix: str = "rescale the radiance (e.g. "
                        "--luminance-scale)") -> None:
    """Refuse finite values that float32 (the camera's working type) cannot hold: ``largest`` is
    the largest magnitude of ``name``; ``fix`` says what to do."""
    top = float(np.finfo(np.float32).max)
    if largest > top:
        raise FogsimInputError(f"{name}: values up to {largest:.3g} exceed float32 (at most "
                               f"{top:.3g}); {fix}")


def _check_float(a: Any, name: str) -> np.ndarray:
    arr = native(np.asarray(a))
    if not np.issubdtype(arr.dtype, np.floating):
        raise FogsimInputError(f"{name}: expected a float array (linear values; divide 8-bit codes "
                               f"by 255), got dtype {arr.dtype}")
    # min and max propagate NaN and show +-inf: two reductions, no boolean temporary
    if arr.size:
        lo, hi = float(arr.min()), float(arr.max())
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise FogsimInputError(f"{name}: contains {int((~np.isfinite(arr)).sum())} NaN or "
                                   "infinite values; expected finite floats")
        if arr.dtype.itemsize > 4:  # computed in float32: a finite float64 beyond it is inf there
            check_float32_range(max(-lo, hi), name, "rescale the values")
    return arr


def _check_mosaic(raw: Any, name: str = "raw_mosaic") -> np.ndarray:
    arr = np.asarray(raw)
    if arr.ndim != 2 or arr.shape[0] < 4 or arr.shape[1] < 4:
        raise FogsimInputError(f"{name}: expected an (H, W) Bayer mosaic of at least 4x4 pixels, "
                               f"got shape {arr.shape}")
    return _check_float(arr, name)


def _check_rgb(img: Any, name: str = "image", min_size: int = 1) -> np.ndarray:
    arr = np.asarray(img)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.shape[0] < min_size or arr.shape[1] < min_size:
        raise FogsimInputError(f"{name}: expected an (H, W, 3) RGB image"
                               + (f" of at least {min_size}x{min_size} pixels" if min_size > 1 else "")
                               + f", got shape {arr.shape}")
    return _check_float(arr, name)


def _check_pixels(a: Any, name: str) -> np.ndarray:
    arr = np.asarray(a)
    if arr.ndim == 0 or arr.shape[-1] != 3:
        raise FogsimInputError(f"{name}: expected RGB values with a last axis of 3, got shape {arr.shape}")
    return _check_float(arr, name)


def _gains3(gains: ArrayLike, name: str = "wb_gains_rgb") -> np.ndarray:
    try:
        g = np.asarray(gains, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise FogsimInputError(f"{name}={gains!r}: expected 3 finite gains > 0 (R, G, B)") from None
    if g.shape != (3,) or not np.isfinite(g).all() or (g <= 0).any():
        raise FogsimInputError(f"{name}={gains!r}: expected 3 finite gains > 0 (R, G, B)")
    return g


def _ccm3(ccm: ArrayLike, name: str = "ccm_cam_to_srgb") -> np.ndarray:
    try:
        m = np.asarray(ccm, dtype=np.float64)
    except (TypeError, ValueError):
        raise FogsimInputError(f"{name}: expected a 3x3 matrix of finite floats") from None
    if m.shape != (3, 3) or not np.isfinite(m).all():
        raise FogsimInputError(f"{name}: expected a 3x3 matrix of finite floats, got shape {m.shape}")
    return m


def _positive(name: str, v: Any, *, allow_zero: bool = False) -> float:
    return real_scalar(v, name, lo=0.0, lo_open=not allow_zero)


# ------------------------------------------------------------------------------------------------
# parameters
# ------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ISPParams:
    """Parameters of :func:`process` (and of its inverse, :func:`fogsim.camera.unprocess.unprocess`).

    Parameters
    ----------
    bayer_pattern : {"RGGB", "BGGR", "GRBG", "GBRG"}
        Colour filter array: colours of the top-left 2x2 cell in reading order.
    wb_gains_rgb : (3,) floats > 0
        White-balance gains (R, G, B) multiplying the mosaic's sites of each colour. Any overall
        digital gain (brightening) is folded in: :func:`~fogsim.camera.unprocess.sample_isp_params`
        gives ``(g r, g, g b)`` with Brooks et al.'s brightness gain ``g`` and red/blue gains
        ``r``, ``b``.
    ccm_cam_to_srgb : (3, 3) floats
        Colour correction matrix from white-balanced camera RGB to linear sRGB (Rec. 709
        primaries, D65), applied as ``out = M @ rgb``. Each row must sum to 1 (within
        :data:`CCM_ROW_SUM_TOL`), so that white stays white; the matrix must be invertible.
    tone_curve : {"srgb", "brooks", "none"}
        ``"srgb"``: the sRGB OETF (IEC 61966-2-1); ``"brooks"``: gamma 1/2.2 then the smoothstep
        of Brooks et al. 2019; ``"none"``: linear output.
    demosaic_method : {"bilinear", "vng", "edge_aware"}
        OpenCV's Bayer interpolation (:func:`demosaic`).
    denoise_method : {None, "bilateral", "nlmeans"}
        Optional denoiser on the tone-mapped image (:func:`denoise`).
    denoise_strength : float > 0
        In display-referred units (fraction of full scale): the bilateral filter's range sigma;
        the NL-means filter strength ``h = 255 * denoise_strength`` (8-bit code values).
    denoise_radius_px : int >= 1
        Bilateral filter radius in pixels (diameter ``2 r + 1``, space sigma ``r``). NL-means uses
        OpenCV's recommended 7x7 patches and 21x21 search window.
    sharpen_amount : float >= 0
        Unsharp-mask amount (0: off, the identity).
    sharpen_radius_px : float > 0
        Standard deviation of the unsharp mask's Gaussian in pixels.
    jpeg_quality : int in [1, 100] or None
        JPEG quality of the final encode/decode (None: no JPEG).
    clip_highlights : bool
        Clip the white-balanced mosaic at :attr:`highlight_level` ``min(1, min g)`` before
        demosaicing (as cameras and raw converters do), which keeps saturated highlights neutral:
        a saturated raw site (1) reaches that level in every channel (white when every gain is
        >= 1). False keeps values above the white level (demosaicked in float). The image is always
        clipped to [0, 1] after the colour correction, before the tone curve.

    Raises
    ------
    FogsimInputError
        A parameter of the wrong type or out of range; the message names it.
    """

    bayer_pattern: str = "RGGB"
    wb_gains_rgb: tuple[float, float, float] = (1.0, 1.0, 1.0)
    ccm_cam_to_srgb: tuple[tuple[float, float, float], ...] = _IDENTITY3
    tone_curve: str = "srgb"
    demosaic_method: str = "bilinear"
    denoise_method: str | None = None
    denoise_strength: float = 0.02
    denoise_radius_px: int = 2
    sharpen_amount: float = 0.0
    sharpen_radius_px: float = 1.0
    jpeg_quality: int | None = None
    clip_highlights: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "bayer_pattern", _check_pattern(self.bayer_pattern))
        g = _gains3(self.wb_gains_rgb)
        object.__setattr__(self, "wb_gains_rgb", tuple(float(v) for v in g))
        m = _ccm3(self.ccm_cam_to_srgb)
        rows = m.sum(axis=1)
        if np.abs(rows - 1.0).max() > CCM_ROW_SUM_TOL:
            raise FogsimInputError(f"ccm_cam_to_srgb: rows sum to {np.round(rows, 6).tolist()}; expected "
                                   "each row to sum to 1 (normalise with M / M.sum(axis=1, keepdims=True))")
        if abs(np.linalg.det(m)) < 1e-9:
            raise FogsimInputError("ccm_cam_to_srgb: the matrix is singular; expected an invertible 3x3 matrix")
        object.__setattr__(self, "ccm_cam_to_srgb", tuple(tuple(float(v) for v in r) for r in m))
        if self.tone_curve not in TONE_CURVES:
            raise FogsimInputError(f"tone_curve={self.tone_curve!r}: expected one of {', '.join(TONE_CURVES)}")
        if self.demosaic_method not in DEMOSAIC_METHODS:
            raise FogsimInputError(f"demosaic_method={self.demosaic_method!r}: expected one of "
                                   f"{', '.join(DEMOSAIC_METHODS)}")
        if self.denoise_method not in DENOISE_METHODS:
            raise FogsimInputError(f"denoise_method={self.denoise_method!r}: expected None, 'bilateral' "
                                   "or 'nlmeans'")
        object.__setattr__(self, "denoise_strength", _positive("denoise_strength", self.denoise_strength))
        r = self.denoise_radius_px
        if isinstance(r, bool) or not isinstance(r, (int, np.integer)) or r < 1:
            raise FogsimInputError(f"denoise_radius_px={r!r}: expected an integer >= 1")
        object.__setattr__(self, "denoise_radius_px", int(r))
        object.__setattr__(self, "sharpen_amount",
                           _positive("sharpen_amount", self.sharpen_amount, allow_zero=True))
        object.__setattr__(self, "sharpen_radius_px", _positive("sharpen_radius_px", self.sharpen_radius_px))
        q = self.jpeg_quality
        if q is not None:
            if isinstance(q, bool) or not isinstance(q, (int, np.integer)) or not 1 <= q <= 100:
                raise FogsimInputError(f"jpeg_quality={q!r}: expected None or an integer in [1, 100]")
            object.__setattr__(self, "jpeg_quality", int(q))
        if not isinstance(self.clip_highlights, (bool, np.bool_)):
            raise FogsimInputError(f"clip_highlights={self.clip_highlights!r}: expected True or False")
        object.__setattr__(self, "clip_highlights", bool(self.clip_highlights))

    @property
    def wb_gains(self) -> np.ndarray:
        """``wb_gains_rgb`` as a (3,) float64 array."""
        return np.asarray(self.wb_gains_rgb, dtype=np.float64)

    @property
    def highlight_level(self) -> float:
        r"""Where ``clip_highlights`` clips the white-balanced mosaic: :math:`\min(1, \min_c g_c)`.

        A saturated raw site (the white level 1) becomes :math:`g_c` after white balance; clipped
        at this level every colour of it is the same, so a saturated highlight stays neutral
        (white when every gain is >= 1; an overall digital gain below 1 folded into the gains,
        as ``sample_isp_params`` draws in about 2 % of cameras, makes it a grey of that level,
        not magenta). ``docs/camera_isp.md#white-balance``."""
        return min(1.0, float(min(self.wb_gains_rgb)))

    @property
    def ccm(self) -> np.ndarray:
        """``ccm_cam_to_srgb`` as a (3, 3) float64 array."""
        return np.asarray(self.ccm_cam_to_srgb, dtype=np.float64)

    @property
    def ccm_srgb_to_cam(self) -> np.ndarray:
        """The inverse colour correction, linear sRGB -> white-balanced camera RGB (3, 3)."""
        return invert_ccm(self.ccm)


# ------------------------------------------------------------------------------------------------
# Bayer helpers
# ------------------------------------------------------------------------------------------------

def bayer_channel_tile(pattern: str = "RGGB") -> np.ndarray:
    """Channel index (0 = R, 1 = G, 2 = B) of each site of the pattern's 2x2 cell, (2, 2) int.

    >>> bayer_channel_tile("GRBG").tolist()
    [[1, 0], [2, 1]]
    """
    p = _check_pattern(pattern)
    return np.array([["RGB".index(p[0]), "RGB".index(p[1])],
                     ["RGB".index(p[2]), "RGB".index(p[3])]], dtype=np.int64)


def bayer_channel_map(shape: tuple[int, int], pattern: str = "RGGB") -> np.ndarray:
    """Channel index (0 = R, 1 = G, 2 = B) of every pixel of an (H, W) mosaic, (H, W) int."""
    h, w = int(shape[0]), int(shape[1])
    tile = bayer_channel_tile(pattern)
    return np.tile(tile, ((h + 1) // 2, (w + 1) // 2))[:h, :w]


def mosaic(rgb: np.ndarray, pattern: str = "RGGB") -> np.ndarray:
    r"""Sample an RGB image with a colour filter array: the raw mosaic (H, W) float32.

    .. math:: m(y, x) = I_{c(y, x)}(y, x)

    with :math:`c(y, x)` the colour of site (y, x) in the pattern (:func:`bayer_channel_map`).
    The inverse (up to interpolation) is :func:`demosaic`.

    Parameters
    ----------
    rgb : ndarray (H, W, 3) float
    pattern : {"RGGB", "BGGR", "GRBG", "GBRG"}

    Returns
    -------
    mosaic : ndarray (H, W) float32

    References
    ----------
    .. [1] B. E. Bayer, "Color imaging array", US patent 3,971,065, 1976.
    """
    img = _check_rgb(rgb, "rgb")
    tile = bayer_channel_tile(pattern)
    out = np.empty(img.shape[:2], dtype=np.float32)
    for dy in (0, 1):
        for dx in (0, 1):
            out[dy::2, dx::2] = img[dy::2, dx::2, tile[dy, dx]]
    return out


# ------------------------------------------------------------------------------------------------
# 1. white balance
# ------------------------------------------------------------------------------------------------

def white_balance_mosaic(raw_mosaic: np.ndarray, wb_gains_rgb: ArrayLike,
                         pattern: str = "RGGB") -> np.ndarray:
    r"""Multiply each site of a mosaic by the white-balance gain of its colour (no clipping).

    .. math:: m'(y, x) = g_{c(y, x)}\, m(y, x)

    (``docs/camera_isp.md#white-balance``). The exact inverse is the same call with the
    reciprocal gains (:func:`invert_white_balance_mosaic`). :func:`process` clips the result at
    ``min(1, min g)`` (:attr:`ISPParams.highlight_level`) when ``clip_highlights`` is set.

    Parameters
    ----------
    raw_mosaic : ndarray (H, W) float
        Linear raw values, 0 = black level, 1 = white level.
    wb_gains_rgb : (3,) floats > 0
        Gains of the R, G and B sites.
    pattern : {"RGGB", "BGGR", "GRBG", "GBRG"}

    Returns
    -------
    balanced : ndarray (H, W) float32

    References
    ----------
    .. [1] T. Brooks et al., "Unprocessing Images for Learned Raw Denoising", CVPR 2019, Sec. 3.
    """
    m = _check_mosaic(raw_mosaic)
    g = _gains3(wb_gains_rgb)
    tile = bayer_channel_tile(pattern)
    out = np.array(m, dtype=np.float32, copy=True)
    for dy in (0, 1):
        for dx in (0, 1):
            out[dy::2, dx::2] *= np.float32(g[tile[dy, dx]])
    return out


def invert_white_balance_mosaic(balanced: np.ndarray, wb_gains_rgb: ArrayLike,
                                pattern: str = "RGGB") -> np.ndarray:
    """Exact inverse of :func:`white_balance_mosaic`: the mosaic times the reciprocal gains."""
    return white_balance_mosaic(balanced, 1.0 / _gains3(wb_gains_rgb), pattern)


# ------------------------------------------------------------------------------------------------
# 2. demosaicing
# ------------------------------------------------------------------------------------------------

def demosaic(raw_mosaic: np.ndarray, pattern: str = "RGGB", method: str = "bilinear") -> np.ndarray:
    r"""Interpolate the two missing colours of every site: mosaic (H, W) -> RGB (H, W, 3) float32.

    OpenCV's maintained implementations (``cv2.cvtColor`` with the ``COLOR_Bayer??2RGB`` codes,
    ``docs/camera_isp.md#demosaicing``):

    * ``"bilinear"``: each missing colour is the mean of its nearest same-colour neighbours
      (2 or 4); the measured sites are kept as they are.
    * ``"edge_aware"``: OpenCV's edge-aware interpolation (``_EA``), interpolating green along
      the direction of the smaller gradient.
    * ``"vng"``: variable number of gradients (``_VNG``, Chang et al. 1999). OpenCV runs it on
      8-bit data only, so the mosaic is quantised to 1/255 of the white level first and values
      above the white level are clipped to it (headroom would coarsen the 8-bit steps of the
      whole image); use it for visual comparison, not radiometry.

    Bilinear and edge-aware run on OpenCV's 16-bit codes of the white level's scale: negative
    values are clipped to 0 and ``m`` in [0, 1] becomes ``round(65535 m)`` (rounding error <=
    1/131070 of full scale). A mosaic with values above the white level is demosaicked in float
    instead, by the same rules (:func:`fogsim.camera._isp_kernels.demosaic_float`): scaling the
    codes by its maximum would posterise the rest of the image (one lamp at 1e4 left 3 levels in
    a dark ramp). A 4-pixel reflected border (even, so the colour phase is kept) replaces
    OpenCV's replicated one-pixel border.

    Parameters
    ----------
    raw_mosaic : ndarray (H, W) float, at least 4x4
    pattern : {"RGGB", "BGGR", "GRBG", "GBRG"}
    method : {"bilinear", "vng", "edge_aware"}

    Returns
    -------
    rgb : ndarray (H, W, 3) float32, linear camera RGB

    References
    ----------
    .. [1] OpenCV, "Color conversions: Bayer -> RGB",
           https://docs.opencv.org/4.x/de/d25/imgproc_color_conversions.html
    .. [2] E. Chang, S. Cheung, D. Y. Pan, "Color filter array recovery using a threshold-based
           variable number of gradients", Proc. SPIE 3650, 1999.
    .. [3] R. Ramanath et al., "Demosaicking methods for Bayer color arrays", J. Electronic
           Imaging 11(3), 2002.
    """
    import cv2

    m = _check_mosaic(raw_mosaic)
    p = _check_pattern(pattern)
    if method not in DEMOSAIC_METHODS:
        raise FogsimInputError(f"demosaic_method={method!r}: expected one of {', '.join(DEMOSAIC_METHODS)}")
    if method != "vng" and float(m.max()) > 1.0:  # above the white level: in float
        from fogsim.camera import _isp_kernels as K

        K.ensure_compiled()
        out = np.empty((*m.shape, 3), dtype=np.float32)
        K.demosaic_float(np.ascontiguousarray(m), np.ones((2, 2)), bayer_channel_tile(p),
                         method == "edge_aware", out)
        return out
    code = getattr(cv2, f"COLOR_Bayer{_OPENCV_BAYER[p]}2RGB{_OPENCV_SUFFIX[method]}")
    if method == "vng":
        full, dtype = 255.0, np.uint8
    else:
        full, dtype = 65535.0, np.uint16
    k = np.float32(full)  # the white level is the top code (VNG: values above it clip)
    q = np.empty(m.shape, dtype=np.float32)
    np.multiply(m, k, out=q, casting="unsafe")
    np.clip(q, 0.0, full, out=q)
    q += np.float32(0.5)  # round half up (non-negative)
    codes = q.astype(dtype)
    pad = _DEMOSAIC_PAD
    codes = cv2.copyMakeBorder(codes, pad, pad, pad, pad, cv2.BORDER_REFLECT_101)
    rgb = cv2.cvtColor(codes, code)[pad:-pad, pad:-pad]
    out = rgb.astype(np.float32)
    out *= np.float32(1.0 / full)
    return out


# ------------------------------------------------------------------------------------------------
# 3. colour correction
# ------------------------------------------------------------------------------------------------

def apply_ccm(rgb: ArrayLike, ccm: ArrayLike) -> np.ndarray:
    r"""Apply a 3x3 colour matrix to every pixel: :math:`\mathbf{o} = M\,\mathbf{c}` (float32).

    ``docs/camera_isp.md#colour-correction``. Forward, ``M`` is the camera -> linear-sRGB matrix
    ``ISPParams.ccm_cam_to_srgb``; its inverse (:func:`invert_ccm`) undoes it exactly.

    Parameters
    ----------
    rgb : array_like (..., 3) float
    ccm : (3, 3) floats

    Returns
    -------
    out : ndarray (..., 3) float32 (float64 for float64 input)

    References
    ----------
    .. [1] T. Brooks et al., CVPR 2019, Sec. 3.2 (colour correction).
    """
    import cv2

    a = _check_pixels(rgb, "rgb")
    m = _ccm3(ccm, "ccm")
    dtype = np.float64 if a.dtype == np.float64 else np.float32
    flat = np.ascontiguousarray(a.reshape(-1, 1, 3), dtype=dtype)
    if flat.shape[0] == 0:
        return np.zeros(a.shape, dtype=dtype)
    return cv2.transform(flat, m).reshape(a.shape)


def invert_ccm(ccm: ArrayLike) -> np.ndarray:
    """Inverse of a colour correction matrix (3, 3) float64; rows summing to 1 stay so."""
    m = _ccm3(ccm, "ccm")
    if abs(np.linalg.det(m)) < 1e-9:
        raise FogsimInputError("ccm: the matrix is singular; expected an invertible 3x3 matrix")
    return np.linalg.inv(m)


# ------------------------------------------------------------------------------------------------
# 4. tone curve
# ------------------------------------------------------------------------------------------------

def _smoothstep64(a: np.ndarray) -> np.ndarray:
    """3a^2 - 2a^3 of a float64 array already in [0, 1] (overwrites nothing)."""
    out = np.array(a, dtype=np.float64, copy=True)  # an array also for 0-d input
    out *= -2.0
    out += 3.0
    out *= a
    out *= a
    return out


def _inverse_smoothstep64(a: np.ndarray) -> np.ndarray:
    """1/2 - sin(asin(1 - 2a) / 3) of a float64 array already in [0, 1]."""
    out = np.array(a, dtype=np.float64, copy=True)
    out *= -2.0
    out += 1.0
    np.arcsin(out, out=out)
    out /= 3.0
    np.sin(out, out=out)
    np.subtract(0.5, out, out=out)
    return out


def _unit64(a: np.ndarray) -> np.ndarray:
    """A float64 copy of ``a`` clipped to [0, 1]."""
    out = np.array(a, dtype=np.float64, copy=True)
    np.clip(out, 0.0, 1.0, out=out)
    return out


def smoothstep(x: ArrayLike) -> np.ndarray:
    r"""Brooks et al.'s global tone curve :math:`s(x) = 3x^2 - 2x^3` on [0, 1] (input clipped).

    ``docs/camera_isp.md#tone-curve``; inverse :func:`inverse_smoothstep`.
    """
    return _smoothstep64(_unit64(_check_float(x, "x")))


def inverse_smoothstep(y: ArrayLike) -> np.ndarray:
    r"""Exact inverse of :func:`smoothstep` on [0, 1] (input clipped):
    :math:`x = \tfrac12 - \sin\!\big(\arcsin(1 - 2y) / 3\big)` (Brooks et al. 2019, Sec. 3.2).

    >>> round(float(inverse_smoothstep(smoothstep(0.3))), 12)
    0.3
    """
    return _inverse_smoothstep64(_unit64(_check_float(y, "y")))


def gamma_compression(x: ArrayLike, gamma: float = BROOKS_GAMMA) -> np.ndarray:
    r""":math:`y = \max(x, 10^{-8})^{1/\gamma}` (Brooks et al.'s gamma, a plain power law)."""
    g = _positive("gamma", gamma)
    return np.maximum(_check_float(x, "x").astype(np.float64), GAMMA_FLOOR) ** (1.0 / g)


def gamma_expansion(y: ArrayLike, gamma: float = BROOKS_GAMMA) -> np.ndarray:
    r""":math:`x = \max(y, 10^{-8})^{\gamma}`, the inverse of :func:`gamma_compression`."""
    g = _positive("gamma", gamma)
    return np.maximum(_check_float(y, "y").astype(np.float64), GAMMA_FLOOR) ** g


def tone_map(linear: ArrayLike, curve: str = "srgb") -> np.ndarray:
    r"""Linear values in [0, 1] -> display values in [0, 1] (float32; input clipped to [0, 1]).

    * ``"srgb"``: the sRGB OETF, :func:`fogsim.physics.color.linear_to_srgb`
      (docs/physics.md#srgb-and-linear-light);
    * ``"brooks"``: :math:`s(\max(x, 10^{-8})^{1/2.2})` with the smoothstep ``s``
      (Brooks et al. 2019, Sec. 3.2);
    * ``"none"``: the identity (linear output).

    Inverse: :func:`inverse_tone_map` (exact on [0, 1]).
    """
    a = _check_float(linear, "linear")
    if curve not in TONE_CURVES:
        raise FogsimInputError(f"tone_curve={curve!r}: expected one of {', '.join(TONE_CURVES)}")
    if curve == "srgb":
        out = linear_to_srgb(a)
    elif curve == "brooks":  # s(max(x, 1e-8)^(1/2.2)), in place on one float64 copy
        x = _unit64(a)
        np.maximum(x, GAMMA_FLOOR, out=x)
        np.power(x, 1.0 / BROOKS_GAMMA, out=x)
        out = _smoothstep64(x)
    else:
        out = np.clip(a, 0.0, 1.0)
    return np.asarray(out, dtype=np.float32)


def inverse_tone_map(encoded: ArrayLike, curve: str = "srgb") -> np.ndarray:
    r"""Display values in [0, 1] -> linear values (float32; input clipped to [0, 1]).

    * ``"srgb"``: :func:`fogsim.physics.color.srgb_to_linear`;
    * ``"brooks"``: :math:`\max(s^{-1}(y), 10^{-8})^{2.2}` (:func:`inverse_smoothstep`, then
      :func:`gamma_expansion`);
    * ``"none"``: the identity.
    """
    a = np.clip(_check_float(encoded, "encoded"), 0.0, 1.0)
    if curve not in TONE_CURVES:
        raise FogsimInputError(f"tone_curve={curve!r}: expected one of {', '.join(TONE_CURVES)}")
    if curve == "srgb":
        out = srgb_to_linear(a)
    elif curve == "brooks":  # max(s^-1(y), 1e-8)^2.2
        x = _inverse_smoothstep64(np.asarray(a, dtype=np.float64))
        np.maximum(x, GAMMA_FLOOR, out=x)
        out = np.power(x, BROOKS_GAMMA, out=x)
    else:
        out = a
    return np.asarray(out, dtype=np.float32)


# ------------------------------------------------------------------------------------------------
# 5.-7. denoise, sharpen, JPEG
# ------------------------------------------------------------------------------------------------

def denoise(rgb: np.ndarray, method: str | None = "bilateral", strength: float = 0.02,
            radius_px: int = 2) -> np.ndarray:
    r"""Edge-preserving denoising of a display-referred image in [0, 1] (float32 (H, W, 3)).

    * ``"bilateral"`` (Tomasi & Manduchi 1998): ``cv2.bilateralFilter`` on float32 with diameter
      :math:`2r + 1`, space sigma :math:`r` px and range sigma ``strength``:
      :math:`o(p) = \sum_q w_{pq} I(q) / \sum_q w_{pq}`,
      :math:`w_{pq} = e^{-|p-q|^2 / 2r^2}\, e^{-\|I(p)-I(q)\|_1^2 / 2\,\mathrm{strength}^2}` over a
      circular window of radius :math:`r` (OpenCV's colour distance is the sum of the absolute
      channel differences, not the Euclidean one).
    * ``"nlmeans"`` (Buades et al. 2005): ``cv2.fastNlMeansDenoisingColored`` with
      :math:`h = h_{colour} = 255\,\mathrm{strength}`, 7x7 patches, a 21x21 search window. OpenCV
      runs it on 8-bit colour only: the image is rounded to 8-bit codes first (as the display
      output is) and returned as codes / 255.
    * ``None``: a float32 copy.

    References
    ----------
    .. [1] C. Tomasi, R. Manduchi, "Bilateral filtering for gray and color images", ICCV 1998.
    .. [2] A. Buades, B. Coll, J.-M. Morel, "A non-local algorithm for image denoising", CVPR 2005.
    .. [3] OpenCV, ``cv::bilateralFilter``, ``cv::fastNlMeansDenoisingColored``.
    """
    import cv2

    img = _check_rgb(rgb, "rgb")
    if method not in DENOISE_METHODS:
        raise FogsimInputError(f"denoise_method={method!r}: expected None, 'bilateral' or 'nlmeans'")
    s = _positive("denoise_strength", strength)
    if isinstance(radius_px, bool) or not isinstance(radius_px, (int, np.integer)) or radius_px < 1:
        raise FogsimInputError(f"denoise_radius_px={radius_px!r}: expected an integer >= 1")
    f32 = np.ascontiguousarray(img, dtype=np.float32)
    if method is None:
        return f32.copy()
    if method == "bilateral":
        return cv2.bilateralFilter(f32, 2 * int(radius_px) + 1, s, float(radius_px),
                                   borderType=cv2.BORDER_REFLECT_101)
    # the one 8-bit rounding (docs/physics.md#srgb-and-linear-light)
    from fogsim.image.compose import to_uint8

    bgr = np.ascontiguousarray(to_uint8(f32)[..., ::-1])  # OpenCV's colour order (its Lab step)
    h = 255.0 * s
    out = cv2.fastNlMeansDenoisingColored(bgr, None, h, h, 7, 21)
    return out[..., ::-1].astype(np.float32) / np.float32(255.0)


def unsharp_mask(rgb: np.ndarray, amount: float, radius_px: float = 1.0) -> np.ndarray:
    r"""Sharpen: :math:`o = I + a\,(I - G_\sigma * I)` (float32 (H, W, 3); not clipped).

    ``G_sigma`` is a Gaussian of standard deviation ``radius_px`` (``cv2.GaussianBlur``, reflected
    border) and ``a = amount``; ``amount = 0`` returns the image unchanged.
    ``docs/camera_isp.md#sharpening``.

    References
    ----------
    .. [1] R. C. Gonzalez, R. E. Woods, "Digital Image Processing", 4th ed., Sec. 3.6
           (unsharp masking and highboost filtering).
    """
    import cv2

    img = _check_rgb(rgb, "rgb")
    a = _positive("sharpen_amount", amount, allow_zero=True)
    r = _positive("sharpen_radius_px", radius_px)
    f32 = np.array(img, dtype=np.float32, copy=True)
    if a == 0.0:
        return f32
    blur = cv2.GaussianBlur(f32, (0, 0), sigmaX=r, sigmaY=r, borderType=cv2.BORDER_REFLECT_101)
    f32 += np.float32(a) * (f32 - blur)
    return f32


def jpeg_roundtrip(rgb: np.ndarray, quality: int) -> np.ndarray:
    """Encode as baseline JPEG at ``quality`` and decode (OpenCV/libjpeg): float32 (H, W, 3).

    The image is rounded to 8-bit codes (``floor(255 x + 0.5)`` after clipping to [0, 1],
    :func:`fogsim.image.to_uint8`), passed to ``cv2.imencode(".jpg", ...,
    IMWRITE_JPEG_QUALITY)`` in OpenCV's BGR order (its YCbCr conversion and 4:2:0 chroma
    subsampling assume it), decoded, and returned as codes / 255. ``docs/camera_isp.md#jpeg``.

    References
    ----------
    .. [1] ITU-T T.81 | ISO/IEC 10918-1, JPEG baseline; OpenCV ``cv::imencode``.
    """
    import cv2

    img = _check_rgb(rgb, "rgb")
    if isinstance(quality, bool) or not isinstance(quality, (int, np.integer)) or not 1 <= quality <= 100:
        raise FogsimInputError(f"jpeg_quality={quality!r}: expected an integer in [1, 100]")
    from fogsim.image.compose import to_uint8

    bgr = cv2.cvtColor(to_uint8(img), cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - libjpeg failure
        raise FogsimInputError("jpeg_roundtrip: OpenCV could not encode the image as JPEG")
    dec = cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    return np.divide(dec, np.float32(255.0), dtype=np.float32)


# ------------------------------------------------------------------------------------------------
# the pipeline
# ------------------------------------------------------------------------------------------------

def _check_params(params: Any) -> ISPParams:
    if not isinstance(params, ISPParams):
        raise FogsimInputError(f"params: expected an ISPParams, got {type(params).__name__}")
    return params


def _check_balanced(top: float, p: ISPParams) -> None:
    """Without highlight clipping the white-balanced mosaic keeps its values: refuse one that
    overflowed float32 (a raw value near the float32 limit times a gain > 1)."""
    if not math.isfinite(top):
        raise FogsimInputError(f"raw_mosaic: times the white-balance gains {tuple(p.wb_gains)} the "
                               "values overflow float32 (clip_highlights=False); rescale the values")


def _pipeline(raw_mosaic: np.ndarray, params: ISPParams, keep: bool) -> dict[str, np.ndarray]:
    p = _check_params(params)
    m = _check_mosaic(raw_mosaic)
    steps: dict[str, np.ndarray] = {"raw": m} if keep else {}
    with np.errstate(over="ignore"):  # an overflow is refused just below (or clipped)
        x = white_balance_mosaic(m, p.wb_gains, p.bayer_pattern)
    if p.clip_highlights:  # a saturated site stays neutral (ISPParams.highlight_level)
        np.clip(x, 0.0, p.highlight_level, out=x)
    elif x.size:
        _check_balanced(float(x.max()), p)
    if keep:
        steps["white_balanced"] = x
    x = demosaic(x, p.bayer_pattern, p.demosaic_method)
    if keep:
        steps["demosaicked"] = x
    x = apply_ccm(x, p.ccm)
    np.clip(x, 0.0, 1.0, out=x)
    if keep:
        steps["color_corrected"] = x
    x = tone_map(x, p.tone_curve)
    if keep:
        steps["tone_mapped"] = x
    if p.denoise_method is not None:
        x = denoise(x, p.denoise_method, p.denoise_strength, p.denoise_radius_px)
        if keep:
            steps["denoised"] = x
    if p.sharpen_amount > 0:
        x = unsharp_mask(x, p.sharpen_amount, p.sharpen_radius_px)
        np.clip(x, 0.0, 1.0, out=x)
        if keep:
            steps["sharpened"] = x
    if p.jpeg_quality is not None:
        x = jpeg_roundtrip(x, p.jpeg_quality)
        if keep:
            steps["jpeg"] = x
    np.clip(x, 0.0, 1.0, out=x)
    steps["output"] = x
    return steps


def process(raw_mosaic: np.ndarray, params: ISPParams) -> np.ndarray:
    r"""Run the ISP: raw Bayer mosaic (H, W) -> display sRGB (H, W, 3) float32 in [0, 1].

    .. math:: o = J\Big(U\big(D\big(\mathrm{tone}(\mathrm{clip}(M\,
              \mathrm{demosaic}(\mathrm{clip}(g_{c} \cdot m))))\big)\big)\Big)

    white balance with ``params.wb_gains_rgb`` on the mosaic (clipped at
    ``min(1, min g)``, :attr:`ISPParams.highlight_level`, when ``clip_highlights``: saturated
    highlights stay neutral) -> :func:`demosaic` (in float for values above the white level)
    -> :func:`apply_ccm` with ``ccm_cam_to_srgb`` (clipped to [0, 1]) -> :func:`tone_map` ->
    optional :func:`denoise` -> optional :func:`unsharp_mask` -> optional :func:`jpeg_roundtrip`;
    the output is clipped to [0, 1].
    Brooks et al.'s ``process`` is this pipeline with the smoothstep tone curve, bilinear
    demosaicing, no denoise/sharpen/JPEG (``docs/camera_isp.md#the-pipeline``).

    Parameters
    ----------
    raw_mosaic : ndarray (H, W) float, at least 4x4
        Linear raw values, 0 = black level, 1 = white level.
    params : ISPParams

    Returns
    -------
    srgb : ndarray (H, W, 3) float32 in [0, 1]

    Raises
    ------
    FogsimInputError
        Not an (H, W) float mosaic, NaN/inf values, or params not an :class:`ISPParams`.

    References
    ----------
    .. [1] T. Brooks et al., "Unprocessing Images for Learned Raw Denoising", CVPR 2019, Sec. 3
           and the authors' reference implementation (google-research/unprocessing, Apache-2.0).
    """
    return _process_fused(raw_mosaic, params)


def _process_fused(raw_mosaic: Any, params: Any) -> np.ndarray:
    """:func:`process` in three fused passes (:mod:`fogsim.camera._isp_kernels`): validated once,
    white balance + clip + the demosaic's integer codes (with the reflected border) in one pass,
    OpenCV's demosaicing (a mosaic above the white level without highlight clipping: the float
    demosaic of the same rules, :func:`fogsim.camera._isp_kernels.demosaic_float`), then colour
    correction + clip + the tone curve in one pass (the sRGB
    OETF as a polynomial in the fourth root, Brooks et al.'s curve as a 65536-entry lookup table
    with linear interpolation), the unsharp mask as one blur and one fused add + clip. Within
    1e-5 of composing the step functions (tests/camera/test_isp_fast.py checks < 1e-4)."""
    import cv2

    from fogsim.camera import _isp_kernels as K

    p = _check_params(params)
    m = native(np.asarray(raw_mosaic))
    if m.ndim != 2 or m.shape[0] < 4 or m.shape[1] < 4:
        _check_mosaic(m)  # raises
    if m.dtype not in (np.float32, np.float64):
        _check_mosaic(m)  # raises for non-float; other float types take the reference path
        return _pipeline(m, p, keep=False)["output"]
    K.ensure_compiled()
    h, w = m.shape
    tile = bayer_channel_tile(p.bayer_pattern)
    gains = np.asarray(p.wb_gains, dtype=np.float64)[tile]
    vng = p.demosaic_method == "vng"
    full, dtype = (255.0, np.uint8) if vng else (65535.0, np.uint16)
    pad = _DEMOSAIC_PAD
    codes = np.empty((h + 2 * pad, w + 2 * pad), dtype=dtype)
    # the highlight clip: neutral with clip_highlights; VNG's 8-bit codes hold [0, 1] only;
    # else none, and a mosaic above the white level is demosaicked in float (no codes written)
    hi = p.highlight_level if p.clip_highlights else (1.0 if vng else math.inf)
    scan = not p.clip_highlights
    bad, top = K.wb_quantise(m, gains, hi, scan, not vng, full, codes, pad)
    if bad:
        _check_mosaic(m)  # raises: the count of NaN/inf values, or values beyond float32
    _check_balanced(float(top), p)
    x = np.empty((h, w, 3), dtype=np.float32)
    curve = p.tone_curve
    lut = K.tone_lut("brooks")
    tone = {"none": 0, "srgb": 1, "brooks": 2}[curve]
    if scan and not vng and float(top) > 1.0:  # above the white level: the float demosaic
        rgb = np.empty((h, w, 3), dtype=np.float32)
        K.demosaic_float(m, gains, np.ascontiguousarray(tile, dtype=np.int64),
                         p.demosaic_method == "edge_aware", rgb)
        K.ccm_tone(rgb, 0, np.float32(1.0), p.ccm.astype(np.float32), tone, lut, K.SRGB_POLY, x)
    else:
        code = getattr(cv2, f"COLOR_Bayer{_OPENCV_BAYER[p.bayer_pattern]}2RGB{_OPENCV_SUFFIX[p.demosaic_method]}")
        rgb_codes = cv2.cvtColor(codes, code)  # padded; ccm_tone reads the interior
        K.ccm_tone(rgb_codes, pad, np.float32(1.0 / full), p.ccm.astype(np.float32), tone, lut,
                   K.SRGB_POLY, x)
    if p.denoise_method is not None:
        x = np.ascontiguousarray(denoise(x, p.denoise_method, p.denoise_strength, p.denoise_radius_px))
    if p.sharpen_amount > 0:  # in place on x (C-contiguous: the flat views are x itself)
        r = p.sharpen_radius_px
        blur = cv2.GaussianBlur(x, (0, 0), sigmaX=r, sigmaY=r, borderType=cv2.BORDER_REFLECT_101)
        K.unsharp_clip(x.reshape(-1), blur.reshape(-1), p.sharpen_amount)
    elif p.denoise_method is not None:
        np.clip(x, 0.0, 1.0, out=x)
    if p.jpeg_quality is not None:
        x = jpeg_roundtrip(x, p.jpeg_quality)
        np.clip(x, 0.0, 1.0, out=x)
    return x


def process_steps(raw_mosaic: np.ndarray, params: ISPParams) -> dict[str, np.ndarray]:
    """:func:`process`, keeping every intermediate image (for pictures of each step).

    Returns
    -------
    steps : dict
        In pipeline order: ``raw``, ``white_balanced`` (H, W), ``demosaicked``,
        ``color_corrected``, ``tone_mapped`` (H, W, 3), then ``denoised``, ``sharpened``, ``jpeg``
        when those steps are on, and ``output`` (:func:`process`'s result, which fuses the steps:
        within 1e-4 of composing the step functions, whose images the other entries are).
    """
    steps = _pipeline(raw_mosaic, params, keep=True)
    steps["output"] = _process_fused(raw_mosaic, params)
    return steps


__all__ = [
    "BAYER_PATTERNS",
    "BROOKS_GAMMA",
    "CCM_ROW_SUM_TOL",
    "DEMOSAIC_METHODS",
    "DENOISE_METHODS",
    "GAMMA_FLOOR",
    "TONE_CURVES",
    "ISPParams",
    "apply_ccm",
    "bayer_channel_map",
    "bayer_channel_tile",
    "demosaic",
    "denoise",
    "gamma_compression",
    "gamma_expansion",
    "inverse_smoothstep",
    "inverse_tone_map",
    "invert_ccm",
    "invert_white_balance_mosaic",
    "jpeg_roundtrip",
    "mosaic",
    "process",
    "process_steps",
    "smoothstep",
    "tone_map",
    "unsharp_mask",
    "white_balance_mosaic",
]
