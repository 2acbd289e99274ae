"""Fog a real image from its depth with the Python API (data shipped with scikit-image).

The Middlebury motorcycle stereo pair: ground-truth disparity -> metric depth -> fog at several
MOR in the physical (linear-light) mode and once in the Foggy Cityscapes reference mode, plus an
inhomogeneous ground fog. Writes PNGs into ./example_out/ (or the folder given as argument).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from skimage import data

from fogsim import Fog
from fogsim.camera import Intrinsics, middlebury_disparity_to_depth
from fogsim.image import fill_invalid_nearest, fog_image
from fogsim.io.images import write_image
from fogsim.physics import ExponentialHeightFog

out = Path(sys.argv[1] if len(sys.argv) > 1 else "example_out")
left, _right, disparity = data.stereo_motorcycle()
# calibration of the 4x down-sampled pair (scikit-image docstring): f, baseline, doffs
depth_m = fill_invalid_nearest(middlebury_disparity_to_depth(disparity, 0.193001, 994.978, 31.086))
cam = Intrinsics(fx=994.978, fy=994.978, cx=311.193, cy=254.877)
print(f"depth {depth_m.min():.2f}-{depth_m.max():.2f} m")

for mor in (40.0, 15.0, 6.0):
    res = fog_image(left, depth_m, fog=Fog.from_mor(mor), intrinsics=cam)  # linear light
    write_image(out / f"motorcycle_mor{mor:g}.png", res.foggy)
    print(f"MOR {mor:g} m: beta {res.fog.beta_per_m:.4f}/m, mean t {res.transmittance.mean():.3f}, "
          f"airlight {np.round(res.airlight.value, 3).tolist()}")

ref = fog_image(left, depth_m, beta=0.2, intrinsics=cam, mode="reference")  # Foggy Cityscapes rules
write_image(out / "motorcycle_reference_beta0.2.png", ref.foggy)
write_image(out / "motorcycle_reference_beta0.2_t.png", ref.transmittance_uint8())
ground = fog_image(left, depth_m, height_fog=ExponentialHeightFog.from_mor(8.0, 0.5), intrinsics=cam,
                   camera_height_m=1.0)
write_image(out / "motorcycle_ground_fog.png", ground.foggy)
print(f"reference mode: MOR {ref.fog.mor_m:.1f} m, refine {ref.refine}; wrote {out}/")
