"""Physical-mode properties on synthetic clouds (no reference data needed)."""

from __future__ import annotations

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.lidar import (LABEL_ATTENUATED, LABEL_FOG, LABEL_LOST, LABEL_UNCHANGED,
                          SENSOR_PRESETS, fog_points, get_sensor, hahner_lookup_table,
                          soft_return, soft_return_peak)
from fogsim.lidar.intensity import IntensityScaleWarning
from fogsim.physics import Fog

from .helpers import synthetic_cloud


def _run(pc, mor, **kw):
    kw.setdefault("intensity_scale", "unit")
    return fog_points(pc, Fog.from_mor(mor) if mor else Fog.clear(), **kw)


def test_tables_match_spec_values():
    # test values of docs/reference_algorithms.md#soft-return-lookup-tables: R_tmp exact, i to
    # the shipped 5 digits
    for a, r_far, i_far, i3 in ((0.005, 4.7024, 4.5680e-9, 2.0172e-9),
                                (0.06, 4.6023, 3.8157e-9, 1.7491e-9),
                                (0.2, 4.5023, 2.4759e-9, 1.2228e-9)):
        t = hahner_lookup_table(a)
        assert t.fog_range_m[48] == pytest.approx(r_far, abs=5e-5)
        assert t.integral[48] == pytest.approx(i_far, rel=3e-4)
        assert t.integral[30] == pytest.approx(i3, rel=3e-4)
        assert t.fog_range_m[11] == pytest.approx(1.0005, abs=1e-4)
        assert t.integral[10] == 0.0


def test_soft_return_quadrature_agrees_with_reference_grid():
    # continuous full-pulse peak ~ the reference's grid peak; any alpha, any pulse width
    p = soft_return_peak(0.06, 2e-8)
    assert p.integral_s_per_m2 == pytest.approx(3.8157e-9, rel=2e-3)
    assert 4.5 < p.range_m < 4.8 and p.shifted_range_m == pytest.approx(p.range_m - 2.9979, 1e-3)
    p2 = soft_return_peak(0.045, 7e-9)
    assert p2.range_m < p.range_m  # shorter pulse -> closer peak
    assert soft_return(np.array([0.5, 0.9]), 0.06, 2e-8, 0.9, 1.0).tolist() == [0.0, 0.0]


def test_zero_fog_is_identity():
    pc = synthetic_cloud(3000, columns=6)
    res = _run(pc, None, rng=np.random.default_rng(1))
    np.testing.assert_array_equal(res.points, pc)
    assert res.points.dtype == pc.dtype and np.all(res.labels == LABEL_UNCHANGED)


def test_more_fog_fewer_hard_points_and_monotone_attenuation():
    pc = synthetic_cloud(20000)
    hard_prev = None
    for mor in (2000, 600, 300, 150, 80, 50, 30, 15):
        res = _run(pc, mor)
        hard = int(np.sum(res.labels <= LABEL_ATTENUATED))
        if hard_prev is not None:
            assert hard <= hard_prev
        hard_prev = hard
    # hard intensity = I exp(-2 alpha r) exactly (float32 rounding of the stored value)
    res = _run(pc, 100, lost="keep")
    alpha = Fog.from_mor(100).sigma_t_at(905.0)
    r = np.linalg.norm(pc[:, :3].astype(np.float64), axis=1)
    m = res.labels == LABEL_ATTENUATED
    expect = (pc[m, 3].astype(np.float64) * np.exp(-2 * alpha * r[m])).astype(np.float32)
    np.testing.assert_array_equal(res.points[m, 3], expect)


def test_labels_consistent_with_geometry_and_bounds():
    pc = synthetic_cloud(20000, columns=6)
    sensor = get_sensor("hdl64")
    res = _run(pc, 40, rng=np.random.default_rng(3), lost="keep")
    out = res.points
    assert out.dtype == pc.dtype and out.shape == pc.shape
    assert np.all(np.isfinite(out))
    r_in = np.linalg.norm(pc[:, :3].astype(np.float64), axis=1)
    r_out = np.linalg.norm(out[:, :3].astype(np.float64), axis=1)
    fog = res.labels == LABEL_FOG
    assert fog.any() and (res.labels == LABEL_ATTENUATED).any()
    # fog points on their own ray, in front of the target, never behind the sensor
    assert np.all(r_out[fog] > 0) and np.all(r_out[fog] < r_in[fog])
    unit_in = pc[:, :3] / r_in[:, None]
    unit_out = out[:, :3] / r_out[:, None]
    assert np.all(np.sum(unit_in * unit_out, axis=1) > 0.9999)
    assert np.all(r_out <= max(sensor.max_range_m, r_in.max()) + 1e-4)
    assert np.all(np.abs(r_out[fog] - res.info["fog_range_m"]) <= 3 * 0.05 + 1e-4)
    # extra columns kept on every row, fog rows included
    np.testing.assert_array_equal(out[:, 4:], pc[:, 4:])
    lostm = res.labels == LABEL_LOST
    assert np.all(out[lostm, 3] == 0)


def test_lost_drop_vs_keep_and_noise_is_explicit():
    pc = synthetic_cloud(10000)
    keep = _run(pc, 600, lost="keep")  # fog echo below the floor: weak far points are lost
    drop = _run(pc, 600, lost="drop")
    assert (keep.labels == LABEL_LOST).any()
    assert drop.points.shape[0] == int(np.sum(drop.labels != LABEL_LOST))
    np.testing.assert_array_equal(drop.points, keep.points[keep.labels != LABEL_LOST])
    a = _run(pc, 50, rng=np.random.default_rng(5))
    b = _run(pc, 50, rng=np.random.default_rng(5))
    c = _run(pc, 50, rng=None)
    np.testing.assert_array_equal(a.points, b.points)
    assert not np.array_equal(a.points, c.points)
    np.testing.assert_array_equal(a.labels, c.labels)  # noise never changes the decision


