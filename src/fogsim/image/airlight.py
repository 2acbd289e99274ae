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

For uint8 images the reference estimator does not form the whole dark channel: the dark rows of a
band of ``window`` rows are bounded from above by the window minimum of one image row, so after
one band computed exactly (a lower bound of the k-th largest dark value) only the bands that can
still hold candidates are computed, in one fused pass each (channel minimum, 15-wide horizontal
and vertical minima by doubling spans, histogram); the pixel is the same as from
:func:`dark_channel` followed by the stable sort (see ``_reference_pixel_fused_u8``).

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
from fogsim.physics.checks import int_scalar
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
    if a.shape[0] < 1 or a.shape[1] < 1:
        raise FogsimInputError(f"{name}: empty (shape {a.shape}); expected at least 1x1 pixels")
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


def check_window(window: object, shape: tuple[int, ...]) -> int:
    """The dark-channel window as an int >= 1 (not ``bool``), clamped to ``2 max(H, W) + 1``: a
    window that wide already covers the whole image from every pixel (the border replicates
    in-image pixels only), so any wider one gives the same dark channel, at a cost growing with
    the window."""
    w = int_scalar(window, "window", lo=1, expected="an integer window size >= 1 (15 in the reference)")
    return min(w, 2 * max(int(shape[0]), int(shape[1])) + 1)


def dark_channel(image: np.ndarray, window: int = 15) -> np.ndarray:
    """Dark channel: per-channel ``window`` x ``window`` minimum, then the minimum over channels.

    Only in-image pixels count at the border (scipy ``minimum_filter`` with mode 'nearest').
    ``window`` is an int >= 1; one wider than ``2 max(H, W) + 1`` acts as that (the whole image).
    Returns an array of the input's dtype, shape (H, W).
    """
    import cv2

    a = _check_rgb(image)
    window = check_window(window, a.shape)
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


@numba.njit(cache=True, nogil=True)
def _window_min_row(src, W, w, a, scr, out):  # pragma: no cover - numba
    """out[x] = min(src[x - a], ..., src[x - a + w - 1]) over in-image positions (replicate
    padding, cv2.erode's BORDER_REPLICATE), by doubling spans: floor(log2 w) + 1 vectorised
    passes; scr: (>= floor(log2 w) + 1, W + w) uint8 scratch."""
    n = W + w - 1
    p0 = scr[0]  # the padded row
    for i in range(min(a, n)):
        p0[i] = src[0]
    m = min(W, n - a)
    d = p0[a:a + m]
    for i in range(m):
        d[i] = src[i]
    for i in range(a + W, n):
        p0[i] = src[W - 1]
    s = 1
    L = 0
    while 2 * s <= w:  # scr[L + 1][i] = min of the 2s values from i
        cur = scr[L]
        nxt = scr[L + 1]
        m = n - 2 * s + 1
        c2 = cur[s:s + m]
        for i in range(m):
            nxt[i] = min(cur[i], c2[i])
        L += 1
        s *= 2
    cur = scr[L]
    c2 = cur[w - s:w - s + W]
    for x in range(W):
        out[x] = min(cur[x], c2[x])


@numba.njit(cache=True, nogil=True)
def _hmin_row(hwc, flat, chw, y, W, w, a, cm, scr, out):  # pragma: no cover - numba
    """Channel minimum of image row y, then its horizontal window minimum, into out."""
    if hwc:
        f = flat[y]
        for x in range(W):
            cm[x] = min(min(f[3 * x], f[3 * x + 1]), f[3 * x + 2])
    else:
        p0 = chw[0, y]
        p1 = chw[1, y]
        p2 = chw[2, y]
        for x in range(W):
            cm[x] = min(min(p0[x], p1[x]), p2[x])
    _window_min_row(cm, W, w, a, scr, out)


