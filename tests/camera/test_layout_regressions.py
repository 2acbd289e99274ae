"""Unusual but legal arrays in fogsim.camera: big-endian radiance, mosaics and disparity, depths
near the float64 limits, and the preset table (layout audit, seventeenth session)."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest

import fogsim.camera as C
from fogsim.camera import Intrinsics

K = Intrinsics(fx=10.0, fy=10.0, cx=4.0, cy=3.0, baseline_m=0.2)


def test_cityscapes_disparity_accepts_big_endian_uint16():
    raw = np.random.default_rng(0).integers(0, 30000, (7, 9)).astype(np.uint16)
    ref = C.cityscapes_disparity_to_depth(raw, K)
    assert np.array_equal(C.cityscapes_disparity_to_depth(raw.astype(">u2"), K), ref)


@pytest.mark.parametrize("dtype", [">f4", ">f8"])
def test_apply_optics_accepts_big_endian_radiance(dtype):
    rad = np.random.default_rng(1).random((16, 20, 3)).astype(np.dtype(dtype).newbyteorder("="))
    p = C.OpticsParams(psf_sigma_px=1.0)
    ref = C.apply_optics(rad, p)
    got = C.apply_optics(rad.astype(dtype), p)  # "expected float32 (or float64) ... got >f4" before
    assert got.dtype == ref.dtype and np.array_equal(got, ref)


def test_isp_keeps_the_precision_of_big_endian_input():
    from fogsim.camera.isp import ISPParams, apply_ccm, process

    rgb = np.random.default_rng(2).random((5, 6, 3))
    ccm = np.eye(3) * 0.9 + 0.05
    ref = apply_ccm(rgb, ccm)
    got = apply_ccm(rgb.astype(">f8"), ccm)  # computed in float32 before
    assert got.dtype == np.float64 and np.array_equal(got, ref)
    mosaic = np.random.default_rng(3).random((16, 20)).astype(np.float32)
    ref = process(mosaic, ISPParams())
    assert np.array_equal(process(mosaic.astype(">f4"), ISPParams()), ref)  # the fused path too


def test_depths_at_the_float64_limit_raise_no_overflow_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        d = C.z_depth_to_distance(np.full((7, 9), 1.7e308), K)
        z = C.disparity_to_depth(np.array([5e-324, 1.0]), 0.2, 100.0)
        m = C.middlebury_disparity_to_depth(np.array([5e-324]), 0.2, 100.0, 0.0)
    assert np.all(d >= 1.7e308) and np.isinf(d).any()  # the distance: inf where it overflows
    assert z[0] == np.inf and z[1] == pytest.approx(20.0) and m[0] == np.inf


def test_camera_presets_are_listed_before_any_call():
    # CAMERA_PRESETS was an empty dict until camera_preset() had been called once
    code = "from fogsim.camera import CAMERA_PRESETS; print(sorted(CAMERA_PRESETS))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == str(sorted(["ideal", "automotive", "cityscapes", "phone"]))
    assert C.camera_preset("Phone") is C.CAMERA_PRESETS["phone"]
