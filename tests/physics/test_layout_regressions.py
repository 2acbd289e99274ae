"""Unusual but legal arrays in fogsim.physics: big-endian and float16 data, float32 scalars, values
near the float64 limits, and a field that must not share the caller's grid (layout audit,
seventeenth session)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import fogsim.physics as P
from tests.checks import refused


def test_fog_field_keeps_its_own_grid():
    # a float32 grid was kept as a read-only view of the caller's array: writing to the array
    # later changed the field's optical depths while its cached mean and digest stayed
    d = np.ones((4, 5, 6), np.float32)
    f = P.FogField(P.Fog.from_mor(100.0), d, (-10, -10, 0), (10, 10, 10))
    o, u = np.array([0.0, 0.0, 5.0]), np.array([1.0, 0.0, 0.0])
    tau, mean, digest = f.optical_depth_along(o, u, 5.0), f.mean_density, f.digest()
    d *= 3
    assert f.optical_depth_along(o, u, 5.0) == tau and f.mean_density == mean == 1.0
    assert f.digest() == digest and not np.shares_memory(f.density, d)
    assert not f.density.flags.writeable
    g = f.with_steps(8)  # a derived field shares the (read-only) grid: no copy
    assert g.density is f.density


def _field():
    return P.ground_fog(P.Fog.from_mor(80.0), 20.0, 60.0, extent_m=400.0, nz=16)


@pytest.mark.parametrize("method", ["exact", "table"])
@pytest.mark.parametrize("dtype", [">f8", ">f4", ">i4", np.float16, np.int32, np.uint16, np.float32])
def test_lidar_beams_reads_any_real_dtype(method, dtype):
    pts = np.random.default_rng(0).random((400, 4)) * 50
    pts[:, 3] = 0.5
    cast = pts.astype(dtype)
    ref = _field().lidar_beams(cast.astype(np.float64), np.eye(4), 1.0, method=method)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = _field().lidar_beams(cast, np.eye(4), 1.0, method=method)
    assert np.array_equal(got[0], ref[0]) and np.array_equal(got[1], ref[1])


@pytest.mark.parametrize("method", ["exact", "table"])
def test_lidar_beams_refuses_non_finite_points(method):
    pts = np.random.default_rng(0).random((400, 3)) * 50
    pts[3, 1], pts[5, 0] = np.nan, np.inf  # exact gave tau = 0 for NaN, table an OverflowError
    refused(_field().lidar_beams, pts, np.eye(4), 1.0, method=method,
            match="2 point(s) with NaN or inf coordinates")
    refused(_field().lidar_beams, np.ones((10, 3)), np.full((4, 4), np.nan), 1.0, method=method,
            match="sensor_to_world: expected a finite 4 x 4 transform")
    refused(_field().lidar_beams, np.ones((10, 3)), np.eye(4), -1.0, method=method, match="near_m=-1")


def test_srgb_float32_scalars_and_big_endian_keep_float32():
    for fn in (P.srgb_to_linear, P.linear_to_srgb):
        ref = fn(np.array([0.5], np.float32))
        for x in (np.float32(0.5), np.array(0.5, np.float32)):  # np.copyto refused a scalar
            out = fn(x)
            assert out.dtype == np.float32 and out.shape == () and out == ref[0]
        big = fn(np.array([0.5], ">f4"))
        assert big.dtype == np.float32 and np.array_equal(big, ref)  # float64 before


def test_transmittance_and_optical_depth_at_the_float64_limit():
    d = np.array([1e308, 1.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # "overflow in multiply" before
        assert np.array_equal(P.transmittance(d, 2.0), [0.0, np.exp(-2.0)])
        assert np.array_equal(P.optical_depth(d, 2.0), [np.inf, 2.0])
        t = P.transmittance(d, [2.0, 0.0])
        tau = P.optical_depth(d, [2.0, 0.0])
    assert np.array_equal(t, [[0.0, 1.0], [np.exp(-2.0), 1.0]])
    assert np.array_equal(tau, [[np.inf, 0.0], [2.0, 0.0]])


@pytest.mark.parametrize("how", ["pickle", "deepcopy", "copy"])
def test_a_copied_field_keeps_a_read_only_grid(how):
    import copy
    import pickle

    f = P.fbm_banks(P.Fog.from_mor(100.0), np.random.default_rng(2), shape=(4, 8, 8), extent_m=400)
    g = {"pickle": lambda x: pickle.loads(pickle.dumps(x)), "deepcopy": copy.deepcopy,
         "copy": copy.copy}[how](f)
    # the grid came back writable beside the original's cached digest and mean
    assert not g.density.flags.writeable and np.array_equal(g.density, f.density)
    assert g.digest() == f.digest() and g.mean_density == f.mean_density
    o, u = np.zeros((1, 3)), np.array([[1.0, 0, 0]])
    assert np.array_equal(g.optical_depth_along(o, u, np.array([100.0])),
                          f.optical_depth_along(o, u, np.array([100.0])))


def test_a_field_built_from_a_spec_pickles_into_a_fresh_process(tmp_path):
    import pickle
    import subprocess
    import sys

    from fogsim.physics.field_spec import field_from_spec

    f = field_from_spec("banks", P.Fog.from_mor(100.0), seed=1)  # a class built on first use
    (tmp_path / "f.pkl").write_bytes(pickle.dumps(f))  # "Can't pickle local object" before
    code = ("import pickle, sys; g = pickle.load(open(sys.argv[1], 'rb')); "
            "print(type(g).__name__, g.stated()['spec'], g.density.flags.writeable)")
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "f.pkl")],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["FieldFromSpec", "banks", "False"]
