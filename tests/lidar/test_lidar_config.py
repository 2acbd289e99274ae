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

    with pytest.raises(FogsimInputError, match="homogeneous"):
        fog_points(_cloud(10), ExponentialHeightFog(Fog.from_mor(60.0), 5.0), intensity_scale="unit")
    with pytest.warns(FutureWarning, match="bare number"):
        fog_points(_cloud(10), 60.0, intensity_scale="unit")
