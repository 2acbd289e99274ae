"""Fog a LiDAR scan with the Python API: a synthetic HDL-64 scan of fogsim's procedural street.

The same `Fog` object would drive the camera image of the frame. Prints the per-point labels
for several MOR; writes a KITTI-style .bin and the labels into ./example_out/.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from fogsim import Fog
from fogsim.demo.lidar_demo import synthetic_scan
from fogsim.io.pointcloud import write_points
from fogsim.lidar import fog_points
from fogsim.scene import generate_street_scene

out = Path(sys.argv[1] if len(sys.argv) > 1 else "example_out")
points, semantic = synthetic_scan(generate_street_scene(0), sensor="hdl64")  # x y z intensity ring
print(f"{len(points)} points, intensity in [0, 1] (KITTI convention)")
rng = np.random.default_rng(0)
for mor in (300.0, 100.0, 50.0):
    res = fog_points(points, Fog.from_mor(mor), sensor="hdl64", intensity_scale="unit", rng=rng)
    print(f"MOR {mor:g} m: {res.counts()}")
write_points(out / "street_mor50.bin", res.points[:, :4], columns=("x", "y", "z", "intensity"),
             format="kitti", intensity_scale="unit")
np.save(out / "street_mor50_labels.npy", res.labels_out)
print(f"wrote {out}/street_mor50.bin")
