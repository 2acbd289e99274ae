"""The closed form's fog-return onset is where docs/lidar.md says (MOR ~81 m for the Velodyne
presets' 4 ns pulse): the docs said MOR 150 m, the number for the 20 ns pulse the presets had
before they took Velodyne's value, and nothing checked the sentence."""

from __future__ import annotations

import numpy as np
import pytest

from fogsim.lidar import fog_points
from fogsim.physics import Fog


def _fog_returns(mor_m: float, sensor: str) -> int:
    # dim targets far away: their echo is below the floor in this fog, so each beam reports the
    # fog echo exactly when the fog echo is above the floor (the onset does not depend on them)
    az = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    pts = np.column_stack([60 * np.cos(az), 60 * np.sin(az), np.full(200, -1.0), np.full(200, 0.05)])
    res = fog_points(pts.astype(np.float32), Fog.from_mor(mor_m), sensor=sensor, intensity_scale="unit")
    return res.counts()["fog return"]


@pytest.mark.parametrize("sensor, onset_m", [("hdl64", 81.0), ("hdl32", 81.0), ("vlp16", 81.0),
                                              ("vlp32c", 219.0), ("os1-64", 132.0)])
def test_fog_returns_switch_on_at_the_documented_mor(sensor, onset_m):
    assert _fog_returns(onset_m * 1.05, sensor) == 0
    assert _fog_returns(onset_m * 0.95, sensor) == 200
