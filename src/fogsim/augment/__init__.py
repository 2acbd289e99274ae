"""Training-time augmentation helpers shared by the torch, albumentations and LiDAR integrations.

Torch-free: fog-density samplers (:mod:`fogsim.augment.samplers`) and curriculum schedules
(:mod:`fogsim.augment.curriculum`).
"""

import lazy_loader as _lazy

# Lazy (SPEC 1): submodules and names are imported on first attribute access, so importing the
# package stays cheap (no numba kernels, SciPy, OpenCV or optional extras until needed).
__getattr__, __dir__, _ = _lazy.attach(
    __name__,
    submodules=["curriculum", "samplers"],
    submod_attrs={
        "curriculum": [
            "Curriculum", "cmada_curriculum",
        ],
        "samplers": [
            "DiscreteBeta", "DiscreteMOR", "FixedBeta", "FixedMOR", "FogDensitySampler",
            "FogFieldSampler", "LogUniformBeta", "UniformBeta", "UniformMOR", "as_density_sampler", "foggy_cityscapes",
            "density_sampler", "sampler_from_dict",
        ],
    },
)

__all__ = [
    "Curriculum", "DiscreteBeta", "DiscreteMOR", "FixedBeta", "FixedMOR", "FogDensitySampler",
    "FogFieldSampler", "LogUniformBeta", "UniformBeta", "UniformMOR", "as_density_sampler", "cmada_curriculum",
    "density_sampler", "foggy_cityscapes", "sampler_from_dict",
]
