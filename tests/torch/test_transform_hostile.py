"""Hostile inputs to fogsim.torch.PhysicalFog: parameters, intrinsics, window, dtypes, batch size."""

import math
import time

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from fogsim.errors import FogsimInputError  # noqa: E402
from fogsim.torch import PhysicalFog  # noqa: E402
from fogsim.torch import functional as TF  # noqa: E402

B, H, W = 2, 8, 12


@pytest.fixture
def batch():
    g = torch.Generator().manual_seed(0)
    img = torch.randint(0, 256, (B, 3, H, W), dtype=torch.uint8, generator=g)
    dep = torch.rand(B, 1, H, W, generator=g) * 100 + 5
    return img, dep


def _one_line(exc_info, *words):
    msg = str(exc_info.value)
    assert "\n" not in msg, msg
    for w in words:
        assert w in msg, msg


def _device_path(monkeypatch, fog):
    # the non-CPU code path on CPU tensors (as test_invalid_sync_speed does)
    monkeypatch.setattr(fog, "_cpu_fast_path", lambda *a: False)
    monkeypatch.setattr(fog, "_fill", lambda dep, inv: TF.fill_nearest(dep, inv))


@pytest.mark.parametrize("device_path", [False, True])
@pytest.mark.parametrize("bad", [-0.1, math.nan, math.inf])
@pytest.mark.parametrize("as_tensor", [True, False])
@pytest.mark.parametrize("floats", [False, True])
def test_apply_refuses_bad_beta(monkeypatch, batch, device_path, bad, as_tensor, floats):
    img, dep = batch
    x = img.float() / 255 if floats else img
    fog = PhysicalFog(depth_type="distance", airlight=0.8)
    if device_path:
        _device_path(monkeypatch, fog)
    beta = torch.tensor([0.01, bad], dtype=torch.float64) if as_tensor else [0.01, bad]
    with pytest.raises(FogsimInputError) as e:
        fog.apply(x, dep, {"beta_per_m": beta})
    _one_line(e, "params['beta_per_m']")


@pytest.mark.parametrize("device_path", [False, True])
@pytest.mark.parametrize("bad", [-0.1, 1.5, math.nan, math.inf])
def test_apply_refuses_bad_params_airlight(monkeypatch, batch, device_path, bad):
    img, dep = batch
    fog = PhysicalFog(depth_type="distance")
    if device_path:
        _device_path(monkeypatch, fog)
    air = torch.full((B, 3), 0.8, dtype=torch.float64)
    air[1, 2] = bad
    with pytest.raises(FogsimInputError) as e:
        fog.apply(img, dep, {"beta_per_m": torch.full((B,), 0.01), "airlight": air})
    _one_line(e, "params['airlight']", "[0, 1]")


def test_good_params_still_apply(batch):
    img, dep = batch
    out, used = PhysicalFog(depth_type="distance", airlight=0.8).apply(
        img, dep, {"beta_per_m": [0.0, 0.02]})
    assert torch.equal(out[0], img[0]) and not torch.equal(out[1], img[1])


@pytest.mark.parametrize("k", [[0.0, 0.0, 6.0, 4.0], [-10.0, -10.0, 6.0, 4.0], [math.nan, 10.0, 6.0, 4.0],
                               [10.0, 10.0, math.inf, 4.0]])
def test_tensor_intrinsics_are_validated_at_construction(k):
    with pytest.raises(FogsimInputError) as e:
        PhysicalFog(intrinsics=torch.tensor(k), beta=0.02, airlight=0.8)
    _one_line(e, "intrinsics")


@pytest.mark.parametrize("device_path", [False, True])
@pytest.mark.parametrize("k", [[0.0, 0.0, 6.0, 4.0], [-10.0, -10.0, 6.0, 4.0], [math.nan, 10.0, 6.0, 4.0]])
def test_tensor_intrinsics_are_validated_per_call(monkeypatch, batch, device_path, k):
    img, dep = batch
    fog = PhysicalFog(beta=0.02, airlight=0.8)
    if device_path:
        _device_path(monkeypatch, fog)
    kk = torch.tensor([[10.0, 10.0, 6.0, 4.0], k])
    with pytest.raises(FogsimInputError) as e:
        fog(img, dep, intrinsics=kk)
    _one_line(e, "intrinsics")
    with pytest.raises(FogsimInputError):
        TF.intrinsics_tensor(kk, B, kk.device)


def test_good_tensor_intrinsics_equal_intrinsics_objects(batch):
    from fogsim.camera.intrinsics import Intrinsics

    img, dep = batch
    a, _ = PhysicalFog(beta=0.02, airlight=0.8, intrinsics=torch.tensor([10.0, 11.0, 6.0, 4.0]))(img, dep)
    b, _ = PhysicalFog(beta=0.02, airlight=0.8, intrinsics=Intrinsics(10.0, 11.0, 6.0, 4.0))(img, dep)
    assert torch.equal(a, b)


