"""fogsim.learn.translator: the structured output obeys the scattering model, whatever the weights."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from fogsim.errors import FogsimInputError  # noqa: E402
from fogsim.learn import translator as T  # noqa: E402
from fogsim.physics.visibility import mor_to_extinction  # noqa: E402


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(3)
    m = T.build_translator("structured", widths=(6, 12, 16), cond_dim=8)
    with torch.no_grad():  # a random model with a lively residual and distance
        m.residual.out.weight.mul_(40.0)
        m.distance.weight.mul_(20.0)
    return m.eval()


@pytest.fixture(scope="module")
def batch():
    g = torch.Generator().manual_seed(1)
    x = torch.rand(3, 3, 16, 24, generator=g)
    b = torch.tensor([mor_to_extinction(m) for m in (40.0, 150.0, 900.0)], dtype=torch.float32)
    return x, b


def test_composition_is_the_scattering_model_and_inverse_recovers_clear(model, batch):
    x, b = batch
    with torch.no_grad():
        o = T.run_structured(model, x, b)
    t, L, r = o.transmittance, o.airlight_linear[..., None, None], o.residual
    assert torch.equal(t, torch.exp(-b.view(-1, 1, 1, 1) * o.distance_m))
    assert torch.allclose(o.foggy_linear, t * o.clear_linear + (1 - t) * L + r, atol=1e-7, rtol=0)
    assert float(r.abs().max()) > 0.01  # the check above is not trivial
    R = T.defog_with(o)
    ok = t.expand_as(R) > 1e-3
    assert torch.allclose(R[ok], o.clear_linear[ok], atol=2e-4)
    # an independent foggy image is inverted with the same parameters
    I2 = o.foggy_linear + 0.01
    R2 = T.defog_with(o, I2)
    assert torch.allclose((R2 * t)[ok.expand_as(R2)], (o.clear_linear * t + 0.01)[ok], atol=1e-5)


def test_residual_is_bounded_by_fog_amount(model, batch):
    x, b = batch
    with torch.no_grad():
        o = T.run_structured(model, x, b)
    bound = T.RESIDUAL_MAX * (1 - o.transmittance)
    assert bool((o.residual.abs() <= bound + 1e-7).all())
    assert float(o.residual.abs().max()) <= T.RESIDUAL_MAX


def test_zero_density_returns_the_input(model, batch):
    x, _ = batch
    with torch.no_grad():
        o = T.run_structured(model, x, torch.zeros(3))
    assert bool((o.transmittance == 1).all()) and bool((o.residual == 0).all())
    assert torch.equal(o.foggy_linear, o.clear_linear)
    assert torch.allclose(o.foggy_srgb, x, atol=2e-6)


def test_denser_fog_lowers_transmittance_everywhere(model, batch):
    x, _ = batch
    mors = [1000.0, 300.0, 100.0, 30.0]
    with torch.no_grad():
        ts = [T.run_structured(model, x, torch.full((3,), mor_to_extinction(m))).transmittance
              for m in mors]
    for thin, dense in zip(ts, ts[1:]):
        assert bool((dense < thin).all())


def test_distance_and_airlight_bounds(model, batch):
    x, b = batch
    with torch.no_grad():
        o = T.run_structured(model, x, b)
    lo, hi = T.DISTANCE_BOUNDS_M
    assert float(o.distance_m.min()) >= lo * (1 - 1e-6) and float(o.distance_m.max()) <= hi * (1 + 1e-6)
    assert bool(((o.airlight_linear >= 0) & (o.airlight_linear <= 1)).all())


def test_beta_feature_spans_minus_one_to_one():
    lo, hi = (mor_to_extinction(m) for m in (1000.0, 30.0))
    z = T.beta_feature(torch.tensor([lo, hi, math.sqrt(lo * hi), 0.0], dtype=torch.float64))
    assert torch.allclose(z[:3], torch.tensor([-1.0, 1.0, 0.0], dtype=torch.float64), atol=1e-12)
    assert math.isfinite(float(z[3])) and float(z[3]) < -1


def test_translate_full_resolution_and_zero_fog_limit(model):
    rng = np.random.default_rng(0)
    img = (rng.random((30, 53, 3)) * 255).astype(np.uint8)
    res = T.translate(img, 120.0, model=model, work_width=24)
    assert res.foggy.shape == img.shape and res.foggy.dtype == np.uint8
    assert res.distance_m.shape == img.shape[:2] and res.working_size[1] == 24
    assert res.working_size[0] % 4 == 0
    np.testing.assert_allclose(res.transmittance, np.exp(-res.beta_per_m * res.distance_m), rtol=1e-5)
    # a very thin fog barely changes the image; a dense one moves it towards the airlight
    thin = T.translate(img, 1e7, model=model, work_width=24).foggy.astype(int)
    dense = T.translate(img, 5.0, model=model, work_width=24)
    assert np.abs(thin - img).max() <= 1
    assert np.abs(dense.foggy.astype(int) - img).mean() > 5 * np.abs(thin - img).mean()


def test_baseline_same_backbone_and_translate():
    torch.manual_seed(0)
    s = T.build_translator("structured")
    bl = T.build_translator("baseline")
    n_s, n_b = T.parameter_count(s), T.parameter_count(bl)
    assert 300_000 <= n_b <= n_s <= 1_000_000 and n_s - n_b < 0.05 * n_s
    small = T.build_translator("baseline", widths=(4, 8), cond_dim=4).eval()
    img = np.full((10, 20, 3), 90, np.uint8)
    res = T.translate(img, 100.0, model=small, work_width=16)
    assert res.kind == "baseline" and res.foggy.shape == img.shape and res.distance_m is None


def test_save_load_round_trip(tmp_path, model):
    p = T.save_translator(model, tmp_path / "w.npz", {"seed": 5, "work_width": 24})
    meta = T.weights_metadata(p)
    assert meta["kind"] == "structured" and meta["widths"] == [6, 12, 16] and meta["seed"] == 5
    loaded = T.load_translator(p)
    x = torch.rand(1, 3, 8, 16)
    b = torch.tensor([0.02])
    with torch.no_grad():
        a, c = T.run_structured(model, x, b).foggy_linear, T.run_structured(loaded, x, b).foggy_linear
    assert float((a - c).abs().max()) < 5e-3  # float16 storage
    with pytest.raises(FogsimInputError, match="weights file not found"):
        T.load_translator(tmp_path / "missing.npz")
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(FogsimInputError, match="bad.npz"):
        T.load_translator(tmp_path / "bad.npz")


def test_bad_inputs(model):
    with pytest.raises(FogsimInputError, match="uint8"):
        T.translate(np.zeros((8, 8, 3)), 100.0, model=model)
    with pytest.raises(FogsimInputError, match="mor_m"):
        T.translate(np.zeros((8, 8, 3), np.uint8), -1.0, model=model)
    with pytest.raises(FogsimInputError, match="kind"):
        T.build_translator("gan")
