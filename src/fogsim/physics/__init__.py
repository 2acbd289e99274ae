"""Physics of fog: visibility conventions, the Fog description, transmittance, colour encodings.

Pure functions on arrays; no I/O and no randomness. Imports nothing else of fogsim but errors.
"""

from fogsim.physics.color import (
    MATLAB_RGB2GRAY_WEIGHTS,
    REC709_LUMINANCE_WEIGHTS,
    linear_to_srgb,
    luminance,
    rgb_to_gray_matlab,
    srgb_to_linear,
)
from fogsim.physics.fog import BACKSCATTER_K_ADVECTION, RGB_WAVELENGTHS_NM, Fog, lidar_backscatter_per_m_sr
from fogsim.physics.heterogeneous import ExponentialHeightFog
from fogsim.physics.medium import FogMedium, medium_from_dict, medium_label
from fogsim.physics.transmittance import optical_depth, transmittance
from fogsim.physics.visibility import (
    CONTRAST_MOR,
    CONTRAST_VISUAL_RANGE,
    FOGGY_CITYSCAPES_BETAS_PER_M,
    extinction_to_mor,
    foggy_cityscapes_beta,
    mor_to_extinction,
)

__all__ = [
    "BACKSCATTER_K_ADVECTION", "CONTRAST_MOR", "CONTRAST_VISUAL_RANGE",
    "ExponentialHeightFog", "FOGGY_CITYSCAPES_BETAS_PER_M", "Fog", "FogMedium", "medium_from_dict",
    "medium_label", "MATLAB_RGB2GRAY_WEIGHTS", "REC709_LUMINANCE_WEIGHTS",
    "RGB_WAVELENGTHS_NM", "extinction_to_mor", "foggy_cityscapes_beta", "linear_to_srgb",
    "lidar_backscatter_per_m_sr", "luminance", "mor_to_extinction", "optical_depth", "rgb_to_gray_matlab", "srgb_to_linear",
    "transmittance",
]
