"""Per-beam detection on the sampled received waveform (numba; see :mod:`fogsim.lidar.waveform`).

One loop over the beams. Each beam's waveform is sampled on the range bins ``k * bin_m`` (raw
time-of-flight ranges) where something can happen: the fog window (bins whose fog echo can cross
the threshold or be the fog echo's peak, precomputed per fog state) and the bins of the hard
echo. Samples get Gaussian noise drawn from a counter-based generator keyed by (point key, bin),
the point key a hash of the seed and the point's own x, y, z (:func:`_point_key`), so a beam's
noise does not depend on its row, the row order, how the cloud is chunked or cropped, or on the
other beams (two points at the same position get identical noise). Echoes are
runs of samples above the threshold; an echo's range is its peak sample refined by a parabola
through the three samples around it, its amplitude the parabola's maximum. Runs closer than one
pulse length are one echo (the stronger peak).

The hard echo is sampled twice with the same noise: in clear air (the recording) and in fog. The
output range is the recorded range plus the difference of the two detected peaks, and the output
intensity the recorded one times the ratio of the two amplitudes, so zero fog is the identity
exactly and the fog adds only what it changes (range jitter at lower SNR, attenuation).
"""

from __future__ import annotations

import math

import numba
import numpy as np

_MASK64 = np.uint64(0xFFFFFFFFFFFFFFFF)
#: waymo_tanh: stored values are clipped to the largest float64 below 1 before arctanh
#: (arctanh(1) is inf; a float32 tanh of a raw intensity beyond ~9 is stored as 1.0).
_TANH_CAP = float(np.nextafter(1.0, 0.0))


@numba.njit(cache=True, inline="always")
def _splitmix64(x):  # pragma: no cover
    x = (x + np.uint64(0x9E3779B97F4A7C15)) & _MASK64
    z = x
    z = ((z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)) & _MASK64
    z = ((z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)) & _MASK64
    return z ^ (z >> np.uint64(31))


@numba.njit(cache=True, inline="always")
def _point_key(seed, x, y, z, bits_buf):  # pragma: no cover
    # The counter key of one point: SplitMix64 m chained over the seed and the IEEE-754 bit
    # patterns b of the point's own x, y, z (as float64, -0.0 taken as 0.0):
    # key = m(m(m(m(seed) ^ b(x)) ^ b(y)) ^ b(z)). A point's noise then depends on the seed and
    # its position only: not on its row, the row order, the other rows or its intensity (a
    # rescaled intensity keeps the noise); points at the same position get the same noise.
    # bits_buf: a float64 scratch array of 3 (its uint64 view is read).
    bits_buf[0] = x + 0.0
    bits_buf[1] = y + 0.0
    bits_buf[2] = z + 0.0
    b = bits_buf.view(np.uint64)
    h = _splitmix64(seed)
    for j in range(3):
        h = _splitmix64(h ^ b[j])
    return h


@numba.njit(cache=True)
def point_keys(seed, arr):  # pragma: no cover
    """The per-point noise keys of ``arr`` (N, >= 3) for ``seed`` (for tests of the generator)."""
    out = np.empty(arr.shape[0], np.uint64)
    buf = np.empty(3, np.float64)
    for i in range(arr.shape[0]):
        out[i] = _point_key(np.uint64(seed), np.float64(arr[i, 0]), np.float64(arr[i, 1]),
                            np.float64(arr[i, 2]), buf)
    return out


