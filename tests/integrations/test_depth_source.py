"""fogsim.integrations.depth_source: a callable or a local metric checkpoint, never a download."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from fogsim.camera.intrinsics import Intrinsics
from fogsim.errors import FogsimInputError
from fogsim.image import fog_image
from fogsim.integrations.depth_source import DepthSource, as_depth_source

K = Intrinsics(fx=40.0, fy=40.0, cx=24.0, cy=16.0)


def _img(h=32, w=48, seed=0):
    return (np.random.default_rng(seed).random((h, w, 3)) * 255).astype(np.uint8)


def _ramp(image):
    h, w = np.asarray(image).shape[:2]
    return np.broadcast_to(np.linspace(200.0, 5.0, h)[:, None], (h, w)).copy()


def test_callable_source_and_checks():
    src = as_depth_source(_ramp)
    d = src(_img())
    assert d.shape == (32, 48) and d.dtype == np.float32
    with pytest.raises(FogsimInputError, match="shape"):
        DepthSource(lambda im: np.ones((3, 3)))(_img())
    with pytest.raises(FogsimInputError, match="NaN or negative"):
        DepthSource(lambda im: -np.ones(im.shape[:2]))(_img())
    assert pickle.loads(pickle.dumps(DepthSource(_ramp)))(_img()).shape == (32, 48)


def test_refuses_hub_ids_urls_and_non_checkpoints(tmp_path):
    for bad in ("depth-anything/Depth-Anything-V2-Metric-Outdoor-Small-hf",
                "https://huggingface.co/depth-anything/x"):
        with pytest.raises(FogsimInputError, match="download"):
            DepthSource.from_pretrained(bad)
    with pytest.raises(FogsimInputError, match="config.json"):
        DepthSource.from_pretrained(tmp_path)
    (tmp_path / "config.json").write_text('{"model_type": "depth_anything", "depth_estimation_type": "relative"}')
    with pytest.raises(FogsimInputError, match="relative depth"):
        DepthSource.from_pretrained(tmp_path)


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    """A randomly initialised, tiny Depth Anything (metric head) saved with save_pretrained."""
    torch = pytest.importorskip("torch")
    tr = pytest.importorskip("transformers")
    torch.manual_seed(0)
    backbone = tr.Dinov2Config(hidden_size=16, num_hidden_layers=2, num_attention_heads=2,
                               intermediate_size=32, patch_size=14, image_size=28,
                               out_features=["stage1", "stage2"], reshape_hidden_states=False)
    cfg = tr.DepthAnythingConfig(backbone_config=backbone, reassemble_hidden_size=16, patch_size=14,
                                 fusion_hidden_size=8, neck_hidden_sizes=[8, 16],
                                 reassemble_factors=[2, 1], head_hidden_size=8,
                                 depth_estimation_type="metric", max_depth=80)
    path = tmp_path_factory.mktemp("tiny_depth_anything")
    tr.DepthAnythingForDepthEstimation(cfg).save_pretrained(path)
    return path


def test_local_checkpoint_loads_offline_and_gives_metres(tiny_checkpoint, monkeypatch):
    import torch

    monkeypatch.setenv("HF_HUB_OFFLINE", "1")  # any network access would fail loudly
    src = DepthSource.from_pretrained(tiny_checkpoint, input_size=28)
    assert src.checkpoint == str(tiny_checkpoint)
    d = src(_img())
    assert d.shape == (32, 48) and np.isfinite(d).all() and (d > 0).all() and d.max() <= 80
    batch = torch.from_numpy(np.stack([_img(), _img(seed=1)])).permute(0, 3, 1, 2)
    db = src(batch)
    assert db.shape == (2, 1, 32, 48)
    assert np.allclose(db[0, 0].numpy(), d, atol=1e-4)
    again = pickle.loads(pickle.dumps(src))  # DataLoader workers reload it from the directory
    assert np.allclose(again(_img()), d)


def test_albumentations_and_torch_take_the_source_when_no_depth_is_given(tiny_checkpoint):
    A = pytest.importorskip("albumentations")
    torch = pytest.importorskip("torch")
    from fogsim.integrations.albumentations import PhysicalFog
    from fogsim.torch import PhysicalFog as TorchFog

    img = _img()
    aug = A.Compose([PhysicalFog(0.02, intrinsics=K, depth_source=_ramp, p=1.0)], seed=0)
    out = aug(image=img)["image"]
    assert np.array_equal(out, fog_image(img, depth_m=_ramp(img), beta=0.02, intrinsics=K).foggy)
    t = PhysicalFog(0.02, intrinsics=K, depth_source=str(tiny_checkpoint), p=1.0)
    back = A.from_dict(A.to_dict(A.Compose([t]))).transforms[0]
    assert back.depth_source.checkpoint == str(tiny_checkpoint)  # the directory round-trips
    with pytest.raises(FogsimInputError, match="z-depth"):
        PhysicalFog(0.02, depth_type="distance", depth_source=_ramp)
    fog = TorchFog(0.02, intrinsics=K, depth_source=_ramp, airlight=0.9)
    x = torch.from_numpy(img).permute(2, 0, 1)[None].contiguous()
    foggy, _ = fog(x)
    ref = fog_image(img, depth_m=_ramp(img), beta=0.02, intrinsics=K, airlight=0.9).foggy
    assert np.abs(foggy[0].permute(1, 2, 0).numpy().astype(int) - ref.astype(int)).max() <= 1


def test_a_pickled_checkpoint_source_keeps_its_load_settings(tiny_checkpoint, tmp_path):
    """DataLoader workers get a pickled copy: it was rebuilt with the default input size (518,
    not 28), so workers estimated depth up to 50 m away from the main process's."""
    torch = pytest.importorskip("torch")
    tr = pytest.importorskip("transformers")
    model = tr.AutoModelForDepthEstimation.from_pretrained(str(tiny_checkpoint), local_files_only=True)
    with torch.no_grad():
        for prm in model.parameters():  # a model whose depth varies with the input size
            prm.mul_(8.0)
    model.save_pretrained(tmp_path / "sharp")
    src = DepthSource.from_pretrained(tmp_path / "sharp", input_size=28)
    d = src(_img(64, 96))
    default = DepthSource.from_pretrained(tmp_path / "sharp")(_img(64, 96))
    assert np.abs(default - d).max() > 1.0  # the size matters for this model
    again = pickle.loads(pickle.dumps(src))
    np.testing.assert_array_equal(again(_img(64, 96)), d)


