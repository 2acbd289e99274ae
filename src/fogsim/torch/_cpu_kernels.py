"""CPU kernels of the torch fast path (:class:`fogsim.torch.FogTransform` on CPU tensors).

Channel-first uint8 fog from a (H, W) ray distance in one pass: t = exp(-beta d) and the
composition I = t R + (1 - t) L (``docs/physics.md#atmospheric-scattering-model-koschmieder``) without materialising t, releasing the GIL
so the images of a batch run on parallel threads. This is the torch path's twin of the image
plan's fused kernel (:mod:`fogsim.image._fused`); ``tests/torch`` check it against
:func:`fogsim.image.fog_image` pixel for pixel. Imports numpy and numba only.
"""

from __future__ import annotations

import ctypes
import threading

import numba
import numpy as np

from fogsim.image.compose import _BOUNDS, _LUT, _START, _UNIT, _round_u8, normalize_mode
from fogsim.physics.color import srgb_to_linear


@numba.njit(cache=True, nogil=True, inline="always")
def _t_rows(dist, y, beta3, grey, trow, stats):  # pragma: no cover - numba
    """t = exp(-beta_c d) of image row y into trow (1 or 3, W): one exp per pixel for grey fog.
    Also accumulates stats = (NaN count, min, largest finite value, zero count) of the distances."""
    W = dist.shape[1]
    for x in range(W):
        d = np.float64(dist[y, x])
        if d != d:
            stats[0] += 1.0
        else:
            if d == 0.0:
                stats[3] += 1.0
            if d < stats[1]:
                stats[1] = d
            if d > stats[2] and d != np.inf:
                stats[2] = d
    for c in range(1 if grey else 3):
        b = beta3[c]
        if b == 0.0:
            for x in range(W):
                trow[c, x] = 1.0
        else:
            for x in range(W):
                trow[c, x] = np.exp(-b * np.float64(dist[y, x]))


@numba.njit(cache=True, nogil=True)
def _fog_reference_u8_chw_dist(img, dist, beta3, L, unit, out):  # pragma: no cover - numba
    H, W = img.shape[1], img.shape[2]
    grey = beta3[0] == beta3[1] and beta3[1] == beta3[2]
    trow = np.empty((3, W))
    stats = np.array([0.0, np.inf, -np.inf, 0.0])
    for y in range(H):
        _t_rows(dist, y, beta3, grey, trow, stats)
        for c in range(3):
            tc = 0 if grey else c
            Lc = L[c]
            for x in range(W):
                t = trow[tc, x]
                out[c, y, x] = _round_u8(t * unit[img[c, y, x]] + (1.0 - t) * Lc)
    return out, stats


@numba.njit(cache=True, nogil=True)
def _fog_linear_u8_chw_dist(img, dist, beta3, L_lin, lut, bounds, start, out):  # pragma: no cover
    H, W = img.shape[1], img.shape[2]
    n = start.shape[0] - 1
    grey = beta3[0] == beta3[1] and beta3[1] == beta3[2]
    trow = np.empty((3, W))
    stats = np.array([0.0, np.inf, -np.inf, 0.0])
    for y in range(H):
        _t_rows(dist, y, beta3, grey, trow, stats)
        for c in range(3):
            tc = 0 if grey else c
            Lc = L_lin[c]
            for x in range(W):
                t = trow[tc, x]
                v = t * lut[img[c, y, x]] + (1.0 - t) * Lc
                if v <= 0.0:
                    out[c, y, x] = 0
                elif v >= 1.0:
                    out[c, y, x] = 255
                else:
                    k = start[int(v * n)]
                    while k < 255 and v >= bounds[k]:
                        k += 1
                    out[c, y, x] = np.uint8(k)
    return out, stats