@numba.njit(cache=True, inline="always")
def _uniform(seed, beam, k):  # pragma: no cover
    # (0, 1), 53 bits: SplitMix64 of the counter seed + beam * 2^24 + k (k < 2^24; Steele, Lea
    # and Flood, OOPSLA 2014: a counter-based generator that passes BigCrush)
    x = _splitmix64(seed + (np.uint64(beam) << np.uint64(24)) + np.uint64(k))
    return (np.float64(x >> np.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)


@numba.njit(cache=True, inline="always")
def _ndtri(p):  # pragma: no cover
    # Acklam's rational approximation of the inverse normal CDF (relative error < 1.2e-9)
    a0, a1, a2, a3, a4, a5 = (-3.969683028665376e+01, 2.209460984245205e+02,
                              -2.759285104469687e+02, 1.383577518672690e+02,
                              -3.066479806614716e+01, 2.506628277459239e+00)
    b0, b1, b2, b3, b4 = (-5.447609879822406e+01, 1.615858368580409e+02,
                          -1.556989798598866e+02, 6.680131188771972e+01, -1.328068155288572e+01)
    c0, c1, c2, c3, c4, c5 = (-7.784894002430293e-03, -3.223964580411365e-01,
                              -2.400758277161838e+00, -2.549732539343734e+00,
                              4.374664141464968e+00, 2.938163982698783e+00)
    d0, d1, d2, d3 = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e+00,
                      3.754408661907416e+00)
    plow = 0.02425
    if p < plow:
        q = math.sqrt(-2.0 * math.log(p))
        return (((((c0 * q + c1) * q + c2) * q + c3) * q + c4) * q + c5) / \
            ((((d0 * q + d1) * q + d2) * q + d3) * q + 1.0)
    if p > 1.0 - plow:
        q = math.sqrt(-2.0 * math.log(1.0 - p))
        return -(((((c0 * q + c1) * q + c2) * q + c3) * q + c4) * q + c5) / \
            ((((d0 * q + d1) * q + d2) * q + d3) * q + 1.0)
    q = p - 0.5
    r = q * q
    return (((((a0 * r + a1) * r + a2) * r + a3) * r + a4) * r + a5) * q / \
        (((((b0 * r + b1) * r + b2) * r + b3) * r + b4) * r + 1.0)


@numba.njit(cache=True, inline="always")
def _normal(seed, beam, k):  # pragma: no cover
    return _ndtri(_uniform(seed, beam, k))


@numba.njit(cache=True)
def normal_draws(seed, beams, bins):  # pragma: no cover
    """The kernel's noise draws z(seed, beam, bin) (for tests of the generator)."""
    out = np.empty((beams.shape[0], bins.shape[0]))
    for i in range(beams.shape[0]):
        for j in range(bins.shape[0]):
            out[i, j] = _normal(np.uint64(seed), beams[i], bins[j])
    return out


@numba.njit(cache=True, inline="always")
def _peaks(y, kb, n, thr, sep_bins, out):  # pragma: no cover
    # Echoes in samples y[0:n] at absolute bins kb[0:n] (runs join only across consecutive bins).
    # Writes up to len(out) echoes as (raw bin position, amplitude); returns their count.
    m = 0
    j = 0
    while j < n:
        if y[j] <= thr:
            j += 1
            continue
        best = j
        j += 1
        while j < n and y[j] > thr and kb[j] == kb[j - 1] + 1:
            if y[j] > y[best]:
                best = j
            j += 1
        # parabola through best-1, best, best+1 when they are consecutive bins
        pos = np.float64(kb[best])
        amp = y[best]
        if best > 0 and best + 1 < n and kb[best - 1] == kb[best] - 1 and kb[best + 1] == kb[best] + 1:
            ym, y0, yp = y[best - 1], y[best], y[best + 1]
            den = ym - 2.0 * y0 + yp
            if den < 0.0:
                dlt = 0.5 * (ym - yp) / den
                dlt = min(max(dlt, -0.5), 0.5)
                pos = kb[best] + dlt
                amp = y0 - 0.25 * (ym - yp) * dlt
        if m > 0 and pos - out[m - 1, 0] < sep_bins:
            if amp > out[m - 1, 1]:
                out[m - 1, 0] = pos
                out[m - 1, 1] = amp
        elif m < out.shape[0]:
            out[m, 0] = pos
            out[m, 1] = amp
            m += 1
    return m


@numba.njit(cache=True, inline="always")
def _xi(xi_tab, xi_step, r):  # pragma: no cover
    nxi = xi_tab.shape[0]
    fx = r / xi_step
    if fx >= nxi - 1:
        return xi_tab[nxi - 1]
    j0 = int(fx)
    return xi_tab[j0] + (fx - j0) * (xi_tab[j0 + 1] - xi_tab[j0])


