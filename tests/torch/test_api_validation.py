"""API validation of fogsim.torch.PhysicalFog: bad arguments give one FogsimInputError naming them."""

from __future__ import annotations

import math

import pytest

torch = pytest.importorskip("torch")

from fogsim.errors import FogsimInputError  # noqa: E402
from fogsim.torch import PhysicalFog  # noqa: E402


def _fog() -> PhysicalFog:
    return PhysicalFog(beta=0.02, depth_type="distance", airlight=0.8)


@pytest.mark.parametrize("batch_shape", [2.5, (), torch.tensor(2), "2", True, 0, (0, 3, 4, 4)])
def test_generate_parameters_refuses_bad_batch_shape(batch_shape):
    with pytest.raises(FogsimInputError, match="batch_shape"):
        _fog().generate_parameters(batch_shape, torch.Generator().manual_seed(0))


@pytest.mark.parametrize("batch_shape", [2, (2,), torch.Size([2, 3, 4, 4]), [2, 3]])
def test_generate_parameters_accepts_ints_and_shapes(batch_shape):
    p = _fog().generate_parameters(batch_shape, torch.Generator().manual_seed(0))
    assert p["beta_per_m"].shape == (2,)


def test_forward_zero_dim_images_names_images():
    with pytest.raises(FogsimInputError, match=r"images: expected shape \(B, 3, H, W\)"):
        _fog()(torch.tensor(0.5), torch.full((1, 1, 4, 4), 10.0))


def test_forward_empty_batch_names_images_not_batch_shape():
    with pytest.raises(FogsimInputError, match="images: empty batch"):
        _fog()(torch.rand(0, 3, 4, 4), torch.full((0, 1, 4, 4), 10.0))


def test_apply_beta_none_is_reported_as_none_not_nan():
    with pytest.raises(FogsimInputError, match=r"params\['beta_per_m'\]: None"):
        _fog().apply(torch.rand(2, 3, 4, 4), torch.full((2, 1, 4, 4), 10.0), {"beta_per_m": None})


def test_apply_refuses_bool_beta():
    # True would silently be 1 1/m (dense fog)
    with pytest.raises(FogsimInputError, match=r"params\['beta_per_m'\]: torch.bool"):
        _fog().apply(torch.rand(2, 3, 4, 4), torch.full((2, 1, 4, 4), 10.0),
                     {"beta_per_m": torch.tensor([True, False])})


def test_forward_same_seed_same_output_after_reorder():
    fog = PhysicalFog(mor_range=(100, 500), p=0.5, depth_type="distance", airlight=0.8)
    img, dep = torch.rand(3, 3, 4, 4), torch.full((3, 1, 4, 4), 30.0)
    a, pa = fog(img, dep, generator=torch.Generator().manual_seed(1))
    b, pb = fog(img, dep, generator=torch.Generator().manual_seed(1))
    assert torch.equal(a, b) and torch.equal(pa["beta_per_m"], pb["beta_per_m"])


def test_apply_refuses_complex_beta():
    with pytest.raises(FogsimInputError, match=r"params\['beta_per_m'\]: torch.complex64"):
        _fog().apply(torch.rand(2, 3, 4, 4), torch.full((2, 1, 4, 4), 10.0),
                     {"beta_per_m": torch.tensor([0.01, 0.02], dtype=torch.complex64)})


def test_apply_params_not_a_dict_is_named():
    with pytest.raises(FogsimInputError, match="params: expected a dict"):
        _fog().apply(torch.rand(2, 3, 4, 4), torch.full((2, 1, 4, 4), 10.0), [0.01, 0.01])


def test_bool_intrinsics_tensor_refused_per_call():
    # cast to float64 first, True read as fx = fy = 1 px
    from fogsim.camera import Intrinsics

    fog = PhysicalFog(beta=0.02, intrinsics=Intrinsics(20.0, 21.0, 15.5, 7.5), airlight=0.8)
    with pytest.raises(FogsimInputError, match="intrinsics: tensor of dtype torch.bool"):
        fog(torch.rand(2, 3, 4, 4), torch.full((2, 1, 4, 4), 10.0),
            intrinsics=torch.ones(4, dtype=torch.bool))


@pytest.mark.parametrize("bad", ["nan", "zero"])
def test_depth_gradient_survives_the_nearest_fill(bad):
    # the host-side fill of unknown pixels used to detach the whole depth: output without grad_fn
    fog = PhysicalFog(beta=0.02, depth_type="distance", airlight=0.8)
    depth = torch.full((1, 1, 4, 5), 30.0, dtype=torch.float64, requires_grad=True)
    d = depth.clone()
    with torch.no_grad():
        d[0, 0, 1, 2] = math.nan if bad == "nan" else 0.0
    out, _ = fog(torch.rand(1, 3, 4, 5, dtype=torch.float64), d)
    out.sum().backward()
    g = depth.grad
    assert g is not None and torch.isfinite(g).all()
    assert g[0, 0, 1, 2] == 0 and (g[0, 0, 0] != 0).all()


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16])
def test_capture_half_precision_runs_in_float32_and_casts_back(dtype):
    # was a NotImplementedError ("Unsupported dtype Half") deep in the FFT glare
    from fogsim.camera.camera_model import camera_preset
    from fogsim.torch.capture import capture_torch

    rad = torch.rand(1, 3, 8, 8)
    out = capture_torch(rad.to(dtype), camera_preset("phone"), torch.Generator().manual_seed(0),
                        luminance_scale_cd_m2=3000.0)
    ref = capture_torch(rad.to(dtype).float(), camera_preset("phone"),
                        torch.Generator().manual_seed(0), luminance_scale_cd_m2=3000.0)
    assert out["srgb"].dtype == dtype and out["exposure_s"].dtype == torch.float64
    assert torch.equal(out["srgb"], ref["srgb"].to(dtype))


def test_capture_luminance_scale_per_image_tensor_is_named():
    from fogsim.camera.camera_model import camera_preset
    from fogsim.torch.capture import capture_torch

    with pytest.raises(FogsimInputError, match="luminance_scale_cd_m2"):
        capture_torch(torch.rand(2, 3, 8, 8), camera_preset("ideal"), torch.Generator().manual_seed(0),
                      luminance_scale_cd_m2=torch.tensor([3000.0, 100.0]))
    out = capture_torch(torch.rand(2, 3, 8, 8), camera_preset("ideal"), torch.Generator().manual_seed(0),
                        luminance_scale_cd_m2=torch.tensor(3000.0))  # one value: still accepted
    assert out["srgb"].shape == (2, 3, 8, 8)
