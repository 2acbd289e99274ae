r"""Atmospheric light (airlight) estimation from a clear image.

Two estimators built on He et al.'s dark channel :math:`J^{dark}(x) = \min_c \min_{y\in\Omega(x)}
I_c(y)` (15x15 window, only in-image pixels at the border):

* :func:`estimate_airlight_reference` -- the Foggy Cityscapes estimator (Sakaridis et al. 2018,
  after Tang et al. CVPR 2014): take the :math:`k = \lfloor N/1000 \rfloor` brightest dark-channel
  pixels (``k`` made odd), ordered by a *stable* descending sort over MATLAB's column-major pixel
  order; the airlight is the RGB of the first candidate whose grey value (MATLAB ``rgb2gray``
  weights) equals the candidates' median. Reproduces the reference pixel exactly
  (docs/reference_algorithms.md#atmospheric-light).
* :func:`estimate_airlight_dcp` -- the classic dark-channel-prior choice (He et al. 2009): among
  the top :math:`\lfloor N/1000 \rfloor` dark-channel pixels, the one of maximum grey value.

References
----------
.. [1] K. He, J. Sun, X. Tang, "Single Image Haze Removal Using Dark Channel Prior", CVPR 2009.
.. [2] K. Tang, J. Yang, J. Wang, "Investigating Haze-relevant Features in a Learning Framework
       for Image Dehazing", CVPR 2014.
.. [3] C. Sakaridis, D. Dai, L. Van Gool, "Semantic Foggy Scene Understanding with Synthetic
       Data", IJCV 2018.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from fogsim.errors import FogsimInputError
from fogsim.physics.color import MATLAB_RGB2GRAY_WEIGHTS, rgb_to_gray_matlab


@dataclass(frozen=True)
class AirlightEstimate:
    """An airlight estimate.

    Attributes
    ----------
    value : ndarray (3,) float64
        RGB airlight in [0, 1], in the encoding of the image it was estimated from.
    row, col : int
        0-based pixel the value was taken from (-1 when user-given).
    method : str
        ``reference``, ``dcp`` or ``given``.
    """

    value: np.ndarray
    row: int = -1
    col: int = -1
    method: str = "given"

    def linear_index(self, height: int) -> int:
        """1-based column-major (MATLAB) linear index of the source pixel."""
        return self.col * height + self.row + 1


def _check_rgb(image: np.ndarray, name: str = "image") -> np.ndarray:
    a = np.asarray(image)
    if a.ndim != 3 or a.shape[2] != 3:
        raise FogsimInputError(f"{name}: expected an (H, W, 3) RGB image, got shape {a.shape}")
    if a.dtype == np.uint8:
        return a
    if not np.issubdtype(a.dtype, np.floating):
        raise FogsimInputError(f"{name}: expected uint8 or float RGB in [0, 1], got {a.dtype}")
    if not np.isfinite(a).all():
        raise FogsimInputError(f"{name}: contains NaN or inf")
    if a.min() < 0 or a.max() > 1:
        raise FogsimInputError(f"{name}: float values outside [0, 1] (min {a.min():g}, "
                               f"max {a.max():g}); expected an image scaled to [0, 1]")
    return a


def dark_channel(image: np.ndarray, window: int = 15) -> np.ndarray:
    """Dark channel: per-channel ``window`` x ``window`` minimum, then the minimum over channels.

    Only in-image pixels count at the border (scipy ``minimum_filter`` with mode 'nearest').
    Returns an array of the input's dtype, shape (H, W).
    """
    import cv2

    a = _check_rgb(image)
    if window < 1:
        raise FogsimInputError(f"window={window}: expected >= 1")
    kernel = np.ones((window, window), np.uint8)
    src = a if a.dtype in (np.uint8, np.float32, np.float64) else a.astype(np.float64)
    # the minimum over channels and over the window commute: reduce channels first (3x less work)
    if src.dtype == np.uint8:
        channel_min = _channel_min_u8(np.ascontiguousarray(src))  # one pass, no channel split
    else:
        r, g, b = cv2.split(np.ascontiguousarray(src))
        channel_min = cv2.min(cv2.min(r, g), b)
    return cv2.erode(channel_min, kernel, borderType=cv2.BORDER_REPLICATE)


@numba.njit(cache=True, nogil=True)
def _channel_min_u8(img):  # pragma: no cover - numba
    """min(R, G, B) per pixel of a C-contiguous (H, W, 3) uint8 image, as uint8 (H, W)."""
    H, W = img.shape[0], img.shape[1]
    out = np.empty((H, W), np.uint8)
    f = img.reshape(H, 3 * W)
    for y in range(H):
        for x in range(W):
            m = min(f[y, 3 * x], f[y, 3 * x + 1])
            out[y, x] = min(m, f[y, 3 * x + 2])
    return out


def _top_k_stable_colmajor(dark: np.ndarray, k: int) -> np.ndarray:
    """Column-major linear indices (0-based) of the first ``k`` pixels of a stable descending sort."""
    flat = np.ascontiguousarray(dark.T).ravel()  # column-major order
    n = flat.size
    k = min(k, n)
    if flat.dtype == np.uint8:
        counts = np.bincount(flat, minlength=256)
        above = np.cumsum(counts[::-1])  # above[i] = number of pixels >= 255 - i
        v = 255 - int(np.searchsorted(above, k))
    else:
        v = np.partition(flat, n - k)[n - k]
    gt = np.flatnonzero(flat > v)
    eq = np.flatnonzero(flat == v)[: k - gt.size]
    idx = np.concatenate([gt, eq])
    order = np.lexsort((idx, -flat[idx].astype(np.float64)))
    return idx[order]


@numba.njit(cache=True, nogil=True)
def _reference_pixel_u8(dark, r, g, b, k, w0, w1, w2):  # pragma: no cover - numba
    """Row, column of the reference airlight pixel for a uint8 dark channel and colour planes.

    The k brightest dark-channel pixels in the order of a stable descending sort over the
    column-major pixel order: the k-th largest value v from a histogram; all pixels above v and
    the first pixels of value v in column-major order (found from per-column counts of v) are
    gathered in row-major passes (cache-friendly), then ordered by (value descending, column,
    row); then the first of them whose grey value equals their median."""
    H, W = dark.shape
    c4 = np.zeros((4, 256), np.int64)  # 4 interleaved histograms: no store-to-load chain
    for y in range(H):
        row = dark[y]
        x = 0
        while x + 4 <= W:
            c4[0, row[x]] += 1
            c4[1, row[x + 1]] += 1
            c4[2, row[x + 2]] += 1
            c4[3, row[x + 3]] += 1
            x += 4
        for xr in range(x, W):
            c4[0, row[xr]] += 1
    counts = c4[0] + c4[1] + c4[2] + c4[3]
    cum = 0
    v = 255
    while v > 0 and cum + counts[v] < k:
        cum += counts[v]
        v -= 1
    take = min(k - cum, counts[v])  # pixels of value v that make it in: the first, column-major
    colcount = np.zeros(W, np.int32)
    for y in range(H):
        for x in range(W):
            colcount[x] += np.int32(dark[y, x] == v)
    xlast = -1  # the column of the last value-v pixel taken, and how many of its v-pixels
    rem = 0
    c = 0
    if take > 0:
        for x in range(W):
            if c + colcount[x] >= take:
                xlast = x
                rem = take - c
                break
            c += colcount[x]
    kk = cum + take
    ys = np.empty(kk, np.int64)
    xs = np.empty(kk, np.int64)
    keys = np.empty(kk, np.int64)
    n = 0
    seen = 0
    N = H * W
    for y in range(H):
        for x in range(W):
            val = dark[y, x]
            if val >= v:
                if val == v:
                    if x > xlast:
                        continue
                    if x == xlast:
                        seen += 1
                        if seen > rem:
                            continue
                ys[n] = y
                xs[n] = x
                keys[n] = (255 - np.int64(val)) * N + x * H + y
                n += 1
    order = np.argsort(keys)  # distinct keys: the stable order
    rows = ys[order]
    cols = xs[order]
    grey = np.empty(kk)
    for j in range(kk):
        yy = rows[j]
        xx = cols[j]
        grey[j] = (r[yy, xx] / 255.0) * w0 + (g[yy, xx] / 255.0) * w1 + (b[yy, xx] / 255.0) * w2
    med = np.median(grey)
    best = 0
    bestd = np.inf
    for j in range(kk):
        if grey[j] == med:
            return rows[j], cols[j]
        dd = abs(grey[j] - med)
        if dd < bestd:
            bestd = dd
            best = j
    return rows[best], cols[best]


def reference_candidate_count(height: int, width: int) -> int:
    """k of the reference estimator: floor(N/1000), made odd (2097 for 2048x1024)."""
    k = (height * width) // 1000
    return k + 1 if k % 2 == 0 else k


def _reference_estimate_u8(dark: np.ndarray, r: np.ndarray, g: np.ndarray, b: np.ndarray) -> AirlightEstimate:
    wg = MATLAB_RGB2GRAY_WEIGHTS
    k = reference_candidate_count(*dark.shape)
    row, col = _reference_pixel_u8(dark, r, g, b, k, wg[0], wg[1], wg[2])
    value = np.array([r[row, col], g[row, col], b[row, col]], dtype=np.float64) / 255.0
    return AirlightEstimate(value=value, row=int(row), col=int(col), method="reference")


def _as_unit_float(image: np.ndarray) -> np.ndarray:
    return image.astype(np.float64) / 255.0 if image.dtype == np.uint8 else image.astype(np.float64)


def estimate_airlight_reference(image: np.ndarray, window: int = 15) -> AirlightEstimate:
    """The Foggy Cityscapes airlight estimator (see module docstring); exact reference pixel.

    Parameters
    ----------
    image : ndarray (H, W, 3)
        Clear image, uint8 or float in [0, 1] (sRGB-encoded as the reference uses it).
    window : int
        Dark-channel window (15).
    """
    a = _check_rgb(image)
    h, w = a.shape[:2]
    dark = dark_channel(a, window)
    if a.dtype == np.uint8:
        return _reference_estimate_u8(dark, a[..., 0], a[..., 1], a[..., 2])
    cand = _top_k_stable_colmajor(dark, reference_candidate_count(h, w))
    rows, cols = cand % h, cand // h
    rgb = _as_unit_float(a[rows, cols])
    grey = rgb_to_gray_matlab(rgb)
    med = np.median(grey)
    hit = np.flatnonzero(grey == med)
    j = int(hit[0]) if hit.size else int(np.argmin(np.abs(grey - med)))
    return AirlightEstimate(value=rgb[j].copy(), row=int(rows[j]), col=int(cols[j]), method="reference")


def estimate_airlight_reference_chw(image_chw: np.ndarray, window: int = 15) -> AirlightEstimate:
    """:func:`estimate_airlight_reference` for a channel-first uint8 image (3, H, W), e.g. a CPU
    tensor's buffer; the same pixel, without an interleaving copy."""
    import cv2

    a = np.asarray(image_chw)
    if a.ndim != 3 or a.shape[0] != 3 or a.dtype != np.uint8:
        raise FogsimInputError(f"image: expected a (3, H, W) uint8 image, got {a.dtype} {a.shape}")
    cmin = cv2.min(cv2.min(np.ascontiguousarray(a[0]), np.ascontiguousarray(a[1])),
                   np.ascontiguousarray(a[2]))
    dark = cv2.erode(cmin, np.ones((window, window), np.uint8), borderType=cv2.BORDER_REPLICATE)
    return _reference_estimate_u8(dark, a[0], a[1], a[2])


