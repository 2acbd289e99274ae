"""Exponential height fog: closed-form optical depth against quadrature and its limits."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad

from fogsim.errors import FogsimInputError
from fogsim.image import fog_image
from fogsim.camera import Intrinsics
from fogsim.physics import ExponentialHeightFog, Fog


@pytest.mark.parametrize("u", [-0.3, -0.01, 0.0, 1e-10, 0.05, 0.7, 1.0])
@pytest.mark.parametrize("d", [0.0, 3.0, 80.0, 400.0])
def test_optical_depth_matches_quadrature(u, d):
    f = ExponentialHeightFog(0.03, 12.0)
    h0 = 1.6  # the profile is a pure function of height; rays may pass below z = 0 here
    exact = quad(lambda s: float(f.sigma_t_at(h0 + u * s)), 0.0, d, epsabs=1e-13, epsrel=1e-12)[0]
    assert float(f.optical_depth(h0, u, d)) == pytest.approx(exact, rel=1e-9, abs=1e-12)


def test_limits():
    f = ExponentialHeightFog(0.02, 10.0)
    # horizontal ray at ground level is the homogeneous fog of the ground extinction
    assert float(f.optical_depth(0.0, 0.0, 150.0)) == pytest.approx(0.02 * 150.0)
    # upward rays to the sky see a finite optical depth sigma(h0) H / u ...
    assert float(f.optical_depth(0.0, 0.5, np.inf)) == pytest.approx(0.02 * 10.0 / 0.5)
    # ... horizontal and downward rays to infinity see none of the sky
    assert np.isinf(f.optical_depth(0.0, 0.0, np.inf)) and np.isinf(f.optical_depth(1.0, -0.1, np.inf))
    # a very thick layer is homogeneous
    thick = ExponentialHeightFog(0.02, 1e9)
    assert float(thick.optical_depth(1.5, 0.3, 200.0)) == pytest.approx(0.02 * 200.0, rel=1e-6)
    # zero density is clear air
    assert float(ExponentialHeightFog(0.0, 5.0).transmittance(1.5, 0.2, 100.0)) == 1.0
    assert ExponentialHeightFog.from_mor(50.0, 5.0).sigma_t_ground_per_m == pytest.approx(Fog.from_mor(50.0).sigma_t_per_m)


def test_monotone_and_bounded():
    f = ExponentialHeightFog(0.05, 8.0)
    d = np.linspace(0, 500, 200)
    for u in (-0.002, 0.0, 0.1, 0.9):
        t = f.transmittance(1.5, u, d)
        assert np.all((t >= 0) & (t <= 1)) and np.all(np.diff(t) <= 1e-15)
    # looking higher sees less fog at the same distance
    t_up = f.transmittance(1.5, np.array([0.0, 0.1, 0.3, 0.6]), 100.0)
    assert np.all(np.diff(t_up) > 0)


def test_bad_input():
    with pytest.raises(FogsimInputError, match="scale_height_m"):
        ExponentialHeightFog(0.01, 0.0)
    with pytest.raises(FogsimInputError, match="sigma_t_ground"):
        ExponentialHeightFog(-0.01, 3.0)
    f = ExponentialHeightFog(0.01, 3.0)
    with pytest.raises(FogsimInputError, match="distance_m"):
        f.optical_depth(1.0, 0.1, np.array([np.nan]))
    with pytest.raises(FogsimInputError, match="up_component"):
        f.optical_depth(1.0, 2.0, 1.0)


def test_fog_image_with_height_fog_sky_shows_through_above():
    h, w = 40, 20
    k = Intrinsics(fx=20.0, fy=20.0, cx=9.5, cy=19.5)
    img = np.zeros((h, w, 3), np.uint8)
    img[..., 2] = 200
    dist = np.full((h, w), np.inf)
    res = fog_image(img, distance_m=dist, height_fog=ExponentialHeightFog(0.05, 5.0), intrinsics=k,
                    camera_height_m=1.5, airlight=1.0)
    t = res.transmittance[:, 0]
    assert t[0] > 0.2  # high above the horizon the clear sky shows through
    assert t[-1] < 1e-6  # at the horizon the fog is infinitely deep
    assert np.all(np.diff(t) <= 0)
    with pytest.raises(FogsimInputError, match="not both"):
        fog_image(img, distance_m=dist, height_fog=ExponentialHeightFog(0.05, 5.0), mor_m=50,
                  intrinsics=k)
    with pytest.raises(FogsimInputError, match="intrinsics"):
        fog_image(img, distance_m=dist, height_fog=ExponentialHeightFog(0.05, 5.0))


@pytest.mark.parametrize("h0, H", [(800.0, 1.0), (1.5, 0.001), (5000.0, 2.0)])
def test_rays_from_many_scale_heights_up_keep_a_finite_optical_depth(h0, H):
    # a camera hundreds of scale heights above the ground (an aerial view of ground fog, or a
    # millimetre-thin layer): e^{(h0 - h_g)/H} overflows, the closed form must not
    f = ExponentialHeightFog(0.03, H)
    for u, d in ((-1.0, h0), (-0.8, h0 / 0.8), (-0.05, 30.0), (0.5, np.inf)):
        tau = float(f.optical_depth(h0, u, d))
        end = h0 + u * d if np.isfinite(d) else np.inf
        exact = 0.03 * H / abs(u) * abs(np.exp(-max(end, 0.0) / H) - np.exp(-h0 / H)) if u < 0 else 0.0
        assert np.isfinite(tau) and tau == pytest.approx(exact, rel=1e-9, abs=1e-300)


def test_free_flights_from_high_up_reach_the_layer():
    # sampled distances invert the optical depth from any height: tau(s) equals the target
    f = ExponentialHeightFog(0.03, 1.0)
    n = 500
    o = np.tile([[0.0, 0.0, 800.0]], (n, 1))
    u = np.tile([[0.0, 0.6, -0.8]], (n, 1))
    s = f.sample_distance_m(o, u, np.random.default_rng(3))
    target = -np.log1p(-np.random.default_rng(3).random(n))
    assert np.all(np.isfinite(s)) and np.all(s > 900.0)  # all reach the layer near the ground
    np.testing.assert_allclose(f.optical_depth_along(o, u, s), target, rtol=1e-9)
