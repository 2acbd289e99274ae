"""numba kernels of the splat renderer (compiled on first use, :mod:`fogsim._lazy_jit`).

* :func:`_k_project` -- EWA projection of every splat (prange over splats);
* :func:`_k_bin` -- tile lists, each in depth order (a counting sort of the depth-sorted splats);
* :func:`_tiles` (through :func:`tiles_kernel`) -- front-to-back compositing per pixel with the fog terms (prange over tiles).

The equations are in :mod:`fogsim.splat.render` and :mod:`fogsim.splat.fog`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import literally, prange

from fogsim._lazy_jit import LazyKernels

kernels = LazyKernels(globals())

TILE = 16
#: the largest screen radius stored (px; int32): larger splats keep their float radius for the
#: tiles they cover, so a splat of any finite size is drawn, never wrapped to a negative radius
RADIUS_MAX_PX = 2.0 ** 31 - 1.0
#: fog kinds of :func:`_tiles` (FOG_HOMOGENEOUS_RGB: the kernel's own variant for wavelength-
#: dependent homogeneous fog, chosen by :func:`tiles_kernel`)
#: FOG_PER_SPLAT: the fog to each splat's centre folded into its colour (``hp`` holds the fogged
#: colour and the transmittance of splat i at 6 i .. 6 i + 5, ``tab`` the transmittance to
#: infinity on a (ny, nx, 1, 3) grid of every ``stride``-th pixel, as the table of kind 2)
FOG_NONE, FOG_HOMOGENEOUS, FOG_TABLE, FOG_HEIGHT, FOG_HOMOGENEOUS_RGB, FOG_PER_SPLAT = 0, 1, 2, 3, 4, 5
#: height fog: rays enter the kernel's fog at most this many scale heights above the ground
_A_MAX = 600.0


@kernels.register(inline="always")
def _segment_tau(length, k, sig0, e):
    """sig0 (1 - e) / k, e = exp(-k length) given: the optical depth of a finite stretch of
    height fog (below); (1 - e^-x) / x by its series where |x| = |k length| < 0.05 (relative
    error < 3e-12)."""
    x = length * k
    if -0.05 < x < 0.05:
        return sig0 * length * (1.0 - x * (0.5 - x * (1.0 / 6.0 - x * (
            1.0 / 24.0 - x * (1.0 / 120.0 - x * (1.0 / 720.0))))))
    return sig0 * (1.0 - e) / k


@kernels.register(inline="always")
def _exp_tau(d, s0, s1, k, sig0):
    """Optical depth of the exponential profile to distance d (inf allowed) on [s0, s1], with
    k = u_z / H and sig0 the extinction at s0: sig0 (1 - exp(-k l)) / k on l = min(d, s1) - s0."""
    length = min(d, s1) - s0
    if not length > 0.0 or sig0 == 0.0:
        return 0.0
    if math.isinf(length):
        return sig0 / k if k > 0.0 else math.inf
    return _segment_tau(length, k, sig0, math.exp(-length * k))


@kernels.register(inline="always")
def _height_tau(d, s0, s1, k, sig0, c0, c1, sig_g):
    """Optical depth of exponential height fog to distance d (inf allowed) along a ray whose
    part below the layer top is [s0, s1] (fogsim.physics.heterogeneous): the ground's extinction
    sig_g on [s0, c0] and [c1, s1] (below the ground height), the exponential profile on [c0, c1]
    with k = u_z / H and sig0 the extinction at c0."""
    e = min(d, s1)
    if not e > s0 or sig_g == 0.0:
        return 0.0
    tau = sig_g * (min(e, c0) - s0) if c0 > s0 else 0.0
    if e > c0:
        tau += _exp_tau(e, c0, c1, k, sig0)
    if e > c1:
        tau += sig_g * (e - c1)
    return tau


@kernels.register(inline="always")
def _bilinear(tab, ky, kx, k, ch, wy, wx):
    """Bilinear value of the (ny, nx, K, C) table at depth node k, channel ch, between table
    pixels (ky, kx) and (ky + 1, kx + 1) (clamped at the last row and column)."""
    ky1 = min(ky + 1, tab.shape[0] - 1)
    kx1 = min(kx + 1, tab.shape[1] - 1)
    return ((1.0 - wy) * ((1.0 - wx) * tab[ky, kx, k, ch] + wx * tab[ky, kx1, k, ch])
            + wy * ((1.0 - wx) * tab[ky1, kx, k, ch] + wx * tab[ky1, kx1, k, ch]))


@kernels.register(parallel=True)
def _k_project(pos, scales, rot, opacity, wc, org, fx, fy, cx, cy, width, height, limx, limy, near,
               mean2d, conic, depth, prec, avec, smax, ext, radius, rect):  # pragma: no cover - numba
    n = pos.shape[0]
    tx_n = (width + TILE - 1) // TILE
    ty_n = (height + TILE - 1) // TILE
    for i in prange(n):
        radius[i] = 0
        px = pos[i, 0] - org[0]
        py = pos[i, 1] - org[1]
        pz = pos[i, 2] - org[2]
        x = wc[0, 0] * px + wc[0, 1] * py + wc[0, 2] * pz
        y = wc[1, 0] * px + wc[1, 1] * py + wc[1, 2] * pz
        z = wc[2, 0] * px + wc[2, 1] * py + wc[2, 2] * pz
        if z <= near or opacity[i] * 255.0 < 1.0:
            continue
        # rotation of the splat (quaternion w x y z), then M = Wc R (camera-frame axes)
        w_, qx, qy, qz = rot[i, 0], rot[i, 1], rot[i, 2], rot[i, 3]
        r = np.empty((3, 3))
        r[0, 0] = 1 - 2 * (qy * qy + qz * qz)
        r[0, 1] = 2 * (qx * qy - w_ * qz)
        r[0, 2] = 2 * (qx * qz + w_ * qy)
        r[1, 0] = 2 * (qx * qy + w_ * qz)
        r[1, 1] = 1 - 2 * (qx * qx + qz * qz)
        r[1, 2] = 2 * (qy * qz - w_ * qx)
        r[2, 0] = 2 * (qx * qz - w_ * qy)
        r[2, 1] = 2 * (qy * qz + w_ * qx)
        r[2, 2] = 1 - 2 * (qx * qx + qy * qy)
        m = np.empty((3, 3))
        for a in range(3):
            for b in range(3):
                m[a, b] = wc[a, 0] * r[0, b] + wc[a, 1] * r[1, b] + wc[a, 2] * r[2, b]
        # camera-frame covariance and precision
        cov = np.zeros((3, 3))
        pre = np.zeros((3, 3))
        for a in range(3):
            for b in range(a, 3):
                sc = 0.0
                sp = 0.0
                for k in range(3):
                    s2 = scales[i, k] * scales[i, k]
                    sc += m[a, k] * m[b, k] * s2
                    sp += m[a, k] * m[b, k] / s2
                cov[a, b] = sc
                cov[b, a] = sc
                pre[a, b] = sp
                pre[b, a] = sp
        # EWA: J (clamped, as 3DGS) W Sigma W^T J^T + 0.3 px low-pass
        txtz = min(limx, max(-limx, x / z))
        tytz = min(limy, max(-limy, y / z))
        j00 = fx / z
        j02 = -fx * txtz / z
        j11 = fy / z
        j12 = -fy * tytz / z
        ca = j00 * j00 * cov[0, 0] + 2 * j00 * j02 * cov[0, 2] + j02 * j02 * cov[2, 2] + 0.3
        cb = (j00 * j11 * cov[0, 1] + j00 * j12 * cov[0, 2] + j02 * j11 * cov[2, 1]
              + j02 * j12 * cov[2, 2])
        cc = j11 * j11 * cov[1, 1] + 2 * j11 * j12 * cov[1, 2] + j12 * j12 * cov[2, 2] + 0.3
        det = ca * cc - cb * cb
        if not det > 0.0:
            continue
        mid = 0.5 * (ca + cc)
        lam1 = mid + math.sqrt(max(0.1, mid * mid - det))
        # the radius stays a float until clamped to the tile grid: a splat of 1e8 m would
        # wrap an integer radius (int32 at 2^31 px) and vanish
        rad = 3.0 * math.sqrt(lam1)
        if rad < RADIUS_MAX_PX:
            rad = float(math.ceil(rad))
        u = fx * x / z + cx
        v = fy * y / z + cy
        x0 = int(min(float(tx_n), max(0.0, (u - rad) / TILE)))
        x1 = int(min(float(tx_n), max(0.0, (u + rad + TILE - 1) / TILE)))
        y0 = int(min(float(ty_n), max(0.0, (v - rad) / TILE)))
        y1 = int(min(float(ty_n), max(0.0, (v + rad + TILE - 1) / TILE)))
        if (x1 - x0) * (y1 - y0) == 0:
            continue
        radius[i] = int(min(rad, RADIUS_MAX_PX))  # > 0: visible (the tiles are in rect)
        rect[i, 0], rect[i, 1], rect[i, 2], rect[i, 3] = x0, x1, y0, y1
        mean2d[i, 0] = u
        mean2d[i, 1] = v
        conic[i, 0] = cc / det
        conic[i, 1] = -cb / det
        conic[i, 2] = ca / det
        depth[i] = z
        prec[i, 0], prec[i, 1], prec[i, 2] = pre[0, 0], pre[0, 1], pre[0, 2]
        prec[i, 3], prec[i, 4], prec[i, 5] = pre[1, 1], pre[1, 2], pre[2, 2]
        avec[i, 0] = pre[0, 0] * x + pre[0, 1] * y + pre[0, 2] * z
        avec[i, 1] = pre[1, 0] * x + pre[1, 1] * y + pre[1, 2] * z
        avec[i, 2] = pre[2, 0] * x + pre[2, 1] * y + pre[2, 2] * z
        smax[i] = 3.0 * max(scales[i, 0], max(scales[i, 1], scales[i, 2]))
        # pixels where alpha can reach 1/255: d^T conic d <= 2 ln(255 o) (bounding box)
        lim = 2.0 * math.log(max(1.0, 255.0 * opacity[i]))
        ext[i, 0] = math.sqrt(lim * ca)
        ext[i, 1] = math.sqrt(lim * cc)


@kernels.register()
def _k_bin(order, rect, n_tiles, tiles_x, starts, lists):  # pragma: no cover - numba
    """``order``: visible splats by increasing depth; fills ``starts`` (n_tiles + 1) and ``lists``."""
    counts = np.zeros(n_tiles + 1, np.int64)
    for k in range(order.shape[0]):
        i = order[k]
        for ty in range(rect[i, 2], rect[i, 3]):
            for tx in range(rect[i, 0], rect[i, 1]):
                counts[ty * tiles_x + tx + 1] += 1
    for t in range(n_tiles):
        counts[t + 1] += counts[t]
    starts[:] = counts
    cur = counts[:n_tiles].copy()
    for k in range(order.shape[0]):
        i = order[k]
        for ty in range(rect[i, 2], rect[i, 3]):
            for tx in range(rect[i, 0], rect[i, 1]):
                t = ty * tiles_x + tx
                lists[cur[t]] = i
                cur[t] += 1


@kernels.register(parallel=True)
def _k_transmittance_table(tau, cap, ratios, out):  # pragma: no cover - numba
    """``out[r, c, k, ch] = exp(-ratios[ch] min(cap, max_{j <= k} tau[r, c, j]))``: tau never
    decreases along a ray (the running maximum mends rounding), a ray into endless fog has
    transmittance 0 (``cap``), per channel (``ratios``: Angstrom factors, one for grey fog)."""
    ny, nx, nk = tau.shape
    nch = out.shape[3]
    for r in prange(ny):
        for c in range(nx):
            m = 0.0
            for k in range(nk):
                v = tau[r, c, k]
                if v > m:  # (not max(): a NaN never becomes the running maximum)
                    m = v
                t = min(m, cap)
                for ch in range(nch):
                    out[r, c, k, ch] = math.exp(-t * ratios[ch])


@kernels.register(parallel=True)
def _k_centre_rays(pos, org, dist, unit):  # pragma: no cover - numba
    """Distance and unit direction from the camera centre ``org`` to every splat centre (a
    centre at the camera: distance 1e-9, direction +x)."""
    for i in prange(pos.shape[0]):
        x = pos[i, 0] - org[0]
        y = pos[i, 1] - org[1]
        z = pos[i, 2] - org[2]
        d = math.sqrt(x * x + y * y + z * z)
        if not d > 1e-9:
            dist[i] = 1e-9
            unit[i, 0] = 1.0
            unit[i, 1] = 0.0
            unit[i, 2] = 0.0
        else:
            dist[i] = d
            unit[i, 0] = x / d
            unit[i, 1] = y / d
            unit[i, 2] = z / d


@kernels.register(parallel=True)
def _k_fold_fog(colors, tau, cap, ratios, air, out):  # pragma: no cover - numba
    """Per splat, ``out[i] = (c F + A (1 - F), F)`` per channel with ``F = exp(-ratio min(tau,
    cap))`` (one ``exp`` for grey fog): the per-splat fog of ``method="per_splat"``."""
    grey = ratios[0] == 1.0 and ratios[1] == 1.0 and ratios[2] == 1.0
    for i in prange(colors.shape[0]):
        t = min(tau[i], cap)
        f = math.exp(-t)
        for c in range(3):
            if not grey:
                f = math.exp(-t * ratios[c])
            out[i, c] = colors[i, c] * f + air[c] * (1.0 - f)
            out[i, 3 + c] = f


@kernels.register()
def _pair_count(rect, order):  # pragma: no cover - numba
    s = 0
    for k in range(order.shape[0]):
        i = order[k]
        s += (rect[i, 1] - rect[i, 0]) * (rect[i, 3] - rect[i, 2])
    return s


@kernels.register()
def _k_tiles_none(starts, lists, mean2d, conic, ext, opacity, color, prec, avec, depth, smax,
                  label, width, height, tiles_x, fx, fy, cx, cy, bg, bg_label, fog_kind, sigma,
                  ratios, grey, airlight, tab, stride, s1, n_dep, hp, rgb, alpha,
                  dist_mean, dist_m2, dist_med, lab_out, rgb_fog, t_eff):  # pragma: no cover
    """:func:`_tiles` with fog kind 0 (a constant: this variant carries only its own fog code)."""
    _tiles(starts, lists, mean2d, conic, ext, opacity, color, prec, avec, depth, smax, label,
           width, height, tiles_x, fx, fy, cx, cy, bg, bg_label, 0, sigma, ratios, grey, airlight,
           tab, stride, s1, n_dep, hp, rgb, alpha, dist_mean, dist_m2, dist_med, lab_out,
           rgb_fog, t_eff)


@kernels.register()
def _k_tiles_homogeneous(starts, lists, mean2d, conic, ext, opacity, color, prec, avec, depth,
                         smax, label, width, height, tiles_x, fx, fy, cx, cy, bg, bg_label,
                         fog_kind, sigma, ratios, grey, airlight, tab, stride, s1, n_dep,
                         hp, rgb, alpha, dist_mean, dist_m2, dist_med, lab_out, rgb_fog, t_eff):  # pragma: no cover
    """:func:`_tiles` with fog kind 1 (a constant: this variant carries only its own fog code)."""
    _tiles(starts, lists, mean2d, conic, ext, opacity, color, prec, avec, depth, smax, label,
           width, height, tiles_x, fx, fy, cx, cy, bg, bg_label, 1, sigma, ratios, grey, airlight,
           tab, stride, s1, n_dep, hp, rgb, alpha, dist_mean, dist_m2, dist_med, lab_out,
           rgb_fog, t_eff)


@kernels.register()
def _k_tiles_table(starts, lists, mean2d, conic, ext, opacity, color, prec, avec, depth, smax,
                   label, width, height, tiles_x, fx, fy, cx, cy, bg, bg_label, fog_kind, sigma,
                   ratios, grey, airlight, tab, stride, s1, n_dep, hp, rgb, alpha,
                   dist_mean, dist_m2, dist_med, lab_out, rgb_fog, t_eff):  # pragma: no cover
    """:func:`_tiles` with fog kind 2 (a constant: this variant carries only its own fog code)."""
    _tiles(starts, lists, mean2d, conic, ext, opacity, color, prec, avec, depth, smax, label,
           width, height, tiles_x, fx, fy, cx, cy, bg, bg_label, 2, sigma, ratios, grey, airlight,
           tab, stride, s1, n_dep, hp, rgb, alpha, dist_mean, dist_m2, dist_med, lab_out,
           rgb_fog, t_eff)


@kernels.register()
def _k_tiles_height(starts, lists, mean2d, conic, ext, opacity, color, prec, avec, depth, smax,
                    label, width, height, tiles_x, fx, fy, cx, cy, bg, bg_label, fog_kind, sigma,
                    ratios, grey, airlight, tab, stride, s1, n_dep, hp, rgb, alpha,
                    dist_mean, dist_m2, dist_med, lab_out, rgb_fog, t_eff):  # pragma: no cover
    """:func:`_tiles` with fog kind 3 (a constant: this variant carries only its own fog code)."""
    _tiles(starts, lists, mean2d, conic, ext, opacity, color, prec, avec, depth, smax, label,
           width, height, tiles_x, fx, fy, cx, cy, bg, bg_label, 3, sigma, ratios, grey, airlight,
           tab, stride, s1, n_dep, hp, rgb, alpha, dist_mean, dist_m2, dist_med, lab_out,
           rgb_fog, t_eff)


@kernels.register()
def _k_tiles_homogeneous_rgb(starts, lists, mean2d, conic, ext, opacity, color, prec, avec, depth,
                             smax, label, width, height, tiles_x, fx, fy, cx, cy, bg, bg_label,
                             fog_kind, sigma, ratios, grey, airlight, tab, stride, s1, n_dep, hp,
                             rgb, alpha, dist_mean, dist_m2, dist_med, lab_out, rgb_fog,
                             t_eff):  # pragma: no cover
    """:func:`_tiles` with fog kind 4 (a constant: this variant carries only its own fog code)."""
    _tiles(starts, lists, mean2d, conic, ext, opacity, color, prec, avec, depth, smax, label,
           width, height, tiles_x, fx, fy, cx, cy, bg, bg_label, 4, sigma, ratios, grey, airlight,
           tab, stride, s1, n_dep, hp, rgb, alpha, dist_mean, dist_m2, dist_med, lab_out,
           rgb_fog, t_eff)


@kernels.register()
def _k_tiles_per_splat(starts, lists, mean2d, conic, ext, opacity, color, prec, avec, depth,
                       smax, label, width, height, tiles_x, fx, fy, cx, cy, bg, bg_label,
                       fog_kind, sigma, ratios, grey, airlight, tab, stride, s1, n_dep, hp,
                       rgb, alpha, dist_mean, dist_m2, dist_med, lab_out, rgb_fog,
                       t_eff):  # pragma: no cover
    """:func:`_tiles` with fog kind 5 (a constant: this variant carries only its own fog code)."""
    _tiles(starts, lists, mean2d, conic, ext, opacity, color, prec, avec, depth, smax, label,
           width, height, tiles_x, fx, fy, cx, cy, bg, bg_label, 5, sigma, ratios, grey, airlight,
           tab, stride, s1, n_dep, hp, rgb, alpha, dist_mean, dist_m2, dist_med, lab_out,
           rgb_fog, t_eff)


def tiles_kernel(fog_kind: int, grey: bool = True):
    """The compositing kernel of a fog kind (FOG_NONE ... FOG_PER_SPLAT) and its kernel kind
    (homogeneous fog that is not grey: FOG_HOMOGENEOUS_RGB)."""
    if fog_kind == FOG_HOMOGENEOUS and not grey:
        fog_kind = FOG_HOMOGENEOUS_RGB
    return (_k_tiles_none, _k_tiles_homogeneous, _k_tiles_table, _k_tiles_height,
            _k_tiles_homogeneous_rgb, _k_tiles_per_splat)[fog_kind], fog_kind


#: length of a distance cluster in units of 1 / (rho sigma + |k|): the neglected third-order
#: term of its expansion is below eps^3 / 6 = 2e-8 of F (below float32 rounding)
CLUSTER_EPS = 0.005
#: lower end of a cluster over which F is constant (finite, so its sums stay finite)
_CONST_SPAN_M = 1e6


@kernels.register(inline="always")
def _cluster_close(P, lr, lc, grey):
    """Adds the pixel's open distance cluster to its fog deficits (slots 33-38).

    Over a cluster [lo, hi) the transmittance is F(d) = F0 + F1 (d - lo) + F2 (d - lo)^2 (per
    channel, coefficients in slots 24-32 as G0 = 1 - F0, F1, F2), so its splats' deficit
    sum_i w_i c_i (1 - F(d_i)) = G0 S0 - F1 S1 - F2 S2 with S_k = sum_i w_i c_i (d_i - lo)^k:
    S1, S2 are summed per contribution (slots 10-15), S0 and the weight sums
    sum_i w_i (d_i - lo)^k follow from the clear sums (T, sum w c, sum w d, sum w d^2) at the
    cluster's opening (slots 16-21) and now."""
    w0 = P[lr, lc, 16] - P[lr, lc, 0]
    lo = P[lr, lc, 8]
    d4 = P[lr, lc, 4] - P[lr, lc, 20]
    w1 = d4 - lo * w0
    w2 = (P[lr, lc, 5] - P[lr, lc, 21]) - lo * (2.0 * d4 - lo * w0)
    for c in range(3):
        cs = 0 if grey else c  # grey: one set of coefficients, one weight deficit (slot 36)
        g0 = P[lr, lc, 24 + cs]
        f1 = P[lr, lc, 27 + cs]
        f2 = P[lr, lc, 30 + cs]
        P[lr, lc, 33 + c] += (g0 * (P[lr, lc, 1 + c] - P[lr, lc, 17 + c])
                              - f1 * P[lr, lc, 10 + c] - f2 * P[lr, lc, 13 + c])
        if c == cs:
            P[lr, lc, 36 + c] += g0 * w0 - f1 * w1 - f2 * w2


