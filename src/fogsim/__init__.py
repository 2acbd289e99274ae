"""fogsim: physically based synthetic fog for camera images and LiDAR point clouds.

Top-level API (the building blocks live in the domain subpackages):

>>> import fogsim
>>> fog = fogsim.Fog.from_mor(150.0)
"""

from __future__ import annotations

__version__ = "0.1.0"

from fogsim.errors import FogsimDependencyError, FogsimError, FogsimInputError
from fogsim.physics import Fog, extinction_to_mor, mor_to_extinction

__all__ = [
    "Fog", "FogsimDependencyError", "FogsimError", "FogsimInputError", "__version__",
    "extinction_to_mor", "mor_to_extinction",
]


def __getattr__(name: str):  # lazy access to the image API, keeps `import fogsim` light
    if name in ("fog_image", "compose", "FogImageResult"):
        from fogsim.image import pipeline

        return getattr(pipeline, name)
    raise AttributeError(f"module 'fogsim' has no attribute {name!r}")
