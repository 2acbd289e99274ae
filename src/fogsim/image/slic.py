r"""SLIC superpixels with the exact rules of Achanta's ``slicmex.c`` (as Foggy Cityscapes uses it).

Algorithm (Achanta et al., "SLIC Superpixels Compared to State-of-the-Art Superpixel Methods",
IEEE TPAMI 34(11), 2012; the MEX's behaviour as described in
docs/reference_algorithms.md#slic-superpixels, implemented from that description):

1. **Lab** of the uint8 image with the MEX's own conversion: ``c = v/255``, sRGB linearisation,
   XYZ with the 7-digit matrix, division by the white (0.950456, 1, 1.088754) and the CIE
   ``f`` with threshold 0.008856 and slope 903.3 (:func:`slic_lab`).
2. **Grid seeds**: ``STEP = int(sqrt(N/K) + 0.5)``; ``xs = int(0.5 + W/STEP)`` strips (one fewer
   if they overflow), the remainder ``xerr`` spread as ``trunc(x*xerr/xs)``; seed
   ``(x*STEP + STEP//2 + trunc(x*xerr/xs), ...)``, rows outer, columns inner. No gradient
   perturbation. Each centre is (L, a, b, x, y) of its seed pixel.
3. **10 k-means iterations**: best distance reset to +inf, labels *not* reset; each cluster in
   order visits ``[max(0, trunc(c - STEP)), min(size, trunc(c + STEP)))`` in x and y, with
   ``D = dL^2 + da^2 + db^2 + (dx^2 + dy^2) / (STEP/m)^2`` and a strict ``D < best`` (ties keep the
   earlier cluster). Centres become the means of their pixels, accumulated in row-major order;
   an empty cluster's centre is (0, 0, 0, 0, 0).
4. **Connectivity** (4-neighbourhood): row-major scan; each pixel not yet relabelled starts a
   component whose candidate label ``adj`` is the new label of the last relabelled neighbour in the
   order left, up, right, down (or the previous ``adj``, initially 0); the component is flood
   filled over equal k-means labels; if its size is ``<= (N // K) >> 2`` it takes ``adj`` and no
   new label is used. Labels are 0..K-1 in order of creation.

Both loops are numba kernels (a Python loop over the clusters takes about 17 s per 2048x1024
frame). Unlike the MEX there is no fixed-size component buffer
(docs/reference_algorithms.md#quirks-kept-and-physical-options item 12).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from fogsim.errors import FogsimInputError

__all__ = ["slic_achanta", "slic_lab", "slic_grid_seeds"]


@numba.njit(cache=True)
def _srgb_lut():  # pragma: no cover - numba
    lut = np.empty(256, dtype=np.float64)
    for i in range(256):
        v = i / 255.0
        if v <= 0.04045:
            lut[i] = v / 12.92
        else:
            lut[i] = ((v + 0.055) / 1.055) ** 2.4
    return lut


@numba.njit(cache=True)
def _slic_lab_kernel(img):  # pragma: no cover - numba
    h, w = img.shape[0], img.shape[1]
    lut = _srgb_lut()
    out = np.empty((3, h, w), dtype=np.float64)
    third = 1.0 / 3.0
    for yy in range(h):
        for xx in range(w):
            r = lut[img[yy, xx, 0]]
            g = lut[img[yy, xx, 1]]
            b = lut[img[yy, xx, 2]]
            X = r * 0.4124564 + g * 0.3575761 + b * 0.1804375
            Y = r * 0.2126729 + g * 0.7151522 + b * 0.0721750
            Z = r * 0.0193339 + g * 0.1191920 + b * 0.9503041
            xr = X / 0.950456
            yr = Y / 1.0
            zr = Z / 1.088754
            if xr > 0.008856:
                fx = xr ** third
            else:
                fx = (903.3 * xr + 16.0) / 116.0
            if yr > 0.008856:
                fy = yr ** third
            else:
                fy = (903.3 * yr + 16.0) / 116.0
            if zr > 0.008856:
                fz = zr ** third
            else:
                fz = (903.3 * zr + 16.0) / 116.0
            out[0, yy, xx] = 116.0 * fy - 16.0
            out[1, yy, xx] = 500.0 * (fx - fy)
            out[2, yy, xx] = 200.0 * (fy - fz)
    return out


def slic_lab(image_u8: np.ndarray) -> np.ndarray:
    """CIELAB of a uint8 RGB image with the SLIC MEX's own constants.

    As in docs/reference_algorithms.md#slic-superpixels, step 1.

    Parameters
    ----------
    image_u8 : ndarray (H, W, 3) uint8
        sRGB-encoded image.

    Returns
    -------
    lab : ndarray (3, H, W) float64
        L, a, b planes.
    """
    img = _check_image(image_u8, "image")
    return _slic_lab_kernel(img)


def _strips(size: int, step: int) -> tuple[int, int]:
    n = int(0.5 + size / step)
    err = size - step * n
    if err < 0:
        n -= 1
        err = size - step * n
    return n, err


def slic_grid_seeds(height: int, width: int, n_segments: int) -> tuple[int, np.ndarray, np.ndarray]:
    """Regular SLIC seeds of the MEX (docs/reference_algorithms.md#slic-superpixels step 2).

    Returns
    -------
    step : int
        Grid interval ``int(sqrt(N/K) + 0.5)``.
    seed_x, seed_y : ndarray of int64
        0-based seed columns and rows, rows outer and columns inner.
    """
    step = int(math.sqrt(height * width / n_segments) + 0.5)
    if step < 1:
        raise FogsimInputError(f"n_segments={n_segments}: too many for a {width}x{height} image")
    xs, xerr = _strips(width, step)
    ys, yerr = _strips(height, step)
    if xs < 1 or ys < 1:
        raise FogsimInputError(f"n_segments={n_segments}: too few for a {width}x{height} image")
    sx = np.empty(xs * ys, dtype=np.int64)
    sy = np.empty(xs * ys, dtype=np.int64)
    half = step // 2
    n = 0
    for y in range(ys):
        for x in range(xs):
            sx[n] = x * step + half + (x * xerr) // xs
            sy[n] = y * step + half + (y * yerr) // ys
            n += 1
    return step, sx, sy


@numba.njit(cache=True)
def _kmeans_kernel(lab, cl, ca, cb, cx, cy, step, weight, n_iter):  # pragma: no cover - numba
    h, w = lab.shape[1], lab.shape[2]
    k = cl.shape[0]
    labels = np.full((h, w), -1, dtype=np.int32)
    dist = np.empty((h, w), dtype=np.float64)
    L = lab[0]
    A = lab[1]
    B = lab[2]
    for _ in range(n_iter):
        dist[:, :] = np.inf
        for n in range(k):
            y1 = max(0, int(cy[n] - step))
            y2 = min(h, int(cy[n] + step))
            x1 = max(0, int(cx[n] - step))
            x2 = min(w, int(cx[n] + step))
            kl = cl[n]
            ka = ca[n]
            kb = cb[n]
            kx = cx[n]
            ky = cy[n]
            nn = np.int32(n)
            for yy in range(y1, y2):
                dy = yy - ky
                dy2 = dy * dy
                Lr = L[yy]
                Ar = A[yy]
                Br = B[yy]
                dr = dist[yy]
                lr = labels[yy]
                for xx in range(x1, x2):
                    dx = xx - kx
                    sp = (dx * dx + dy2) * weight
                    old = dr[xx]
                    # exact shortcut: D = colour + sp >= sp in floating point too, so sp >= best
                    # cannot give the strict improvement D < best
                    if sp >= old:
                        continue
                    dl = Lr[xx] - kl
                    da = Ar[xx] - ka
                    db = Br[xx] - kb
                    d = dl * dl + da * da + db * db
                    d = d + sp
                    if d < old:  # strict: ties keep the earlier cluster
                        dr[xx] = d
                        lr[xx] = nn
        # (allocated here rather than hoisted: measurably faster inner loop with numba 0.6x)
        sl = np.zeros(k)
        sa = np.zeros(k)
        sb = np.zeros(k)
        sxx = np.zeros(k)
        syy = np.zeros(k)
        cnt = np.zeros(k, dtype=np.int64)
        for yy in range(h):
            for xx in range(w):
                n = labels[yy, xx]
                if n < 0:
                    continue
                sl[n] += L[yy, xx]
                sa[n] += A[yy, xx]
                sb[n] += B[yy, xx]
                sxx[n] += xx
                syy[n] += yy
                cnt[n] += 1
        for n in range(k):
            c = cnt[n] if cnt[n] > 0 else 1
            cl[n] = sl[n] / c
            ca[n] = sa[n] / c
            cb[n] = sb[n] / c
            cx[n] = sxx[n] / c
            cy[n] = syy[n] / c
    return labels


@numba.njit(cache=True)
def _connectivity_kernel(labels, min_size):  # pragma: no cover - numba
    h, w = labels.shape
    n_px = h * w
    flat = labels.ravel()
    new = np.full(n_px, -1, dtype=np.int64)
    queue = np.empty(n_px, dtype=np.int64)
    dxs = (-1, 0, 1, 0)
    dys = (0, -1, 0, 1)
    label = 0
    adj = 0
    for start in range(n_px):
        if new[start] >= 0:
            continue
        sy0 = start // w
        sx0 = start - sy0 * w
        new[start] = label
        for t in range(4):
            nx = sx0 + dxs[t]
            ny = sy0 + dys[t]
            if 0 <= nx < w and 0 <= ny < h:
                ni = ny * w + nx
                if new[ni] >= 0:
                    adj = new[ni]
        own = flat[start]
        queue[0] = start
        count = 1
        c = 0
        while c < count:
            p = queue[c]
            py = p // w
            px = p - py * w
            for t in range(4):
                nx = px + dxs[t]
                ny = py + dys[t]
                if 0 <= nx < w and 0 <= ny < h:
                    ni = ny * w + nx
                    if new[ni] < 0 and flat[ni] == own:
                        new[ni] = label
                        queue[count] = ni
                        count += 1
            c += 1
        if count <= min_size:
            for c in range(count):
                new[queue[c]] = adj
        else:
            label += 1
    return new.reshape(h, w), label


def _check_image(image_u8: np.ndarray, name: str) -> np.ndarray:
    img = np.asarray(image_u8)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise FogsimInputError(f"{name}: expected an (H, W, 3) uint8 RGB image, got {img.dtype} {img.shape}")
    if img.shape[0] < 2 or img.shape[1] < 2:
        raise FogsimInputError(f"{name}: image of shape {img.shape} is too small for superpixels")
    return np.ascontiguousarray(img)


def slic_achanta(image_u8: np.ndarray, n_segments: int = 2048, compactness: float = 10.0,
                 *, n_iter: int = 10) -> np.ndarray:
    """SLIC superpixel labels exactly as Achanta's ``slicmex.c`` computes them.

    See the module docstring for the algorithm (Achanta et al., TPAMI 2012;
    docs/reference_algorithms.md#slic-superpixels). On the Cityscapes frame hamburg_000000_046078
    with the defaults this gives K = 2052 segments, identical to the compiled MEX.

    Parameters
    ----------
    image_u8 : ndarray (H, W, 3) uint8
        sRGB image (the MEX input).
    n_segments : int
        Requested number of superpixels K_req (Foggy Cityscapes: 2048).
    compactness : float
        Compactness m (Foggy Cityscapes: 10).
    n_iter : int
        k-means iterations (the MEX: 10).

    Returns
    -------
    labels : ndarray (H, W) int64
        Labels 0..K-1 in order of creation (the MATLAB caller adds 1); K = ``labels.max() + 1``.
    """
    img = _check_image(image_u8, "image")
    if isinstance(n_segments, bool) or not isinstance(n_segments, (int, np.integer)) or n_segments < 1:
        raise FogsimInputError(f"n_segments={n_segments!r}: expected an integer >= 1")
    if not (isinstance(compactness, (int, float, np.floating)) and math.isfinite(compactness)
            and compactness > 0):
        raise FogsimInputError(f"compactness={compactness!r}: expected a number > 0")
    if isinstance(n_iter, bool) or not isinstance(n_iter, (int, np.integer)) or n_iter < 1:
        raise FogsimInputError(f"n_iter={n_iter!r}: expected an integer >= 1")
    h, w = img.shape[:2]
    lab = _slic_lab_kernel(img)
    step, sx, sy = slic_grid_seeds(h, w, int(n_segments))
    cl = lab[0][sy, sx].copy()
    ca = lab[1][sy, sx].copy()
    cb = lab[2][sy, sx].copy()
    cx = sx.astype(np.float64)
    cy = sy.astype(np.float64)
    s_over_m = step / float(compactness)
    weight = 1.0 / (s_over_m * s_over_m)
    km = _kmeans_kernel(lab, cl, ca, cb, cx, cy, float(step), weight, int(n_iter))
    min_size = ((h * w) // int(n_segments)) >> 2
    labels, _ = _connectivity_kernel(km, min_size)
    return labels