@kernels.register(inline="always")
def _cluster_open(P, lr, lc, lo, hi):
    """Opens a cluster [lo, hi) at the pixel's current sums (before the splat that opens it)."""
    P[lr, lc, 8] = lo
    P[lr, lc, 9] = hi
    for j in range(10, 16):
        P[lr, lc, j] = 0.0
    for j in range(6):
        P[lr, lc, 16 + j] = P[lr, lc, j]


@kernels.register(inline="always")
def _cluster_exp_terms(P, lr, lc, tau, sig, kk, ratios, grey):
    """Coefficients of F = exp(-rho tau) at a cluster's lower end, where d tau / dd = sig and
    d sig / dd = -kk sig: F0, F1 = -rho sig F0, F2 = (rho^2 sig^2 + rho kk sig) F0 / 2 (slots
    24-32, G0 = 1 - F0 kept: zero density leaves the clear sums exactly)."""
    for c in range(1 if grey else 3):
        rho = ratios[c]
        f0 = math.exp(-rho * tau)
        a = rho * sig
        P[lr, lc, 24 + c] = 1.0 - f0
        P[lr, lc, 27 + c] = -a * f0
        P[lr, lc, 30 + c] = 0.5 * (a * a + rho * kk * sig) * f0


@kernels.register(parallel=True)
def _tiles(starts, lists, mean2d, conic, ext, opacity, color, prec, avec, depth, smax, label,
             width, height, tiles_x, fx, fy, cx, cy, bg, bg_label,
             fog_kind, sigma, ratios, grey, airlight, tab, stride, s1, n_dep, hp,
             rgb, alpha, dist_mean, dist_m2, dist_med, lab_out, rgb_fog, t_eff):  # pragma: no cover
    """Splat-major inside a tile: each splat visits only the tile pixels where its alpha can reach
    1/255 (the ellipse's bounding box), in depth order, so every pixel sees the same sequence as
    3DGS's per-pixel loop over the tile list. Compiled once per fog kind (``literally``; called
    through the ``_k_tiles_*`` variants, :func:`tiles_kernel`).

    Fog: each splat's light is attenuated by F(d_i) = exp(-tau(d_i)) (sum_i w_i c_i F_i) and the
    in-scatter telescopes for any medium, sum_i T_i (F_{i-1} - F_i) + T_N (F_N - F_inf) =
    1 - sum_i w_i F_i - T_N F_inf (T_{i+1} = T_i - w_i, F_0 = 1), so one more sum per pixel (per
    channel for coloured fog) carries the in-scatter.

    Per splat (kinds 1 and 2): grey homogeneous fog, exp(-sigma d) continued across a splat's
    pixels by a Taylor step; the per-pixel transmittance table, F linear in d between depth nodes
    (linear in u = d / (d + d0) in the last bin, to infinity).

    **Distance clusters** (kinds 3, height fog, and 4, wavelength-dependent homogeneous fog, where F
    is dear per splat). Successive splats on a pixel mostly lie on one surface (about 15 per
    cluster in the procedural street at 1024 x 512), so F is expanded to second order about the
    lower end of a distance interval [lo, hi) of the pixel's ray, F = F0 + F1 x + F2 x^2 (x = d - lo),
    and a contribution only adds w c x and w c x^2 (six sums); the medium is evaluated once per
    cluster, and the kernel keeps the deficits sum_i w_i c_i (1 - F_i), sum_i w_i (1 - F_i)
    (:func:`_cluster_close`). The interval is eps / (rho sigma + |k|) long (``CLUSTER_EPS``; k =
    -d ln sigma / dd: the neglected term < eps^3 / 6, 2e-8 relative) and never crosses the fog
    layer's top. Height fog: the closed form with the per-pixel segment in hp (h0, H, z_ground,
    top, sigma_ground, and the world z-row of the camera rotation).

    Per splat (kind 5, ``method="per_splat"``): the splat's fogged colour c_i F_i + A (1 - F_i) and
    F_i come precomputed (``hp``), a contribution adds w c' and w F; the background is seen through
    F(inf) interpolated bilinearly on its grid (``tab``).

    Every pixel's running state is one contiguous record of ``P``: the clear terms in its first
    cache line, the cluster's interval and sums in the second (what a contribution touches), the
    cluster's opening state, coefficients, the deficits and the medium's per-pixel terms after."""
    literally(fog_kind)
    n_tiles = starts.shape[0] - 1
    tnx = tab.shape[1]
    tny = tab.shape[0]
    n_ch = tab.shape[3]
    rmax = max(ratios[0], max(ratios[1], ratios[2]))
    # record of a pixel: the clear terms, then the fog terms of its kind
    # distance clusters where F is dear per contribution (kinds 3, height fog, and 4, coloured
    # homogeneous fog: three exp); grey homogeneous fog (1) and the table (2) evaluate F per
    # contribution (cheaper there)
    n_rec = 8
    if fog_kind == 1:
        n_rec = 16
    elif fog_kind == 2:
        n_rec = 24
    elif fog_kind == 3:
        n_rec = 48
    elif fog_kind == 4:
        n_rec = 40
    elif fog_kind == 5:
        n_rec = 16
    for t in prange(n_tiles):
        ty = t // tiles_x
        tx = t - ty * tiles_x
        r0 = ty * TILE
        c0 = tx * TILE
        r1 = min(height, r0 + TILE)
        c1 = min(width, c0 + TILE)
        th = r1 - r0
        tw = c1 - c0
        npx = th * tw
        # P[lr, lc]: 0 T, 1-3 sum_i w_i c_i, 4 sum w d, 5 sum w d^2, 6 the median distance, 7 done;
        # fog: 8, 9 the open cluster [lo, hi), 10-12 sum w c x, 13-15 sum w c x^2 (x = d - lo);
        # 16-21 slots 0-5 when it opened; 24-26 G0 = 1 - F0, 27-29 F1, 30-32 F2 (grey: 24, 27, 30);
        # 33-35 sum_i w_i c_i (1 - F_i), 36-38 sum_i w_i (1 - F_i) (grey: 36); height fog (kind 3):
        # 40, 41 the ray's segment [s0, s1] below the top, 42 k = u_z / H, 43 the extinction at
        # g0, 44, 45 [g0, g1] the part of [s0, s1] above the ground height (hp[4] outside it)
        P = np.zeros((th, tw, n_rec))
        lab = np.full((th, tw), bg_label, np.uint8)
        ux = np.empty(tw)
        uy = np.empty(th)
        for j in range(tw):
            ux[j] = (c0 + j - cx) / fx
        for j in range(th):
            uy[j] = (r0 + j - cy) / fy
        rnorm = np.empty((th, tw))  # |(u, v, 1)|: ray distance = lam * rnorm
        for lr in range(th):
            for lc in range(tw):
                rnorm[lr, lc] = math.sqrt(ux[lc] * ux[lc] + uy[lr] * uy[lr] + 1.0)
        with_fog = fog_kind != 0
        for lr in range(th):
            for lc in range(tw):
                P[lr, lc, 0] = 1.0
                P[lr, lc, 6] = np.inf
                if fog_kind == 3 or fog_kind == 4:  # no cluster open: the first splat opens one
                    P[lr, lc, 8] = 1e300
                    P[lr, lc, 9] = -1e300
                    P[lr, lc, 16] = 1.0
        if fog_kind == 3:
            h0 = hp[0]
            hh = hp[1]
            top = hp[3]
            # height above the ground, in scale heights, where the ray enters the fog: at the
            # camera, or at the top seen from above
            a_cam = (h0 - hp[2]) / hh
            a_top = (top - hp[2]) / hh
            for lr in range(th):
                for lc in range(tw):
                    u0 = ux[lc]
                    u1 = uy[lr]
                    uz = (hp[5] * u0 + hp[6] * u1 + hp[7]) / rnorm[lr, lc]
                    uz = min(1.0, max(-1.0, uz))
                    s_top = (top - h0) / uz if uz != 0.0 else math.inf
                    a = 0.0
                    b = math.inf
                    if h0 <= top:
                        if uz > 0.0:
                            b = s_top
                    elif uz < 0.0:
                        a = s_top
                    else:
                        a = math.inf
                    sg = 0.0
                    if not math.isinf(a):
                        a_in = a_cam if a == 0.0 else a_top
                        a_in = max(a_in, 0.0)  # from below the ground: the ground's value at g0
                        if a_in > _A_MAX:
                            # entering more than _A_MAX scale heights up (e^-_A_MAX ~ 1e-261):
                            # start where the fog is that thin, so that the extinction there and
                            # exp(-k s) along the way stay finite; the part skipped adds < 1e-250
                            if uz < 0.0:
                                a += (_A_MAX - a_in) * hh / uz
                                a_in = _A_MAX
                            else:
                                a_in = math.inf  # never denser than that: no fog on this ray
                        sg = hp[4] * math.exp(-a_in)
                    P[lr, lc, 40] = a
                    P[lr, lc, 41] = b
                    # the ground height splits [a, b]: below it (before g0 going up from below,
                    # after g1 going down) the extinction is the ground's, hp[4]
                    g0 = a
                    g1 = b
                    if uz != 0.0:
                        s_gr = (hp[2] - h0) / uz
                        if uz > 0.0:
                            g0 = min(max(a, s_gr), b)
                        else:
                            g1 = max(min(b, s_gr), a)
                    elif h0 < hp[2]:
                        g1 = a  # level, below the ground: all of it
                    P[lr, lc, 42] = uz / hh
                    P[lr, lc, 43] = sg
                    P[lr, lc, 44] = g0
                    P[lr, lc, 45] = g1
        # bilinear corners of the transmittance table (fog_kind == 2)
        kxs = np.zeros(tw, np.int64)
        wxs = np.zeros(tw)
        kys = np.zeros(th, np.int64)
        wys = np.zeros(th)
        if fog_kind == 2 or fog_kind == 5:
            for j in range(tw):
                col = c0 + j
                k = min(col // stride, tnx - 1)
                kxs[j] = k
                if k < tnx - 1:
                    a = k * stride
                    b = min((k + 1) * stride, width - 1)
                    wxs[j] = (col - a) / (b - a)
            for j in range(th):
                row = r0 + j
                k = min(row // stride, tny - 1)
                kys[j] = k
                if k < tny - 1:
                    a = k * stride
                    b = min((k + 1) * stride, height - 1)
                    wys[j] = (row - a) / (b - a)
        n_done = 0
        for q in range(starts[t], starts[t + 1]):
            if n_done == npx:
                break
            i = lists[q]
            mx = mean2d[i, 0]
            my = mean2d[i, 1]
            ca = conic[i, 0]
            cb = conic[i, 1]
            cc = conic[i, 2]
            op = opacity[i]
            # the splat's terms in locals: LLVM cannot keep them in registers across the stores to P
            # (no alias information), it would reload them for every pixel
            q0, q1, q2, q3, q4, q5 = prec[i, 0], prec[i, 1], prec[i, 2], prec[i, 3], prec[i, 4], prec[i, 5]
            av0, av1, av2 = avec[i, 0], avec[i, 1], avec[i, 2]
            zc = depth[i]
            sm = smax[i]
            col0 = np.float64(color[i, 0])
            col1 = np.float64(color[i, 1])
            col2 = np.float64(color[i, 2])
            # per-splat fog (kind 5): the splat's fogged colour and its transmittance
            fc0 = 0.0
            fc1 = 0.0
            fc2 = 0.0
            ff = 0.0
            if fog_kind == 5:
                fc0 = hp[6 * i]
                fc1 = hp[6 * i + 1]
                fc2 = hp[6 * i + 2]
                ff = hp[6 * i + 4]
            # clamped to the tile as floats: ceil/floor of a huge splat's bound would overflow
            xa = math.ceil(min(float(c1), max(float(c0), mx - ext[i, 0])))
            xb = math.floor(max(float(c0 - 1), min(float(c1 - 1), mx + ext[i, 0])))
            ya = math.ceil(min(float(r1), max(float(r0), my - ext[i, 1])))
            yb = math.floor(max(float(r0 - 1), min(float(r1 - 1), my + ext[i, 1])))
            # grey homogeneous fog: exp(-sigma d) of this splat's previous exact pixel, continued
            tau_ref = -1.0
            f_ref = 1.0
            for row in range(ya, yb + 1):
                lr = row - r0
                dy = my - row
                for col in range(xa, xb + 1):
                    lc = col - c0
                    if P[lr, lc, 7] != 0.0:
                        continue
                    dx = mx - col
                    power = -0.5 * (ca * dx * dx + cc * dy * dy) - cb * dx * dy
                    if power > 0.0:
                        continue
                    al = min(0.99, op * math.exp(power))
                    if al < 1.0 / 255.0:
                        continue
                    tp = P[lr, lc, 0]
                    test_t = tp * (1.0 - al)
                    if test_t < 0.0001:
                        P[lr, lc, 7] = 1.0
                        n_done += 1
                        continue
                    w = al * tp
                    # ray distance to the splat: where its density peaks on the pixel ray
                    u0 = ux[lc]
                    u1 = uy[lr]
                    den = (q0 * u0 * u0 + q3 * u1 * u1 + q5
                           + 2.0 * (q1 * u0 * u1 + q2 * u0 + q4 * u1))
                    lam = zc
                    if den > 0.0:
                        lam = (av0 * u0 + av1 * u1 + av2) / den
                        lam = min(zc + sm, max(zc - sm, lam))
                        lam = max(lam, 1e-6)
                    d = lam * rnorm[lr, lc]
                    wc0 = col0 * w
                    wc1 = col1 * w
                    wc2 = col2 * w
                    if fog_kind == 3 or fog_kind == 4:
                        if not (P[lr, lc, 8] <= d < P[lr, lc, 9]):
                            # a new distance cluster: close the open one, evaluate the medium
                            _cluster_close(P, lr, lc, grey)
                            if fog_kind == 4:
                                if sigma > 0.0:
                                    span = CLUSTER_EPS / (rmax * sigma)
                                    lo = d - 0.5 * span
                                    _cluster_open(P, lr, lc, lo, lo + span)
                                    _cluster_exp_terms(P, lr, lc, sigma * lo, sigma, 0.0, ratios, grey)
                                else:
                                    _cluster_open(P, lr, lc, d - _CONST_SPAN_M, math.inf)
                                    _cluster_exp_terms(P, lr, lc, 0.0, 0.0, 0.0, ratios, grey)
                            else:
                                sa = P[lr, lc, 40]
                                sb = P[lr, lc, 41]
                                kk = P[lr, lc, 42]
                                sg = P[lr, lc, 43]
                                ga = P[lr, lc, 44]
                                gb = P[lr, lc, 45]
                                sgg = hp[4]
                                if not sg > 0.0 or d < sa:  # before the fog (or none on this ray)
                                    _cluster_open(P, lr, lc, d - _CONST_SPAN_M, sa if sg > 0.0 else math.inf)
                                    _cluster_exp_terms(P, lr, lc, 0.0, 0.0, 0.0, ratios, grey)
                                elif d >= sb:  # past the top: F constant
                                    _cluster_open(P, lr, lc, sb, math.inf)
                                    _cluster_exp_terms(P, lr, lc, _height_tau(sb, sa, sb, kk, sg, ga, gb, sgg),
                                                       0.0, 0.0, ratios, grey)
                                elif d < ga or d >= gb:  # below the ground height: sigma = sgg
                                    r_lo, r_hi = (sa, ga) if d < ga else (gb, sb)
                                    span = CLUSTER_EPS / (rmax * sgg)
                                    lo = max(r_lo, d - 0.5 * span)
                                    hi = min(r_hi, lo + span)
                                    _cluster_open(P, lr, lc, lo, hi)
                                    _cluster_exp_terms(P, lr, lc, _height_tau(lo, sa, sb, kk, sg, ga, gb, sgg),
                                                       sgg, 0.0, ratios, grey)
                                else:
                                    # sigma(s) = sg exp(-kk (s - ga)) on [ga, gb]: one exp at d,
                                    # carried to lo (|kk (d - lo)| <= eps / 2) by its series
                                    e_d = math.exp(-kk * (d - ga))
                                    span = CLUSTER_EPS / (rmax * sg * e_d + abs(kk))
                                    lo = max(ga, d - 0.5 * span)
                                    hi = min(gb, lo + span)
                                    _cluster_open(P, lr, lc, lo, hi)
                                    y = kk * (d - lo)
                                    e_lo = e_d * (1.0 + y * (1.0 + y * (0.5 + y * (1.0 / 6.0 + y * (1.0 / 24.0)))))
                                    t_lo = _segment_tau(lo - ga, kk, sg, e_lo)
                                    if ga > sa:
                                        t_lo += sgg * (ga - sa)
                                    _cluster_exp_terms(P, lr, lc, t_lo, sg * e_lo, kk, ratios, grey)
                        x = d - P[lr, lc, 8]
                        x2 = x * x
                        P[lr, lc, 10] += wc0 * x
                        P[lr, lc, 11] += wc1 * x
                        P[lr, lc, 12] += wc2 * x
                        P[lr, lc, 13] += wc0 * x2
                        P[lr, lc, 14] += wc1 * x2
                        P[lr, lc, 15] += wc2 * x2
                    elif fog_kind == 1:
                        # grey fog (kind 4 otherwise): f = exp(-sigma d) as f_ref exp(-x), x = tau - tau_ref (this
                        # splat's previous exact pixel), by its degree-4 Taylor polynomial while
                        # |x| < 0.05 (relative error < 3e-9): tau varies little between
                        # neighbouring pixels of one splat
                        tau = sigma * d
                        x = tau - tau_ref
                        if tau_ref >= 0.0 and -0.05 < x < 0.05:
                            f = f_ref * (1.0 - x * (1.0 - x * (0.5 - x * (1.0 / 6.0 - x * (1.0 / 24.0)))))
                        else:
                            f = math.exp(-tau)
                            tau_ref = tau
                            f_ref = f
                        P[lr, lc, 8] += wc0 * f
                        P[lr, lc, 9] += wc1 * f
                        P[lr, lc, 10] += wc2 * f
                        P[lr, lc, 11] += w * f
                    elif fog_kind == 5:
                        P[lr, lc, 8] += fc0 * w
                        P[lr, lc, 9] += fc1 * w
                        P[lr, lc, 10] += fc2 * w
                        P[lr, lc, 11] += ff * w
                    elif fog_kind == 2:
                        # the transmittance table: F linear in d between the pixel's two depth nodes
                        # (bilinear across the table's pixels, found once per depth bin: successive
                        # splats on a pixel mostly fall in one bin); the last bin reaches infinity
                        # and is linear in u = d / (d + d0) instead
                        if not (P[lr, lc, 16] <= d < P[lr, lc, 17]):
                            kf = d / (d + s1) * (n_dep - 1)
                            k = int(kf)
                            if k >= n_dep - 1:
                                k = n_dep - 2
                            lo = s1 * k / (n_dep - 1 - k)
                            last = k + 1 >= n_dep - 1
                            hi = math.inf if last else s1 * (k + 1) / (n_dep - 2 - k)
                            P[lr, lc, 16] = lo
                            P[lr, lc, 17] = hi
                            for ch in range(n_ch):
                                v0 = _bilinear(tab, kys[lr], kxs[lc], k, ch, wys[lr], wxs[lc])
                                v1 = _bilinear(tab, kys[lr], kxs[lc], k + 1, ch, wys[lr], wxs[lc])
                                if last:
                                    P[lr, lc, 18 + ch] = v0
                                    P[lr, lc, 21 + ch] = v1
                                else:
                                    sl = (v1 - v0) / (hi - lo)
                                    P[lr, lc, 21 + ch] = sl
                                    P[lr, lc, 18 + ch] = v0 - sl * lo
                        fu = 0.0
                        if P[lr, lc, 17] == math.inf:
                            uk = (n_dep - 2) / (n_dep - 1)
                            fu = (d / (d + s1) - uk) / (1.0 - uk)
                        for c in range(n_ch):
                            if P[lr, lc, 17] < math.inf:
                                wf = w * (P[lr, lc, 18 + c] + P[lr, lc, 21 + c] * d)
                            else:
                                wf = w * (P[lr, lc, 18 + c] + fu * (P[lr, lc, 21 + c] - P[lr, lc, 18 + c]))
                            if grey:
                                P[lr, lc, 8] += color[i, 0] * wf
                                P[lr, lc, 9] += color[i, 1] * wf
                                P[lr, lc, 10] += color[i, 2] * wf
                                P[lr, lc, 11] += wf
                            else:
                                P[lr, lc, 8 + c] += color[i, c] * wf
                                P[lr, lc, 11 + c] += wf
                    P[lr, lc, 1] += wc0
                    P[lr, lc, 2] += wc1
                    P[lr, lc, 3] += wc2
                    P[lr, lc, 4] += w * d
                    P[lr, lc, 5] += w * d * d
                    if tp > 0.5 and test_t <= 0.5:
                        P[lr, lc, 6] = d
                        lab[lr, lc] = label[i]
                    P[lr, lc, 0] = test_t
        for lr in range(th):
            row = r0 + lr
            for lc in range(tw):
                col = c0 + lc
                tp = P[lr, lc, 0]
                for c in range(3):
                    rgb[row, col, c] = P[lr, lc, 1 + c] + tp * bg[row, col, c]
                a = 1.0 - tp
                alpha[row, col] = a
                if a > 0.0:
                    mean = P[lr, lc, 4] / a
                    dist_mean[row, col] = mean
                    dist_m2[row, col] = max(0.0, P[lr, lc, 5] / a - mean * mean)
                else:
                    dist_mean[row, col] = np.inf
                    dist_m2[row, col] = 0.0
                dist_med[row, col] = P[lr, lc, 6]
                lab_out[row, col] = lab[lr, lc]
                if fog_kind == 5:  # the background through the fog: F(inf) bilinear on its grid
                    for c in range(3):
                        v = P[lr, lc, 8 + c]
                        if tp > 0.0:
                            f = _bilinear(tab, kys[lr], kxs[lc], 0, c, wys[lr], wxs[lc])
                            v += tp * (f * bg[row, col, c] + airlight[c] * (1.0 - f))
                            if c == 1:
                                t_eff[row, col] = P[lr, lc, 11] + tp * f
                        elif c == 1:
                            t_eff[row, col] = P[lr, lc, 11]
                        rgb_fog[row, col, c] = v
                elif with_fog:
                    if fog_kind == 3 or fog_kind == 4:
                        _cluster_close(P, lr, lc, grey)
                    # the transmittance to infinity (behind the splats), per channel, once per pixel
                    if fog_kind == 2:  # the table's last node, bilinear
                        f0 = _bilinear(tab, kys[lr], kxs[lc], n_dep - 1, 0, wys[lr], wxs[lc])
                        f1 = f0 if grey else _bilinear(tab, kys[lr], kxs[lc], n_dep - 1, 1, wys[lr], wxs[lc])
                        f2 = f0 if grey else _bilinear(tab, kys[lr], kxs[lc], n_dep - 1, 2, wys[lr], wxs[lc])
                    elif fog_kind == 3:
                        ti = _height_tau(math.inf, P[lr, lc, 40], P[lr, lc, 41], P[lr, lc, 42], P[lr, lc, 43],
                                         P[lr, lc, 44], P[lr, lc, 45], hp[4])
                        f0 = math.exp(-ti * ratios[0])
                        f1 = f0 if grey else math.exp(-ti * ratios[1])
                        f2 = f0 if grey else math.exp(-ti * ratios[2])
                    else:  # endless homogeneous fog: nothing behind it unless there is none
                        f0 = 1.0 if sigma == 0.0 else 0.0
                        f1 = f0
                        f2 = f0
                    for c in range(3):
                        cs = 0 if grey else c  # grey: one deficit of the weights (slot 36)
                        f = f0 if c == 0 else (f1 if c == 1 else f2)
                        # 1 - t_c: what the fog takes from the pixel (t_c = sum_i w_i F_i + T F_inf)
                        if fog_kind == 3 or fog_kind == 4:
                            lost = tp * (1.0 - f) + P[lr, lc, 36 + cs]
                            att = P[lr, lc, 1 + c] - P[lr, lc, 33 + c]
                        else:
                            lost = 1.0 - (P[lr, lc, 11 + cs] + tp * f)
                            att = P[lr, lc, 8 + c]
                        rgb_fog[row, col, c] = att + tp * f * bg[row, col, c] + airlight[c] * max(0.0, lost)
                        if c == 1:
                            t_eff[row, col] = 1.0 - lost
