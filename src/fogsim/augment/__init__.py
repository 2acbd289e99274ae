"""Training-time augmentation helpers shared by the torch, albumentations and LiDAR integrations.

Torch-free: fog-density samplers (:mod:`fogsim.augment.samplers`) and curriculum schedules
(:mod:`fogsim.augment.curriculum`).
"""

from fogsim.augment.curriculum import Curriculum, cmada_curriculum
from fogsim.augment.samplers import (
    DiscreteBeta,
    DiscreteMOR,
    FixedBeta,
    FixedMOR,
    FogDensitySampler,
    LogUniformBeta,
    UniformBeta,
    UniformMOR,
    as_density_sampler,
    foggy_cityscapes,
)

__all__ = [
    "Curriculum", "DiscreteBeta", "DiscreteMOR", "FixedBeta", "FixedMOR", "FogDensitySampler",
    "LogUniformBeta", "UniformBeta", "UniformMOR", "as_density_sampler", "cmada_curriculum",
    "foggy_cityscapes",
]
