"""Bad input to the physics functions raises FogsimInputError naming the parameter (and good
input of numpy types is accepted): the audit's findings, one test each."""

from __future__ import annotations

import math

import numpy as np
import pytest

import fogsim
from fogsim.errors import FogsimInputError
from fogsim.physics import (
    ExponentialHeightFog,
    Fog,
    fbm_banks,
    lidar_backscatter_per_m_sr,
    linear_to_srgb,
    luminance,
    medium_from_dict,
    medium_label,
    mor_to_extinction,
    optical_depth,
    rgb_to_gray_matlab,
    srgb_to_linear,
    transmittance,
    valley_fog,
    worley_patches,
)

HAZE = Fog(0.01, angstrom_exponent=1.0)


# -- 5: wavelengths ------------------------------------------------------------------------------
@pytest.mark.parametrize("lam", [-500.0, 0.0, None, math.nan, math.inf, "550", [550.0, -1.0]])
def test_wavelengths_must_be_finite_and_positive(lam):
    for fog in (HAZE, Fog.from_mor(100.0)):  # grey fog checks them too
        with pytest.raises(FogsimInputError, match="wavelength_nm"):
            fog.sigma_t_at(lam)
        if lam is not None:  # None: the medium's reference wavelength
            with pytest.raises(FogsimInputError, match="wavelength_nm"):
                fog.extinction_per_m(np.zeros(3), wavelength_nm=lam)
    with pytest.raises(FogsimInputError, match="wavelength_nm"):
        HAZE.beta_back_at(lam)


def test_beta_back_at_zero_wavelength_is_refused_not_divided():
    with pytest.raises(FogsimInputError, match="wavelength_nm"):
        HAZE.beta_back_at(0)
    assert HAZE.sigma_t_at(np.array([550.0, 1100.0])).tolist() == [0.01, 0.005]


# -- 6, 21: optical_depth and transmittance share their checks ------------------------------------
def test_optical_depth_of_clear_air_at_infinity_is_zero():
    assert float(optical_depth(np.inf, 0.0)) == 0.0
    assert float(transmittance(np.inf, 0.0)) == 1.0
    np.testing.assert_array_equal(optical_depth([1.0, np.inf], [0.0, 0.1]), [[0.0, 0.1], [0.0, np.inf]])
    np.testing.assert_array_equal(optical_depth([1.0, 2.0], 0.5), [0.5, 1.0])


@pytest.mark.parametrize("args, match", [((np.nan, 0.01), "distance_m"), ((-1.0, 0.01), "distance_m"),
                                         ((1.0, -0.01), "sigma_t_per_m"), ((1.0, np.nan), "sigma_t_per_m"),
                                         ((1.0, None), "sigma_t_per_m")])
def test_optical_depth_refuses_what_transmittance_refuses(args, match):
    for fn in (optical_depth, transmittance):
        with pytest.raises(FogsimInputError, match=match):
            fn(*args)


def test_per_channel_extinction_must_be_one_dimensional():
    for fn in (optical_depth, transmittance):
        with pytest.raises(FogsimInputError, match=r"^sigma_t_per_m: .*1-D"):
            fn(np.array([1.0, 2.0]), [[0.01, 0.02]])


# -- 7: LiDAR backscatter ------------------------------------------------------------------------
@pytest.mark.parametrize("sigma", [-0.01, math.nan, math.inf, None, np.array([0.01, -1.0])])
def test_backscatter_refuses_bad_extinction(sigma):
    with pytest.raises(FogsimInputError, match="sigma_t_per_m"):
        lidar_backscatter_per_m_sr(sigma)


@pytest.mark.parametrize("k", [-1.0, 0.0, math.inf, math.nan, 2.0, None])
def test_backscatter_refuses_bad_k(k):
    with pytest.raises(FogsimInputError, match=r"^k="):
        lidar_backscatter_per_m_sr(0.01, k=k)
    assert lidar_backscatter_per_m_sr(0.06) == pytest.approx(9.213e-4, abs=5e-8)


# -- 10, 17: colour encodings ----------------------------------------------------------------------
def test_srgb_to_linear_refuses_integer_codes():
    with pytest.raises(FogsimInputError, match="divide 8-bit codes by 255"):
        srgb_to_linear(np.array([128, 255], np.uint8))
    with pytest.raises(FogsimInputError, match="divide"):
        srgb_to_linear(np.array([True]))
    assert srgb_to_linear(np.array([128, 255], np.uint8) / 255.0)[1] == 1.0


