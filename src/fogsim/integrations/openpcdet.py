r"""OpenPCDet: physical LiDAR fog as a ``DataAugmentor`` entry (numpy only; OpenPCDet optional).

OpenPCDet builds its augmentors from the dataset YAML by *method name*
(``getattr(DataAugmentor, cfg.NAME)(config=cfg)``) and calls each with ``data_dict=``. Register
fogsim's method once, before the datasets are built (e.g. at the top of ``tools/train.py``)::

    from pcdet.datasets.augmentor.data_augmentor import DataAugmentor
    from fogsim.integrations.openpcdet import register
    register(DataAugmentor)            # adds DataAugmentor.fogsim_fog

and add an entry to ``DATA_AUGMENTOR.AUG_CONFIG_LIST`` right after ``gt_sampling`` (so pasted
objects are fogged too) and before the world flip / rotation / scaling (the fog needs ranges from
the sensor)::

    - NAME: fogsim_fog
      MOR_RANGE: [30, 300]          # or BETA: {type: LogUniformBeta, low_per_m: 0.01, high_per_m: 0.1}
      SENSOR: hdl64                 # KITTI; vlp32c, os1-64, pandar64, ...
      INTENSITY_SCALE: unit         # KITTI [0, 1]; uint8 for nuScenes; waymo_tanh for Waymo
      P: 0.5
      # SENSOR_ORIGIN_M: [1.43, 0.0, 2.184]   # Waymo (vehicle frame): the TOP lidar's position

``SENSOR_ORIGIN_M`` is the lidar's position in the frame of the points (metres). KITTI and
nuScenes clouds are in the sensor frame: leave it out. Waymo clouds are in the vehicle frame: give
the TOP lidar's extrinsic translation (about ``[1.43, 0.0, 2.184]``), or every fog return lands
around the vehicle origin at z = 0.

Collate-safe by default: no keys are added to the sample (``collate_batch`` stacks every unknown
key with ``np.stack`` and ``load_data_to_gpu`` turns it into a float tensor, which fails on
per-point arrays of different lengths and on dicts). ``LOG: true`` adds two per-sample scalars,
``fog_beta_per_m`` and ``fog_mor_m`` (float32; they collate to ``(B,)``), both finite: a sample
left clear (``P`` < 1) logs 0 for both (0 means "no fog", never a MOR of 0 m), so an epoch mean of
``fog_beta_per_m`` is the mean extinction over all samples, and a mean MOR is taken over the
samples with ``fog_beta_per_m > 0``. ``LABEL_COLUMN: true``
appends the per-point fog label (0 unchanged, 1 attenuated, 2 fog return, 3 lost) as a last
point column: add ``fog_label`` to ``POINT_FEATURE_ENCODING.src_feature_list`` (and to
``used_feature_list`` if the network should see it); it must come after ``gt_sampling``, whose
database points have no such column.

Seeding: each DataLoader worker draws its own fog, re-derived from the worker seed torch draws for
it in each epoch from the main process's generator (``get_worker_info().seed``, which OpenPCDet's
``worker_init_fn`` does not change), so with ``--fix_random_seed`` runs are reproducible, workers
differ, every epoch draws new fog and every GPU rank (main process seeded ``666 + rank``) draws
its own; ``SEED: 7`` (an int >= 0) mixes a seed of your own in. Every option is checked when the
augmentor is built, not at the first sample inside a worker.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from fogsim.augment.samplers import density_sampler
from fogsim.errors import FogsimInputError
from fogsim.integrations.lidar_augmentor import LidarFogAugmentor

__all__ = ["OpenPCDetFog", "fogsim_fog", "register"]

#: YAML key (upper case, as OpenPCDet writes them) -> OpenPCDetFog argument
_CONFIG_KEYS = {"BETA": "beta", "MOR_RANGE": "mor_range", "BETA_RANGE": "beta_range",
                "SENSOR": "sensor", "INTENSITY_SCALE": "intensity_scale", "P": "p",
                "SEED": "seed", "LABEL_COLUMN": "label_column", "RANGE_NOISE": "range_noise",
                "LOG": "log", "POINTS_KEY": "points_key", "RETURN_MODE": "return_mode",
                "LOST": "lost", "SOFT_GAIN": "soft_gain", "WORKER_SEEDING": "worker_seeding",
                "SENSOR_ORIGIN_M": "sensor_origin_m"}


class OpenPCDetFog(LidarFogAugmentor):
    """:class:`LidarFogAugmentor` with OpenPCDet's defaults: called as ``aug(data_dict=...)``,
    adds no keys unless ``log=True`` (two finite float32 scalars, 0 for a clear sample), labels
    only as a point column; ``sensor_origin_m`` for vehicle-frame (Waymo) clouds."""

    def __init__(self, beta: Any = None, *, log: bool = False, **kwargs: Any) -> None:
        for bad in ("label_key", "params_key", "fog_key"):
            if bad in kwargs:
                raise FogsimInputError(f"{bad}: OpenPCDet's collate_batch cannot batch it; use "
                                       "log=True for per-sample scalars or label_column=True")
        super().__init__(beta, label_key=None, params_key=None, fog_key=None, **kwargs)
        self.log = bool(log)

    @classmethod
    def from_config(cls, config: Mapping | None) -> OpenPCDetFog:
        """From an OpenPCDet ``AUG_CONFIG_LIST`` entry (an EasyDict; ``NAME`` is ignored, keys
        in upper or lower case)."""
        kwargs: dict[str, Any] = {}
        for key, val in dict(config or {}).items():
            k = str(key).upper()
            if k in ("NAME",):
                continue
            if k not in _CONFIG_KEYS:
                raise FogsimInputError(f"{key}: not a fogsim_fog option (expected one of "
                                       f"{', '.join(_CONFIG_KEYS)})")
            if isinstance(val, Mapping):
                val = dict(val)
            kwargs[_CONFIG_KEYS[k]] = val
        # the density keys first, one at a time: their samplers' messages name the sampler's
        # own fields (high_m=30: ...), not the YAML key
        for key in ("BETA", "MOR_RANGE", "BETA_RANGE"):
            arg = _CONFIG_KEYS[key]
            if arg in kwargs:
                try:
                    density_sampler(**{arg: kwargs[arg]})
                except FogsimInputError as exc:
                    raise FogsimInputError(f"fogsim_fog {key}: {exc}") from None
        try:
            return cls(**kwargs)
        except FogsimInputError as exc:  # name the YAML key the message is about
            msg = str(exc)
            for key, arg in _CONFIG_KEYS.items():
                if arg in kwargs and msg.startswith((f"{arg}=", f"{arg}:", f"{arg} ")):
                    raise FogsimInputError(f"fogsim_fog {key}: {msg}") from None
            raise FogsimInputError(f"fogsim_fog: {msg}") from None

    def __call__(self, data: dict | None = None, *, data_dict: dict | None = None) -> dict:
        out = super().__call__(data, data_dict=data_dict)
        if self.log:
            prm = self._last
            applied = bool(prm["applied"])  # a clear sample: 0 for both (finite, "no fog")
            out["fog_beta_per_m"] = np.float32(prm["beta_per_m"] if applied else 0.0)
            out["fog_mor_m"] = np.float32(prm["mor_m"] if applied else 0.0)
        return out

    def apply(self, data: dict, points: np.ndarray, params: dict[str, Any], wrapper: Any = None) -> dict:
        self._last = params
        return super().apply(data, points, params, wrapper)


def fogsim_fog(self: Any = None, data_dict: dict | None = None, config: Any = None) -> Any:
    """The ``DataAugmentor`` method (OpenPCDet's convention): with ``data_dict=None`` it returns
    the augmentor built from ``config`` (a picklable :class:`OpenPCDetFog`), otherwise applies it."""
    aug = OpenPCDetFog.from_config(config)
    return aug if data_dict is None else aug(data_dict=data_dict)


def register(data_augmentor_cls: Any = None, name: str = "fogsim_fog") -> Any:
    """Add :func:`fogsim_fog` to OpenPCDet's ``DataAugmentor`` (imported when not given) under
    ``name``, so that ``- NAME: fogsim_fog`` in ``AUG_CONFIG_LIST`` reaches it. Returns the class."""
    if data_augmentor_cls is None:
        from pcdet.datasets.augmentor.data_augmentor import DataAugmentor as data_augmentor_cls
    setattr(data_augmentor_cls, name, fogsim_fog)
    return data_augmentor_cls
