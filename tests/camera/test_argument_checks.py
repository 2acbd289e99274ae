"""Camera arguments: bad values refused in one line naming the parameter, NumPy scalars accepted,
and results that were silently wrong (NaN, ABGR, a non-uniform blur of a uniform image) fixed."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from fogsim.camera import (
    CameraModel,
    ISPParams,
    Intrinsics,
    capture,
    middlebury_disparity_to_depth,
    process,
    sample_optics_params,
)
from fogsim.camera.geometry import disparity_to_depth
from fogsim.camera.isp import process_steps
from fogsim.camera.optics import apply_motion_blur, gaussian_kernel, motion_kernel
from fogsim.camera.unprocess import random_ccm, safe_invert_gains
from tests.checks import refused


# -- ISP float32 range (bug 4) -------------------------------------------------------------------

@pytest.mark.parametrize("clip", [False, True])
@pytest.mark.parametrize("fn", [process, process_steps])
def test_isp_refuses_values_beyond_float32(fn, clip):
    msg = refused(fn, np.full((8, 8), 1e40), ISPParams(clip_highlights=clip), match="raw_mosaic")
    assert "float32" in msg and "NaN" not in msg
    refused(fn, np.full((8, 8), -1e40), ISPParams(clip_highlights=clip), match="exceed float32")


@pytest.mark.parametrize("fn", [process, process_steps])
def test_isp_refuses_a_white_balance_that_overflows(fn):
    raw = np.full((8, 8), 3e38, np.float32)
    refused(fn, raw, ISPParams(clip_highlights=False, wb_gains_rgb=(2.0, 1.0, 2.0)),
             match="overflow float32")


def test_isp_keeps_large_finite_float64_values_that_fit():
    raw = np.full((8, 8), 1e30)
    out = process(raw, ISPParams(clip_highlights=False))
    assert np.isfinite(out).all() and out.max() == pytest.approx(1.0)
    np.testing.assert_allclose(process_steps(raw, ISPParams(clip_highlights=False))["output"], out,
                               atol=1e-4)


# -- sample_optics_params (bug 12) ---------------------------------------------------------------

def test_sample_optics_params_none_is_a_fixed_seed():
    a, b = sample_optics_params(), sample_optics_params()
    assert a == b == sample_optics_params(0)
    g = np.random.default_rng(5)
    assert sample_optics_params(g) != sample_optics_params(g)  # a Generator gives fresh draws
    assert sample_optics_params(np.int64(3)) == sample_optics_params(3)


@pytest.mark.parametrize("rng", [-1, "a", 1.5, True, np.random.RandomState(0)])
def test_sample_optics_params_refuses_bad_seeds(rng):
    refused(sample_optics_params, rng, match="rng=")


# -- capture / CameraModel (bugs 13, 23, 25) --------------------------------------------------------

RAD = np.ones((8, 8, 3), np.float32)


@pytest.mark.parametrize("camera", ["ideal", "automotive"])
@pytest.mark.parametrize("iso", [-100, 0, math.nan, math.inf, "200", True])
def test_capture_iso_must_be_finite_and_positive(camera, iso):
    refused(capture, RAD, camera, iso=iso, match="iso=")


@pytest.mark.parametrize("kw,match", [
    (dict(rng=-1), "rng=-1"), (dict(rng="a"), "rng='a'"),
    (dict(luminance_scale_cd_m2="a"), "luminance_scale_cd_m2='a'"),
    (dict(luminance_scale_cd_m2=0.0), "luminance_scale_cd_m2=0.0"),
    (dict(exposure_s=0.0), "exposure_s=0.0"), (dict(exposure_s=math.nan), "exposure_s=nan"),
])
def test_capture_checks_its_arguments(kw, match):
    refused(capture, RAD, "automotive", match=match, **kw)


def test_capture_accepts_numpy_scalars():
    a = capture(RAD, "automotive", rng=np.int64(3), iso=np.float32(400), exposure_s=np.float64(0.01),
                luminance_scale_cd_m2=np.float32(100))
    b = capture(RAD, "automotive", rng=3, iso=400.0, exposure_s=0.01, luminance_scale_cd_m2=100.0)
    np.testing.assert_array_equal(a.srgb, b.srgb)


@pytest.mark.parametrize("kw,match", [
    (dict(iso=-5), "iso=-5"), (dict(iso=0.0), "iso=0.0"), (dict(iso=math.nan), "iso=nan"),
    (dict(f_number=True), "f_number=True"), (dict(lens_transmittance="a"), "lens_transmittance='a'"),
    (dict(exposure="fast"), "exposure='fast'"), (dict(optics=None), "optics=None"),
])
def test_camera_model_checks_its_fields(kw, match):
    refused(CameraModel, match=match, **kw)


def test_camera_model_accepts_numpy_scalars():
    cam = CameraModel(f_number=np.float32(2), iso=np.int64(200), key=np.float64(0.2),
                      lens_transmittance=np.float32(0.9), exposure=np.float32(0.01))
    assert capture(RAD, cam).iso == pytest.approx(200.0)


# -- Intrinsics (bugs 23, 25) ---------------------------------------------------------------------

def test_intrinsics_from_a_float32_matrix():
    k = np.array([[500, 0, 320], [0, 480, 240], [0, 0, 1]], np.float32)
    intr = Intrinsics(k[0, 0], k[1, 1], k[0, 2], k[1, 2], baseline_m=np.float64(0.2))
    assert (intr.fx, intr.fy, intr.cx, intr.cy, intr.baseline_m) == (500.0, 480.0, 320.0, 240.0, 0.2)
    assert all(type(v) is float for v in (intr.fx, intr.fy, intr.cx, intr.cy, intr.baseline_m))


@pytest.mark.parametrize("kw,match", [
    (dict(baseline_m="a"), "baseline_m='a'"), (dict(baseline_m=0.0), "baseline_m=0.0"),
    (dict(fx="500"), "fx='500'"), (dict(cx=math.nan), "cx=nan"), (dict(pixel_origin=True), "pixel_origin=True"),
    (dict(fy=np.float32(-1)), "fy="),
])
def test_intrinsics_checks_its_fields(kw, match):
    refused(Intrinsics, **{**dict(fx=500.0, fy=500.0, cx=1.0, cy=1.0), **kw}, match=match)


@pytest.mark.parametrize("shape", [(4,), (), None, "ab"])
def test_intrinsics_check_shape_refuses_a_non_shape(shape):
    refused(Intrinsics(500.0, 500.0, 1.0, 1.0).check_shape, shape, "depth", match="depth")


# -- motion blur border (bug 17) ------------------------------------------------------------------

DIAGONALS = [(5.0, 2.0), (7.0, -5.0), (-20.0, 31.0), (3.0, 2.0), (1.5, 0.5), (40.0, 33.0)]


@pytest.mark.parametrize("motion", DIAGONALS)
@pytest.mark.parametrize("shape", [(32, 32), (61, 97), (16, 24)])
def test_motion_blur_keeps_a_uniform_image_uniform(motion, shape):
    img = np.full(shape + (3,), 0.75, np.float32)
    out = apply_motion_blur(img, motion)
    np.testing.assert_allclose(out, 0.75, rtol=2e-6)


@pytest.mark.parametrize("motion", DIAGONALS)
def test_motion_blur_conserves_flux_and_keeps_the_interior(motion):
    rng = np.random.default_rng(4)
    img = rng.uniform(0, 1, (72, 104, 3)).astype(np.float32)
    img[0, 0] = img[-1, -1] = img[0, -1] = 50.0  # lamps in the corners
    out = apply_motion_blur(img, motion)
    assert out.min() >= 0
    np.testing.assert_allclose(out.sum(axis=(0, 1), dtype=np.float64),
                               img.sum(axis=(0, 1), dtype=np.float64), rtol=1e-5)
    # away from the edges: the plain convolution, as before the fix (OpenCV's reflect border)
    k = np.ascontiguousarray(motion_kernel(motion)[::-1, ::-1], dtype=np.float32)
    ry, rx = k.shape[0] // 2, k.shape[1] // 2
    ref = cv2.filter2D(img, -1, k, borderType=cv2.BORDER_REFLECT)
    if 2 * ry < img.shape[0] and 2 * rx < img.shape[1]:
        np.testing.assert_allclose(out[ry:-ry or None, rx:-rx or None],
                                   ref[ry:-ry or None, rx:-rx or None], rtol=1e-5, atol=1e-6)


def test_axis_aligned_motion_blur_is_unchanged():
    img = np.random.default_rng(1).uniform(0, 1, (40, 50, 3)).astype(np.float32)
    for motion in ((9.0, 0.0), (0.0, -4.0)):
        k = np.ascontiguousarray(motion_kernel(motion)[::-1, ::-1], dtype=np.float32)
        np.testing.assert_array_equal(apply_motion_blur(img, motion),
                                      cv2.filter2D(img, -1, k, borderType=cv2.BORDER_REFLECT))


# -- geometry (bug 19) ---------------------------------------------------------------------------

def test_middlebury_accepts_scalars():
    z = middlebury_disparity_to_depth(5.0, 0.2, 1000.0, 10.0)
    assert z == pytest.approx(0.2 * 1000.0 / 15.0)
    assert np.isnan(middlebury_disparity_to_depth(np.inf, 0.2, 1000.0, 10.0))
    assert middlebury_disparity_to_depth(np.float32(5.0), np.float32(0.2), 1000, 10) == pytest.approx(
        0.2 * 1000.0 / 15.0, rel=1e-6)


def test_middlebury_disparity_at_minus_doffs_is_infinitely_far():
    with np.errstate(all="raise"):  # no warning
        z = middlebury_disparity_to_depth(np.array([-10.0, 10.0]), 0.2, 1000.0, 10.0)
    assert z[0] == np.inf and z[1] == pytest.approx(10.0)


@pytest.mark.parametrize("args,match", [
    ((5.0, -0.2, 1000.0, 10.0), "baseline_m=-0.2"), ((5.0, 0.2, 0.0, 10.0), "f_px=0.0"),
    ((5.0, 0.2, "a", 10.0), "f_px='a'"), ((5.0, 0.2, 1000.0, math.nan), "doffs_px=nan"),
    ((np.array([-11.0, 3.0]), 0.2, 1000.0, 10.0), "-doffs_px"),
    ((np.array(["a"]), 0.2, 1000.0, 10.0), "disparity"),
])
def test_middlebury_refuses_bad_arguments(args, match):
    refused(middlebury_disparity_to_depth, *args, match=match)


def test_disparity_to_depth_names_the_argument():
    refused(disparity_to_depth, np.ones(2), "a", 100.0, match="baseline_m='a'")
    refused(disparity_to_depth, np.ones(2), 0.5, math.nan, match="fx_px=nan")
    assert disparity_to_depth(np.ones(2), np.float32(0.5), np.int64(100))[0] == pytest.approx(50.0)


# -- unprocess (bugs 20, 23) ---------------------------------------------------------------------

@pytest.mark.parametrize("xyz", [np.zeros((1, 3, 3)), np.ones((1, 3, 3)),
                                 np.array([[[1.0, 0, 0], [0, 1, 0], [0, 0, 0]]])])
def test_random_ccm_refuses_degenerate_matrices(xyz):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        refused(random_ccm, np.random.default_rng(0), xyz, match="xyz_to_cam")


def test_random_ccm_default_is_unchanged():
    m = random_ccm(np.random.default_rng(0))
    np.testing.assert_allclose(m.sum(axis=1), 1.0)
    np.testing.assert_allclose(m, [[1.441, -0.546, 0.105], [-0.150, 1.268, -0.118],
                                   [0.003, -0.385, 1.382]], atol=1e-3)


@pytest.mark.parametrize("inflection", ["a", math.nan, 1.0, -0.1, True])
def test_safe_invert_gains_checks_the_inflection(inflection):
    refused(safe_invert_gains, np.ones((2, 3)), (1.0, 1.0, 1.0), inflection=inflection,
             match="inflection=")


# -- optics kernels (bug 23) ---------------------------------------------------------------------

@pytest.mark.parametrize("truncate", [math.nan, "a", 0.0, -1.0, math.inf, 1e9])
def test_gaussian_kernel_checks_truncate(truncate):
    refused(gaussian_kernel, 1.0, truncate=truncate, match="truncate=")


def test_gaussian_kernel_accepts_numpy_scalars():
    np.testing.assert_array_equal(gaussian_kernel(np.float32(1.5), truncate=np.int64(3)),
                                  gaussian_kernel(1.5, truncate=3.0))


def test_camera_unprocess_is_always_the_submodule():
    """``fogsim.camera.unprocess`` names the submodule whatever was imported first (a package
    attribute cannot be a function and a submodule at once); the function is
    ``fogsim.camera.unprocess.unprocess``."""
    import subprocess
    import sys
    code = ("import types, fogsim.camera as c; a = c.unprocess; "
            "import fogsim.camera.unprocess as m; "
            "assert isinstance(a, types.ModuleType) and c.unprocess is m and callable(m.unprocess); "
            "from fogsim.camera import unprocess_to_linear; assert callable(unprocess_to_linear)")
    subprocess.run([sys.executable, "-c", code], check=True)
