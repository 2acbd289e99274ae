"""Integrations with training libraries (optional extras); the fogsim core never imports these.

* :mod:`fogsim.integrations.albumentations` -- ``PhysicalFog``, an albumentations transform that
  takes depth as an additional target (extra ``albumentations``).
* :mod:`fogsim.integrations.lidar_augmentor` -- ``LidarFogAugmentor`` for OpenPCDet /
  mmdetection3d style dict pipelines (numpy only).
"""