def test_colour_encodings_refuse_nan():
    for fn in (srgb_to_linear, linear_to_srgb):
        with pytest.raises(FogsimInputError, match="NaN"):
            fn(np.array([0.5, np.nan]))
        with pytest.raises(FogsimInputError, match="NaN"):
            fn(np.array([np.nan], np.float32))
    np.testing.assert_allclose(linear_to_srgb([-1.0, np.inf]), [0.0, 1.0], atol=1e-15)  # clipped


@pytest.mark.parametrize("shape", [(2, 4), (2, 2), (3,)[:0]])
def test_grey_and_luminance_need_three_channels(shape):
    for fn in (rgb_to_gray_matlab, luminance):
        with pytest.raises(FogsimInputError, match=r"\(\.\.\., 3\)"):
            fn(np.ones(shape))
    assert float(luminance([1.0, 1.0, 1.0])) == pytest.approx(1.0)


# -- 13, 25: the Fog's fields -------------------------------------------------------------------
@pytest.mark.parametrize("field, value", [
    ("reference_wavelength_nm", math.inf), ("reference_wavelength_nm", None), ("reference_wavelength_nm", "x"),
    ("angstrom_exponent", 1e300), ("angstrom_exponent", -5.0), ("angstrom_exponent", 9.0),
    ("angstrom_exponent", None),
    ("angstrom_exponent", "x"), ("backscatter_k", math.inf), ("backscatter_k", 5.0), ("backscatter_k", None),
    ("backscatter_k", "x"), ("albedo", None), ("albedo", "x"), ("albedo", True), ("hg_g", None),
    ("hg_g", "x"), ("contrast", None), ("contrast", "0.05")])
def test_fog_fields_need_sane_finite_numbers(field, value):
    with pytest.raises(FogsimInputError, match=f"^{field}="):
        Fog(0.01, **{field: value})


def test_fog_fields_accept_numpy_numbers_and_store_floats():
    fog = Fog(np.float32(0.01), albedo=np.int64(1), hg_g=np.float32(0.5), angstrom_exponent=np.int8(1),
              backscatter_k=np.float64(0.05), reference_wavelength_nm=np.int32(550))
    for name in ("sigma_t_per_m", "albedo", "hg_g", "angstrom_exponent", "backscatter_k",
                 "reference_wavelength_nm", "contrast"):
        assert type(getattr(fog, name)) is float
    assert Fog(0.01, angstrom_exponent=8.0).angstrom_exponent == 8.0  # the range's ends (as the CLI's)
    assert Fog(0.01, angstrom_exponent=-4.0).angstrom_exponent == -4.0


# -- 14: a float32 contrast is the named convention -------------------------------------------------
@pytest.mark.parametrize("c, key, label", [(np.float32(0.05), "mor_m", "mor_150"),
                                           (np.float32(0.02), "visibility_m", "visibility_150_c0.02")])
def test_float32_contrast_snaps_to_the_named_convention(c, key, label):
    fog = Fog.from_mor(150.0, contrast=c)
    assert fog.contrast == float(np.float64(c).round(2)) and type(fog.contrast) is float
    assert key in fog.stated() and medium_label(fog) == label
    assert fog.sigma_t_per_m == Fog.from_mor(150.0, contrast=float(np.float64(c).round(2))).sigma_t_per_m
    assert mor_to_extinction(150.0, contrast=c) == mor_to_extinction(150.0, contrast=round(float(c), 2))
    assert Fog.from_mor(150.0, contrast=0.0500001).contrast == 0.0500001  # 2e-6 away: kept


# -- 15, 24, 26, 29b: visibilities and records -----------------------------------------------------
@pytest.mark.parametrize("call", [lambda: mor_to_extinction(True), lambda: mor_to_extinction(np.array([True])),
                                  lambda: Fog.from_dict({"mor_m": True}), lambda: Fog.from_mor(True),
                                  lambda: Fog.from_dict({"visibility_m": True, "contrast": 0.02}),
                                  lambda: Fog.from_dict({"sigma_t_per_m": True})])
def test_true_is_never_one_metre(call):
    with pytest.raises(FogsimInputError, match="mor_m|visibility_m|sigma_t_per_m"):
        call()


