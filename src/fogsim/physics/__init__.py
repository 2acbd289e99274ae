"""Physics of fog: visibility conventions, the Fog description, transmittance, colour encodings,
and the media every sensor shares (homogeneous :class:`Fog`, :class:`ExponentialHeightFog`, the
voxel :class:`FogField` and its generators).

Pure functions on arrays; randomness only from an explicit ``numpy.random.Generator``. Imports
nothing else of fogsim but errors (and :mod:`fogsim.io.atomic` when a field is saved). Importing
it loads numpy only: :mod:`fogsim.physics.field` compiles its numba kernels on first use.
"""

from fogsim.physics.color import (
    MATLAB_RGB2GRAY_WEIGHTS,
    REC709_LUMINANCE_WEIGHTS,
    linear_to_srgb,
    luminance,
    rgb_to_gray_matlab,
    srgb_to_linear,
)
from fogsim.physics.field import (
    FieldSequence,
    FogField,
    advect,
    fbm_banks,
    ground_fog,
    valley_fog,
    valley_terrain,
    visibility_gradient,
    worley_patches,
)
from fogsim.physics.fog import (
    BACKSCATTER_K_ADVECTION,
    RGB_WAVELENGTHS_NM,
    Fog,
    lidar_backscatter_per_m_sr,
)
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
    "BACKSCATTER_K_ADVECTION",
    "CONTRAST_MOR",
    "CONTRAST_VISUAL_RANGE",
    "FOGGY_CITYSCAPES_BETAS_PER_M",
    "MATLAB_RGB2GRAY_WEIGHTS",
    "REC709_LUMINANCE_WEIGHTS",
    "RGB_WAVELENGTHS_NM",
    "ExponentialHeightFog",
    "FieldSequence",
    "Fog",
    "FogField",
    "FogMedium",
    "advect",
    "extinction_to_mor",
    "fbm_banks",
    "foggy_cityscapes_beta",
    "ground_fog",
    "lidar_backscatter_per_m_sr",
    "linear_to_srgb",
    "luminance",
    "medium_from_dict",
    "medium_label",
    "mor_to_extinction",
    "optical_depth",
    "rgb_to_gray_matlab",
    "srgb_to_linear",
    "transmittance",
    "valley_fog",
    "valley_terrain",
    "visibility_gradient",
    "worley_patches",
]
