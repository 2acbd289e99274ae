"""Image sensor in electrons (fogsim.camera.sensor): the photon-transfer proof and the noise model.

The central check closes the loop of EMVA 1288: flat fields simulated by ``capture_raw`` at many
exposures, analysed by ``photon_transfer``, give back the gain, read noise and full well the sensor
was configured with (docs/camera_sensor.md#photon-transfer-proof).
"""

from __future__ import annotations

import math
from dataclasses import fields, replace

import numpy as np
import pytest
from scipy import stats

from fogsim.camera.sensor import (
    PHOTONS_PER_LUX_S_PER_UM2,
    SENSOR_PRESETS,
    SensorParams,
    _check_sources,
    capture_raw,
    electrons_per_lux_s_from_pixel,
    fixed_pattern,
    photon_transfer,
    sample_sensor_params,
    sensor_exposure_lux_s,
    sensor_preset,
)
from fogsim.errors import FogsimInputError

SHAPE = (256, 256)

#: The PTC sensor: a realistic CMOS with every fixed-pattern term on (they must cancel in the
#: pair differences) and a small dark current.
PTC_SENSOR = SensorParams(
    electrons_per_lux_s=10000.0, full_well_e=20000.0, read_noise_e=3.0, dark_current_e_per_s=10.0,
    exposure_s=0.02, prnu_fraction=0.005, dsnu_e=1.0, row_fpn_e=0.5, column_fpn_e=0.5,
    hot_pixel_fraction=0.0, adc_bits=12, black_level_dn=64, fixed_pattern_seed=7)

#: Exposures as fractions of the saturation exposure: 0-70 % for the gain fit, dense near 1.
PTC_FRACTIONS = np.array([0.02, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.96, 0.97,
                          0.98, 0.99, 1.0, 1.01, 1.02, 1.05, 1.1, 1.2, 1.5])


PTC_SHAPE = (512, 512)


def _ptc(params: SensorParams, seed: int = 1):
    rng = np.random.default_rng(seed)
    hsat = params.saturation_exposure_lux_s
    expo = PTC_FRACTIONS * hsat
    flats = np.array([[capture_raw(np.full(PTC_SHAPE, h), params, rng).dn for _ in range(2)]
                      for h in expo])
    dark = np.array([capture_raw(np.zeros(PTC_SHAPE), params, rng).dn for _ in range(2)])
    return photon_transfer(flats, dark, exposures_lux_s=expo)


@pytest.mark.parametrize("analog_gain", [1.0, 2.0])
def test_photon_transfer_gives_back_gain_read_noise_and_full_well(analog_gain):
    params = replace(PTC_SENSOR, iso=PTC_SENSOR.base_iso * analog_gain)
    r = _ptc(params)
    assert len(PTC_FRACTIONS) >= 8 and r.saturation_reached
    assert r.conversion_gain_dn_per_e == pytest.approx(params.conversion_gain_dn_per_e, rel=0.05)
    # the PTC measures the whole temporal dark noise (read + dark shot); both are within 5 %
    assert r.read_noise_e == pytest.approx(params.dark_noise_e, rel=0.05)
    assert r.read_noise_e == pytest.approx(params.read_noise_e, rel=0.05)
    # saturation capacity: the full well at the base ISO, the ADC range above it
    capacity = min(params.full_well_e, params.gain_e_per_dn * (params.white_level_dn - params.black_level_dn))
    assert r.full_well_e == pytest.approx(capacity, rel=0.05)
    assert r.full_well_from_mean_e == pytest.approx(capacity, rel=0.05)
    assert r.responsivity_e_per_lux_s == pytest.approx(params.electrons_per_lux_s, rel=0.02)
    assert r.fit_mask.sum() >= 5


