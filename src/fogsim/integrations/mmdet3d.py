r"""mmdetection3d: physical LiDAR fog as a registered pipeline transform (numpy only).

Importing this module registers :class:`FogsimLidarFog` in mmengine's root ``TRANSFORMS``
registry (when mmengine is installed), which mmdet3d's own registry falls back to, so a config
reaches it by name::

    custom_imports = dict(imports=["fogsim.integrations.mmdet3d"], allow_failed_imports=False)
    train_pipeline = [
        dict(type="LoadPointsFromFile", coord_type="LIDAR", load_dim=4, use_dim=4),
        dict(type="LoadAnnotations3D", with_bbox_3d=True, with_label_3d=True),
        dict(type="FogsimLidarFog", mor_range=(30, 300), sensor="hdl64",
             intensity_scale="unit", p=0.5),
        ...  # then the global rotation / scaling / flips, PointsRangeFilter, Pack3DDetInputs
    ]

Put it right after the loading steps (the fog needs ranges from the sensor). KITTI and nuScenes
points are in the sensor frame; Waymo points (mmdetection3d keeps the vehicle frame) need the
lidar's position, ``sensor_origin_m=[1.43, 0.0, 2.184]`` for the TOP lidar (its extrinsic
translation), or every fog return lands around the vehicle origin. The points stay a
``BasePoints`` of the same class with the same ``attribute_dims`` (``shift_height=True`` data:
the intensity is read from column 4 and the height moves with a fog return's z);
``pts_semantic_mask`` and ``pts_instance_mask`` are filtered with the points that are lost, and
``fog_return_mask_values={"pts_semantic_mask": ignore_index}`` relabels fog returns. The fog
parameters go under ``fog_params`` (add it to ``Pack3DDetInputs(meta_keys=...)`` to log it);
per-point fog labels are off by default (later transforms would not filter them) -- use
``label_column=True`` for a point column instead. Seeding is per DataLoader worker (see
:mod:`fogsim.integrations.lidar_augmentor`).
"""

from __future__ import annotations

from typing import Any

from fogsim.integrations.lidar_augmentor import LidarFogAugmentor

__all__ = ["FogsimLidarFog", "register"]


class FogsimLidarFog(LidarFogAugmentor):
    """:class:`LidarFogAugmentor` with mmdetection3d's defaults (no per-point label key;
    ``transform(results)`` as mmcv's ``BaseTransform``); a plain dict ``beta=dict(type=...)``
    from a config is accepted."""

    def __init__(self, beta: Any = None, *, label_key: str | None = None, **kwargs: Any) -> None:
        super().__init__(beta, label_key=label_key, **kwargs)

    def __repr__(self) -> str:
        return "FogsimLidarFog" + super().__repr__()[len("LidarFogAugmentor"):]


def register(registry: Any = None, name: str = "FogsimLidarFog") -> Any:
    """Register :class:`FogsimLidarFog` in ``registry`` (default: mmengine's root ``TRANSFORMS``,
    which mmdet3d's registry searches too). Returns the registry."""
    if registry is None:
        from mmengine.registry import TRANSFORMS as registry
    if registry.get(name) is not FogsimLidarFog:
        registry.register_module(name=name, module=FogsimLidarFog, force=True)
    return registry


try:  # registration on import, as mmdet3d's ``custom_imports`` expects
    import mmengine.registry  # noqa: F401
except ImportError:  # pragma: no cover - depends on the environment
    pass
else:
    register()
