"""Audit 24, torch and its integrations: the camera's stated image size, DepthSource batch output,
the beta gradient at beta = 0 with sky, the logged ``applied`` of a beta = 0 draw, bit-identical
skipped float64 samples, empty images, albumentations construction-time checks, complex depth and
the albumentations example's own warning."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from fogsim.augment import Curriculum  # noqa: E402
from fogsim.camera import Intrinsics  # noqa: E402
from fogsim.errors import FogsimInputError  # noqa: E402
from fogsim.integrations.depth_source import DepthSource  # noqa: E402
from fogsim.torch import FogParameterSampler, PhysicalFog  # noqa: E402
from fogsim.torch import functional as F  # noqa: E402

SIZE_MSG = "depth: size 48x32 does not match the camera calibration 128x64"
K_SIZED = Intrinsics(100.0, 100.0, 63.5, 31.5, width=128, height=64)


# -- 1. Intrinsics(width=, height=) is checked against the batch ------------------------------------
@pytest.mark.parametrize("grad", [False, True], ids=["cpu-kernel", "tensor-path"])
@pytest.mark.parametrize("check_values", [True, False])
def test_torch_fog_refuses_a_camera_of_another_image_size(grad, check_values):
    fog = PhysicalFog(beta=0.02, intrinsics=K_SIZED, airlight=0.9, check_values=check_values)
    img = torch.rand(1, 3, 32, 48)
    z = torch.full((1, 1, 32, 48), 40.0, requires_grad=grad)
    with pytest.raises(FogsimInputError, match=SIZE_MSG):
        fog(img, z)
    # the calibrated size itself is fogged
    out, _ = fog(torch.rand(1, 3, 64, 128), torch.full((1, 1, 64, 128), 40.0, requires_grad=grad))
    assert out.shape == (1, 3, 64, 128)


def test_torch_fog_checks_each_camera_of_a_list_and_the_override():
    ok = Intrinsics(50.0, 50.0, 23.5, 15.5, width=48, height=32)
    fog = PhysicalFog(beta=0.02, intrinsics=ok, airlight=0.9)
    img, z = torch.rand(2, 3, 32, 48), torch.full((2, 1, 32, 48), 40.0)
    fog(img, z)  # its own size: accepted
    with pytest.raises(FogsimInputError, match=SIZE_MSG):
        fog(img, z, intrinsics=[ok, K_SIZED])
    with pytest.raises(FogsimInputError, match=SIZE_MSG):
        F.intrinsics_tensor(K_SIZED, 1, torch.device("cpu"), image_hw=(32, 48))
    k, _ = F.intrinsics_tensor(K_SIZED, 1, torch.device("cpu"))  # no size given: no check
    assert k.tolist() == [[100.0, 100.0, 63.5, 31.5]]


def test_torchvision_crop_before_z_depth_fog_is_refused():
    pytest.importorskip("torchvision")
    from torchvision import tv_tensors
    from torchvision.transforms import v2

    from fogsim.integrations.torchvision import Depth
    from fogsim.integrations.torchvision import PhysicalFog as VF

    img = torch.zeros(3, 64, 128, dtype=torch.uint8)
    z = torch.full((1, 64, 128), 40.0)
    tf = v2.Compose([v2.RandomCrop((32, 48)), VF(beta=0.02, intrinsics=K_SIZED, p=1.0)])
    with pytest.raises(FogsimInputError, match=SIZE_MSG):
        tf({"image": tv_tensors.Image(img), "depth": Depth(z)})


def test_kornia_direct_call_with_a_camera_of_another_size_is_refused():
    pytest.importorskip("kornia")
    from fogsim.integrations.kornia import PhysicalFog as KF

    fog = KF(beta=0.02, intrinsics=K_SIZED, p=1.0)
    with pytest.raises(FogsimInputError, match=SIZE_MSG):
        fog(torch.rand(1, 3, 32, 48), depth=torch.full((1, 1, 32, 48), 40.0))


# -- 2. DepthSource checks its output on torch batches too ------------------------------------------
def _nan_rows(img):
    d = np.full(img.shape[:2], 30.0, np.float32)
    d[:5] = np.nan
    return d


def test_depth_source_refuses_nan_on_a_torch_batch():
    timg = torch.randint(0, 256, (2, 3, 24, 32), dtype=torch.uint8)
    src = DepthSource(_nan_rows)
    with pytest.raises(FogsimInputError, match="callable: depth with NaN or negative values"):
        src(timg)
    batched = DepthSource(lambda x: torch.full((x.shape[0], 1, *x.shape[2:]), -1.0), batched=True,
                          name="net")
    with pytest.raises(FogsimInputError, match="net: depth with NaN or negative values"):
        batched(timg)
    fog = PhysicalFog(beta=0.02, intrinsics=Intrinsics(30.0, 30.0, 15.5, 11.5), depth_source=src)
    with pytest.raises(FogsimInputError, match="callable: depth with NaN or negative values"):
        fog(timg)
    # sky (inf) and good depth pass, unchanged
    good = DepthSource(lambda im: np.where(np.arange(im.shape[0])[:, None] < 3, np.inf, 20.0)
                       * np.ones(im.shape[:2]))
    d = good(timg)
    assert d.shape == (2, 1, 24, 32) and torch.isinf(d[:, :, :3]).all() and (d[:, :, 3:] == 20).all()


# -- 3. d/dbeta at beta = 0 with sky pixels: finite, the sky contributing 0 -------------------------
@pytest.mark.parametrize("mode", ["reference", "physical"])
def test_beta_gradient_at_zero_with_sky_is_finite_and_equal_on_both_paths(mode):
    torch.manual_seed(0)
    x = torch.rand(1, 3, 6, 7, dtype=torch.float64)
    d = torch.full((1, 1, 6, 7), 50.0, dtype=torch.float64)
    d[0, 0, 0, :3] = math.inf
    fog = PhysicalFog(mode=mode, depth_type="distance", airlight=0.9)
    grads = []
    for depth in (d, d.clone().requires_grad_(True)):  # CPU kernel, tensor path
        b = torch.zeros(1, dtype=torch.float64, requires_grad=True)
        out, _ = fog.apply(x, depth, {"beta_per_m": b})
        grads.append(torch.autograd.grad(out.sum(), b)[0].item())
    sky = torch.isinf(d).expand(1, 3, 6, 7)
    if mode == "reference":  # d/dbeta of t R + (1 - t) L at beta = 0 is -D (R - L)
        want = float((-50.0 * (x - 0.9))[~sky].sum())
        assert grads[0] == pytest.approx(want, rel=1e-12)
    assert all(math.isfinite(g) for g in grads)
    assert grads[0] == pytest.approx(grads[1], rel=1e-9)


def test_transmittance_sky_gradient_is_zero_at_beta_zero_and_gradcheck_above():
    d = torch.tensor([[[[10.0, math.inf]]]], dtype=torch.float64, requires_grad=True)
    b = torch.zeros(1, dtype=torch.float64, requires_grad=True)
    t = F.transmittance(d, b)
    assert t.tolist() == [[[[1.0, 1.0]]]]
    gb, gd = torch.autograd.grad(t[..., 1].sum(), (b, d))
    assert gb.item() == 0.0 and gd.abs().sum().item() == 0.0
    db = torch.autograd.grad(F.transmittance(d, b)[..., 0].sum(), b)[0].item()
    assert db == -10.0
    bb = torch.tensor([0.01], dtype=torch.float64, requires_grad=True)
    dd = torch.tensor([[[[10.0, math.inf, 3.0]]]], dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda v: F.transmittance(dd, v), (bb,))


@pytest.mark.parametrize("mode", ["reference", "physical"])
def test_gradcheck_beta_with_sky_still_passes_on_the_cpu_kernel(mode):
    torch.manual_seed(1)
    x = torch.rand(1, 3, 4, 5, dtype=torch.float64)
    d = torch.rand(1, 1, 4, 5, dtype=torch.float64) * 80 + 5
    d[0, 0, 0, 0] = math.inf
    fog = PhysicalFog(mode=mode, depth_type="distance", airlight=0.8)
    b = torch.tensor([0.01], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda v: fog.apply(x, d, {"beta_per_m": v})[0], (b,))


# -- 4. a beta = 0 draw is logged as not applied ----------------------------------------------------
def test_beta_zero_draw_is_logged_not_applied_by_torch_and_torchvision():
    cur = Curriculum([0.0, 0.005, 0.01])  # stage 0: clear weather
    x, d = torch.rand(2, 3, 8, 8), torch.full((2, 1, 8, 8), 50.0)
    out, params = PhysicalFog(cur, depth_type="distance")(x, d)
    assert params["applied"].tolist() == [False, False]
    assert torch.equal(out, x)
    assert FogParameterSampler(0.01).generate_parameters(3)["applied"].tolist() == [True] * 3
    pytest.importorskip("torchvision")
    from fogsim.integrations.torchvision import PhysicalFog as VF

    tv = VF(cur, depth_type="distance", p=1.0)
    assert torch.equal(tv(x, d)[0], x)
    assert tv.last_params["applied"].tolist() == [False, False]
    tv1 = VF(0.01, depth_type="distance", p=1.0, airlight=0.9)
    tv1(x, d)
    assert tv1.last_params["applied"].tolist() == [True, True]


# -- 5. skipped float64 samples come back bit for bit in reference mode ------------------------------
def test_skipped_float64_reference_samples_are_bit_identical_and_sky_is_the_airlight():
    torch.manual_seed(0)
    x = torch.randint(0, 256, (2, 3, 40, 60)).double() / 255
    d = torch.rand(2, 1, 40, 60) * 300 + 2
    out, params = PhysicalFog(mode="reference", depth_type="distance", p=0.0)(
        x, d, generator=torch.Generator().manual_seed(0))
    assert params["applied"].tolist() == [False, False]
    assert torch.equal(out, x)
    d[:, :, :4] = math.inf
    out, _ = PhysicalFog(0.02, mode="reference", depth_type="distance", airlight=0.7)(x, d)
    assert (out[:, :, :4] == 0.7).all()


# -- 6. images without pixels ------------------------------------------------------------------------
@pytest.mark.parametrize("dtype", [torch.uint8, torch.float32, torch.float64, torch.float16])
@pytest.mark.parametrize("airlight", ["reference", 0.9])
@pytest.mark.parametrize("hw", [(0, 40), (30, 0)])
def test_images_with_zero_height_or_width_are_refused_naming_the_shape(dtype, airlight, hw):
    x = torch.zeros(1, 3, *hw, dtype=dtype)
    d = torch.full((1, 1, *hw), 50.0)
    fog = PhysicalFog(beta=0.02, depth_type="distance", airlight=airlight)
    msg = rf"images: shape \(1, 3, {hw[0]}, {hw[1]}\) has no pixels; expected H >= 1 and W >= 1"
    with pytest.raises(FogsimInputError, match=msg):
        fog(x, d)
    with pytest.raises(FogsimInputError, match=msg):
        fog.apply(x, d, {"beta_per_m": torch.tensor([0.02], dtype=torch.float64)})


# -- 7. the albumentations transform checks its parameters when it is built -------------------------
@pytest.mark.parametrize("kw, msg", [
    ({"angstrom_exponent": 50.0}, r"angstrom_exponent=50.0: expected a finite exponent in \[-4, 8\]"),
    ({"refine": "bogus"}, "refine='bogus': expected one of guided, dbf, none"),
    ({"refine": "dbf"}, "refine='dbf': needs DBF labels"),
    ({"airlight": "bogus"}, "airlight='bogus': expected 'auto', 'dcp' or R,G,B values in"),
    ({"airlight": 2.0}, r"airlight=2.0: expected values in \[0, 1\]"),
    ({"airlight": [0.5, 0.5]}, r"airlight=\[0.5, 0.5\]: expected one value or three"),
])
def test_albumentations_fog_refuses_bad_parameters_at_construction(kw, msg):
    pytest.importorskip("albumentations")
    from fogsim.integrations.albumentations import PhysicalFog as AF

    with pytest.raises(FogsimInputError, match=msg):
        AF(beta=0.02, depth_type="distance", p=1.0, **kw)


def test_albumentations_fog_accepts_valid_airlight_and_refine_specs():
    A = pytest.importorskip("albumentations")
    from fogsim.integrations.albumentations import PhysicalFog as AF

    img = np.random.default_rng(0).integers(0, 200, (16, 24, 3), dtype=np.uint8)
    d = np.full((16, 24), 50.0, np.float32)
    for kw in ({"airlight": "dcp"}, {"airlight": "0.5,0.6,0.7"}, {"airlight": 0.8},
               {"refine": "guided", "angstrom_exponent": -3.0}, {"refine": "none"}):
        t = AF(beta=0.02, depth_type="distance", p=1.0, **kw)
        out = A.Compose([t], additional_targets={"depth": "mask"}, seed=0)(image=img, depth=d)
        assert out["image"].shape == img.shape and not np.array_equal(out["image"], img)


# -- 8. complex depth --------------------------------------------------------------------------------
def test_complex_depth_is_not_called_integer():
    fog = PhysicalFog(beta=0.02, depth_type="distance", airlight=0.9)
    d = torch.full((1, 1, 4, 5), 50.0).to(torch.complex64)
    with pytest.raises(FogsimInputError) as exc:
        fog(torch.rand(1, 3, 4, 5), d)
    assert str(exc.value) == "depth: dtype torch.complex64; expected float metres"


# -- 9. the albumentations example triggers none of fogsim's own warnings ---------------------------
def test_albumentations_example_registers_its_depth_target(tmp_path):
    pytest.importorskip("albumentations")
    example = Path(__file__).resolve().parents[2] / "examples" / "albumentations_depth.py"
    proc = subprocess.run([sys.executable, "-W", "always", str(example)], capture_output=True,
                          text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "YAML sampler: MOR" in proc.stdout
    assert "not a registered target" not in proc.stderr
