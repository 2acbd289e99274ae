"""The LiDAR plan: fog_points(points, medium, sensor, config) with named configs."""

from __future__ import annotations

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.lidar import HAHNER_2021, LIDAR_PHYSICAL, LidarFogConfig, fog_points, get_lidar_config
from fogsim.physics import Fog


def _cloud(n=2000, seed=0):
    rng = np.random.default_rng(seed)
    xyz = rng.uniform(-40, 40, (n, 3))
    xyz[:, 2] = rng.uniform(-2, 2, n)
    return np.c_[xyz, rng.uniform(0.05, 1.0, n)]


def test_configs_are_the_keyword_options():
    pts, fog = _cloud(), Fog.from_mor(40.0)
    a = fog_points(pts, fog, "hdl64", HAHNER_2021, intensity_scale="unit", rng=1)
    b = fog_points(pts, fog, sensor="hdl64", mode="reference", intensity_scale="unit", rng=1)
    np.testing.assert_array_equal(a.points, b.points)
    assert a.info["config"] == "hahner_2021" and a.info["fog"] == {"type": "Fog", "mor_m": 40.0}
    c = fog_points(pts, fog, "hdl64", LIDAR_PHYSICAL.with_(lost="keep"), intensity_scale="unit")
    d = fog_points(pts, fog, "hdl64", lost="keep", intensity_scale="unit")
    np.testing.assert_array_equal(c.points, d.points)
    assert c.info["config"] == d.info["config"] == "lidar_physical+lost=keep"
    assert len(c.points) == len(pts)  # lost points kept
    assert get_lidar_config("hahner_2021") is HAHNER_2021


def test_a_stated_fog_dict_is_a_fog():
    pts = _cloud(300)
    a = fog_points(pts, Fog.from_mor(60.0), intensity_scale="unit")
    b = fog_points(pts, {"type": "Fog", "mor_m": 60.0}, intensity_scale="unit")
    np.testing.assert_array_equal(a.points, b.points)


def test_bad_options_and_media_are_refused():
    with pytest.raises(FogsimInputError, match="return_mode='first'"):
        LidarFogConfig(return_mode="first")
    with pytest.raises(FogsimInputError, match="lost="):
        fog_points(_cloud(10), Fog.from_mor(60.0), lost="hide", intensity_scale="unit")
    with pytest.raises(FogsimInputError, match="config="):
        fog_points(_cloud(10), Fog.from_mor(60.0), config="stf", intensity_scale="unit")
    from fogsim.physics import ExponentialHeightFog

    with pytest.raises(FogsimInputError, match="reference mode"):
        fog_points(_cloud(10), ExponentialHeightFog(Fog.from_mor(60.0), 5.0), "hdl64", HAHNER_2021,
                   intensity_scale="unit")
    with pytest.raises(FogsimInputError, match="sensor_to_world"):
        fog_points(_cloud(10), ExponentialHeightFog(Fog.from_mor(60.0), 5.0), intensity_scale="unit",
                   sensor_to_world=np.ones((4, 4)))
    with pytest.warns(FutureWarning, match="bare number"):
        fog_points(_cloud(10), 60.0, intensity_scale="unit")


class _Wrapped:
    """A homogeneous fog that is not a Fog: it goes the heterogeneous (per-beam) way."""

    def __init__(self, fog):
        self.fog = fog
        for name in ("albedo", "hg_g", "angstrom_exponent", "reference_wavelength_nm"):
            setattr(self, name, getattr(fog, name))
        self.is_homogeneous = False

    def __getattr__(self, name):
        return getattr(self.fog, name)


def test_per_beam_path_equals_the_homogeneous_one_for_constant_fog():
    pts, fog = _cloud(5000, 3), Fog.from_mor(35.0)
    a = fog_points(pts, fog, intensity_scale="unit")
    b = fog_points(pts, _Wrapped(fog), intensity_scale="unit")
    assert (a.labels != b.labels).sum() <= 2  # decisions at exact ties may flip by an ulp
    same = a.labels == b.labels
    np.testing.assert_allclose(fog_points(pts, fog, intensity_scale="unit", lost="keep").points[same],
                               fog_points(pts, _Wrapped(fog), intensity_scale="unit",
                                          lost="keep").points[same], rtol=1e-12)


def test_height_fog_attenuates_beams_by_their_optical_depth():
    from fogsim.physics import ExponentialHeightFog

    ground = Fog.from_mor(30.0)
    hf = ExponentialHeightFog(ground, scale_height_m=3.0)
    rng = np.random.default_rng(4)
    n = 4000
    az = rng.uniform(-np.pi, np.pi, n)
    el = rng.uniform(-0.3, 0.4, n)
    r = rng.uniform(5.0, 60.0, n)
    d = np.c_[np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]
    pts = np.c_[d * r[:, None], np.full(n, 0.9)]
    res = fog_points(pts, hf, "hdl64", LIDAR_PHYSICAL.with_(lost="keep"), intensity_scale="unit",
                     sensor_to_world=(0.0, 0.0, 1.73))
    hard = res.labels == 1
    tau = hf.optical_depth_along(np.array([0.0, 0.0, 1.73]), d, r)
    np.testing.assert_allclose(res.points[hard, 3], 0.9 * np.exp(-2 * tau[hard]), rtol=1e-12)
    # beams that climb out of the ground fog keep more of their power than level ones
    up, level = el > 0.25, np.abs(el) < 0.05
    far = r > 40
    assert (hard & up & far).sum() / (up & far).sum() > (hard & level & far).sum() / (level & far).sum()
    assert res.info["fog"]["type"] == "ExponentialHeightFog"
    # a sensor above the layer top sees clear air near it: no fog returns
    top = ExponentialHeightFog(ground, 3.0, top_m=5.0)
    high = fog_points(pts, top, intensity_scale="unit", sensor_to_world=(0.0, 0.0, 20.0))
    assert high.counts()["fog return"] == 0
