"""Frozen copy (do not edit) of fogsim.image.guided_filter and fogsim.image.airlight as of the
commit before the speed work, for the old-vs-new bit-identity test
(tests/image/test_refine_speed_equivalence.py) and bench/bench_refine.py."""

from __future__ import annotations

# ---- guided_filter.py (verbatim) ----

import numba
import numpy as np

from fogsim.errors import FogsimInputError


@numba.njit(cache=True, inline="always")
def _clamp(i: int, n: int) -> int:
    if i < 0:
        return 0
    if i >= n:
        return n - 1
    return i


@numba.njit(cache=True)
def _add_row_products(col, I, p, yy, sign):  # pragma: no cover - numba
    W = I.shape[1]
    for x in range(W):
        i0 = I[yy, x, 0]
        i1 = I[yy, x, 1]
        i2 = I[yy, x, 2]
        pv = p[yy, x]
        col[x, 0] += sign * i0
        col[x, 1] += sign * i1
        col[x, 2] += sign * i2
        col[x, 3] += sign * pv
        col[x, 4] += sign * (i0 * pv)
        col[x, 5] += sign * (i1 * pv)
        col[x, 6] += sign * (i2 * pv)
        col[x, 7] += sign * (i0 * i0)
        col[x, 8] += sign * (i0 * i1)
        col[x, 9] += sign * (i0 * i2)
        col[x, 10] += sign * (i1 * i1)
        col[x, 11] += sign * (i1 * i2)
        col[x, 12] += sign * (i2 * i2)


@numba.njit(cache=True)
def _add_row_ab(col, AB, yy, sign):  # pragma: no cover - numba
    W = AB.shape[1]
    for x in range(W):
        col[x, 0] += sign * AB[yy, x, 0]
        col[x, 1] += sign * AB[yy, x, 1]
        col[x, 2] += sign * AB[yy, x, 2]
        col[x, 3] += sign * AB[yy, x, 3]


@numba.njit(cache=True)
def _row_window_sums(col, r, out):  # pragma: no cover - numba
    """out[x, k] = sum over dx in [-r, r] of col[clamp(x + dx), k] (replicate border)."""
    W, K = col.shape
    acc = np.zeros(K)
    for dx in range(-r, r + 1):
        xx = _clamp(dx, W)
        for k in range(K):
            acc[k] += col[xx, k]
    for k in range(K):
        out[0, k] = acc[k]
    for x in range(1, W):
        xa = _clamp(x + r, W)
        xs = _clamp(x - r - 1, W)
        for k in range(K):
            acc[k] += col[xa, k] - col[xs, k]
            out[x, k] = acc[k]


@numba.njit(cache=True)
def _replace_row_products(col, I, p, y_add, y_sub):  # pragma: no cover - numba
    W = I.shape[1]
    for x in range(W):
        a0 = I[y_add, x, 0]
        a1 = I[y_add, x, 1]
        a2 = I[y_add, x, 2]
        ap = p[y_add, x]
        b0 = I[y_sub, x, 0]
        b1 = I[y_sub, x, 1]
        b2 = I[y_sub, x, 2]
        bp = p[y_sub, x]
        col[x, 0] += a0 - b0
        col[x, 1] += a1 - b1
        col[x, 2] += a2 - b2
        col[x, 3] += ap - bp
        col[x, 4] += a0 * ap - b0 * bp
        col[x, 5] += a1 * ap - b1 * bp
        col[x, 6] += a2 * ap - b2 * bp
        col[x, 7] += a0 * a0 - b0 * b0
        col[x, 8] += a0 * a1 - b0 * b1
        col[x, 9] += a0 * a2 - b0 * b2
        col[x, 10] += a1 * a1 - b1 * b1
        col[x, 11] += a1 * a2 - b1 * b2
        col[x, 12] += a2 * a2 - b2 * b2


