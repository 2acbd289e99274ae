"""The torchvision v2 PhysicalFog through torchvision's own call path (v2.Compose, tv_tensors,
dict and tuple samples), against fogsim.torch with the parameters it drew. Needs torchvision
(skipped without it: PyPI's torchvision does not import beside a local CPU torch build; the pair
torch==2.14.1 torchvision==0.29.1 does)."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchvision")
from torchvision import tv_tensors  # noqa: E402
from torchvision.transforms import v2  # noqa: E402

from fogsim.errors import FogsimInputError  # noqa: E402
from fogsim.integrations.torchvision import Depth, PhysicalFog  # noqa: E402
from fogsim.torch import PhysicalFog as TorchFog  # noqa: E402


def _sample(h=12, w=16, seed=0, dtype=torch.uint8):
    g = torch.Generator().manual_seed(seed)
    img = torch.randint(0, 256, (3, h, w), generator=g, dtype=torch.uint8)
    if dtype != torch.uint8:
        img = img.to(dtype) / 255
    depth = torch.rand(1, h, w, generator=g) * 80 + 5
    depth[:, :2] = float("inf")
    return img, depth


def _ref(img, depth, beta):
    ref = TorchFog(0.0, depth_type="distance", airlight=0.9)
    x = img if img.ndim == 4 else img[None]
    d = depth if depth.ndim == 4 else depth[None]
    out = ref.apply(x, d, {"beta_per_m": beta})[0]
    return out if img.ndim == 4 else out[0]


def _fog(**kw):
    kw.setdefault("p", 1.0)
    return PhysicalFog(mor_range=(40.0, 120.0), depth_type="distance", airlight=0.9, **kw)


def test_is_a_v2_transform_in_compose_with_a_dict_sample():
    img, depth = _sample()
    fog = _fog()
    assert isinstance(fog, v2.Transform)
    tf = v2.Compose([v2.RandomHorizontalFlip(p=1.0), fog, v2.ToDtype(torch.float32, scale=True)])
    out = tf({"image": tv_tensors.Image(img), "depth": Depth(depth), "label": 3})
    assert isinstance(out["image"], tv_tensors.Image) and out["image"].dtype == torch.float32
    assert isinstance(out["depth"], Depth) and torch.equal(out["depth"], depth.flip(-1))  # moved, not scaled
    assert out["label"] == 3
    beta = fog.last_params["beta_per_m"]
    assert torch.allclose(out["image"].as_subclass(torch.Tensor),
                          _ref(img.flip(-1), depth.flip(-1), beta).float() / 255, atol=1e-6)


def test_depth_as_mask_under_the_key_resized_with_the_image():
    img, depth = _sample()
    fog = _fog()
    tf = v2.Compose([v2.Resize((6, 8), interpolation=v2.InterpolationMode.NEAREST), fog])
    out = tf({"image": tv_tensors.Image(img), "depth": tv_tensors.Mask(depth)})
    small_img = v2.functional.resize(img, [6, 8], interpolation=v2.InterpolationMode.NEAREST)
    small_d = v2.functional.resize(tv_tensors.Mask(depth), [6, 8]).as_subclass(torch.Tensor)
    assert out["depth"].shape == (1, 6, 8)
    assert torch.equal(out["image"].as_subclass(torch.Tensor),
                       _ref(small_img, small_d, fog.last_params["beta_per_m"]))


def test_detection_style_tuple_and_positional_pair_and_pil():
    img, depth = _sample()
    boxes = tv_tensors.BoundingBoxes([[1, 2, 5, 6]], format="XYXY", canvas_size=(12, 16))
    fog = _fog()
    out_img, target = fog(tv_tensors.Image(img), {"boxes": boxes, "depth": depth})
    assert torch.equal(target["boxes"], boxes) and torch.equal(target["depth"], depth)
    assert torch.equal(out_img.as_subclass(torch.Tensor), _ref(img, depth, fog.last_params["beta_per_m"]))
    out, d = fog(img, depth)  # a plain (image, depth) pair
    assert torch.equal(d, depth) and torch.equal(out, _ref(img, depth, fog.last_params["beta_per_m"]))
    pil = v2.functional.to_pil_image(img)
    out = fog({"image": pil, "depth": depth[0]})
    assert torch.equal(v2.functional.pil_to_tensor(out["image"]),
                       _ref(img, depth, fog.last_params["beta_per_m"]))


def test_float_and_batched_images_p_and_seeding():
    img, depth = _sample(dtype=torch.float32)
    fog = _fog()
    out = fog({"image": img, "depth": depth})["image"]
    assert out.dtype == torch.float32
    assert torch.allclose(out, _ref(img, depth, fog.last_params["beta_per_m"]), atol=1e-6)
    batch = torch.stack([_sample(seed=s)[0] for s in range(6)])
    dbatch = torch.stack([_sample(seed=s)[1] for s in range(6)])
    half = _fog(p=0.5)
    torch.manual_seed(1)
    o = half({"image": tv_tensors.Image(batch), "depth": Depth(dbatch)})["image"]
    applied = half.last_params["applied"]
    assert 0 < int(applied.sum()) < 6
    assert torch.equal(o[~applied], batch[~applied])
    torch.manual_seed(1)
    assert torch.equal(half({"image": tv_tensors.Image(batch), "depth": Depth(dbatch)})["image"], o)
    never = _fog(p=0.0)
    assert torch.equal(never({"image": img, "depth": depth})["image"], img)


def test_missing_or_mismatched_depth():
    img, depth = _sample()
    with pytest.raises(FogsimInputError, match="depth: missing"):
        _fog()(tv_tensors.Image(img))
    with pytest.raises(FogsimInputError, match="does not match"):
        _fog()({"image": img, "depth": depth[:, :5]})
    with pytest.raises(FogsimInputError, match="two|2 images"):
        _fog()({"left": tv_tensors.Image(img), "right": tv_tensors.Image(img), "depth": depth})


@pytest.mark.parametrize("order", ["image_first", "depth_first"])
def test_plain_tensor_depth_before_the_image_still_fogs_it(order):
    """v2 takes the first plain tensor as the image: with the depth first, the sample came back
    unfogged, without an error. Key order must not matter."""
    g = torch.Generator().manual_seed(0)
    img = torch.randint(0, 256, (3, 16, 24), dtype=torch.uint8, generator=g)
    depth = torch.full((1, 16, 24), 100.0)
    sample = {"image": img, "depth": depth} if order == "image_first" else {"depth": depth, "image": img}
    out = PhysicalFog(beta=0.02, depth_type="distance", p=1.0)(sample)
    want = PhysicalFog(beta=0.02, depth_type="distance", p=1.0)(img, depth)[0]
    assert torch.equal(out["image"], want) and not torch.equal(out["image"], img)
    assert out["depth"] is depth
