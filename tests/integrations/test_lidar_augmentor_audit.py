"""Audit regressions of the LiDAR training augmentors (``LidarFogAugmentor``, ``OpenPCDetFog``,
``FogsimLidarFog``): the sensor origin of vehicle-frame clouds, per-epoch and per-rank fog under
OpenPCDet's ``worker_init_fn``, options checked when the augmentor is built, a constant record
shape and finite logged scalars, and the documented keys of the training snippet.

No OpenPCDet / mmdetection3d needed: ``_openpcdet_worker_init_fn`` mimics
``pcdet/utils/common_utils.py::worker_init_fn`` (``torch.manual_seed(seed + worker_id)`` in every
worker of every epoch and rank), and the rank is mimicked by seeding the main process
``666 + rank`` as OpenPCDet's ``train.py`` does with ``--fix_random_seed``.
"""

from __future__ import annotations

import math
import random
import re
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.integrations.lidar_augmentor import LidarFogAugmentor
from fogsim.integrations.mmdet3d import FogsimLidarFog
from fogsim.integrations.openpcdet import OpenPCDetFog
from fogsim.physics.fog import Fog

#: Waymo's TOP lidar in the vehicle frame (its extrinsic translation, about).
TOP = (1.43, 0.0, 2.184)


def _waymo_like(n=3000, seed=0) -> np.ndarray:
    """A vehicle-frame ring of ground points seen by the TOP lidar (tanh intensity)."""
    r = np.random.default_rng(seed)
    az, rr = r.uniform(-np.pi, np.pi, n), r.uniform(3.0, 40.0, n)
    return np.c_[TOP[0] + rr * np.cos(az), rr * np.sin(az), np.zeros(n),
                 np.tanh(r.uniform(0, 1.5, n)), r.uniform(0, 1, n)].astype(np.float32)


def _kitti_like(n=200, seed=0) -> np.ndarray:
    r = np.random.default_rng(seed)
    return np.c_[r.uniform(-40, 40, (n, 2)), r.uniform(-1.7, 0, n), r.uniform(0, 1, n)].astype(np.float32)


# -- F1: the sensor origin of vehicle-frame clouds ----------------------------------------------

def _fog_returns_from(points, labels, origin) -> np.ndarray:
    fog = points[labels == 2]
    assert len(fog) > 100
    return np.linalg.norm(fog[:, :3] - np.asarray(origin), axis=1)


def test_openpcdet_yaml_takes_the_sensor_origin():
    pts = _waymo_like()
    cfg = {"NAME": "fogsim_fog", "BETA": Fog.from_mor(40).sigma_t_per_m, "SENSOR": "hdl64",
           "INTENSITY_SCALE": "waymo_tanh", "SEED": 0, "LABEL_COLUMN": True,
           "SENSOR_ORIGIN_M": list(TOP)}
    out = OpenPCDetFog.from_config(cfg)(data_dict={"points": pts.copy()})["points"]
    kw = OpenPCDetFog(Fog.from_mor(40).sigma_t_per_m, sensor="hdl64", intensity_scale="waymo_tanh",
                      seed=0, label_column=True, sensor_origin_m=TOP)(data_dict={"points": pts.copy()})
    np.testing.assert_array_equal(out, kw["points"])  # the YAML key is the Python keyword
    labels = out[:, -1]
    d = _fog_returns_from(out, labels, TOP)
    # fog returns sit at the soft-return peak (about 1.2 m at MOR 40) around the TOP lidar, near
    # its height -- not at z = 0 around the vehicle origin
    assert np.ptp(d) < 0.5 and float(np.median(d)) < 2.0
    assert float(out[labels == 2, 2].min()) > 1.5
    # the lower-case spelling, as from_config accepts for every key
    OpenPCDetFog.from_config({"NAME": "fogsim_fog", "MOR_RANGE": [30, 300],
                              "sensor_origin_m": list(TOP)})


