"""fogsim.torch.PhysicalFog: unknown depth (NaN, 0, valid_mask) as the numpy API handles it, one
host synchronisation per call, and the CPU float fast path against the differentiable path."""

from __future__ import annotations

import contextlib

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from fogsim.camera.intrinsics import Intrinsics  # noqa: E402
from fogsim.errors import FogsimInputError  # noqa: E402
from fogsim.image import fog_image  # noqa: E402
from fogsim.torch import PhysicalFog  # noqa: E402
from fogsim.torch import functional as TF  # noqa: E402

K = Intrinsics(fx=70.0, fy=72.5, cx=40.3, cy=27.9)


def _scene(b=3, h=40, w=64, seed=0):
    rng = np.random.default_rng(seed)
    img = (rng.random((b, h, w, 3)) * 200 + 30).astype(np.uint8)
    img[:, : h // 6] = 250
    depth = rng.uniform(3.0, 450.0, (b, h, w))
    depth[:, : h // 8] = np.inf
    return img, depth


def _t(img):
    return torch.from_numpy(np.ascontiguousarray(img)).permute(0, 3, 1, 2).contiguous()


def _np(x):
    return x.permute(0, 2, 3, 1).numpy()


BETAS = torch.tensor([0.01, 0.02, 0.03], dtype=torch.float64)


@pytest.mark.parametrize("mode", ["physical", "reference"])
@pytest.mark.parametrize("depth_type", ["z", "distance"])
def test_one_nan_pixel_does_not_reject_the_batch_it_is_filled_as_numpy_does(mode, depth_type):
    img, depth = _scene()
    depth[1, 20, 30] = np.nan
    depth[2, 25:30, 5:9] = np.nan
    fog = PhysicalFog(mode=mode, intrinsics=K, depth_type=depth_type, compute_dtype=torch.float64)
    out, _ = fog(_t(img), torch.from_numpy(depth)[:, None], params={"beta_per_m": BETAS})
    kw = "depth_m" if depth_type == "z" else "distance_m"
    for i in range(3):
        ref = fog_image(img[i], beta=float(BETAS[i]), intrinsics=K, mode=mode, refine="none",
                        **{kw: depth[i]})
        assert np.abs(_np(out)[i].astype(int) - ref.foggy.astype(int)).max() <= 1
    with pytest.raises(FogsimInputError, match=r"6 unknown|21 unknown"):
        PhysicalFog(mode=mode, intrinsics=K, depth_type=depth_type, invalid="error")(
            _t(img), torch.from_numpy(depth)[:, None], params={"beta_per_m": BETAS})


@pytest.mark.parametrize("path", ["uint8", "float", "autograd"])
def test_sparse_zero_depth_is_filled_not_zero_metres(path):
    img, depth = _scene(seed=1)
    sparse = depth.copy()
    keep = np.random.default_rng(2).random(sparse.shape) < 0.3  # LiDAR-projected: 30 % of pixels
    sparse[~keep] = 0.0
    images = _t(img) if path == "uint8" else _t(img).double() / 255.0
    beta = BETAS.clone().requires_grad_(path == "autograd")
    fog = PhysicalFog(mode="physical", depth_type="distance", airlight=[0.9, 0.9, 0.9])
    out, _ = fog(images, torch.from_numpy(sparse)[:, None], params={"beta_per_m": beta})
    out = out.detach()
    for i in range(3):
        ref = fog_image(img[i], distance_m=np.where(sparse[i] == 0, np.nan, sparse[i]),
                        beta=float(BETAS[i]), airlight=0.9)
        got = _np(out)[i] if path == "uint8" else _np(out)[i] * 255.0
        assert np.abs(got - ref.foggy).max() <= 1.0
    # every pixel is fogged (none is left clear as if it were 0 m away)
    assert (out != images.detach()).float().mean() > 0.9
    # the old reading on request: 0 m gets no fog
    fog0 = PhysicalFog(mode="physical", depth_type="distance", airlight=0.9, zero_is_invalid=False)
    out0, _ = fog0(images.detach(), torch.from_numpy(sparse)[:, None], params={"beta_per_m": BETAS})
    m = torch.from_numpy(~keep)[:, None].expand_as(out0)
    assert torch.allclose(out0[m], images.detach()[m], rtol=0, atol=1e-6)


def test_valid_mask_marks_unknown_pixels():
    img, depth = _scene(seed=3)
    mask = np.ones(depth.shape, bool)
    mask[:, 20:30, 10:40] = False
    garbage = np.where(mask, depth, 1e-3)  # whatever the sensor wrote there
    fog = PhysicalFog(mode="physical", depth_type="distance", airlight=0.9)
    for cv in (True, False):
        fog.check_values = cv
        out, _ = fog(_t(img), torch.from_numpy(garbage)[:, None], params={"beta_per_m": BETAS},
                     valid_mask=torch.from_numpy(mask)[:, None])
        for i in range(3):
            ref = fog_image(img[i], distance_m=np.where(mask[i], depth[i], np.nan),
                            beta=float(BETAS[i]), airlight=0.9)
            assert np.abs(_np(out)[i].astype(int) - ref.foggy.astype(int)).max() <= 1
    fog.check_values = True
    with pytest.raises(FogsimInputError, match="valid_mask: shape"):
        fog(_t(img), torch.from_numpy(depth)[:, None], valid_mask=torch.ones(3, 1, 5, 5, dtype=torch.bool))
    with pytest.raises(FogsimInputError, match="no valid depth pixel"):
        fog(_t(img), torch.from_numpy(depth)[:, None], params={"beta_per_m": BETAS},
            valid_mask=torch.zeros(3, 1, 40, 64, dtype=torch.bool))


def test_device_fill_is_a_nearest_fill():
    from scipy import ndimage

    rng = np.random.default_rng(4)
    d = rng.uniform(3, 400, (2, 1, 50, 77))
    inv = rng.random(d.shape) < 0.85
    inv[1, 0, 10:40, 20:70] = True  # a large hole
    out = TF.fill_nearest(torch.from_numpy(d), torch.from_numpy(inv)).numpy()
    assert np.array_equal(out[~inv], d[~inv])
    for i in range(2):
        where = {v: (y, x) for (y, x), v in np.ndenumerate(d[i, 0])}
        edt = ndimage.distance_transform_edt(inv[i, 0])
        got = np.array([[np.hypot(*np.subtract(where[v], (y, x))) for x, v in enumerate(row)]
                        for y, row in enumerate(out[i, 0])])
        assert np.allclose(got, edt)  # each filled pixel took a nearest valid pixel's depth


# -- one host synchronisation -------------------------------------------------------------------
@contextlib.contextmanager
def count_host_reads():
    """Counts every way a tensor's value reaches Python: item, tolist, bool/float/int, numpy,
    cpu and to('cpu'). On a GPU each of them is a device synchronisation."""
    calls: list[str] = []
    names = ["item", "tolist", "__bool__", "__float__", "__int__", "__index__", "numpy", "cpu"]
    orig = {n: getattr(torch.Tensor, n) for n in names}

    def wrap(n):
        def f(self, *a, **k):
            calls.append(n)
            return orig[n](self, *a, **k)
        return f

    for n in names:
        setattr(torch.Tensor, n, wrap(n))
    try:
        yield calls
    finally:
        for n in names:
            setattr(torch.Tensor, n, orig[n])


@pytest.mark.parametrize("airlight", ["reference", "given"])
@pytest.mark.parametrize("holes", [False, True])
def test_device_path_reads_the_host_once(monkeypatch, airlight, holes):
    img, depth = _scene(seed=5)
    if holes:
        depth[0, 30, 30] = np.nan
        depth[1, 31:33, 10:12] = 0.0
    images = _t(img).float() / 255.0
    d = torch.from_numpy(depth).float()[:, None]
    L = torch.tensor([[0.9, 0.92, 0.95]] * 3) if airlight == "given" else None
    fog = PhysicalFog(mode="physical", intrinsics=K, airlight_backend="torch")
    # the device (non-CPU) code path, run on CPU tensors: the fill as on a GPU, no host copy
    monkeypatch.setattr(fog, "_cpu_fast_path", lambda *a: False)
    monkeypatch.setattr(fog, "_fill", lambda dep, inv: TF.fill_nearest(dep, inv))
    params = {"beta_per_m": BETAS.float()} if L is None else {"beta_per_m": BETAS.float(), "airlight": L}
    with count_host_reads() as calls:
        out, _ = fog(images, d, params=params)
    assert calls == ["tolist"], calls
    fog.check_values = False
    with count_host_reads() as calls:
        out2, _ = fog(images, d, params=params, valid_mask=~torch.isnan(d) & (d != 0))
    assert calls == [], calls
    assert torch.allclose(out, out2)
    with count_host_reads() as calls:  # sampling the parameters adds none
        fog(images, d, generator=torch.Generator().manual_seed(0))
    assert calls == [], calls


# -- the CPU float fast path ----------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["physical", "reference"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_float_fast_path_equals_the_differentiable_path(mode, dtype):
    img, depth = _scene(seed=6)
    images = (_t(img).to(dtype) / 255.0)
    d = torch.from_numpy(depth).to(dtype)[:, None]
    fog = PhysicalFog(mode=mode, intrinsics=K, angstrom_exponent=0.7)
    fast, pf = fog(images, d, params={"beta_per_m": BETAS})
    beta = BETAS.clone().requires_grad_(True)
    slow, ps = fog(images, d, params={"beta_per_m": beta})
    assert fast.dtype == dtype and slow.requires_grad and not fast.requires_grad
    assert (fast - slow.detach()).abs().max() < 1e-5
    assert torch.equal(pf["airlight"], ps["airlight"]) and torch.equal(pf["airlight_rc"], ps["airlight_rc"])
    with pytest.raises(FogsimInputError, match="images: float values"):
        fog(images * 1.5, d, params={"beta_per_m": BETAS})


def test_ranges_and_plain_dict_samplers():
    g = torch.Generator().manual_seed(0)
    p = PhysicalFog(mor_range=(150, 600)).generate_parameters(500, g)
    assert 150 <= float(p["mor_m"].min()) and float(p["mor_m"].max()) <= 600
    p = PhysicalFog(beta_range=(0.005, 0.02)).generate_parameters(500, g)
    assert 0.005 <= float(p["beta_per_m"].min()) and float(p["beta_per_m"].max()) <= 0.02
    fog = PhysicalFog({"type": "UniformMOR", "low_m": 100, "high_m": 200})
    assert fog.sampler.beta.config()["distribution"] == "UniformMOR"
    with pytest.raises(FogsimInputError, match="once"):
        PhysicalFog(0.01, mor_range=(1, 2))


@pytest.mark.parametrize("mode", ["physical", "reference"])
def test_fused_cpu_backward_equals_the_tensor_op_gradients(mode, monkeypatch):
    img, depth = _scene(b=2, h=14, w=19, seed=7)
    images = (_t(img).double() / 255.0)
    d = torch.from_numpy(depth)[:, None]
    fog = PhysicalFog(mode=mode, intrinsics=K, angstrom_exponent=0.5)

    def grads(force_ops):
        if force_ops:
            monkeypatch.setattr(fog, "_cpu_fast_path", lambda *a: False)
        x = images.clone().requires_grad_(True)
        beta = torch.tensor([0.01, 0.03], dtype=torch.float64, requires_grad=True)
        L = torch.tensor([[0.8, 0.85, 0.9], [0.7, 0.75, 0.95]], dtype=torch.float64, requires_grad=True)
        out, _ = fog.apply(x, d, {"beta_per_m": beta, "airlight": L})
        w = torch.linspace(-1, 2, out.numel(), dtype=torch.float64).view_as(out)
        (out * w).sum().backward()
        name = type(out.grad_fn).__name__
        monkeypatch.undo()
        return out.detach(), beta.grad, L.grad, x.grad, name

    fast, slow = grads(False), grads(True)
    assert "CPUFloatFog" in fast[4] and "CPUFloatFog" not in slow[4]
    assert (fast[0] - slow[0]).abs().max() < 1e-12
    for a, b in zip(fast[1:4], slow[1:4]):
        assert torch.allclose(a, b, rtol=1e-9, atol=1e-12)
    beta = torch.tensor([0.01, 0.03], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda b: fog.apply(images, d, {"beta_per_m": b})[0], (beta,))


@pytest.mark.parametrize("hw", [(37, 61), (64, 48), (120, 200)])
def test_float_chw_airlight_is_the_reference_pixel(hw):
    from fogsim.image import estimate_airlight_reference
    from fogsim.torch._cpu_kernels import estimate_airlight_reference_float_chw

    h, w = hw
    rng = np.random.default_rng(h * w)
    img = rng.integers(0, 256, (h, w, 3)).astype(np.uint8)
    img[:8] = 255  # ties at 1.0: the column-major stable order decides
    img[10:20, ::3] = [235, 255, 247]
    for arr in ((img / 255.0).astype(np.float32), rng.random((h, w, 3)).astype(np.float32),
                np.full((h, w, 3), 0.5, np.float32), (img / 255.0)):
        got = estimate_airlight_reference_float_chw(np.ascontiguousarray(arr.transpose(2, 0, 1)))
        ref = estimate_airlight_reference(arr)
        assert np.array_equal(got.value, ref.value) and (got.row, got.col) == (ref.row, ref.col)