@numba.njit(cache=True, nogil=True)
def _dark_rows(hwc, flat, chw, H, W, w, a, y0, y1, cm, scr, rb, sizes, offs, out, dark, rmax, kept, cmax,
               c4, floor, k):  # pragma: no cover - numba
    """Dark-channel rows y0 .. y1 - 1 (exact), counted into the histograms c4 and kept (in dark,
    with their maximum in rmax and the maxima of their 64-pixel chunks in cmax) when they hold a
    value >= floor; returns the raised floor.

    Vertical minimum by doubling spans over the replicate-padded row sequence t = y0 .. y1 + w - 2
    (image row clamp(t - a)): L_j[t] = min of the 2^j rows ending at t, kept in a ring of
    2^j + 1 rows (the last level J: of w - 2^J + 1 rows); dark row t - (w - 1) is
    min(L_J[t], L_J[t - (w - 2^J)]). floor: the largest value that k counted pixels reach, a lower
    bound of the k-th largest dark value v, so every pixel >= v is counted."""
    levels = sizes.shape[0]
    J = levels - 1
    sJ = 1 << J
    cge = 0  # number of counted pixels >= floor
    for u in range(floor, 256):
        cge += c4[u, 0] + c4[u, 1] + c4[u, 2] + c4[u, 3]
    for t in range(y0, y1 + w - 1):
        i = t - y0  # position in this run's sequence
        _hmin_row(hwc, flat, chw, min(max(t - a, 0), H - 1), W, w, a, cm, scr,
                  rb[offs[0] + i % sizes[0]])
        for j in range(1, levels):
            h = 1 << (j - 1)
            if i >= 2 * h - 1:
                ra = rb[offs[j - 1] + i % sizes[j - 1]]
                rc = rb[offs[j - 1] + (i - h) % sizes[j - 1]]
                rd = rb[offs[j] + i % sizes[j]]
                for x in range(W):
                    rd[x] = min(ra[x], rc[x])
        if i < w - 1:
            continue
        yo = t - (w - 1)
        ra = rb[offs[J] + i % sizes[J]]
        rc = rb[offs[J] + (i - (w - sJ)) % sizes[J]]
        m = np.uint8(0)
        for x in range(W):
            v = min(ra[x], rc[x])
            out[x] = v
            m = max(m, v)
        if m < floor:
            continue  # no value of this row can be among the k largest
        rmax[yo] = m
        kept[yo] = True
        drow = dark[yo]
        for x in range(W):
            drow[x] = out[x]
        fl = np.uint8(floor)
        nc = 0
        cr = cmax[yo]
        for ci in range(cr.shape[0]):
            x0 = ci * 64
            o = out[x0:min(x0 + 64, W)]
            cmx = np.uint8(0)
            for j in range(o.shape[0]):
                cmx = max(cmx, o[j])
            cr[ci] = cmx
            if cmx < fl:
                continue  # no value >= floor among these 64 pixels
            for j in range(o.shape[0]):
                v = o[j]
                if v >= fl:
                    c4[v, j & 3] += 1  # 4 interleaved histograms: no store-to-load chain
                    nc += 1
        # raise floor while k counted pixels are still above it (O(1) per step, <= 255 steps)
        cge += nc
        while floor < 255:
            cf = c4[floor, 0] + c4[floor, 1] + c4[floor, 2] + c4[floor, 3]
            if cge - cf < k:
                break
            cge -= cf
            floor += 1
    return floor


