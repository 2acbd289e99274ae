"""Fused single-pass numba kernel of the physical mode (see :mod:`fogsim.lidar.simulate`).

One loop over the points validates them (finite xyz, intensity inside the declared scale), applies
the hard attenuation, the detection threshold, the fog-return decision, bounded range noise and
writes the output row (an integer cloud's values rounded and clipped to its dtype: nothing wraps);
numpy is used for nothing else. Equations: ``simulate`` module docstring.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from fogsim.lidar._waveform_kernel import _TANH_CAP, _normal, _point_key


@numba.njit(cache=True, nogil=True, inline="always")
def _as_int(v, lo, hi):  # pragma: no cover - numba
    """``v`` rounded to the nearest integer and clipped to the output dtype's [lo, hi]."""
    return min(max(np.rint(v), lo), hi)


@numba.njit(cache=True, nogil=True)
def physical_kernel(arr, scale_max, tanh_scale, is_int, int_lo, int_hi, alpha, floor, clear_snr_min,
                    fog_r, fog_s, fog_possible, sep_m, strongest, min_valid_r, has_noise, seed,
                    range_acc_m, min_range_m,
                    max_range_m, out, labels, tau_pts, fog_r_pts, fog_s_pts):  # pragma: no cover
    # Homogeneous fog: alpha, fog_r, fog_s are the same for every beam (tau_pts etc. empty).
    # Heterogeneous fog: tau_pts[i] is the one-way optical depth to point i along its beam and
    # fog_r_pts / fog_s_pts its fog-return range and power from the local density.
    # Range noise (has_noise): one standard normal per point, counter-based and keyed by the seed
    # and the point's own x, y, z (_waveform_kernel._point_key): independent of the row, the row
    # order and the other rows. tanh_scale (waymo_tanh): the stored intensity is
    # tanh(raw); the linear quantity is arctanh(stored) and the output is tanh(linear * att).
    n = arr.shape[0]
    n_bad_xyz = 0
    i_min = math.inf
    i_max = -math.inf
    n_fog = 0
    n_lost = 0
    n_invalid = 0
    key_buf = np.empty(3, np.float64)
    per_beam = tau_pts.shape[0] == n and n > 0
    fog_r0, fog_s0, possible0 = fog_r, fog_s, fog_possible
    fog_int = min(fog_s * fog_r * fog_r, 1.0)
    var_fog = range_acc_m * range_acc_m / 2.0 * floor / fog_s if fog_s > 0 else 0.0
    for i in range(n):
        if per_beam:
            fog_r = fog_r_pts[i]
            fog_s = fog_s_pts[i]
            fog_possible = possible0 and fog_s >= floor and fog_r >= min_range_m
            fog_int = min(fog_s * fog_r * fog_r, 1.0)
            var_fog = range_acc_m * range_acc_m / 2.0 * floor / fog_s if fog_s > 0 else 0.0
        else:
            fog_r, fog_s, fog_possible = fog_r0, fog_s0, possible0
        x = np.float64(arr[i, 0])
        y = np.float64(arr[i, 1])
        zz = np.float64(arr[i, 2])
        inten = np.float64(arr[i, 3])
        for c in range(arr.shape[1]):
            out[i, c] = arr[i, c]
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(zz)):
            n_bad_xyz += 1
            continue
        if inten < i_min:
            i_min = inten
        if inten > i_max:
            i_max = inten
        r = math.sqrt(x * x + y * y + zz * zz)
        if r < min_valid_r:
            labels[i] = 0
            n_invalid += 1
            continue
        u = math.atanh(min(inten, _TANH_CAP)) if tanh_scale else inten / scale_max
        att = math.exp(-2.0 * tau_pts[i]) if per_beam else math.exp(-2.0 * alpha * r)
        zi = 0.0
        if has_noise:
            zi = min(max(_normal(_point_key(seed, x, y, zz, key_buf), 0, 0), -3.0), 3.0)
        s_clear = max(u / (r * r), clear_snr_min * floor)
        s_hard = s_clear * att
        hard_ok = s_hard >= floor
        is_fog = False
        if fog_possible and r - fog_r > sep_m:
            if strongest:
                is_fog = (fog_s > s_hard) or not hard_ok
            else:
                is_fog = not hard_ok
        if is_fog:
            new_r = fog_r
            if has_noise:
                new_r = min(max(fog_r + math.sqrt(var_fog) * zi, min_range_m), max_range_m)
            f = new_r / r
            out[i, 0] = _as_int(x * f, int_lo, int_hi) if is_int else x * f
            out[i, 1] = _as_int(y * f, int_lo, int_hi) if is_int else y * f
            out[i, 2] = _as_int(zz * f, int_lo, int_hi) if is_int else zz * f
            v = math.tanh(fog_int) if tanh_scale else fog_int * scale_max
            out[i, 3] = _as_int(v, int_lo, int_hi) if is_int else v
            labels[i] = 2
            n_fog += 1
        elif not hard_ok:
            out[i, 3] = 0
            labels[i] = 3
            n_lost += 1
        else:
            if tanh_scale:  # tanh(arctanh(v)) is not always v to the last bit: att 1 keeps v
                v = math.tanh(u * att) if att != 1.0 else inten
            else:
                v = u * att * scale_max
            out[i, 3] = _as_int(v, int_lo, int_hi) if is_int else v
            labels[i] = 1
            if has_noise:
                var_h = range_acc_m * range_acc_m / 2.0 * (floor / s_hard - floor / s_clear)
                if var_h > 0:
                    d = math.sqrt(var_h) * zi
                    # bounded noise: never across the sensor's range limits, and a point
                    # recorded outside them is not pulled to them (as the waveform mode)
                    new_r = min(max(r + d, min(min_range_m, r)), max(max_range_m, r))
                    f = new_r / r
                    out[i, 0] = _as_int(x * f, int_lo, int_hi) if is_int else x * f
                    out[i, 1] = _as_int(y * f, int_lo, int_hi) if is_int else y * f
                    out[i, 2] = _as_int(zz * f, int_lo, int_hi) if is_int else zz * f
            if out[i, 3] == arr[i, 3] and out[i, 0] == arr[i, 0] and out[i, 1] == arr[i, 1] \
                    and out[i, 2] == arr[i, 2]:
                labels[i] = 0
    return n_bad_xyz, i_min, i_max, n_fog, n_lost, n_invalid


