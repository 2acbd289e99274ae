"""fogsim_fog inside OpenPCDet's data path: ``DataAugmentor`` (names looked up as methods, called
with ``data_dict=``), ``collate_batch``, ``load_data_to_gpu``, the point feature encoder, and
DataLoader workers seeded by OpenPCDet's ``worker_init_fn``.

OpenPCDet itself does not install here (CUDA extensions). The functions below are copied from
OpenPCDet (https://github.com/open-mmlab/OpenPCDet, commit
8cacccec11db6f59bf6934600c9a175dae254806; Copyright OpenPCDet authors, Apache License 2.0, the
licence of fogsim too), trimmed to the lines that touch the sample dict:
``pcdet/datasets/augmentor/data_augmentor.py`` (``DataAugmentor.__init__`` / ``forward``),
``pcdet/datasets/dataset.py`` (``DatasetTemplate.collate_batch``), ``pcdet/models/__init__.py``
(``load_data_to_gpu``, without ``.cuda()``), ``pcdet/utils/common_utils.py``
(``worker_init_fn``) and ``pcdet/datasets/processor/point_feature_encoder.py``.
With ``OPENPCDET_ROOT`` set to a checkout, the same tests also run on the real
``DataAugmentor`` and ``collate_batch`` loaded from it (their CUDA-dependent imports stubbed).
"""

from __future__ import annotations

import importlib.util
import os
import pickle
import random
import sys
import types
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.integrations.lidar_augmentor import LidarFogAugmentor
from fogsim.integrations.openpcdet import OpenPCDetFog, fogsim_fog, register


class EasyDict(dict):
    """The part of easydict.EasyDict that OpenPCDet's configs use (attribute access)."""

    def __getattr__(self, k):
        try:
            return self[k]
        except KeyError:
            raise AttributeError(k) from None


# ---- copied from OpenPCDet (Apache-2.0, see the module docstring) -------------------------------
def limit_period(val, offset=0.5, period=np.pi):
    return val - np.floor(val / period + offset) * period


class DataAugmentor:  # pcdet/datasets/augmentor/data_augmentor.py
    def __init__(self, root_path, augmentor_configs, class_names, logger=None):
        self.root_path = root_path
        self.class_names = class_names
        self.logger = logger

        self.data_augmentor_queue = []
        aug_config_list = augmentor_configs if isinstance(augmentor_configs, list) \
            else augmentor_configs.AUG_CONFIG_LIST

        for cur_cfg in aug_config_list:
            if not isinstance(augmentor_configs, list):
                if cur_cfg.NAME in augmentor_configs.DISABLE_AUG_LIST:
                    continue
            cur_augmentor = getattr(self, cur_cfg.NAME)(config=cur_cfg)
            self.data_augmentor_queue.append(cur_augmentor)

    def __getstate__(self):
        d = dict(self.__dict__)
        del d['logger']
        return d

    def __setstate__(self, d):
        self.__dict__.update(d)

    def forward(self, data_dict):
        for cur_augmentor in self.data_augmentor_queue:
            data_dict = cur_augmentor(data_dict=data_dict)

        data_dict['gt_boxes'][:, 6] = limit_period(
            data_dict['gt_boxes'][:, 6], offset=0.5, period=2 * np.pi
        )
        if 'road_plane' in data_dict:
            data_dict.pop('road_plane')
        if 'gt_boxes_mask' in data_dict:
            gt_boxes_mask = data_dict['gt_boxes_mask']
            data_dict['gt_boxes'] = data_dict['gt_boxes'][gt_boxes_mask]
            data_dict['gt_names'] = data_dict['gt_names'][gt_boxes_mask]
            data_dict.pop('gt_boxes_mask')
        return data_dict


def collate_batch(batch_list, _unused=False):  # pcdet/datasets/dataset.py (image keys left out)
    data_dict = defaultdict(list)
    for cur_sample in batch_list:
        for key, val in cur_sample.items():
            data_dict[key].append(val)
    batch_size = len(batch_list)
    ret = {}
    batch_size_ratio = 1

    for key, val in data_dict.items():
        try:
            if key in ['voxels', 'voxel_num_points']:
                if isinstance(val[0], list):
                    batch_size_ratio = len(val[0])
                    val = [i for item in val for i in item]
                ret[key] = np.concatenate(val, axis=0)
            elif key in ['points', 'voxel_coords']:
                coors = []
                if isinstance(val[0], list):
                    val = [i for item in val for i in item]
                for i, coor in enumerate(val):
                    coor_pad = np.pad(coor, ((0, 0), (1, 0)), mode='constant', constant_values=i)
                    coors.append(coor_pad)
                ret[key] = np.concatenate(coors, axis=0)
            elif key in ['gt_boxes']:
                max_gt = max([len(x) for x in val])
                batch_gt_boxes3d = np.zeros((batch_size, max_gt, val[0].shape[-1]), dtype=np.float32)
                for k in range(batch_size):
                    batch_gt_boxes3d[k, :val[k].__len__(), :] = val[k]
                ret[key] = batch_gt_boxes3d
            elif key in ['calib']:
                ret[key] = val
            else:
                ret[key] = np.stack(val, axis=0)
        except:  # noqa: E722 (as in OpenPCDet)
            print('Error in collate_batch: key=%s' % key)
            raise TypeError

    ret['batch_size'] = batch_size * batch_size_ratio
    return ret


