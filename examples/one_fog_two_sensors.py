"""One fog for the camera and the LiDAR of one sample (procedural street, no data needed).

A fog-density distribution draws a *medium* (a ``fogsim.Fog``, stated as the distribution states
densities), and the same medium goes through both sensor plans:
``fog_image(clear, geometry, medium, config)`` and ``fog_points(points, medium, sensor, config)``.
Then the same ground-level fog as a height profile (``ExponentialHeightFog``) for the camera.
Writes PNGs and a JSON record into ./example_out/ (or the folder given as argument).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

import fogsim
from fogsim.augment import UniformMOR
from fogsim.demo.lidar_demo import synthetic_scan
from fogsim.image import PHYSICAL, ImageGeometry, fog_image
from fogsim.io.images import write_image
from fogsim.lidar import LIDAR_PHYSICAL, fog_points
from fogsim.scene import default_intrinsics, generate_street_scene, render_camera

out = Path(sys.argv[1] if len(sys.argv) > 1 else "example_out")
out.mkdir(parents=True, exist_ok=True)
rng = np.random.default_rng(7)

# the sample: a camera image with exact ray distance and a LiDAR scan of the same street
scene = generate_street_scene(3)
k = default_intrinsics(512, 256)
cam = render_camera(scene, k, width=512, height=256)
points, _ = synthetic_scan(scene)

# one draw, one medium, both sensors
fog = UniformMOR(40.0, 200.0).sample_fog(rng)
image = fog_image(cam.rgb_srgb, ImageGeometry.from_distance(cam.distance_m, k), fog, PHYSICAL)
scan = fog_points(points, fog, "hdl64", LIDAR_PHYSICAL, intensity_scale="unit", rng=rng)
write_image(out / "camera_foggy.png", image.foggy)

# the same ground-level fog, thinning with height: the sky shows through above the layer
ground = fogsim.ExponentialHeightFog(fog, scale_height_m=4.0, top_m=25.0)
pose = scene.camera  # where the camera sits in the world: the medium's frame (z up, ground at 0)
geo = ImageGeometry.from_distance(cam.distance_m, k, camera_height_m=float(pose.position_m[2]),
                                  camera_pitch_rad=float(pose.pitch_rad))
layered = fog_image(cam.rgb_srgb, geo, ground, PHYSICAL)
write_image(out / "camera_ground_fog.png", layered.foggy)

record = {"medium": fog.stated(), "camera": image.parameters()["config"],
          "lidar": scan.info["config"], "lidar_counts": scan.counts(),
          "ground_fog": ground.stated()}
(out / "one_fog.json").write_text(json.dumps(record, indent=1, default=float))
print(f"one fog, MOR {fog.mor_m:.1f} m: camera {image.foggy.shape}, LiDAR {len(scan.points)} of "
      f"{len(points)} points ({scan.counts()}); ground fog up to {ground.top_m:g} m -> {out}")
