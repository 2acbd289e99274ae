"""Hostile arrays passed to ``fog_points``: odd dtypes and layouts, NaN/inf in any column,
georeferenced coordinates far from the sensor, bad ``sensor_origin_m``."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.lidar import fog_points
from fogsim.physics import Fog

from .helpers import synthetic_cloud

SCALES = ("unit", "uint8", "uint16", "waymo_tanh", "auto")


def _fog(pc, mor=50.0, **kw):
    kw.setdefault("intensity_scale", "unit")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fog_points(pc, Fog.from_mor(mor), **kw)


def _one_line_error(match: str, *args, **kw) -> str:
    with pytest.raises(FogsimInputError) as ei:
        _fog(*args, **kw)
    msg = str(ei.value)
    assert "\n" not in msg and match in msg, msg
    return msg


# -- dtypes and layouts ----------------------------------------------------------------------

@pytest.mark.parametrize("dtype,native", [(">f4", np.float32), (">f8", np.float64),
                                          ("<f2", np.float32), (">f2", np.float32),
                                          (np.longdouble, np.float64)])
@pytest.mark.parametrize("mode", ["physical", "reference"])
def test_float_dtypes_run_like_their_native_float(dtype, native, mode):
    pc = synthetic_cloud(800).astype(dtype)
    ref = pc.astype(native)
    kw = dict(mode=mode, rng=np.random.default_rng(3))
    got = _fog(pc, **kw)
    want = _fog(ref, **{**kw, "rng": np.random.default_rng(3)})
    np.testing.assert_array_equal(got.labels, want.labels)
    np.testing.assert_array_equal(got.points, want.points)
    if mode == "physical":
        assert got.points.dtype == native


@pytest.mark.parametrize("layout", ["fortran", "strided", "readonly"])
def test_layouts(layout):
    pc = synthetic_cloud(600)
    if layout == "fortran":
        arr = np.asfortranarray(pc)
    elif layout == "strided":
        arr = np.repeat(pc, 2, axis=0)[::2]
    else:
        arr = pc.copy()
        arr.flags.writeable = False
    got, want = _fog(arr), _fog(pc)
    np.testing.assert_array_equal(got.points, want.points)
    np.testing.assert_array_equal(got.labels, want.labels)


@pytest.mark.parametrize("dtype", ["<i2", ">i2", ">i4", "<u2", ">u4", ">i8"])
def test_integer_dtypes_any_byte_order(dtype):
    pc = synthetic_cloud(500).astype(np.float64)
    pc[:, :3] = np.abs(pc[:, :3])
    pc[:, 3] = np.round(pc[:, 3] * 255)
    arr = pc.astype(dtype)
    got = _fog(arr, intensity_scale="uint8")
    want = _fog(arr.astype(np.dtype(dtype).newbyteorder("=")), intensity_scale="uint8")
    assert got.points.dtype.kind == np.dtype(dtype).kind and got.points.dtype.isnative
    np.testing.assert_array_equal(got.points, want.points)


@pytest.mark.parametrize("arr,match", [
    (np.ones((5, 4), np.complex128), "complex128"), (np.ones((5, 4), bool), "bool"),
    (np.full((5, 4), 1.0, object), "object"), (np.full((5, 4), "1"), "<U1"),
    (np.zeros((5, 4), [("a", "f4")]), "dtype"),
])
def test_non_real_dtypes_refused(arr, match):
    _one_line_error(match, arr)


def test_ragged_list_refused():
    _one_line_error("points", [[1, 2, 3, 0.5], [1, 2]])


# -- NaN/inf in any column, whatever the scale -----------------------------------------------

@pytest.mark.parametrize("scale", SCALES)
@pytest.mark.parametrize("column", [0, 2, 3, 4])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_in_any_column_refused(scale, column, bad):
    pc = synthetic_cloud(300)
    if scale in ("uint8", "uint16"):
        pc[:, 3] = np.round(pc[:, 3] * 255)
    pc[[4, 9], column] = bad
    msg = _one_line_error("NaN/inf", pc, intensity_scale=scale)
    assert f"column {column}" in msg and ": 2" in msg


@pytest.mark.parametrize("mode", ["physical", "reference"])
@pytest.mark.parametrize("mor", [50.0, float("inf")])  # fog and clear air (alpha 0 shortcut)
def test_nonfinite_refused_in_every_mode_and_in_clear_air(mode, mor):
    pc = synthetic_cloud(200)
    pc[0, 4] = np.nan
    pc[1, 3] = np.inf
    with pytest.raises(FogsimInputError, match=r"column 3 \(intensity\): 1, column 4: 1"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fog_points(pc, Fog.from_mor(mor) if mor < float("inf") else Fog.clear(), mode=mode,
                       intensity_scale="uint8")


# -- sensor frame / sensor_origin_m ----------------------------------------------------------

UTM = np.array([512_345.678, 4_181_234.5, 48.25])


def _utm_cloud(n=2000):
    pc = synthetic_cloud(n).astype(np.float64)
    pc[:, :3] += UTM
    return pc


def test_georeferenced_cloud_refused_without_origin():
    msg = _one_line_error("sensor_origin_m", _utm_cloud())
    assert "--sensor-origin" in msg
    assert "within 1000 m" in msg


@pytest.mark.parametrize("mode", ["physical", "reference"])
def test_sensor_origin_matches_fogging_the_shifted_cloud(mode):
    pc = _utm_cloud()
    shifted = pc.copy()
    shifted[:, :3] -= UTM
    got = _fog(pc, mode=mode, sensor_origin_m=tuple(UTM), rng=np.random.default_rng(5))
    want = _fog(shifted, mode=mode, rng=np.random.default_rng(5))
    np.testing.assert_array_equal(got.labels, want.labels)
    np.testing.assert_array_equal(got.kept, want.kept)
    back = want.points.copy()
    back[:, :3] += UTM
    np.testing.assert_array_equal(got.points, back)
    assert got.info["sensor_origin_m"] == tuple(UTM)
    assert (got.labels == 2).any()  # fog returns near the sensor, not everything lost


def test_sensor_origin_keeps_float32_dtype():
    pc = synthetic_cloud(500)
    got = _fog(pc + np.array([100, 200, 3, 0, 0], np.float32), sensor_origin_m=(100, 200, 3))
    assert got.points.dtype == np.float32
    np.testing.assert_array_equal(got.labels, _fog(pc).labels)


def test_far_rule_is_the_first_percentile():
    pc = synthetic_cloud(1000).astype(np.float64)
    pc[:985, :3] += UTM  # 1.5 % near the origin: fine
    _fog(pc)
    pc[985:995, :3] += UTM  # 0.5 % near: refused
    _one_line_error("only 5 of 1000 points", pc)
    _fog(pc[:0])  # empty clouds are fine


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.int32, np.uint16])
def test_far_rule_boundary(dtype):
    pc = np.zeros((200, 4))
    pc[:, 0] = 900.0  # beyond the cheap 577 m bound, within 1 km
    pc[:, 3] = 60000
    _fog(pc.astype(dtype), intensity_scale="uint16")
    pc[:, 0] = 1100.0
    _one_line_error("only 0 of 200 points", pc.astype(dtype), intensity_scale="uint16")
    pc[:, 0] = 30.0  # large intensities alone do not count as far
    _fog(pc.astype(dtype), intensity_scale="uint16")


def test_origin_far_from_the_cloud_refused():
    msg = _one_line_error("sensor_origin_m=(", synthetic_cloud(300), sensor_origin_m=UTM)
    assert "512346" in msg


@pytest.mark.parametrize("origin", [(1, 2), (1, 2, 3, 4), (np.nan, 0, 0), (0, np.inf, 0), "abc",
                                    ("a", "b", "c"), [[1, 2, 3]]])
def test_bad_sensor_origin(origin):
    _one_line_error("sensor_origin_m", synthetic_cloud(50), sensor_origin_m=origin)