@numba.njit(cache=True, inline="always")
def _ndtr(x):  # pragma: no cover
    return 0.5 * math.erfc(-x / math.sqrt(2.0))


#: Target echoes stronger than this (peak signal over its noise) take the fast path.
FAST_SNR = 30.0

#: Counters of the uniform that picks a rare bin's crossing and of the precision draw (above
#: every bin index).
_RARE_COUNTER = (1 << 24) - 1
_RANGE_COUNTER = (1 << 24) - 2


@numba.njit(cache=True, inline="always")
def _precision_m(snr, tab_snr, tab_sig, m):  # pragma: no cover
    # 1-sigma range precision at snr: log-log interpolation in the datasheet table (ascending
    # snr), extended beyond it with the table's end slopes (one point: sigma ~ snr^-0.62,
    # Ouster OS1's table)
    x = math.log(max(snr, 1e-6))
    if m == 1:
        return math.exp(tab_sig[0] - 0.62 * (x - tab_snr[0]))
    if x <= tab_snr[0]:
        j = 0
    elif x >= tab_snr[m - 1]:
        j = m - 2
    else:
        j = 0
        while tab_snr[j + 1] < x:
            j += 1
    f = (x - tab_snr[j]) / (tab_snr[j + 1] - tab_snr[j])
    return math.exp(tab_sig[j] + f * (tab_sig[j + 1] - tab_sig[j])) if m > 1 else 0.0


