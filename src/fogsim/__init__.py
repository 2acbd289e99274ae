"""fogsim: physically based synthetic fog for camera images and LiDAR point clouds.

Top-level API (the building blocks live in the domain subpackages):

>>> import fogsim
>>> fog = fogsim.Fog.from_mor(150.0)
>>> isinstance(fog, fogsim.FogMedium)
True
"""

from __future__ import annotations

__version__ = "0.1.0"

from fogsim.errors import FogsimDependencyError, FogsimError, FogsimInputError
from fogsim.physics import (ExponentialHeightFog, Fog, FogMedium, extinction_to_mor, medium_from_dict,
                            mor_to_extinction)

_IMAGE_API = ("fog_image", "compose", "FogImageResult", "FogConfig", "ImageGeometry", "PHYSICAL",
              "FOGGY_CITYSCAPES", "FOGGY_CITYSCAPES_DBF", "FOGGY_SYNSCAPES")

__all__ = [
    "ExponentialHeightFog", "Fog", "FogMedium", "FogsimDependencyError", "FogsimError",
    "FogsimInputError", "__version__", "extinction_to_mor", "medium_from_dict", "mor_to_extinction",
    *_IMAGE_API, "fog_points",
]


def __getattr__(name: str):  # lazy access to the sensor APIs, keeps `import fogsim` light
    if name in _IMAGE_API:
        from fogsim.image import pipeline

        return getattr(pipeline, name)
    if name == "fog_points":
        from fogsim.lidar.simulate import fog_points

        return fog_points
    raise AttributeError(f"module 'fogsim' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
