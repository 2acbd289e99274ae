"""The one-call API: fog_image and compose."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fogsim.camera import Intrinsics, z_depth_to_distance
from fogsim.errors import FogsimInputError
from fogsim.image import compose, compose_fog, estimate_airlight_reference, fog_image, guided_filter
from fogsim.physics import Fog

H, W = 12, 16


def _img(seed=0):
    return np.random.default_rng(seed).integers(0, 256, (H, W, 3), dtype=np.uint8)


def _dist(seed=0):
    return np.random.default_rng(seed).uniform(1.0, 400.0, (H, W))


K = Intrinsics(fx=20.0, fy=22.0, cx=7.3, cy=5.1)


def test_docstring_example_t_at_mor():
    res = fog_image(np.full((4, 6, 3), 100, np.uint8), distance_m=np.full((4, 6), 150.0),
                    mor_m=150.0, airlight=1.0)
    np.testing.assert_allclose(res.transmittance, 0.05, rtol=1e-14)


@pytest.mark.parametrize("kw", [{}, dict(mor_m=100.0, beta=0.01),
                                dict(fog=Fog(sigma_t_per_m=0.01), beta=0.01),
                                dict(fog=Fog(sigma_t_per_m=0.01), mor_m=100.0, beta=0.01)])
def test_exactly_one_fog(kw):
    with pytest.raises(FogsimInputError, match="exactly one of medium"):
        fog_image(_img(), distance_m=_dist(), airlight=1.0, **kw)


def test_fog_given_three_ways_is_the_same():
    fog = Fog.from_mor(120.0)
    a = fog_image(_img(), distance_m=_dist(), fog=fog, airlight=1.0)
    b = fog_image(_img(), distance_m=_dist(), mor_m=120.0, airlight=1.0)
    c = fog_image(_img(), distance_m=_dist(), beta=fog.sigma_t_per_m, airlight=1.0)
    np.testing.assert_array_equal(a.foggy, b.foggy)
    np.testing.assert_array_equal(a.foggy, c.foggy)
    with pytest.raises(FogsimInputError, match="medium="):
        fog_image(_img(), distance_m=_dist(), fog=0.01, airlight=1.0)  # type: ignore[arg-type]
    with pytest.raises(FogsimInputError, match="beta"):
        fog_image(_img(), distance_m=_dist(), beta=0.0)
    with pytest.raises(FogsimInputError, match="mor_m"):
        fog_image(_img(), distance_m=_dist(), mor_m=-5.0)


def test_depth_and_distance():
    with pytest.raises(FogsimInputError, match="intrinsics"):
        fog_image(_img(), _dist(), beta=0.01)
    with pytest.raises(FogsimInputError, match="exactly one of depth_m"):
        fog_image(_img(), _dist(), distance_m=_dist(), beta=0.01, intrinsics=K)
    with pytest.raises(FogsimInputError, match="exactly one of depth_m"):
        fog_image(_img(), beta=0.01)


@pytest.mark.parametrize("mode, conv", [("reference", "reference"), ("physical", "physical")])
def test_depth_becomes_distance(mode, conv):
    z = _dist(3)
    res = fog_image(_img(), z, beta=0.01, intrinsics=K, mode=mode, airlight=1.0)
    np.testing.assert_array_equal(res.distance_m, z_depth_to_distance(z, K, conv))
    np.testing.assert_allclose(res.transmittance_raw, np.exp(-0.01 * res.distance_m), rtol=1e-15)


def test_refine_defaults():
    img, d = _img(), _dist()
    ref = fog_image(img, distance_m=d, beta=0.01, mode="reference", airlight=1.0)
    assert ref.refine == "guided"
    np.testing.assert_array_equal(ref.transmittance,
                                  guided_filter(ref.transmittance_raw, img, radius=20, eps=1e-3))
    lin = fog_image(img, distance_m=d, beta=0.01, mode="physical", airlight=1.0)
    assert lin.refine == "none"
    np.testing.assert_array_equal(lin.transmittance, lin.transmittance_raw)
    with pytest.raises(FogsimInputError, match="refine"):
        fog_image(img, distance_m=d, beta=0.01, refine="dbf2")
    with pytest.raises(FogsimInputError, match="mode"):
        fog_image(img, distance_m=d, beta=0.01, mode="srgb")


def test_nan_depth_filled_with_nearest():
    d = np.full((H, W), 50.0)
    d[:, W // 2:] = 300.0
    d[2, 1] = np.nan  # nearest valid: 50 m
    d[5, W - 2] = np.nan  # nearest valid: 300 m
    d[7:9, 7:9] = np.nan  # 2x2 hole straddling the 50/300 edge at column 8: cols 7 -> 50, 8 -> 300
    res = fog_image(_img(), distance_m=d, beta=0.01, airlight=1.0)
    want = np.where(np.arange(W)[None, :] < W // 2, 50.0, 300.0) * np.ones((H, 1))
    np.testing.assert_array_equal(res.distance_m, want)
    assert res.info["filled_invalid_px"] == 6
    assert res.parameters()["filled_invalid_px"] == 6
    # NaN z-depth is filled before the distance conversion
    res_z = fog_image(_img(), d, beta=0.01, intrinsics=K, airlight=1.0)
    np.testing.assert_array_equal(res_z.distance_m, z_depth_to_distance(want, K))
    with pytest.raises(FogsimInputError, match="NaN"):
        fog_image(_img(), distance_m=d, beta=0.01, invalid="error")
    with pytest.raises(FogsimInputError, match="invalid="):
        fog_image(_img(), distance_m=d, beta=0.01, invalid="zero")
    with pytest.raises(FogsimInputError, match="no valid pixel"):
        fog_image(_img(), distance_m=np.full((H, W), np.nan), beta=0.01)


def test_input_errors():
    with pytest.raises(FogsimInputError, match="does not match"):
        fog_image(_img(), distance_m=np.ones((H, W + 1)), beta=0.01)
    with pytest.raises(FogsimInputError, match="^depth: shape"):
        fog_image(_img(), np.ones((H + 1, W)), beta=0.01, intrinsics=K)
    with pytest.raises(FogsimInputError, match="negative"):
        fog_image(_img(), distance_m=-_dist(), beta=0.01)
    for bad in (_img().astype(np.float64) / 255, _img().astype(np.uint16), _img()[..., :2],
                _img()[..., 0]):
        with pytest.raises(FogsimInputError, match="uint8"):
            fog_image(bad, distance_m=_dist(), beta=0.01)
    with pytest.raises(FogsimInputError, match="numeric"):
        fog_image(_img(), distance_m=np.full((H, W), "a"), beta=0.01)


def test_integer_distance_accepted():
    res = fog_image(_img(), distance_m=np.full((H, W), 100, np.int32), beta=0.01, airlight=1.0)
    np.testing.assert_allclose(res.transmittance, math.exp(-1.0), rtol=1e-15)


@pytest.mark.parametrize("mode", ["physical", "reference"])
def test_angstrom_gives_per_channel_transmittance(mode):
    fog = Fog(sigma_t_per_m=0.01, angstrom_exponent=1.0)
    d = _dist(5)
    res = fog_image(_img(), distance_m=d, fog=fog, mode=mode, airlight=1.0)
    assert res.transmittance.shape == (H, W, 3)
    raw = res.transmittance_raw
    np.testing.assert_allclose(raw, np.exp(-d[..., None] * fog.sigma_t_rgb()), rtol=1e-14)
    assert np.all(raw[..., 2] < raw[..., 1]) and np.all(raw[..., 1] < raw[..., 0])
    if mode == "physical":
        np.testing.assert_array_equal(res.transmittance, raw)
    np.testing.assert_array_equal(res.foggy, compose_fog(_img(), res.transmittance, np.ones(3),
                                                         mode=mode))
    # grey fog: one channel
    grey = fog_image(_img(), distance_m=d, beta=0.01, mode=mode, airlight=1.0)
    assert grey.transmittance.shape == (H, W)


def test_airlight_options():
    img = _img()
    res = fog_image(img, distance_m=_dist(), beta=0.01)
    ref = estimate_airlight_reference(img)
    np.testing.assert_array_equal(res.airlight.value, ref.value)
    assert (res.airlight.row, res.airlight.col) == (ref.row, ref.col)
    p = res.parameters()
    assert p["airlight_method"] == "reference" and p["mode"] == "physical"
    assert p["sigma_t_per_m"] == 0.01 and p["mor_m"] == pytest.approx(299.57, abs=0.005)
    given = fog_image(img, distance_m=_dist(), beta=0.01, airlight="0.2,0.4,0.6")
    np.testing.assert_array_equal(given.airlight.value, [0.2, 0.4, 0.6])
    with pytest.raises(FogsimInputError, match="airlight"):
        fog_image(img, distance_m=_dist(), beta=0.01, airlight="2,2,2")


@pytest.mark.parametrize("mode", ["reference", "physical"])
def test_compose_with_uint8_transmittance_equals_fog_image(mode):
    img = _img(7)
    # sky (inf), the camera (0) and distances whose t0 is an exact 8-bit value are not available
    # in general, so use 0 / inf: t0 is exactly 1 / 0, and the PNG stores it exactly
    rng = np.random.default_rng(8)
    d = np.where(rng.random((H, W)) < 0.5, 0.0, np.inf)
    res = fog_image(img, distance_m=d, beta=0.02, mode=mode, refine="none")
    t8 = res.transmittance_uint8()
    assert t8.dtype == np.uint8 and set(np.unique(t8)) <= {0, 255}
    np.testing.assert_array_equal(compose(img, t8, "auto", mode=mode), res.foggy)
    # general t: compose with the float map is exactly fog_image; the PNG is within one code
    res = fog_image(img, distance_m=_dist(9), beta=0.01, mode=mode)
    np.testing.assert_array_equal(compose(img, res.transmittance, "auto", mode=mode), res.foggy)
    t8 = res.transmittance_uint8()
    np.testing.assert_array_equal(
        compose(img, t8, "reference", mode=mode),
        compose_fog(img, t8.astype(float) / 255.0, res.airlight.value, mode=mode))
    diff = np.abs(compose(img, t8, mode=mode).astype(int) - res.foggy.astype(int))
    assert diff.max() <= 1


def test_compose_errors():
    img = _img()
    with pytest.raises(FogsimInputError, match=r"\(H, W, 3\)"):
        compose(img[..., 0], np.ones((H, W)))
    with pytest.raises(FogsimInputError, match="transmittance: shape"):
        compose(img, np.ones((W, H)))
    with pytest.raises(FogsimInputError, match="outside"):
        compose(img, np.full((H, W), 1.5))
    with pytest.raises(FogsimInputError, match="mode"):
        compose(img, np.ones((H, W)), 1.0, mode="srgb")
    # 16-bit transmittance PNG: t = v / 65535
    t16 = np.full((H, W), 65535 // 2, np.uint16)
    np.testing.assert_array_equal(compose(img, t16, 1.0),
                                  compose_fog(img, np.full((H, W), (65535 // 2) / 65535), 1.0))