def estimate_airlight_dcp(image: np.ndarray, window: int = 15) -> AirlightEstimate:
    """Classic dark-channel-prior airlight: the brightest-grey pixel among the top 0.1 %."""
    a = _check_rgb(image)
    h, w = a.shape[:2]
    k = max(1, (h * w) // 1000)
    cand = _top_k_stable_colmajor(dark_channel(a, window), k)
    rows, cols = cand % h, cand // h
    rgb = _as_unit_float(a[rows, cols])
    j = int(np.argmax(rgb_to_gray_matlab(rgb)))
    return AirlightEstimate(value=rgb[j].copy(), row=int(rows[j]), col=int(cols[j]), method="dcp")


def parse_airlight(value: object, name: str = "airlight") -> np.ndarray:
    """A user-given airlight as a (3,) float64 in [0, 1]: a scalar, a 3-sequence or 'R,G,B'."""
    if isinstance(value, str):
        try:
            parts = [float(v) for v in value.replace(" ", "").split(",")]
        except ValueError:
            raise FogsimInputError(f"{name}={value!r}: expected 'auto', 'dcp' or R,G,B values "
                                   "in [0, 1]") from None
        arr = np.asarray(parts, dtype=np.float64)
    else:
        arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0 or arr.size == 1:
        arr = np.repeat(arr.reshape(-1)[:1], 3)
    if arr.shape != (3,):
        raise FogsimInputError(f"{name}={value!r}: expected one value or three (R,G,B)")
    if not np.isfinite(arr).all() or arr.min() < 0 or arr.max() > 1:
        raise FogsimInputError(f"{name}={value!r}: expected values in [0, 1] (scale 8-bit values by 1/255)")
    return arr


def estimate_airlight(image: np.ndarray, method: object = "reference") -> AirlightEstimate:
    """Dispatch: ``"reference"`` / ``"auto"``, ``"dcp"``, or a user value (see :func:`parse_airlight`)."""
    if isinstance(method, str) and method in ("reference", "auto", "rf"):
        return estimate_airlight_reference(image)
    if isinstance(method, str) and method == "dcp":
        return estimate_airlight_dcp(image)
    if isinstance(method, AirlightEstimate):
        return method
    return AirlightEstimate(value=parse_airlight(method), method="given")
