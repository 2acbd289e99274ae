"""The FogMedium protocol: every medium answers the same questions, consistently."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fogsim.errors import FogsimInputError
from fogsim.physics import ExponentialHeightFog, Fog
from fogsim.physics.fog import lidar_backscatter_per_m_sr
from fogsim.physics.medium import FogMedium, medium_from_dict, medium_label

ORIGIN = np.array([0.0, 0.0, 1.5])


def _dirs(n: int, rng: np.random.Generator) -> np.ndarray:
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _media():
    from fogsim.render.media import height_exponential_fog

    fog = Fog.from_mor(120.0)
    hf = ExponentialHeightFog(fog, scale_height_m=8.0, top_m=40.0)
    return {"fog": fog, "height": hf,
            "grid": height_exponential_fog(hf, extent_m=300.0, nz=400)}


@pytest.mark.parametrize("name", ["fog", "height", "grid"])
def test_every_medium_satisfies_the_protocol(name):
    m = _media()[name]
    assert isinstance(m, FogMedium)
    assert 0.0 <= m.albedo <= 1.0 and -1.0 < m.hg_g < 1.0
    pts = np.array([[0.0, 0.0, 1.0], [10.0, -3.0, 20.0]])
    ext = m.extinction_per_m(pts)
    assert ext.shape == (2,) and np.all(ext >= 0)
    back = m.backscatter_per_m_sr(pts)
    np.testing.assert_allclose(back, lidar_backscatter_per_m_sr(ext, 0.046))


def test_clear_air_is_the_identity_everywhere():
    clear = Fog.clear()
    rng = np.random.default_rng(0)
    u = _dirs(50, rng)
    assert np.all(clear.optical_depth_along(ORIGIN, u, np.full(50, np.inf)) == 0)
    assert np.all(np.isinf(clear.sample_distance_m(ORIGIN, u, rng)))
    hf = ExponentialHeightFog(0.0, 5.0)
    assert np.all(hf.optical_depth_along(ORIGIN, u, np.full(50, 1e4)) == 0)


def test_homogeneous_optical_depth_is_beer_lambert():
    fog = Fog.from_mor(150.0)
    d = np.array([0.0, 150.0, 1e3])
    tau = fog.optical_depth_along(ORIGIN, np.array([1.0, 0.0, 0.0]), d)
    np.testing.assert_allclose(np.exp(-tau), [1.0, 0.05, math.exp(-fog.sigma_t_per_m * 1e3)])


def test_height_fog_top_clips_the_path():
    """Above the top there is no fog: a vertical ray sees the integral up to the top only."""
    g = Fog.from_mor(50.0)
    H, top = 10.0, 30.0
    hf = ExponentialHeightFog(g, H, top_m=top)
    up = np.array([0.0, 0.0, 1.0])
    exact = g.sigma_t_per_m * H * (math.exp(-1.5 / H) - math.exp(-top / H))
    assert float(hf.optical_depth_along(ORIGIN, up, np.inf)) == pytest.approx(exact, rel=1e-12)
    # from above the top looking down: only the part below the top counts
    above = np.array([0.0, 0.0, 50.0])
    down = np.array([0.0, 0.0, -1.0])
    want = g.sigma_t_per_m * H * (math.exp(-0.0 / H) - math.exp(-top / H))
    assert float(hf.optical_depth_along(above, down, 50.0)) == pytest.approx(want, rel=1e-12)
    assert float(hf.optical_depth_along(above, up, 1e3)) == 0.0


def test_grid_medium_marches_to_the_closed_form():
    m = _media()
    rng = np.random.default_rng(1)
    u = _dirs(64, rng)
    u[:, 2] = np.abs(u[:, 2])  # above the ground (the grid holds the ground value below it)
    d = rng.uniform(0.0, 80.0, 64)
    np.testing.assert_allclose(m["grid"].optical_depth_along(ORIGIN, u, d),
                               m["height"].optical_depth_along(ORIGIN, u, d), rtol=2e-3, atol=1e-6)


@pytest.mark.parametrize("name", ["fog", "height", "grid"])
def test_sampled_distances_follow_the_transmittance(name):
    """P(s <= d) = 1 - exp(-tau(d)) for the free-flight distances of every medium."""
    m = _media()[name]
    u = np.array([0.6, 0.0, 0.8])
    n = 20000 if name == "grid" else 100000
    s = m.sample_distance_m(np.tile(ORIGIN, (n, 1)), np.tile(u, (n, 1)), np.random.default_rng(2))
    for d in (5.0, 20.0, 60.0):
        want = 1.0 - math.exp(-float(m.optical_depth_along(ORIGIN, u, d)))
        assert (s <= d).mean() == pytest.approx(want, abs=4 * math.sqrt(want * (1 - want) / n) + 2e-3)


def test_sampling_is_seeded():
    hf = _media()["height"]
    u = _dirs(10, np.random.default_rng(3))
    a = hf.sample_distance_m(ORIGIN, u, np.random.default_rng(7))
    b = hf.sample_distance_m(ORIGIN, u, np.random.default_rng(7))
    np.testing.assert_array_equal(a, b)
    with pytest.raises(FogsimInputError, match="Generator"):
        hf.sample_distance_m(ORIGIN, u, 7)


@settings(max_examples=60, deadline=None)
@given(vis=st.floats(1.0, 1e5), contrast=st.sampled_from([0.05, 0.02, 0.1]),
       q=st.sampled_from([0.0, 0.7]), by_mor=st.booleans(), h=st.none() | st.floats(0.5, 500.0))
def test_stated_round_trips(vis, contrast, q, by_mor, h):
    fog = Fog.from_mor(vis, contrast=contrast, angstrom_exponent=q) if by_mor else \
        Fog.from_beta(3.0 / vis, angstrom_exponent=q)
    m = fog if h is None else ExponentialHeightFog(fog, h)
    back = medium_from_dict(m.stated())
    assert back == m and medium_label(back) == medium_label(m)
    if by_mor:
        assert back.stated_visibility_m if h is None else back.ground.stated_visibility_m == vis


def test_labels_say_it_the_way_the_user_did():
    assert medium_label(Fog.from_mor(150.0)) == "mor_150"
    assert medium_label(Fog.from_mor(150.0, contrast=0.02)) == "visibility_150_c0.02"
    assert medium_label(Fog.from_beta(0.01)) == "beta_0.01"
    assert medium_label(ExponentialHeightFog(Fog.from_mor(80.0), 20.0, top_m=60.0)) == \
        "mor_80_height20_top60"


def test_bad_media_are_refused():
    with pytest.raises(FogsimInputError, match="exactly one of mor_m"):
        Fog.from_dict({"mor_m": 5.0, "beta_per_m": 0.1})
    with pytest.raises(FogsimInputError, match="unknown keys"):
        Fog.from_dict({"mor_m": 5.0, "colour": "grey"})
    with pytest.raises(FogsimInputError, match="'type'"):
        medium_from_dict({"mor_m": 5.0})
    with pytest.raises(FogsimInputError, match="top_m"):
        ExponentialHeightFog(Fog.from_mor(50.0), 5.0, top_m=-1.0)
    with pytest.raises(FogsimInputError, match="unit vectors"):
        Fog.from_mor(50.0).optical_depth_along(ORIGIN, np.array([2.0, 0.0, 0.0]), 1.0)


def test_wavelength_scales_the_optical_depth():
    fog = Fog.from_mor(100.0, angstrom_exponent=1.0)
    hf = ExponentialHeightFog(fog, 10.0)
    u = np.array([1.0, 0.0, 0.0])
    for m in (fog, hf):
        r = m.optical_depth_along(ORIGIN, u, 50.0, wavelength_nm=905.0) / \
            m.optical_depth_along(ORIGIN, u, 50.0)
        assert float(r) == pytest.approx((905.0 / 550.0) ** -1.0, rel=1e-12)
