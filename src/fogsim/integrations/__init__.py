"""Integrations with training libraries (optional extras); the fogsim core never imports these.

* :mod:`fogsim.integrations.albumentations` -- ``PhysicalFog``, an albumentations transform that
  takes depth as an additional target (extra ``albumentations``).
* :mod:`fogsim.integrations.depth_source` -- ``DepthSource``: metric depth for images without
  it, from a callable or a local monocular depth checkpoint (extra ``depth``; never downloads).
* :mod:`fogsim.integrations.kornia` -- ``PhysicalFog``, a kornia ``AugmentationBase2D`` (extra
  ``kornia``); :mod:`fogsim.integrations.torchvision` -- a ``transforms.v2.Transform``.
* :mod:`fogsim.integrations.lidar_augmentor` -- ``LidarFogAugmentor`` for OpenPCDet /
  mmdetection3d style dict pipelines (numpy only); :mod:`fogsim.integrations.openpcdet` (a
  ``DataAugmentor`` method) and :mod:`fogsim.integrations.mmdet3d` (an mmengine transform).
"""

import lazy_loader as _lazy

# Lazy (SPEC 1): ``fogsim.integrations.lidar_augmentor`` works after ``import fogsim.integrations``
# and imports its optional extra only then. Nothing is exported with ``import *`` (as before).
__getattr__, __dir__, _ = _lazy.attach(__name__, submodules=["albumentations", "depth_source", "kornia",
                                                          "lidar_augmentor", "mmdet3d", "openpcdet",
                                                          "torchvision"])

__all__: list[str] = []