@numba.njit(cache=True, nogil=True)
def soft_return_table_kernel(alpha, lo, inv_d, log_grid, tab_r, tab_s, back_per_alpha, fog_r, fog_s):  # pragma: no cover
    # fog_r[i], fog_s[i]: the soft-return range and power at extinction alpha[i] > 0 (0 where
    # alpha[i] <= 0), interpolated in a table of len(tab_r) nodes at lo + k / inv_d (log_grid:
    # of log(alpha), and tab_s holds log powers; else of alpha itself); times the backscatter
    # back_per_alpha * alpha (linear in the extinction).
    m = tab_r.shape[0] - 1
    for i in range(alpha.shape[0]):
        a = alpha[i]
        pos = a > 0.0
        x = ((math.log(a) if log_grid else a) - lo) * inv_d if pos else 0.0
        x = min(max(x, 0.0), np.float64(m))
        k = min(int(x), max(m - 1, 0))
        f = x - k if m > 0 else 0.0
        k1 = k + 1 if m > 0 else k
        r = tab_r[k] + f * (tab_r[k1] - tab_r[k])
        s = tab_s[k] + f * (tab_s[k1] - tab_s[k])
        if log_grid:
            s = math.exp(s)
        fog_r[i] = r if pos else 0.0
        fog_s[i] = s * back_per_alpha * a if pos else 0.0
