"""Absurd coordinates in fogsim.lidar.fog_points (layout audit, seventeenth session): a point
beyond 1.34e154 m came back as a fog return at the sensor (its squared range overflowed), one
beyond 5e18 m crashed the waveform mode (an int64 bin index overflowed: a segfault)."""

from __future__ import annotations

import numpy as np
import pytest

from fogsim.lidar import fog_points
from fogsim.physics import Fog
from tests.checks import refused


@pytest.mark.parametrize("mode", ["physical", "waveform", "reference"])
@pytest.mark.parametrize("x", [1.4e154, 5e18, 2e9])
def test_coordinates_beyond_1e9_m_are_refused(mode, x):
    p = np.array([[x, 0, 0, 0.5], [0, -x, 0, 0.5]] + [[10.0, 0, 0, 0.5]] * 100)
    refused(fog_points, p, Fog.from_mor(60.0), "hdl64", intensity_scale="unit", mode=mode, rng=3,
            match="2 point(s) with a coordinate beyond 1e+09 m")


def test_a_far_point_within_the_bound_is_simulated_and_other_columns_may_be_large():
    # 1e8 m: beyond any sensor, lost or a fog return along its beam (not at the origin)
    p = np.array([[1e8, 0, 0, 0.5]] + [[10.0, 0, 0, 0.5]] * 100)
    r = fog_points(p, Fog.from_mor(60.0), "hdl64", intensity_scale="unit", rng=3)
    assert r.points[0, 0] > 0.5 and r.points[0, 1] == r.points[0, 2] == 0
    # a timestamp column in microseconds (1.6e15) is not a coordinate
    t = np.concatenate([p, np.full((101, 1), 1.6e15)], axis=1)
    r2 = fog_points(t, Fog.from_mor(60.0), "hdl64", intensity_scale="unit", rng=3)
    assert np.array_equal(r2.points[:, :4], r.points) and np.all(r2.points[:, 4] == 1.6e15)
