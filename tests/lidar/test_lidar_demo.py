"""The LiDAR demo part on a small scene (skipped while fogsim.scene is unavailable)."""

from __future__ import annotations

import numpy as np
import pytest


def test_synthetic_scan_and_demo(tmp_path):
    scene_mod = pytest.importorskip("fogsim.scene")
    if not hasattr(scene_mod, "cast_rays"):
        pytest.skip("fogsim.scene.cast_rays not available yet")
    from fogsim.demo.lidar_demo import run_lidar_demo, synthetic_scan

    scene = scene_mod.generate_street_scene(0)
    pts, labels = synthetic_scan(scene, azimuth_step_deg=2.0)
    assert pts.shape[1] == 5 and pts.shape[0] > 1000 and labels.shape == (pts.shape[0],)
    r = np.linalg.norm(pts[:, :3], axis=1)
    assert np.all(r < 120) and 0 <= pts[:, 3].min() and pts[:, 3].max() <= 1
    assert np.any(pts[:, 2] < -1.5)  # road hits below the sensor
    out = run_lidar_demo(tmp_path, mors=(50.0,), scene=scene)
    for rel in out["pictures"].values():
        assert (tmp_path / rel).stat().st_size > 5000
    assert out["summary"]["per_mor"]["50"]["fog return"] >= 0