@pytest.mark.parametrize("record, match", [
    ({"type": "ExponentialHeightFog", "ground": 0.01, "scale_height_m": 10}, "'ground'"),
    ({"type": "ExponentialHeightFog", "ground": {"mor_m": 100}}, "'scale_height_m'"),
    ({"type": "ExponentialHeightFog", "ground": {"mor_m": 100}, "scale_height_m": "x"}, "^scale_height_m="),
    ({"type": "ExponentialHeightFog", "ground": {"mor_m": 100}, "scale_height_m": 5, "top_m": None}, "^top_m="),
    ({"type": "Fog", "mor_m": "abc"}, "^mor_m='abc'"),
    ({"type": "Fog", "beta_per_m": "abc"}, "^beta_per_m='abc'"),
    ({"type": "Fog", "mor_m": 100, "albedo": "x"}, "^albedo='x'"),
    ({"type": "Fog", "mor_m": 100, "contrast": None}, "^contrast=None"),
    ({"type": "FogFieldSpec", "fog": {"mor_m": 100}}, "'spec'"),
    ({"type": "FogFieldSpec", "spec": "banks", "fog": {"mor_m": 100}, "seed": "x"}, "^seed="),
])
def test_malformed_records_name_the_key(record, match):
    with pytest.raises(FogsimInputError, match=match):
        medium_from_dict(record)


def test_records_round_trip_still():
    for m in (Fog.from_mor(150.0), Fog.from_mor(80.0, contrast=0.02, angstrom_exponent=1.0),
              ExponentialHeightFog(Fog.from_mor(50.0), 10.0, ground_height_m=2.0, top_m=60.0)):
        assert medium_from_dict(m.stated()) == m


def test_a_one_element_array_is_a_visibility_but_two_are_not():
    assert Fog.from_mor(np.array([150.0])) == Fog.from_mor(150.0)
    with pytest.raises(FogsimInputError, match="^mor_m=.*single"):
        Fog.from_mor(np.array([150.0, 300.0]))


def test_subnormal_visibility_names_mor_m():
    with pytest.raises(FogsimInputError, match="^mor_m=5e-324: too small"):
        Fog.from_mor(5e-324)
    with pytest.raises(FogsimInputError, match="^sigma_t_per_m=5e-324: too small"):
        fogsim.extinction_to_mor(5e-324)


# -- 25, 30: the height fog's numbers -------------------------------------------------------------
@pytest.mark.parametrize("kw, match", [({"top_m": None}, "^top_m=None"), ({"ground_height_m": None}, "^ground_height_m=None"),
                                       ({"ground_height_m": "x"}, "^ground_height_m="),
                                       ({"scale_height_m": True}, "^scale_height_m=True"),
                                       ({"top_m": -1.0}, "^top_m=-1.0: expected a layer top above")])
def test_height_fog_numbers(kw, match):
    args = {"ground": Fog.from_mor(50.0), "scale_height_m": 10.0, **kw}
    with pytest.raises(FogsimInputError, match=match):
        ExponentialHeightFog(**args)
    with pytest.raises(FogsimInputError, match="^contrast=None"):
        mor_to_extinction(150.0, contrast=None)


def test_numpy_integers_are_heights():
    h = ExponentialHeightFog(Fog.from_mor(50.0), scale_height_m=np.int64(10), ground_height_m=np.int32(1),
                             top_m=np.int64(40))
    assert (h.scale_height_m, h.ground_height_m, h.top_m) == (10.0, 1.0, 40.0)
    assert type(h.scale_height_m) is float


# -- 27, 29c: the field generators -----------------------------------------------------------------
def test_fbm_banks_caps_its_noise_lattice():
    rng = np.random.default_rng(0)
    with pytest.raises(FogsimInputError, match="^bank_size_m=0.01: .* noise lattice"):
        fbm_banks(Fog.from_mor(100.0), rng, bank_size_m=0.01)
    with pytest.raises(FogsimInputError, match="extent_m=1e\\+300"):
        fbm_banks(Fog.from_mor(100.0), rng, extent_m=1e300)
    a = fbm_banks(Fog.from_mor(100.0), np.random.default_rng(3), shape=(6, 8, 8))
    b = fbm_banks(Fog.from_mor(100.0), np.random.default_rng(3), shape=(6, 8, 8))
    assert a.digest() == b.digest()


def test_valley_terrain_of_the_wrong_shape():
    with pytest.raises(FogsimInputError, match=r"^terrain: returned heights of shape \(3,\)"):
        valley_fog(Fog.from_mor(100.0), terrain=lambda x, y: np.zeros(3), shape=(4, 6, 6))
    with pytest.raises(FogsimInputError, match="^terrain: returned <U1"):
        valley_fog(Fog.from_mor(100.0), terrain=lambda x, y: np.full((6, 6), "a"), shape=(4, 6, 6))
    valley_fog(Fog.from_mor(100.0), terrain=lambda x, y: 0.0 * x + 0.0 * y, shape=(4, 6, 6))


def test_worley_blames_aspect_without_a_300_digit_count():
    with pytest.raises(FogsimInputError, match=r"aspect=1e-300: ~\d\.\d+e\+\d+ feature points") as e:
        worley_patches(Fog.from_mor(100.0), np.random.default_rng(0), aspect=1e-300)
    assert len(str(e.value)) < 300
