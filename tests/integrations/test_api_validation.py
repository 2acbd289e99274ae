"""API validation of the integrations: bad inputs give one FogsimInputError naming them."""

from __future__ import annotations

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.integrations.lidar_augmentor import LidarFogAugmentor


def _points() -> np.ndarray:
    rng = np.random.default_rng(0)
    return np.c_[rng.uniform(-30, 30, (20, 3)), rng.uniform(0, 1, 20)].astype(np.float32)


@pytest.mark.parametrize("shared", ["dense", 0.01, [0.01]])
def test_lidar_shared_fog_of_wrong_type_is_named(shared):
    aug = LidarFogAugmentor(mor_range=(30, 60), seed=0)
    with pytest.raises(FogsimInputError, match=r"fog=.*expected a fogsim.Fog or its stated\(\) dict"):
        aug({"points": _points(), "fog": shared})


def test_lidar_shared_fog_dict_still_used():
    from fogsim.physics.fog import Fog

    aug = LidarFogAugmentor(mor_range=(30, 60), seed=0)
    fog = Fog.from_mor(100.0)
    out = aug({"points": _points(), "fog": fog.stated()})
    assert out["fog_params"]["mor_m"] == pytest.approx(100.0)


def test_lidar_points_none_is_named():
    aug = LidarFogAugmentor(mor_range=(30, 60), seed=0)
    with pytest.raises(FogsimInputError, match="points: None"):
        aug({"points": None})


def test_torchvision_numpy_depth_is_not_reported_missing():
    torch = pytest.importorskip("torch")
    pytest.importorskip("torchvision")
    from fogsim.integrations.torchvision import PhysicalFog

    tf = PhysicalFog(beta=0.02, depth_type="distance", p=1.0, airlight=0.8)
    with pytest.raises(FogsimInputError, match="depth: a numpy array"):
        tf(torch.rand(3, 4, 4), np.full((1, 4, 4), 10.0))


@pytest.mark.parametrize("requires_grad", [False, True])
def test_lidar_torch_points_come_back_as_a_tensor(requires_grad):
    # a plain torch tensor used to come back as numpy, and one that requires grad raised
    # torch's "Can't call numpy() on Tensor that requires grad"
    torch = pytest.importorskip("torch")
    pts = _points()
    x = torch.from_numpy(pts.copy()).requires_grad_(requires_grad)
    out = LidarFogAugmentor(mor_range=(30, 60), seed=0)({"points": x})["points"]
    ref = LidarFogAugmentor(mor_range=(30, 60), seed=0)({"points": pts.copy()})["points"]
    assert isinstance(out, torch.Tensor) and out.dtype == x.dtype and out.device == x.device
    np.testing.assert_array_equal(out.detach().numpy(), ref)