def test_photon_transfer_without_exposures_and_per_level_darks():
    rng = np.random.default_rng(3)
    p = PTC_SENSOR
    expo = PTC_FRACTIONS * p.saturation_exposure_lux_s
    flats = np.array([[capture_raw(np.full((64, 64), h), p, rng).dn for _ in range(2)] for h in expo])
    darks = np.array([[capture_raw(np.zeros((64, 64)), p, rng).dn for _ in range(2)] for _ in expo])
    r = photon_transfer(flats[::-1], darks)  # any order of the levels
    assert r.responsivity_e_per_lux_s is None
    assert r.conversion_gain_dn_per_e == pytest.approx(p.conversion_gain_dn_per_e, rel=0.05)
    assert r.full_well_e == pytest.approx(p.full_well_e, rel=0.05)


def test_photon_transfer_flags_a_series_that_never_saturates():
    rng = np.random.default_rng(4)
    p = PTC_SENSOR
    expo = np.linspace(0.05, 0.6, 8) * p.saturation_exposure_lux_s
    flats = np.array([[capture_raw(np.full((64, 64), h), p, rng).dn for _ in range(2)] for h in expo])
    dark = np.array([capture_raw(np.zeros((64, 64)), p, rng).dn for _ in range(2)])
    assert not photon_transfer(flats, dark).saturation_reached


def test_zero_exposure_gives_the_dark_frame_statistics():
    p = SensorParams(electrons_per_lux_s=10000.0, full_well_e=8000.0, read_noise_e=3.0,
                     dark_current_e_per_s=100.0, exposure_s=0.1, dsnu_e=1.5, row_noise_e=0.6,
                     column_noise_e=0.4, row_fpn_e=0.5, column_fpn_e=0.7, adc_bits=12,
                     black_level_dn=128, fixed_pattern_seed=11)
    r = capture_raw(np.zeros((512, 512)), p, np.random.default_rng(0), return_electrons=True)
    g = p.gain_e_per_dn
    dark_e = p.dark_signal_e
    assert dark_e == pytest.approx(10.0)
    # mean = black level + dark signal (the offsets have zero mean over the frame)
    assert r.dn.mean() == pytest.approx(p.black_level_dn + dark_e / g, abs=0.05)
    # std = read noise combined with dark shot noise, DSNU, row/column noise and offsets, + 1 DN quantisation
    var_e = (p.read_noise_e ** 2 + dark_e + p.dsnu_e ** 2 + p.row_noise_e ** 2 + p.column_noise_e ** 2
             + p.row_fpn_e ** 2 + p.column_fpn_e ** 2)
    assert r.dn.astype(float).std() == pytest.approx(math.sqrt(var_e / g ** 2 + 1 / 12), rel=0.03)
    assert r.electrons.std() == pytest.approx(math.sqrt(var_e), rel=0.03)
    assert r.raw_normalised.mean() == pytest.approx(dark_e / g / (p.white_level_dn - p.black_level_dn), rel=0.02)
    assert r.dn.dtype == np.uint16 and r.raw_normalised.dtype == np.float32


def _pure_shot(**kw) -> SensorParams:
    base = {"electrons_per_lux_s": 1000.0, "full_well_e": 1e6, "read_noise_e": 0.0,
            "dark_current_e_per_s": 0.0, "prnu_fraction": 0.0, "dsnu_e": 0.0, "adc_bits": 16,
            "black_level_dn": 0}
    base.update(kw)
    return SensorParams(**base)


@pytest.mark.parametrize("mean_e", [0.3, 4.0, 12.0, 40.0, 300.0, 3000.0, 30000.0])
def test_poisson_variance_equals_mean_in_electrons(mean_e):
    p = _pure_shot()
    r = capture_raw(np.full((512, 512), mean_e / p.electrons_per_lux_s), p, np.random.default_rng(5),
                    return_electrons=True)
    e = r.electrons.astype(np.float64)
    n = e.size
    assert e.mean() == pytest.approx(mean_e, abs=5 * math.sqrt(mean_e / n))
    # var of the sample variance of a Poisson: (mu + 2 mu^2) / n; 5 sigma
    assert e.var() == pytest.approx(mean_e, abs=5 * math.sqrt((mean_e + 2 * mean_e ** 2) / n))


