"""LiDAR arguments: bad values refused in one line naming the parameter, NumPy scalars accepted,
and results that were silently wrong (wrapped integers, clear air for a NaN pose) fixed."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest

from fogsim import Fog
from fogsim.lidar import (
    HAHNER_2021,
    LIDAR_PHYSICAL,
    SENSOR_PRESETS,
    LidarFogConfig,
    crossover_linear,
    detection_range_m,
    fog_points,
    get_sensor,
    hahner_beta,
    hahner_lookup_table,
    hard_target_power,
    soft_return,
    soft_return_peak,
)
from fogsim.lidar.simulate import soft_return_strength
from tests.checks import refused

PTS = np.array([[20.0, 0.0, 0.0, 0.5], [40.0, 3.0, 0.0, 0.5]])


# -- integer clouds (bug 3) ----------------------------------------------------------------------

@pytest.mark.parametrize("mode", ["physical", "waveform"])
@pytest.mark.parametrize("dtype,scale", [(np.uint8, "uint16"), (np.int8, "uint8"), (np.int16, "uint16")])
def test_integer_cloud_refuses_a_scale_its_dtype_cannot_hold(mode, dtype, scale):
    p = np.array([[30, 0, 0, 100]], dtype)
    msg = refused(fog_points, p, Fog.from_mor(30), intensity_scale=scale, soft_gain=2.0, mode=mode,
                   match=f"'{scale}'")
    assert np.dtype(dtype).name in msg


@pytest.mark.parametrize("mode", ["physical", "waveform"])
def test_integer_fog_returns_match_the_float_result(mode):
    p = np.array([[30, 0, 0, 200]], np.uint16)
    ints = fog_points(p, Fog.from_mor(30), intensity_scale="uint16", soft_gain=2.0, mode=mode)
    flts = fog_points(p.astype(np.float64), Fog.from_mor(30), intensity_scale="uint16", soft_gain=2.0,
                      mode=mode)
    assert ints.points.dtype == np.uint16
    np.testing.assert_array_equal(ints.labels, flts.labels)
    np.testing.assert_array_equal(ints.points, np.rint(flts.points))  # 260 (259.5), not 4


def test_integer_coordinates_are_clipped_not_wrapped():
    sensor = dataclasses.replace(get_sensor("hdl64"), range_accuracy_m=50.0, max_range_m=1000.0)
    # 200 distinct points (the noise is keyed by each point's own values: copies of one point
    # would all get the same draw)
    k = np.arange(200)
    q = np.column_stack([np.full(200, 120), k % 20 - 10, k // 20 - 5, np.ones(200)]).astype(np.int8)
    ints = fog_points(q, Fog.from_mor(3000), sensor, intensity_scale="unit", rng=0, lost="keep")
    flts = fog_points(q.astype(np.float32), Fog.from_mor(3000), sensor, intensity_scale="unit", rng=0,
                      lost="keep")
    assert flts.points[:, 0].max() > 127  # the noise pushes some points beyond int8
    np.testing.assert_array_equal(ints.points[:, 0], np.clip(np.rint(flts.points[:, 0]), -128, 127))
    assert ints.points[:, 0].min() > 0


# -- sensor_to_world (bug 6) -------------------------------------------------------------------

def _height_fog():
    from fogsim.physics.heterogeneous import ExponentialHeightFog

    return ExponentialHeightFog(Fog.from_mor(30), 10.0)


@pytest.mark.parametrize("mode", ["physical", "waveform"])
@pytest.mark.parametrize("pose,match", [((0, 0, math.nan), "NaN/inf"), ((0, math.inf, 0), "NaN/inf"),
                                        ("abc", "sensor_to_world='abc'"), ([[1, 2], [3]], "sensor_to_world="),
                                        ((1, 2), "shape (2,)"), (np.eye(3), "shape (3, 3)")])
def test_sensor_position_is_checked_like_the_matrix(mode, pose, match):
    refused(fog_points, PTS, _height_fog(), intensity_scale="unit", sensor_to_world=pose, mode=mode,
             match=match)


def test_sensor_position_and_matrix_agree():
    t = np.eye(4)
    t[:3, 3] = (0.0, 0.0, 1.5)
    a = fog_points(PTS, _height_fog(), intensity_scale="unit", sensor_to_world=(0, 0, 1.5))
    b = fog_points(PTS, _height_fog(), intensity_scale="unit", sensor_to_world=t)
    np.testing.assert_array_equal(a.points, b.points)


# -- config numbers (bugs 7, 8, 25) -------------------------------------------------------------

@pytest.mark.parametrize("kw,match", [
    (dict(clear_snr_min=math.inf), "clear_snr_min=inf"), (dict(clear_snr_min=0.0), "clear_snr_min=0.0"),
    (dict(reference_noise_m=math.inf), "reference_noise_m=inf"),
    (dict(reference_noise_m=1e300), "reference_noise_m=1e+300"),
    (dict(reference_noise_m=1000.5), "[0, 1000] m"), (dict(reference_noise_m=-1.0), "reference_noise_m=-1.0"),
    (dict(reference_gain="no"), "reference_gain='no'"), (dict(reference_gain=1), "reference_gain=1"),
    (dict(soft_gain=True), "soft_gain=True"), (dict(soft_gain="0.1"), "soft_gain='0.1'"),
    (dict(threshold_sigma=math.nan), "threshold_sigma=nan"), (dict(auto_power=1), "auto_power=1"),
])
def test_config_numbers_are_checked(kw, match):
    refused(LidarFogConfig, match=match, **kw)


@pytest.mark.parametrize("mode,kw", [("waveform", dict(clear_snr_min=math.inf)),
                                     ("reference", dict(reference_noise_m=math.inf)),
                                     ("reference", dict(reference_noise_m=1e300)),
                                     ("reference", dict(reference_gain="no"))])
def test_fog_points_refuses_bad_options(mode, kw):
    (name,) = kw
    refused(fog_points, PTS, Fog.from_mor(20), intensity_scale="unit", mode=mode, rng=0,
             match=f"{name}=", **kw)


def test_config_accepts_numpy_scalars():
    cfg = LidarFogConfig(soft_gain=np.float32(0.1), threshold_sigma=np.float32(4.0),
                         clear_snr_min=np.int64(3), reference_noise_m=np.float64(5.0),
                         reference_gain=np.bool_(False), auto_power_max_gain=np.float32(2.0))
    assert cfg.soft_gain == pytest.approx(0.1)
    a = fog_points(PTS, Fog.from_mor(50), intensity_scale="unit", soft_gain=np.float32(0.25),
                   clear_snr_min=np.float32(3.0))
    b = fog_points(PTS, Fog.from_mor(50), intensity_scale="unit", soft_gain=float(np.float32(0.25)),
                   clear_snr_min=3.0)
    np.testing.assert_array_equal(a.points, b.points)


def test_with_names_an_unknown_field_and_lists_the_valid_ones():
    msg = refused(LIDAR_PHYSICAL.with_, sof_gain=1, match="sof_gain")
    assert "soft_gain" in msg and "clear_snr_min" in msg
    assert LIDAR_PHYSICAL.with_(soft_gain=0.2).soft_gain == 0.2


# -- sensor presets (bug 9) ------------------------------------------------------------------------

@pytest.mark.parametrize("name", sorted(SENSOR_PRESETS))
def test_every_preset_validates(name):
    s = SENSOR_PRESETS[name]
    assert dataclasses.replace(s) == s


@pytest.mark.parametrize("field,value", [
    ("range_accuracy_m", math.nan), ("range_accuracy_m", -0.01), ("detection_range_m", 0.0),
    ("detection_range_m", -50.0), ("tau_h_s", 0.0), ("tau_h_s", math.inf), ("max_range_m", 0.0),
    ("min_range_m", 500.0), ("crossover_r2_m", 0.9), ("crossover_r1_m", -1.0), ("channels", 0),
    ("channels", 64.0), ("detection_reflectivity", 0.0), ("detection_probability", 1.0),
    ("wavelength_nm", math.nan), ("vertical_fov_deg", (2.0, -24.8)), ("intensity_scale", "bogus"),
    ("accuracy_snr", ((100.0, -0.02),)), ("return_modes", ()), ("intensity_kind", "x"),
    ("auto_power", "yes"), ("beam_divergence_rad", -1.0), ("horizontal_resolution_deg", 0.0),
])
def test_preset_fields_are_checked(field, value):
    refused(dataclasses.replace, get_sensor("hdl64"), match=field, **{field: value})


def test_preset_accepts_numpy_scalars():
    s = dataclasses.replace(get_sensor("hdl64"), channels=np.int64(64), max_range_m=np.float32(120.0))
    assert s.channels == 64


# -- pulse functions (bug 18) ---------------------------------------------------------------------

@pytest.mark.parametrize("call,match", [
    (lambda: soft_return(5.0, -1.0, 2e-8, 0.9, 1.0), "alpha_per_m=-1.0"),
    (lambda: soft_return(5.0, 0.05, 0.0, 0.9, 1.0), "tau_h_s=0.0"),
    (lambda: soft_return(5.0, 0.05, 2e-8, 1.0, 1.0), "r2_m=1.0"),
    (lambda: soft_return(np.array([5.0, math.nan]), 0.05, 2e-8, 0.9, 1.0), "range_m"),
    (lambda: hahner_beta(-0.1), "alpha_per_m=-0.1"),
    (lambda: hahner_beta(math.nan), "alpha_per_m=nan"),
    (lambda: soft_return_peak(0.05, 2e-8, math.nan, 1.0), "r1_m=nan"),
    (lambda: soft_return_peak(0.05, 2e-8, 0.9, "1"), "r2_m='1'"),
    (lambda: hahner_lookup_table(0.05, 2e-8, math.nan, 1.0), "r1_m=nan"),
    (lambda: hahner_lookup_table(0.05, 2e-8, 1.0, 0.9), "r2_m=0.9"),
    (lambda: hard_target_power([0.0, 1.0], 0.0, 0.05, 1e-6, 2e-8), "target_range_m=0.0"),
    (lambda: hard_target_power([0.0, 1.0], 10.0, 0.05, -1e-6, 2e-8), "beta0_per_sr="),
    (lambda: hard_target_power([0.0, 1.0], 10.0, math.inf, 1e-6, 2e-8), "alpha_per_m=inf"),
    (lambda: crossover_linear(np.array([0.5, 1.0, 2.0]), 1.0, 1.0), "r2_m=1.0"),
    (lambda: soft_return_strength(0.01, math.nan, "hdl64"), "beta_back_per_m_sr=nan"),
    (lambda: soft_return_strength(0.01, -1e-3, "hdl64"), "beta_back_per_m_sr=-0.001"),
    (lambda: soft_return_strength(0.01, 1e-3, "hdl64", range_convention="bogus"), "range_convention='bogus'"),
    (lambda: soft_return_strength(-0.01, 1e-3, "hdl64"), "alpha_per_m=-0.01"),
    (lambda: soft_return_strength(0.01, 1e-3, "hdl64", soft_gain=math.nan), "soft_gain=nan"),
])
def test_pulse_functions_check_their_arguments(call, match):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # refused before any NaN arithmetic warns
        refused(call, match=match)


def test_pulse_functions_still_compute():
    assert soft_return(5.0, 0.0, 2e-8, 0.9, 1.0) > 0
    np.testing.assert_allclose(crossover_linear(np.array([0.5, 0.95, 2.0]), 0.9, 1.0), [0, 0.5, 1])
    assert hard_target_power(np.array([10.0]), 10.0, 0.05, 1e-6, 2e-8)[0] == 0.0
    r, s = soft_return_strength(np.float32(0.01), np.float64(1e-3), "hdl64")
    assert r > 0 and s > 0


# -- detection_range_m (bug 22) -------------------------------------------------------------------

@pytest.mark.parametrize("kw,match", [(dict(step_m=0), "step_m=0"), (dict(step_m=-1), "step_m=-1"),
                                      (dict(beams=0), "beams=0"), (dict(beams=2.5), "beams=2.5"),
                                      (dict(max_range_m=math.nan), "max_range_m=nan"),
                                      (dict(max_range_m=0.1), "max_range_m=0.1"),
                                      (dict(step_m=1e-9), "step_m=1e-09")])
def test_detection_range_checks_its_ladder(kw, match):
    refused(detection_range_m, 0.5, Fog.from_mor(50), match=match, **kw)


def test_detection_range_checks_the_reflectivity():
    refused(detection_range_m, "a", Fog.from_mor(50), match="reflectivity='a'")
    refused(detection_range_m, 1.5, Fog.from_mor(50), match="reflectivity=1.5")


# -- fog as a bare number (bug 24) ---------------------------------------------------------------

def test_minus_inf_fog_isrefused():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        refused(fog_points, PTS, -math.inf, intensity_scale="unit", match="fog=-inf")
        assert fog_points(PTS, math.inf, intensity_scale="unit").info["fog"] == Fog.clear().stated()


# -- reference gain message (bug 26) --------------------------------------------------------------

def test_reference_gain_on_a_dark_cloud_names_the_option():
    msg = refused(fog_points, np.array([[10.0, 0, 0, 0]]), Fog.from_mor(50), config=HAHNER_2021,
                   intensity_scale="unit", rng=0, match="reference_gain=True")
    assert "reference_gain=False" in msg and not msg.startswith("gain=True")
    res = fog_points(np.array([[10.0, 0, 0, 0]]), Fog.from_mor(50), config=HAHNER_2021,
                     intensity_scale="unit", rng=0, reference_gain=False)
    assert res.points.shape == (1, 4)


# -- far clouds in float32 (bug 27) ----------------------------------------------------------------

def test_far_float32_cloud_reports_its_range():
    msg = refused(fog_points, np.full((3, 4), 5e8, np.float32), Fog.from_mor(50),
                   intensity_scale="uint16", match="1st percentile of the ranges")
    assert "nan" not in msg and "8.66e+05 km" in msg
    # beyond 1e9 m (float32 squares overflow from 1.8e19 m): not a frame problem, a bad value
    msg = refused(fog_points, np.full((3, 4), 1e30, np.float32), Fog.from_mor(50),
                  intensity_scale="uint16", match="3 point(s) with a coordinate beyond 1e+09 m")
    assert "1e+30 m" in msg
