"""LidarFogAugmentor produces what fogsim.lidar.fog_points produces."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fogsim.augment import DiscreteMOR, UniformMOR, cmada_curriculum
from fogsim.errors import FogsimInputError
from fogsim.integrations.lidar_augmentor import LidarFogAugmentor
from fogsim.lidar import fog_points
from fogsim.physics import Fog


def _cloud(n=4000, seed=0, cols=5):
    rng = np.random.default_rng(seed)
    r = rng.uniform(2.0, 80.0, n)
    az = rng.uniform(-np.pi, np.pi, n)
    el = rng.uniform(-0.4, 0.05, n)
    pts = np.stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el),
                    rng.uniform(0.0, 1.0, n)] + [rng.integers(0, 64, n).astype(float)] * (cols - 4), 1)
    return pts.astype(np.float32)


def test_matches_fog_points_with_the_sampled_mor():
    pts = _cloud()
    aug = LidarFogAugmentor(UniformMOR(30.0, 200.0), sensor="hdl64", intensity_scale="unit", seed=7)
    data = aug({"points": pts.copy(), "frame_id": "000001"})
    prm = data["fog_params"]
    assert 30.0 <= prm["mor_m"] <= 200.0 and prm["applied"]
    assert prm["beta_per_m"] == pytest.approx(math.log(20) / prm["mor_m"])
    # replay: the same generator state, then the same call into fog_points
    rng = np.random.default_rng(7)
    beta = float(UniformMOR(30.0, 200.0).sample_beta(rng))
    assert beta == prm["beta_per_m"]
    ref = fog_points(pts, Fog.from_beta(beta), sensor="hdl64", intensity_scale="unit", rng=rng)
    assert np.array_equal(data["points"], ref.points)
    assert np.array_equal(data["fog_labels"], ref.labels_out)
    assert data["points"].dtype == np.float32 and data["frame_id"] == "000001"
    assert prm["counts"] == ref.counts()


def test_label_column_and_no_noise():
    pts = _cloud(cols=4)
    aug = LidarFogAugmentor(DiscreteMOR([40.0]), sensor="vlp16", intensity_scale="unit",
                            label_column=True, label_key=None, range_noise=False, seed=0)
    data = aug({"points": pts})
    ref = fog_points(pts, Fog.from_beta(math.log(20) / 40.0), sensor="vlp16",
                     intensity_scale="unit", rng=None)
    assert data["points"].shape[1] == 5 and "fog_labels" not in data
    assert np.array_equal(data["points"][:, :4], ref.points)
    assert np.array_equal(data["points"][:, 4], ref.labels_out.astype(np.float32))


def test_uint8_intensity_and_curriculum_and_p():
    pts = _cloud(seed=1)
    pts[:, 3] = np.round(pts[:, 3] * 255)
    cur = cmada_curriculum()
    aug = LidarFogAugmentor(cur, intensity_scale="uint8", seed=1)
    assert aug({"points": pts})["fog_params"]["beta_per_m"] == 0.005
    cur.set_stage(2)
    assert aug({"points": pts})["fog_params"]["beta_per_m"] == 0.02
    off = LidarFogAugmentor(cur, intensity_scale="uint8", p=0.0)({"points": pts})
    assert np.array_equal(off["points"], pts) and not off["fog_params"]["applied"]
    assert (off["fog_labels"] == 0).all()


class _FakeBasePoints:
    """The part of mmdet3d's BasePoints the augmentor uses."""

    def __init__(self, tensor, points_dim=4, attribute_dims=None):
        self.tensor, self.points_dim, self.attribute_dims = tensor, points_dim, attribute_dims

    def new_point(self, data):
        return type(self)(self.tensor.new_tensor(data), self.points_dim, self.attribute_dims)


def test_mmdet3d_points_objects():
    torch = pytest.importorskip("torch")
    pts = _cloud(cols=4)
    for label_column, dim in ((False, 4), (True, 5)):
        aug = LidarFogAugmentor(DiscreteMOR([60.0]), label_column=label_column, seed=2)
        out = aug({"points": _FakeBasePoints(torch.from_numpy(pts))})["points"]
        assert isinstance(out, _FakeBasePoints) and out.points_dim == dim
        assert isinstance(out.tensor, torch.Tensor) and out.tensor.shape[1] == dim


def test_bad_input():
    aug = LidarFogAugmentor(0.02)
    with pytest.raises(FogsimInputError, match="points: missing"):
        aug({"lidar": _cloud()})
    with pytest.raises(FogsimInputError, match="expected a dict"):
        aug(_cloud())
    with pytest.raises(FogsimInputError, match="points"):
        aug({"points": np.zeros((10, 3), np.float32)})
    with pytest.raises(FogsimInputError, match="sensor"):
        LidarFogAugmentor(0.02, sensor="hdl65")
    with pytest.raises(FogsimInputError, match="physical"):
        LidarFogAugmentor(0.02, mode="reference")
    with pytest.raises(FogsimInputError, match="seed"):
        LidarFogAugmentor(0.02, seed="x")


def test_unknown_fog_keywords_are_refused_at_construction():
    # alpha= (the LiDAR papers' extinction) was accepted here and failed at the first call, inside
    # a DataLoader worker, with fog_points' TypeError
    from fogsim.errors import FogsimInputError
    from fogsim.integrations.lidar_augmentor import LidarFogAugmentor

    with pytest.raises(FogsimInputError, match=r"^alpha=0\.06: not an argument of LidarFogAugmentor"):
        LidarFogAugmentor(alpha=0.06, seed=0)
    aug = LidarFogAugmentor(mor_range=(30, 100), seed=0, return_mode="strongest", lost="keep")
    assert aug.fog_kwargs == {"return_mode": "strongest", "lost": "keep"}


def test_p_is_checked_as_every_other_transform_checks_it():
    """np.float32(0.5) was refused as "not a probability" and True accepted."""
    assert LidarFogAugmentor(UniformMOR(50, 100), intensity_scale="uint8", p=np.float32(0.5)).p == 0.5
    for bad in (True, "0.5", 1.5, float("nan")):
        with pytest.raises(FogsimInputError, match=r"^p="):
            LidarFogAugmentor(UniformMOR(50, 100), intensity_scale="uint8", p=bad)
