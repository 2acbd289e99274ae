"""Bad input to the image functions raises FogsimInputError naming the parameter, and the silent
wrong results the audit found are right: one test each."""

from __future__ import annotations

import numpy as np
import pytest

import fogsim
from fogsim import ExponentialHeightFog, Fog
from fogsim.camera import Intrinsics
from fogsim.errors import FogsimInputError
from fogsim.image import (
    FogConfig,
    LightSource,
    complete_depth_nearest,
    compose_fog,
    dark_channel,
    detect_lights,
    dual_bilateral_filter,
    estimate_airlight_dcp,
    estimate_airlight_reference,
    fog_image,
    guided_filter,
    to_uint8,
)
from fogsim.image.airlight import estimate_airlight_reference_chw

RNG = np.random.default_rng(0)
IMG = RNG.integers(0, 256, (8, 8, 3), np.uint8)
K = Intrinsics(fx=10.0, fy=10.0, cx=4.0, cy=4.0)


def _depth_with_nan():
    z = np.full((8, 8), 50.0)
    z[0, 0] = np.nan
    return z


# -- 1: out= aliasing the clear image -----------------------------------------------------------
@pytest.mark.parametrize("kw", [{"distance_m": _depth_with_nan()},
                                {"depth_m": _depth_with_nan(), "intrinsics": K},
                                {"distance_m": np.full((8, 8), 50.0)}])
def test_fogging_in_place_equals_fogging_into_a_new_image(kw):
    ref = fog_image(IMG, mor_m=100, **kw).foggy
    a = IMG.copy()
    res = fog_image(a, mor_m=100, out=a, **kw)
    assert res.foggy is a
    np.testing.assert_array_equal(a, ref)


def test_in_place_with_invalid_depth_leaves_the_image():
    a = IMG.copy()
    with pytest.raises(FogsimInputError, match="negative"):
        fog_image(a, distance_m=np.full((8, 8), -1.0), mor_m=100, out=a)
    np.testing.assert_array_equal(a, IMG)


# -- 2: out= on every path -----------------------------------------------------------------------
@pytest.mark.parametrize("kw", [{"refine": "guided"}, {"height_fog": ExponentialHeightFog(Fog.from_mor(100.0), 10.0),
                                                       "intrinsics": K},
                                {"mor_m": 100}], ids=["guided", "height", "fused"])
@pytest.mark.parametrize("out", [np.zeros((8, 8, 3), np.int8), np.zeros((8, 8, 3)), np.zeros((8, 7, 3), np.uint8),
                                 [], np.zeros((8, 8, 3), np.uint8)[:, ::-1], "ro"],
                         ids=["int8", "float64", "shape", "list", "strided", "read-only"])
def test_out_is_checked_the_same_on_every_path(kw, out):
    if isinstance(out, str):
        out = np.zeros((8, 8, 3), np.uint8)
        out.flags.writeable = False
    kw = dict(kw)
    if "height_fog" not in kw:
        kw.setdefault("mor_m", 100)
    with pytest.raises(FogsimInputError, match=r"^out: expected a writeable C-contiguous uint8"):
        fog_image(IMG, distance_m=np.full((8, 8), 50.0), out=out, **kw)


def test_out_on_the_guided_path_is_written():
    out = np.zeros((8, 8, 3), np.uint8)
    res = fog_image(IMG, distance_m=np.full((8, 8), 50.0), mor_m=100, refine="guided", out=out)
    assert res.foggy is out
    np.testing.assert_array_equal(out, fog_image(IMG, distance_m=np.full((8, 8), 50.0), mor_m=100,
                                                 refine="guided").foggy)


# -- 8, 19: the guided filter's guide and eps ------------------------------------------------------
def test_guided_filter_refuses_a_non_finite_guide():
    g = IMG / 255.0
    g[0, 0, 0] = np.nan
    with pytest.raises(FogsimInputError, match="guide contains NaN"):
        guided_filter(np.full((8, 8), 0.5), g, radius=2)
    g[0, 0, 0] = np.inf
    with pytest.raises(FogsimInputError, match="guide contains NaN or inf"):
        guided_filter(np.full((8, 8), 0.5), g, radius=2)


@pytest.mark.parametrize("eps", [1e300, 1e-100, 0.0, np.nan, None, "x", True])
@pytest.mark.parametrize("border", ["replicate", "shrink"])
def test_guided_filter_eps_is_bounded(eps, border):
    flat = np.full((8, 8, 3), 100, np.uint8)
    with pytest.raises(FogsimInputError, match=r"^eps=.*\[1e-10, 1e\+10\]"):
        guided_filter(np.full((8, 8), 0.5), flat, radius=2, eps=eps, border=border)