def test_a_callable_sees_the_same_image_on_the_numpy_and_the_torch_path():
    torch = pytest.importorskip("torch")
    seen = []

    def fn(image):
        seen.append((image.dtype, image.shape, float(np.max(image))))
        return _ramp(image)

    src = DepthSource(fn)
    img = _img()
    src(img)
    src(torch.from_numpy(img).permute(2, 0, 1)[None].contiguous())
    assert seen[0] == seen[1] and seen[0][0] == np.uint8 and seen[0][1] == (32, 48, 3)


def test_one_depth_source_contract_on_every_transform():
    """kornia took a batch callable, fogsim.torch a per-image one (a batch callable failed with
    a raw RuntimeError), and torchvision accepted depth_source= and ignored it."""
    torch = pytest.importorskip("torch")
    pytest.importorskip("torchvision")
    pytest.importorskip("kornia")
    from fogsim.integrations.kornia import PhysicalFog as KorniaFog
    from fogsim.integrations.torchvision import PhysicalFog as TVFog
    from fogsim.torch import PhysicalFog as TorchFog

    img = torch.from_numpy(_img()).permute(2, 0, 1)[None].contiguous()  # (1, 3, 32, 48) uint8
    depth = torch.from_numpy(_ramp(_img()).astype(np.float32))[None, None]
    want, _ = TorchFog(0.02, intrinsics=K, airlight=0.9)(img, depth)
    per_image = DepthSource(_ramp)
    on_batch = DepthSource(lambda b: torch.from_numpy(_ramp(np.zeros((32, 48, 3))).astype(np.float32))
                           .expand(b.shape[0], 1, 32, 48).clone(), batched=True)
    for src in (per_image, on_batch, _ramp):
        got, _ = TorchFog(0.02, intrinsics=K, airlight=0.9, depth_source=src)(img)
        torch.testing.assert_close(got, want)
    out = TVFog(0.02, intrinsics=K, airlight=0.9, depth_source=per_image, p=1.0)({"image": img[0]})
    assert torch.equal(out["image"], want[0])  # used, no longer ignored
    fimg = img.float() / 255.0
    fwant, _ = TorchFog(0.02, intrinsics=K, airlight=0.9)(fimg, depth)
    for src in (per_image, on_batch):
        torch.testing.assert_close(KorniaFog(0.02, intrinsics=K, airlight=0.9, depth_source=src,
                                             p=1.0)(fimg), fwant)
    batch_fn = lambda b: torch.full((b.shape[0], 1, *b.shape[2:]), 30.0)  # noqa: E731
    with pytest.raises(FogsimInputError, match=r"plain callable takes one \(H, W, 3\) image.*batched=True"):
        TorchFog(0.02, intrinsics=K, depth_source=batch_fn)(img)
    with pytest.raises(FogsimInputError, match=r"batched depth source returned ndarray.*DepthSource\(fn\)"):
        KorniaFog(0.02, intrinsics=K, depth_source=_ramp, p=1.0)(fimg)
    assert pickle.loads(pickle.dumps(DepthSource(_ramp, batched=True)))._batched


def test_a_plain_callable_on_thin_and_bfloat16_batches():
    """(H, W) outputs of a 1-row image were refused (squeezed before the check), and a bfloat16
    batch raised numpy's TypeError."""
    torch = pytest.importorskip("torch")
    src = DepthSource(lambda im: np.full(im.shape[:2], 20.0))
    for shape in ((1, 3, 1, 5), (1, 3, 1, 1), (2, 3, 4, 1)):
        assert tuple(src(torch.rand(shape)).shape) == (shape[0], 1, *shape[2:])
    assert tuple(src(torch.rand(1, 3, 4, 4).to(torch.bfloat16)).shape) == (1, 1, 4, 4)
