"""Integrations with training libraries (optional extras); the fogsim core never imports these.

* :mod:`fogsim.integrations.albumentations` -- ``PhysicalFog``, an albumentations transform that
  takes depth as an additional target (extra ``albumentations``).
* :mod:`fogsim.integrations.lidar_augmentor` -- ``LidarFogAugmentor`` for OpenPCDet /
  mmdetection3d style dict pipelines (numpy only).
"""

import lazy_loader as _lazy

# Lazy (SPEC 1): ``fogsim.integrations.lidar_augmentor`` works after ``import fogsim.integrations``
# and imports its optional extra only then. Nothing is exported with ``import *`` (as before).
__getattr__, __dir__, _ = _lazy.attach(__name__, submodules=["albumentations", "lidar_augmentor"])

__all__: list[str] = []
