"""Parameter domains of the physics helpers outside the main fog path (point-light airlight,
halo and multiple-scattering fractions, the slab, transmittance, height fog): a value outside
a function's domain gets a one-line FogsimInputError naming the parameter, never a number."""

import math

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.physics import ExponentialHeightFog, Fog, optical_depth, transmittance
from fogsim.physics.apsf import apsf, multiple_scatter_fraction
from fogsim.physics.multiple_scattering import forward_halo_fraction
from fogsim.physics.point_airlight import airlight_quadrature, point_light_airlight
from fogsim.physics.slab import slab_reflectance, slab_transmittance

LIGHT = [10.0, 1.0, 0.0]


@pytest.mark.parametrize("view_dir, word", [([0, 0, 0], "view_dir"), ([np.nan, 1, 0], "view_dir"),
                                            ([1, 0], "view_dir")])
def test_airlight_quadrature_refuses_bad_directions(view_dir, word):
    with pytest.raises(FogsimInputError, match=word):
        airlight_quadrature(0.02, LIGHT, view_dir, 50.0)


@pytest.mark.parametrize("kw, word", [(dict(light_m=[np.nan, 0, 0]), "light_m"),
                                      (dict(d_vp=np.nan), "d_vp"),
                                      (dict(intensity=-1.0), "intensity"),
                                      (dict(albedo=2.0), "albedo"),
                                      (dict(g="0.5"), "g"),
                                      (dict(beta="0.02"), "beta")])
def test_airlight_quadrature_refuses_bad_values(kw, word):
    a = dict(beta=0.02, light_m=LIGHT, view_dir=[1, 0, 0], d_vp=50.0)
    a.update(kw)
    with pytest.raises(FogsimInputError, match=word):
        airlight_quadrature(a.pop("beta"), a.pop("light_m"), a.pop("view_dir"), a.pop("d_vp"), **a)


def test_airlight_quadrature_unchanged_on_valid_rays():
    la = airlight_quadrature(0.02, [10 * math.cos(0.3), 10 * math.sin(0.3), 0], [[1, 0, 0], [2, 0, 0]], 50.0)
    assert np.allclose(la, 0.001089479, atol=1e-9)  # a direction's length does not matter


@pytest.mark.parametrize("kw, word", [(dict(gamma=np.nan), "gamma"), (dict(d_sv=np.nan), "d_sv"),
                                      (dict(d_vp=np.nan), "d_vp"), (dict(albedo=1.5), "albedo"),
                                      (dict(intensity=np.nan), "intensity")])
def test_point_light_airlight_refuses_nan(kw, word):
    a = dict(beta=0.02, d_sv=10.0, d_vp=50.0, gamma=0.3)
    a.update(kw)
    with pytest.raises(FogsimInputError, match=word):
        point_light_airlight(**a)


def test_halo_fraction_domain_and_limit():
    assert float(forward_halo_fraction(np.inf, 0.87)) == 0.0
    assert np.array_equal(forward_halo_fraction([1e3, np.inf], 0.87) < 1e-90, [True, True])
    for bad in (-1.0, np.nan, "2"):
        with pytest.raises(FogsimInputError, match="T="):
            forward_halo_fraction(bad, 0.87)
    with pytest.raises(FogsimInputError, match="albedo"):
        forward_halo_fraction(1.0, 0.87, albedo="1")


def test_multiple_scatter_fraction_is_the_poisson_count_with_albedo():
    T = np.array([0.0, 0.5, 3.0, 20.0])
    for w in (1.0, 0.5, 0.0):
        want = np.exp(-T) * (np.exp(w * T) - 1 - w * T)
        got = multiple_scatter_fraction(T, w)
        assert np.allclose(got, want, rtol=1e-12, atol=1e-300)
        assert np.all((got >= 0) & (got <= 1))
    assert float(multiple_scatter_fraction(np.inf)) == 1.0
    assert float(multiple_scatter_fraction(np.inf, 0.9)) == 0.0
    for kw in (dict(T=-1.0), dict(T=np.nan), dict(T=2.0, albedo=5.0)):
        with pytest.raises(FogsimInputError):
            multiple_scatter_fraction(**kw)


def test_apsf_refuses_negative_thickness():
    with pytest.raises(FogsimInputError, match="T="):
        apsf(0.1, -1.0, 0.87)
    with pytest.raises(FogsimInputError, match="q="):
        apsf(0.1, 2.0, 1.0)


@pytest.mark.parametrize("fn", [slab_transmittance, slab_reflectance])
@pytest.mark.parametrize("kw, word", [(dict(tau=-1.0), "tau"), (dict(tau=float("nan")), "tau"),
                                      (dict(tau="2"), "tau"), (dict(tau=True), "tau"),
                                      (dict(tau=1.0, albedo=2.0), "albedo"),
                                      (dict(tau=1.0, albedo="1"), "albedo"),
                                      (dict(tau=1.0, mu0=0.0), "mu0"), (dict(tau=1.0, mu0=-1.0), "mu0"),
                                      (dict(tau=1.0, g=1.0), "g"), (dict(tau=1.0, g=-0.6), "g"),
                                      (dict(tau=np.array([1.0, 2.0])), "tau")])
def test_slab_functions_check_their_parameters(fn, kw, word):
    with pytest.raises(FogsimInputError, match=word):
        fn(**kw)


def test_slab_reflectance_energy_and_range():
    for tau in (0.0, 0.3, 3.0, 30.0):
        for mu0 in (0.2, 1.0):
            r = slab_reflectance(tau, mu0=mu0)
            assert 0.0 <= r <= 1.0
            assert r + slab_transmittance(tau, mu0=mu0) == pytest.approx(1.0, abs=1e-9)
    assert slab_reflectance(2.0, albedo=0.5) < slab_reflectance(2.0)


@pytest.mark.parametrize("bad", ["abc", "150", True, None, 1 + 2j, [[1, 2], [3]], [-1.0], [np.nan]])
def test_transmittance_names_the_distance(bad):
    for fn in (transmittance, optical_depth):
        with pytest.raises(FogsimInputError, match="distance_m"):
            fn(bad, 0.01)


def test_height_fog_names_its_parameters():
    hf = ExponentialHeightFog(Fog.from_mor(50.0), 10.0)
    with pytest.raises(FogsimInputError, match="distance_m"):
        hf.optical_depth(0, 0.5, "10")
    with pytest.raises(FogsimInputError, match="origin_height_m"):
        hf.optical_depth("a", 0.5, 10)
    with pytest.raises(FogsimInputError, match="up_component"):
        hf.optical_depth(0, 2.0, 10)
    with pytest.raises(FogsimInputError, match="broadcast"):
        hf.optical_depth(np.zeros(3), np.zeros(2), 10)
    with pytest.raises(FogsimInputError, match="height_m"):
        hf.sigma_t_at("a")
    assert float(hf.sigma_t_at(-np.inf)) == hf.sigma_t_ground_per_m  # below the ground
