"""Exponential height fog below its ground height: one profile, clamped at the ground, in
sigma_t_at, the closed-form optical depth, the transmittance and free-flight sampling (they used
to grow without limit below the ground, while density_grid clamped)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.integrate import quad

from fogsim.errors import FogsimInputError
from fogsim.physics import ExponentialHeightFog, Fog, ground_fog


def _random_medium(rng):
    zg = rng.uniform(-20.0, 20.0)
    top = np.inf if rng.random() < 0.4 else zg + rng.uniform(1.0, 80.0)
    return ExponentialHeightFog(Fog.from_mor(rng.uniform(20.0, 300.0)), rng.uniform(2.0, 30.0),
                                ground_height_m=zg, top_m=top)


def _sigma(h, z):
    """The profile, independently: sigma_g exp(-max(z - z_g, 0) / H) up to the top."""
    if z > h.top_m:
        return 0.0
    return h.sigma_t_ground_per_m * np.exp(-max(z - h.ground_height_m, 0.0) / h.scale_height_m)


def test_extinction_below_the_ground_is_the_ground_value():
    h = ExponentialHeightFog(Fog.from_mor(150.0), 10.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow far below the ground
        s = h.sigma_t_at([0.0, -50.0, -1e4, -np.inf])
    np.testing.assert_array_equal(s, h.sigma_t_ground_per_m)
    raised = ExponentialHeightFog(Fog.from_mor(150.0), 10.0, ground_height_m=20.0)
    assert float(raised.sigma_t_at(1.5)) == raised.sigma_t_ground_per_m
    assert float(raised.sigma_t_at(30.0)) == pytest.approx(raised.sigma_t_ground_per_m * np.exp(-1.0))


def test_closed_form_matches_quadrature_on_rays_crossing_the_ground():
    rng = np.random.default_rng(1)
    n_cross = n_below = 0
    for _ in range(300):
        h = _random_medium(rng)
        zg, top = h.ground_height_m, h.top_m
        h0 = zg + rng.uniform(-30.0, 40.0)
        u, d = rng.uniform(-1.0, 1.0), rng.uniform(0.0, 300.0)
        kinks = [s for s in ((zg - h0) / u, (top - h0) / u if np.isfinite(top) else -1.0) if 0 < s < d]
        n_cross += bool(kinks and kinks[0] == (zg - h0) / u)
        n_below += h0 < zg
        exact = quad(lambda s: _sigma(h, h0 + s * u), 0.0, d, points=kinks or None,
                     limit=200, epsabs=1e-13, epsrel=1e-11)[0]
        tau = float(h.optical_depth(h0, u, d))
        assert tau == pytest.approx(exact, rel=1e-9, abs=1e-12)
        assert float(h.transmittance(h0, u, d)) == pytest.approx(np.exp(-exact), rel=1e-9)
    assert n_cross > 50 and n_below > 50  # the cases are exercised


def test_closed_form_below_the_ground_values():
    h = ExponentialHeightFog(Fog.from_mor(150.0), 10.0)
    sg = h.sigma_t_ground_per_m
    # a ray from 1.5 m going down at u = -0.2 crosses the ground at 7.5 m: the rest at sigma_g
    above = sg * np.exp(-0.15) * np.expm1(7.5 * 0.02) / 0.02
    assert float(h.optical_depth(1.5, -0.2, 100.0)) == pytest.approx(above + sg * 92.5, rel=1e-12)
    # starting below the ground: constant extinction, then the exponential from the ground up
    assert float(h.optical_depth(-5.0, 0.0, 40.0)) == pytest.approx(sg * 40.0, rel=1e-12)
    assert float(h.optical_depth(-5.0, -1.0, 40.0)) == pytest.approx(sg * 40.0, rel=1e-12)
    assert float(h.optical_depth(-5.0, 1.0, np.inf)) == pytest.approx(sg * 5.0 + sg * 10.0, rel=1e-12)
    assert float(h.optical_depth(-5.0, -0.5, np.inf)) == np.inf


def test_voxelised_ground_fog_agrees_below_the_ground():
    """ground_fog's box is clear air below its bottom: with the box reaching below the ground, the
    voxels (ground value there, as density_grid has it) and the closed form agree."""
    h = ExponentialHeightFog(Fog.from_mor(150.0), 10.0)
    field = ground_fog(h, nz=512, bottom_m=-40.0)
    o, u = np.array([0.0, 0.0, 1.5]), np.array([np.sqrt(0.96), 0.0, -0.2])
    closed = float(h.optical_depth(1.5, -0.2, 100.0))
    assert float(field.optical_depth_along(o, u, 100.0)) == pytest.approx(closed, rel=2e-3)
    assert 1.9 < closed < 2.1  # (the closed form used to give 5.49 here)


def test_sampled_distances_invert_the_optical_depth_across_the_ground():
    rng = np.random.default_rng(2)
    for trial in range(60):
        h = _random_medium(rng)
        n = 400
        o = np.zeros((n, 3))
        o[:, 2] = h.ground_height_m + rng.uniform(-30.0, 40.0, n)
        uz = rng.uniform(-1.0, 1.0, n)
        uz[:20] = 0.0
        dirs = np.stack([np.sqrt(1.0 - uz ** 2), np.zeros(n), uz], axis=-1)
        s = h.sample_distance_m(o, dirs, np.random.default_rng(trial))
        target = -np.log1p(-np.random.default_rng(trial).random(n))  # the same draws
        hit = np.isfinite(s)
        tau = h.optical_depth(o[:, 2], uz, np.where(hit, s, 0.0))
        np.testing.assert_allclose(tau[hit], target[hit], rtol=1e-9, atol=1e-12)
        # no event: the ray leaves the fog with less optical depth than drawn
        escape = h.optical_depth(o[:, 2], uz, np.inf)
        assert np.all(target[~hit] >= escape[~hit] * (1 - 1e-12))
        below = o[:, 2] < h.ground_height_m
        assert hit[below & (uz <= 0)].all()  # below the ground going down or level: always
        # there the extinction is the ground's all along: s = tau* / sigma_g
        flat = below & (uz <= 0)
        np.testing.assert_allclose(s[flat], target[flat] / h.sigma_t_ground_per_m, rtol=1e-12)
        # and from below the ground upwards, until the ground height is reached
        rise = below & (uz > 0)
        first = rise & (target < h.sigma_t_ground_per_m * (h.ground_height_m - o[:, 2]) / np.where(uz > 0, uz, 1))
        np.testing.assert_allclose(s[first], target[first] / h.sigma_t_ground_per_m, rtol=1e-12)


@pytest.mark.parametrize("call", [
    lambda h: h.optical_depth(np.nan, 1.0, 10.0),
    lambda h: h.optical_depth([1.5, np.inf], 1.0, 10.0),
    lambda h: h.transmittance(1.5, np.nan, 10.0),
    lambda h: h.optical_depth_along(np.array([0.0, 0.0, np.nan]), np.array([1.0, 0.0, 0.0]), 50.0),
    lambda h: h.sample_distance_m(np.array([0.0, 0.0, np.nan]), np.array([1.0, 0.0, 0.0]),
                                  np.random.default_rng(0)),
    lambda h: h.sigma_t_at([0.0, np.nan]),
    lambda h: h.extinction_per_m(np.array([0.0, 0.0, np.nan])),
], ids=["height-nan", "height-inf", "up-nan", "origin-nan", "sample-origin-nan", "sigma-nan",
        "points-nan"])
def test_non_finite_heights_and_directions_are_refused(call):
    h = ExponentialHeightFog(Fog.from_mor(50.0), 10.0)
    with pytest.raises(FogsimInputError, match="origin_height_m|up_component|origins_m|height_m"):
        call(h)


def test_nan_directions_are_refused_by_every_medium():
    for m in (Fog.from_mor(50.0), ExponentialHeightFog(Fog.from_mor(50.0), 10.0)):
        with pytest.raises(FogsimInputError, match="directions"):
            m.optical_depth_along(np.zeros(3), np.array([np.nan, 0.0, 0.0]), 10.0)
        with pytest.raises(FogsimInputError, match="origins_m"):
            m.optical_depth_along(np.array([np.inf, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]), 10.0)