def fog_chw_u8_from_distance(clear_chw: np.ndarray, distance_m: np.ndarray, beta_per_m,
                             airlight: np.ndarray, mode: str = "reference", *,
                             return_stats: bool = False, out: np.ndarray | None = None):
    """Channel-first uint8 fog from a (H, W) ray distance and a grey or (3,) extinction: the
    transmittance t = exp(-beta d) and the composition in one pass (no t map is materialised;
    one exp per pixel for grey fog). Releases the GIL, so images can run on parallel threads.
    With ``return_stats`` also returns (NaN count, min, largest finite value, zero count) of the
    distances, gathered in the same pass, for input validation. ``out``: a C-contiguous
    (3, H, W) uint8 buffer to write into (e.g. one image of the batch's output tensor)."""
    L = np.asarray(airlight, dtype=np.float64).reshape(3)
    b3 = np.broadcast_to(np.asarray(beta_per_m, dtype=np.float64).reshape(-1), (3,)).copy()
    img = np.ascontiguousarray(clear_chw)
    d = np.ascontiguousarray(distance_m)
    if out is None:
        out = np.empty(img.shape, np.uint8)
    if normalize_mode(mode) == "physical":
        out, stats = _fog_linear_u8_chw_dist(img, d, b3, srgb_to_linear(L), _LUT, _BOUNDS, _START, out)
    else:
        out, stats = _fog_reference_u8_chw_dist(img, d, b3, L, _UNIT, out)
    if return_stats:
        return out, (int(stats[0]), float(stats[1]), float(stats[2]), int(stats[3]))
    return out


@numba.njit(cache=True, nogil=True)
def scan_depth(d):  # pragma: no cover - numba
    """One pass over a float array: (number of NaN, minimum, largest finite value, any inf)."""
    nan = 0
    lo = np.inf
    hi = -np.inf
    inf = False
    for v in d.ravel():
        if v != v:
            nan += 1
        elif v == np.inf:
            inf = True
        else:
            if v < lo:
                lo = v
            if v > hi:
                hi = v
    return nan, lo, hi, inf


# -- float images (the forward of the float path when nothing is differentiated) ---------------
_TAB_CELLS = 8192


def _float_tables() -> tuple[np.ndarray, np.ndarray]:
    """Node tables for linear interpolation of the sRGB transfer functions: decode on c in
    [0, 1], encode on s = sqrt(l) in [0, 1] (smooth there; max interpolation error ~3e-8)."""
    from fogsim.physics.color import linear_to_srgb

    x = np.arange(_TAB_CELLS + 1, dtype=np.float64) / _TAB_CELLS
    return srgb_to_linear(x), linear_to_srgb(x * x)


_DEC, _ENC = _float_tables()


_FM = {"nsz", "arcp", "contract", "afn", "reassoc"}  # fast maths that keeps NaN/inf semantics


@numba.njit(cache=True, nogil=True, inline="always", fastmath=_FM)
def _interp(tab, x, n):  # pragma: no cover - numba
    u = x * n
    i = int(u)
    if i >= n:
        i = n - 1
    f = u - i
    a = np.float64(tab[i])
    return a + f * (np.float64(tab[i + 1]) - a)


@numba.njit(cache=True, nogil=True, inline="always")
def _dec_exact(c):  # pragma: no cover - numba
    return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4


@numba.njit(cache=True, nogil=True, inline="always")
def _enc_exact(v):  # pragma: no cover - numba
    return 12.92 * v if v <= 0.0031308 else 1.055 * v ** (1.0 / 2.4) - 0.055


@numba.njit(cache=True, nogil=True, inline="always")
def _dec_slope(c):  # pragma: no cover - numba
    return 1.0 / 12.92 if c <= 0.04045 else 2.4 / 1.055 * ((c + 0.055) / 1.055) ** 1.4


@numba.njit(cache=True, nogil=True, inline="always")
def _enc_slope(v):  # pragma: no cover - numba
    return 12.92 if v <= 0.0031308 else 1.055 / 2.4 * v ** (1.0 / 2.4 - 1.0)


