r"""Colour guided filter (He, Sun, Tang, TPAMI 2013, eqs. 19-21) for transmittance refinement.

For a grey input :math:`p` and an RGB guide :math:`I`, per window :math:`\omega_k`:

.. math::
    a_k &= (\Sigma_k + \varepsilon U)^{-1}\left(\tfrac{1}{|\omega|}\sum_{i\in\omega_k} I_i p_i
           - \mu_k \bar p_k\right), \qquad b_k = \bar p_k - a_k^T \mu_k \\
    q_i &= \bar a_i^T I_i + \bar b_i

where :math:`\mu_k, \Sigma_k` are the mean and covariance of :math:`I` in the window.

Reference behaviour of Foggy Cityscapes (MATLAB ``imguidedfilter(t, R, 'NeighborhoodSize', 41,
'DegreeOfSmoothing', 1e-3)``, docs/reference_algorithms.md#guided-filter): window 41x41 (radius 20),
``eps = 1e-3`` added to the diagonal, box means over the *full* window with replicate padding
(every mean divides by 41^2 = 1681), and clipping to [0, 1] after filtering. He's own code divides
by the in-image pixel count instead; ``border="shrink"`` gives that behaviour.

Implementation: one fused, cache-friendly numba sweep with separable running box sums (13
channel sums in the first pass, 4 in the second, which trails the first by r rows through a ring
buffer), float64 throughout.
"""

from __future__ import annotations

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
