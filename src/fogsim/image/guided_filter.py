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

Implementation (``border="replicate"``): one numba sweep over the rows with separable running box
sums, float64 throughout -- 13 channel sums in the first pass, 4 in the second, which trails the
first by r rows through a ring buffer of (a, b) rows. Every sum is formed in one fixed order
(column sums updated row by row as ``col += new - old``, then running sums along x as
``acc = acc + (col[x + r] - col[x - r - 1])``), the same order as the earlier array-of-structures
version, so results are bit-for-bit those of that version. The data are kept as structure of arrays
(one row of W values per channel) so that the per-pixel loops (column sums, the 3x3 solve, the
output) vectorise; the running sums along x, a serial chain per channel, run for all channels at
once. Rows are laid out with a pitch of 320 bytes modulo 4 KiB (no two channel rows share an L1
set at the same x), the uint8 guide is converted (v / 255) one row at a time into a 3-row cache
(each row twice, not a float copy of the whole image), and the clip to [0, 1] and the finiteness
check of p are fused into the sweep.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from fogsim.errors import FogsimInputError
from fogsim.physics.checks import int_scalar, real_scalar

# error_model="numpy": no zero-divisor branch in 1 / det (it kept the solve from vectorising);
# a zero determinant is counted instead and raised as before (ZeroDivisionError)
_NJ = {"cache": True, "nogil": True, "error_model": "numpy"}


@numba.njit(cache=True, inline="always")
def _clamp(i: int, n: int) -> int:
    if i < 0:
        return 0
    if i >= n:
        return n - 1
    return i


