"""fogsim.torch.PhysicalFog agrees with the numpy pipeline; gradients, seeding, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from fogsim.augment import Curriculum, DiscreteBeta, FixedBeta, LogUniformBeta, UniformMOR  # noqa: E402
from fogsim.camera.geometry import z_depth_to_distance  # noqa: E402
from fogsim.camera.intrinsics import Intrinsics  # noqa: E402
from fogsim.errors import FogsimInputError  # noqa: E402
from fogsim.image import compose_fog, estimate_airlight_reference, fog_image  # noqa: E402
from fogsim.physics import Fog  # noqa: E402
from fogsim.torch import PhysicalFog, params_to_records  # noqa: E402
from fogsim.torch import functional as TF  # noqa: E402

K = Intrinsics(fx=70.0, fy=72.5, cx=40.3, cy=27.9)


def _scene(b=3, h=56, w=83, seed=0):
    """Textured images with a saturated sky band (many dark-channel ties) and sky depth = inf."""
    rng = np.random.default_rng(seed)
    img = (rng.random((b, h, w, 3)) * 255).astype(np.uint8)
    img[:, : h // 5] = rng.integers(240, 256, (b, h // 5, w, 3))
    img[0, : h // 6] = 255
    depth = rng.uniform(3.0, 450.0, (b, h, w))
    depth[:, : h // 6] = np.inf
    return img, depth


def _t(img):
    return torch.from_numpy(np.ascontiguousarray(img)).permute(0, 3, 1, 2).contiguous()


def _np(x):
    return x.permute(0, 2, 3, 1).numpy()


@pytest.mark.parametrize("mode", ["reference", "physical"])
@pytest.mark.parametrize("cdt", [torch.float32, torch.float64])
def test_uint8_agrees_with_numpy_fog_image(mode, cdt):
    img, depth = _scene()
    betas = [0.005, 0.01, 0.02]
    fog = PhysicalFog(mode=mode, intrinsics=K, compute_dtype=cdt, airlight_backend="torch")
    out, used = fog(_t(img), torch.from_numpy(depth)[:, None],
                    params={"beta_per_m": torch.tensor(betas, dtype=torch.float64)})
    assert out.dtype == torch.uint8
    for i, beta in enumerate(betas):
        ref = fog_image(img[i], depth[i], beta=beta, intrinsics=K, mode=mode, refine="none")
        diff = np.abs(_np(out)[i].astype(int) - ref.foggy.astype(int))
        assert diff.max() <= 1  # within 1/255
        if cdt == torch.float64:
            assert (diff == 0).mean() > 0.999
        assert np.array_equal(used["airlight"][i].numpy(), ref.airlight.value)
        assert tuple(used["airlight_rc"][i].tolist()) == (ref.airlight.row, ref.airlight.col)


@pytest.mark.parametrize("mode", ["reference", "physical"])
def test_float32_agrees_with_numpy_within_1e5(mode):
    img, depth = _scene(seed=1)
    imgf = (img.astype(np.float32) / 255.0)
    beta = torch.tensor([0.004, 0.012, 0.03], dtype=torch.float64)
    fog = PhysicalFog(mode=mode, depth_type="z", intrinsics=K)
    out, used = fog(_t(imgf), torch.from_numpy(depth.astype(np.float32))[:, None],
                    params={"beta_per_m": beta})
    assert out.dtype == torch.float32
    conv = "reference" if mode == "reference" else "physical"
    for i in range(3):
        est = estimate_airlight_reference(imgf[i])
        assert np.allclose(used["airlight"][i].numpy(), est.value, atol=0, rtol=0)
        t = np.exp(-float(beta[i]) * z_depth_to_distance(depth[i].astype(np.float32), K, conv))
        ref = compose_fog(imgf[i], t, est.value, mode=mode, output="float")
        assert np.abs(_np(out)[i] - ref).max() < 1e-5


@pytest.mark.parametrize("dtype", ["uint8", "float32", "float64"])
@pytest.mark.parametrize("hw", [(37, 61), (64, 48), (33, 31)])
def test_batched_airlight_is_the_reference_pixel(dtype, hw):
    h, w = hw
    rng = np.random.default_rng(h * w)
    img = rng.integers(0, 256, (4, h, w, 3)).astype(np.uint8)
    img[:, :8] = 255  # ties at value 1.0: the column-major stable order decides
    img[1, :8, ::3] = [235, 255, 247]
    img[2] = 128  # a constant image: every pixel ties
    arr = img if dtype == "uint8" else (img / 255.0).astype(dtype)
    for backend in ("torch", "numpy"):
        L, rc = TF.estimate_airlight_reference(_t(arr), backend=backend)
        for i in range(4):
            ref = estimate_airlight_reference(arr[i])
            assert np.array_equal(L[i].numpy(), ref.value)
            assert tuple(rc[i].tolist()) == (ref.row, ref.col)


def test_dark_channel_matches_numpy():
    from fogsim.image import dark_channel

    img, _ = _scene(b=2, seed=3)
    dc = TF.dark_channel(_t(img))
    for i in range(2):
        assert np.array_equal(dc[i].numpy(), dark_channel(img[i]))


def test_per_channel_extinction_matches_numpy_fog():
    img, depth = _scene(b=1, seed=4)
    fog_np = Fog.from_beta(0.01, angstrom_exponent=1.0)
    ref = fog_image(img[0], depth[0], fog=fog_np, intrinsics=K, mode="physical")
    fog = PhysicalFog(mode="physical", intrinsics=K, angstrom_exponent=1.0, compute_dtype=torch.float64)
    out, used = fog(_t(img), torch.from_numpy(depth)[:, None],
                    params={"beta_per_m": torch.tensor([0.01], dtype=torch.float64)})
    assert used["beta_rgb_per_m"].shape == (1, 3)
    assert np.allclose(used["beta_rgb_per_m"][0].numpy(), fog_np.sigma_t_rgb())
    assert np.abs(_np(out)[0].astype(int) - ref.foggy.astype(int)).max() <= 1


@pytest.mark.parametrize("mode", ["reference", "physical"])
def test_gradient_wrt_beta_matches_finite_differences(mode):
    img, depth = _scene(b=2, h=12, w=15, seed=5)
    images = _t(img).to(torch.float64) / 255.0
    d = torch.from_numpy(depth)[:, None]
    fog = PhysicalFog(mode=mode, intrinsics=K, airlight=[0.9, 0.92, 0.95])
    beta = torch.tensor([0.01, 0.02], dtype=torch.float64, requires_grad=True)

    def f(b):
        return fog.apply(images, d, {"beta_per_m": b})[0]

    assert torch.autograd.gradcheck(f, (beta,), eps=1e-7, atol=1e-6)
    out = f(beta).sum()
    (g,) = torch.autograd.grad(out, beta)
    assert torch.isfinite(g).all() and (g != 0).all()  # sky pixels give no NaN
    h = 1e-6
    for i in range(2):
        e = torch.zeros(2, dtype=torch.float64)
        e[i] = h
        fd = (f(beta.detach() + e).sum() - f(beta.detach() - e).sum()) / (2 * h)
        assert float(g[i]) == pytest.approx(float(fd), rel=1e-5)


def test_gradient_wrt_given_airlight():
    img, depth = _scene(b=1, h=10, w=12, seed=6)
    images = _t(img).to(torch.float64) / 255.0
    L = torch.tensor([[0.8, 0.85, 0.9]], dtype=torch.float64, requires_grad=True)
    fog = PhysicalFog(mode="physical", intrinsics=K)
    assert torch.autograd.gradcheck(
        lambda a: fog.apply(images, torch.from_numpy(depth)[:, None],
                            {"beta_per_m": torch.tensor([0.02], dtype=torch.float64),
                             "airlight": a})[0], (L,))


def test_seeded_runs_are_reproducible_and_params_are_the_applied_ones():
    img, depth = _scene(b=6, seed=7)
    images, d = _t(img), torch.from_numpy(depth)[:, None]
    fog = PhysicalFog(UniformMOR(150.0, 600.0), mode="physical", intrinsics=K, p=0.7)
    a, pa = fog(images, d, generator=torch.Generator().manual_seed(123))
    b, pb = fog(images, d, generator=torch.Generator().manual_seed(123))
    c, pc = fog(images, d, generator=torch.Generator().manual_seed(124))
    assert torch.equal(a, b) and torch.equal(pa["beta_per_m"], pb["beta_per_m"])
    assert not torch.equal(pa["beta_per_m"], pc["beta_per_m"])
    assert fog.last_params is pc
    # re-applying the returned parameters gives the same image; they are what numpy applies
    again, _ = fog.apply(images, d, pa)
    assert torch.equal(again, a)
    for i in range(6):
        beta = float(pa["beta_per_m"][i])
        if not bool(pa["applied"][i]):
            assert beta == 0.0 and math.isinf(float(pa["mor_m"][i]))
            assert torch.equal(a[i], images[i])
            continue
        assert 150.0 <= float(pa["mor_m"][i]) <= 600.0
        assert float(pa["mor_m"][i]) == pytest.approx(math.log(20) / beta)
        ref = fog_image(img[i], depth[i], beta=beta, intrinsics=K, mode="physical")
        assert np.abs(_np(a)[i].astype(int) - ref.foggy.astype(int)).max() <= 1
    recs = params_to_records(pa)
    assert len(recs) == 6 and set(recs[0]) >= {"beta_per_m", "mor_m", "airlight", "applied"}


def test_generate_parameters_distributions():
    g = torch.Generator().manual_seed(0)
    n = 4000
    p = PhysicalFog(LogUniformBeta(0.002, 0.05)).generate_parameters((n,), g)
    lb = torch.log(p["beta_per_m"])
    assert lb.min() >= math.log(0.002) and lb.max() <= math.log(0.05)
    assert float(lb.mean()) == pytest.approx((math.log(0.002) + math.log(0.05)) / 2, abs=0.05)
    p = PhysicalFog("foggy_cityscapes").generate_parameters(n, g)
    vals, counts = torch.unique(p["beta_per_m"], return_counts=True)
    assert vals.tolist() == [0.005, 0.01, 0.02] and counts.min() > n / 3 - 150
    p = PhysicalFog(UniformMOR(100.0, 300.0)).generate_parameters(n, g)
    assert float(p["mor_m"].mean()) == pytest.approx(200.0, rel=0.03)
    assert torch.all(PhysicalFog(0.01).generate_parameters(3, g)["beta_per_m"] == 0.01)
    # same uniforms as a numpy draw of the same quantile function
    d = DiscreteBeta([0.005, 0.02], weights=[3, 1])
    u = torch.rand(n, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    assert np.array_equal(d.quantile_beta(u).numpy(), d.quantile_beta(u.numpy()))


def test_curriculum_drives_the_module_and_stage_changes():
    cur = Curriculum([FixedBeta(0.005), FixedBeta(0.01), FixedBeta(0.02)], milestones=[2, 4])
    fog = PhysicalFog(cur, depth_type="distance", airlight=1.0)
    g = torch.Generator().manual_seed(0)
    seen = []
    for epoch in range(6):
        cur.set_epoch(epoch)
        seen.append(float(fog.generate_parameters(2, g)["beta_per_m"][0]))
    assert seen == [0.005, 0.005, 0.01, 0.01, 0.02, 0.02]


def test_reference_mode_given_distance_and_uint8_rounding_half_away():
    # t = 0.5 exactly and R = 0, L = 1: 255 * 0.5 = 127.5 rounds away from zero to 128
    img = torch.zeros((1, 3, 2, 2), dtype=torch.uint8)
    d = torch.full((1, 1, 2, 2), math.log(2.0) / 0.01, dtype=torch.float64)
    fog = PhysicalFog(mode="reference", depth_type="distance", airlight=1.0, compute_dtype=torch.float64)
    out, _ = fog(img, d, params={"beta_per_m": torch.tensor([0.01], dtype=torch.float64)})
    assert out.unique().tolist() == [128]
    assert TF.to_uint8(torch.tensor([0.5 / 255, 1.5 / 255, 2.5 / 255, 1.2, -0.1])).tolist() == [1, 2, 3, 255, 0]


def test_linear_u8_encoding_is_the_nearest_srgb_code():
    from fogsim.physics.color import linear_to_srgb

    v = torch.linspace(-0.01, 1.01, 200_001, dtype=torch.float64)
    ours = TF.linear_to_srgb_u8(v).numpy().astype(int)
    ref = np.floor(np.clip(linear_to_srgb(v.numpy()) * 255.0, 0, 255) + 0.5).astype(int)
    assert np.abs(ours - ref).max() <= 1 and (ours == ref).mean() > 0.9999


def test_zero_beta_and_sky():
    img, depth = _scene(b=2, seed=8)
    images, d = _t(img), torch.from_numpy(depth)[:, None]
    fog = PhysicalFog(mode="physical", intrinsics=K, airlight=[1.0, 1.0, 1.0])
    out, _ = fog(images, d, params={"beta_per_m": torch.tensor([0.0, 0.02], dtype=torch.float64)})
    assert torch.equal(out[0], images[0])  # beta = 0: identity, also at the sky
    assert (out[1][:, : 56 // 6] == 255).all()  # sky at beta > 0: pure airlight


# -- bad input --------------------------------------------------------------------------------
@pytest.fixture
def batch():
    img, depth = _scene(b=2, seed=9)
    return _t(img), torch.from_numpy(depth)[:, None]


def _raises(match, fn):
    with pytest.raises(FogsimInputError, match=match) as ei:
        fn()
    assert "\n" not in str(ei.value)


def test_bad_input_errors(batch):
    images, d = batch
    fog = PhysicalFog(intrinsics=K)
    _raises("depth: missing", lambda: fog(images))
    _raises("depth: missing", lambda: fog(images, None))
    _raises("does not match the images", lambda: fog(images, d[:, :, :-1]))
    _raises("does not match the images", lambda: fog(images, d[:1]))
    _raises("images: expected shape", lambda: fog(images[:, :2], d))
    _raises("integer dtype", lambda: fog(images, d.to(torch.int32)))
    _raises("normalised or inverse depth", lambda: fog(images, d / d[torch.isfinite(d)].max() * 0.9))
    _raises("NaN", lambda: PhysicalFog(intrinsics=K, invalid="error")(images, torch.where(d > 400, torch.nan, d)))
    _raises("negative", lambda: fog(images, -d))
    _raises("intrinsics", lambda: PhysicalFog()(images, d))
    _raises("images: float values", lambda: fog(images.double(), d))
    _raises("beta_per_m", lambda: fog.apply(images, d, {}))
    _raises("beta_per_m.*shape", lambda: fog.apply(images, d, {"beta_per_m": torch.ones(3)}))
    _raises("airlight: shape", lambda: PhysicalFog(intrinsics=K, airlight=[1, 1])(images, d))
    _raises("airlight: expected values", lambda: PhysicalFog(intrinsics=K, airlight=2.0)(images, d))
    _raises("mode=", lambda: PhysicalFog(mode="srgb"))
    _raises("depth_type=", lambda: PhysicalFog(depth_type="disparity"))
    _raises("p=", lambda: PhysicalFog(p=1.5))
    _raises("generator=", lambda: fog(images, d, generator=np.random.default_rng(0)))
    _raises("intrinsics: tensor of shape", lambda: fog(images, d, intrinsics=torch.ones(3)))


def test_wrong_device_mixes_are_clear_errors(batch):
    images, d = batch
    fog = PhysicalFog(intrinsics=K)
    meta = torch.device("meta")
    _raises("depth: on meta", lambda: fog(images, d.to(meta)))
    _raises(r"params\['beta_per_m'\]: on meta",
            lambda: fog.apply(images, d, {"beta_per_m": torch.ones(2, device=meta)}))
    _raises("airlight: on meta", lambda: fog.apply(
        images, d, {"beta_per_m": torch.ones(2) * 0.01, "airlight": torch.ones(2, 3, device=meta)}))
    _raises("intrinsics: on meta", lambda: fog(images, d, intrinsics=torch.ones(4, device=meta)))


def test_check_values_off_skips_value_checks(batch):
    images, d = batch
    fog = PhysicalFog(depth_type="distance", airlight=1.0, check_values=False)
    out, _ = fog(images, d / 1000.0)  # kilometres: accepted when asked to
    assert out.shape == images.shape


def test_check_values_off_is_the_same_on_the_fused_cpu_and_the_tensor_path():
    """A depth that requires grad takes the tensor path: with check_values=False the fused CPU
    path still filled NaN and 0 pixels (against the docs), the tensor path did not."""
    g = torch.Generator().manual_seed(0)
    x = torch.rand(1, 3, 8, 8, generator=g)
    d = torch.rand(1, 1, 8, 8, generator=g) * 100 + 5
    d[0, 0, 2, 2] = math.nan
    d[0, 0, 3, 3] = 0.0
    p = {"beta_per_m": torch.tensor([0.02], dtype=torch.float64)}
    fog = PhysicalFog(beta=0.02, depth_type="distance", check_values=False, airlight=0.8)
    fused, _ = fog(x, d, params=p)
    tensor, _ = fog(x, d.clone().requires_grad_(True), params=p)
    assert torch.isnan(fused[0, :, 2, 2]).all() and torch.isnan(tensor[0, :, 2, 2]).all()
    assert torch.equal(fused[0, :, 3, 3], x[0, :, 3, 3])  # 0 is 0 m: no fog
    keep = ~torch.isnan(tensor)
    torch.testing.assert_close(fused[keep], tensor.detach()[keep])
    mask = torch.ones(1, 1, 8, 8, dtype=torch.bool)
    mask[0, 0, 2, 2] = mask[0, 0, 3, 3] = False  # marked: filled on both paths
    a, _ = fog.apply(x, d, p, valid_mask=mask)
    b, _ = fog.apply(x, d.clone().requires_grad_(True), p, valid_mask=mask)
    assert not torch.isnan(a).any()
    torch.testing.assert_close(a, b.detach())


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_cuda_matches_cpu():
    img, depth = _scene(b=3, seed=10)
    images, d = _t(img), torch.from_numpy(depth)[:, None]
    for mode in ("reference", "physical"):
        fog = PhysicalFog(UniformMOR(100, 500), mode=mode, intrinsics=K)
        params = fog.generate_parameters(3, torch.Generator().manual_seed(0))
        cpu, pc = fog.apply(images, d, params)
        gpu, pg = fog.apply(images.cuda(), d.cuda(), {k: v.cuda() for k, v in params.items()})
        assert (cpu.int() - gpu.cpu().int()).abs().max() <= 1
        assert torch.equal(pc["airlight_rc"], pg["airlight_rc"].cpu())
        g = torch.Generator(device="cuda").manual_seed(0)
        out, p = fog(images.cuda(), d.cuda(), generator=g)
        assert out.device.type == "cuda" and p["beta_per_m"].device.type == "cuda"


def test_params_record_the_mor_whatever_the_samplers_contrast():
    # a sampler at 2 % contrast logged its 2 % visual range as "mor_m" (30 % above the MOR)
    from fogsim.augment import FixedMOR
    from fogsim.physics import Fog
    from fogsim.torch import PhysicalFog, params_to_records

    img, dist = torch.full((1, 3, 4, 5), 100, dtype=torch.uint8), torch.full((1, 1, 4, 5), 50.0)
    for contrast in (0.02, 0.05):
        pf = PhysicalFog(FixedMOR(150.0, contrast=contrast), depth_type="distance", airlight=1.0)
        _, p = pf(img, dist, generator=torch.Generator().manual_seed(0))
        rec = params_to_records(p)[0]
        fog = Fog.from_mor(150.0, contrast=contrast)
        assert rec["beta_per_m"] == pytest.approx(fog.sigma_t_per_m, rel=1e-12)
        assert rec["mor_m"] == pytest.approx(fog.mor_m, rel=1e-12)
        if contrast == 0.05:
            assert "visibility_m" not in rec
        else:
            assert rec["visibility_m"] == pytest.approx(150.0, rel=1e-12) and rec["mor_m"] < 120