def test_mmdet3d_config_and_augmentor_take_the_sensor_origin():
    pts = _waymo_like()
    beta = Fog.from_mor(40).sigma_t_per_m
    for aug in (FogsimLidarFog(beta, sensor="hdl64", intensity_scale="waymo_tanh", seed=0,
                               sensor_origin_m=list(TOP), label_key="fog_labels"),
                LidarFogAugmentor(beta, sensor="hdl64", intensity_scale="waymo_tanh", seed=0,
                                  sensor_origin_m=TOP)):
        out = aug({"points": pts.copy()})
        d = _fog_returns_from(out["points"], out["fog_labels"], TOP)
        assert np.ptp(d) < 0.5 and float(np.median(d)) < 2.0
    assert "sensor_origin_m" in (LidarFogAugmentor.__doc__ or "")


# -- F2: per-epoch and per-rank fog under OpenPCDet's worker_init_fn --------------------------

def _openpcdet_worker_init_fn(worker_id, seed=666):  # as pcdet/utils/common_utils.py
    import torch

    if seed is not None:
        random.seed(seed + worker_id)
        np.random.seed(seed + worker_id)
        torch.manual_seed(seed + worker_id)


class _Samples:
    def __init__(self, aug):
        self.aug, self.pts = aug, _kitti_like()

    def __len__(self):
        return 4

    def __getitem__(self, i):
        out = self.aug(data_dict={"points": self.pts.copy()})
        return i, float(out["fog_beta_per_m"])


def _epochs(main_seed, epochs=2, init=666, persistent=False):
    torch = pytest.importorskip("torch")
    torch.manual_seed(main_seed)  # OpenPCDet --fix_random_seed: set_random_seed(666 + rank)
    aug = OpenPCDetFog.from_config({"NAME": "fogsim_fog", "MOR_RANGE": [30, 300], "LOG": True})
    loader = torch.utils.data.DataLoader(
        _Samples(aug), batch_size=None, num_workers=2, persistent_workers=persistent,
        worker_init_fn=partial(_openpcdet_worker_init_fn, seed=init) if init else None)
    return [[b for _i, b in sorted(loader)] for _ in range(epochs)]


def test_fog_differs_per_epoch_and_rank_under_openpcdet_worker_init_fn():
    rank0 = _epochs(666)
    assert len(set(rank0[0])) == 4  # the workers differ
    assert sorted(rank0[0]) != sorted(rank0[1])  # a new epoch draws new fog
    rank1 = _epochs(667)
    assert sorted(rank1[0]) != sorted(rank0[0])  # another rank draws its own fog
    assert _epochs(666) == rank0  # reproducible with the same torch seed


def test_worker_seed_without_worker_init_fn_and_persistent_workers():
    plain = _epochs(3, init=None)
    assert sorted(plain[0]) != sorted(plain[1]) and _epochs(3, init=None) == plain
    persistent = _epochs(3, persistent=True)
    assert sorted(persistent[0]) != sorted(persistent[1])  # the workers' streams continue


# -- F3: every option checked when the augmentor is built --------------------------------------

@pytest.mark.parametrize("kwargs, name", [
    ({"seed": -1}, "seed"),
    ({"intensity_scale": "unit8"}, "intensity_scale"),
    ({"return_mode": "bogus"}, "return_mode"),
    ({"return_mode": "dual"}, "return_mode"),  # the physical mode reports one return
    ({"lost": "x"}, "lost"),
    ({"soft_gain": -1}, "soft_gain"),
    ({"sensor_origin_m": (1, 2)}, "sensor_origin_m"),
    ({"sensor_origin_m": (0.0, 0.0, math.nan)}, "sensor_origin_m"),
    ({"range_convention": "middle"}, "range_convention"),
    ({"config": "no-such-config"}, "config"),
])
def test_options_are_refused_when_built(kwargs, name):
    for cls in (LidarFogAugmentor, FogsimLidarFog, OpenPCDetFog):
        with pytest.raises(FogsimInputError) as exc:
            cls(mor_range=(30, 300), **kwargs)
        msg = str(exc.value)
        assert "\n" not in msg and name in msg, msg