def load_data_to_gpu(batch_dict):  # pcdet/models/__init__.py, on the CPU
    import torch

    for key, val in batch_dict.items():
        if not isinstance(val, np.ndarray):
            continue
        elif key in ['frame_id', 'metadata', 'calib', 'image_paths', 'ori_shape', 'img_process_infos']:
            continue
        elif key in ['image_shape']:
            batch_dict[key] = torch.from_numpy(val).int()
        else:
            batch_dict[key] = torch.from_numpy(val).float()


def worker_init_fn(worker_id, seed=666):  # pcdet/utils/common_utils.py
    import torch

    if seed is not None:
        random.seed(seed + worker_id)
        np.random.seed(seed + worker_id)
        torch.manual_seed(seed + worker_id)


def absolute_coordinates_encoding(src_feature_list, used_feature_list, points):
    # pcdet/datasets/processor/point_feature_encoder.py
    assert points.shape[-1] == len(src_feature_list)
    point_feature_list = [points[:, 0:3]]
    for x in used_feature_list:
        if x in ['x', 'y', 'z']:
            continue
        idx = src_feature_list.index(x)
        point_feature_list.append(points[:, idx:idx + 1])
    return np.concatenate(point_feature_list, axis=1)
# ---- end of the copy -----------------------------------------------------------------------------


def _load_checkout(root: Path):
    """The real DataAugmentor and collate_batch of an OpenPCDet checkout, CUDA imports stubbed."""
    saved = {k: v for k, v in sys.modules.items() if k == "pcdet" or k.startswith("pcdet.")}
    for name in ("pcdet", "pcdet.utils", "pcdet.datasets", "pcdet.datasets.augmentor",
                 "pcdet.datasets.processor"):
        mod = types.ModuleType(name)
        mod.__path__ = [str(root / name.replace(".", "/"))]
        sys.modules[name] = mod
    cu = types.ModuleType("pcdet.utils.common_utils")
    cu.limit_period = limit_period
    cu.get_pad_params = lambda desired_size, cur_size: (0, desired_size - cur_size)
    sys.modules["pcdet.utils.common_utils"] = cu
    for stub in ("pcdet.datasets.augmentor.augmentor_utils", "pcdet.datasets.augmentor.database_sampler",
                 "pcdet.datasets.processor.data_processor"):
        m = types.ModuleType(stub)
        m.DataProcessor = object
        sys.modules[stub] = m
    try:
        out = {}
        for name in ("pcdet.datasets.processor.point_feature_encoder",
                     "pcdet.datasets.augmentor.data_augmentor", "pcdet.datasets.dataset"):
            spec = importlib.util.spec_from_file_location(name, root / (name.replace(".", "/") + ".py"))
            mod = importlib.util.module_from_spec(spec)
            sys.modules[name] = mod
            spec.loader.exec_module(mod)
            out[name] = mod
        return (out["pcdet.datasets.augmentor.data_augmentor"].DataAugmentor,
                out["pcdet.datasets.dataset"].DatasetTemplate.collate_batch)
    finally:
        for k in [k for k in sys.modules if k == "pcdet" or k.startswith("pcdet.")]:
            del sys.modules[k]
        sys.modules.update(saved)


IMPLS = ["copied"] + (["checkout"] if os.environ.get("OPENPCDET_ROOT") else [])


@pytest.fixture(params=IMPLS)
def pcdet(request):
    if request.param == "copied":
        cls = type("DataAugmentor", (DataAugmentor,), {})
        return cls, collate_batch
    root = Path(os.environ["OPENPCDET_ROOT"])
    if not (root / "pcdet/datasets/augmentor/data_augmentor.py").is_file():
        pytest.skip(f"OPENPCDET_ROOT={root}: not an OpenPCDet checkout")
    real, collate = _load_checkout(root)
    return type("DataAugmentor", (real,), {}), collate  # register on a subclass: no global patch


def _scan(n=3000, seed=0):
    rng = np.random.default_rng(seed)
    r, az, el = rng.uniform(2, 70, n), rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.4, 0.03, n)
    return np.stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el),
                     rng.uniform(0, 1, n)], 1).astype(np.float32)


def _sample(seed=0):
    return {"points": _scan(n=3000 + 10 * seed, seed=seed), "frame_id": f"{seed:06d}",
            "gt_boxes": np.array([[10, 0, -1, 4, 2, 1.5, 0.3]], np.float32),
            "gt_names": np.array(["Car"]), "gt_boxes_mask": np.array([True])}


def _cfg(**entry):
    return EasyDict(AUG_CONFIG_LIST=[EasyDict(NAME="fogsim_fog", **entry)], DISABLE_AUG_LIST=["placeholder"])