@numba.njit(cache=True)
def _solve_row(S, inv_n, eps, ab):  # pragma: no cover - numba
    W = S.shape[0]
    for x in range(W):
        mu0 = S[x, 0] * inv_n
        mu1 = S[x, 1] * inv_n
        mu2 = S[x, 2] * inv_n
        mp = S[x, 3] * inv_n
        c0 = S[x, 4] * inv_n - mu0 * mp
        c1 = S[x, 5] * inv_n - mu1 * mp
        c2 = S[x, 6] * inv_n - mu2 * mp
        s00 = S[x, 7] * inv_n - mu0 * mu0 + eps
        s01 = S[x, 8] * inv_n - mu0 * mu1
        s02 = S[x, 9] * inv_n - mu0 * mu2
        s11 = S[x, 10] * inv_n - mu1 * mu1 + eps
        s12 = S[x, 11] * inv_n - mu1 * mu2
        s22 = S[x, 12] * inv_n - mu2 * mu2 + eps
        # inverse of the symmetric 3x3 matrix via its adjugate
        i00 = s11 * s22 - s12 * s12
        i01 = s02 * s12 - s01 * s22
        i02 = s01 * s12 - s02 * s11
        i11 = s00 * s22 - s02 * s02
        i12 = s01 * s02 - s00 * s12
        i22 = s00 * s11 - s01 * s01
        inv_det = 1.0 / (s00 * i00 + s01 * i01 + s02 * i02)
        a0 = (i00 * c0 + i01 * c1 + i02 * c2) * inv_det
        a1 = (i01 * c0 + i11 * c1 + i12 * c2) * inv_det
        a2 = (i02 * c0 + i12 * c1 + i22 * c2) * inv_det
        ab[x, 0] = a0
        ab[x, 1] = a1
        ab[x, 2] = a2
        ab[x, 3] = mp - (a0 * mu0 + a1 * mu1 + a2 * mu2)


@numba.njit(cache=True)
def _emit_row(ring, R, H, yo, r, first, col2, S2, I, inv_n, q):  # pragma: no cover - numba
    W = col2.shape[0]
    if first:
        for x in range(W):
            for k in range(4):
                col2[x, k] = 0.0
        for dy in range(-r, r + 1):
            slot = _clamp(yo + dy, H) % R
            for x in range(W):
                for k in range(4):
                    col2[x, k] += ring[slot, x, k]
    else:
        sa = _clamp(yo + r, H) % R
        ss = _clamp(yo - r - 1, H) % R
        for x in range(W):
            for k in range(4):
                col2[x, k] += ring[sa, x, k] - ring[ss, x, k]
    _row_window_sums(col2, r, S2)
    for x in range(W):
        q[yo, x] = ((S2[x, 0] * inv_n) * I[yo, x, 0] + (S2[x, 1] * inv_n) * I[yo, x, 1]
                    + (S2[x, 2] * inv_n) * I[yo, x, 2] + S2[x, 3] * inv_n)


@numba.njit(cache=True)
def _guided_filter_replicate(I, p, r, eps):  # pragma: no cover - numba
    # One sweep: the second box pass (over a, b) trails the first by r rows and reads a ring
    # buffer of 2r+2 rows of (a, b), so (a, b) never travel through main memory.
    H, W = p.shape
    inv_n = 1.0 / float((2 * r + 1) * (2 * r + 1))
    R = 2 * r + 2
    ring = np.empty((R, W, 4))
    col = np.zeros((W, 13))
    S = np.empty((W, 13))
    col2 = np.zeros((W, 4))
    S2 = np.empty((W, 4))
    q = np.empty((H, W))
    for dy in range(-r, r + 1):
        _add_row_products(col, I, p, _clamp(dy, H), 1.0)
    emitted = 0
    for y in range(H):
        if y > 0:
            _replace_row_products(col, I, p, _clamp(y + r, H), _clamp(y - r - 1, H))
        _row_window_sums(col, r, S)
        _solve_row(S, inv_n, eps, ring[y % R])
        yo = y - r
        if yo >= 0:
            _emit_row(ring, R, H, yo, r, emitted == 0, col2, S2, I, inv_n, q)
            emitted += 1
    for yo in range(max(0, H - r), H):
        _emit_row(ring, R, H, yo, r, emitted == 0, col2, S2, I, inv_n, q)
        emitted += 1
    return q


@numba.njit(cache=True)
def _u8_to_unit(img):  # pragma: no cover - numba
    # v / 255.0, the same values as numpy's img.astype(float64) / 255, in one pass
    H, W, C = img.shape
    lut = np.empty(256)
    for v in range(256):
        lut[v] = v / 255.0
    out = np.empty((H, W, C))
    for y in range(H):
        for x in range(W):
            for c in range(C):
                out[y, x, c] = lut[img[y, x, c]]
    return out