@pytest.mark.parametrize("key, value", [("SEED", -1), ("INTENSITY_SCALE", "unit8"),
                                        ("RETURN_MODE", "bogus"), ("LOST", "x"),
                                        ("SOFT_GAIN", -1), ("SENSOR_ORIGIN_M", [1, 2])])
def test_openpcdet_yaml_errors_name_the_key(key, value):
    with pytest.raises(FogsimInputError) as exc:
        OpenPCDetFog.from_config({"NAME": "fogsim_fog", "MOR_RANGE": [30, 300], key: value})
    msg = str(exc.value)
    assert "\n" not in msg and key in msg, msg


def test_valid_options_still_fog():
    pts = _kitti_like()
    for kw in ({"seed": 0}, {"seed": 2 ** 70}, {"lost": "keep"}, {"return_mode": "last"},
               {"soft_gain": 0.1}, {"mode": "waveform", "return_mode": "dual"},
               {"config": "hahner_2021", "mode": "physical"}):
        out = LidarFogAugmentor(mor_range=(30, 60), **kw)({"points": pts.copy()})
        assert out["fog_params"]["applied"]


# -- F4: the record shape and the logged scalars -------------------------------------------------

def test_counts_have_the_four_labels_when_clear():
    pts = _kitti_like(50)
    fogged = LidarFogAugmentor(mor_range=(30, 300), seed=0)({"points": pts.copy()})["fog_params"]
    clear = LidarFogAugmentor(mor_range=(30, 300), p=0.0, seed=0)({"points": pts.copy()})["fog_params"]
    assert list(clear["counts"]) == list(fogged["counts"]) == ["unchanged", "attenuated",
                                                               "fog return", "lost"]
    assert clear["counts"] == {"unchanged": 50, "attenuated": 0, "fog return": 0, "lost": 0}
    assert set(clear) == set(fogged)


def test_openpcdet_log_is_finite_for_clear_samples():
    pts = _kitti_like(50)
    aug = OpenPCDetFog.from_config({"NAME": "fogsim_fog", "MOR_RANGE": [30, 300], "P": 0.5,
                                    "SEED": 0, "LOG": True})
    logs = [aug(data_dict={"points": pts.copy()}) for _ in range(40)]
    beta = np.array([d["fog_beta_per_m"] for d in logs])
    mor = np.array([d["fog_mor_m"] for d in logs])
    assert beta.dtype == mor.dtype == np.float32
    assert np.all(np.isfinite(beta)) and np.all(np.isfinite(mor))
    clear = beta == 0
    assert 0 < clear.sum() < len(logs)
    assert np.all(mor[clear] == 0)  # 0: no fog
    assert np.all((mor[~clear] >= 30) & (mor[~clear] <= 300))
    assert np.isfinite(mor.mean()) and np.isfinite(beta.mean())


# -- F5: the keys the training snippet adds ------------------------------------------------------

def test_training_snippet_comment_names_every_added_key():
    doc = (Path(__file__).resolve().parents[2] / "docs" / "training.md").read_text(encoding="utf-8")
    m = re.search(r'data = aug\(\{"points": points_Nx4, "frame_id": "000000"\}\)(.*?)```', doc, re.S)
    assert m, "the LiDAR snippet of docs/training.md moved"
    comment = " ".join(line.split("#", 1)[1] for line in m.group(1).splitlines() if "#" in line)
    aug = LidarFogAugmentor(mor_range=(30, 300), sensor="hdl64", intensity_scale="unit",
                            label_column=False, seed=0)
    data = aug({"points": _kitti_like(), "frame_id": "000000"})
    added = set(data) - {"points", "frame_id"}
    assert added == {"fog", "fog_labels", "fog_params"}
    words = set(re.findall(r"[A-Za-z_]+", comment))
    assert added <= words, (added, comment)