@numba.njit(cache=True, nogil=True)
def waveform_kernel(arr, scale_max, tanh_scale, is_int, int_lo, int_hi, reflectance, raw_k, seed, tau_pts, alpha, bin_m,
                    ctau_m, fog_mu, fog_cls, fog_cum, fog_top, fog_k0, fog_state, xi_tab,
                    xi_step, sigma0, shot_q, thr, clear_snr_min, ret_mode, min_range_m,
                    max_range_m, min_valid_r, apc_gain_max, apc_level, keep_lost, prec_snr,
                    prec_sig, out, out_src, out_ret, labels, row_labels):  # pragma: no cover
    # arr (N, F) input; out (2N, F) rows written (dual: up to 2 per beam); returns the row count.
    # fog_mu (M, K): mean fog echo of fog state m at raw bins fog_k0 + j (M = 1: homogeneous,
    # else fog_state[i] is beam i's state); fog_cls/fog_cum: bin classes and the cumulative
    # first-crossing probability of the rare bins (fogsim.lidar.received._window).
    # ret_mode 0 strongest, 1 last, 2 dual. labels: 0 unchanged 1 attenuated 2 fog 3 lost.
    n = arr.shape[0]
    ncol = arr.shape[1]
    per_beam = tau_pts.shape[0] == n and n > 0
    kf = fog_mu.shape[1]
    per_state = fog_state.shape[0] == n and n > 0
    nb_h = int(math.ceil(ctau_m / bin_m)) + 2
    buf = np.empty(kf + nb_h + 2)
    kbuf = np.empty(kf + nb_h + 2, np.int64)
    bufc = np.empty(nb_h + 2)
    kbufc = np.empty(nb_h + 2, np.int64)
    echoes = np.empty((8, 2))
    echc = np.empty((8, 2))
    sep_bins = ctau_m / bin_m
    cos_d = math.cos(math.pi * bin_m / ctau_m)
    sin_d = math.sin(math.pi * bin_m / ctau_m)
    nrow = 0
    n_fog = 0
    n_lost = 0
    n_invalid = 0
    s0sq = sigma0 * sigma0
    prec_n = prec_snr.shape[0]
    # one-point table: sigma(snr) = sigma_ref (snr_ref / snr)^0.62, sigma^2 = prec_c1 snr^-1.24
    prec_c1 = math.exp(2.0 * prec_sig[0] + 1.24 * prec_snr[0]) if prec_n == 1 else 0.0
    key_buf = np.empty(3, np.float64)
    for i in range(n):
        x = np.float64(arr[i, 0])
        y = np.float64(arr[i, 1])
        zz = np.float64(arr[i, 2])
        inten = np.float64(arr[i, 3])
        bkey = _point_key(seed, x, y, zz, key_buf)  # this point's noise stream
        r = math.sqrt(x * x + y * y + zz * zz)
        if r < min_valid_r:
            for c in range(ncol):
                out[nrow, c] = arr[i, c]
            out_src[nrow] = i
            out_ret[nrow] = 0
            labels[i] = 0
            row_labels[nrow] = 0
            nrow += 1
            n_invalid += 1
            continue
        # the linear intensity (waymo_tanh: stored tanh(raw), linear raw = arctanh)
        u = math.atanh(min(inten, _TANH_CAP)) if tanh_scale else inten / scale_max
        xi_r = _xi(xi_tab, xi_step, r)
        if reflectance:
            s_clear = u * xi_r / (r * r)
        else:
            s_clear = u / raw_k
        s_clear = max(s_clear, clear_snr_min * thr)
        tau = tau_pts[i] if per_beam else alpha * r
        s_hard = s_clear * math.exp(-2.0 * tau)
        st = fog_state[i] if per_state else 0
        kh0 = int(math.floor(r / bin_m)) + 1  # first bin after the echo starts (h(0) = 0)
        nfog = min(kf, kh0 - fog_k0) if kf > 0 else 0
        nfog = max(nfog, 0)
        # auto power: gain from the mean echoes at nominal power (the previous firing)
        g_f = 1.0
        g_c = 1.0
        if apc_gain_max > 1.0:
            strongest = s_hard
            for j in range(nfog):
                if fog_mu[st, j] > strongest:
                    strongest = fog_mu[st, j]
            g_f = min(max(apc_level * thr / strongest, 1.0), apc_gain_max)
            g_c = min(max(apc_level * thr / s_clear, 1.0), apc_gain_max)
        # can the fog change what is reported? (strongest: only if it can beat the hard echo;
        # last: only if the hard echo can be missed; dual: always)
        sh = s_hard * g_f
        sg_h = math.sqrt(s0sq + shot_q * sh)
        hard_sure = sh - 6.0 * sg_h > thr
        use_fog = nfog > 0
        if use_fog and ret_mode == 0 and hard_sure and sh - 6.0 * sg_h > fog_top[st]:
            use_fog = False
        if use_fog and ret_mode == 1 and hard_sure:
            use_fog = False
        nb = 0
        if use_fog:
            for j in range(nfog):
                c = fog_cls[st, j]
                mu = fog_mu[st, j] * g_f
                kbuf[j] = fog_k0 + j
                if c == 2:
                    buf[j] = mu + math.sqrt(s0sq + shot_q * mu) * _normal(bkey, 0, fog_k0 + j)
                else:
                    buf[j] = mu
            # at most one rare bin crosses: its first-crossing distribution
            c_end = fog_cum[st, nfog - 1]
            if c_end > 0.0:
                uu = _uniform(bkey, 0, _RARE_COUNTER)
                if uu < c_end:
                    lo_j = 0
                    hi_j = nfog - 1
                    while lo_j < hi_j:  # first j with cum[j] > uu
                        mid = (lo_j + hi_j) // 2
                        if fog_cum[st, mid] > uu:
                            hi_j = mid
                        else:
                            lo_j = mid + 1
                    mu = fog_mu[st, lo_j] * g_f
                    sg = math.sqrt(s0sq + shot_q * mu)
                    pa = _ndtr((thr - mu) / sg)
                    v = _uniform(bkey, 0, fog_k0 + lo_j)
                    buf[lo_j] = mu + sg * _ndtri(pa + v * (1.0 - pa))  # above the threshold
                    for jn in (lo_j - 1, lo_j + 1):  # its neighbours, for the parabola
                        if 0 <= jn < nfog and fog_cls[st, jn] != 2:
                            mun = fog_mu[st, jn] * g_f
                            buf[jn] = mun + math.sqrt(s0sq + shot_q * mun) * _normal(bkey, 0, fog_k0 + jn)
            nb = nfog
        # a strong target echo that the fog cannot reach (no fog sample next to it): detection
        # is certain (SNR > FAST_SNR) and its sampled-peak jitter is far below the datasheet
        # precision added below, so only its peak sample is drawn
        fast = sh > FAST_SNR * sg_h and (nb == 0 or fog_k0 + nb < kh0 - 1)
        if fast:
            z = _normal(bkey, 0, kh0)
            sc = s_clear * g_c
            a_f = sh + sg_h * z
            a_c = sc + math.sqrt(s0sq + shot_q * sc) * z
            ne = _peaks(buf, kbuf, nb, thr, sep_bins, echoes) if nb > 0 else 0
            pos = (r + ctau_m / 2.0) / bin_m
            if ne < echoes.shape[0]:
                echoes[ne, 0] = pos
                echoes[ne, 1] = a_f
                ne += 1
            rc_pos = pos
            ac = a_c
        else:
            # hard echo: bins kh0 .. while inside the pulse (raw range r .. r + ctau)
            nh = 0
            k = kh0
            th = math.pi * (k * bin_m - r) / ctau_m
            sn = math.sin(th)
            cs = math.cos(th)
            xk = k * bin_m - r
            # the recording was a detection: the noise of the sample nearest the echo's peak is drawn
            # conditioned on the clear-air sample crossing the threshold (the others unconditioned)
            k_pk = int(math.floor((r + ctau_m / 2.0) / bin_m + 0.5))
            while xk < ctau_m:
                h = sn * sn
                sn, cs = sn * cos_d + cs * sin_d, cs * cos_d - sn * sin_d  # sin(th + j dth)
                xk += bin_m
                sc = s_clear * g_c * h
                uk = _uniform(bkey, 0, k)
                z = _ndtri(uk)
                if k == k_pk:
                    sg_c = math.sqrt(s0sq + shot_q * sc)
                    zt = (thr - sc) / sg_c
                    if z < zt:  # not a detection in clear air: the draw conditioned on one
                        pa = _ndtr(zt)  # u < pa here; u / pa is uniform on (0, 1)
                        z = _ndtri(pa + (uk / pa) * (1.0 - pa))
                sf = s_hard * g_f * h
                buf[nb + nh] = sf + math.sqrt(s0sq + shot_q * sf) * z
                kbuf[nb + nh] = k
                bufc[nh] = sc + math.sqrt(s0sq + shot_q * sc) * z
                kbufc[nh] = k
                nh += 1
                k += 1
            ne = _peaks(buf, kbuf, nb + nh, thr, sep_bins, echoes)
            nc = _peaks(bufc, kbufc, nh, thr, sep_bins, echc)
            # clear-air peak of the hard echo (the recording): strongest in the hard window
            rc_pos = -1.0
            ac = 0.0
            for e in range(nc):
                if echc[e, 1] > ac:
                    ac = echc[e, 1]
                    rc_pos = echc[e, 0]
        # classify the echoes: hard if it lies in the hard window, else fog
        hard_e = -1
        fog_s = -1
        fog_l = -1
        hard_lo = r / bin_m
        for e in range(ne):
            pk = echoes[e, 0] * bin_m - ctau_m / 2.0  # peak-referenced range
            if echoes[e, 0] >= hard_lo:  # the target was reported in clear air: no range gate
                if hard_e < 0 or echoes[e, 1] > echoes[hard_e, 1]:
                    hard_e = e
                continue
            if pk < min_range_m or pk > max_range_m:
                continue
            if fog_s < 0 or echoes[e, 1] > echoes[fog_s, 1]:
                fog_s = e
            fog_l = e
        # the returns the sensor reports
        sel0 = -1
        sel1 = -1
        if ret_mode == 1:
            sel0 = hard_e if hard_e >= 0 else fog_l
        else:
            if hard_e >= 0 and (fog_s < 0 or echoes[hard_e, 1] >= echoes[fog_s, 1]):
                sel0 = hard_e
            else:
                sel0 = fog_s
            if ret_mode == 2:
                last_e = hard_e if hard_e >= 0 else fog_l
                if last_e != sel0:
                    sel1 = last_e
        if sel0 < 0:
            labels[i] = 3
            n_lost += 1
            if not keep_lost:
                continue
            for c in range(ncol):
                out[nrow, c] = arr[i, c]
            out[nrow, 3] = 0
            out_src[nrow] = i
            out_ret[nrow] = 0
            row_labels[nrow] = 3
            nrow += 1
            continue
        first = True
        for sel in (sel0, sel1):
            if sel < 0:
                continue
            for c in range(ncol):
                out[nrow, c] = arr[i, c]
            if sel == hard_e:
                if rc_pos >= 0.0 and ac > 0.0:
                    new_r = r + (echoes[sel, 0] - rc_pos) * bin_m
                    ratio = echoes[sel, 1] / ac
                else:
                    new_r = r
                    ratio = echoes[sel, 1] / (s_clear * g_c)
                # the datasheet's precision at the echo's SNR: the variance the fog adds
                if prec_n > 0 and echoes[sel, 1] < 0.999 * (ac if ac > 0.0 else s_clear * g_c):
                    a_f = echoes[sel, 1]
                    a_c = ac if ac > 0.0 else s_clear * g_c
                    snr_f = max(a_f, 1e-300) / math.sqrt(s0sq + shot_q * max(a_f, 0.0))
                    snr_c = a_c / math.sqrt(s0sq + shot_q * a_c)
                    if prec_n == 1:  # sigma^2 = c snr^-1.24
                        extra = prec_c1 * (math.pow(snr_f, -1.24) - math.pow(snr_c, -1.24))
                    else:
                        v_f = _precision_m(snr_f, prec_snr, prec_sig, prec_n)
                        v_c = _precision_m(snr_c, prec_snr, prec_sig, prec_n)
                        extra = v_f * v_f - v_c * v_c
                    if extra > 0.0:
                        zr = min(max(_normal(bkey, 0, _RANGE_COUNTER), -3.0), 3.0)
                        new_r += math.sqrt(extra) * zr
                new_r = min(max(new_r, min(min_range_m, r)), max(max_range_m, r))
                v = u * ratio
                lab = 1
            else:
                new_r = echoes[sel, 0] * bin_m - ctau_m / 2.0
                new_r = min(max(new_r, min_range_m), max_range_m)
                if reflectance:
                    v = echoes[sel, 1] * new_r * new_r / max(_xi(xi_tab, xi_step, new_r), 1e-3)
                else:
                    v = echoes[sel, 1] * raw_k
                lab = 2
            if tanh_scale:  # back to the stored tanh domain (a fog return capped at 1 as below)
                v = math.tanh(max(v, 0.0) if lab == 1 else min(max(v, 0.0), 1.0))
                if lab == 1 and ratio == 1.0:
                    v = inten  # tanh(arctanh(v)) is not always v to the last bit
            else:
                v = min(max(v, 0.0), 1.0) * scale_max
            f = new_r / r
            # an integer cloud: rounded and clipped to its dtype [int_lo, int_hi] (nothing wraps)
            out[nrow, 0] = min(max(np.rint(x * f), int_lo), int_hi) if is_int else x * f
            out[nrow, 1] = min(max(np.rint(y * f), int_lo), int_hi) if is_int else y * f
            out[nrow, 2] = min(max(np.rint(zz * f), int_lo), int_hi) if is_int else zz * f
            out[nrow, 3] = min(max(np.rint(v), int_lo), int_hi) if is_int else v
            if lab == 1 and out[nrow, 0] == arr[i, 0] and out[nrow, 1] == arr[i, 1] and \
                    out[nrow, 2] == arr[i, 2] and out[nrow, 3] == arr[i, 3]:
                lab = 0
            out_src[nrow] = i
            out_ret[nrow] = 0 if first else 1
            row_labels[nrow] = lab
            if first:
                labels[i] = lab
                if lab == 2:
                    n_fog += 1
            first = False
            nrow += 1
    return nrow, n_fog, n_lost, n_invalid
