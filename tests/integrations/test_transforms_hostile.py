"""Hostile inputs through the real library call paths: albumentations.Compose,
kornia.augmentation.AugmentationSequential and torchvision.transforms.v2.Compose."""

import math
import warnings

import numpy as np
import pytest

from fogsim.errors import FogsimInputError


def _one_line(exc_info, *words):
    msg = str(exc_info.value)
    assert "\n" not in msg, msg
    for w in words:
        assert w in msg, msg


def _data(seed, h=16, w=32):
    rng = np.random.default_rng(seed)
    return (rng.integers(0, 256, (h, w, 3), dtype=np.uint8),
            (rng.random((h, w)) * 100 + 5).astype(np.float32))


# -- albumentations ---------------------------------------------------------------------------
A = pytest.importorskip("albumentations")


def _alb():
    from fogsim.integrations.albumentations import PhysicalFog

    return PhysicalFog


def test_albumentations_float_image_outside_unit_range_is_refused_not_clipped():
    PhysicalFog = _alb()
    rgb, d = _data(0)
    aug = A.Compose([PhysicalFog(p=1, mor_range=(150, 600), depth_type="distance")],
                    additional_targets={"depth": "mask"})
    for bad in (rgb.astype(np.float32), rgb.astype(np.float32) / 255 - 0.5):
        with pytest.raises(FogsimInputError) as e:
            aug(image=bad, depth=d)
        _one_line(e, "image: float values must be finite and in [0, 1]")
    with pytest.raises(FogsimInputError) as e:
        aug(image=np.full(rgb.shape, np.nan, np.float32), depth=d)
    _one_line(e, "no finite value")
    ok = aug(image=(rgb / 255.0).astype(np.float32), depth=d)["image"]
    assert ok.dtype == np.float32 and 0 <= ok.min() and ok.max() <= 1


def test_albumentations_documented_batch_call_moves_each_depth_with_its_image():
    """docs/training.md: A.Compose([A.HorizontalFlip(), PhysicalFog(...)],
    additional_targets={"depth": "masks"}, seed=0)(images=stack_nhwc, depth=depth_nhw)."""
    from fogsim.image.pipeline import fog_image

    PhysicalFog = _alb()
    pairs = [_data(s) for s in (1, 2, 3)]
    stack_nhwc = np.stack([p[0] for p in pairs])
    depth_nhw = np.stack([p[1] * (i + 1) for i, p in enumerate(pairs)])
    batch_aug = A.Compose([A.HorizontalFlip(),
                           PhysicalFog(mor_range=(150, 600), depth_type="distance")],
                          additional_targets={"depth": "masks"}, seed=0)
    seen = set()
    for _ in range(40):
        out = batch_aug(images=stack_nhwc, depth=depth_nhw)
        flipped = np.array_equal(out["depth"], depth_nhw[:, :, ::-1])
        assert flipped or np.array_equal(out["depth"], depth_nhw)
        fog = batch_aug.transforms[1].get_applied_params()
        fogged = bool(fog.get("beta_per_m"))
        f = (lambda a: a[:, ::-1]) if flipped else (lambda a: a)
        for i in range(3):
            ref = fog_image(np.ascontiguousarray(f(stack_nhwc[i])),
                            distance_m=np.ascontiguousarray(f(depth_nhw[i])),
                            beta=fog["beta_per_m"]).foggy if fogged else f(stack_nhwc[i])
            assert np.array_equal(out["images"][i], ref)
        seen.add((flipped, fogged))
        if len(seen) == 4:
            break
    assert (True, True) in seen


def test_albumentations_masks_registration_single_image_and_shared_depth():
    from fogsim.image.pipeline import fog_image

    PhysicalFog = _alb()
    rgb, d = _data(4)
    aug = A.Compose([PhysicalFog(0.02, depth_type="distance", p=1.0)],
                    additional_targets={"depth": "masks"}, seed=0)
    ref = fog_image(rgb, distance_m=d, beta=0.02).foggy
    assert np.array_equal(aug(image=rgb, depth=d[None])["image"], ref)       # (1, H, W)
    out = aug(images=np.stack([rgb, rgb]), depth=d[None])["images"]           # shared (1, H, W)
    assert np.array_equal(out[0], ref) and np.array_equal(out[1], ref)
    with pytest.raises(FogsimInputError) as e:
        aug(images=np.stack([rgb] * 3), depth=np.stack([d, d]))
    _one_line(e, "depth: 2 depth maps", "3 images")
    with pytest.raises(FogsimInputError) as e:
        aug(image=rgb, depth=np.stack([d, d]))
    _one_line(e, "for one image")


def test_albumentations_per_image_depth_registered_as_one_mask_is_refused():
    # N == H == W: albumentations' shape check passes, but a flip of a 'mask' would move the stack
    # along the wrong axis; the fog refuses it and names the registration to use
    PhysicalFog = _alb()
    rng = np.random.default_rng(5)
    imgs = rng.integers(0, 256, (3, 3, 3, 3), dtype=np.uint8)
    deps = (rng.random((3, 3, 3)) * 100 + 5).astype(np.float32)
    aug = A.Compose([A.HorizontalFlip(p=1.0), PhysicalFog(0.02, depth_type="distance", p=1.0)],
                    additional_targets={"depth": "mask"}, seed=0)
    with pytest.raises(FogsimInputError) as e:
        aug(images=imgs, depth=deps)
    _one_line(e, "'masks'")


