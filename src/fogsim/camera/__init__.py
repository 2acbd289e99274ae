"""Camera models: intrinsics, z-depth <-> ray distance, disparity <-> depth, stereo matching."""

from fogsim.camera.geometry import (
    cityscapes_disparity_to_depth,
    disparity_to_depth,
    distance_factor,
    distance_to_z_depth,
    middlebury_disparity_to_depth,
    ray_directions,
    up_component,
    z_depth_to_distance,
)
from fogsim.camera.intrinsics import Intrinsics
from fogsim.camera.stereo import disparity_sgbm

__all__ = [
    "Intrinsics", "cityscapes_disparity_to_depth", "disparity_sgbm", "disparity_to_depth",
    "distance_factor", "distance_to_z_depth", "middlebury_disparity_to_depth", "ray_directions", "up_component",
    "z_depth_to_distance",
]