@pytest.mark.parametrize("mean_e", [0.3, 4.0, 12.0, 14.9, 15.0, 40.0, 300.0])
def test_poisson_draw_is_exact_below_the_gaussian_threshold(mean_e):
    # both samplers (inversion below 15 e-, PTRS above) against the Poisson pmf: chi-square
    p = _pure_shot()
    r = capture_raw(np.full((256, 256), mean_e / p.electrons_per_lux_s), p, np.random.default_rng(6),
                    return_electrons=True, gaussian_above_e=1000.0)
    k = r.electrons.astype(np.int64).ravel()
    assert np.array_equal(k, r.electrons.ravel())  # integer counts
    lo, hi = int(stats.poisson.ppf(1e-4, mean_e)), int(stats.poisson.isf(1e-4, mean_e))
    edges = np.arange(lo, hi + 2)
    obs = np.array([np.sum(k < lo)] + list(np.histogram(k, edges)[0]) + [np.sum(k > hi)])
    cdf = stats.poisson.cdf(edges - 1, mean_e)
    prob = np.concatenate([[cdf[0]], np.diff(cdf), [1 - cdf[-1]]])
    exp = prob * k.size
    keep = exp > 5
    obs_k = np.append(obs[keep], obs[~keep].sum())
    exp_k = np.append(exp[keep], exp[~keep].sum())
    chi2 = float(np.sum((obs_k - exp_k) ** 2 / np.maximum(exp_k, 1e-12)))
    assert stats.chi2.sf(chi2, len(obs_k) - 1) > 1e-4


@pytest.mark.parametrize("read_e", [0.0, 3.0])
@pytest.mark.parametrize("mean_e", [120.0, 400.0])
def test_gaussian_branch_has_the_poisson_skewness(mean_e, read_e):
    # above gaussian_above_e (default 100 e-) the draw is a Cornish-Fisher corrected Gaussian:
    # mean, variance and third cumulant of Poisson(mu) + N(0, read^2) (kappa_3 = mu); a plain
    # Gaussian would have skewness 0, 8 standard errors below the Poisson's at 120 e-
    p = _pure_shot(read_noise_e=read_e)
    e = capture_raw(np.full((1024, 1024), mean_e / p.electrons_per_lux_s), p,
                    np.random.default_rng(11), return_electrons=True).electrons.astype(np.float64)
    assert not np.array_equal(e, np.round(e))  # the Gaussian branch (continuous)
    n, var = e.size, mean_e + read_e ** 2
    assert e.mean() == pytest.approx(mean_e, abs=5 * math.sqrt(var / n))
    assert e.var() == pytest.approx(var, abs=5 * math.sqrt(2 * var ** 2 / n))
    skew = stats.skew(e.ravel())
    assert skew == pytest.approx(mean_e / var ** 1.5, abs=5 * math.sqrt(6 / n))


def test_gaussian_approximation_threshold_is_tested_and_switchable():
    p = _pure_shot()
    h = np.full((512, 512), 3000.0 / p.electrons_per_lux_s)
    gauss = capture_raw(h, p, np.random.default_rng(7), return_electrons=True).electrons
    exact = capture_raw(h, p, np.random.default_rng(7), return_electrons=True,
                        gaussian_above_e=math.inf).electrons
    assert not np.array_equal(gauss, np.round(gauss))  # continuous: the Gaussian branch
    assert np.array_equal(exact, np.round(exact))      # integer: exact Poisson
    for e in (gauss, exact):
        assert e.astype(float).var() == pytest.approx(3000.0, rel=0.02)
        assert e.astype(float).mean() == pytest.approx(3000.0, abs=0.6)
    # the Gaussian branch next to the full well still clips at it
    q = replace(p, full_well_e=3100.0)
    e = capture_raw(h, q, np.random.default_rng(8), return_electrons=True).electrons
    assert e.max() <= 3100.0 and (e == 3100.0).mean() == pytest.approx(stats.norm.sf(100 / math.sqrt(3000)), abs=0.01)


