"""Camera models: intrinsics, z-depth <-> ray distance, disparity <-> depth, stereo matching."""

import lazy_loader as _lazy

# Lazy (SPEC 1): submodules and names are imported on first attribute access, so importing the
# package stays cheap (no numba kernels, SciPy, OpenCV or optional extras until needed).
__getattr__, __dir__, _ = _lazy.attach(
    __name__,
    submodules=["geometry", "intrinsics", "stereo"],
    submod_attrs={
        "geometry": [
            "cityscapes_disparity_to_depth", "disparity_to_depth", "distance_factor",
            "distance_to_z_depth", "middlebury_disparity_to_depth", "ray_directions",
            "up_component", "z_depth_to_distance",
        ],
        "intrinsics": [
            "Intrinsics",
        ],
        "stereo": [
            "disparity_sgbm",
        ],
    },
)

__all__ = [
    "Intrinsics", "cityscapes_disparity_to_depth", "disparity_sgbm", "disparity_to_depth",
    "distance_factor", "distance_to_z_depth", "middlebury_disparity_to_depth", "ray_directions",
    "up_component", "z_depth_to_distance",
]