@pytest.mark.parametrize("eps", [1e-10, 1e10])
def test_guided_filter_at_the_ends_of_the_eps_range(eps):
    flat = np.full((8, 8, 3), 100, np.uint8)
    t = RNG.random((8, 8))
    for border in ("replicate", "shrink"):
        q = guided_filter(t, flat, radius=2, eps=eps, border=border, clip=False)
        assert np.isfinite(q).all()
    grey = np.repeat(RNG.integers(0, 256, (8, 8, 1), np.uint8), 3, axis=2)  # collinear channels
    assert np.isfinite(guided_filter(t, grey, radius=2, eps=1e-10)).all()


def test_fog_image_names_guided_eps():
    with pytest.raises(FogsimInputError, match="^guided_eps=1e\\+300"):
        fog_image(IMG, distance_m=np.full((8, 8), 50.0), mor_m=100, refine="guided", guided_eps=1e300)
    for bad in ("x", None, np.nan):
        with pytest.raises(FogsimInputError, match="^guided_eps="):
            FogConfig(guided_eps=bad)
    assert FogConfig(guided_eps=np.float32(0.01), guided_radius=np.int64(5)).guided_radius == 5


# -- 9: the result's distance map is its own ------------------------------------------------------
@pytest.mark.parametrize("kw", [{"mor_m": 100}, {"mor_m": 100, "refine": "guided"}], ids=["fused", "guided"])
def test_result_distance_does_not_alias_the_input(kw):
    d = np.full((8, 8), 50.0)
    res = fog_image(IMG, distance_m=d, **kw)
    assert not np.shares_memory(res.distance_m, d)
    res.distance_m[0, 0] = 1.0
    assert d[0, 0] == 50.0


# -- 11, 20: the dual-reference cross-bilateral filter --------------------------------------------
LAB = np.zeros((8, 8), np.int32)


@pytest.mark.parametrize("bad", [130.0, -0.1, 1.0 + 1e-9])
def test_dbf_refuses_transmittance_outside_unit_interval(bad):
    t0 = np.full((8, 8), 0.5)
    t0[3, 3] = bad
    with pytest.raises(FogsimInputError, match=r"^t0: 1 values outside \[0, 1\]"):
        dual_bilateral_filter(t0, IMG, LAB)


def test_dbf_nan_stays_unknown():
    t0 = np.full((8, 8), 0.5)
    t0[3, 3] = np.nan
    assert np.isfinite(dual_bilateral_filter(t0, IMG, LAB)).all()


@pytest.mark.parametrize("kw, match", [({"sigma_r": 1e-300}, "^sigma_r=1e-300: expected a finite colour sigma >= 0.001"),
                                       ({"sigma_r": None}, "^sigma_r=None"),
                                       ({"sigma_s_px": 1e-300}, "^sigma_s_px=1e-300: the label grid"),
                                       ({"lam": "x"}, "^lam='x'")])
def test_dbf_bounds_its_grids(kw, match):
    with pytest.raises(FogsimInputError, match=match):
        dual_bilateral_filter(np.full((8, 8), 0.5), IMG, LAB, **kw)


def test_dbf_colour_grid_size_is_checked(monkeypatch):
    import fogsim.image.dbf as dbf

    monkeypatch.setattr(dbf, "MAX_GRID_VALUES", 1000)
    rgb = np.random.default_rng(1).integers(0, 256, (40, 40, 3), np.uint8)
    with pytest.raises(FogsimInputError, match="^sigma_r=0.001: the colour grid would hold"):
        dual_bilateral_filter(np.full((40, 40), 0.5), rgb, np.zeros((40, 40), np.int32), sigma_r=1e-3)


# -- 12: nearest depth completion ------------------------------------------------------------------
@pytest.mark.parametrize("bad", [-10.0, -np.inf])
def test_nearest_completion_refuses_negative_depth(bad):
    with pytest.raises(FogsimInputError, match="^depth: 16 known pixels are negative"):
        complete_depth_nearest(np.full((4, 4), bad))
    z = np.full((4, 4), 5.0)
    z[0, 0] = -1.0  # an unknown pixel may hold anything
    inv = np.zeros((4, 4), bool)
    inv[0, 0] = True
    np.testing.assert_array_equal(complete_depth_nearest(z, invalid=inv).depth_m, 5.0)


# -- 16: light detection ----------------------------------------------------------------------------
def _lamps():
    img = np.zeros((20, 20, 3), np.uint8)
    img[2:4, 2:4] = 255
    img[10:12, 10:12] = 255
    return img


@pytest.mark.parametrize("kw, match", [({"threshold": np.nan}, "^threshold=nan"), ({"threshold": 2.0}, "^threshold=2.0"),
                                       ({"threshold": 0.0}, "^threshold=0.0"), ({"max_lights": -1}, "^max_lights=-1"),
                                       ({"max_lights": 1.5}, "^max_lights=1.5"), ({"min_area_px": 0}, "^min_area_px=0")])