@pytest.mark.parametrize("kwargs, name", [
    ({"p": 2}, "p="), ({"p": "x"}, "p="), ({"mor_range": "150,600"}, "mor_range="),
    ({"beta_range": (0.02, 0.01)}, "high_per_m="), ({"angstrom_exponent": "x"}, "angstrom_exponent="),
    ({"depth_key": 3}, "depth_key="), ({"zero_is_invalid": "no"}, "zero_is_invalid="),
])
def test_albumentations_own_parameters_get_one_line_errors(kwargs, name):
    PhysicalFog = _alb()
    kwargs = {"depth_type": "distance", **kwargs}
    with pytest.raises(FogsimInputError) as e:
        PhysicalFog(**kwargs)
    _one_line(e, name)


def test_albumentations_serialisation_still_round_trips():
    PhysicalFog = _alb()
    rgb, d = _data(6)
    aug = A.Compose([PhysicalFog(mor_range=(150, 600), depth_type="distance", p=0.7)],
                    additional_targets={"depth": "mask"}, seed=0)
    back = A.from_dict(A.to_dict(aug))
    t = back.transforms[0]
    assert t.p == 0.7 and t.mor_range == (150.0, 600.0)


# -- kornia -----------------------------------------------------------------------------------
torch = pytest.importorskip("torch")


def _kornia_seq(**kw):
    K = pytest.importorskip("kornia.augmentation")
    from fogsim.integrations.kornia import PhysicalFog

    kw = {"depth_type": "distance", "p": 1.0, "beta": 0.02, **kw}
    return K.AugmentationSequential(K.RandomHorizontalFlip(), PhysicalFog(**kw),
                                    data_keys=["input", "mask"])


def _kdata(b=2, h=16, w=32):
    g = torch.Generator().manual_seed(0)
    return torch.rand(b, 3, h, w, generator=g), torch.rand(b, 1, h, w, generator=g) * 100 + 5


@pytest.mark.parametrize("dtype", [torch.int32, torch.int16, torch.uint8, torch.int64])
def test_kornia_integer_depth_is_refused(dtype):
    img, dep = _kdata()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(FogsimInputError) as e:
            _kornia_seq()(img, (dep * 2).to(dtype))
    _one_line(e, "depth: integer dtype")
    out, d = _kornia_seq()(img, dep)  # float metres still work
    assert out.shape == img.shape


def test_kornia_empty_batch_and_all_nan_image_messages():
    img, dep = _kdata()
    with pytest.raises(FogsimInputError) as e:
        _kornia_seq()(img[:0], dep[:0])
    _one_line(e, "images: empty batch")
    with pytest.raises(FogsimInputError) as e:
        _kornia_seq()(torch.full_like(img, math.nan), dep)
    _one_line(e, "no finite value")
    assert "inf, max" not in str(e.value)


def test_kornia_bfloat16_images():
    img, dep = _kdata()
    torch.manual_seed(0)
    out = _kornia_seq()(img.bfloat16(), dep)[0]
    torch.manual_seed(0)  # kornia casts the depth mask to the image dtype: bfloat16 metres
    ref = _kornia_seq()(img.bfloat16().float(), dep.bfloat16().float())[0]
    assert out.dtype == torch.bfloat16 and torch.equal(out, ref.bfloat16())


# -- torchvision ------------------------------------------------------------------------------
def _tv():
    pytest.importorskip("torchvision")
    from torchvision import tv_tensors
    from torchvision.transforms import v2

    from fogsim.integrations.torchvision import Depth, PhysicalFog

    return tv_tensors, v2, Depth, PhysicalFog


def test_torchvision_empty_batch_and_integer_depth_reuse_the_torch_checks():
    tv_tensors, v2, Depth, PhysicalFog = _tv()
    img = torch.randint(0, 256, (2, 3, 16, 32), dtype=torch.uint8)
    dep = torch.rand(2, 1, 16, 32) * 100 + 5
    tf = v2.Compose([v2.RandomHorizontalFlip(), PhysicalFog(beta=0.02, depth_type="distance", p=1.0)])
    with pytest.raises(FogsimInputError) as e:
        tf({"image": tv_tensors.Image(img[:0]), "depth": Depth(dep[:0])})
    _one_line(e, "images: empty batch")
    with pytest.raises(FogsimInputError) as e:
        tf({"image": tv_tensors.Image(img), "depth": Depth((dep * 256).to(torch.int32))})
    _one_line(e, "depth: integer dtype", "KITTI")
    with pytest.raises(FogsimInputError) as e:
        PhysicalFog(p=True)
    _one_line(e, "p=")


def test_torchvision_bfloat16_images():
    tv_tensors, v2, Depth, PhysicalFog = _tv()
    img = torch.rand(3, 16, 32)
    dep = torch.rand(16, 32) * 100 + 5
    fog = PhysicalFog(beta=0.02, depth_type="distance", p=1.0)
    out = fog({"image": tv_tensors.Image(img.bfloat16()), "depth": Depth(dep)})["image"]
    ref = fog({"image": tv_tensors.Image(img.bfloat16().float()), "depth": Depth(dep)})["image"]
    assert out.dtype == torch.bfloat16 and torch.equal(out, ref.bfloat16())