def _box_mean_shrink(a: np.ndarray, r: int) -> np.ndarray:
    import cv2

    k = (2 * r + 1, 2 * r + 1)
    num = cv2.boxFilter(a, -1, k, normalize=False, borderType=cv2.BORDER_CONSTANT)
    ones = np.ones(a.shape[:2], dtype=np.float64)
    den = cv2.boxFilter(ones, -1, k, normalize=False, borderType=cv2.BORDER_CONSTANT)
    return num / (den if a.ndim == 2 else den[..., None])


def _guided_filter_shrink(I: np.ndarray, p: np.ndarray, r: int, eps: float) -> np.ndarray:
    mean = lambda a: _box_mean_shrink(np.ascontiguousarray(a), r)  # noqa: E731
    mu = mean(I)
    mp = mean(p)
    cov = mean(I * p[..., None]) - mu * mp[..., None]
    sig = np.empty(p.shape + (3, 3))
    for i in range(3):
        for j in range(i, 3):
            v = mean(I[..., i] * I[..., j]) - mu[..., i] * mu[..., j]
            sig[..., i, j] = sig[..., j, i] = v
    sig += eps * np.eye(3)
    a = np.linalg.solve(sig, cov[..., None])[..., 0]
    b = mp - np.einsum("...c,...c->...", a, mu)
    return np.einsum("...c,...c->...", mean(a), I) + mean(b)


def guided_filter(p: np.ndarray, guide: np.ndarray, *, radius: int = 20, eps: float = 1e-3,
                  border: str = "replicate", clip: bool = True) -> np.ndarray:
    """Colour guided filter of a grey map ``p`` guided by an RGB image.

    Parameters
    ----------
    p : ndarray (H, W)
        Map to filter, e.g. the transmittance t0 = exp(-beta d).
    guide : ndarray (H, W, 3)
        Guide image; uint8 is scaled by 1/255 (as MATLAB ``im2double``), floats are used as given.
    radius : int
        Window radius r; the window is (2r+1)^2 (the reference uses 41x41, r = 20).
    eps : float
        Regulariser added to the guide covariance diagonal (1e-3 in the reference).
    border : {"replicate", "shrink"}
        ``replicate``: replicate-padded full-window means (MATLAB ``imguidedfilter``, the
        reference). ``shrink``: means over in-image pixels only (He et al.'s code).
    clip : bool
        Clip the result to [0, 1] (the reference clips after filtering).

    Returns
    -------
    q : ndarray (H, W) float64

    References
    ----------
    .. [1] K. He, J. Sun, X. Tang, "Guided Image Filtering", TPAMI 35(6), 2013.
    """
    p = np.asarray(p)
    g = np.asarray(guide)
    if p.ndim != 2:
        raise FogsimInputError(f"guided_filter: input must be (H, W), got shape {p.shape}")
    if g.shape != p.shape + (3,):
        raise FogsimInputError(f"guided_filter: guide must be (H, W, 3) = {p.shape + (3,)}, "
                               f"got {g.shape}")
    if radius < 1:
        raise FogsimInputError(f"radius={radius}: expected >= 1")
    if not eps > 0:
        raise FogsimInputError(f"eps={eps}: expected > 0")
    I = _u8_to_unit(np.ascontiguousarray(g)) if g.dtype == np.uint8 else np.ascontiguousarray(g, np.float64)
    pf = np.ascontiguousarray(p, dtype=np.float64)
    if not np.isfinite(pf).all():
        raise FogsimInputError("guided_filter: input contains NaN or inf")
    if border == "replicate":
        q = _guided_filter_replicate(np.ascontiguousarray(I), pf, int(radius), float(eps))
    elif border == "shrink":
        q = _guided_filter_shrink(I, pf, int(radius), float(eps))
    else:
        raise FogsimInputError(f"border={border!r}: expected 'replicate' or 'shrink'")
    if clip:
        np.clip(q, 0.0, 1.0, out=q)
    return q

# ---- airlight.py (verbatim) ----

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
