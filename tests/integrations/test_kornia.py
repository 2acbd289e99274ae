"""The kornia PhysicalFog inside kornia's own containers (AugmentationSequential, ImageSequential)
and nn.Sequential, against fogsim.torch with the parameters it drew."""

from __future__ import annotations

import warnings

import pytest

torch = pytest.importorskip("torch")
K = pytest.importorskip("kornia.augmentation")

from fogsim.errors import FogsimInputError  # noqa: E402
from fogsim.integrations.kornia import PhysicalFog  # noqa: E402
from fogsim.torch import PhysicalFog as TorchFog  # noqa: E402


def _batch(b=3, h=12, w=16, seed=0):
    g = torch.Generator().manual_seed(seed)
    img = torch.rand(b, 3, h, w, generator=g)
    depth = torch.rand(b, 1, h, w, generator=g) * 80 + 5
    depth[:, :, :2] = float("inf")  # sky rows
    return img, depth


def _ref(img, depth, beta):
    ref = TorchFog(0.0, depth_type="distance", airlight=0.9, output="float")
    return ref.apply(img, depth, {"beta_per_m": beta})[0]


def _fog(**kw):
    kw.setdefault("p", 1.0)
    return PhysicalFog(mor_range=(40.0, 120.0), depth_type="distance", airlight=0.9, **kw)


def test_is_a_kornia_augmentation_and_matches_fogsim_torch():
    img, depth = _batch()
    fog = _fog()
    assert isinstance(fog, K.AugmentationBase2D) and fog.p == 1.0
    out = fog(img, depth=depth)
    beta = fog._params["beta_per_m"]
    mor = torch.log(torch.tensor(20.0, dtype=torch.float64)) / beta
    assert ((mor >= 40.0 - 1e-9) & (mor <= 120.0 + 1e-9)).all()
    assert torch.equal(out, _ref(img, depth, beta))
    assert torch.equal(fog(img, depth=depth, params=fog._params), out)  # replay
    assert fog.last_params["applied"].all()


def test_augmentation_sequential_moves_the_depth_mask_and_fogs_with_it():
    img, depth = _batch()
    with warnings.catch_warnings():
        warnings.simplefilter("error", FutureWarning)  # no "unknown keyword" from kornia
        aug = K.AugmentationSequential(K.RandomHorizontalFlip(p=1.0), _fog(),
                                       K.ColorJitter(0.0, 0.0, 0.0, 0.0, p=1.0),
                                       data_keys=["input", "mask"])
        out, d_out = aug(img, depth)
    assert torch.equal(d_out, depth.flip(-1))  # the fog leaves the depth as it is
    beta = aug._params[1].data["beta_per_m"]
    assert torch.allclose(out, _ref(img.flip(-1), depth.flip(-1), beta), atol=1e-6)
    # replay the whole pipeline, and a second mask (a segmentation) beside the depth
    assert torch.equal(aug(img, depth, params=aug._params)[0], out)
    seg = torch.randint(0, 5, (3, 1, 12, 16)).float()
    aug2 = K.AugmentationSequential(_fog(depth_mask_index=1), data_keys=["input", "mask", "mask"])
    o2, s2, d2 = aug2(img, seg, depth)
    assert torch.equal(s2, seg) and torch.equal(o2, _ref(img, depth, aug2._params[0].data["beta_per_m"]))


def test_dict_input_with_a_mask_key():
    img, depth = _batch()
    aug = K.AugmentationSequential(K.RandomVerticalFlip(p=1.0), _fog(), data_keys=None)
    out = aug({"input": img, "mask": depth})
    beta = aug._params[1].data["beta_per_m"]
    assert torch.allclose(out["input"], _ref(img.flip(-2), depth.flip(-2), beta), atol=1e-6)


def test_image_only_containers_take_rgbd_or_a_depth_source():
    img, depth = _batch()
    rgbd = torch.cat([img, depth], 1)
    fog = _fog()
    for seq in (K.ImageSequential(K.RandomHorizontalFlip(p=1.0), fog),
                torch.nn.Sequential(K.RandomHorizontalFlip(p=1.0), fog)):
        out = seq(rgbd)
        assert out.shape == (3, 4, 12, 16) and torch.equal(out[:, 3:], depth.flip(-1))
        assert torch.allclose(out[:, :3], _ref(img.flip(-1), depth.flip(-1), fog._params["beta_per_m"]),
                              atol=1e-6)
    src = _fog(depth_source=lambda x: torch.full((x.shape[0], 1, *x.shape[2:]), 60.0))
    out = K.ImageSequential(src)(img)
    assert torch.equal(out, _ref(img, torch.full_like(depth, 60.0), src._params["beta_per_m"]))


def test_missing_depth_is_refused_with_the_way_out():
    img, depth = _batch()
    with pytest.raises(FogsimInputError, match="ImageSequential hands the fog the image only"):
        K.ImageSequential(_fog())(img)
    with pytest.raises(FogsimInputError, match="nested ImageSequential"):
        K.AugmentationSequential(K.ImageSequential(_fog()), data_keys=["input", "mask"])(img, depth)
    with pytest.raises(FogsimInputError, match="0 mask"):
        K.AugmentationSequential(_fog(), data_keys=["input"])(img)
    with pytest.raises(FogsimInputError, match="depth: missing"):
        torch.nn.Sequential(_fog())(img)
    with pytest.raises(FogsimInputError, match="does not match"):
        _fog()(img, depth=depth[:, :, :5])


def test_p_p_batch_same_on_batch_keepdim_and_seeding():
    img, depth = _batch(b=16)
    fog = _fog(p=0.5)
    torch.manual_seed(3)
    out = fog(img, depth=depth)
    applied = fog._params["batch_prob"] > 0.5
    assert 0 < int(applied.sum()) < 16
    assert torch.equal(out[~applied], img[~applied])
    assert not torch.equal(out[applied], img[applied])
    torch.manual_seed(3)
    assert torch.equal(fog(img, depth=depth), out)  # torch's global seed makes it reproducible
    off = _fog(p_batch=0.0)
    assert torch.equal(off(img, depth=depth), img)
    same = _fog(same_on_batch=True)
    same(img, depth=depth)
    assert (same._params["beta_per_m"] == same._params["beta_per_m"][0]).all()
    one = _fog(keepdim=True)
    o1 = one(img[0], depth=depth[0])
    assert o1.shape == (3, 12, 16)
    assert torch.equal(o1, _ref(img[:1], depth[:1], one._params["beta_per_m"])[0])


def test_config_friendly_density_and_repr():
    fog = PhysicalFog({"type": "UniformMOR", "low_m": 100, "high_m": 200}, depth_type="distance")
    assert fog.p == 0.5 and "UniformMOR" in repr(fog)
    fog.generate_parameters((4, 3, 8, 8))  # kornia's own sampling entry point
    assert fog.generate_parameters((4, 3, 8, 8))["beta_per_m"].shape == (4,)
