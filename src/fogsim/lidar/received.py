r"""The received-signal mode of :func:`fogsim.lidar.fog_points` (``mode='waveform'``).

Each beam's received waveform -- hard echo + fog backscatter resolved in range + receiver noise
(:mod:`fogsim.lidar.waveform`) -- is sampled on the sensor's range bins and detected as a sensor
does: threshold crossing, peak finding, then the strongest, last or both (dual) returns
(:mod:`fogsim.lidar._waveform_kernel`). Noise is stochastic per beam through an explicit seed, so
the onset of fog returns is gradual and clutter spreads in range.

This module only prepares the per-fog tables (fog echo on the range bins, which bins need noise,
the overlap table) and calls the kernel; the physics is in :mod:`fogsim.lidar.waveform`.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from fogsim.lidar.pulse import SPEED_OF_LIGHT_M_PER_S
from fogsim.lidar.waveform import (ReceiverGeometry, default_range_bin_m, fog_waveform,
                                   receiver_noise)

#: A sample whose mean is more than this many standard deviations from the threshold is taken as
#: certainly above or below it (probability < 1e-9): it gets no noise draw.
CERTAIN_SIGMA = 6.0
_XI_STEP_M = 0.02


@lru_cache(maxsize=256)
def _fog_bins(alpha: float, beta: float, tau_h_s: float, geom: ReceiverGeometry, bin_m: float,
              r_max: float) -> np.ndarray:
    """Mean fog echo at raw bins 0 .. r_max / bin_m (read-only)."""
    k = np.arange(int(math.ceil(r_max / bin_m)) + 1)
    mu = fog_waveform(k * bin_m, alpha, beta, tau_h_s, geom)
    mu.setflags(write=False)
    return mu


#: Bins whose crossing probability is below this are "rare" bins: at most one of them crosses
#: per beam, drawn from their first-crossing distribution (two crossings have probability
#: below LOW_P^2 and do not change the echo found).
LOW_P = 0.02


def _window(mus: list[np.ndarray], noise, gain_max: float):
    """Fog window of each fog state: first bin, means (M, K), bin classes (M, K), cumulative
    first-crossing probability of the rare bins (M, K) and the largest possible fog sample (M,).

    Classes: 0 below (never crosses), 1 rare (crosses with probability < :data:`LOW_P`, drawn by
    the first-crossing distribution), 2 drawn (noise drawn explicitly), 3 above (surely above the
    threshold and never the echo's peak: its mean is used). With automatic power (gains up to
    ``gain_max``) every live bin is drawn.
    """
    from scipy.special import ndtr

    thr, s0, q = noise.threshold, noise.sigma0, noise.shot_q
    # a bin is live when the fog raises its chance to cross the threshold to at least ten times
    # the noise-only false-alarm rate (and 1e-6): false alarms in empty bins are not modelled
    p_live = max(10.0 * float(ndtr(-thr / s0)), 1e-6)
    lo, hi = None, None
    for mu in mus:
        top = mu * gain_max
        sg = np.sqrt(s0 * s0 + q * top)
        live = np.flatnonzero(ndtr((top - thr) / sg) >= p_live)
        if live.size:
            a, b = int(live[0]) - 1, int(live[-1]) + 2
            lo = a if lo is None else min(lo, a)
            hi = b if hi is None else max(hi, b)
    m = len(mus)
    if lo is None:
        z = np.zeros((m, 0))
        return 0, z, np.zeros((m, 0), np.int8), z.copy(), np.zeros(m)
    lo = max(lo, 0)
    hi = min(hi, min(mu.size for mu in mus))
    tab = np.ascontiguousarray(np.stack([mu[lo:hi] for mu in mus]))
    cls = np.zeros(tab.shape, np.int8)
    cum = np.zeros(tab.shape)
    top_max = np.zeros(m)
    for s_, mu in enumerate(tab):
        top = mu * gain_max
        sg = np.sqrt(s0 * s0 + q * top)
        p = ndtr((top - thr) / sg)
        top_max[s_] = float(np.max(top + CERTAIN_SIGMA * sg, initial=0.0))
        live = p >= p_live
        surely_above = top - CERTAIN_SIGMA * sg > thr
        could_peak = np.zeros_like(live)
        if surely_above.any():
            could_peak = top + CERTAIN_SIGMA * sg >= float(np.max(top - CERTAIN_SIGMA * sg))
        if gain_max > 1.0:
            c = np.where(live, 2, 0)
        else:
            c = np.where(live & (p < LOW_P), 1, np.where(live, 2, 0))
            c = np.where(surely_above & ~could_peak, 3, c)
            # the parabola's neighbours of a bin that can hold the peak are drawn too
            peakish = could_peak | ((c == 2) & ~surely_above)
            nb = np.zeros_like(peakish)
            nb[1:] |= peakish[:-1]
            nb[:-1] |= peakish[1:]
            c = np.where(nb & (c == 3), 2, c)
        cls[s_] = c
        pr = np.where(c == 1, p, 0.0)
        cum[s_] = 1.0 - np.cumprod(1.0 - pr)
    return lo, tab, cls, cum, top_max


@lru_cache(maxsize=64)
def _xi_table(geom: ReceiverGeometry, r_end: float) -> np.ndarray:
    r = np.arange(0.0, r_end + _XI_STEP_M, _XI_STEP_M)
    t = geom.overlap(r)
    t.setflags(write=False)
    return t


#: Photo-electrons of the peak sample at a stored raw intensity of 1 (the full stored value):
#: the 16-bit photon count of Ouster's ``signal`` field, 2^16 - 1.
RAW_SIGNAL_FULL_COUNTS = 65535.0


def raw_signal_scale_m2(noise) -> float:
    r"""The default raw-signal scale K, m^2: stored linear intensity per unit received signal.

    For ``intensity_kind='raw'`` (the Ouster presets: a cloud whose intensity column is
    Ouster's ``signal``, photon counts), a stored intensity u on [0, 1] (the stored value over
    its scale's full value: uint16 / 65535, ...; ``waymo_tanh``: arctanh of it) is taken as the
    peak signal S of the beam's echo (normalised units, 1/m^2: rho xi(r) / r^2 for a Lambertian
    target in clear air) through

    .. math:: u = K S, \qquad K = \frac{1}{q\,N_{full}} = \frac{n_e}{S_{det}\,N_{full}},

    q the receiver's signal per photo-electron (:func:`fogsim.lidar.waveform.receiver_noise`:
    :math:`q = S_{det}/n_e`, :math:`S_{det} = \rho_{det}/r_{det}^2` the datasheet floor,
    :math:`n_e` = ``electrons_at_floor``, 100 by default) and :math:`N_{full}` =
    :data:`RAW_SIGNAL_FULL_COUNTS` photo-electrons at u = 1: a stored uint16 count is one
    photo-electron of the peak sample, and the datasheet target at the floor stores
    :math:`n_e` = 100 counts. ``os1-64``/``os1-128`` (10 % at 45 m): K = 30.9 m^2; the Gen1
    presets (10 % at 40 m): 24.4 m^2. Fog-return intensities are K times their echo's
    amplitude. The scale is an assumption (Ouster's signal accumulates several shots; how many
    photons a count is, is unverified): ``raw_scale_m2`` sets it for a dataset of another
    calibration. It depends on the preset and the receiver model only, never on the scan, so
    cropping or removing rows changes no other beam's result.

    Parameters
    ----------
    noise : ReceiverNoise
        The receiver noise of the preset (:func:`fogsim.lidar.waveform.receiver_noise`; its
        ``shot_q``).
    """
    return 1.0 / (float(noise.shot_q) * RAW_SIGNAL_FULL_COUNTS)


def fog_waveform_mode(arr, fog, sensor, scale_max, is_int, rng, cfg, medium=None,
                      sensor_to_world=None, int_range=(-math.inf, math.inf), tanh_scale=False):
    """Run the received-signal model on a validated cloud (see :func:`fogsim.lidar.fog_points`).

    ``int_range``: the (min, max) an integer cloud's dtype holds; written values are clipped to
    it. Returns (out, labels, kept, info, source_rows, return_index, row_labels).
    """
    from fogsim.lidar._waveform_kernel import waveform_kernel
    from fogsim.lidar.simulate import MIN_VALID_RANGE_M, _beams_through

    from fogsim.errors import FogsimInputError

    n = arr.shape[0]
    modes = tuple(getattr(sensor, "return_modes", ()) or ())
    if modes and cfg.return_mode not in modes:
        raise FogsimInputError(f"return_mode={cfg.return_mode!r}: the {sensor.model} "
                               f"({sensor.name}) reports {' or '.join(modes)} returns only")
    geom = ReceiverGeometry.of(sensor)
    noise = receiver_noise(sensor, threshold_sigma=cfg.threshold_sigma, ambient_lux=cfg.ambient_lux,
                           electrons_at_floor=cfg.electrons_at_floor)
    tau_h = sensor.tau_h_s
    ctau = SPEED_OF_LIGHT_M_PER_S * tau_h
    bin_m = cfg.range_bin_m or default_range_bin_m(tau_h)
    auto = sensor.auto_power if cfg.auto_power is None else cfg.auto_power
    gain_max = float(cfg.auto_power_max_gain) if auto else 1.0
    lam = sensor.wavelength_nm
    r_max = float(min(sensor.max_range_m, 250.0)) + ctau
    tau_pts = np.zeros(0)
    a_idx = np.zeros(0, np.int64)
    alpha = float(fog.sigma_t_at(lam))
    if medium is not None:
        tau_pts, _, _, a_near = _beams_through(medium, arr, sensor, sensor_to_world, 1.0, "peak",
                                               cfg.field_beams)
        back_per_alpha = fog.beta_back_at(lam) / max(alpha, 1e-300) if alpha > 0 else 0.0
        pos = a_near[a_near > 0]
        if pos.size == 0:
            mus = [np.zeros(int(math.ceil(r_max / bin_m)) + 1)]
            a_idx = np.zeros(n, np.int64)
        else:
            lo_a, hi_a = float(pos.min()), float(pos.max())
            grid = np.geomspace(lo_a, hi_a, 48) if hi_a > lo_a * 1.0001 else np.array([lo_a])
            mus = [_fog_bins(float(a), float(a * back_per_alpha), tau_h, geom, bin_m, r_max)
                   for a in grid]
            if grid.size > 1:
                x = (np.log(np.maximum(a_near, lo_a)) - math.log(lo_a)) / \
                    (math.log(hi_a) - math.log(lo_a)) * (grid.size - 1)
                a_idx = np.clip(np.rint(x), 0, grid.size - 1).astype(np.int64)
            else:
                a_idx = np.zeros(n, np.int64)
            if np.any(a_near <= 0):  # beams through clear air near the sensor: no fog echo
                mus = [np.zeros_like(mus[0])] + mus
                a_idx = np.where(a_near > 0, a_idx + 1, 0)
        if len(mus) == 1:
            a_idx = np.zeros(0, np.int64)
    else:
        mus = [_fog_bins(alpha, float(fog.beta_back_at(lam)), tau_h, geom, bin_m, r_max)]
    k0, fog_tab, fog_cls, fog_cum, fog_top = _window(mus, noise, gain_max)
    full = geom.full_overlap_m
    xi_tab = np.ascontiguousarray(_xi_table(geom, float(min(full if math.isfinite(full) else 300.0,
                                                            300.0)) + 1.0))
    kind = cfg.intensity_kind or sensor.intensity_kind
    reflectance = kind != "raw"
    # raw signal: one scale per preset (or the caller's), never one from the scan, so that each
    # beam's result depends on that beam alone
    override = cfg.raw_scale_m2
    raw_k = 1.0
    if not reflectance:
        raw_k = float(override) if override is not None else raw_signal_scale_m2(noise)
    if rng is None:
        rng = np.random.default_rng(0)
    seed = np.uint64(int(rng.integers(0, 2 ** 63)))
    rows = 2 * n if cfg.return_mode == "dual" else n
    out = np.empty((rows, arr.shape[1]), arr.dtype)
    src = np.empty(rows, np.int64)
    ret = np.empty(rows, np.uint8)
    labels = np.empty(n, np.uint8)
    row_labels = np.empty(rows, np.uint8)
    ret_mode = {"strongest": 0, "last": 1, "dual": 2}[cfg.return_mode]
    table = sorted(getattr(sensor, "accuracy_snr", ()) or ())
    prec_snr = np.log(np.array([t[0] for t in table], np.float64))
    prec_sig = np.log(np.array([t[1] for t in table], np.float64))
    nrow, n_fog, n_lost, n_invalid = waveform_kernel(
        np.ascontiguousarray(arr), float(scale_max), bool(tanh_scale), bool(is_int), float(int_range[0]),
        float(int_range[1]), reflectance, raw_k, seed,
        np.ascontiguousarray(tau_pts, np.float64), alpha, float(bin_m), float(ctau), fog_tab,
        fog_cls, fog_cum, fog_top, int(k0), np.ascontiguousarray(a_idx),
        xi_tab, _XI_STEP_M, noise.sigma0, noise.shot_q, noise.threshold, float(cfg.clear_snr_min),
        ret_mode, float(sensor.min_range_m), float(sensor.max_range_m), MIN_VALID_RANGE_M,
        gain_max, float(cfg.auto_power_level), cfg.lost == "keep", prec_snr, prec_sig, out, src,
        ret, labels, row_labels)
    if nrow < rows:
        out, src, ret, row_labels = out[:nrow], src[:nrow], ret[:nrow], row_labels[:nrow]
        if cfg.return_mode == "dual":  # do not hold on to the 2N buffer
            out, src, ret, row_labels = out.copy(), src.copy(), ret.copy(), row_labels.copy()
    kept = labels != 3 if cfg.lost == "drop" else np.ones(n, bool)
    info = {"mode": "waveform", "sensor": sensor.name, "alpha_per_m": alpha if medium is None else math.nan,
            "beta_back_per_m_sr": float(fog.beta_back_at(lam)) if medium is None else math.nan,
            "threshold_per_m2": noise.threshold, "noise_sigma0_per_m2": noise.sigma0,
            "shot_q_per_m2": noise.shot_q, "range_bin_m": float(bin_m),
            "full_overlap_m": float(full), "auto_power": bool(auto),
            "fog_window_m": [float(k0 * bin_m), float((k0 + fog_tab.shape[1]) * bin_m)],
            "return_mode": cfg.return_mode, "num_fog": int(n_fog), "num_lost": int(n_lost),
            "num_invalid": int(n_invalid), "num_rows": int(out.shape[0]),
            "intensity_kind": kind, "raw_scale_m2": math.nan if reflectance else raw_k}
    return out, labels, kept, info, src, ret, row_labels


__all__ = ["CERTAIN_SIGMA", "RAW_SIGNAL_FULL_COUNTS", "fog_waveform_mode", "raw_signal_scale_m2"]