def test_same_seed_same_fixed_pattern_other_rng_other_temporal_noise():
    p = SensorParams(prnu_fraction=0.05, dsnu_e=2.0, hot_pixel_fraction=0.01,
                     hot_pixel_dark_current_e_per_s=2000.0, row_fpn_e=1.0, column_fpn_e=1.0,
                     fixed_pattern_seed=42)
    a, b = fixed_pattern(p, SHAPE), fixed_pattern(replace(p, prnu_fraction=0.02), SHAPE)
    for name in ("prnu_z", "dsnu_z", "hot_u", "row_z", "column_z"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    c = fixed_pattern(replace(p, fixed_pattern_seed=43), SHAPE)
    assert not np.array_equal(a.prnu_z, c.prnu_z) and not np.array_equal(a.hot_mask(p), c.hot_mask(p))
    assert a.hot_mask(p).mean() == pytest.approx(0.01, abs=0.002)
    assert a.prnu_gain(p).std() == pytest.approx(0.05, rel=0.02)

    h = np.full(SHAPE, 0.3 * p.saturation_exposure_lux_s)
    r1 = capture_raw(h, p, np.random.default_rng(1))
    r2 = capture_raw(h, p, np.random.default_rng(2))
    r1b = capture_raw(h, p, np.random.default_rng(1))
    assert np.array_equal(r1.dn, r1b.dn)          # reproducible from the rng
    assert not np.array_equal(r1.dn, r2.dn)        # other rng: other temporal noise
    # the frame average shows the sensor's PRNU: same pattern in every frame
    rng = np.random.default_rng(3)
    avg = np.mean([capture_raw(h, p, rng).dn.astype(float) for _ in range(8)], axis=0)
    expected = a.prnu_gain(p) * h * p.electrons_per_lux_s / p.gain_e_per_dn
    assert np.corrcoef(avg.ravel(), expected.ravel())[0, 1] > 0.9
    other = capture_raw(h, replace(p, fixed_pattern_seed=43), rng).dn.astype(float)
    assert np.corrcoef(other.ravel(), expected.ravel())[0, 1] < 0.1
    # hot pixels stand out in a dark frame, where the pattern puts them
    dark = capture_raw(np.zeros(SHAPE), replace(p, exposure_s=0.1), rng).dn
    hot = a.hot_mask(p)
    assert dark[hot].mean() > dark[~hot].mean() + 50


def test_dark_current_doubles_per_doubling_temperature():
    p = SensorParams(dark_current_e_per_s=100.0, exposure_s=0.5, read_noise_e=1.0, prnu_fraction=0.0,
                     temperature_c=25.0, dark_current_reference_c=25.0, dark_current_doubling_k=6.5)
    hot = replace(p, temperature_c=31.5)
    assert hot.dark_signal_e == pytest.approx(2 * p.dark_signal_e)
    assert replace(p, dark_current_doubling_k=None, temperature_c=60.0).dark_signal_e == p.dark_signal_e
    rng = np.random.default_rng(0)
    d1 = capture_raw(np.zeros(SHAPE), p, rng).dn.mean() - p.black_level_dn
    d2 = capture_raw(np.zeros(SHAPE), hot, rng).dn.mean() - p.black_level_dn
    assert d2 / d1 == pytest.approx(2.0, rel=0.02)


def test_clipping_at_full_well_and_adc_maximum():
    p = SensorParams(full_well_e=8000.0, read_noise_e=2.0, adc_bits=12, black_level_dn=64)
    big = np.full(SHAPE, 10 * p.saturation_exposure_lux_s)
    r = capture_raw(big, p, np.random.default_rng(0), return_electrons=True)
    assert r.dn.max() == 4095 and r.dn.dtype == np.uint16
    assert (r.electrons <= p.full_well_e + 6 * p.read_noise_e).all()     # charge clipped at the full well
    assert r.electrons.mean() == pytest.approx(p.full_well_e, abs=0.5)
    assert (r.dn >= 4095 - 6 * p.read_noise_e / p.gain_e_per_dn).all()
    assert r.raw_normalised.max() == pytest.approx(1.0)
    # at 8x the base ISO the ADC clips first, far below the full well
    q = replace(p, iso=8 * p.base_iso)
    r = capture_raw(big, q, np.random.default_rng(1), return_electrons=True)
    assert (r.dn == 4095).all()
    assert q.gain_e_per_dn * (4095 - 64) == pytest.approx(p.full_well_e / 8)
    # well below H_sat = 78 / S nothing clips, well above everything does
    for frac, clipped in ((0.7, 0.0), (1.3, 1.0)):
        r = capture_raw(np.full(SHAPE, frac * q.saturation_exposure_lux_s), q, np.random.default_rng(2))
        assert (r.dn == 4095).mean() == pytest.approx(clipped, abs=1e-3)
    # the ADC clips at 0 below the black level
    z = replace(p, black_level_dn=0, read_noise_e=5.0, dark_current_e_per_s=0.0)
    r = capture_raw(np.zeros(SHAPE), z, np.random.default_rng(3))
    assert r.dn.min() == 0 and (r.dn == 0).mean() > 0.3 and r.raw_normalised.min() == 0.0


def test_iso_doubling_halves_electrons_per_dn():
    p = SensorParams()
    q = replace(p, iso=2 * p.base_iso)
    assert q.gain_e_per_dn == pytest.approx(p.gain_e_per_dn / 2)
    assert q.conversion_gain_dn_per_e == pytest.approx(2 * p.conversion_gain_dn_per_e)
    assert q.saturation_exposure_lux_s == pytest.approx(p.saturation_exposure_lux_s / 2)
    assert q.analog_gain == pytest.approx(2.0) and p.analog_gain == pytest.approx(1.0)
    h = np.full(SHAPE, 0.2 * p.saturation_exposure_lux_s)
    a = capture_raw(h, p, np.random.default_rng(0)).dn.mean() - p.black_level_dn
    b = capture_raw(h, q, np.random.default_rng(0)).dn.mean() - p.black_level_dn
    assert b / a == pytest.approx(2.0, rel=0.005)
    # S = 78 / H_sat: the base ISO is the speed whose H_sat fills the full well
    assert p.base_iso * p.full_well_e / p.electrons_per_lux_s == pytest.approx(78.0)


def test_sensor_exposure_sunny_16_by_hand():
    # EV 15 at ISO 100: a reflected-light meter with K = 12.5 reads L = 2^(EV - 3) = 4096 cd/m^2
    # and sets N^2 / t = L S / K = 2^15, e.g. f/16 at 1/128 s
    lum, n, t, tr = 2.0 ** 12, 16.0, 1.0 / 128.0, 0.9
    assert math.log2(n * n / t) == pytest.approx(15.0)
    by_hand = math.pi / 4 * 4096 * (1 / 128) * 0.9 / 256   # = 0.0883573 lux s
    assert by_hand == pytest.approx(0.0883573, rel=1e-6)
    assert sensor_exposure_lux_s(lum, t, n, tr) == pytest.approx(by_hand, rel=1e-12)
    # the same as (pi / 4) T K / S: the metered exposure does not depend on the scene
    assert sensor_exposure_lux_s(lum, t, n, tr) == pytest.approx(math.pi / 4 * 0.9 * 12.5 / 100)
    # a saturation-based ISO 100 sensor puts it at 11.3 % of its saturation exposure 78 / 100
    assert sensor_exposure_lux_s(lum, t, n, tr) / (78 / 100) == pytest.approx(0.1133, abs=1e-4)
    arr = sensor_exposure_lux_s(np.array([[0.0, 4096.0], [8192.0, 1.0]]), t, n)
    assert arr.shape == (2, 2) and arr[1, 0] == pytest.approx(2 * arr[0, 1]) and arr[0, 0] == 0
    assert isinstance(sensor_exposure_lux_s(1.0, 1.0, 1.0), float)


def test_electrons_per_lux_s_from_pixel_pitch_and_qe():
    # 1 lux of 540 THz light = 1/683 W/m^2; photons of h * 540 THz: 4092 per um^2 per lux-s
    assert PHOTONS_PER_LUX_S_PER_UM2 == pytest.approx(1 / 683 / (6.62607015e-34 * 540e12) * 1e-12)
    assert PHOTONS_PER_LUX_S_PER_UM2 == pytest.approx(4092.0, abs=0.5)
    assert electrons_per_lux_s_from_pixel(2.2, 0.5) == pytest.approx(0.5 * 2.2 ** 2 * 4091.94, rel=1e-5)
    assert electrons_per_lux_s_from_pixel(3.0, 0.5, 0.9) == pytest.approx(0.9 * 0.5 * 9 * 4091.94, rel=1e-5)


def test_sample_sensor_params():
    base = SensorParams(fixed_pattern_seed=5)
    a = sample_sensor_params(np.random.default_rng(1), base, read_noise_e=(1.0, 4.0), iso=(50.0, 1600.0),
                             exposure_s=(1e-4, 1e-2), adc_bits=[10, 12], black_level_dn=(16, 256))
    b = sample_sensor_params(np.random.default_rng(1), base, black_level_dn=(16, 256), adc_bits=[10, 12],
                             exposure_s=(1e-4, 1e-2), iso=(50.0, 1600.0), read_noise_e=(1.0, 4.0))
    assert a == b  # the draw does not depend on the keyword order
    assert 1.0 <= a.read_noise_e <= 4.0 and 1e-4 <= a.exposure_s <= 1e-2 and a.adc_bits in (10, 12)
    assert a.iso >= a.base_iso and a.fixed_pattern_seed == 5
    assert sample_sensor_params(np.random.default_rng(2), base, new_fixed_pattern=True).fixed_pattern_seed != 5
    draws = [sample_sensor_params(np.random.default_rng(s), base, iso=(1.0, 2.0)).iso for s in range(5)]
    assert all(d == pytest.approx(base.base_iso) for d in draws)  # raised to the base ISO
    rng = np.random.default_rng(9)
    logs = [math.log10(sample_sensor_params(rng, base, exposure_s=(1e-5, 1e-1)).exposure_s) for _ in range(2000)]
    assert np.mean(logs) == pytest.approx(-3.0, abs=0.1) and np.std(logs) == pytest.approx(4 / math.sqrt(12), rel=0.05)
    zero_low = [sample_sensor_params(rng, base, hot_pixel_fraction=(0.0, 1e-3)).hot_pixel_fraction for _ in range(400)]
    assert np.mean(zero_low) == pytest.approx(5e-4, rel=0.1)  # low = 0: uniform
    for kw, name in (({"shutter_speed": (1, 2)}, "shutter_speed"), ({"read_noise_e": (3.0, 1.0)}, "read_noise_e"),
                     ({"read_noise_e": (1.0, 2.0, 3.0)}, "read_noise_e"), ({"full_well_e": (-10.0, -1.0)}, "full_well_e"),
                     ({"prnu_fraction": (0.4, 0.9)}, "prnu_fraction"), ({"adc_bits": []}, "adc_bits")):
        with pytest.raises(FogsimInputError, match=name):
            sample_sensor_params(np.random.default_rng(0), base, **kw)
    with pytest.raises(FogsimInputError, match="rng"):
        sample_sensor_params(1, base)


def test_presets_are_sourced_and_physical():
    assert set(SENSOR_PRESETS) == {"automotive-imx490", "cityscapes-ar0331", "phone-imx363"}
    for name, preset in SENSOR_PRESETS.items():
        assert _check_sources(preset) == [], name
        known = {"model", "dataset", "pixel_pitch_um", "quantum_efficiency", "resolution", "frame_rate_hz"}
        known |= {f"params.{f.name}" for f in fields(SensorParams)}
        assert set(preset.unknown) <= known and set(preset.sources) <= known, name
        for key, text in preset.sources.items():
            if any(w in text.lower() for w in ("unverified", "assum", "estimate", "not in any document")):
                assert key in preset.unknown, (name, key)
        p = preset.params
        assert 20 <= p.base_iso <= 400, name
        assert 55 <= p.dynamic_range_db <= 90, name
        assert 1.0 <= preset.pixel_pitch_um <= 4.0
        assert sensor_preset(name) is preset
    imx363 = sensor_preset("phone-imx363").params
    assert imx363.base_iso == pytest.approx(55.0, rel=1e-3)  # ISETCam's ISO at unity gain
    assert sensor_preset("cityscapes-ar0331").params.black_level_dn == 168
    with pytest.raises(FogsimInputError, match="name"):
        sensor_preset("imx999")


def test_presets_capture():
    rng = np.random.default_rng(0)
    for preset in SENSOR_PRESETS.values():
        p = preset.params
        r = capture_raw(np.full((64, 64), 0.5 * p.saturation_exposure_lux_s), p, rng)
        assert r.raw_normalised.mean() == pytest.approx(0.5, abs=0.02)
        assert r.dn.max() <= p.white_level_dn


@pytest.mark.parametrize("bad, match", [
    (-np.ones((4, 4)), "exposure_lux_s.*>= 0"),
    (np.full((4, 4), np.nan), "exposure_lux_s.*finite"),
    (np.full((4, 4), np.inf), "exposure_lux_s.*finite"),
    (np.ones((4, 4, 3)), "exposure_lux_s.*\\(H, W\\)"),
    (np.ones(16), "exposure_lux_s.*\\(H, W\\)"),
    (np.ones((0, 4)), "exposure_lux_s.*non-empty"),
    (np.ones((4, 4), complex), "exposure_lux_s.*real"),
    (np.ones((4, 4), bool), "exposure_lux_s.*real"),
    ([["a", "b"]], "exposure_lux_s"),
])
def test_capture_rejects_hostile_exposure(bad, match):
    with pytest.raises(FogsimInputError, match=match):
        capture_raw(bad, SensorParams(), np.random.default_rng(0))


def test_capture_rejects_bad_arguments():
    h = np.zeros((4, 4))
    with pytest.raises(FogsimInputError, match="rng"):
        capture_raw(h, SensorParams(), np.random.RandomState(0))
    with pytest.raises(FogsimInputError, match="rng"):
        capture_raw(h, SensorParams(), 0)
    with pytest.raises(FogsimInputError, match="params"):
        capture_raw(h, {"full_well_e": 1.0}, np.random.default_rng(0))
    with pytest.raises(FogsimInputError, match="gaussian_above_e"):
        capture_raw(h, SensorParams(), np.random.default_rng(0), gaussian_above_e=0.0)
    # integer input is accepted and converted
    assert capture_raw(np.zeros((4, 4), np.uint8), SensorParams(), np.random.default_rng(0)).dn.shape == (4, 4)


@pytest.mark.parametrize("kw, name", [
    ({"full_well_e": -1.0}, "full_well_e"), ({"full_well_e": 0.0}, "full_well_e"),
    ({"electrons_per_lux_s": float("nan")}, "electrons_per_lux_s"),
    ({"read_noise_e": float("nan")}, "read_noise_e"), ({"read_noise_e": -0.1}, "read_noise_e"),
    ({"dark_current_e_per_s": -1.0}, "dark_current_e_per_s"), ({"prnu_fraction": 0.6}, "prnu_fraction"),
    ({"hot_pixel_fraction": 1.5}, "hot_pixel_fraction"), ({"exposure_s": 0.0}, "exposure_s"),
    ({"exposure_s": float("inf")}, "exposure_s"), ({"adc_bits": 17}, "adc_bits"), ({"adc_bits": 7}, "adc_bits"),
    ({"adc_bits": 12.0}, "adc_bits"), ({"adc_bits": True}, "adc_bits"),
    ({"black_level_dn": 4095}, "black_level_dn"), ({"black_level_dn": -1}, "black_level_dn"),
    ({"iso": 1.0}, "iso"), ({"iso": -100.0}, "iso"), ({"iso": "100"}, "iso"),
    ({"fixed_pattern_seed": -1}, "fixed_pattern_seed"), ({"fixed_pattern_seed": 1.5}, "fixed_pattern_seed"),
    ({"dark_current_doubling_k": 0.0}, "dark_current_doubling_k"), ({"temperature_c": -300.0}, "temperature_c"),
    ({"dsnu_e": -1.0}, "dsnu_e"), ({"row_noise_e": float("nan")}, "row_noise_e"),
])
def test_params_reject_bad_values_naming_the_parameter(kw, name):
    with pytest.raises(FogsimInputError, match=f"^{name}") as exc:
        SensorParams(**kw)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("args, kw, name", [
    ((-1.0, 0.01, 2.8), {}, "luminance_cd_m2"), ((float("nan"), 0.01, 2.8), {}, "luminance_cd_m2"),
    (([1.0, -2.0], 0.01, 2.8), {}, "luminance_cd_m2"), (("bright", 0.01, 2.8), {}, "luminance_cd_m2"),
    ((1.0, 0.0, 2.8), {}, "exposure_s"), ((1.0, 0.01, 0.0), {}, "f_number"),
    ((1.0, 0.01, 2.8), {"transmittance": 1.5}, "transmittance"),
    ((1.0, 0.01, 2.8), {"transmittance": 0.0}, "transmittance"),
])
def test_sensor_exposure_rejects_bad_inputs(args, kw, name):
    with pytest.raises(FogsimInputError, match=f"^{name}"):
        sensor_exposure_lux_s(*args, **kw)


def test_photon_transfer_rejects_bad_inputs():
    good = np.zeros((4, 2, 8, 8))
    dark = np.zeros((2, 8, 8))
    for flats, darks, name in ((np.zeros((4, 8, 8)), dark, "flat_fields_dn"),
                               (np.zeros((2, 2, 8, 8)), dark, "flat_fields_dn"),
                               (good, np.zeros((3, 8, 8)), "dark_dn"),
                               (good, np.zeros((2, 4, 4)), "dark_dn"),
                               (np.full((4, 2, 8, 8), np.nan), dark, "flat_fields_dn")):
        with pytest.raises(FogsimInputError, match=name):
            photon_transfer(flats, darks)
    with pytest.raises(FogsimInputError, match="exposures_lux_s"):
        photon_transfer(good, dark, exposures_lux_s=[1.0, 2.0])
    with pytest.raises(FogsimInputError, match="fit_max_fraction"):
        photon_transfer(good, dark, fit_max_fraction=0.0)
    with pytest.raises(FogsimInputError, match="flat_fields_dn"):  # no variance at all
        photon_transfer(good + np.arange(4)[:, None, None, None], dark)


def test_fixed_pattern_rejects_bad_shape():
    with pytest.raises(FogsimInputError, match="shape"):
        fixed_pattern(SensorParams(), (0, 4))
    with pytest.raises(FogsimInputError, match="params"):
        fixed_pattern(None, (4, 4))