def _pitch(W: int) -> int:
    """Row pitch (float64 elements) >= W with pitch * 8 = 320 mod 4096 (and 64-byte multiple)."""
    return ((W - 40 + 511) // 512) * 512 + 40 if W > 40 else 40


@numba.njit(**_NJ)
def _aligned(n):  # pragma: no cover - numba
    """An uninitialised float64 array of n elements starting on a 64-byte boundary."""
    buf = np.empty(n + 8)
    o = ((64 - buf.ctypes.data % 64) % 64) // 8
    return buf[o:o + n]


@numba.njit(**_NJ)
def _guide_row(Gu, Gf, y, W, is_u8, lut, out):  # pragma: no cover - numba
    """Row y of the (H, W, 3) guide as 3 float64 rows out[c, :W]: of the uint8 guide Gu (v / 255
    from a table) when is_u8, else of the float64 guide Gf (the other one is an empty stand-in)."""
    o0 = out[0]
    o1 = out[1]
    o2 = out[2]
    if is_u8:
        g = Gu[y]
        for x in range(W):
            o0[x] = lut[g[x, 0]]
            o1[x] = lut[g[x, 1]]
            o2[x] = lut[g[x, 2]]
    else:
        g = Gf[y]
        for x in range(W):
            o0[x] = g[x, 0]
            o1[x] = g[x, 1]
            o2[x] = g[x, 2]


@numba.njit(**_NJ)
def _get_guide(Gu, Gf, yy, W, is_u8, lut, gbuf, tags, stamp, step, keep):  # pragma: no cover - numba
    """Index of the buffer of gbuf (3 buffers) that holds guide row yy, converting the row into
    the least recently used buffer other than `keep` when none does."""
    for i in range(3):
        if tags[i] == yy:
            stamp[i] = step
            return i
    best = -1
    for i in range(3):
        if i != keep and (best < 0 or stamp[i] < stamp[best]):
            best = i
    _guide_row(Gu, Gf, yy, W, is_u8, lut, gbuf[best])
    tags[best] = yy
    stamp[best] = step
    return best


@numba.njit(**_NJ)
def _count_nonfinite(row, W):  # pragma: no cover - numba
    n = 0
    for x in range(W):
        v = row[x]
        n += (v - v) != 0.0  # NaN for inf and NaN
    return n


@numba.njit(**_NJ)
def _add_row_products(col, g, pr, W):  # pragma: no cover - numba
    """col[k, x] += 1.0 * v_k(x) for the 13 channels I0, I1, I2, p, I0 p, I1 p, I2 p, I0 I0,
    I0 I1, I0 I2, I1 I1, I1 I2, I2 I2 of one row (guide rows g, input row pr)."""
    g0 = g[0]
    g1 = g[1]
    g2 = g[2]
    c = col[0]
    for x in range(W):
        c[x] += 1.0 * g0[x]
    c = col[1]
    for x in range(W):
        c[x] += 1.0 * g1[x]
    c = col[2]
    for x in range(W):
        c[x] += 1.0 * g2[x]
    c = col[3]
    for x in range(W):
        c[x] += 1.0 * pr[x]
    c = col[4]
    for x in range(W):
        c[x] += 1.0 * (g0[x] * pr[x])
    c = col[5]
    for x in range(W):
        c[x] += 1.0 * (g1[x] * pr[x])
    c = col[6]
    for x in range(W):
        c[x] += 1.0 * (g2[x] * pr[x])
    c = col[7]
    for x in range(W):
        c[x] += 1.0 * (g0[x] * g0[x])
    c = col[8]
    for x in range(W):
        c[x] += 1.0 * (g0[x] * g1[x])
    c = col[9]
    for x in range(W):
        c[x] += 1.0 * (g0[x] * g2[x])
    c = col[10]
    for x in range(W):
        c[x] += 1.0 * (g1[x] * g1[x])
    c = col[11]
    for x in range(W):
        c[x] += 1.0 * (g1[x] * g2[x])
    c = col[12]
    for x in range(W):
        c[x] += 1.0 * (g2[x] * g2[x])


@numba.njit(**_NJ)
def _replace_row_products(col, ga, pa, gb, pb, W):  # pragma: no cover - numba
    """col[k, x] += v_k(row a) - v_k(row b): the column sums move down one row."""
    a0 = ga[0]
    a1 = ga[1]
    a2 = ga[2]
    b0 = gb[0]
    b1 = gb[1]
    b2 = gb[2]
    c = col[0]
    for x in range(W):
        c[x] += a0[x] - b0[x]
    c = col[1]
    for x in range(W):
        c[x] += a1[x] - b1[x]
    c = col[2]
    for x in range(W):
        c[x] += a2[x] - b2[x]
    c = col[3]
    for x in range(W):
        c[x] += pa[x] - pb[x]
    c = col[4]
    for x in range(W):
        c[x] += a0[x] * pa[x] - b0[x] * pb[x]
    c = col[5]
    for x in range(W):
        c[x] += a1[x] * pa[x] - b1[x] * pb[x]
    c = col[6]
    for x in range(W):
        c[x] += a2[x] * pa[x] - b2[x] * pb[x]
    c = col[7]
    for x in range(W):
        c[x] += a0[x] * a0[x] - b0[x] * b0[x]
    c = col[8]
    for x in range(W):
        c[x] += a0[x] * a1[x] - b0[x] * b1[x]
    c = col[9]
    for x in range(W):
        c[x] += a0[x] * a2[x] - b0[x] * b2[x]
    c = col[10]
    for x in range(W):
        c[x] += a1[x] * a1[x] - b1[x] * b1[x]
    c = col[11]
    for x in range(W):
        c[x] += a1[x] * a2[x] - b1[x] * b2[x]
    c = col[12]
    for x in range(W):
        c[x] += a2[x] * a2[x] - b2[x] * b2[x]


@numba.njit(**_NJ)
def _window_increments(c, W, r, s):  # pragma: no cover - numba
    """s[0] = the window sum at x = 0, 0.0 + c[clamp(-r)] + ... + c[clamp(r)] (in that order);
    s[x] = c[clamp(x + r)] - c[clamp(x - r - 1)] for x >= 1 (replicate border)."""
    acc = 0.0
    for dx in range(-r, r + 1):
        acc += c[_clamp(dx, W)]
    s[0] = acc
    lo = min(r + 1, W)  # x < lo: x - r - 1 < 0
    hi = max(W - r, lo)  # x >= hi: x + r >= W
    for x in range(1, lo):
        s[x] = c[_clamp(x + r, W)] - c[0]
    ca = c[lo + r:hi + r]  # offset views: non-negative indices, so the loop vectorises
    cs = c[lo - r - 1:hi - r - 1]
    sd = s[lo:hi]
    for j in range(hi - lo):
        sd[j] = ca[j] - cs[j]
    for x in range(max(hi, 1), W):
        s[x] = c[W - 1] - c[_clamp(x - r - 1, W)]


@numba.njit(**_NJ)
def _running13(S, W):  # pragma: no cover - numba
    """In place, per row k: S[k, x] = S[k, x - 1] + S[k, x] for x = 1, 2, ... (13 rows at once)."""
    s0 = S[0]
    s1 = S[1]
    s2 = S[2]
    s3 = S[3]
    s4 = S[4]
    s5 = S[5]
    s6 = S[6]
    s7 = S[7]
    s8 = S[8]
    s9 = S[9]
    s10 = S[10]
    s11 = S[11]
    s12 = S[12]
    a0 = s0[0]
    a1 = s1[0]
    a2 = s2[0]
    a3 = s3[0]
    a4 = s4[0]
    a5 = s5[0]
    a6 = s6[0]
    a7 = s7[0]
    a8 = s8[0]
    a9 = s9[0]
    a10 = s10[0]
    a11 = s11[0]
    a12 = s12[0]
    x = 1
    # two steps per iteration, the stores of each row paired (one cache line: 2 stores per
    # cycle instead of 1); every sum is still acc = acc + increment, in x order
    while x + 2 <= W:
        d0 = s0[x]
        d1 = s1[x]
        d2 = s2[x]
        d3 = s3[x]
        d4 = s4[x]
        d5 = s5[x]
        d6 = s6[x]
        d7 = s7[x]
        d8 = s8[x]
        d9 = s9[x]
        d10 = s10[x]
        d11 = s11[x]
        d12 = s12[x]
        f0 = s0[x + 1]
        f1 = s1[x + 1]
        f2 = s2[x + 1]
        f3 = s3[x + 1]
        f4 = s4[x + 1]
        f5 = s5[x + 1]
        f6 = s6[x + 1]
        f7 = s7[x + 1]
        f8 = s8[x + 1]
        f9 = s9[x + 1]
        f10 = s10[x + 1]
        f11 = s11[x + 1]
        f12 = s12[x + 1]
        a0 += d0
        e0 = a0
        a1 += d1
        e1 = a1
        a2 += d2
        e2 = a2
        a3 += d3
        e3 = a3
        a4 += d4
        e4 = a4
        a5 += d5
        e5 = a5
        a6 += d6
        e6 = a6
        a7 += d7
        e7 = a7
        a8 += d8
        e8 = a8
        a9 += d9
        e9 = a9
        a10 += d10
        e10 = a10
        a11 += d11
        e11 = a11
        a12 += d12
        e12 = a12
        a0 += f0
        a1 += f1
        a2 += f2
        a3 += f3
        a4 += f4
        a5 += f5
        a6 += f6
        a7 += f7
        a8 += f8
        a9 += f9
        a10 += f10
        a11 += f11
        a12 += f12
        s0[x] = e0
        s0[x + 1] = a0
        s1[x] = e1
        s1[x + 1] = a1
        s2[x] = e2
        s2[x + 1] = a2
        s3[x] = e3
        s3[x + 1] = a3
        s4[x] = e4
        s4[x + 1] = a4
        s5[x] = e5
        s5[x + 1] = a5
        s6[x] = e6
        s6[x + 1] = a6
        s7[x] = e7
        s7[x + 1] = a7
        s8[x] = e8
        s8[x + 1] = a8
        s9[x] = e9
        s9[x + 1] = a9
        s10[x] = e10
        s10[x + 1] = a10
        s11[x] = e11
        s11[x + 1] = a11
        s12[x] = e12
        s12[x + 1] = a12
        x += 2
    if x < W:
        a0 += s0[x]
        a1 += s1[x]
        a2 += s2[x]
        a3 += s3[x]
        a4 += s4[x]
        a5 += s5[x]
        a6 += s6[x]
        a7 += s7[x]
        a8 += s8[x]
        a9 += s9[x]
        a10 += s10[x]
        a11 += s11[x]
        a12 += s12[x]
        s0[x] = a0
        s1[x] = a1
        s2[x] = a2
        s3[x] = a3
        s4[x] = a4
        s5[x] = a5
        s6[x] = a6
        s7[x] = a7
        s8[x] = a8
        s9[x] = a9
        s10[x] = a10
        s11[x] = a11
        s12[x] = a12


@numba.njit(**_NJ)
def _running4(S, W):  # pragma: no cover - numba
    """The same for 4 rows."""
    s0 = S[0]
    s1 = S[1]
    s2 = S[2]
    s3 = S[3]
    a0 = s0[0]
    a1 = s1[0]
    a2 = s2[0]
    a3 = s3[0]
    x = 1
    # two steps per iteration, the stores of each row paired (one cache line: 2 stores per
    # cycle instead of 1); every sum is still acc = acc + increment, in x order
    while x + 2 <= W:
        d0 = s0[x]
        d1 = s1[x]
        d2 = s2[x]
        d3 = s3[x]
        f0 = s0[x + 1]
        f1 = s1[x + 1]
        f2 = s2[x + 1]
        f3 = s3[x + 1]
        a0 += d0
        e0 = a0
        a1 += d1
        e1 = a1
        a2 += d2
        e2 = a2
        a3 += d3
        e3 = a3
        a0 += f0
        a1 += f1
        a2 += f2
        a3 += f3
        s0[x] = e0
        s0[x + 1] = a0
        s1[x] = e1
        s1[x + 1] = a1
        s2[x] = e2
        s2[x + 1] = a2
        s3[x] = e3
        s3[x + 1] = a3
        x += 2
    if x < W:
        a0 += s0[x]
        a1 += s1[x]
        a2 += s2[x]
        a3 += s3[x]
        s0[x] = a0
        s1[x] = a1
        s2[x] = a2
        s3[x] = a3


@numba.njit(**_NJ)
def _solve_row(S, W, inv_n, eps, ab):  # pragma: no cover - numba
    """(a, b) of one row from its 13 window sums; returns the number of zero determinants."""
    s0 = S[0]
    s1 = S[1]
    s2 = S[2]
    s3 = S[3]
    s4 = S[4]
    s5 = S[5]
    s6 = S[6]
    s7 = S[7]
    s8 = S[8]
    s9 = S[9]
    s10 = S[10]
    s11 = S[11]
    s12 = S[12]
    o0 = ab[0]
    o1 = ab[1]
    o2 = ab[2]
    o3 = ab[3]
    nz = 0
    for x in range(W):
        mu0 = s0[x] * inv_n
        mu1 = s1[x] * inv_n
        mu2 = s2[x] * inv_n
        mp = s3[x] * inv_n
        c0 = s4[x] * inv_n - mu0 * mp
        c1 = s5[x] * inv_n - mu1 * mp
        c2 = s6[x] * inv_n - mu2 * mp
        e00 = s7[x] * inv_n - mu0 * mu0 + eps
        e01 = s8[x] * inv_n - mu0 * mu1
        e02 = s9[x] * inv_n - mu0 * mu2
        e11 = s10[x] * inv_n - mu1 * mu1 + eps
        e12 = s11[x] * inv_n - mu1 * mu2
        e22 = s12[x] * inv_n - mu2 * mu2 + eps
        # inverse of the symmetric 3x3 matrix via its adjugate
        i00 = e11 * e22 - e12 * e12
        i01 = e02 * e12 - e01 * e22
        i02 = e01 * e12 - e02 * e11
        i11 = e00 * e22 - e02 * e02
        i12 = e01 * e02 - e00 * e12
        i22 = e00 * e11 - e01 * e01
        det = e00 * i00 + e01 * i01 + e02 * i02
        nz += det == 0.0
        inv_det = 1.0 / det
        a0 = (i00 * c0 + i01 * c1 + i02 * c2) * inv_det
        a1 = (i01 * c0 + i11 * c1 + i12 * c2) * inv_det
        a2 = (i02 * c0 + i12 * c1 + i22 * c2) * inv_det
        o0[x] = a0
        o1[x] = a1
        o2[x] = a2
        o3[x] = mp - (a0 * mu0 + a1 * mu1 + a2 * mu2)
    return nz


@numba.njit(**_NJ)
def _emit_row(ring, R, H, W, yo, r, first, col2, S2, ge, inv_n, clip, q):  # pragma: no cover - numba
    """Output row yo: column sums of (a, b) over rows yo - r .. yo + r (ring), window sums along
    x, then q = mean(a) . I + mean(b), clipped to [0, 1] as np.clip does when clip is set."""
    if first:
        for k in range(4):
            c = col2[k]
            for x in range(W):
                c[x] = 0.0
        for dy in range(-r, r + 1):
            slot = _clamp(yo + dy, H) % R
            for k in range(4):
                c = col2[k]
                rr = ring[slot, k]
                for x in range(W):
                    c[x] += rr[x]
    else:
        sa = _clamp(yo + r, H) % R
        ss = _clamp(yo - r - 1, H) % R
        for k in range(4):
            c = col2[k]
            ra = ring[sa, k]
            rs = ring[ss, k]
            for x in range(W):
                c[x] += ra[x] - rs[x]
    for k in range(4):
        _window_increments(col2[k], W, r, S2[k])
    _running4(S2, W)
    t0 = S2[0]
    t1 = S2[1]
    t2 = S2[2]
    t3 = S2[3]
    g0 = ge[0]
    g1 = ge[1]
    g2 = ge[2]
    qo = q[yo]
    if clip:
        for x in range(W):
            v = ((t0[x] * inv_n) * g0[x] + (t1[x] * inv_n) * g1[x]
                 + (t2[x] * inv_n) * g2[x] + t3[x] * inv_n)
            if v < 0.0:  # np.clip(v, 0, 1): NaN and -0.0 pass unchanged
                v = 0.0
            elif v > 1.0:
                v = 1.0
            qo[x] = v
    else:
        for x in range(W):
            qo[x] = ((t0[x] * inv_n) * g0[x] + (t1[x] * inv_n) * g1[x]
                     + (t2[x] * inv_n) * g2[x] + t3[x] * inv_n)


@numba.njit(**_NJ)
def _guided_filter_replicate(Gu, Gf, is_u8, p, r, eps, clip, P):  # pragma: no cover - numba
    """The replicate-border filter of p (H, W) float64 guided by Gu (H, W, 3) uint8 when is_u8,
    else by Gf (H, W, 3) float64 (one compiled version for both guide types).

    Returns (q, number of zero determinants, number of non-finite values of p). One sweep: the
    second box pass (over a, b) trails the first by r rows and reads a ring buffer of 2r + 2 rows
    of (a, b), so (a, b) never travel through main memory."""
    H, W = p.shape
    inv_n = 1.0 / float((2 * r + 1) * (2 * r + 1))
    R = 2 * r + 2
    lut = np.empty(256)
    for v in range(256):
        lut[v] = v / 255.0
    nrows = 13 + 13 + 4 + 4 + 9 + 4 * R
    arena = _aligned(nrows * P)
    col = arena[0:13 * P].reshape(13, P)
    S = arena[13 * P:26 * P].reshape(13, P)
    col2 = arena[26 * P:30 * P].reshape(4, P)
    S2 = arena[30 * P:34 * P].reshape(4, P)
    gbuf = arena[34 * P:43 * P].reshape(3, 3, P)
    ring = arena[43 * P:(43 + 4 * R) * P].reshape(R, 4, P)
    for k in range(13):
        c = col[k]
        for x in range(W):
            c[x] = 0.0
    tags = np.full(3, -1, np.int64)
    stamp = np.zeros(3, np.int64)
    q = _aligned(H * W).reshape(H, W)
    nz = 0
    bad = 0
    step = 0
    for dy in range(-r, r + 1):
        yy = _clamp(dy, H)
        if 0 <= dy < H:
            bad += _count_nonfinite(p[yy], W)
        step += 1
        ia = _get_guide(Gu, Gf, yy, W, is_u8, lut, gbuf, tags, stamp, step, -1)
        _add_row_products(col, gbuf[ia], p[yy], W)
    emitted = 0
    for y in range(H):
        step += 1
        if y > 0:
            ya = _clamp(y + r, H)
            ys = _clamp(y - r - 1, H)
            if y + r < H:
                bad += _count_nonfinite(p[ya], W)
            ia = _get_guide(Gu, Gf, ya, W, is_u8, lut, gbuf, tags, stamp, step, -1)
            ib = _get_guide(Gu, Gf, ys, W, is_u8, lut, gbuf, tags, stamp, step, ia)
            _replace_row_products(col, gbuf[ia], p[ya], gbuf[ib], p[ys], W)
        for k in range(13):
            _window_increments(col[k], W, r, S[k])
        _running13(S, W)
        nz += _solve_row(S, W, inv_n, eps, ring[y % R])
        yo = y - r
        if yo >= 0:
            ie = _get_guide(Gu, Gf, yo, W, is_u8, lut, gbuf, tags, stamp, step, -1)
            _emit_row(ring, R, H, W, yo, r, emitted == 0, col2, S2, gbuf[ie], inv_n, clip, q)
            emitted += 1
    for yo in range(max(0, H - r), H):
        step += 1
        ie = _get_guide(Gu, Gf, yo, W, is_u8, lut, gbuf, tags, stamp, step, -1)
        _emit_row(ring, R, H, W, yo, r, emitted == 0, col2, S2, gbuf[ie], inv_n, clip, q)
        emitted += 1
    return q, nz, bad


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


_NO_U8_GUIDE = np.zeros((0, 0, 3), np.uint8)
_NO_FLOAT_GUIDE = np.zeros((0, 0, 3), np.float64)


#: Radii up to this are always accepted, even on smaller images (the reference window of 41x41
#: px, r = 20, on a thumbnail); beyond it, a radius must not exceed the image's larger side.
MIN_RADIUS_BOUND = 64


def check_guided_radius(radius, shape: tuple[int, ...], name: str = "radius") -> int:
    """A guided-filter radius: an integer >= 1 and at most the image's larger side (or
    :data:`MIN_RADIUS_BOUND`): a larger window only costs memory (the filter keeps 2r + 2 rows)."""
    radius = int_scalar(radius, name, lo=1)
    limit = max(int(shape[0]), int(shape[1]), MIN_RADIUS_BOUND)
    if radius > limit:
        raise FogsimInputError(f"{name}={radius}: too large for the {shape[1]}x{shape[0]} image; "
                               f"expected at most {limit} px (its larger side, or "
                               f"{MIN_RADIUS_BOUND})")
    return int(radius)


#: The accepted range of the guided filter's regulariser ``eps`` (the reference uses 1e-3). Below
#: it the 3x3 solve of a flat guide window loses its precision (its determinant is eps^3); above
#: it the filter is a box mean of the input.
EPS_RANGE = (1e-10, 1e10)


def check_guided_eps(eps, name: str = "eps") -> float:
    """The guided filter's regulariser as a float in :data:`EPS_RANGE`."""
    lo, hi = EPS_RANGE
    return real_scalar(eps, name, lo=lo, hi=hi,
                       expected=f"a regulariser in [{lo:g}, {hi:g}] (1e-3 in the reference)")


def guided_filter(p: np.ndarray, guide: np.ndarray, *, radius: int = 20, eps: float = 1e-3,
                  border: str = "replicate", clip: bool = True) -> np.ndarray:
    """Colour guided filter of a grey map ``p`` guided by an RGB image.

    Parameters
    ----------
    p : ndarray (H, W)
        Map to filter, e.g. the transmittance t0 = exp(-beta d).
    guide : ndarray (H, W, 3)
        Guide image; uint8 is scaled by 1/255 (as MATLAB ``im2double``), floats (finite) are used
        as given.
    radius : int
        Window radius r; the window is (2r+1)^2 (the reference uses 41x41, r = 20).
    eps : float
        Regulariser added to the guide covariance diagonal, in [1e-10, 1e10]
        (:data:`EPS_RANGE`; 1e-3 in the reference).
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
    check_guided_radius(radius, p.shape)
    eps = check_guided_eps(eps)
    is_u8 = g.dtype == np.uint8
    if not is_u8 and g.dtype.kind not in "biuf":
        raise FogsimInputError(f"guided_filter: guide of type {g.dtype}; expected uint8 or float values")
    G = np.ascontiguousarray(g) if is_u8 else np.ascontiguousarray(g, np.float64)
    if not is_u8 and G.size and not (np.isfinite(G.min()) and np.isfinite(G.max())):  # NaN propagates
        raise FogsimInputError("guided_filter: guide contains NaN or inf; expected finite values")
    if not is_u8 and G.size:
        top = max(-float(G.min()), float(G.max()))
        if top > 2.0 ** 64:
            # The 3 x 3 covariance's cofactors grow as the guide's scale to the sixth power and
            # overflowed from about 1e52 (an all-NaN result). Scaling the guide by 2^-k and eps by
            # 4^-k gives the same filter (a scales by 2^k, b and q are unchanged), exactly in
            # floating point (powers of two); ordinary guides are left bit for bit as they are.
            k = math.ceil(math.log2(top))
            G = np.ldexp(G, -k)
            eps = math.ldexp(eps, -2 * k)
    pf = np.ascontiguousarray(p, dtype=np.float64)
    if pf.size == 0:  # (OpenCV's box filter refuses empty input)
        if border not in ("replicate", "shrink"):
            raise FogsimInputError(f"border={border!r}: expected 'replicate' or 'shrink'")
        return np.empty(pf.shape)
    if border == "replicate":
        # the finiteness check of p and the clip are fused into the sweep
        Gu, Gf = (G, _NO_FLOAT_GUIDE) if is_u8 else (_NO_U8_GUIDE, G)
        q, n_zero_det, n_bad = _guided_filter_replicate(Gu, Gf, is_u8, pf, int(radius), float(eps),
                                                        bool(clip), _pitch(pf.shape[1]))
        if n_bad:
            raise FogsimInputError("guided_filter: input contains NaN or inf")
        if n_zero_det:
            raise ZeroDivisionError("division by zero")
        return q
    if not np.isfinite(pf).all():
        raise FogsimInputError("guided_filter: input contains NaN or inf")
    if border != "shrink":
        raise FogsimInputError(f"border={border!r}: expected 'replicate' or 'shrink'")
    q = _guided_filter_shrink(_u8_to_unit(G) if is_u8 else G, pf, int(radius), float(eps))
    if clip:
        np.clip(q, 0.0, 1.0, out=q)
    return q