@numba.njit(cache=True, nogil=True, fastmath=_FM)
def _fog_float_chw_dist(img, dist, beta3, L, linear, dec, enc, exact, out):  # pragma: no cover
    """Float (3, H, W) sRGB-encoded in [0, 1] -> foggy float of the same dtype, from a (H, W) ray
    distance: t = exp(-beta d), I = t R + (1 - t) L on sRGB values, or in linear light (decode,
    compose, encode). Also returns stats (NaN count, min, largest finite, zero count) of the
    distances and (min, max, non-finite count) of the image, gathered in the same pass."""
    H, W = img.shape[1], img.shape[2]
    n = dec.shape[0] - 1
    grey = beta3[0] == beta3[1] and beta3[1] == beta3[2]
    trow = np.empty((3, W))
    stats = np.array([0.0, np.inf, -np.inf, 0.0, np.inf, -np.inf, 0.0])
    Lv = np.empty(3)
    Ls = np.empty(3)
    for c in range(3):
        Ls[c] = min(max(L[c], 0.0), 1.0)
        Lv[c] = L[c]
        if linear:
            Lv[c] = _dec_exact(min(max(L[c], 0.0), 1.0)) if exact else \
                _interp(dec, min(max(L[c], 0.0), 1.0), n)
    for y in range(H):
        _t_rows(dist, y, beta3, grey, trow, stats)
        for c in range(3):
            tc = 0 if grey else c
            Lc = Lv[c]
            bad = 0.0
            mn = np.inf
            mx = -np.inf
            if linear:
                for x in range(W):
                    r = np.float64(img[c, y, x])
                    bad += (r - r) != 0.0  # NaN or inf
                    mn = min(mn, r)
                    mx = max(mx, r)
                    t = trow[tc, x]
                    if t == 1.0:  # no fog (beta 0, or 0 m): the value itself, bit for bit
                        out[c, y, x] = r
                    elif t == 0.0:  # sky: the airlight itself
                        out[c, y, x] = Ls[c]
                    elif exact:
                        v = t * _dec_exact(min(max(r, 0.0), 1.0)) + (1.0 - t) * Lc
                        out[c, y, x] = _enc_exact(min(max(v, 0.0), 1.0))
                    else:
                        v = t * _interp(dec, min(max(r, 0.0), 1.0), n) + (1.0 - t) * Lc
                        out[c, y, x] = _interp(enc, np.sqrt(min(max(v, 0.0), 1.0)), n)
            else:
                for x in range(W):
                    r = np.float64(img[c, y, x])
                    bad += (r - r) != 0.0
                    mn = min(mn, r)
                    mx = max(mx, r)
                    t = trow[tc, x]
                    if t == 1.0:  # no fog (beta 0, or 0 m): the value itself, bit for bit
                        out[c, y, x] = r
                    elif t == 0.0:  # sky: the airlight itself
                        out[c, y, x] = Lc
                    else:
                        out[c, y, x] = t * r + (1.0 - t) * Lc
            stats[4] = min(stats[4], mn)
            stats[5] = max(stats[5], mx)
            stats[6] += bad
    return out, stats


def fog_chw_float_from_distance(clear_chw: np.ndarray, distance_m: np.ndarray, beta_per_m,
                                airlight: np.ndarray, mode: str = "physical", *,
                                out: np.ndarray | None = None):
    """Float twin of :func:`fog_chw_u8_from_distance` (releases the GIL). Returns the foggy
    image and (NaN count, min, largest finite, zero count) of the distances and (min, max,
    non-finite count) of the image."""
    L = np.asarray(airlight, dtype=np.float64).reshape(3)
    b3 = np.broadcast_to(np.asarray(beta_per_m, dtype=np.float64).reshape(-1), (3,)).copy()
    img = np.ascontiguousarray(clear_chw)
    if out is None:
        out = np.empty_like(img)
    out, st = _fog_float_chw_dist(img, np.ascontiguousarray(distance_m), b3, L,
                                  normalize_mode(mode) == "physical", _DEC, _ENC,
                                  img.dtype == np.float64, out)
    return out, tuple(float(v) for v in st)


@numba.njit(cache=True, nogil=True)
def _fog_float_chw_backward(img, dist, beta3, L, linear, gout, need_img):  # pragma: no cover
    """Vector-Jacobian product of :func:`_fog_float_chw_dist` (exact transfer functions):
    gradients of sum(gout * out) in beta (3,), the airlight (3,) and, if need_img, the image."""
    H, W = img.shape[1], img.shape[2]
    gb = np.zeros(3)
    gL = np.zeros(3)
    gimg = np.zeros((3, H, W), img.dtype) if need_img else np.zeros((3, 0, 0), img.dtype)
    for c in range(3):
        b = beta3[c]
        Lc = min(max(L[c], 0.0), 1.0)
        Ll = _dec_exact(Lc)
        dLl = _dec_slope(Lc)
        sb = 0.0
        sL = 0.0
        for y in range(H):
            for x in range(W):
                g = np.float64(gout[c, y, x])
                if g == 0.0:
                    continue
                d = np.float64(dist[y, x])
                t = 1.0 if b == 0.0 else np.exp(-b * d)
                # dt/dbeta = -d t; sky (d = inf) and unknown (NaN) pixels give 0, also at
                # beta = 0 where t = 1 (-inf * 1 would make the sum NaN)
                dtdb = -d * t if (t > 0.0 and d < np.inf) else 0.0
                r = min(max(np.float64(img[c, y, x]), 0.0), 1.0)
                if linear:
                    Rl = _dec_exact(r)
                    v = t * Rl + (1.0 - t) * Ll
                    if v < 0.0 or v > 1.0:
                        continue
                    e = g * _enc_slope(v)
                    sb += e * dtdb * (Rl - Ll)
                    sL += e * (1.0 - t) * dLl
                    if need_img:
                        gimg[c, y, x] = e * t * _dec_slope(r)
                else:
                    sb += g * dtdb * (r - L[c])
                    sL += g * (1.0 - t)
                    if need_img:
                        gimg[c, y, x] = g * t
        gb[c] = sb
        gL[c] = sL
    return gb, gL, gimg