@pytest.mark.parametrize("window", [0, -1, 2, 2.5, True, "15", None])
def test_window_must_be_an_odd_positive_int(window):
    with pytest.raises(FogsimInputError) as e:
        PhysicalFog(window=window, depth_type="distance")
    _one_line(e, "window=")


def test_window_larger_than_the_image_is_clamped_exactly(batch):
    from fogsim.image.airlight import estimate_airlight_reference_chw
    from fogsim.torch._cpu_kernels import estimate_airlight_reference_float_chw

    img, dep = batch
    full = 2 * max(H, W) - 1
    # the clamp is exact: a window of 2 max(H, W) - 1 already sees the whole image from everywhere
    for x in (img, img.float() / 255):
        a = TF.estimate_airlight_reference(x, full, backend="torch")
        b = TF.estimate_airlight_reference(x, 4 * full + 1, backend="torch")
        assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])
    for i in range(B):
        u = estimate_airlight_reference_chw(img[i].numpy(), full)
        v = estimate_airlight_reference_chw(img[i].numpy(), 4 * full + 1)
        assert (u.row, u.col) == (v.row, v.col)
        f = img[i].float().numpy() / 255
        u, v = estimate_airlight_reference_float_chw(f, full), estimate_airlight_reference_float_chw(f, 4 * full + 1)
        assert (u.row, u.col) == (v.row, v.col)
    ref, p_ref = PhysicalFog(window=full, depth_type="distance", beta=0.02)(img, dep)
    t = time.perf_counter()
    out, p = PhysicalFog(window=10 ** 6 + 1, depth_type="distance", beta=0.02)(img, dep)
    assert time.perf_counter() - t < 2.0  # was minutes
    assert torch.equal(out, ref) and torch.equal(p["airlight_rc"], p_ref["airlight_rc"])


@pytest.mark.parametrize("dtype", [torch.bfloat16, torch.float16])
def test_half_precision_images_are_fogged_in_float32(batch, dtype):
    img, dep = batch
    x = (img.float() / 255).to(dtype)
    fog = PhysicalFog(depth_type="distance", beta=0.02)
    out, _ = fog(x, dep)
    ref, _ = fog(x.float(), dep)
    assert out.dtype == dtype
    assert torch.equal(out, ref.to(dtype))
    out2, _ = fog(x, dep.to(dtype))  # half depth too
    assert out2.dtype == dtype
    xg = x.clone().requires_grad_()
    fog(xg, dep)[0].float().sum().backward()
    assert xg.grad is not None and xg.grad.dtype == dtype


def test_empty_batch_is_a_clear_error(batch):
    img, dep = batch
    fog = PhysicalFog(depth_type="distance", beta=0.02)
    with pytest.raises(FogsimInputError) as e:
        fog.apply(img[:0], dep[:0], {"beta_per_m": torch.zeros(0)})
    _one_line(e, "images: empty batch")


def test_non_finite_float_images_say_so(batch):
    img, dep = batch
    fog = PhysicalFog(depth_type="distance", beta=0.02)
    with pytest.raises(FogsimInputError) as e:
        fog(torch.full((B, 3, H, W), math.nan), dep)
    _one_line(e, "no finite value")
    x = img.float() / 255
    x[0, 0, 0, 0] = math.nan
    with pytest.raises(FogsimInputError) as e:
        fog(x, dep)
    _one_line(e, "1 NaN or inf")


@pytest.mark.parametrize("p", [True, "0.5", 1.5, math.nan])
def test_bad_p_is_refused(p):
    with pytest.raises(FogsimInputError) as e:
        PhysicalFog(p=p)
    _one_line(e, "p=")


def test_given_airlight_is_checked_at_construction():
    for bad in (255, math.nan, [0.5, 0.5, math.inf], "0.5x"):
        with pytest.raises(FogsimInputError) as e:
            PhysicalFog(airlight=bad, depth_type="distance")
        _one_line(e, "airlight")
    np.testing.assert_equal(PhysicalFog(airlight=[0.1, 0.2, 0.3], depth_type="distance").airlight,
                            [0.1, 0.2, 0.3])


@pytest.mark.parametrize("q", [100.0, 1e4, -5.0])
def test_angstrom_exponent_has_the_range_of_fog(q):
    from fogsim.torch import PhysicalFog

    with pytest.raises(FogsimInputError, match="angstrom_exponent"):
        PhysicalFog(angstrom_exponent=q)