@numba.njit(cache=True, nogil=True)
def _reference_pixel_fused_u8(img, chw, hwc, window, k, w0, w1, w2):  # pragma: no cover - numba
    """Row, column of the reference airlight pixel of a uint8 image: img (H, W, 3) when hwc, else
    chw (3, H, W) (the other is an empty stand-in). The same pixel as dark_channel (cv2.erode of
    the channel minimum, replicate border) followed by _reference_pixel_u8, without a dark
    channel of the whole image:

    1. bands of `window` dark rows: every dark row of band b has image row s_b in its window, so
       the horizontal window minimum of that one row bounds the band from above (UB_b);
    2. the band of the largest bound, exactly: the k-th largest of its values is a lower bound
       floor0 of the k-th largest dark value v;
    3. the bands with UB_b >= floor0, exactly, in runs of consecutive bands (the other bands hold
       no value >= v): histogram of the values >= a rising floor, the rows that hold such values
       kept;
    4. as _reference_pixel_u8: v from the histogram, the candidates gathered from the kept rows,
       ordered by (value descending, column, row), the first whose grey value is their median."""
    if hwc:
        H, W = img.shape[0], img.shape[1]
    else:
        H, W = chw.shape[1], chw.shape[2]
    flat = img.reshape(img.shape[0], 3 * img.shape[1])
    w = window
    a = w // 2  # cv2's default anchor: the window covers x - a .. x - a + w - 1
    cm = np.empty(W, np.uint8)
    levels = 1
    while 2 ** levels <= w:
        levels += 1
    scr = np.empty((levels, W + w), np.uint8)
    J = levels - 1
    sJ = 1 << J
    sizes = np.empty(levels, np.int64)
    offs = np.empty(levels, np.int64)
    tot = 0
    for j in range(levels):
        sz = (1 << j) + 1 if j < J else w - sJ + 1
        sizes[j] = sz
        offs[j] = tot
        tot += sz
    rb = np.empty((tot, W), np.uint8)
    out = np.empty(W, np.uint8)
    dark = np.empty((H, W), np.uint8)  # only the kept rows are written
    rmax = np.zeros(H, np.int64)
    kept = np.zeros(H, np.bool_)
    cmax = np.empty((H, (W + 63) // 64), np.uint8)  # of the kept rows
    # 4 interleaved histograms (no store-to-load chain on runs of equal values), bin-major c4[v, j]
    c4 = np.zeros((256, 4), np.int64)
    nb = (H + w - 1) // w
    ub = np.empty(nb, np.int64)
    floor0 = 0
    if nb > 1:
        hb = np.empty(W, np.uint8)
        best = 0
        for bi in range(nb):
            _hmin_row(hwc, flat, chw, min(bi * w + w - 1 - a, H - 1), W, w, a, cm, scr, hb)
            m = np.uint8(0)
            for x in range(W):
                m = max(m, hb[x])
            ub[bi] = m
            if m > ub[best]:
                best = bi
        floor0 = _dark_rows(hwc, flat, chw, H, W, w, a, best * w, min(best * w + w, H), cm, scr, rb,
                            sizes, offs, out, dark, rmax, kept, cmax, c4, 0, k)
        kept[:] = False
        c4[:] = 0
    else:
        ub[0] = 255
    floor = floor0
    bi = 0
    while bi < nb:
        if ub[bi] < floor0:
            bi += 1
            continue
        bj = bi
        while bj + 1 < nb and ub[bj + 1] >= floor0:
            bj += 1
        floor = _dark_rows(hwc, flat, chw, H, W, w, a, bi * w, min(bj * w + w, H), cm, scr, rb, sizes,
                           offs, out, dark, rmax, kept, cmax, c4, floor, k)
        bi = bj + 1
    counts = c4[:, 0] + c4[:, 1] + c4[:, 2] + c4[:, 3]
    cum = 0
    v = 255
    while v > 0 and cum + counts[v] < k:
        cum += counts[v]
        v -= 1
    take = min(k - cum, counts[v])  # pixels of value v that make it in: the first, column-major
    vv = np.uint8(v)
    xlast = W  # the column of the last value-v pixel taken, and how many of its v-pixels
    rem = H + 1  # (all of them when every value-v pixel is taken)
    if take < counts[v]:
        colcount = np.zeros(W, np.int64)
        for y in range(H):
            if kept[y] and rmax[y] >= v:
                drow = dark[y]
                cr = cmax[y]
                for ci in range(cr.shape[0]):
                    if cr[ci] >= vv:
                        x0 = ci * 64
                        dd = drow[x0:min(x0 + 64, W)]
                        cc = colcount[x0:min(x0 + 64, W)]
                        for j in range(dd.shape[0]):
                            cc[j] += np.int64(dd[j] == vv)
        xlast = -1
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
    vals = np.empty(kk, np.int64)
    n = 0
    seen = 0
    for y in range(H):
        if not (kept[y] and rmax[y] >= v):
            continue  # rows not kept hold no value >= v
        drow = dark[y]
        cr = cmax[y]
        for ci in range(cr.shape[0]):
            if cr[ci] < vv:
                continue  # no candidate among these 64 pixels
            x0 = ci * 64
            dd = drow[x0:min(x0 + 64, W)]
            for j in range(dd.shape[0]):
                val = dd[j]
                if val < vv:
                    continue
                x = x0 + j
                if val == vv:
                    if x > xlast:
                        continue
                    if x == xlast:
                        seen += 1
                        if seen > rem:
                            continue
                ys[n] = y
                xs[n] = x
                vals[n] = val
                n += 1
    # order by (value descending, column, row) -- the stable sort over the column-major order:
    # gathered row by row, so two stable counting sorts (by column, then by value) give it
    # (the same order as argsort of the distinct keys (255 - value) * N + column * H + row)
    pos = np.zeros(W + 1, np.int64)
    for i in range(kk):
        pos[xs[i] + 1] += 1
    for x in range(W):
        pos[x + 1] += pos[x]
    by_col = np.empty(kk, np.int64)
    for i in range(kk):
        by_col[pos[xs[i]]] = i
        pos[xs[i]] += 1
    vpos = np.zeros(257, np.int64)
    for i in range(kk):
        vpos[256 - vals[i]] += 1
    for u in range(256):
        vpos[u + 1] += vpos[u]
    order = np.empty(kk, np.int64)
    for i in range(kk):
        jj = by_col[i]
        b = 255 - vals[jj]
        order[vpos[b]] = jj
        vpos[b] += 1
    rows = ys[order]
    cols = xs[order]
    grey = np.empty(kk)
    for j in range(kk):
        yy = rows[j]
        xx = cols[j]
        if hwc:
            rv = img[yy, xx, 0]
            gv = img[yy, xx, 1]
            bv = img[yy, xx, 2]
        else:
            rv = chw[0, yy, xx]
            gv = chw[1, yy, xx]
            bv = chw[2, yy, xx]
        grey[j] = (rv / 255.0) * w0 + (gv / 255.0) * w1 + (bv / 255.0) * w2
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


_NO_HWC = np.zeros((0, 0, 3), np.uint8)
_NO_CHW = np.zeros((3, 0, 0), np.uint8)


def _reference_estimate_fused(hwc: np.ndarray | None, chw: np.ndarray | None, window: int) -> AirlightEstimate:
    """The reference estimate of a C-contiguous uint8 image, (H, W, 3) or (3, H, W)."""
    wg = MATLAB_RGB2GRAY_WEIGHTS
    if hwc is not None:
        h, w = hwc.shape[:2]
        row, col = _reference_pixel_fused_u8(hwc, _NO_CHW, True, window, reference_candidate_count(h, w),
                                             wg[0], wg[1], wg[2])
        px = hwc[row, col]
    else:
        h, w = chw.shape[1:]
        row, col = _reference_pixel_fused_u8(_NO_HWC, chw, False, window, reference_candidate_count(h, w),
                                             wg[0], wg[1], wg[2])
        px = chw[:, row, col]
    value = np.array([px[0], px[1], px[2]], dtype=np.float64) / 255.0
    return AirlightEstimate(value=value, row=int(row), col=int(col), method="reference")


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
        Dark-channel window (15), >= 1; one wider than ``2 max(H, W) + 1`` acts as that (the
        whole image).
    """
    a = _check_rgb(image)
    h, w = a.shape[:2]
    window = check_window(window, a.shape)
    if a.dtype == np.uint8:
        # one fused pass: dark channel, histogram and candidates (same pixel as the path below)
        return _reference_estimate_fused(np.ascontiguousarray(a), None, window)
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
    tensor's buffer; the same pixel, without an interleaving copy (one fused pass)."""
    a = np.asarray(image_chw)
    if a.ndim != 3 or a.shape[0] != 3 or a.dtype != np.uint8:
        raise FogsimInputError(f"image: expected a (3, H, W) uint8 image, got {a.dtype} {a.shape}")
    if a.shape[1] < 1 or a.shape[2] < 1:
        raise FogsimInputError(f"image: empty (shape {a.shape}); expected at least 1x1 pixels")
    return _reference_estimate_fused(None, np.ascontiguousarray(a), check_window(window, a.shape[1:]))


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
