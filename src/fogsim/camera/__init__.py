"""Camera models: geometry (intrinsics, z-depth <-> ray distance, disparity, stereo) and the
capture pipeline (optics -> exposure -> sensor -> ISP, and its inverse, unprocessing;
docs/camera.md).

>>> from fogsim.camera import capture, camera_preset           # doctest: +SKIP
>>> res = capture(radiance_cd_m2, camera_preset("automotive"), rng=0)   # doctest: +SKIP
"""

import lazy_loader as _lazy

# Lazy (SPEC 1): submodules and names are imported on first attribute access, so importing the
# package stays cheap (no numba kernels, SciPy, OpenCV or optional extras until needed).
__getattr__, __dir__, _ = _lazy.attach(
    __name__,
    submodules=["camera_model", "geometry", "intrinsics", "isp", "optics", "sensor", "stereo",
                "unprocess"],
    submod_attrs={
        "camera_model": ["CAMERA_PRESETS", "CameraModel", "CaptureResult", "camera_preset", "capture",
                    "sample_camera"],
        "geometry": [
            "cityscapes_disparity_to_depth", "disparity_to_depth", "distance_factor",
            "distance_to_z_depth", "middlebury_disparity_to_depth", "ray_directions",
            "up_component", "z_depth_to_distance",
        ],
        "intrinsics": [
            "Intrinsics",
        ],
        "isp": ["ISPParams", "process"],
        "optics": ["OpticsParams", "apply_optics", "sample_optics_params"],
        "sensor": ["SENSOR_PRESETS", "SensorParams", "capture_raw", "photon_transfer",
                   "sample_sensor_params", "sensor_exposure_lux_s", "sensor_preset"],
        "stereo": [
            "disparity_sgbm",
        ],
        # not the function unprocess: fogsim.camera.unprocess is the submodule (a name cannot be
        # both; importing the submodule would rebind it), its function fogsim.camera.unprocess.unprocess
        "unprocess": ["linear_to_raw", "sample_isp_params", "unprocess_to_linear"],
    },
)

__all__ = [
    "CAMERA_PRESETS", "CameraModel", "CaptureResult", "ISPParams", "Intrinsics", "OpticsParams",
    "SENSOR_PRESETS", "SensorParams", "apply_optics", "camera_preset", "capture", "capture_raw",
    "cityscapes_disparity_to_depth", "disparity_sgbm", "disparity_to_depth", "distance_factor",
    "distance_to_z_depth", "linear_to_raw", "middlebury_disparity_to_depth", "photon_transfer",
    "process", "ray_directions", "sample_camera", "sample_isp_params", "sample_optics_params",
    "sample_sensor_params", "sensor_exposure_lux_s", "sensor_preset", "unprocess",
    "unprocess_to_linear", "up_component", "z_depth_to_distance",
]