def fog_chw_float_backward(clear_chw, distance_m, beta3, airlight, mode, grad_out, need_img):
    """Gradients (beta (3,), airlight (3,), image or None) of ``sum(grad_out * fog)``."""
    gb, gL, gi = _fog_float_chw_backward(
        np.ascontiguousarray(clear_chw), np.ascontiguousarray(distance_m),
        np.ascontiguousarray(beta3, dtype=np.float64), np.asarray(airlight, dtype=np.float64),
        normalize_mode(mode) == "physical", np.ascontiguousarray(grad_out), bool(need_img))
    return gb, gL, (gi if need_img else None)


@numba.njit(cache=True, nogil=True, inline="always")
def _f32_key(b):  # pragma: no cover - numba
    """Order key of a float32 bit pattern in [0, 1]: the bits (monotone for non-negative
    floats); -0.0 and negatives -> 0, values above 1 clamped (such images are refused later)."""
    if b >= np.uint32(0x80000000):
        return np.uint32(0)
    return min(b, np.uint32(0x3F80FFFF))


@numba.njit(cache=True, nogil=True)
def _topk_colmajor_f32(dark, k):  # pragma: no cover - numba
    """Column-major indices of the first k pixels of a stable descending sort of a C-contiguous
    (H, W) float32 map in [0, 1], without sorting it: the k-th largest value from two 16-bit radix
    histograms of the bit patterns, the larger pixels sorted by (value, column-major index), then
    the first equal ones in column-major order (a column scan that stops once k are found)."""
    H, W = dark.shape
    bits = dark.reshape(-1).view(np.uint32)
    nb = 0x3F81
    # 4 interleaved histograms (bin-major): runs of equal values make no store-to-load chain
    h4 = np.zeros((nb, 4), np.int32)
    rmax = np.zeros(H, np.uint32)  # per-row largest key: later passes skip rows below the cut
    for y in range(H):
        mx = np.uint32(0)
        for x in range(W):
            kb = _f32_key(bits[y * W + x])
            mx = max(mx, kb)
            h4[kb >> 16, x & 3] += 1
        rmax[y] = mx
    h1 = h4.sum(axis=1)
    above = 0
    hi = nb - 1
    while above + h1[hi] < k:
        above += h1[hi]
        hi -= 1
    g4 = np.zeros((65536, 4), np.int32)
    for y in range(H):
        if (rmax[y] >> 16) < hi:
            continue
        for x in range(W):
            kb = _f32_key(bits[y * W + x])
            if (kb >> 16) == hi:
                g4[kb & 0xFFFF, x & 3] += 1
    h2 = g4.sum(axis=1)
    lo = 65535
    while above + h2[lo] < k:
        above += h2[lo]
        lo -= 1
    v = np.uint32((hi << 16) | lo)
    gt = np.empty(above, np.int64)
    j = 0
    if above > 0:
        for y in range(H):
            if rmax[y] <= v:
                continue
            for x in range(W):
                kb = _f32_key(bits[y * W + x])
                if kb > v:
                    # ascending key: larger value first, then the earlier column-major index
                    gt[j] = (np.int64(0xFFFFFFFF - kb) << 31) | np.int64(x * H + y)
                    j += 1
        gt.sort()
    out = np.empty(k, np.int64)
    for i in range(above):
        out[i] = gt[i] & ((np.int64(1) << 31) - 1)
    m = above
    for x in range(W):
        if m >= k:
            break
        for y in range(H):
            if _f32_key(bits[y * W + x]) == v:
                out[m] = x * H + y
                m += 1
                if m >= k:
                    break
    return out