def test_yaml_entry_reaches_fogsim_and_collates(pcdet):
    cls, collate = pcdet
    register(cls)
    aug = cls(None, _cfg(MOR_RANGE=[30, 120], SENSOR="hdl64", INTENSITY_SCALE="unit", SEED=1), ["Car"])
    assert isinstance(aug.data_augmentor_queue[0], OpenPCDetFog)
    batch = []
    for i in range(2):
        sample = _sample(i)
        keys = set(sample)
        out = aug.forward(data_dict=sample)
        assert set(out) == keys - {"gt_boxes_mask"}  # no keys added
        out.pop("gt_names")  # as DatasetTemplate.prepare_data does before collating
        batch.append(out)
    assert not np.array_equal(batch[0]["points"], _sample(0)["points"])  # fogged
    ret = collate(batch)
    load_data_to_gpu(ret)
    assert ret["points"].shape[1] == 5 and ret["batch_size"] == 2
    # the fog equals LidarFogAugmentor's with the same draws
    ref = OpenPCDetFog(mor_range=(30, 120), seed=1)(data_dict=_sample(0))
    assert np.array_equal(batch[0]["points"], ref["points"])
    # the queue entry pickles by itself (spawned workers; no reference to the patched class)
    assert pickle.loads(pickle.dumps(aug.data_augmentor_queue))[0].beta.config() == aug.data_augmentor_queue[0].beta.config()


def test_log_scalars_and_label_column_collate(pcdet):
    cls, collate = pcdet
    register(cls)
    aug = cls(None, _cfg(BETA={"type": "UniformBeta", "low_per_m": 0.02, "high_per_m": 0.05},
                         LOG=True, LABEL_COLUMN=True, SEED=0), ["Car"])
    batch = [aug.forward(data_dict=_sample(i)) for i in range(3)]
    for b in batch:
        b.pop("gt_names")
    ret = collate(batch)
    load_data_to_gpu(ret)
    assert tuple(ret["fog_beta_per_m"].shape) == (3,) and ret["points"].shape[1] == 6
    assert ((ret["fog_beta_per_m"] >= 0.02) & (ret["fog_beta_per_m"] <= 0.05)).all()
    feats = absolute_coordinates_encoding(["x", "y", "z", "intensity", "fog_label"],
                                          ["x", "y", "z", "intensity", "fog_label"], batch[0]["points"])
    assert set(np.unique(feats[:, 4])) <= {0.0, 1.0, 2.0, 3.0}


def test_the_old_defaults_break_collate_and_the_openpcdet_ones_do_not():
    old = LidarFogAugmentor(0.03, seed=0)  # fog_labels (per point) and fog_params (a dict)
    samples = [old(data_dict=_sample(i)) for i in range(2)]
    with pytest.raises(TypeError):
        collate_batch(samples)  # fog_labels: one per point, of different lengths
    for s in samples:
        s.pop("fog_labels"), s.pop("gt_names")
    with pytest.raises(TypeError):
        load_data_to_gpu(collate_batch(samples))  # fog_params / fog: dicts, an object array
    new = [OpenPCDetFog(0.03, seed=0)(data_dict=_sample(i)) for i in range(2)]
    for s in new:
        s.pop("gt_names")
    load_data_to_gpu(collate_batch(new))


def test_config_errors():
    with pytest.raises(FogsimInputError, match="MOR_RANG"):
        fogsim_fog(None, config=EasyDict(NAME="fogsim_fog", MOR_RANG=[1, 2]))
    with pytest.raises(FogsimInputError, match="collate_batch"):
        OpenPCDetFog(0.02, label_key="fog_labels")
    with pytest.raises(FogsimInputError, match="once"):
        OpenPCDetFog(0.02)(_sample(), data_dict=_sample())


class _Frames:
    """A dataset whose samples go through a DataAugmentor (OpenPCDet's prepare_data order)."""

    def __init__(self, augmentor):
        self.augmentor = augmentor

    def __len__(self):
        return 4

    def __getitem__(self, i):
        out = self.augmentor.forward(data_dict=_sample(0))  # the same frame every time
        return {"n": np.int64(len(out["points"])), "i": np.int64(i), "beta": out["fog_beta_per_m"]}


def _betas(aug, seed, init):
    torch = pytest.importorskip("torch")
    from functools import partial

    torch.manual_seed(seed)
    loader = torch.utils.data.DataLoader(_Frames(aug), batch_size=1, num_workers=2,
                                         worker_init_fn=partial(worker_init_fn, seed=init) if init else None)
    return [float(b["beta"][0]) for b in loader]


def test_each_worker_draws_its_own_fog_and_runs_repeat():
    cls = type("DataAugmentor", (DataAugmentor,), {})
    register(cls)
    aug = cls(None, _cfg(MOR_RANGE=[30, 300], LOG=True), ["Car"])
    for init in (666, None):  # OpenPCDet's worker_init_fn, or torch's own worker seeds
        a = _betas(aug, 0, init)
        assert len(set(a)) == 4, a  # items 0, 2 from worker 0 and 1, 3 from worker 1: all differ
        assert _betas(aug, 0, init) == a  # reproducible
    assert _betas(aug, 1, None) != _betas(aug, 0, None)  # torch's seed reaches the fog