def test_detect_lights_checks_its_options(kw, match):
    K2 = Intrinsics(fx=20.0, fy=20.0, cx=10.0, cy=10.0)
    with pytest.raises(FogsimInputError, match=match):
        detect_lights(_lamps(), K2, distance_m=np.full((20, 20), 10.0), **kw)
    assert len(detect_lights(_lamps(), K2, distance_m=np.full((20, 20), 10.0))) == 2
    assert len(detect_lights(_lamps(), K2, distance_m=np.full((20, 20), 10.0), max_lights=0)) == 0


# -- 18: the dark-channel window -------------------------------------------------------------------
@pytest.mark.parametrize("window", [2.5, "15", None, True, 0, np.float64(15)])
def test_airlight_window_must_be_an_integer(window):
    for fn in (estimate_airlight_reference, estimate_airlight_dcp, dark_channel):
        for img in (np.zeros((20, 25, 3), np.uint8), np.zeros((20, 25, 3))):
            with pytest.raises(FogsimInputError, match="^window="):
                fn(img, window=window)
    with pytest.raises(FogsimInputError, match="^window="):
        estimate_airlight_reference_chw(np.zeros((3, 20, 25), np.uint8), window=window)


def test_a_huge_window_is_the_whole_image():
    rng = np.random.default_rng(7)
    img = rng.integers(0, 256, (20, 25, 3), np.uint8)
    clamp = 2 * 25 + 1
    for w in (clamp + 6, 10 ** 9):  # the latter used to take forever
        for im in (img, img / 255.0):
            a = estimate_airlight_reference(im, window=w)
            b = estimate_airlight_reference(im, window=clamp)
            assert (a.row, a.col) == (b.row, b.col)
            np.testing.assert_array_equal(dark_channel(im, w), dark_channel(im, clamp))
        c = estimate_airlight_reference_chw(np.ascontiguousarray(img.transpose(2, 0, 1)), window=w)
        assert (c.row, c.col) == (b.row, b.col)
    # the clamp is exact: a window of 2 max(H, W) + 1 already sees the whole image
    np.testing.assert_array_equal(dark_channel(img, clamp), img.min())
    a, b = estimate_airlight_reference(img, window=np.int64(15)), estimate_airlight_reference(img)
    assert (a.row, a.col) == (b.row, b.col)


# -- 22, 23: composition ----------------------------------------------------------------------------
def test_compose_refuses_empty_images():
    for fn in (compose_fog, fogsim.compose):
        with pytest.raises(FogsimInputError, match=r"^image: empty"):
            fn(np.zeros((0, 4, 3), np.uint8), np.zeros((0, 4)), 0.5)


def test_to_uint8_of_scalars_and_nan():
    assert int(to_uint8(0.5)) == 128 and int(to_uint8(np.float32(1.0))) == 255
    with pytest.raises(FogsimInputError, match="NaN"):
        to_uint8(np.array([np.nan]))
    with pytest.raises(FogsimInputError, match="NaN"):
        to_uint8(np.full(70000, np.nan, np.float32))  # the compiled path
    np.testing.assert_array_equal(to_uint8(np.array([-np.inf, np.inf])), [0, 255])


# -- 26, 28, 29a, 30b, 3: fog_image's arguments ------------------------------------------------------
def test_fog_image_mor_array():
    with pytest.raises(FogsimInputError, match="^mor_m="):
        fog_image(IMG, distance_m=np.full((8, 8), 50.0), mor_m=np.array([150.0, 300.0]))


def test_a_single_light_is_a_list_of_one():
    light = LightSource((0.0, 0.0, 5.0), (10.0, 10.0, 10.0))
    kw = dict(distance_m=np.full((8, 8), 50.0), mor_m=100, intrinsics=K)
    one = fog_image(IMG, lights=light, **kw)
    np.testing.assert_array_equal(one.foggy, fog_image(IMG, lights=[light], **kw).foggy)
    with pytest.raises(FogsimInputError, match="lights"):
        fog_image(IMG, lights=[light, 3], **kw)


def test_all_nan_distance_names_the_distance():
    with pytest.raises(FogsimInputError, match="^distance: no valid pixel"):
        fog_image(IMG[:4, :4], distance_m=np.full((4, 4), np.nan), mor_m=100)
    with pytest.raises(FogsimInputError, match="^distance: no valid pixel"):
        fog_image(IMG[:4, :4], distance_m=np.full((4, 4), np.nan), mor_m=100, refine="guided")


def test_numpy_camera_height_and_pitch():
    kw = dict(distance_m=np.full((8, 8), 50.0), height_fog=ExponentialHeightFog(Fog.from_mor(100.0), 10.0),
              intrinsics=K)
    a = fog_image(IMG, camera_height_m=np.int64(2), camera_pitch_rad=np.float32(0.0), **kw)
    b = fog_image(IMG, camera_height_m=2.0, camera_pitch_rad=0.0, **kw)
    np.testing.assert_array_equal(a.foggy, b.foggy)
    for bad in (None, "2", np.nan, True):
        with pytest.raises(FogsimInputError, match="^camera_height_m="):
            fogsim.image.ImageGeometry(distance_m=np.ones((2, 2)), camera_height_m=bad)