def advise_huge_pages(array: np.ndarray) -> None:
    """Ask Linux for transparent huge pages on a large, freshly allocated buffer (``madvise
    MADV_HUGEPAGE``), before it is first written: a 200 MB float batch then faults in ~100 pages
    instead of ~50 000, which threads writing in parallel would otherwise take one by one.
    A no-op elsewhere or when refused."""
    if array.nbytes < (8 << 20) or not _MADVISE:
        return
    try:
        start = array.ctypes.data
        lo = (start + 4095) & ~4095
        hi = (start + array.nbytes) & ~4095
        if hi > lo:
            _MADVISE[0](ctypes.c_void_p(lo), ctypes.c_size_t(hi - lo), 14)  # MADV_HUGEPAGE
    except (OSError, ValueError, ctypes.ArgumentError):  # pragma: no cover - platform dependent
        return


def _load_madvise() -> list:
    import sys

    if not sys.platform.startswith("linux"):
        return []
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.madvise
        fn.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int]
        fn.restype = ctypes.c_int
        return [fn]
    except (OSError, AttributeError):  # pragma: no cover - platform dependent
        return []


_MADVISE = _load_madvise()
_SCRATCH = threading.local()


def _scratch(name: str, shape: tuple[int, ...], dtype) -> np.ndarray:
    """A per-thread work buffer reused between calls (no fresh pages to fault in per image)."""
    bufs = getattr(_SCRATCH, "bufs", None)
    if bufs is None:
        bufs = _SCRATCH.bufs = {}
    key = (name, shape, np.dtype(dtype).str)
    a = bufs.get(key)
    if a is None:
        if len(bufs) > 8:
            bufs.clear()
        a = bufs[key] = np.empty(shape, dtype)
    return a


@numba.njit(cache=True, nogil=True)
def _channel_min_chw(img, out):  # pragma: no cover - numba
    for y in range(img.shape[1]):
        for x in range(img.shape[2]):
            out[y, x] = min(min(img[0, y, x], img[1, y, x]), img[2, y, x])
    return out


def estimate_airlight_reference_float_chw(image_chw: np.ndarray, window: int = 15):
    """:func:`fogsim.image.estimate_airlight_reference` of a channel-first float image (3, H, W)
    (a CPU tensor's buffer): the same pixel, with no interleaving copy."""
    import cv2

    from fogsim.image.airlight import (
        AirlightEstimate,
        _top_k_stable_colmajor,
        reference_candidate_count,
    )
    from fogsim.physics.color import rgb_to_gray_matlab

    a = np.asarray(image_chw)
    h, w = a.shape[1], a.shape[2]
    planes = [np.ascontiguousarray(a[c]) for c in range(3)]
    if a.dtype in (np.float32, np.float64) and a.flags.c_contiguous:
        cmin = _channel_min_chw(a, _scratch("cmin", (h, w), a.dtype))
        dark = cv2.erode(cmin, np.ones((window, window), np.uint8),
                         dst=_scratch("dark", (h, w), a.dtype), borderType=cv2.BORDER_REPLICATE)
    else:
        cmin = cv2.min(cv2.min(planes[0], planes[1]), planes[2])
        dark = cv2.erode(cmin, np.ones((window, window), np.uint8), borderType=cv2.BORDER_REPLICATE)
    k = min(reference_candidate_count(h, w), h * w)
    if dark.dtype == np.float32 and h * w < 2 ** 31:
        cand = _topk_colmajor_f32(np.ascontiguousarray(dark), k)
    else:
        cand = _top_k_stable_colmajor(dark, k)
    rows, cols = cand % h, cand // h
    rgb = np.stack([p[rows, cols] for p in planes], axis=-1).astype(np.float64)
    grey = rgb_to_gray_matlab(rgb)
    med = np.median(grey)
    hit = np.flatnonzero(grey == med)
    j = int(hit[0]) if hit.size else int(np.argmin(np.abs(grey - med)))
    return AirlightEstimate(value=rgb[j].copy(), row=int(rows[j]), col=int(cols[j]), method="reference")