def test_fog_return_independent_of_target_reflectivity():
    pc = synthetic_cloud(5000)
    res = _run(pc, 30, lost="keep")
    fog = res.labels == LABEL_FOG
    assert len(np.unique(res.points[fog, 3])) == 1  # same sensor + fog -> same return
    dark = pc.copy()
    dark[:, 3] = 0.0
    assert (_run(dark, 30).labels == LABEL_FOG).any()  # zero-intensity targets still see fog


def test_last_return_keeps_more_hard_points():
    pc = synthetic_cloud(10000)
    s = _run(pc, 50)
    last = _run(pc, 50, return_mode="last")
    assert np.sum(last.labels == LABEL_ATTENUATED) >= np.sum(s.labels == LABEL_ATTENUATED)


@pytest.mark.parametrize("name", sorted(SENSOR_PRESETS))
def test_every_preset_runs_and_documents_sources(name):
    s = SENSOR_PRESETS[name]
    assert s.sources and all(f in s.sources for f in s.unknown)
    res = _run(synthetic_cloud(2000), 50, sensor=name)
    assert res.labels.shape == (2000,)


def test_integer_dtype_and_uint8_scale():
    pc = synthetic_cloud(2000)
    pc8 = pc.copy()
    pc8[:, 3] = np.round(pc[:, 3] * 255)
    res = fog_points(pc8, Fog.from_mor(80), intensity_scale="uint8")
    assert res.points[:, 3].max() <= 255
    ref = _run(pc, 80)
    assert np.sum(res.labels == LABEL_FOG) == pytest.approx(np.sum(ref.labels == LABEL_FOG),
                                                            rel=0.05)


def test_auto_scale_warns():
    with pytest.warns(IntensityScaleWarning):
        fog_points(synthetic_cloud(100), Fog.from_mor(50))


def test_reference_mode_through_public_api():
    pc = synthetic_cloud(3000)
    res = fog_points(pc, Fog.from_mor(50), mode="reference", intensity_scale="unit")
    assert res.points.dtype == np.float64 and res.points.shape == pc.shape
    assert set(np.unique(res.labels)) <= {LABEL_UNCHANGED, LABEL_ATTENUATED, LABEL_FOG}


# -- bad input -------------------------------------------------------------------------------

def test_empty_cloud_is_fine():
    res = _run(np.zeros((0, 4), np.float32), 50)
    assert res.points.shape == (0, 4) and res.labels.shape == (0,)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_coordinates_raise(bad):
    pc = synthetic_cloud(100)
    pc[7, 1] = bad
    with pytest.raises(FogsimInputError, match="NaN/inf"):
        _run(pc, 50)


def test_zero_range_points_pass_through_with_warning():
    pc = synthetic_cloud(100)
    pc[3, :3] = 0
    with pytest.warns(UserWarning, match="not valid returns"):
        res = _run(pc, 50)
    assert res.labels[3] == LABEL_UNCHANGED
    np.testing.assert_array_equal(res.points[3], pc[3])


@pytest.mark.parametrize("shape", [(10, 3), (10,), (2, 3, 4)])
def test_wrong_column_count_raises(shape):
    with pytest.raises(FogsimInputError, match="expected an \\(N, F\\)"):
        _run(np.ones(shape, np.float32), 50)


def test_intensity_outside_declared_scale_raises():
    pc = synthetic_cloud(100)
    pc[0, 3] = 3.0
    with pytest.raises(FogsimInputError, match="outside the declared 'unit'"):
        _run(pc, 50)
    pc[0, 3] = -1
    with pytest.raises(FogsimInputError, match="outside"):
        fog_points(pc, Fog.from_mor(50), intensity_scale="uint8")


def test_unknown_sensor_mode_scale_raise():
    pc = synthetic_cloud(10)
    for kw in ({"sensor": "hdl65"}, {"mode": "magic"}, {"intensity_scale": "percent"},
               {"lost": "hide"}, {"return_mode": "first"}, {"rng": "seed"}):
        with pytest.raises(FogsimInputError):
            _run(pc, 50, **kw)


@pytest.mark.parametrize("mode", ["physical", "waveform"])
def test_unchanged_points_keep_their_coordinates_with_a_sensor_origin(mode):
    # (x - o) + o changed float64 coordinates in the last bit (304 of 2000 points of a UTM-like
    # cloud): zero fog was not the identity and "unchanged" points had moved
    rng = np.random.default_rng(0)
    origin = (0.0, 0.0, 48.2)  # a sensor on a mast, points below it: (z - 48.2) + 48.2 != z
    pts = np.column_stack([rng.uniform(-60, 60, 2000), rng.uniform(-60, 60, 2000),
                           rng.uniform(-10.0, 5.0, 2000), rng.uniform(0, 1, 2000)])
    clear = fog_points(pts, Fog.clear(), "hdl64", intensity_scale="unit", sensor_origin_m=origin, mode=mode,
                       rng=0)
    np.testing.assert_array_equal(clear.points, pts)
    assert (clear.labels_out == LABEL_UNCHANGED).all()
