"""The received-signal (waveform) LiDAR mode: physics pieces, detection statistics, API."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import integrate, stats

from fogsim.errors import FogsimInputError
from fogsim.lidar import fog_points, get_sensor
from fogsim.lidar.config import LIDAR_WAVEFORM, LidarFogConfig
from fogsim.lidar.pulse import SPEED_OF_LIGHT_M_PER_S
from fogsim.lidar.waveform import (ReceiverGeometry, fog_waveform, full_overlap_range_m,
                                   overlap_biaxial, receiver_noise)
from fogsim.physics import Fog

C = SPEED_OF_LIGHT_M_PER_S


def _sensor(**kw):
    return dataclasses.replace(get_sensor("hdl64"), **kw)


# ------------------------------------------------------------------ overlap


def test_overlap_limits_and_monotone():
    r = np.linspace(0, 40, 2001)
    xi = overlap_biaxial(r, 0.03, 2e-3, 9e-3, 0.01)
    assert xi[0] == 0.0
    assert np.all(np.diff(xi) >= -1e-12)
    full = full_overlap_range_m(0.03, 2e-3, 9e-3, 0.01)
    assert full == pytest.approx(0.03 / 3.5e-3)
    assert np.all(xi[r >= full + 1e-9] == pytest.approx(1.0))
    assert np.all(xi[r < full - 0.05] < 1.0)
    # coaxial: full overlap everywhere the receiver is wider
    assert np.all(overlap_biaxial(r, 0.0, 2e-3, 9e-3, 0.01) == 1.0)
    # never full when the field of view is narrower than the beam
    assert full_overlap_range_m(0.03, 9e-3, 2e-3, 0.01) == math.inf


def test_overlap_matches_monte_carlo_area():
    rng = np.random.default_rng(1)
    for r in (2.0, 4.0, 6.0):
        a = 0.005 + r * 1e-3
        b = 0.005 + r * 4.5e-3
        pts = rng.uniform(-1, 1, (400_000, 2))
        pts = pts[np.einsum("ij,ij->i", pts, pts) <= 1] * a  # uniform in the spot
        inside = np.mean((pts[:, 0] - 0.03) ** 2 + pts[:, 1] ** 2 <= b * b)
        assert overlap_biaxial(r, 0.03, 2e-3, 9e-3, 0.01) == pytest.approx(inside, abs=4e-3)


def test_overlap_rejects_bad_geometry():
    with pytest.raises(FogsimInputError, match="baseline_m"):
        overlap_biaxial(1.0, -0.1, 2e-3, 9e-3)
    with pytest.raises(FogsimInputError, match="no size"):
        overlap_biaxial(1.0, 0.1, 0.0, 9e-3, 0.0)


# ------------------------------------------------------------------ fog waveform


GEOM = ReceiverGeometry(0.03, 2e-3, 9e-3, 0.01)


def _fog_quad(R, alpha, beta, tau):
    ctau = C * tau

    def f(rp):
        return (GEOM.overlap(rp) * math.exp(-2 * alpha * rp) / rp ** 2
                * math.sin(math.pi * (R - rp) / ctau) ** 2)

    lo = max(R - ctau, 0.05)
    if R <= lo:
        return 0.0
    pts = [p for p in (GEOM.onset_m, GEOM.full_overlap_m) if lo < p < R]
    val, _ = integrate.quad(f, lo, R, points=pts or None, limit=200, epsabs=0, epsrel=1e-11)
    return math.pi * beta * val


@pytest.mark.parametrize("tau", [4e-9, 20e-9])
def test_fog_waveform_matches_independent_quadrature(tau):
    R = np.array([1.0, 2.5, 3.3, 5.0, 8.6, 15.0, 40.0])
    alpha, beta = 0.1, 0.0015
    got = fog_waveform(R, alpha, beta, tau, GEOM)
    want = np.array([_fog_quad(r, alpha, beta, tau) for r in R])
    np.testing.assert_allclose(got, want, rtol=2e-6, atol=1e-16)


def test_fog_waveform_far_limit_and_linearity():
    tau = 4e-9
    R = 60.0  # full overlap, R >> c tau: pi beta (c tau / 2) / (R - c tau / 2)^2 for alpha = 0
    got = fog_waveform(R, 0.0, 1e-3, tau, GEOM)
    assert got == pytest.approx(math.pi * 1e-3 * (C * tau / 2) / (R - C * tau / 2) ** 2, rel=1e-4)
    assert fog_waveform(R, 0.0, 2e-3, tau, GEOM) == pytest.approx(2 * got, rel=1e-12)
    assert np.all(fog_waveform(np.linspace(0, 50, 50), 0.05, 0.0, tau, GEOM) == 0)
    # denser fog attenuates the far fog echo
    assert fog_waveform(20.0, 0.1, 1e-3, tau, GEOM) < fog_waveform(20.0, 0.01, 1e-3, tau, GEOM)


# ------------------------------------------------------------------ noise and threshold


def test_receiver_noise_calibrated_on_the_datasheet():
    for p in (0.5, 0.9):
        s = _sensor(detection_probability=p)
        nz = receiver_noise(s)
        assert nz.threshold == pytest.approx(5.0 * nz.sigma0)
        assert float(nz.detection_probability(s.noise_floor_per_m2)) == pytest.approx(p, abs=1e-9)
    s = _sensor(detection_probability=0.5, detection_ambient="unstated")
    night, day = receiver_noise(s, ambient_lux=0.0), receiver_noise(s, ambient_lux=100_000.0)
    assert day.threshold > night.threshold  # sunlight shortens the range
    assert receiver_noise(s).threshold == pytest.approx(night.threshold)  # unstated: no background
    with pytest.raises(FogsimInputError, match="ambient_lux"):
        receiver_noise(s, ambient_lux=-1.0)


def test_kernel_normals_are_standard_normal():
    from fogsim.lidar._waveform_kernel import normal_draws

    z = normal_draws(7, np.arange(2000, dtype=np.int64), np.arange(50, dtype=np.int64)).ravel()
    assert stats.kstest(z, "norm").pvalue > 1e-3
    assert abs(z.mean()) < 0.01 and abs(z.std() - 1) < 0.01
    # neighbouring beams and bins are uncorrelated
    zz = z.reshape(2000, 50)
    assert abs(np.corrcoef(zz[:-1].ravel(), zz[1:].ravel())[0, 1]) < 0.01
    assert abs(np.corrcoef(zz[:, :-1].ravel(), zz[:, 1:].ravel())[0, 1]) < 0.01


# ------------------------------------------------------------------ fog_points, mode='waveform'


def _scan(n_az=720, seed=0):
    """A synthetic 64-beam scan: ground ring and walls, reflectivities 0.02-0.9."""
    rng = np.random.default_rng(seed)
    el = np.deg2rad(np.linspace(-24.8, 2.0, 64))
    az = np.linspace(-np.pi, np.pi, n_az, endpoint=False)
    E, A = np.meshgrid(el, az, indexing="ij")
    ground = np.where(E < -0.01, 1.73 / np.tan(-np.minimum(E, -0.01)), np.inf)
    r = np.minimum(ground, rng.uniform(5, 60, E.shape))
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1)
    pts = np.concatenate([(d * r[..., None]).reshape(-1, 3),
                          rng.uniform(0.02, 0.9, (r.size, 1))], 1).astype(np.float32)
    return pts


SCAN = _scan()


def test_zero_fog_is_identity_and_seeds_are_reproducible():
    res = fog_points(SCAN, Fog.clear(), "hdl64", LIDAR_WAVEFORM, intensity_scale="unit", rng=1)
    assert np.array_equal(res.points, SCAN)
    a = fog_points(SCAN, Fog.from_mor(60), "hdl64", LIDAR_WAVEFORM, intensity_scale="unit", rng=3)
    b = fog_points(SCAN, Fog.from_mor(60), "hdl64", LIDAR_WAVEFORM, intensity_scale="unit", rng=3)
    c = fog_points(SCAN, Fog.from_mor(60), "hdl64", LIDAR_WAVEFORM, intensity_scale="unit", rng=4)
    assert np.array_equal(a.points, b.points) and np.array_equal(a.labels, b.labels)
    assert not np.array_equal(a.points, c.points)
    assert a.points.dtype == SCAN.dtype and a.info["mode"] == "waveform"


def test_light_fog_is_close_to_identity():
    res = fog_points(SCAN, Fog.from_mor(5000), "hdl64", LIDAR_WAVEFORM, intensity_scale="unit", rng=0)
    kept = res.points
    src = SCAN[res.rows_source]
    dr = np.linalg.norm(kept[:, :3], axis=1) - np.linalg.norm(src[:, :3], axis=1)
    assert np.mean(res.labels <= 1) > 0.995
    # the fog adds little jitter: the datasheet precision's growth at the lower SNR
    assert np.median(np.abs(dr)) < 0.005 and np.percentile(np.abs(dr), 99) < 0.05
    ratio = kept[:, 3] / np.maximum(src[:, 3], 1e-6)
    assert np.median(ratio) == pytest.approx(np.exp(-2 * 3 / 5000 * 20), abs=0.03)


def test_fog_returns_rise_smoothly_and_spread_in_range():
    mors = [200, 150, 100, 80, 50, 30, 20]
    shares, spreads = [], []
    for mor in mors:
        res = fog_points(SCAN, Fog.from_mor(mor), "hdl64", LIDAR_WAVEFORM, intensity_scale="unit",
                         rng=0)
        fog = res.labels_out == 2
        shares.append(fog.mean())
        if fog.sum() > 20:
            r = np.linalg.norm(res.points[fog, :3], axis=1)
            spreads.append(np.percentile(r, 95) - np.percentile(r, 5))
    shares = np.array(shares)
    assert np.all(np.diff(shares) > 0)  # monotone in density
    assert shares[0] < 0.02 and shares[-1] > 0.2
    steps = shares[3:] / shares[2:-1]  # MOR 100 -> 80 -> 50 -> 30 -> 20
    assert np.all(steps < 3.0), steps
    assert min(spreads) > 0.5  # not a shell: clutter spreads in range


def test_fog_returns_follow_the_stochastic_detection():
    """A fog echo near threshold is detected on some beams only (gradual onset)."""
    shares = []
    for mor in (300, 250, 200, 150):
        res = fog_points(SCAN, Fog.from_mor(mor), "hdl64", LIDAR_WAVEFORM.with_(return_mode="last"),
                         intensity_scale="unit", rng=0)
        shares.append(np.mean(res.labels == 2))
    assert shares == sorted(shares)


def test_last_strongest_and_dual_returns():
    fog = Fog.from_mor(40)
    kw = dict(intensity_scale="unit", rng=5)
    s = fog_points(SCAN, fog, "hdl64", LIDAR_WAVEFORM, **kw)
    last = fog_points(SCAN, fog, "hdl64", LIDAR_WAVEFORM.with_(return_mode="last"), **kw)
    dual = fog_points(SCAN, fog, "hdl64", LIDAR_WAVEFORM.with_(return_mode="dual"), **kw)
    # the same noise: last keeps every hard echo that the strongest lost to the fog
    assert np.sum(last.labels == 2) < np.sum(s.labels == 2)
    assert np.all(dual.labels == s.labels)
    n2 = int(np.sum(dual.return_index == 1))
    assert n2 > 0 and dual.points.shape[0] == int(np.sum(s.labels != 3)) + n2
    assert np.all(np.diff(dual.source_rows) >= 0)
    second = np.flatnonzero(dual.return_index == 1)
    # a second return is the last echo: farther than the strongest one (a fog echo), most often
    # the target behind the fog
    assert np.all(dual.labels[dual.source_rows[second]] == 2)
    r = np.linalg.norm(dual.points[:, :3], axis=1)
    assert np.all(r[second] > r[second - 1])
    assert np.mean(dual.labels_out[second] == 1) > 0.2
    with pytest.raises(FogsimInputError, match="dual"):
        LidarFogConfig(return_mode="dual")


def test_detection_probability_near_threshold():
    """Beams at a target whose peak sample sits at the threshold are detected about half the time;
    the share rises with the signal."""
    from fogsim.lidar.validation import detection_fraction

    sen = get_sensor("hdl64")
    nz = receiver_noise(sen)
    fog = Fog.from_mor(400)
    alpha = fog.sigma_t_at(sen.wavelength_nm)
    r = np.array([20.0])
    fr = []
    for mult in (0.7, 1.0, 1.5):
        rho = mult * nz.threshold * r[0] ** 2 * math.exp(2 * alpha * r[0])
        fr.append(float(detection_fraction(r, rho, fog, sen, beams=3000, clear_snr_min=1e-3,
                                           return_mode="last")[0]))
    assert fr[0] < 0.2 and 0.4 < fr[1] < 0.85 and fr[2] > 0.97


def test_heterogeneous_constant_field_matches_homogeneous():
    from fogsim.physics.field import FogField

    fog = Fog.from_mor(50)
    field = FogField.constant(fog, (-150, -150, -10), (150, 150, 40))
    a = fog_points(SCAN, fog, "hdl64", LIDAR_WAVEFORM, intensity_scale="unit", rng=0)
    b = fog_points(SCAN, field, "hdl64", LIDAR_WAVEFORM, intensity_scale="unit", rng=0)
    ca, cb = a.counts(), b.counts()
    for k in ca:
        assert cb[k] == pytest.approx(ca[k], rel=0.05, abs=30), (ca, cb)


def test_waveform_config_validation():
    for bad in ({"threshold_sigma": 0}, {"electrons_at_floor": -1}, {"auto_power_max_gain": 0.5},
                {"ambient_lux": -3.0}, {"range_bin_m": 0.0}, {"auto_power": "yes"}):
        with pytest.raises(FogsimInputError, match=next(iter(bad))):
            LIDAR_WAVEFORM.with_(**bad)


def test_auto_power_extends_range_in_light_fog():
    from fogsim.lidar.validation import detection_range_m

    fog = Fog.from_mor(80)
    plain = detection_range_m(0.1, fog, "hdl64", beams=100, step_m=0.5)
    boosted = detection_range_m(0.1, fog, "hdl64", beams=100, step_m=0.5,
                                config=LIDAR_WAVEFORM.with_(auto_power=True))
    assert boosted > plain


def test_return_mode_must_be_one_the_sensor_offers():
    with pytest.raises(FogsimInputError, match="strongest returns only"):
        fog_points(SCAN, Fog.from_mor(50), "os1-64-gen1", LIDAR_WAVEFORM.with_(return_mode="last"),
                   intensity_scale="unit", rng=0)


def test_raw_intensity_kind_fog_returns_do_not_follow_the_scan():
    """'raw' datasets: fog-return intensities in the preset's signal units (one constant K per
    preset, fogsim.lidar.received.raw_signal_scale_m2), not the scan's: doubling every stored
    intensity leaves the fog returns' intensities as they are (it used to double them: K was the
    scan's median stored value per unit signal)."""
    fog = Fog.from_mor(30)
    cfg = LIDAR_WAVEFORM.with_(intensity_kind="raw")
    a = fog_points(SCAN * np.array([1, 1, 1, 0.25], np.float32), fog, "hdl64", cfg,
                   intensity_scale="unit", rng=2, lost="keep")
    b = fog_points(SCAN * np.array([1, 1, 1, 0.5], np.float32), fog, "hdl64", cfg,
                   intensity_scale="unit", rng=2, lost="keep")
    both = (a.labels == 2) & (b.labels == 2)
    assert both.sum() > 100
    assert a.info["raw_scale_m2"] == b.info["raw_scale_m2"] == pytest.approx(38.15, rel=1e-3)
    same = a.points[both, 3] == b.points[both, 3]  # a few echoes merge with the target's tail
    assert same.mean() > 0.99
    np.testing.assert_allclose(a.points[both, 3], b.points[both, 3], rtol=0.01)


def test_range_precision_follows_the_datasheet_at_the_echo_snr():
    """Targets whose echo the fog brings to SNR 100 / 12 scatter in range about as the preset's
    precision at that SNR (HDL-64E: 2 cm at an assumed SNR 100, slope -0.62)."""
    from fogsim.lidar.waveform import receiver_noise

    sen = get_sensor("hdl64")
    nz = receiver_noise(sen)
    r, rho, n = 20.0, 0.9, 6000
    az = np.linspace(-0.3, 0.3, n)
    pts = np.stack([r * np.cos(az), r * np.sin(az), np.zeros(n), np.full(n, rho)], 1)
    sig = {}
    for snr in (100.0, 12.0):
        alpha = -math.log(snr * nz.sigma0 / (rho / r ** 2)) / (2 * r)
        res = fog_points(pts, Fog(sigma_t_per_m=alpha), sen, LIDAR_WAVEFORM, intensity_scale="unit",
                         rng=0, lost="keep")
        ok = res.labels == 1
        sig[snr] = float(np.std(np.linalg.norm(res.points[ok, :3], axis=1) - r))
    assert 0.015 < sig[100.0] < 0.035
    assert 0.05 < sig[12.0] < 0.12
